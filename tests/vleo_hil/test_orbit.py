"""Tests of vleo_hil.gnc.orbit against textbook examples, round trips and definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vleo_hil.gnc import orbit, quat

MU_KM = 398600.4418  # km^3/s^2
DEG = math.pi / 180.0


def test_curtis_example_4_3() -> None:
    # Curtis, Orbital Mechanics for Engineering Students, Example 4.3 (mu = 398600 km^3/s^2):
    # h = 58310 km^2/s, i = 153.2 deg, RAAN = 255.3 deg, e = 0.1712, argp = 20.07 deg,
    # theta = 28.45 deg, a = 8788 km.
    r = np.array([-6045.0, -3490.0, 2500.0]) * 1e3
    v = np.array([-3.457, 6.618, 2.533]) * 1e3
    el = orbit.elements_from_state(r, v, mu=398600e9)
    assert el.a_m / 1e3 == pytest.approx(8788, abs=1.0)
    assert el.e == pytest.approx(0.1712, abs=1e-4)
    assert el.i_rad / DEG == pytest.approx(153.2, abs=0.05)
    assert el.raan_rad / DEG == pytest.approx(255.3, abs=0.05)
    assert el.argp_rad / DEG == pytest.approx(20.07, abs=0.01)
    assert el.nu_rad / DEG == pytest.approx(28.45, abs=0.01)
    assert float(np.linalg.norm(np.cross(r, v))) / 1e6 == pytest.approx(58310, abs=5)


def test_vallado_example_2_5() -> None:
    # Vallado, Fundamentals of Astrodynamics and Applications, Example 2-5 (RV2COE):
    # p = 11067.790 km, a = 36127.343 km, e = 0.832853, i = 87.870 deg,
    # RAAN = 227.898 deg, argp = 53.38 deg, nu = 92.335 deg.
    r = np.array([6524.834, 6862.875, 6448.296]) * 1e3
    v = np.array([4.901327, 5.533756, -1.976341]) * 1e3
    el = orbit.elements_from_state(r, v, mu=MU_KM * 1e9)
    assert el.a_m / 1e3 == pytest.approx(36127.343, abs=0.05)
    assert el.a_m * (1 - el.e**2) / 1e3 == pytest.approx(11067.790, abs=0.01)
    assert el.e == pytest.approx(0.832853, abs=2e-6)
    assert el.i_rad / DEG == pytest.approx(87.870, abs=2e-3)
    assert el.raan_rad / DEG == pytest.approx(227.898, abs=2e-3)
    assert el.argp_rad / DEG == pytest.approx(53.38, abs=0.01)
    assert el.nu_rad / DEG == pytest.approx(92.335, abs=2e-3)
    assert el.arglat_rad == pytest.approx(el.argp_rad + el.nu_rad, abs=1e-12)


@pytest.mark.parametrize(
    ("a_km", "e", "i_deg", "raan_deg", "argp_deg", "nu_deg"),
    [
        (6621.0, 0.0, 96.5, 296.4, 0.0, 0.0),
        (6621.0, 1e-13, 96.5, 296.4, 0.0, 123.0),
        (7000.0, 0.01, 0.0, 0.0, 40.0, 300.0),
        (7000.0, 0.0, 0.0, 0.0, 0.0, 77.0),
        (8000.0, 0.2, 180.0, 0.0, 10.0, 200.0),
        (26600.0, 0.74, 63.4, 12.0, 270.0, 359.0),
    ],
)
def test_round_trip(
    a_km: float, e: float, i_deg: float, raan_deg: float, argp_deg: float, nu_deg: float
) -> None:
    u = (argp_deg + nu_deg) * DEG
    el0 = orbit.OrbitalElements(a_km * 1e3, e, i_deg * DEG, raan_deg * DEG, argp_deg * DEG,
                                nu_deg * DEG, u)
    r, v = orbit.state_from_elements(el0)
    # the state is the Keplerian one: vis-viva and angular momentum
    rn = np.linalg.norm(r)
    assert float(v @ v) == pytest.approx(orbit.MU_EARTH_m3ps2 * (2 / rn - 1 / el0.a_m), rel=1e-12)
    el = orbit.elements_from_state(r, v)
    r2, v2 = orbit.state_from_elements(el)
    np.testing.assert_allclose(r2, r, rtol=0, atol=1e-6)
    np.testing.assert_allclose(v2, v, rtol=0, atol=1e-9)
    assert el.a_m == pytest.approx(el0.a_m, rel=1e-12)
    assert el.e == pytest.approx(e, abs=1e-12)
    assert el.i_rad == pytest.approx(el0.i_rad, abs=1e-9)
    # the argument of latitude survives even where argp/RAAN are undefined
    if 0 < i_deg < 180:
        d = (el.arglat_rad - u + math.pi) % (2 * math.pi) - math.pi
        assert abs(d) < 1e-9


def test_near_circular_arglat_continuous() -> None:
    # on a circular orbit argp is 0 and nu = arglat; both advance smoothly with time
    el0 = orbit.OrbitalElements(6621e3, 0.0, 96.5 * DEG, 296.4 * DEG, 0.0, 0.3, 0.3)
    r, v = orbit.state_from_elements(el0)
    el = orbit.elements_from_state(r, v)
    assert el.e < 1e-12
    assert el.argp_rad == 0.0
    assert el.nu_rad == pytest.approx(0.3, abs=1e-9)


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="bound"):
        orbit.elements_from_state(np.array([7e6, 0, 0]), np.array([0, 20e3, 0]))
    with pytest.raises(ValueError, match="rectilinear"):
        orbit.elements_from_state(np.array([7e6, 0, 0]), np.array([10.0, 0, 0]))
    with pytest.raises(ValueError, match="3-vector"):
        orbit.elements_from_state(np.array([7e6, 0]), np.array([0, 7e3, 0]))
    with pytest.raises(ValueError, match="eccentricity"):
        orbit.state_from_elements(orbit.OrbitalElements(7e6, 1.2, 0, 0, 0, 0, 0))


def _j2_rhs(t: float, y: np.ndarray) -> np.ndarray:
    # independent J2 acceleration from the gradient of U = -mu J2 R^2 P2(sin phi)/r^3
    mu, J2, R = orbit.MU_EARTH_m3ps2, orbit.J2_EARTH, orbit.R_EARTH_m
    r = y[:3]
    rn = np.linalg.norm(r)
    z2 = (r[2] / rn) ** 2
    k = 1.5 * J2 * mu * R**2 / rn**5
    a = -mu * r / rn**3 - k * np.array([r[0] * (1 - 5 * z2), r[1] * (1 - 5 * z2),
                                        r[2] * (3 - 5 * z2)])
    return np.concatenate((y[3:], a))


def test_mean_sma_removes_short_period() -> None:
    # numerically integrated J2 orbit (SSO at 250 km): osculating a swings by ~20 km
    # twice per orbit; the first-order mean a must be flat to a small fraction of that.
    el0 = orbit.OrbitalElements(6621e3, 0.0, 96.5 * DEG, 296.4 * DEG, 0.0, 0.0, 0.0)
    r0, v0 = orbit.state_from_elements(el0)
    period = 2 * math.pi * math.sqrt(el0.a_m**3 / orbit.MU_EARTH_m3ps2)
    ts = np.linspace(0, period, 181)
    sol = solve_ivp(_j2_rhs, (0, period), np.concatenate((r0, v0)), t_eval=ts,
                    rtol=1e-12, atol=1e-6, method="DOP853")
    a_osc = np.array([orbit.elements_from_state(y[:3], y[3:]).a_m for y in sol.y.T])
    a_mean = np.array([orbit.mean_semi_major_axis(y[:3], y[3:]) for y in sol.y.T])
    swing_osc = np.ptp(a_osc)
    swing_mean = np.ptp(a_mean)
    # amplitude of the cos 2u term: 3/2 J2 R^2/a sin^2 i -> ~20 km peak to peak
    expected = 3 * orbit.J2_EARTH * orbit.R_EARTH_m**2 / el0.a_m * math.sin(el0.i_rad) ** 2
    assert swing_osc == pytest.approx(expected, rel=0.05)
    assert swing_mean < 0.01 * swing_osc


def test_vnb_definition_and_orthonormality() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        r = rng.normal(size=3) * 7e6
        v = rng.normal(size=3) * 7e3
        C = orbit.C_ECI2VNB(r, v)
        np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(C) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(C[0], v / np.linalg.norm(v), atol=1e-15)
        h = np.cross(r, v)
        np.testing.assert_allclose(C[1], h / np.linalg.norm(h), atol=1e-15)
        # v_VNB = C v_ECI: velocity along +x, position has no y component
        np.testing.assert_allclose(C @ v, np.array([float(np.linalg.norm(v)), 0.0, 0.0]), atol=1e-9)
        assert abs((C @ r)[1]) < 1e-6
        q = orbit.q_ECI2VNB(r, v)
        np.testing.assert_allclose(quat.to_dcm(q), C, atol=1e-14)


def test_vnb_z_is_zenith_on_circular_orbit() -> None:
    el0 = orbit.OrbitalElements(6621e3, 0.0, 96.5 * DEG, 296.4 * DEG, 0.0, 1.0, 1.0)
    r, v = orbit.state_from_elements(el0)
    C = orbit.C_ECI2VNB(r, v)
    np.testing.assert_allclose(C[2], r / np.linalg.norm(r), atol=1e-12)


def test_omega_vnb_matches_finite_difference_of_frame() -> None:
    # propagate a J2 orbit and differentiate C_VN numerically: [ω×] = -C^T Ċ (in ECI)
    el0 = orbit.OrbitalElements(6621e3, 0.02, 96.5 * DEG, 296.4 * DEG, 1.0, 0.5, 1.5)
    r0, v0 = orbit.state_from_elements(el0)
    dt = 0.5
    sol = solve_ivp(_j2_rhs, (0, 2 * dt), np.concatenate((r0, v0)), t_eval=[0, dt, 2 * dt],
                    rtol=1e-13, atol=1e-8, method="DOP853")
    Cs = [orbit.C_ECI2VNB(y[:3], y[3:]) for y in sol.y.T]
    Cdot = (Cs[2] - Cs[0]) / (2 * dt)
    # rows of C are axes e_i(t); ė_i = ω × e_i  ->  Ċ^T = [ω×] C^T
    W = Cdot.T @ Cs[1]
    w_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
    y1 = sol.y[:, 1]
    a1 = _j2_rhs(0, y1)[3:]
    w = orbit.omega_VN_ECI(y1[:3], y1[3:], a1)
    np.testing.assert_allclose(w, w_fd, rtol=0, atol=1e-10)
    # circular two-body: ω = n ŷ
    el1 = orbit.OrbitalElements(6621e3, 0.0, 0.3, 0.2, 0.0, 0.1, 0.1)
    r1, v1 = orbit.state_from_elements(el1)
    n = math.sqrt(orbit.MU_EARTH_m3ps2 / 6621e3**3)
    np.testing.assert_allclose(orbit.omega_VN_ECI(r1, v1), n * orbit.C_ECI2VNB(r1, v1)[1],
                               atol=1e-15)


def test_attitude_error_zero_when_body_on_vnb() -> None:
    el0 = orbit.OrbitalElements(6621e3, 0.0, 96.5 * DEG, 296.4 * DEG, 0.0, 2.0, 2.0)
    r, v = orbit.state_from_elements(el0)
    q_b = orbit.q_ECI2VNB(r, v)
    w_vn_b = quat.to_dcm(q_b) @ orbit.omega_VN_ECI(r, v)
    q_err, w_err = orbit.attitude_error(q_b, w_vn_b, r, v)
    np.testing.assert_allclose(q_err, quat.IDENTITY, atol=1e-14)
    np.testing.assert_allclose(w_err, 0, atol=1e-18)
    # a 10 deg roll relative to VNB is reported as such
    q_b2 = quat.multiply(q_b, quat.from_axis_angle(np.array([1.0, 0, 0]), 10 * DEG))
    q_err2, _ = orbit.attitude_error(q_b2, w_vn_b, r, v)
    assert quat.angle_rad(q_err2) == pytest.approx(10 * DEG, abs=1e-12)
    assert abs(q_err2[1]) == pytest.approx(math.sin(5 * DEG), abs=1e-12)


@pytest.mark.parametrize(("i_deg", "e0"), [(96.5, 0.0), (96.5, 0.002), (51.6, 0.001)])
def test_mean_eccentricity_vector_removes_short_period(i_deg: float, e0: float) -> None:
    # J2 numerical integration over one orbit: the osculating (e cos ω, e sin ω) swing by
    # ~2-4e-3; the mean components must be flat to about 1 % of that
    el0 = orbit.OrbitalElements(6621e3, e0, i_deg * DEG, 296.4 * DEG, 0.7, 0.0, 0.7)
    r0, v0 = orbit.state_from_elements(el0)
    period = 2 * math.pi * math.sqrt(el0.a_m**3 / orbit.MU_EARTH_m3ps2)
    sol = solve_ivp(_j2_rhs, (0, period), np.concatenate((r0, v0)),
                    t_eval=np.linspace(0, period, 181), rtol=1e-10, atol=1e-4,
                    method="DOP853")
    osc, mean = [], []
    for y in sol.y.T:
        el = orbit.elements_from_state(y[:3], y[3:])
        osc.append((el.e * math.cos(el.argp_rad), el.e * math.sin(el.argp_rad)))
        mean.append(orbit.mean_eccentricity_vector(y[:3], y[3:]))
    osc_a, mean_a = np.array(osc), np.array(mean)
    for j in range(2):
        assert np.ptp(osc_a[:, j]) > 1e-3
        assert np.ptp(mean_a[:, j]) < 0.012 * np.ptp(osc_a[:, j])
