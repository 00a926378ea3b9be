"""Training jobs: `actexplore.train.train` inside a worker, with progress for the API and cancel."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable


class Cancelled(Exception):
    """Raised from the progress callback to end a training run early."""


def train_job(config: dict, out_dir: Path, progress: Callable[[dict], None], stop: Callable[[], bool]) -> Path:
    """Train into out_dir; progress at <= 4 Hz; `stop()` cancels and keeps checkpoints/last.zip. Returns the model path."""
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
