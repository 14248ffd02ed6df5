"""Attitude reference frames (fsw.control.reference) against independent checks: the wind
frame's rate against a finite difference of its axes along a J2 trajectory, its axes
against the definition, and its limit ω⊕ = 0 against the VNB frame of vleo_hil.gnc.orbit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from fsw.control.reference import reference_error, reference_frame, wind_frame
from fsw.nav import NavParams
from fsw.nav import models as nm
from vleo_hil.gnc import orbit, quat

FloatArray = NDArray[np.float64]
P = NavParams()


def _orbit_state(u_deg: float) -> tuple[FloatArray, FloatArray]:
    """Reference SSO (a = 6621 km, i = 96.5°) at argument of latitude u."""
    u = math.radians(u_deg)
    el = orbit.OrbitalElements(6621e3, 1e-3, math.radians(96.5), math.radians(296.4), 0.0,
                               u, u)
    return orbit.state_from_elements(el, P.mu_m3ps2)


def _rk4(r: FloatArray, v: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    def f(y: FloatArray) -> FloatArray:
        return np.concatenate((y[3:], nm.accel_gravity(y[:3], P)))

    y = np.concatenate((r, v))
    k1 = f(y)
    k2 = f(y + 0.5 * dt * k1)
    k3 = f(y + 0.5 * dt * k2)
    k4 = f(y + dt * k3)
    y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y[:3], y[3:]


@pytest.mark.parametrize("u_deg", [0.0, 37.0, 90.0, 200.0])
def test_wind_frame_axes_follow_the_corotating_velocity(u_deg: float) -> None:
    r, v = _orbit_state(u_deg)
    q, _ = wind_frame(r, v, nm.accel_gravity(r, P), P.omega_earth_radps)
    C = quat.to_dcm(q)
    u = v - np.cross([0.0, 0.0, P.omega_earth_radps], r)
    u_W = C @ u
    assert u_W[0] == pytest.approx(np.linalg.norm(u), rel=1e-12)
    assert abs(u_W[1]) < 1e-9 * np.linalg.norm(u) and abs(u_W[2]) < 1e-9 * np.linalg.norm(u)
    assert (C @ r)[1] == pytest.approx(0.0, abs=1e-6)  # y_W ⟂ r
    assert (C @ r)[2] > 0.99 * np.linalg.norm(r)  # z_W near zenith
    # yaw from VNB is the crosswind angle β of the velocity relative to the air
    q_vw = quat.multiply(quat.conjugate(orbit.q_ECI2VNB(r, v)), q)
    beta = math.asin((orbit.C_ECI2VNB(r, v) @ u)[1] / np.linalg.norm(u))
    # (plus a pitch of the order of the radial velocity relative to the air, < 0.01°)
    assert abs(quat.angle_rad(q_vw) - abs(beta)) < math.radians(0.01)
    assert math.degrees(abs(beta)) < 3.6


@pytest.mark.parametrize("u_deg", [10.0, 120.0, 250.0])
def test_wind_frame_rate_matches_finite_difference(u_deg: float) -> None:
    r, v = _orbit_state(u_deg)
    _, w = wind_frame(r, v, nm.accel_gravity(r, P), P.omega_earth_radps)
    h = 0.5
    rm, vm = _rk4(r, v, -h)
    rp, vp = _rk4(r, v, h)
    Cm = quat.to_dcm(wind_frame(rm, vm, nm.accel_gravity(rm, P))[0])
    Cp = quat.to_dcm(wind_frame(rp, vp, nm.accel_gravity(rp, P))[0])
    C = quat.to_dcm(wind_frame(r, v, nm.accel_gravity(r, P))[0])
    # C (rows = axes in ECI): Ċ = −[ω_W×] C with ω_W in W axes; skew part of Ċ Cᵀ
    Cd = (Cp - Cm) / (2 * h)
    S = -Cd @ C.T
    w_W = np.array([S[2, 1], S[0, 2], S[1, 0]])
    assert np.allclose(C @ w, w_W, atol=2e-11)
    assert np.linalg.norm(w) == pytest.approx(math.sqrt(P.mu_m3ps2 / 6621e3**3), rel=0.01)


def test_wind_frame_without_earth_rotation_is_vnb() -> None:
    r, v = _orbit_state(63.0)
    a = nm.accel_gravity(r, P)
    q_w, w_w = wind_frame(r, v, a, 0.0)
    q_v, w_v = reference_frame("vnb", r, v, a, P.mu_m3ps2)
    assert quat.angle_rad(quat.multiply(quat.conjugate(q_v), q_w)) < 1e-12
    assert np.allclose(w_w, w_v, atol=1e-15)


def test_reference_error_is_zero_on_the_reference_and_rejects_bad_input() -> None:
    r, v = _orbit_state(5.0)
    q, w = reference_frame("wind", r, v, nm.accel_gravity(r, P))
    q_e, w_e = reference_error(q, quat.to_dcm(q) @ w, q, w)
    assert quat.angle_rad(q_e) < 1e-12 and np.linalg.norm(w_e) < 1e-15
    with pytest.raises(ValueError, match="reference"):
        reference_frame("lvlh", r, v, nm.accel_gravity(r, P))
    with pytest.raises(ValueError, match="radial"):
        wind_frame(r, r * 1e-3, np.zeros(3), 0.0)
