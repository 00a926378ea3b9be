"""Which policies exist (built-in, bundled, trained) and how a worker turns one into a Policy.

Discovery is at run time: `actexplore.policies.POLICY_FACTORIES`, then `list_models()` (or
`list_bundled()`) when the library offers it, then the trained models in the store.
"""

from __future__ import annotations

from pathlib import Path

STATES = ("depth", "tta", "tts")
REWARDS = ("tm", "am", "amb")


def library_models() -> list[dict]:
    """Built-in and bundled policies the library knows, as model rows (id, name, kind, state, reward, path)."""
    from actexplore import policies

    rows: dict[str, dict] = {}
    for name in policies.POLICY_FACTORIES:
        rows[name] = {"id": name, "name": name, "kind": "bundled" if name.startswith("bundled:") else "builtin",
                      "state": None, "reward": None, "path": None, "meta": {}}
    lister = getattr(policies, "list_models", None) or getattr(policies, "list_bundled", None)
    if lister is not None:
        try:
            found = lister()
        except Exception:  # a broken bundle must not take the listing down
            found = []
        for item in found:
            item = item if isinstance(item, dict) else {"name": str(item)}
            spec = str(item.get("spec") or item.get("id") or item.get("name"))
            cfg = (item.get("card") or {}).get("config", {}) if isinstance(item.get("card"), dict) else {}
            rows[spec] = {"id": spec, "name": str(item.get("name", spec)), "kind": str(item.get("kind", "bundled")),
                          "state": item.get("state") or cfg.get("state"), "reward": item.get("reward") or cfg.get("reward"),
                          "path": str(item["path"]) if item.get("path") else None,
                          "meta": {k: v for k, v in item.items() if isinstance(v, (str, int, float, bool, type(None)))}}
    return list(rows.values())


def best_model(models: list[dict]) -> dict:
    """The policy a newcomer should see first: a bundled model, else the heuristic, else random."""
    for test in (lambda m: m["kind"] == "bundled", lambda m: m["id"] == "heuristic", lambda m: True):
        hit = next((m for m in models if test(m)), None)
        if hit is not None:
            return hit
    raise LookupError("no policies at all")


def make_policy(ref: dict, seed: int, env=None):
    """A Policy for a model row: the library's loader first, then the app's SB3 loader for a trained .zip."""
    from actexplore.policies import PolicyError, load_policy

    spec = ref.get("path") or ref["id"] if ref.get("kind") == "trained" else ref["id"]
    try:
        return load_policy(spec, seed)
    except (PolicyError, TypeError, ValueError, FileNotFoundError):
        if ref.get("path") and Path(ref["path"]).suffix == ".zip":
            from app.training import SB3Policy

            return SB3Policy(Path(ref["path"]), name=ref.get("name", "trained"))
        raise
