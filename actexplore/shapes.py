"""Procedural training shapes beyond the paper's sphere and cube, as placed ObjectSpecs.

Every shape is a closed trimesh in metres with its bounding-box centre at (0, 0, 0.10) m,
like the catalog's objects. They are meant for training only: evaluation uses unseen YCB objects.
"""

from __future__ import annotations

from typing import Callable

import trimesh

from actexplore.objects import OBJECT_CENTRE, ObjectSpec


def _ellipsoid() -> trimesh.Trimesh:
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    mesh.apply_scale((0.045, 0.025, 0.035))
    return mesh


def _torus() -> trimesh.Trimesh:
    mesh = trimesh.creation.torus(major_radius=0.035, minor_radius=0.012, major_sections=48, minor_sections=24)
    return mesh


SHAPES: dict[str, Callable[[], trimesh.Trimesh]] = {
    "cylinder": lambda: trimesh.creation.cylinder(radius=0.035, height=0.10, sections=64),
    "capsule": lambda: trimesh.creation.capsule(height=0.06, radius=0.02, count=(32, 32)),
    "ellipsoid": _ellipsoid,
    "plate": lambda: trimesh.creation.box(extents=(0.08, 0.015, 0.06)),
    "torus": _torus,
}


def shape(name: str) -> ObjectSpec:
    """A procedural shape by name, placed at OBJECT_CENTRE."""
    if name not in SHAPES:
        raise ValueError(f"unknown procedural shape {name!r}; shapes are {', '.join(SHAPES)}")
    mesh = SHAPES[name]()
    mesh.apply_translation(OBJECT_CENTRE - mesh.bounds.mean(axis=0))
    return ObjectSpec(name, "primitive", mesh)


def resolve_objects(names: list[str]) -> list:
    """Env `object` entries for names: procedural shapes become ObjectSpecs, others stay catalog names."""
    return [shape(n) if n in SHAPES else n for n in names]


__all__ = ["SHAPES", "resolve_objects", "shape"]
