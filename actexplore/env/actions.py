"""The 13 actions: +-translation and +-rotation along/about the sensor's own x, y, z, and touch recovery.

Rotations turn about the sensor origin, the bottom of the finger. Action 2k and 2k+1 are opposites.
"""

from __future__ import annotations

import numpy as np

from actexplore.pose import axis_rotation

ACTION_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z", "+rx", "-rx", "+ry", "-ry", "+rz", "-rz", "recover")
N_ACTIONS = len(ACTION_NAMES)
FORWARD = 0  # +x: along the gel normal, towards the object
TOUCH_RECOVERY = 12


def opposite(action: int) -> int:
    """The move that undoes `action` (not defined for touch recovery)."""
    if action == TOUCH_RECOVERY:
        raise ValueError("touch recovery has no opposite")
    return action ^ 1


def apply_action(pose: np.ndarray, action: int, translation_step: float, rotation_step: float) -> np.ndarray:
    """(4, 4) pose after one incremental move in the sensor frame (m, rad)."""
    if not 0 <= action < TOUCH_RECOVERY:
        raise ValueError(f"action {action} is not an incremental move (0..11)")
    axis, sign = divmod(action, 2)
    sign = -1.0 if sign else 1.0
    moved = pose.copy()
    if axis < 3:
        moved[:3, 3] += sign * translation_step * pose[:3, axis]
    else:
        moved[:3, :3] = pose[:3, :3] @ axis_rotation(axis - 3, sign * rotation_step)
    return moved
