"""Geometry data file: loader, validation errors naming the key, mesher, platform symmetry."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Any

import aero_reference as ref
import numpy as np
import pytest

from sim_server.aero import (
    FlowState,
    GeometryError,
    direct_coefficients,
    load_geometry,
    mesh_geometry,
)
from sim_server.aero.geometry import DEFAULT_GEOMETRY_FILE, parse_geometry
from sim_server.aero.layouts import LAYOUTS, LayoutError

DATA = Path(__file__).parents[3] / "sim_server" / "aero" / "data" / DEFAULT_GEOMETRY_FILE


@pytest.fixture(scope="module")
def doc() -> dict[str, Any]:
    return tomllib.loads(DATA.read_text())


@pytest.fixture(scope="module")
def flow() -> FlowState:
    return FlowState.from_msis()


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_packaged_geometry_matches_model(layout: str) -> None:
    g = load_geometry(layout=layout)
    assert g.A_ref_m2 == 0.03 and g.L_ref_m == 0.2
    assert g.intake_area_m2 == pytest.approx(0.01)
    assert g.intake_face == "+x"
    assert np.array_equal(g.cog_B_m, np.zeros(3))
    assert int(np.argmax(g.body_size_m)) == 0  # x_B is the long axis
    assert len(g.wings) == 2
    inner_edge_z = []
    for w in g.wings:
        sides = sorted([np.linalg.norm(w.edge1_B_m), np.linalg.norm(w.edge2_B_m)])
        assert sides == pytest.approx([0.262, 0.6])
        assert np.allclose(w.cell_normal_B, [0, -1, 0])  # n_SA,B of docs/model.md
        assert w.centre_B_m[1] == 0.0  # in the x_B-z_B plane
        sign = np.sign(w.centre_B_m[2])
        inner_edge_z.append(w.centre_B_m[2] - sign * abs(w.edge2_B_m[2]) / 2)
    if layout == "symmetric":  # one on each z face, centred on x_B = 0 (docs/model.md section 1)
        assert sorted(inner_edge_z) == pytest.approx([-0.05, 0.05])
        assert all(w.centre_B_m[0] == 0.0 for w in g.wings)
    else:  # wings_up: both stand on the +z_B face
        assert inner_edge_z == pytest.approx([0.05, 0.05])


def test_unknown_layout_names_the_known_ones() -> None:
    with pytest.raises(LayoutError, match="symmetric, wings_up"):
        load_geometry(layout="wings_down")


def test_mesh_areas_and_outward_normals() -> None:
    g = load_geometry()
    p = mesh_geometry(g, 0.02)
    sx, sy, sz = g.body_size_m
    box_area = 2 * (sx * sy + sy * sz + sx * sz)
    body = np.isin(p.part_id, [p.part_names.index("body"), p.part_names.index("intake")])
    assert p.area_m2[body].sum() == pytest.approx(box_area, rel=1e-12)
    assert p.area_m2[p.part_id == p.part_names.index("intake")].sum() == pytest.approx(0.01)
    for name in ("wing_zenith", "wing_nadir"):
        assert p.area_m2[p.part_id == p.part_names.index(name)].sum() == pytest.approx(
            2 * 0.262 * 0.6)
    # closed surfaces: Σ A n = 0; convex body about the origin: centroid · n > 0
    np.testing.assert_allclose((p.area_m2[body, None] * p.normal_B[body]).sum(0), 0,
                               atol=1e-15)
    assert np.all(np.einsum("ij,ij->i", p.centroid_B_m[body], p.normal_B[body]) > 0)
    assert p.area_m2.max() <= 0.02 ** 2 + 1e-15
    # intake panels sit on the +x face inside |y|, |z| <= 0.05
    itk = p.part_id == p.part_names.index("intake")
    assert np.allclose(p.normal_B[itk], [1, 0, 0])
    assert np.all(np.abs(p.centroid_B_m[itk, 1:]) < 0.05)


def test_thick_wing_is_a_closed_thin_box(doc: dict[str, Any]) -> None:
    d = copy.deepcopy(doc)
    d["wing"][0]["thickness_m"] = 0.002
    p = mesh_geometry(parse_geometry(d), 0.05)
    w = p.part_id == p.part_names.index("wing_zenith")
    expect = 2 * (0.262 * 0.6 + 0.262 * 0.002 + 0.6 * 0.002)
    assert p.area_m2[w].sum() == pytest.approx(expect, rel=1e-12)
    np.testing.assert_allclose((p.area_m2[w, None] * p.normal_B[w]).sum(0), 0, atol=1e-15)


def _broken(doc: dict[str, Any], path: list[str | int], value: Any) -> dict[str, Any]:
    d = copy.deepcopy(doc)
    node: Any = d
    for k in path[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


_DELETE = object()


@pytest.mark.parametrize(
    ("path", "value", "key"),
    [
        (["reference", "area_m2"], _DELETE, "reference.area_m2"),
        (["reference", "length_m"], -0.2, "reference.length_m"),
        (["body", "size_m"], [0.3, 0.2], "body.size_m"),
        (["body", "size_m"], [0.3, 0.0, 0.1], "body.size_m[1]"),
        (["body", "sise_m"], [0.3, 0.2, 0.1], "body.sise_m"),
        (["intake", "face"], "+w", "intake.face"),
        (["intake", "centre_B_m"], [0.1, 0.0, 0.0], "intake.centre_B_m"),
        (["intake", "size_m"], [0.5, 0.1], "intake.size_m"),
        (["wing", 1, "edge2_B_m"], [0.1, 0.0, 0.6], "wing[1].edge2_B_m"),
        (["wing", 0, "cell_normal_B"], [1.0, 0.0, 0.0], "wing[0].cell_normal_B"),
        (["wing", 0, "thickness_m"], "thin", "wing[0].thickness_m"),
        (["wing", 1, "name"], "wing_zenith", "wing[1].name"),
        (["mass", "cog_B_m"], [0.0, float("nan"), 0.0], "mass.cog_B_m[1]"),
        (["mesh", "panel_size_m"], 1e-5, "mesh.panel_size_m"),
    ],
)
def test_bad_geometry_names_the_key(doc: dict[str, Any], path: list[str | int], value: Any,
                                    key: str) -> None:
    with pytest.raises(GeometryError) as exc:
        parse_geometry(_broken(doc, path, value))
    assert str(exc.value).startswith(key), str(exc.value)


def test_bad_geometry_file_names_file_and_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(DATA.read_text().replace("area_m2 = 0.03", "area_m2 = -1"))
    with pytest.raises(GeometryError, match=r"bad\.toml: reference\.area_m2"):
        load_geometry(bad)
    bad.write_text("[body\nsize_m = 1")
    with pytest.raises(GeometryError, match="not valid TOML"):
        load_geometry(bad)


# ----------------------------------------------------------------------------- symmetry


def _c(p: Any, a_deg: float, b_deg: float, flow: FlowState) -> np.ndarray:
    return np.concatenate(direct_coefficients(p, math.radians(a_deg), math.radians(b_deg),
                                              flow))


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_platform_at_zero_wind_angles(flow: FlowState, layout: str) -> None:
    """No side force, lift, roll or yaw torque; pitch torque = wing shear × lever arm."""
    g = load_geometry(layout=layout)
    p = mesh_geometry(g, 0.02)
    c = _c(p, 0.0, 0.0, flow)
    scale = abs(c[0])
    assert abs(c[1]) < 1e-12 * scale and abs(c[2]) < 1e-12 * scale
    assert abs(c[3]) < 1e-12 * scale and abs(c[5]) < 1e-12 * scale
    # Edge-on wings (γ = 0 on both faces) feel only the thermal shear Σ_s w_s/(s_s√π)
    # along the flow, applied at their centroid heights z = ±0.35 m; the body is symmetric.
    w, s, _ = flow.mixture_arrays()
    shear = float(np.sum(w / (s * math.sqrt(math.pi))))
    one_wing_area = 2 * 0.262 * 0.6  # two faces
    tau_y = sum(wg.centre_B_m[2] * (-shear * one_wing_area / g.A_ref_m2) / g.L_ref_m
                for wg in g.wings)
    if layout == "symmetric":  # the two lever arms cancel (docs/model.md section 1)
        assert abs(c[4]) < 1e-12 * scale
    else:
        assert tau_y == pytest.approx(2 * 0.35 * (-shear * one_wing_area) / 0.03 / 0.2)
        assert c[4] == pytest.approx(tau_y, rel=1e-9)
    # the symmetric body alone has zero torque
    body = p.select(["body", "intake"])
    cb = _c(body, 0.0, 0.0, flow)
    assert np.max(np.abs(cb[[1, 2, 3, 4, 5]])) < 1e-12 * abs(cb[0])


def test_platform_sign_symmetries(flow: FlowState) -> None:
    """Mirror y (β → −β) and mirror x (α → 180° − α) of the x- and y-symmetric platform."""
    p = mesh_geometry(load_geometry(), 0.03)
    rng = np.random.default_rng(7)
    for _ in range(6):
        a, b = rng.uniform(-180, 180), rng.uniform(-85, 85)
        c = _c(p, a, b, flow)
        tol = 1e-10 * np.abs(c).max()
        # y → −y: F_y, τ_x, τ_z odd in β
        np.testing.assert_allclose(_c(p, a, -b, flow), c * [1, -1, 1, -1, 1, -1], atol=tol)
        # x → −x: α → π − α; F_x odd; torque (axial vector) τ_y, τ_z flip
        np.testing.assert_allclose(_c(p, 180.0 - a, b, flow), c * [-1, 1, 1, 1, -1, -1],
                                   atol=tol)


def test_rotating_the_body_rotates_the_coefficients(flow: FlowState) -> None:
    """Frame invariance, shadowing included: rotate the mesh and the flow together."""
    from sim_server.aero import Panels
    from sim_server.aero.sentman import wind_angles, wind_unit_vector

    p = mesh_geometry(load_geometry(), 0.04)
    ang = 0.7
    R = np.array([[1, 0, 0], [0, math.cos(ang), -math.sin(ang)],
                  [0, math.sin(ang), math.cos(ang)]])
    rot = Panels(
        vertices_B_m=p.vertices_B_m @ R.T, centroid_B_m=p.centroid_B_m @ R.T,
        normal_B=p.normal_B @ R.T, area_m2=p.area_m2, part_id=p.part_id,
        part_names=p.part_names, occluders_B_m=p.occluders_B_m @ R.T,
        A_ref_m2=p.A_ref_m2, L_ref_m=p.L_ref_m)
    a, b = math.radians(35.0), math.radians(20.0)
    c0 = _c(p, 35.0, 20.0, flow)
    a2, b2 = wind_angles(R @ wind_unit_vector(a, b))
    c1 = np.concatenate(direct_coefficients(rot, a2, b2, flow))
    np.testing.assert_allclose(c1[:3], R @ c0[:3], atol=1e-10 * np.abs(c0).max())
    np.testing.assert_allclose(c1[3:], R @ c0[3:], atol=1e-10 * np.abs(c0).max())


def test_default_box_against_closed_form(flow: FlowState) -> None:
    """Body alone at α = β = 0 equals its six faces' closed forms, mixture-weighted."""
    g = load_geometry()
    body = mesh_geometry(g, 0.05).select(["body", "intake"])
    C_F, _ = direct_coefficients(body, 0.0, 0.0, flow)
    w, s, vr = flow.mixture_arrays()
    sx, sy, sz = g.body_size_m
    e_V = np.array([-1.0, 0, 0])
    F = np.zeros(3)
    for wk, sk, vk in zip(w, s, vr, strict=True):
        for n, area in (((1, 0, 0), sy * sz), ((-1, 0, 0), sy * sz), ((0, 1, 0), sx * sz),
                        ((0, -1, 0), sx * sz), ((0, 0, 1), sx * sy), ((0, 0, -1), sx * sy)):
            F += wk * ref.face_force(np.array(n, dtype=float), area / g.A_ref_m2, e_V, sk, vk)
    np.testing.assert_allclose(C_F, F, rtol=1e-11, atol=1e-14)
