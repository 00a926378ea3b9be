"""Check the heuristic's rules on the validation shapes (never the evaluation objects).

    python benchmarks/heuristic_rules.py [--seeds 2] [--steps 3000] [--workers 2]

Runs `HeuristicPolicy` with and without each optional rule on every shape of
`actexplore.shapes.VALIDATION_SHAPES` and prints the final surface IoU % per shape (mean over
seeds) and the mean over shapes. A rule stays on by default only if it wins here.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

VARIANTS = {"all rules": {}, "no loop breaking": {"break_loops": False}}


def episode(args: tuple[str, str, int, int]) -> tuple[str, str, int, float]:
    """(shape, variant, seed, final IoU 0..1) of one episode with the 90 % stop off."""
    shape_name, variant, seed, steps = args
    import torch

    torch.set_num_threads(1)
    from actexplore.env import ExplorationEnv
    from actexplore.policies import HeuristicPolicy
    from actexplore.session import Session
    from actexplore.shapes import shape

    env = ExplorationEnv(shape(shape_name), state="tts", reward="amb", iou_stop=None, horizon=steps)
    try:
        result = Session(env, HeuristicPolicy(seed, **VARIANTS[variant]), steps, seed).run()
    finally:
        env.close()
    return shape_name, variant, seed, float(result.iou or 0.0)


def main() -> None:
    from tqdm import tqdm

    from actexplore.shapes import VALIDATION_SHAPES

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--workers", type=int, default=2)
    a = parser.parse_args()
    jobs = [(s, v, seed, a.steps) for s in VALIDATION_SHAPES for v in VARIANTS for seed in range(a.seeds)]
    ious: dict[tuple[str, str], list[float]] = {}
    with ProcessPoolExecutor(a.workers, mp_context=get_context("spawn")) as pool:
        for shape_name, variant, _, iou in tqdm(pool.map(episode, jobs), total=len(jobs), desc="episodes"):
            ious.setdefault((shape_name, variant), []).append(iou)
    shapes = list(VALIDATION_SHAPES)
    print(f"\nheuristic, final IoU % after {a.steps} steps, mean over {a.seeds} seeds\n")
    print("| variant | " + " | ".join(shapes) + " | mean |\n|---|" + "---|" * (len(shapes) + 1))
    for v in VARIANTS:
        per = [100 * np.mean(ious[(s, v)]) for s in shapes]
        print(f"| {v} | " + " | ".join(f"{x:.1f}" for x in per) + f" | {np.mean(per):.1f} |")


if __name__ == "__main__":
    main()
