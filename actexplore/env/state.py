"""State encoders over the k most recent normalised depth images (80 x 60, values in [0, 1])."""

from __future__ import annotations

from collections import deque

import numpy as np
from gymnasium import spaces

from actexplore.sim.sensor import COLS, ROWS

STATES = ("depth", "tta", "tts")


def tta_weights(k: int, lam: float) -> np.ndarray:
    """(k,) weights w_i = 1 + i/lambda, normalised to sum 1; index k-1 is the newest reading."""
    w = 1.0 + np.arange(k) / lam
    return w / w.sum()


class StateEncoder:
    """`depth`: O_t. `tta`: weighted mean of the last k. `tts`: the last k side by side, newest first (80 x 60k)."""

    def __init__(self, kind: str, k: int = 5, lam: float = 50.0):
        if kind not in STATES:
            raise ValueError(f"unknown state {kind!r}; states are {', '.join(STATES)}")
        self.kind, self.k = kind, k
        self.weights = tta_weights(k, lam).astype(np.float32)
        width = COLS * k if kind == "tts" else COLS
        self.observation_space = spaces.Box(0.0, 1.0, (ROWS, width), np.float32)
        self._frames: deque[np.ndarray] = deque(maxlen=k)
        self.reset()

    def reset(self) -> None:
        """Forget all readings: missing frames are zeros."""
        for _ in range(self.k):
            self._frames.append(np.zeros((ROWS, COLS), np.float32))

    def push(self, image: np.ndarray) -> np.ndarray:
        """Add the newest (80, 60) normalised image and return the state."""
        self._frames.append(image.astype(np.float32))
        if self.kind == "depth":
            return self._frames[-1].copy()
        if self.kind == "tts":
            return np.concatenate(list(reversed(self._frames)), axis=1)
        return np.tensordot(self.weights, np.stack(self._frames), axes=1).astype(np.float32)
