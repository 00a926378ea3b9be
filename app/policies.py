"""Which policies exist (built-in, bundled, trained) and how a worker turns one into a Policy."""

from __future__ import annotations

STATES = ("depth", "tta", "tts")
REWARDS = ("tm", "am", "amb")


def library_models() -> list[dict]:
    """Built-in and bundled policies of the library, as model rows (id, name, kind, state, reward, path, meta)."""
    from actexplore import policies

    rows = [{"id": name, "name": name, "kind": "builtin", "state": None, "reward": None, "path": None, "meta": {}}
            for name in policies.POLICY_FACTORIES]
    for item in policies.list_models():
        config = item["card"].get("config", {})
        meta = {k: v for k, v in item["card"].items() if isinstance(v, (str, int, float, bool, type(None)))}
        rows.append({"id": item["spec"], "name": item["name"], "kind": "bundled", "state": config.get("state"),
                     "reward": config.get("reward"), "path": item["path"], "meta": meta})
    return rows


def best_model(models: list[dict]) -> dict:
    """The policy a newcomer should see first: the default bundled model, else any bundled, else the heuristic."""
    from actexplore.policies import DEFAULT_POLICY

    for test in (lambda m: m["id"] == DEFAULT_POLICY, lambda m: m["kind"] == "bundled", lambda m: m["id"] == "heuristic"):
        hit = next((m for m in models if test(m)), None)
        if hit is not None:
            return hit
    return models[0]


def make_policy(ref: dict, seed: int):
    """A Policy for a model row: a trained model by its .zip path, the others by their id."""
    from actexplore.policies import load_policy

    return load_policy(ref["path"] if ref.get("kind") == "trained" else ref["id"], seed)
