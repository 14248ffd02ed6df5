"""Self-shadowing: hidden panels contribute nothing; concave (L-shaped) bodies."""

from __future__ import annotations

import math

import aero_reference as ref
import numpy as np
import pytest

from sim_server.aero import FlowState, Panels, direct_coefficients, visible_mask
from sim_server.aero.sentman import wind_unit_vector

M_O = 15.9994 * ref.AMU
V, T = 7750.0, 900.0


@pytest.fixture(scope="module")
def flow() -> FlowState:
    return FlowState.single_species(M_O, T, V)


def _sheet(x: float, y0: float, y1: float, z0: float = 0.0, z1: float = 1.0) -> np.ndarray:
    """Two-sided rectangle at x, spanning [y0, y1] × [z0, z1] (normals ±x)."""
    p0 = np.array([x, y0, z0])
    a, b = np.array([0, y1 - y0, 0.0]), np.array([0, 0, z1 - z0])
    return np.concatenate([ref.rect_triangles(p0, a, b), ref.rect_triangles(p0, b, a)])


def _panels(tri: np.ndarray, edge: float = 0.05) -> Panels:
    return Panels.from_triangles(tri, max_edge_m=edge, A_ref_m2=1.0, L_ref_m=1.0)


def test_plate_behind_equal_plate_contributes_nothing(flow: FlowState) -> None:
    one = _panels(_sheet(0.0, 0.0, 1.0))
    two = _panels(np.concatenate([_sheet(0.0, 0.0, 1.0), _sheet(-0.5, 0.0, 1.0)]))
    c1 = np.concatenate(direct_coefficients(one, 0.0, 0.0, flow))
    c2 = np.concatenate(direct_coefficients(two, 0.0, 0.0, flow))
    # the rear plate's leeward back face carries ~exp(-s²) ≈ 1e-30: nothing
    np.testing.assert_allclose(c2[:3], c1[:3], rtol=1e-12, atol=1e-15)
    # without shadowing the rear plate doubles the drag: the test can fail
    c2_ns = direct_coefficients(two, 0.0, 0.0, flow, shadow=False)[0]
    assert c2_ns[0] == pytest.approx(2 * c1[0], rel=1e-12)


def test_half_hidden_plate_contributes_its_exposed_half(flow: FlowState) -> None:
    front = _sheet(0.0, 0.0, 1.0)
    rear = _sheet(-0.5, 0.5, 1.5)  # upper half (y > 1) exposed
    both = _panels(np.concatenate([front, rear]))
    half = _panels(np.concatenate([front, _sheet(-0.5, 1.0, 1.5)]))
    c_both = direct_coefficients(both, 0.0, 0.0, flow)[0]
    c_half = direct_coefficients(half, 0.0, 0.0, flow)[0]
    np.testing.assert_allclose(c_both, c_half, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("beta_deg", [10.0, 30.0, -20.0])
def test_oblique_shadow_fraction_matches_geometry(flow: FlowState, beta_deg: float) -> None:
    """Front plate casts its shadow shifted by d·tanβ on the rear plate (exact mask)."""
    d = 0.4
    tri = np.concatenate([_sheet(0.0, 0.0, 1.0), _sheet(-d, 0.0, 1.0)])
    pan = _panels(tri, edge=0.02)
    b = math.radians(beta_deg)
    vis = visible_mask(pan, 0.0, b)
    rear_front = (np.abs(pan.centroid_B_m[:, 0] + d) < 1e-12) & (pan.normal_B[:, 0] > 0.5)
    # the ray from (−d, y, z) along û = [cos β, sin β, 0] meets x = 0 at y + d tan β
    y_hit = pan.centroid_B_m[:, 1] + d * math.tan(b)
    expect_visible = (y_hit < 0.0) | (y_hit > 1.0)
    assert np.array_equal(vis[rear_front], expect_visible[rear_front])
    exposed = float(pan.area_m2[rear_front & vis].sum())
    assert exposed == pytest.approx(d * abs(math.tan(b)), abs=0.02)


def _l_prism(a: float) -> np.ndarray:
    """Closed L-shaped prism: A = [0,2a]×[0,a], B = [0,a]×[a,2a] in x-y, z ∈ [0, a]."""
    X, Y, Z = np.eye(3) * a
    o = np.zeros(3)
    faces = [
        ref.rect_triangles(o, X * 2, Z),             # y = 0, normal −y
        ref.rect_triangles(2 * X, Y, Z),             # x = 2a, normal +x
        ref.rect_triangles(X + Y, Z, X),             # y = a, x ∈ [a, 2a], normal +y (F1)
        ref.rect_triangles(X + Y, Y, Z),             # x = a, y ∈ [a, 2a], normal +x (F2)
        ref.rect_triangles(2 * Y, Z, X),             # y = 2a, normal +y
        ref.rect_triangles(o, Z, 2 * Y),             # x = 0, normal −x
        ref.rect_triangles(Z, 2 * X, Y),             # top of A, +z
        ref.rect_triangles(Z + Y, X, Y),             # top of B, +z
        ref.rect_triangles(o, Y, 2 * X),             # bottom of A, −z
        ref.rect_triangles(Y, Y, X),                 # bottom of B, −z
    ]
    return np.concatenate(faces)


def test_l_shape_inner_corner_is_partly_shadowed(flow: FlowState) -> None:
    a = 0.2
    pan = _panels(_l_prism(a), edge=0.008)
    # flow from −x,+y: û = [−cos 60°, sin 60°, 0] → α = 180°, β = 60°
    alpha, beta = math.pi, math.radians(60.0)
    u_hat = wind_unit_vector(alpha, beta)
    e_V = -u_hat
    C_F, C_tau = direct_coefficients(pan, alpha, beta, flow)
    vis = visible_mask(pan, alpha, beta)

    # Exact visibility of the inner face F1 (y = a, x ∈ [a, 2a], normal +y): the ray from
    # (x0, a) upstream meets the wall x = a at y = a + (x0 − a) tan 60°, which is on the
    # wall (y ≤ 2a) for x0 ≤ a (1 + 1/tan 60°).
    c = pan.centroid_B_m
    on_f1 = (np.abs(c[:, 1] - a) < 1e-12) & (pan.normal_B[:, 1] > 0.5)
    expect = c[:, 0] > a * (1 + 1 / math.tan(beta))
    assert np.array_equal(vis[on_f1], expect[on_f1])
    assert np.all(vis[~on_f1])  # no other face is hidden at this angle

    # Closed form: every exterior face at its incidence, F1 weighted by its lit fraction.
    s = ref.speed_ratio(V, T, M_O)
    vr = ref.vr_over_V(V, M_O, 0.9, 300.0)
    lit = 1.0 - 1.0 / math.tan(beta)
    F_exp = np.zeros(3)
    faces = [((0, -1, 0), 2 * a * a, 1), ((1, 0, 0), a * a, 1), ((0, 1, 0), a * a, lit),
             ((1, 0, 0), a * a, 1), ((0, 1, 0), a * a, 1), ((-1, 0, 0), 2 * a * a, 1),
             ((0, 0, 1), 3 * a * a, 1), ((0, 0, -1), 3 * a * a, 1)]
    for n, area, frac in faces:
        F_exp += ref.face_force(np.array(n, dtype=float), area * frac, e_V, s, vr)
    np.testing.assert_allclose(C_F, F_exp, rtol=0, atol=3e-3 * np.abs(F_exp).max())

    # The sum of the parts (two closed boxes, no shadowing between them) is different:
    # it counts the hidden part of F1 and the faces now inside the L.
    box_a = _panels(ref.box_triangles(np.zeros(3), np.array([2 * a, a, a])), edge=0.008)
    box_b = _panels(ref.box_triangles(np.array([0, a, 0]), np.array([a, a, a])), edge=0.008)
    parts = (direct_coefficients(box_a, alpha, beta, flow)[0]
             + direct_coefficients(box_b, alpha, beta, flow)[0])
    hidden_f1 = ref.face_force(np.array([0.0, 1, 0]), a * a * (1 - lit), e_V, s, vr)
    inner_a = ref.face_force(np.array([0.0, 1, 0]), a * a, e_V, s, vr)   # A's top, x < a
    inner_b = ref.face_force(np.array([0.0, -1, 0]), a * a, e_V, s, vr)  # B's bottom
    np.testing.assert_allclose(parts - C_F, hidden_f1 + inner_a + inner_b,
                               rtol=0, atol=3e-3 * np.abs(F_exp).max())
    assert np.linalg.norm(parts - C_F) > 0.1 * np.linalg.norm(C_F)
    assert np.all(np.isfinite(C_tau))


def test_convex_body_is_never_shadowed() -> None:
    sph = Panels.from_triangles(ref.icosphere(0.5, 2))
    rng = np.random.default_rng(1)
    for _ in range(10):
        assert visible_mask(sph, rng.uniform(-3, 3), rng.uniform(-1.5, 1.5)).all()


def test_binned_occluders_equal_brute_force(flow: FlowState) -> None:
    """The per-direction bin grid of occluders finds exactly the hits of testing all."""
    from sim_server.aero import load_geometry, mesh_geometry
    from sim_server.aero.sentman import _direct, default_grid_cells

    tri = mesh_geometry(load_geometry(), 0.03).triangles_B_m()
    pan = Panels.from_triangles(tri)  # CAD-like: every small triangle is an occluder
    assert default_grid_cells(pan.occluders_B_m.shape[0]) > 10
    rng = np.random.default_rng(2)
    n_hidden = 0
    for _ in range(8):
        u_hat = wind_unit_vector(rng.uniform(-math.pi, math.pi), rng.uniform(-1.4, 1.4))
        c_grid, vis_grid = _direct(pan, u_hat, flow, True)
        c_all, vis_all = _direct(pan, u_hat, flow, True, grid_cells=1)
        assert np.array_equal(vis_grid, vis_all)
        np.testing.assert_array_equal(c_grid, c_all)
        n_hidden += int((vis_all == 0).sum())
    assert n_hidden > 100  # the angles do cast shadows
