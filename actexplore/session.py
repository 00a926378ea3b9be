"""A Session runs one policy on one env until the episode ends, emitting Frame events to sinks."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Frame:
    """One step of an exploration, as the sinks see it.

    pose: (4, 4) sensor-to-world transform, metres. depth: (80, 60) gel indentation, metres.
    new_points: (N, 3) world points de-duplicated on the 2 mm grid that are new this step.
    contact_area: share of gel pixels in contact, 0..1. iou: surface IoU 0..1, None without ground truth.
    """

    step: int
    pose: np.ndarray
    depth: np.ndarray
    new_points: np.ndarray
    contact_area: float
    reward: float
    iou: float | None
    action: int | None
    wall_time: float = field(default_factory=time.time)
