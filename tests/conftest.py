"""Shared fixtures: the objects directory is ../shared/objects unless ACTEXPLORE_OBJECTS says otherwise."""

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("ACTEXPLORE_OBJECTS", str(REPO.parent / "shared" / "objects"))
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="session")
def objects_dir() -> Path:
    path = Path(os.environ["ACTEXPLORE_OBJECTS"])
    if not (path / "ycb" / "banana" / "mesh.obj").is_file():
        pytest.fail(f"YCB objects not found in {path}; set ACTEXPLORE_OBJECTS")
    return path
