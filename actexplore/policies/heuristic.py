"""A hand-written surface explorer: the honest baseline for the learned policies.

It keeps a heading (one of the four slides in the gel plane: +-y, +-z) and, each step:

- lost contact: presses forward (+x) once, then uses touch recovery and turns the gel in the
  heading's direction (the contact was lost over an edge or a curve);
- contact on the gel's trailing rim (the surface falls away ahead): turns the gel towards the
  surface ahead (about the sensor's z axis for y headings, its y axis for z headings);
- weak contact: presses forward;
- otherwise slides along the heading while the region ahead is unobserved, judged on a global
  map of observed points (2.5 mm voxels) at the gel's footprint 1 to 3 steps ahead. When it
  is observed, it picks the heading whose footprint is least observed, with visit counts on
  the gel's pose to break loops, and, when everything near is observed, the heading towards
  the nearest frontier (an observed voxel with few observed neighbours).

Signs were calibrated in the simulator: a contact on the gel's -y side (columns left of the
centre) is followed by -rz, a contact low on the gel (rows below the centre) by +ry.
It reads the newest reading from `depth` or `tts` states (with `tta` it uses the weighted mean).
`rank` updates the policy's memory: call it (or `act`) once per step.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from actexplore.env.actions import N_ACTIONS, TOUCH_RECOVERY
from actexplore.policies.base import Policy
from actexplore.sim.sensor import COLS, GEL_CENTRE

VOXEL = 0.0025  # m, map voxels
# the map is a dense grid over a fixed world box around the object centre (0, 0, 0.10) m
GRID_CELLS = 200  # per axis: 0.5 m
GRID_ORIGIN = np.array([-0.25, -0.25, -0.15])
STEP = 0.004  # m, the paper's T_s
FORWARD, BACK = 0, 1
SLIDES = (2, 3, 4, 5)  # +y, -y, +z, -z
# the rotation that turns the gel towards a surface that falls away ahead of a slide
TURN = {2: 11, 3: 10, 4: 8, 5: 9}
REVERSE = {2: 3, 3: 2, 4: 5, 5: 4}
_NEIGHBOURS = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])
# gel footprint sample points in the sensor frame (centre and four inner corners)
_FOOTPRINT = GEL_CENTRE + np.array([[0.001, 0, 0], [0.001, 0.007, 0.010], [0.001, -0.007, 0.010], [0.001, 0.007, -0.010], [0.001, -0.007, -0.010]])


def pose_key(pose: np.ndarray) -> tuple:
    """A sensor pose's visit-count key: its gel centre on a 4 mm grid and its gel direction rounded to thirds."""
    gel = pose[:3, :3] @ GEL_CENTRE + pose[:3, 3]
    return tuple(np.floor(gel / 0.004).astype(int)) + tuple(np.round(pose[:3, 0] * 3).astype(int))


class HeuristicPolicy(Policy):
    """Heading-based surface following with a global point map, visit counts and touch recovery."""

    name = "heuristic"

    def __init__(self, seed: int | None = None, rim: float = 0.6, press_below: float = 0.08, break_loops: bool = True):
        """`break_loops`: leave a pose visited more than 3 times (another heading, or a random turn
        after 6 visits); benchmarks/heuristic_rules.py checks it on the validation shapes."""
        self.rng = np.random.default_rng(seed)
        self.rim, self.press_below, self.break_loops = rim, press_below, break_loops
        self.reset()

    def reset(self) -> None:
        self.occupied = np.zeros((GRID_CELLS,) * 3, dtype=bool)  # voxels holding observed points
        self.seen = np.zeros((GRID_CELLS,) * 3, dtype=bool)  # ... dilated by one voxel
        self.any_observed = False
        self.visits: dict[tuple, int] = defaultdict(int)
        self.failed: dict[tuple, int] = defaultdict(int)
        self.heading = int(self.rng.choice(SLIDES))
        self.lost = 0
        self.turn_after_recovery = False
        self.last_action: int | None = None
        self.last_pose: np.ndarray | None = None
        self.frontier: np.ndarray = np.empty((0, 3))
        self.steps = 0
        self.contact_key: tuple | None = None
        self.contact_action: int | None = None

    # -- maps ------------------------------------------------------------------------------

    def _index(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) voxel indices of world points and the mask of those inside the grid."""
        idx = np.floor((np.asarray(points, dtype=float) - GRID_ORIGIN) / VOXEL).astype(np.int64)
        inside = np.all((idx >= 1) & (idx < GRID_CELLS - 2), axis=-1)
        return idx, inside

    def _ingest(self, points) -> None:
        if points is None or not len(points):
            return
        idx, inside = self._index(points)
        idx = idx[inside]
        if not len(idx):
            return
        self.occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        self.any_observed = True
        for n in _NEIGHBOURS:
            near = idx + n
            self.seen[near[:, 0], near[:, 1], near[:, 2]] = True

    def _seen_many(self, points: np.ndarray) -> np.ndarray:
        """(N,) True where an observed point lies in the 3 x 3 x 3 voxels around each point."""
        idx, inside = self._index(points)
        out = np.zeros(len(idx), dtype=bool)
        ok = idx[inside]
        out[inside] = self.seen[ok[:, 0], ok[:, 1], ok[:, 2]]
        return out

    def _unseen_ahead(self, pose: np.ndarray, direction: np.ndarray) -> float:
        """Weighted share of unobserved footprint points 1, 2 and 3 steps along `direction` (world, unit)."""
        foot = _FOOTPRINT @ pose[:3, :3].T + pose[:3, 3]
        shifted = (foot[None] + (np.arange(1, 4) * STEP)[:, None, None] * direction).reshape(-1, 3)
        unseen = ~self._seen_many(shifted).reshape(3, -1)
        return float(np.array([0.5, 0.3, 0.2]) @ unseen.mean(axis=1))

    def _update_frontier(self) -> None:
        if not self.any_observed:
            self.frontier = np.empty((0, 3))
            return
        keys = np.argwhere(self.occupied)
        keys = keys[:: max(1, len(keys) // 3000)]
        keys = keys[np.all((keys >= 2) & (keys < GRID_CELLS - 3), axis=1)]
        counts = np.zeros(len(keys), dtype=int)
        for n in _NEIGHBOURS:
            near = keys + 2 * n
            counts += self.occupied[near[:, 0], near[:, 1], near[:, 2]]
        self.frontier = (keys[counts <= 10] + 0.5) * VOXEL + GRID_ORIGIN

    @staticmethod
    def _direction(pose: np.ndarray, slide: int) -> np.ndarray:
        axis = pose[:3, 1] if slide < 4 else pose[:3, 2]
        return axis if slide % 2 == 0 else -axis

    # -- policy ----------------------------------------------------------------------------

    def _choose(self, info: dict, obs: np.ndarray) -> int:
        pose = np.asarray(info["pose"])
        key = pose_key(pose)
        self.visits[key] += 1
        depth = np.asarray(obs)[:, :COLS]
        touching = bool(info.get("touching", depth.max() > 0))
        area = float(info.get("contact_area", np.count_nonzero(depth) / depth.size))
        refused = bool(info.get("refused"))
        if refused and self.last_action is not None:
            self.failed[(key, self.last_action)] += 1

        if not touching:
            self.lost += 1
            if self.lost == 1 and self.contact_key is not None:
                self.failed[(self.contact_key, self.contact_action)] += 1
            if self.last_action == TOUCH_RECOVERY:  # recovery lost contact too (should not happen): press
                return FORWARD
            presses = 3 if self.contact_action in (6, 7, 8, 9, 10, 11) else 1
            if self.lost <= presses and not refused:
                return FORWARD
            self.turn_after_recovery = self.contact_action in SLIDES
            return TOUCH_RECOVERY
        self.lost = 0
        self.contact_key = key
        if self.turn_after_recovery:
            self.turn_after_recovery = False
            turn = TURN[self.heading]
            if self.failed.get((key, turn), 0) < 1:
                return turn
        rows, cols = np.nonzero(depth > 0)
        r = (rows.mean() - (depth.shape[0] - 1) / 2) / (depth.shape[0] / 2)  # + = low on the gel (sensor -z)
        c = (cols.mean() - (depth.shape[1] - 1) / 2) / (depth.shape[1] / 2)  # + = sensor +y side
        looping = self.break_loops and self.visits[key] > 3  # been here with this orientation often: break the cycle
        # contact on the trailing rim: the surface falls away ahead, so turn towards it
        trailing = {2: -c, 3: c, 4: r, 5: -r}[self.heading]
        if not looping and trailing > self.rim and area < 0.5 and self.failed.get((key, TURN[self.heading]), 0) < 2 and self.last_action != TURN[self.heading]:
            return TURN[self.heading]
        pressed_in_vain = self.last_action == FORWARD and self.last_pose is not None and np.allclose(pose, self.last_pose, atol=1e-6)
        if area < self.press_below and not pressed_in_vain and not (refused and self.last_action == FORWARD):
            return FORWARD
        ahead = self._unseen_ahead(pose, self._direction(pose, self.heading))
        if not looping and ahead > 0.25 and self.failed.get((key, self.heading), 0) < 2:
            return self.heading
        # pick a new heading
        scores = {}
        for a in SLIDES:
            d = self._direction(pose, a)
            nxt = pose.copy()
            nxt[:3, 3] += STEP * d
            scores[a] = 2.0 * self._unseen_ahead(pose, d) - 0.3 * self.visits.get(pose_key(nxt), 0) - self.failed.get((key, a), 0)
            scores[a] += 1e-3 * self.rng.random() - (1.0 if looping and a == self.heading else 0.0)
        if looping and self.visits[key] > 6 and self.rng.random() < 0.5:
            return int(self.rng.choice((6, 7, 8, 9, 10, 11)))
        if max(scores.values()) < 0.1:
            if self.steps % 25 == 0 or not len(self.frontier):
                self._update_frontier()
            if len(self.frontier):
                gel = pose[:3, :3] @ GEL_CENTRE + pose[:3, 3]
                d = self.frontier - gel
                target = self.frontier[np.argmin(np.einsum("ij,ij->i", d, d))] - gel
                target /= np.linalg.norm(target) + 1e-9
                for a in SLIDES:
                    scores[a] += 1.5 * float(self._direction(pose, a) @ target)
                # the target is behind the gel's curve: turn towards it
                if abs(float(pose[:3, 0] @ target)) > 0.7 and self.rng.random() < 0.3:
                    return int(self.rng.choice((8, 9, 10, 11)))
        self.heading = max(scores, key=scores.get)
        return self.heading

    def rank(self, obs: np.ndarray, info: dict) -> list[int]:
        self.steps += 1
        self._ingest(info.get("new_points"))
        best = self._choose(info, obs)
        pose = np.asarray(info["pose"])
        self.last_action, self.last_pose = best, pose
        if info.get("touching"):
            self.contact_action = best
        # the rest in a sensible fallback order: slides, turns, press, rotations about x, back, recovery
        rest = [a for a in (self.heading, *SLIDES, TURN[self.heading], FORWARD, 8, 9, 10, 11, 6, 7, BACK, TOUCH_RECOVERY) if a != best]
        order = [best]
        for a in rest:
            if a not in order:
                order.append(a)
        assert len(order) == N_ACTIONS
        return order
