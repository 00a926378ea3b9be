"""The `actexplore` command line: explore, objects, bench."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from tqdm import tqdm

from actexplore.objects import ObjectError, catalog, default_objects_dir, load_object

app = typer.Typer(add_completion=False, no_args_is_help=True, help="Active tactile exploration of unknown objects.")
objects_app = typer.Typer(no_args_is_help=True, help="List and download objects.")
app.add_typer(objects_app, name="objects")

ObjectsDir = typer.Option(None, "--objects-dir", help="objects directory (default: $ACTEXPLORE_OBJECTS or the user cache)")


def fail(message: str) -> None:
    """Print an error a person can act on and exit with status 2."""
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


@app.command()
def explore(
    object: str = typer.Option("sphere", "--object", help="catalog name (sphere, banana, ycb/drill) or a mesh file"),
    policy: str = typer.Option("random", "--policy", help="policy name"),
    steps: int = typer.Option(2000, "--steps", min=1, help="steps after the first touch"),
    seed: int = typer.Option(0, "--seed"),
    out: Path = typer.Option(Path("runs/explore"), "--out", help="output directory"),
    state: str = typer.Option("tts", "--state", help="depth | tta | tts"),
    reward: str = typer.Option("amb", "--reward", help="tm | am | amb"),
    preset: str = typer.Option("paper", "--preset", help="paper | reference"),
    scale: float = typer.Option(1.0, "--scale", help="scale applied to a mesh file (e.g. 0.001 for millimetres)"),
    record: bool = typer.Option(True, "--record/--no-record", help="write recording.rrd"),
    objects_dir: Optional[Path] = ObjectsDir,
) -> None:
    """Explore one object and write metrics.json, pointcloud.ply, mesh.ply and recording.rrd to --out."""
    from actexplore.env import ExplorationEnv
    from actexplore.policies import PolicyError, load_policy
    from actexplore.record import RerunRecorder
    from actexplore.session import Session, write_artifacts

    try:
        spec = load_object(object, objects_dir, scale)
        env = ExplorationEnv(spec, state=state, reward=reward, preset=preset, iou_stop=None, horizon=steps)
        pol = load_policy(policy, seed)
    except (ObjectError, PolicyError, ValueError) as exc:
        fail(str(exc))
    out.mkdir(parents=True, exist_ok=True)
    sinks = [RerunRecorder(out / "recording.rrd", gt_mesh=spec.mesh, recording_name=f"{spec.name} {policy} seed {seed}")] if record else []
    session = Session(env, pol, steps, seed, sinks)
    bar = tqdm(total=steps, desc=f"{spec.name}/{pol.name}", unit="step", dynamic_ncols=True)

    def progress(result) -> None:
        bar.update(1)
        if result.steps % 25 == 0:
            bar.set_postfix(iou=f"{result.iou:.3f}")

    try:
        session.run(on_step=progress)
    except KeyboardInterrupt:
        typer.secho("interrupted: writing what was gathered", fg=typer.colors.YELLOW, err=True)
    except Exception as exc:  # the run failed: keep its data, then report
        typer.secho(f"run failed at step {session.result.steps}: {exc}", fg=typer.colors.RED, err=True)
    finally:
        bar.close()
        metrics = write_artifacts(session.result, out, spec.gt_points)
        env.close()
    chamfer = f"{metrics['chamfer_cm']:.3f} cm" if metrics["chamfer_cm"] is not None else "n/a"
    typer.echo(
        f"{metrics['status']}: {metrics['steps']} steps, IoU {metrics['iou']:.4f}, Chamfer-L1 {chamfer}, "
        f"steps to 90 %: {metrics['steps_to_90']}; wrote {out}"
    )
    if metrics["mesh_error"]:
        typer.secho(f"no mesh: {metrics['mesh_error']}", fg=typer.colors.YELLOW, err=True)
    if metrics["status"] == "failed":
        raise typer.Exit(1)


@app.command()
def train(
    state: str = typer.Option("tts", "--state", help="depth | tta | tts"),
    reward: str = typer.Option("amb", "--reward", help="tm | am | amb"),
    lstm: bool = typer.Option(False, "--lstm", help="RecurrentPPO with MlpLstmPolicy (use with --state depth)"),
    preset: str = typer.Option("paper", "--preset", help="paper | reference"),
    objects: str = typer.Option("sphere,cube", "--objects", help="comma-separated training objects (catalog names or procedural shapes)"),
    steps: int = typer.Option(300_000, "--steps", min=1, help="total environment steps"),
    envs: int = typer.Option(2, "--envs", min=1, help="env processes (one per core)"),
    seed: int = typer.Option(0, "--seed"),
    out: Path = typer.Option(Path("models/amb-tts"), "--out", help="output directory"),
    resume: bool = typer.Option(False, "--resume", help="continue from --out/checkpoints/last.zip up to --steps"),
    batch_size: Optional[int] = typer.Option(None, "--batch-size"),
    n_epochs: Optional[int] = typer.Option(None, "--n-epochs"),
    learning_rate: Optional[float] = typer.Option(None, "--lr"),
    ent_coef: Optional[float] = typer.Option(None, "--ent-coef"),
    net: Optional[str] = typer.Option(None, "--net", help="hidden layer sizes, e.g. 128,64"),
    pool: Optional[int] = typer.Option(None, "--pool", help="average-pool factor on the depth image (1 = raw)"),
    checkpoint_every: Optional[int] = typer.Option(None, "--checkpoint-every", help="steps between checkpoints"),
    objects_dir: Optional[Path] = ObjectsDir,
) -> None:
    """Train an explorer with PPO (RecurrentPPO with --lstm); writes model.zip, card.json, card.md, checkpoints/ and tb/."""
    import sys

    from actexplore.train import TrainConfig
    from actexplore.train import train as run_training

    overrides = dict(batch_size=batch_size, n_epochs=n_epochs, learning_rate=learning_rate, ent_coef=ent_coef, pool=pool,
                     checkpoint_every=checkpoint_every, net_arch=[int(v) for v in net.split(",")] if net else None)
    cfg = TrainConfig(state=state, reward=reward, lstm=lstm, preset=preset, objects=[o.strip() for o in objects.split(",") if o.strip()],
                      steps=steps, envs=envs, seed=seed, objects_dir=str(objects_dir) if objects_dir else None,
                      **{k: v for k, v in overrides.items() if v is not None})
    try:
        from actexplore.env.config import make_config
        from actexplore.env.reward import REWARDS
        from actexplore.env.state import STATES

        make_config(preset)
        if state not in STATES or reward not in REWARDS:
            raise ValueError(f"state must be one of {', '.join(STATES)} and reward one of {', '.join(REWARDS)}")
    except ValueError as exc:
        fail(str(exc))
    bar = tqdm(total=steps, desc=out.name, unit="step", dynamic_ncols=True, smoothing=0.05)
    shown = {"n": 0}

    def progress(st: dict) -> None:
        done = min(st["steps"], steps)
        if done - shown["n"] >= 256 or done == steps:
            bar.update(done - shown["n"])
            shown["n"] = done
            if st.get("mean_iou") is not None:
                bar.set_postfix(iou=f"{st['mean_iou']:.3f}", eps=st.get("episodes", 0))

    try:
        card = run_training(cfg, out, resume=resume, progress=progress, command="actexplore " + " ".join(sys.argv[1:]))
    except KeyboardInterrupt:
        bar.close()
        typer.secho(f"interrupted: checkpoint kept at {out / 'checkpoints' / 'last.zip'} (resume with --resume)", fg=typer.colors.YELLOW, err=True)
        raise typer.Exit(130)
    except (FileNotFoundError, ValueError) as exc:
        bar.close()
        fail(str(exc))
    bar.close()
    iou = card["final_train_iou"]
    typer.echo(f"trained {card['steps']} steps in {card['wall_min']} min; final training IoU "
               f"{'n/a' if iou is None else f'{100 * iou:.1f} %'}; wrote {out}")


@objects_app.command("list")
def objects_list(objects_dir: Optional[Path] = ObjectsDir, as_json: bool = typer.Option(False, "--json")) -> None:
    """Show every known object: name, source, surface area (cm^2), extents (mm), downloaded."""
    rows = catalog(objects_dir)
    if as_json:
        typer.echo(json.dumps(rows, indent=1))
        return
    typer.echo(f"objects directory: {objects_dir or default_objects_dir()}")
    typer.echo(f"{'name':<12} {'source':<10} {'area cm^2':>10}  {'extents mm':<22} downloaded")
    for row in rows:
        area = f"{row['area_cm2']:.1f}" if row["area_cm2"] is not None else "-"
        ext = " x ".join(f"{e * 1000:.0f}" for e in row["extents_m"]) if row["extents_m"] else "-"
        typer.echo(f"{row['name']:<12} {row['source']:<10} {area:>10}  {ext:<22} {'yes' if row['downloaded'] else 'no'}")


@objects_app.command("download")
def objects_download(
    source: str = typer.Argument(..., help="ycb"),
    names: list[str] = typer.Argument(None, help="objects to fetch (default: the paper's nine)"),
    base_url: Optional[str] = typer.Option(None, "--base-url", help="where the <id>_google_16k.tgz archives are"),
    force: bool = typer.Option(False, "--force", help="fetch again even if present"),
    objects_dir: Optional[Path] = ObjectsDir,
) -> None:
    """Fetch the official YCB google_16k archives into the objects directory."""
    from actexplore.download import download_ycb

    if source != "ycb":
        fail(f"unknown object source {source!r}; the only source is 'ycb'")
    try:
        folders = download_ycb(names or None, objects_dir, base_url, progress=True, force=force)
    except ObjectError as exc:
        fail(str(exc))
    for folder in folders:
        typer.echo(f"ready: {folder}")


@app.command()
def bench(
    steps: int = typer.Option(5000, "--steps", min=1000, help="length of the measured episode"),
    objects: str = typer.Option("banana,sphere", "--objects"),
    as_json: bool = typer.Option(False, "--json", help="print JSON"),
    objects_dir: Optional[Path] = ObjectsDir,
) -> None:
    """Median env.step time against the raycast alone, and late against early steps, on one core."""
    from actexplore.bench import bench_env, format_report

    try:
        report = {name: bench_env(load_object(name, objects_dir), steps) for name in objects.split(",")}
    except ObjectError as exc:
        fail(str(exc))
    typer.echo(json.dumps(report, indent=1) if as_json else format_report(report))


if __name__ == "__main__":
    app()
