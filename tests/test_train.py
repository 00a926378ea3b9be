"""A short training run completes, writes a loadable model and card, keeps a checkpoint when interrupted, and resumes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from actexplore.env import ExplorationEnv
from actexplore.policies import load_policy
from actexplore.train import TrainConfig, card_markdown, train

CARD_KEYS = {"config", "steps", "wall_s", "machine", "final_train_iou", "algorithm", "parameters", "model_bytes"}


def tiny(**kw) -> TrainConfig:
    base = dict(objects=["sphere"], steps=1024, envs=1, n_steps=256, batch_size=128, n_epochs=1, horizon=300,
                checkpoint_every=512, seed=0, bc_steps=0)
    base.update(kw)
    return TrainConfig(**base)


def test_short_training_writes_a_loadable_model_and_card_and_resumes(tmp_path):
    out = tmp_path / "m"
    card = train(tiny(), out)
    assert (out / "model.zip").is_file() and (out / "checkpoints" / "last.zip").is_file()
    saved = json.loads((out / "card.json").read_text())
    assert CARD_KEYS <= set(saved) and saved["steps"] >= 1024 and saved["config"]["state"] == "tts"
    assert "Hyperparameters" in (out / "card.md").read_text()
    assert list((out / "tb").rglob("events.out.tfevents.*")), "no TensorBoard log"
    policy = load_policy(str(out / "model.zip"), seed=0)
    env = ExplorationEnv("sphere", iou_stop=None, horizon=20)
    obs, info = env.reset(seed=0)
    assert sorted(policy.rank(obs, info)) == list(range(13))
    # resume to more steps
    card2 = train(tiny(steps=1536), out, resume=True)
    assert card2["resumed"] and card2["steps"] >= 1536 and card2["steps"] > card["steps"]
    assert card2["wall_s"] >= card["wall_s"]


def test_interrupted_training_keeps_its_last_checkpoint(tmp_path):
    out = tmp_path / "m"

    def stop(state):
        if state["steps"] >= 600:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(tiny(steps=4096), out, progress=stop)
    last = json.loads((out / "checkpoints" / "last.json").read_text())
    assert last["status"] == "interrupted" and last["steps"] >= 600
    assert not (out / "model.zip").exists()
    card = train(tiny(steps=1024), out, resume=True)
    assert card["steps"] >= 1024 and (out / "model.zip").is_file()


def test_recurrent_training_runs(tmp_path):
    card = train(tiny(state="depth", lstm=True, steps=512), tmp_path / "lstm")
    assert "RecurrentPPO" in card["algorithm"]
    policy = load_policy(str(tmp_path / "lstm" / "model.zip"), seed=0)
    env = ExplorationEnv("sphere", state="depth", iou_stop=None, horizon=20)
    obs, info = env.reset(seed=0)
    for _ in range(3):
        action = policy.act(obs, info)
        obs, *_, info = env.step(action)
    assert 0 <= action < 13


def test_card_markdown_names_the_config():
    card = dict(name="x", algorithm="PPO", config=vars(TrainConfig()) | {"objects": ["sphere", "cube"]}, steps=10, wall_min=0.1,
                steps_per_s=1.0, episodes=1, final_train_iou=0.5, final_window="w", parameters=1, model_bytes=10,
                machine=dict(cpu_model="cpu", cores=2, torch="2"))
    text = card_markdown(card)
    assert "sphere, cube" in text and "50.0 %" in text and "batch_size" in text


def test_cli_train_smoke(tmp_path):
    from typer.testing import CliRunner

    from actexplore.cli import app

    out = tmp_path / "cli"
    result = CliRunner().invoke(app, ["train", "--objects", "sphere", "--steps", "512", "--envs", "1", "--out", str(out),
                                      "--batch-size", "128", "--n-epochs", "1", "--checkpoint-every", "256",
                                      "--bc-steps", "300"])
    assert result.exit_code == 0, result.output
    assert (out / "card.json").is_file()
    card = json.loads((out / "card.json").read_text())
    assert card["pretraining"]["bc_samples"] == 300 and card["config"]["learning_rate"] is None
    assert np.isfinite(json.loads((out / "card.json").read_text())["wall_s"])


@pytest.mark.parametrize("name", ["cylinder", "capsule", "ellipsoid", "plate", "torus"])
def test_procedural_training_shapes_are_placed_and_touchable(name):
    from actexplore.objects import OBJECT_CENTRE
    from actexplore.shapes import shape

    spec = shape(name)
    assert np.allclose(spec.bounds.mean(axis=0), OBJECT_CENTRE, atol=1e-6) and spec.mesh.is_watertight
    env = ExplorationEnv([spec], iou_stop=None, horizon=5)
    _, info = env.reset(seed=0)
    assert info["touching"] and info["object"] == name
