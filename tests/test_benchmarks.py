"""The benchmark scripts the docs judge candidates with: the paired comparison and the reachable-surface estimate."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from actexplore.evaluate import _write_rows, mean_ci

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _results(out: Path, policy: str, ious: dict[tuple[str, int], float]) -> Path:
    """`out`/results.csv as `actexplore evaluate` writes it, one episode per (object, seed): final IoU."""
    out.mkdir()
    _write_rows([dict(object=obj, policy=policy, seed=seed, iou=iou, chamfer_cm=0.1, steps_to_90=None, steps=100, wall_s=1.0)
                 for (obj, seed), iou in ious.items()], out)
    return out / "results.csv"


def _paired(*paths: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(BENCHMARKS / "paired.py"), *map(str, paths)], capture_output=True, text=True)


def test_paired_compares_only_the_shared_episodes(tmp_path):
    base = _results(tmp_path / "base", "a", {("cube", 0): 0.80, ("cube", 1): 0.90, ("sphere", 0): 0.70, ("sphere", 9): 0.10})
    cand = _results(tmp_path / "cand", "b", {("cube", 0): 0.85, ("cube", 1): 0.88, ("sphere", 0): 0.90, ("cube", 7): 1.0})
    done = _paired(base, cand)
    assert done.returncode == 0, done.stderr
    gain, half = mean_ci([5.0, -2.0, 20.0])
    assert "baseline: cube 85.0 | sphere 70.0 | mean 80.0" in done.stdout
    assert "candidate: cube 86.5 | sphere 90.0 | mean 87.7" in done.stdout
    assert f"{gain:+.2f} ± {half:.2f} IoU points per episode over 3 episodes, 2 better / 1 worse" in done.stdout


def test_paired_names_a_missing_file_and_runs_with_nothing_in_common(tmp_path):
    base = _results(tmp_path / "base", "a", {("cube", 0): 0.8})
    other = _results(tmp_path / "other", "b", {("cube", 1): 0.9})
    missing = _paired(base, tmp_path / "nope.csv")
    assert missing.returncode != 0 and "nope.csv" in missing.stderr
    apart = _paired(base, other)
    assert apart.returncode != 0 and "share no episode" in apart.stderr


def test_reachable_finds_every_point_of_a_sphere():
    reachable = _script("reachable")
    [(name, label, found, tried)] = reachable.reachable_rows(("sphere", 12, 200, 0, None, 0, 0))
    assert (name, label, tried) == ("sphere", "all points", 12)
    assert found == tried


def test_wilson_interval_brackets_the_share():
    reachable = _script("reachable")
    low, high = reachable.wilson_interval(10, 10)
    assert low == pytest.approx(0.7225, abs=1e-3) and high == pytest.approx(1.0)
    low, high = reachable.wilson_interval(5, 10)
    assert low < 0.5 < high and low + high == pytest.approx(1.0)
