"""SE(3) helpers: poses are (4, 4) float arrays (metres), quaternions are (w, x, y, z)."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation


def make_pose(rotation: np.ndarray | None = None, translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) pose from a (3, 3) rotation matrix and a translation in metres."""
    pose = np.eye(4)
    if rotation is not None:
        pose[:3, :3] = rotation
    pose[:3, 3] = translation
    return pose


@lru_cache(maxsize=256)
def axis_rotation(axis: int, angle: float) -> np.ndarray:
    """(3, 3) rotation by `angle` radians about coordinate axis 0, 1 or 2 (read-only: cached, as the moves
    use a few angles only)."""
    vec = np.zeros(3)
    vec[axis] = angle
    matrix = Rotation.from_rotvec(vec).as_matrix()
    matrix.setflags(write=False)
    return matrix


def quaternion(pose: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of a pose's rotation matrix, with w >= 0 (Shepperd's method)."""
    m = pose[:3, :3]
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def rotation_distance(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Angle in radians between unit quaternions: arccos(min(1, 2<q1,q2>^2 - 1)); broadcasts over rows."""
    dot = np.sum(np.asarray(q1) * np.asarray(q2), axis=-1)
    return np.arccos(np.clip(2 * dot * dot - 1, -1.0, 1.0))


def pose_vector(pose: np.ndarray) -> np.ndarray:
    """(7,) position (m) and quaternion (w, x, y, z) of a pose."""
    return np.concatenate([pose[:3, 3], quaternion(pose)])
