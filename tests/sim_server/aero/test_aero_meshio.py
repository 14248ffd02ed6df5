"""STL (ASCII and binary) and OBJ readers and writers: round trips and bad files."""

from __future__ import annotations

import struct
from pathlib import Path

import aero_reference as ref
import numpy as np
import pytest

from sim_server.aero import (
    FlowState,
    MeshFormatError,
    Panels,
    direct_coefficients,
    load_geometry,
    mesh_geometry,
    read_mesh,
    read_obj,
    read_stl,
    write_obj,
    write_stl,
)


@pytest.fixture(scope="module")
def platform_triangles() -> np.ndarray:
    return mesh_geometry(load_geometry(), 0.05).triangles_B_m()


def test_ascii_stl_round_trip_is_exact(tmp_path: Path, platform_triangles: np.ndarray) -> None:
    path = write_stl(tmp_path / "p.stl", platform_triangles, binary=False)
    assert path.read_text().startswith("solid")
    back = read_stl(path)
    assert np.array_equal(back, platform_triangles)


def test_binary_stl_round_trip_float32(tmp_path: Path, platform_triangles: np.ndarray) -> None:
    path = write_stl(tmp_path / "p.stl", platform_triangles, binary=True)
    assert path.stat().st_size == 84 + 50 * len(platform_triangles)
    back = read_mesh(path)
    np.testing.assert_allclose(back, platform_triangles, atol=1e-7)
    # an independent parse of the binary layout (header, count, 50-byte records)
    raw = path.read_bytes()
    (n,) = struct.unpack_from("<I", raw, 80)
    v = struct.unpack_from("<12f", raw, 84)
    assert n == len(platform_triangles)
    np.testing.assert_allclose(np.array(v[3:]).reshape(3, 3), platform_triangles[0], atol=1e-7)


def test_obj_round_trip_and_coefficients(tmp_path: Path, platform_triangles: np.ndarray) -> None:
    path = write_obj(tmp_path / "p.obj", platform_triangles)
    back = read_obj(path)
    assert np.array_equal(back, platform_triangles)
    # unshadowed flat faces are exact at any tessellation: quads and triangles agree
    flow = FlowState.single_species(16 * 1.66e-27, 900.0, 7750.0)
    quads = mesh_geometry(load_geometry(), 0.05)
    tris = Panels.from_triangles(back, A_ref_m2=0.03, L_ref_m=0.2)
    for a, b in ((0.3, 0.2), (-2.0, -0.7)):
        cq = np.concatenate(direct_coefficients(quads, a, b, flow, shadow=False))
        ct = np.concatenate(direct_coefficients(tris, a, b, flow, shadow=False))
        np.testing.assert_allclose(ct, cq, rtol=1e-10, atol=1e-12)


def test_obj_polygons_and_index_forms(tmp_path: Path) -> None:
    # a unit square as one quad with v/vt/vn references and a triangle with negative indices
    text = """# test
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vn 0 0 1
f 1/1/1 2/1/1 3/1/1 4/1/1
v 0 0 1
f -1 -4 -3
"""
    p = tmp_path / "q.obj"
    p.write_text(text)
    tri = read_obj(p, scale_m=0.5)
    assert tri.shape == (3, 3, 3)
    np.testing.assert_allclose(tri[0], 0.5 * np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]]))
    pan = Panels.from_triangles(tri)
    np.testing.assert_allclose(pan.normal_B[0], [0, 0, 1])
    assert pan.area_m2[:2].sum() == pytest.approx(0.25)


def test_subdivision_keeps_area_and_normals() -> None:
    tri = ref.box_triangles(np.zeros(3), np.array([0.3, 0.2, 0.1]))
    coarse = Panels.from_triangles(tri)
    fine = Panels.from_triangles(tri, max_edge_m=0.02)
    assert fine.n_panels > 50 * coarse.n_panels
    assert fine.area_m2.sum() == pytest.approx(coarse.area_m2.sum(), rel=1e-12)
    edges = np.linalg.norm(fine.vertices_B_m[:, :3] - np.roll(fine.vertices_B_m[:, :3], 1, 1),
                           axis=2)
    assert edges.max() <= 0.02 + 1e-12
    assert np.array_equal(fine.occluders_B_m, coarse.occluders_B_m)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"solid x\n facet normal 0 0 1\n outer loop\n vertex 0 0\n", "3 coordinates"),
        (b"solid x\n vertex 0 0 0\n vertex 1 0 0\n", "multiple of 3"),
        (b"solid x\n vertex 0 0 zero\n vertex 1 0 0\n vertex 1 1 0\n", "bad number"),
        (b"hello", "must start with 'solid'"),
        (b"\xff" * 120, "neither a binary STL"),
    ],
)
def test_bad_stl_raises(tmp_path: Path, content: bytes, match: str) -> None:
    p = tmp_path / "bad.stl"
    p.write_bytes(content)
    with pytest.raises(MeshFormatError, match=match):
        read_stl(p)


def test_bad_obj_and_unknown_format(tmp_path: Path) -> None:
    p = tmp_path / "bad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nf 1 2 5\n")
    with pytest.raises(MeshFormatError, match="out of range"):
        read_obj(p)
    p.write_text("v 0 0 0\n")
    with pytest.raises(MeshFormatError, match="no faces"):
        read_obj(p)
    with pytest.raises(MeshFormatError, match="unknown mesh format"):
        read_mesh(tmp_path / "x.ply")
