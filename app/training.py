"""Training jobs: `actexplore.train.train` when the library has it, else a small PPO fallback.

The interface both follow: train(config, out_dir, progress, stop) -> model path, where config
holds state, reward, steps, objects, seed; progress gets dicts with step, total, mean_iou, log.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable


def resolve_train() -> Callable:
    """The library's train function when it exposes one with the agreed signature, else `fallback_train`."""
    try:
        from actexplore import train as lib
    except ImportError:
        return fallback_train
    func = getattr(lib, "train", None)
    return func if callable(func) else fallback_train


class SB3Policy:
    """A Policy over a stable-baselines3 PPO .zip (deterministic actions)."""

    def __init__(self, path: Path, name: str = "trained"):
        from stable_baselines3 import PPO

        self.model, self.name = PPO.load(str(path), device="cpu"), name

    def reset(self) -> None:
        pass

    def act(self, obs, info) -> int:
        return int(self.model.predict(obs, deterministic=True)[0])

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
                         objects_dir=config.get("objects_dir"), iou_stop=None, horizon=int(config.get("horizon", 256)))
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
