// actexplore dashboard: plain JS, no external assets.
"use strict";
const $ = (sel, root = document) => root.querySelector(sel);
const TERMINAL = ["finished", "stopped", "failed", "interrupted", "cancelled"];
let models = [], viewer = { enabled: false }, panes = [];

async function api(path, options = {}) {
  const res = await fetch(path, { headers: { "content-type": "application/json" }, ...options });
  const text = await res.text();
  const body = text ? (() => { try { return JSON.parse(text); } catch { return text; } })() : null;
  if (!res.ok) {
    const d = body && body.detail;
    const msg = Array.isArray(d) ? d.map(e => `${(e.loc || []).slice(1).join(".")}: ${e.msg}`).join("\n") : (d || res.statusText);
    throw new Error(`${res.status}: ${msg}`);
  }
  return body;
}
const fmt = (v, n = 3) => (v === null || v === undefined ? "-" : Number(v).toFixed(n));

async function loadCatalog() {
  const [objects, ms, v] = await Promise.all([api("/api/objects"), api("/api/models"), api("/api/viewer")]);
  models = ms; viewer = v;
  const usable = objects.filter(o => o.downloaded);
  const label = o => `${o.name} (${o.source}${o.area_cm2 ? ", " + o.area_cm2.toFixed(0) + " cm²" : ""})`;
  $("#object").innerHTML = usable.map(o => `<option value="${o.name}">${label(o)}</option>`).join("");
  $("#t-objects").innerHTML = usable.filter(o => o.source !== "validation").map(o => `<option value="${o.name}" ${["sphere", "cube"].includes(o.name) ? "selected" : ""}>${label(o)}</option>`).join("");
  const current = $("#policy").value;
  $("#policy").innerHTML = models.map(m => `<option value="${m.id}">${m.name} [${m.kind}]</option>`).join("");
  const from = $("#t-from").value;
  $("#t-from").innerHTML = `<option value="">the defaults</option>` + models.filter(m => Object.keys(m.config || {}).length && !m.id.includes("+"))
    .map(m => `<option value="${m.id}">${m.name} [${m.kind}]</option>`).join("");
  $("#t-from").value = models.some(m => m.id === from) ? from : "";
  if (current && models.some(m => m.id === current)) $("#policy").value = current;
  else { const best = models.find(m => m.default) || models.find(m => m.kind === "bundled") || models[0]; if (best) $("#policy").value = best.id; }
  policyChanged();
}

function policyChanged() {
  const m = models.find(x => x.id === $("#policy").value) || {};
  for (const key of ["state", "reward"]) {
    const el = $("#" + key);
    el.disabled = !!m[key];
    if (m[key]) el.value = m[key];
  }
}

async function launch(ev) {
  ev.preventDefault();
  $("#launch-error").textContent = "";
  const body = { object: $("#object").value, policy: $("#policy").value, steps: +$("#steps").value, seed: +$("#seed").value };
  const m = models.find(x => x.id === body.policy) || {};
  if (!m.state) body.state = $("#state").value;
  if (!m.reward) body.reward = $("#reward").value;
  try {
    const s = await api("/api/sessions", { method: "POST", body: JSON.stringify(body) });
    watch(s.id, 0);
    refreshSessions();
  } catch (e) { $("#launch-error").textContent = e.message; }
}

let sessionPolls = 0, sessionPollShown = 0;  // polls overlap (the timer, launch, stop): only the newest answer is shown
async function refreshSessions() {
  const poll = ++sessionPolls;
  let rows;
  try { rows = await api("/api/sessions"); } catch { return; }
  if (poll < sessionPollShown) return;
  sessionPollShown = poll;
  const body = $("#sessions tbody"), keep = new Set(rows.map(s => s.id));
  for (const tr of [...body.rows]) if (!keep.has(tr.dataset.id)) tr.remove();
  rows.forEach((s, i) => {
    let tr = body.querySelector(`tr[data-id="${s.id}"]`);
    if (!tr) {
      tr = document.createElement("tr"); tr.dataset.id = s.id;
      tr.innerHTML = `<td>${s.object} / ${s.policy}</td><td class="status"></td><td class="step"></td><td class="iou"></td><td class="acts"></td>`;
    }
    if (body.rows[i] !== tr) body.insertBefore(tr, body.rows[i] || null);
    const st = tr.querySelector(".status");
    st.textContent = s.status + (s.queue_position ? " #" + s.queue_position : ""); st.className = `status st-${s.status}`;
    tr.querySelector(".step").textContent = `${s.step}/${s.steps}`;
    tr.querySelector(".iou").textContent = fmt(s.iou);
    const acts = tr.querySelector(".acts"), live = !TERMINAL.includes(s.status);
    if (acts.dataset.live !== String(live)) {
      acts.dataset.live = String(live);
      acts.innerHTML = `<button data-act="watch">watch</button><button data-act="side">+ side</button>` +
        (live ? '<button data-act="stop">stop</button>' : "") + '<button data-act="delete" title="delete">✕</button>';
    }
  });
  for (const p of panes) if (p.id) {
    const s = rows.find(r => r.id === p.id);
    if (!s) continue;
    if (p.source && TERMINAL.includes(s.status)) {  // the run ended; don't rely on the event stream to say so
      p.source.close(); p.source = null; clearInterval(p.timer); loadCurve(p);
    }
    if (!p.source) showRow(p, s);
  }
}

async function sessionAction(ev) {
  const btn = ev.target.closest("button"); if (!btn) return;
  const id = btn.closest("tr").dataset.id, act = btn.dataset.act;
  try {
    if (act === "watch") watch(id, 0);
    else if (act === "side") watch(id, panes.length >= 2 ? 1 : panes.length);
    else if (act === "stop") await api(`/api/sessions/${id}/stop`, { method: "POST" });
    else if (act === "delete" && confirm("Delete this session and its files?")) {
      await api(`/api/sessions/${id}`, { method: "DELETE" });
      panes.filter(p => p.id === id).forEach(closePane);
    }
  } catch (e) { alert(e.message); }
  refreshSessions();
}

function makePane() {
  const node = $("#pane-template").content.firstElementChild.cloneNode(true);
  $("#panes").insertBefore(node, $("#hint"));
  const pane = { node, id: null, source: null, curve: [], timer: null, status: null };
  $(".close", node).onclick = () => closePane(pane);
  panes.push(pane);
  return pane;
}

function closePane(pane) {
  if (pane.source) pane.source.close();
  clearInterval(pane.timer);
  pane.node.remove();
  panes = panes.filter(p => p !== pane);
  $("#hint").hidden = panes.length > 0;
}

async function watch(id, index) {
  const pane = panes[index] || makePane();
  if (pane.source) pane.source.close();
  clearInterval(pane.timer);
  pane.id = id; pane.curve = []; pane.source = null; pane.status = null;
  $("#hint").hidden = true;
  pane.node.dataset.session = id;
  const host = location.hostname;
  const frame = $(".viewer", pane.node);
  if (viewer.enabled) {
    const ws = `ws://${host}:${viewer.port}${viewer.path_template.replace("{id}", id)}`;
    frame.src = `http://${host}:${viewer.port}/?websocket=${encodeURIComponent(ws)}&hideViserLogo`;
  } else frame.srcdoc = "<p style='font:14px sans-serif'>live view disabled (--no-viewer)</p>";
  const s = await api(`/api/sessions/${id}`);
  showRow(pane, s);
  if (TERMINAL.includes(s.status)) { loadCurve(pane); return; }
  pane.source = new EventSource(`/api/sessions/${id}/events`);
  pane.source.onmessage = ev => {
    const e = JSON.parse(ev.data);
    pane.curve.push(...(e.curve || []));
    showRow(pane, e);
    drawChart(pane);
    if (TERMINAL.includes(e.status) || e.status === "deleted") {
      pane.source.close(); pane.source = null; clearInterval(pane.timer);
      refreshSessions(); setTimeout(() => loadCurve(pane), 300);
    }
  };
  const img = $(".depth", pane.node);
  pane.timer = setInterval(() => { img.src = `/api/sessions/${id}/depth.png?t=${Date.now()}`; }, 200);
}

function showRow(pane, s) {
  // a run never goes back from an end state: a live status here is a stale answer (a poll sent before the end)
  if (TERMINAL.includes(pane.status) && !TERMINAL.includes(s.status)) return;
  pane.status = s.status;
  const n = pane.node;
  if (s.object) $(".title", n).textContent = `${s.object} / ${s.policy} [${s.id}]`;
  const st = $(".status", n);
  st.textContent = s.status + (s.queue_position ? ` (queue #${s.queue_position})` : "") + (s.error ? `: ${s.error}` : "");
  st.className = `status st-${s.status}`;
  $(".step", n).textContent = `${s.step}/${s.steps}`;
  $(".iou", n).textContent = fmt(s.iou);
  $(".chamfer", n).textContent = s.chamfer_cm != null ? `Chamfer-L1 ${fmt(s.chamfer_cm)} cm` : "";
  const base = `/api/sessions/${s.id}`;
  const links = TERMINAL.includes(s.status) ? [["metrics.json", "/metrics"], ["metrics.csv", "/metrics?format=csv"],
    ["pointcloud.ply", "/pointcloud.ply"], ["mesh.ply", "/mesh?format=ply"], ["mesh.obj", "/mesh?format=obj"],
    ["mesh.glb", "/mesh?format=glb"], ["recording.rrd", "/recording.rrd"]] : [];
  const html = links.map(([t, p]) => `<a class="dl" data-kind="${t}" href="${base}${p}" download>${t}</a>`).join("");
  const box = $(".downloads", n);
  if (box.dataset.html !== html) { box.innerHTML = html; box.dataset.html = html; }
}

async function loadCurve(pane) {
  try {
    const m = await api(`/api/sessions/${pane.id}/metrics`);
    pane.curve = m.per_step.iou.map((v, i) => [i, v]).filter(p => p[1] !== null);
    drawChart(pane);
  } catch { /* no metrics (queued or lost): keep what the stream gave */ }
}

function drawChart(pane) {
  const c = $(".chart", pane.node), g = c.getContext("2d"), W = c.width, H = c.height, pad = 28;
  g.clearRect(0, 0, W, H);
  g.strokeStyle = "#889"; g.fillStyle = "#445"; g.font = "10px sans-serif";
  g.beginPath(); g.moveTo(pad, 5); g.lineTo(pad, H - pad); g.lineTo(W - 5, H - pad); g.stroke();
  const pts = pane.curve; if (!pts.length) return;
  const maxX = Math.max(pts[pts.length - 1][0], 1), maxY = Math.max(0.1, ...pts.map(p => p[1]));
  g.fillText(maxY.toFixed(2), 2, 12); g.fillText("0", pad - 10, H - pad); g.fillText(String(maxX), W - 30, H - pad + 12);
  g.strokeStyle = "#1f6fd1"; g.lineWidth = 2; g.beginPath();
  pts.forEach(([x, y], i) => {
    const px = pad + (W - pad - 5) * x / maxX, py = (H - pad) - (H - pad - 5) * y / maxY;
    i ? g.lineTo(px, py) : g.moveTo(px, py);
  });
  g.stroke();
}

// the numeric "More options" of the training form: input #t-<key>, request field <key>; left blank, the library's default
const TRAIN_OPTIONS = ["iou_stop", "learning_rate", "ent_coef", "gamma", "horizon", "envs", "coverage_reward", "coverage_bonus", "warm_start", "bc_anchor"];

// fill the training form from a model card's training config (its recipe), over the form's own defaults
function trainFromModel() {
  const from = $("#t-from").value, m = models.find(x => x.id === from);
  $("#train-form").reset();
  $("#t-from").value = from;
  if (!m) return;
  const c = m.config;
  const fields = { state: "state", reward: "reward", steps: "steps", seed: "seed", bc: "bc_steps", preset: "preset" };
  for (const key of TRAIN_OPTIONS) fields[key] = key;
  for (const [id, key] of Object.entries(fields)) if (c[key] != null) $("#t-" + id).value = c[key];
  $("#t-memory").checked = !!c.memory; $("#t-lstm").checked = !!c.lstm;
  for (const o of $("#t-objects").options) o.selected = (c.objects || []).includes(o.value);
  $("#t-more").open = true;
}

async function startTraining(ev) {
  ev.preventDefault();
  $("#train-error").textContent = "";
  const objects = [...$("#t-objects").selectedOptions].map(o => o.value);
  const body = { state: $("#t-state").value, reward: $("#t-reward").value, steps: +$("#t-steps").value, seed: +$("#t-seed").value, bc_steps: +$("#t-bc").value || 0,
                 memory: $("#t-memory").checked, lstm: $("#t-lstm").checked, preset: $("#t-preset").value, objects };
  for (const key of TRAIN_OPTIONS) { const v = $("#t-" + key).value; if (v !== "") body[key] = +v; }
  try { await api("/api/training-jobs", { method: "POST", body: JSON.stringify(body) }); refreshJobs(); }
  catch (e) { $("#train-error").textContent = e.message; }
}

// "imitation 300/600 · " while it imitates the heuristic, "ppo · " once PPO runs (the step/total that follow are PPO's)
function jobPhase(j) {
  if (!j.phase) return "";
  return j.phase === "imitation" ? `<b>imitation</b> ${j.phase_step}/${j.phase_total} demo steps · ` : "<b>ppo</b> · ";
}

let finishedJobs = new Set();
async function refreshJobs() {
  let jobs; try { jobs = await api("/api/training-jobs"); } catch { return; }
  $("#jobs").innerHTML = jobs.map(j => `<div class="job" data-id="${j.id}">
    <b>${j.config.state}-${j.config.reward}</b> ${j.config.objects.join(", ")} · <span class="st-${j.status}">${j.status}</span>
    ${j.status === "running" || j.status === "queued" ? `<button data-act="cancel">cancel</button>` : ""}
    <progress max="1" value="${j.progress}"></progress>
    ${jobPhase(j)}${j.step}/${j.total} steps · ETA ${j.eta_s != null ? Math.round(j.eta_s) + " s" : "-"} · mean IoU ${fmt(j.mean_iou)}
    ${j.model_id ? `· model <code>${j.model_id}</code>` : ""}${j.error ? `<div class="error">${j.error}</div>` : ""}
    <div class="log">${j.log_tail.slice(-5).join("\n").replace(/</g, "&lt;")}</div></div>`).join("");
  const done = jobs.filter(j => j.model_id).map(j => j.id);
  if (done.some(id => !finishedJobs.has(id))) { done.forEach(id => finishedJobs.add(id)); loadCatalog(); }
}

async function jobAction(ev) {
  const btn = ev.target.closest("button"); if (!btn) return;
  try { await api(`/api/training-jobs/${btn.closest(".job").dataset.id}/cancel`, { method: "POST" }); } catch (e) { alert(e.message); }
  refreshJobs();
}

async function health() {
  try { const h = await api("/healthz"); $("#health").textContent = `${h.running}/${h.workers} workers busy, ${h.queued} queued`; }
  catch { $("#health").textContent = "server unreachable"; }
}

$("#launch-form").addEventListener("submit", launch);
$("#train-form").addEventListener("submit", startTraining);
$("#t-from").addEventListener("change", trainFromModel);
$("#policy").addEventListener("change", policyChanged);
$("#sessions").addEventListener("click", sessionAction);
$("#jobs").addEventListener("click", jobAction);
loadCatalog().then(refreshSessions);
refreshJobs(); health();
setInterval(refreshSessions, 1000); setInterval(refreshJobs, 1500); setInterval(health, 3000);
