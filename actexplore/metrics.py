"""Coverage metrics against ground-truth surface points: incremental surface IoU and Chamfer-L1."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


class SurfaceCoverage:
    """Incremental surface IoU: the share of GT points within `delta` m of some observed point.

    GT points go into a KD-tree once; each update queries only the new observed points, so an
    update costs the same at step 5000 as at step 5.
    """

    def __init__(self, gt_points: np.ndarray, delta: float = 0.005):
        self.gt_points = np.asarray(gt_points, dtype=float)
        self.delta = delta
        self.tree = cKDTree(self.gt_points)
        self.covered = np.zeros(len(self.gt_points), dtype=bool)
        self.n_covered = 0

    def reset(self) -> None:
        self.covered[:] = False
        self.n_covered = 0

    def _near(self, points: np.ndarray) -> np.ndarray:
        """Indices (with repeats) of the GT points within delta of the (N, 3) `points`."""
        if not len(points):
            return np.empty(0, dtype=np.intp)
        hits = self.tree.query_ball_point(points, self.delta, return_sorted=False)
        return np.fromiter((i for near in hits for i in near), dtype=np.intp)

    def gain(self, new_points: np.ndarray) -> int:
        """How many uncovered GT points `add` would mark for the (N, 3) new observed points; marks none."""
        return int(np.count_nonzero(~self.covered[np.unique(self._near(new_points))]))

    def add(self, new_points: np.ndarray) -> float:
        """Mark GT points near the (N, 3) new observed points; returns the IoU, 0..1."""
        idx = self._near(new_points)
        if len(idx):
            self.covered[idx] = True
            self.n_covered = int(np.count_nonzero(self.covered))
        return self.iou

    @property
    def iou(self) -> float:
        return self.n_covered / len(self.gt_points)


def chamfer_l1_cm(gt_points: np.ndarray, observed: np.ndarray) -> float:
    """Chamfer-L1 in cm: (mean GT-to-observed + mean observed-to-GT nearest distance) / 2; inf if nothing observed."""
    if len(observed) == 0:
        return float("inf")
    gt_to_obs = cKDTree(observed).query(gt_points)[0]
    obs_to_gt = cKDTree(gt_points).query(observed)[0]
    return float(0.5 * gt_to_obs.mean() + 0.5 * obs_to_gt.mean()) * 100.0
