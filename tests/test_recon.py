"""Poisson reconstruction and mesh export."""

import numpy as np
import open3d as o3d
import pytest
import trimesh

from actexplore.recon import MESH_FORMATS, ReconstructionError, export_mesh, poisson_mesh, write_point_cloud


def touched_sphere(radius=0.03, spacing=0.002):
    """Points on a sphere about as dense as the 2 mm point map, with outward sensor directions."""
    count = int(4 * np.pi * radius**2 / spacing**2)
    golden = np.pi * (3 - np.sqrt(5))
    i = np.arange(count)
    z = 1 - 2 * (i + 0.5) / count
    r = np.sqrt(1 - z * z)
    unit = np.stack([r * np.cos(golden * i), r * np.sin(golden * i), z], axis=1)
    return radius * unit + [0, 0, 0.1], unit


def test_poisson_of_touched_sphere_is_within_2mm():
    points, outward = touched_sphere()
    mesh = poisson_mesh(points, outward)
    distances = np.abs(np.linalg.norm(mesh.vertices - [0, 0, 0.1], axis=1) - 0.03)
    assert distances.max() < 0.002
    assert mesh.area == pytest.approx(4 * np.pi * 0.03**2, rel=0.1)


def test_too_few_points_is_a_clear_error(tmp_path):
    with pytest.raises(ReconstructionError, match="too few"):
        poisson_mesh(np.random.default_rng(0).random((10, 3)), np.tile([1.0, 0, 0], (10, 1)))


@pytest.mark.parametrize("fmt", MESH_FORMATS)
def test_export_round_trip(tmp_path, fmt):
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    path = export_mesh(mesh, tmp_path / f"m.{fmt}")
    loaded = trimesh.load(path, force="mesh")
    assert loaded.area == pytest.approx(mesh.area, rel=1e-5)


def test_export_rejects_unknown_format(tmp_path):
    with pytest.raises(ValueError, match="not one of"):
        export_mesh(trimesh.creation.box(), tmp_path / "m.xyz")


@pytest.mark.parametrize("count", [0, 25])
def test_point_cloud_file(tmp_path, count):
    points = np.random.default_rng(0).random((count, 3))
    path = write_point_cloud(points, tmp_path / "c.ply")
    assert path.stat().st_size > 0
    loaded = o3d.io.read_point_cloud(str(path))
    np.testing.assert_allclose(np.asarray(loaded.points).reshape(-1, 3), points)
