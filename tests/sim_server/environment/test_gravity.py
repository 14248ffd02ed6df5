"""EGM2008 gravity vs an independent direct summation, the J2 closed form, the numerical
gradient of the potential, and the Jacobi integral of a rotating-frame propagation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.special import assoc_legendre_p_all, gammaln, lpmv

from sim_server.environment.gravity import GravityModel, load_gfc, recursion_coefficients
from vleo_hil.gnc.frames import OMEGA_EARTH_radps


def _legendre_table(N: int, x: float, method: str) -> tuple[np.ndarray, np.ndarray]:
    """Geodesy-normalised P̄_nm(x) and dP̄_nm/dx, n, m <= N, from scipy (not the module).

    ``lpmv``: unnormalised functions (Condon-Shortley phase removed), log-gamma
    normalisation, derivative from (x²−1) dP_n^m/dx = n x P_n^m − (n+m) P_{n−1}^m (overflows
    internally above degree ~80). ``all``: scipy.special.assoc_legendre_p_all with its own
    orthonormal normalisation and derivative, rescaled by (−1)^m √(2(2−δ_m0)).
    """
    P = np.zeros((N + 1, N + 1))
    dP = np.zeros((N + 1, N + 1))
    if method == "all":
        p, dp = assoc_legendre_p_all(N, N, x, norm=True, diff_n=1)
        m = np.arange(N + 1)
        f = (-1.0) ** m * np.sqrt(2.0 * np.where(m == 0, 1.0, 2.0))
        return np.tril(p[:, : N + 1] * f), np.tril(dp[:, : N + 1] * f)
    for n in range(N + 1):
        m = np.arange(n + 1)
        norm = np.sqrt(np.where(m == 0, 1.0, 2.0) * (2 * n + 1)
                       * np.exp(gammaln(n - m + 1) - gammaln(n + m + 1)))
        sign = (-1.0) ** m
        Pn = sign * lpmv(m, n, x)
        Pn1 = sign * lpmv(m, n - 1, x) if n >= 1 else np.zeros_like(Pn)
        P[n, : n + 1] = norm * Pn
        dP[n, : n + 1] = norm * (n * x * Pn - (n + m) * Pn1) / (x * x - 1.0)
    return P, dP


def _direct_sum(r_ECEF_m: np.ndarray, N: int, M: int, method: str
                ) -> tuple[float, np.ndarray]:
    """Potential and acceleration by direct summation in spherical coordinates."""
    gm = load_gfc(max_degree=N)
    x, y, z = r_ECEF_m
    r = math.sqrt(x * x + y * y + z * z)
    phi = math.asin(z / r)
    lam = math.atan2(y, x)
    sp, cp = math.sin(phi), math.cos(phi)
    Ptab, dPtab = _legendre_table(N, sp, method)
    V = dVdr = dVdphi = dVdlam = 0.0
    for n in range(N + 1):
        m = np.arange(min(n, M) + 1)
        Pbar = Ptab[n, m]
        dPbar_dphi = dPtab[n, m] * cp
        cm, sm = np.cos(m * lam), np.sin(m * lam)
        Cn, Sn = gm.C[n, m], gm.S[n, m]
        q = Cn * cm + Sn * sm
        dq = m * (Sn * cm - Cn * sm)
        rho_n = (gm.R_m / r) ** n
        V += rho_n * float(np.sum(Pbar * q))
        dVdr += -(n + 1) * rho_n * float(np.sum(Pbar * q))
        dVdphi += rho_n * float(np.sum(dPbar_dphi * q))
        dVdlam += rho_n * float(np.sum(Pbar * dq))
    k = gm.GM_m3ps2 / r
    V, dVdr, dVdphi, dVdlam = k * V, k * dVdr / r, k * dVdphi, k * dVdlam
    cl, sl = math.cos(lam), math.sin(lam)
    e_r = np.array([cp * cl, cp * sl, sp])
    e_phi = np.array([-sp * cl, -sp * sl, cp])
    e_lam = np.array([-sl, cl, 0.0])
    a = dVdr * e_r + dVdphi / r * e_phi + dVdlam / (r * cp) * e_lam
    return V, a


def _random_points(rng: np.random.Generator, n: int, lat_max_deg: float) -> np.ndarray:
    pts = []
    for _ in range(n):
        rr = 6378136.3 + rng.uniform(150e3, 1000e3)
        lat = math.radians(rng.uniform(-lat_max_deg, lat_max_deg))
        lon = rng.uniform(-math.pi, math.pi)
        pts.append(rr * np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon),
                                  math.sin(lat)]))
    return np.array(pts)


@pytest.mark.parametrize(("N", "M", "lat_max", "method"),
                         [(30, 30, 89.0, "lpmv"), (30, 12, 80.0, "lpmv"), (20, 0, 89.0, "lpmv"),
                          (60, 60, 89.0, "all"),
                          (120, 120, 50.0, "all")])
def test_against_direct_summation(N: int, M: int, lat_max: float, method: str) -> None:
    g = GravityModel.from_settings("egm2008", degree=N, order=M)
    point = GravityModel.from_settings("point")
    rng = np.random.default_rng(N + M)
    for r in _random_points(rng, 6 if N == 120 else 12, lat_max):
        V_ref, a_ref = _direct_sum(r, N, M, method)
        V, a = g.potential_and_acceleration_ECEF(r)
        assert pytest.approx(V_ref, rel=1e-12) == V
        np.testing.assert_allclose(a, a_ref, rtol=0, atol=1e-12 * float(np.linalg.norm(a_ref)))
        # the non-central part alone, to 1e-9 of itself
        da_ref = a_ref - point.acceleration_ECEF(r)
        da = a - point.acceleration_ECEF(r)
        np.testing.assert_allclose(da, da_ref, rtol=0, atol=1e-9 * float(np.linalg.norm(da_ref)))


def test_j2_closed_form() -> None:
    g = GravityModel.from_settings("j2")
    mu, R, J2 = g.GM_m3ps2, g.R_m, g.J2
    assert pytest.approx(1.0826e-3, rel=1e-3) == J2
    rng = np.random.default_rng(5)
    for r in _random_points(rng, 20, 90.0):
        x, y, z = r
        rn = np.linalg.norm(r)
        k = 1.5 * J2 * mu * R**2 / rn**5
        f = 5 * z * z / rn**2
        a_ref = -mu * r / rn**3 + k * np.array([x * (f - 1), y * (f - 1), z * (f - 3)])
        np.testing.assert_allclose(g.acceleration_ECEF(r), a_ref, rtol=0, atol=1e-13 * 10)
        V_ref = mu / rn * (1 - J2 * (R / rn) ** 2 * 0.5 * (3 * z * z / rn**2 - 1))
        assert g.potential(r) == pytest.approx(V_ref, rel=1e-14)


def test_acceleration_is_gradient_of_potential_including_poles() -> None:
    g = GravityModel.from_settings("egm2008", degree=120, order=120)
    rng = np.random.default_rng(7)
    pts = list(_random_points(rng, 8, 90.0))
    pts += [np.array([0.0, 0.0, 6.6e6]), np.array([1e-3, -2e-3, -6.7e6]),
            np.array([30.0, 40.0, 6.65e6])]
    h = 2.0
    for r in pts:
        a = g.acceleration_ECEF(r)
        assert np.all(np.isfinite(a))
        num = np.array([(g.potential(r + h * e) - g.potential(r - h * e)) / (2 * h)
                        for e in np.eye(3)])
        np.testing.assert_allclose(a, num, rtol=0, atol=2e-8 * float(np.linalg.norm(a)))
    # continuity across the pole: a point 1 mm off the axis matches the on-axis value
    np.testing.assert_allclose(g.acceleration_ECEF(np.array([1e-3, 0.0, 6.6e6])),
                               g.acceleration_ECEF(np.array([0.0, 0.0, 6.6e6])),
                               rtol=0, atol=1e-8)


def test_recursion_reproduces_closed_form_low_degree() -> None:
    # P̃_20 = √5 (3u²−1)/2, P̃_21 = √15 u, P̃_22 = √15/2, from the recursion coefficients
    a, b, seed, _ = recursion_coefficients(3)
    u = 0.37
    p10 = a[1, 0] * u * seed[0]
    p20 = a[2, 0] * u * p10 - b[2, 0] * seed[0]
    p21 = a[2, 1] * u * seed[1]
    assert p20 == pytest.approx(math.sqrt(5) * (3 * u * u - 1) / 2, rel=1e-14)
    assert p21 == pytest.approx(math.sqrt(15) * u, rel=1e-14)
    assert seed[2] == pytest.approx(math.sqrt(15) / 2, rel=1e-14)


def test_bad_input_raises() -> None:
    with pytest.raises(ValueError, match="kind"):
        GravityModel.from_settings("egm96")
    with pytest.raises(ValueError, match="degree"):
        GravityModel.from_settings("egm2008", degree=121, order=0)
    with pytest.raises(ValueError, match="order"):
        GravityModel.from_settings("egm2008", degree=10, order=11)
    g = GravityModel.from_settings("egm2008", degree=4, order=4)
    with pytest.raises(ValueError, match="inside the Earth"):
        g.acceleration_ECEF(np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        g.acceleration_ECEF(np.ones(2))


def _jacobi_drift(duration_s: float, N: int) -> float:
    """Relative drift of the Jacobi integral of a propagation in the rotating frame."""
    g = GravityModel.from_settings("egm2008", degree=N, order=N)
    w = np.array([0.0, 0.0, OMEGA_EARTH_radps])
    r0 = np.array([6628e3, 0.0, 0.0])
    # inertial circular speed, inclined 96.5 deg, minus the frame velocity
    vc = math.sqrt(g.GM_m3ps2 / 6628e3)
    inc = math.radians(96.5)
    v0 = np.array([0.0, vc * math.cos(inc), vc * math.sin(inc)]) - np.cross(w, r0)

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        r, v = y[:3], y[3:]
        acc = g.acceleration_ECEF(r) - 2 * np.cross(w, v) - np.cross(w, np.cross(w, r))
        return np.concatenate([v, acc])

    def jacobi(y: np.ndarray) -> float:
        r, v = y[:3], y[3:]
        return 0.5 * v @ v - 0.5 * np.sum(np.cross(w, r) ** 2) - g.potential(r)

    sol = solve_ivp(rhs, (0.0, duration_s), np.concatenate([r0, v0]), method="DOP853",
                    rtol=1e-13, atol=1e-9, max_step=20.0)
    assert sol.success
    J = np.array([jacobi(sol.y[:, k]) for k in range(sol.y.shape[1])])
    return float(np.max(np.abs(J - J[0])) / abs(J[0]))


def test_jacobi_integral_short() -> None:
    assert _jacobi_drift(2 * 5400.0, 120) < 1e-11


@pytest.mark.slow
def test_jacobi_integral_one_day_120x120() -> None:
    assert _jacobi_drift(86400.0, 120) < 1e-9
