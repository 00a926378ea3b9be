"""Training jobs: `actexplore.train.train` when the library has it, else a small PPO fallback.

The interface both follow: train(config, out_dir, progress, stop) -> model path, where config
holds state, reward, steps, objects, seed; progress gets dicts with step, total, mean_iou, log.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable


class Cancelled(Exception):
    """Raised from the progress callback to end a library training run early."""


def resolve_train() -> Callable:
    """`library_train` when actexplore.train has train(cfg: TrainConfig, out, resume, progress), else `fallback_train`."""
    try:
        from actexplore import train as lib
    except ImportError:
        return fallback_train
    if callable(getattr(lib, "train", None)) and hasattr(lib, "TrainConfig"):
        return library_train
    return fallback_train


def library_train(config: dict, out_dir: Path, progress: Callable[[dict], None], stop: Callable[[], bool]) -> Path:
    """Run actexplore.train.train; progress at <= 4 Hz; `stop()` cancels it and keeps the last checkpoint."""
    from actexplore.train import TrainConfig, train

    cfg = TrainConfig.from_dict({k: v for k, v in config.items() if v is not None})
    start, last = time.monotonic(), 0.0

    def on_progress(state: dict) -> None:
        nonlocal last
        now = time.monotonic()
        if stop():
            raise Cancelled()
        if now - last >= 0.25 or state.get("steps", 0) >= cfg.steps:
            last = now
            mean = state.get("mean_iou")
            progress({"step": int(state.get("steps", 0)), "total": cfg.steps, "mean_iou": mean,
                      "episodes": state.get("episodes", 0),
                      "log": f"step {state.get('steps', 0)}/{cfg.steps}, episodes {state.get('episodes', 0)}, "
                             f"mean IoU {'-' if mean is None else f'{mean:.3f}'} ({now - start:.0f} s)"})

    out = Path(out_dir)
    try:
        card = train(cfg, out, progress=on_progress, command="actexplore serve (training job)")
    except Cancelled:
        print("cancelled: keeping checkpoints/last.zip", flush=True)
        return out / "checkpoints" / "last.zip"
    print(f"finished: {card.get('steps')} steps in {card.get('wall_s')} s, final train IoU {card.get('final_train_iou')}", flush=True)
    return out / "model.zip"


class SB3Policy:
    """A Policy over a stable-baselines3 PPO / RecurrentPPO .zip (deterministic actions)."""

    def __init__(self, path: Path, name: str = "trained"):
        try:
            from actexplore.train import load_algorithm
        except ImportError:
            from stable_baselines3 import PPO

            load_algorithm = lambda p: PPO.load(p, device="cpu")  # noqa: E731
        self.model, self.name = load_algorithm(str(path)), name
        self.reset()

    def reset(self) -> None:
        self._state, self._start = None, True

    def act(self, obs, info) -> int:
        import numpy as np

        action, self._state = self.model.predict(obs, state=self._state, episode_start=np.array([self._start]),
                                                 deterministic=True)
        self._start = False
        return int(action)

    def rank(self, obs, info) -> list[int]:
        import numpy as np
        import torch

        with torch.no_grad():
            t, _ = self.model.policy.obs_to_tensor(obs)
            probs = self.model.policy.get_distribution(t).distribution.probs[0].numpy()
        return np.argsort(-probs).tolist()


def fallback_train(config: dict, out_dir: Path, progress: Callable[[dict], None], stop: Callable[[], bool]) -> Path:
    """PPO (MLP, 1 env, CPU) on the given objects for config["steps"] steps; writes model.zip in out_dir."""
    import numpy as np
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from actexplore.env import ExplorationEnv

    total = int(config["steps"])
    env = ExplorationEnv(list(config["objects"]), state=config["state"], reward=config["reward"],
                         objects_dir=config.get("objects_dir"), iou_stop=None, horizon=int(config.get("horizon") or 256))
    start = time.monotonic()

    class Progress(BaseCallback):
        def __init__(self):
            super().__init__()
            self.ious: list[float] = []

        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"]):
                if done and info.get("iou") is not None:
                    self.ious.append(float(info["iou"]))
            if self.num_timesteps % 64 == 0 or self.num_timesteps >= total:
                mean = float(np.mean(self.ious[-10:])) if self.ious else None
                progress({"step": self.num_timesteps, "total": total, "mean_iou": mean,
                          "log": f"step {self.num_timesteps}/{total} mean IoU {mean} ({time.monotonic() - start:.1f} s)"})
            return not stop()

    n_steps = min(512, max(64, total // 4))
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=64, n_epochs=4, seed=int(config.get("seed", 0)),
                device="cpu", verbose=0)
    model.learn(total_timesteps=total, callback=Progress())
    path = Path(out_dir) / "model.zip"
    model.save(str(path))
    env.close()
    print(f"saved {path} after {model.num_timesteps} steps in {time.monotonic() - start:.1f} s", flush=True)
    return path
