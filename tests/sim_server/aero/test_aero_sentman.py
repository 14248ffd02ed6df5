"""Sentman panel model against closed forms: flat plate, sphere, box, mixtures."""

from __future__ import annotations

import itertools
import math

import aero_reference as ref  # test helper beside this file (rootdir import mode)
import numpy as np
import pytest

from sim_server.aero import FlowError, FlowState, Panels, direct_coefficients
from sim_server.aero.sentman import wind_angles, wind_unit_vector

M_O = 15.9994 * ref.AMU
V = 7750.0
T = 900.0


@pytest.fixture(scope="module")
def flow() -> FlowState:
    return FlowState.single_species(M_O, T, V, alpha_W=0.9, T_W_K=300.0)


def _plate(area: float = 1.0) -> Panels:
    """Two-sided square plate in the y-z plane (normals ±x), centred at the origin."""
    h = math.sqrt(area) / 2
    front = ref.rect_triangles(np.array([0, -h, -h]), np.array([0, 2 * h, 0]),
                               np.array([0, 0, 2 * h]))
    back = ref.rect_triangles(np.array([0, -h, -h]), np.array([0, 0, 2 * h]),
                              np.array([0, 2 * h, 0]))
    return Panels.from_triangles(np.concatenate([front, back]), A_ref_m2=area, L_ref_m=1.0)


def test_reference_closed_forms_match_quadrature() -> None:
    """The test's own closed forms agree with direct integration of the Maxwellian."""
    s = ref.speed_ratio(V, T, M_O)
    vr = ref.vr_over_V(V, M_O, 0.9, 300.0)
    for g in (-0.7, -0.1, 0.0, 0.3, 1.0):
        p_q, t_q = ref.plate_side_by_quadrature(g, s, vr)
        p_c = ref.incident_pressure(g, s) + ref.reemitted_pressure(g, s, vr)
        assert p_q == pytest.approx(p_c, rel=1e-10, abs=1e-300)
        assert t_q == pytest.approx(ref.incident_shear(g, s), rel=1e-10, abs=1e-300)


@pytest.mark.parametrize("delta_deg", [0.0, 45.0, 90.0, 12.5])
def test_flat_plate_drag_matches_closed_form(flow: FlowState, delta_deg: float) -> None:
    """Plate in the y-z plane; flow at incidence δ to its surface, in the x-z plane."""
    plate = _plate()
    # û makes the angle δ with the plate surface: û = [sin δ, 0, cos δ] → α = 90° − δ.
    alpha = math.radians(90.0 - delta_deg)
    C_F, C_tau = direct_coefficients(plate, alpha, 0.0, flow)
    e_V = -wind_unit_vector(alpha, 0.0)
    s = ref.speed_ratio(V, T, M_O)
    vr = ref.vr_over_V(V, M_O, 0.9, 300.0)
    expected = ref.plate_drag(math.radians(delta_deg), s, vr)
    assert float(C_F @ e_V) == pytest.approx(expected, rel=1e-9)
    # the centroid is the origin: no torque; no force out of the x-z plane
    assert np.max(np.abs(C_tau)) < 1e-12
    assert abs(C_F[1]) < 1e-12


def test_flat_plate_edge_on_is_pure_thermal_shear(flow: FlowState) -> None:
    """At δ = 0 the drag is 2/(s√π) and there is no lift (both sides cancel)."""
    plate = _plate()
    C_F, _ = direct_coefficients(plate, math.radians(90.0), 0.0, flow)
    s = ref.speed_ratio(V, T, M_O)
    assert -C_F[2] == pytest.approx(2.0 / (s * math.sqrt(math.pi)), rel=1e-12)
    assert abs(C_F[0]) < 1e-14


def test_sphere_converges_to_closed_form(flow: FlowState) -> None:
    s = ref.speed_ratio(V, T, M_O)
    vr = ref.vr_over_V(V, M_O, 0.9, 300.0)
    expected = ref.sphere_drag(s, vr)
    errors = []
    for level in (1, 2, 3, 4):
        sph = Panels.from_triangles(ref.icosphere(1.0, level), A_ref_m2=math.pi, L_ref_m=1.0)
        C_F, _ = direct_coefficients(sph, 0.4, -0.3, flow)
        e_V = -wind_unit_vector(0.4, -0.3)
        errors.append(abs(float(C_F @ e_V) / expected - 1.0))
        assert np.linalg.norm(np.cross(C_F, e_V)) < 2e-3 * expected  # no lift on a sphere
    assert all(b < a for a, b in itertools.pairwise(errors)), errors
    assert errors[-1] < 5e-3, errors


def test_ram_box_equals_sum_of_face_closed_forms(flow: FlowState) -> None:
    size = np.array([0.3, 0.2, 0.1])
    lo = np.array([-0.15, -0.1, 0.02])  # off-centre in z: a pitching moment
    box = Panels.from_triangles(ref.box_triangles(lo, size), A_ref_m2=0.03, L_ref_m=0.2)
    C_F, C_tau = direct_coefficients(box, 0.0, 0.0, flow)
    s = ref.speed_ratio(V, T, M_O)
    vr = ref.vr_over_V(V, M_O, 0.9, 300.0)
    e_V = np.array([-1.0, 0.0, 0.0])
    faces = [  # (outward normal, area, centroid)
        ((1, 0, 0), size[1] * size[2], lo + size * [1, 0.5, 0.5]),
        ((-1, 0, 0), size[1] * size[2], lo + size * [0, 0.5, 0.5]),
        ((0, 1, 0), size[0] * size[2], lo + size * [0.5, 1, 0.5]),
        ((0, -1, 0), size[0] * size[2], lo + size * [0.5, 0, 0.5]),
        ((0, 0, 1), size[0] * size[1], lo + size * [0.5, 0.5, 1]),
        ((0, 0, -1), size[0] * size[1], lo + size * [0.5, 0.5, 0]),
    ]
    F_exp = np.zeros(3)
    tau_exp = np.zeros(3)
    for n, area, c in faces:
        f = ref.face_force(np.array(n, dtype=float), area / 0.03, e_V, s, vr)
        F_exp += f
        tau_exp += np.cross(c / 0.2, f)
    np.testing.assert_allclose(C_F, F_exp, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(C_tau, tau_exp, rtol=1e-10, atol=1e-13)
    # drag of the front face dominates: C_D ≈ (2 + thermal) · A_front / A_ref
    assert -C_F[0] == pytest.approx(-F_exp[0], rel=1e-12)
    assert tau_exp[1] != 0.0


def test_mixture_is_density_weighted_sum(flow: FlowState) -> None:
    box = Panels.from_triangles(ref.box_triangles(np.array([-0.1, -0.1, -0.1]),
                                                  np.array([0.2, 0.3, 0.1])))
    m = np.array([M_O, 28.0134 * ref.AMU, 4.002602 * ref.AMU])
    n = np.array([1e15, 3e14, 5e12])
    mix = FlowState(V, T, ("O", "N2", "He"), n, m)
    res = np.zeros(6)
    for nk, mk in zip(n, m, strict=True):
        single = FlowState.single_species(mk, T, V)
        C_F, C_tau = direct_coefficients(box, 0.7, 0.2, single)
        res += nk * mk * np.concatenate([C_F, C_tau])
    res /= float(n @ m)
    C_F, C_tau = direct_coefficients(box, 0.7, 0.2, mix)
    np.testing.assert_allclose(np.concatenate([C_F, C_tau]), res, rtol=1e-12, atol=1e-14)
    assert mix.rho_kgm3 == pytest.approx(float(n @ m), rel=1e-15)


def test_accommodation_limits(flow: FlowState) -> None:
    """α_W = 0: re-emission speed = V/√2 (no energy loss); α_W = 1: wall temperature."""
    plate = _plate()
    s = ref.speed_ratio(V, T, M_O)
    for aw in (0.0, 1.0):
        f = FlowState.single_species(M_O, T, V, alpha_W=aw, T_W_K=300.0)
        C_F, _ = direct_coefficients(plate, 0.0, 0.0, f)
        vr = 1 / math.sqrt(2) if aw == 0 else math.sqrt(2 * ref.K_B * 300.0 / M_O) / V
        assert -C_F[0] == pytest.approx(ref.plate_drag(math.pi / 2, s, vr), rel=1e-12)


def test_wind_angle_convention_round_trip() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        a, b = rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5)
        u = 7000.0 * wind_unit_vector(a, b)
        a2, b2 = wind_angles(u)
        assert a2 == pytest.approx(a, abs=1e-12) and b2 == pytest.approx(b, abs=1e-12)
    # docs/model.md [fix]: α = atan2(u_z, u_x), β = asin(u_y/|u|)
    assert wind_angles(np.array([0.0, 0.0, 3.0]))[0] == pytest.approx(math.pi / 2)
    assert wind_angles(np.array([-1.0, 0.0, 0.0]))[0] == pytest.approx(math.pi)
    with pytest.raises(FlowError, match="non-zero"):
        wind_angles(np.zeros(3))


def test_bad_flow_state_raises() -> None:
    with pytest.raises(FlowError, match="speed_mps"):
        FlowState.single_species(M_O, T, -1.0)
    with pytest.raises(FlowError, match="alpha_W"):
        FlowState.single_species(M_O, T, V, alpha_W=1.5)
    with pytest.raises(FlowError, match="temperature_K"):
        FlowState.single_species(M_O, 0.0, V)
    with pytest.raises(FlowError, match="n_m3"):
        FlowState(V, T, ("O",), np.array([-1.0]), np.array([M_O]))
    with pytest.raises(FlowError, match="altitude_km"):
        FlowState.from_msis(altitude_km=5000.0)


def test_msis_reference_state() -> None:
    """pymsis NRLMSISE-00 at the ADBSat state: O dominates at 250 km, T ~ 860 K."""
    f = FlowState.from_msis()
    assert f.species[0] == "O" and f.n_m3[0] == max(f.n_m3)
    assert 600.0 < f.temperature_K < 1200.0
    assert 1e-11 < f.rho_kgm3 < 2e-10
    # mass density agrees with the total of the second library (nrlmsise00), if present
    nrl = pytest.importorskip("nrlmsise00")
    from datetime import datetime

    d = nrl.msise_model(datetime(2015, 1, 19), 250.0, 0.0, 0.0, 138.1, 121.7, 4.0,
                        lst=0.0)
    rho_nrl = d[0][5] * 1e3  # g/cm³ → kg/m³ (gtd7: total mass density, no anomalous O)
    rho_ours = f.rho_kgm3 - f.n_m3[-1] * f.mass_kg[-1]
    assert rho_ours == pytest.approx(rho_nrl, rel=2e-3)
