"""The surface look-ahead (`+look`): its height field predicts the world's contact, and the policy it steers
takes moves that add surface."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from actexplore.env import ExplorationEnv
from actexplore.env.actions import apply_action
from actexplore.policies import PolicyError, load_policy
from actexplore.policies.lookahead import _BALL, _SAMPLE, GAIN_UNIT, MIN_GAIN, fit_height_field, predict_contact
from actexplore.policies.memory import GRID_ORIGIN, VOXEL, pose_key
from actexplore.shapes import load_shape_or_object
from actexplore.sim.world import SimWorld


@pytest.mark.parametrize("name", ["cube", "sphere", "cylinder"])
def test_height_field_predicts_where_each_move_touches(name):
    """From the first touch, every move the world does not refuse touches where the fitted patch says it will:
    the same sampled pixels in contact or not, at points within 0.3 mm of the world's."""
    spec = load_shape_or_object(name)
    env = ExplorationEnv(spec, iou_stop=None, horizon=10)
    probe = SimWorld(spec)  # a second world, so the probes leave the env's alone
    _, info = env.reset(seed=0)
    pose, depth = np.asarray(info["pose"]), env.reading.depth.ravel()
    coef, distance = fit_height_field(depth)
    checked = 0
    for move in range(12):
        commanded = apply_action(pose, move, info["translation_step"], info["rotation_step"])
        reading = probe.move_to(commanded)
        if reading.refused:
            continue
        hits, touches = predict_contact(coef, distance, depth, (np.linalg.inv(pose) @ commanded)[None])
        predicted = hits[0, touches[0]] @ pose[:3, :3].T + pose[:3, 3]
        touching = int(np.count_nonzero(reading.depth.ravel()[_SAMPLE] > 0))
        assert (len(predicted) > 0) == (touching > 0), move
        if touching:
            assert abs(len(predicted) - touching) <= 0.3 * touching + 3, move
            assert cKDTree(reading.points).query(predicted)[0].mean() < 3e-4, move
            checked += 1
    assert checked >= 8
    probe.close()
    env.close()


def test_look_ahead_takes_moves_that_add_surface_and_drops_those_that_did_not():
    """Most moves the look-ahead chooses add points; one that added none is never chosen from that pose again;
    `rank` puts its choice first."""
    env = ExplorationEnv(load_shape_or_object("tall-box"), iou_stop=None, horizon=150)
    for choose in ("act", "rank"):
        policy = load_policy("bundled:amb-tts-mem+tilt+pull+climb+look", seed=0)
        obs, info = env.reset(seed=0)
        policy.reset()
        looked = added = 0
        for _ in range(150):
            before = policy.lookahead.chosen
            failed = set(policy.lookahead.failed)
            action = policy.act(obs, info) if choose == "act" else policy.rank(obs, info)[0]
            if policy.lookahead.chosen > before:
                assert (pose_key(np.asarray(info["pose"])), action) not in failed
                looked += 1
            obs, _, terminated, truncated, info = env.step(action)
            added += policy.lookahead.chosen > before and len(info["new_points"]) > 0
            if terminated or truncated:
                break
        assert looked >= 20, choose
        assert added >= 0.7 * looked, (choose, added, looked)
    env.close()


def test_gains_count_the_uncovered_voxels_near_each_predicted_contact():
    """The batched gains equal a move-by-move count: the distinct voxels within 5 mm of the predicted contact that no
    observed point covers, skipping contact in voxels seen free, in 5 mm cubes; -1 for a move not allowed."""
    env = ExplorationEnv(load_shape_or_object("tall-box"), iou_stop=None, horizon=200)
    policy = load_policy("bundled:amb-tts-mem+look", seed=0)
    obs, info = env.reset(seed=0)
    policy.reset()
    compared = positive = 0
    for _ in range(200):
        action = policy.act(obs, info)  # observes the frame into the look-ahead's grids
        depth, look = policy._newest_depth(obs), policy.lookahead
        fit = fit_height_field(depth)
        if info["touching"] and fit is not None:
            pose = np.asarray(info["pose"])
            allowed = np.arange(12) != 3
            gains = look.gains(depth, info, allowed)
            for move in range(12):
                relative = np.linalg.inv(pose) @ apply_action(pose, move, info["translation_step"], info["rotation_step"])
                hits, touches = predict_contact(*fit, depth, relative[None])
                voxels = {tuple(v) for v in np.floor((hits[0, touches[0]] @ pose[:3, :3].T + pose[:3, 3] - GRID_ORIGIN) / VOXEL).astype(int)
                          if not look.free[tuple(v)]}
                near = {tuple(np.add(v, offset)) for v in voxels for offset in _BALL}
                expected = sum(not look.covered[v] for v in near) // GAIN_UNIT
                if (pose_key(pose), move) in look.failed or not allowed[move]:
                    expected = -1
                assert gains[move] == expected, move
            compared += 1
            positive += gains.max() >= MIN_GAIN
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert compared >= 50 and positive >= 10
    env.close()


def test_look_suffix_needs_a_learned_model_with_the_newest_frame():
    assert load_policy("bundled:amb-tts+look", seed=0).lookahead is not None  # no memory needed
    assert load_policy("bundled:amb-tts-mem", seed=0).lookahead is None
    with pytest.raises(PolicyError, match="newest depth frame"):
        load_policy("bundled:amb-tta+look")
    with pytest.raises(PolicyError, match="learned models only"):
        load_policy("heuristic+look")
