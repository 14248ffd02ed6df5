"""Integrators against closed forms: Kepler two-body motion and a linear oscillator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_server.dynamics.integrators import dop853, propagate_orbit, rk4_step

MU = 3.986004415e14


def kepler_fg(
    r0: np.ndarray, v0: np.ndarray, dt: float, mu: float = MU
) -> tuple[np.ndarray, np.ndarray]:
    """Two-body state after dt by Lagrange f and g in the eccentric-anomaly difference."""
    r0n = np.linalg.norm(r0)
    a = 1.0 / (2.0 / r0n - v0 @ v0 / mu)
    n = math.sqrt(mu / a**3)
    sig0 = r0 @ v0 / math.sqrt(mu)
    dM = math.remainder(n * dt, 2.0 * math.pi)
    dE = dM
    for _ in range(50):
        g = dE + sig0 / math.sqrt(a) * (1 - math.cos(dE)) - (1 - r0n / a) * math.sin(dE) - dM
        dg = 1 + sig0 / math.sqrt(a) * math.sin(dE) - (1 - r0n / a) * math.cos(dE)
        step = g / dg
        dE -= step
        if abs(step) < 1e-15:
            break
    r = a + (r0n - a) * math.cos(dE) + sig0 * math.sqrt(a) * math.sin(dE)
    f = 1 - a / r0n * (1 - math.cos(dE))
    gg = dt - math.sqrt(a**3 / mu) * (dE - math.sin(dE)) - (n * dt - dM) / n
    fd = -math.sqrt(mu * a) / (r * r0n) * math.sin(dE)
    gd = 1 - a / r * (1 - math.cos(dE))
    return f * r0 + gg * v0, fd * r0 + gd * v0


def _initial_orbit(e: float) -> tuple[np.ndarray, np.ndarray, float]:
    a = 6621.0e3
    rp = a * (1 - e)
    vp = math.sqrt(MU * (1 + e) / rp)
    inc = math.radians(96.5)
    r0 = np.array([rp, 0.0, 0.0])
    v0 = vp * np.array([0.0, math.cos(inc), math.sin(inc)])
    return r0, v0, 2 * math.pi * math.sqrt(a**3 / MU)


def test_kepler_reference_closes_one_period() -> None:
    r0, v0, T = _initial_orbit(0.01)
    r, _v = kepler_fg(r0, v0, T)
    assert np.linalg.norm(r - r0) < 1e-6
    r_half, _ = kepler_fg(r0, v0, T / 2)
    assert np.linalg.norm(r_half) == pytest.approx(6621.0e3 * 1.01, rel=1e-12)


@pytest.mark.parametrize("e", [0.0, 0.01])
def test_two_body_ten_orbits_within_1cm(e: float) -> None:
    r0, v0, T = _initial_orbit(e)
    t_out = np.linspace(0.0, 10 * T, 41)[1:]
    r, v, stats = propagate_orbit(
        lambda t, r, v: -MU * r / np.linalg.norm(r) ** 3, 0.0, r0, v0, t_out, rtol=1e-13,
        atol_m=1e-7,
    )
    err = max(np.linalg.norm(r[i] - kepler_fg(r0, v0, t)[0]) for i, t in enumerate(t_out))
    verr = max(np.linalg.norm(v[i] - kepler_fg(r0, v0, t)[1]) for i, t in enumerate(t_out))
    assert err < 0.01, f"max position error {err} m"
    assert verr < 1e-5
    assert stats.n_accepted < 20000


def test_dop853_accuracy_on_oscillator() -> None:
    """Harmonic oscillator over 10 rad against cos/sin at tight tolerance."""
    def f(t: float, x: np.ndarray) -> np.ndarray:
        return np.array([x[1], -x[0]])

    out, _ = dop853(f, 0.0, np.array([1.0, 0.0]), np.array([10.0]), rtol=1e-13, atol=1e-13)
    assert abs(out[0, 0] - math.cos(10.0)) < 1e-11
    assert abs(out[0, 1] + math.sin(10.0)) < 1e-11


def test_dop853_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="t_out_s"):
        dop853(lambda t, x: x, 0.0, np.ones(2), np.array([2.0, 1.0]))
    with pytest.raises(ValueError, match="tolerances"):
        dop853(lambda t, x: x, 0.0, np.ones(2), np.array([1.0]), rtol=0.0)


def test_rk4_fourth_order_on_oscillator() -> None:
    def f(t: float, x: np.ndarray) -> np.ndarray:
        return np.array([x[1], -x[0]])

    errs = []
    for dt in (0.1, 0.05):
        x = np.array([1.0, 0.0])
        for k in range(round(2.0 / dt)):
            x = rk4_step(f, k * dt, x, dt)
        errs.append(abs(x[0] - math.cos(2.0)))
    assert errs[0] / errs[1] == pytest.approx(16.0, rel=0.1)


def test_dop853_full_state_with_quaternion_renormalisation() -> None:
    """Adaptive run of the 17-element rigid-body state: H_ECI and energy conserved."""
    from sim_server.dynamics import rigid_body as rb
    from sim_server.params import SpacecraftParams
    from vleo_hil.gnc import quat

    params = SpacecraftParams()
    p = rb.pack_params(params)
    p[rb.P_MU] = 0.0  # torque-free
    u = np.zeros(rb.N_U)
    x0 = rb.make_state(np.array([7e6, 0, 0]), np.array([0, 7.5e3, 0]),
                       quat.normalize(np.array([0.6, -0.2, 0.7, 0.1])),
                       np.array([0.1, -0.3, 0.2]), np.array([0.004, 0.0, -0.003, 0.001]))

    def f(t: float, x: np.ndarray) -> np.ndarray:
        return rb.derivatives_core(x, u, p)

    def post(x: np.ndarray) -> np.ndarray:
        rb.normalize_quat_inplace(x)
        return x

    out, stats = dop853(f, 0.0, x0, np.array([200.0]), rtol=1e-12, atol=1e-12, post=post)
    x1 = out[0]
    H0, H1 = rb.angular_momentum_ECI(x0, params), rb.angular_momentum_ECI(x1, params)
    assert np.linalg.norm(H1 - H0) / np.linalg.norm(H0) < 1e-11
    E0, E1 = rb.rotational_energy_J(x0, params), rb.rotational_energy_J(x1, params)
    assert abs(E1 - E0) / E0 < 1e-10  # ½ωᵀIω is conserved for a gyrostat with ḣ = 0
    assert abs(np.linalg.norm(x1[6:10]) - 1.0) < 1e-15
    assert stats.n_accepted > 10
