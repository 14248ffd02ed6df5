"""Pure closed loop: in-test truth (orbit + rigid body with wheels) -> noisy sensors ->
MEKF/EKF -> derived VNB error -> law (42) -> allocation (44) -> truth. An S1-like
acquisition from an ECI-aligned attitude with wheels at rest (docs/model.md section 9), which
checks the signs of the whole chain (VNB rate, attitude error, gyroscopic term, torque
input to the estimator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsw.control import actuators as act
from fsw.control import attitude as att
from fsw.nav import NavInputs, NavParams, derived_outputs, init_state, nav_step
from vleo_hil.gnc import orbit, quat

MU, J2, RE = 3.986004418e14, 1.08262668e-3, 6378136.3
I_B = np.array([0.466, 0.432, 0.139])


def _accel(r: np.ndarray) -> np.ndarray:
    rn = math.sqrt(r @ r)
    zr2 = (r[2] / rn) ** 2
    c = 1.5 * J2 * MU * RE**2 / rn**5
    return -MU * r / rn**3 + c * r * np.array([5 * zr2 - 1, 5 * zr2 - 1, 5 * zr2 - 3])


def _exp(phi: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(phi))
    return quat.from_axis_angle(phi, n) if n > 0 else quat.IDENTITY


def _deriv(y: tuple[np.ndarray, ...], hdot: np.ndarray) -> tuple[np.ndarray, ...]:
    """Truth: orbit (two-body + J2) and rigid body with wheels, I ω̇ = −C ḣ − ω × (Iω + Ch)."""
    rr, vv, qq, ww, hh = y
    wd = (-att.C_RW @ hdot - np.cross(ww, I_B * ww + att.C_RW @ hh)) / I_B
    return vv, _accel(rr), quat.kinematics(qq, ww), wd, hdot


@pytest.mark.parametrize("kind", ["mekf", "ekf"])
def test_acquisition_from_eci_aligned(kind: str) -> None:
    rng = np.random.default_rng(42)
    p = NavParams()
    el = orbit.OrbitalElements(6621e3, 0.0, math.radians(96.5), math.radians(296.4),
                               0.0, 0.0, 0.0)
    r, v = orbit.state_from_elements(el)
    q = quat.IDENTITY.copy()
    w = np.zeros(3)
    h = np.zeros(4)
    mounts = [np.array(m) for m in p.q_B2S_st]
    x0 = np.concatenate((r + rng.normal(size=3) * 3, v + rng.normal(size=3) * 0.01,
                         quat.multiply(q, _exp(rng.normal(size=3) * 1e-3)), np.zeros(6)))
    sig0 = np.array([5.0] * 3 + [0.05] * 3 + [2e-3] * 3 + [1e-3] * 3 + [1.5e-3] * 3)
    s = init_state(kind, x0, sig0)
    bias = rng.normal(size=3) * 1e-3
    tau_applied = np.zeros(3)
    alloc = act.allocate_wheels(np.zeros(3))
    err_deg, hmax = [], 0.0
    for _k in range(900):
        # --- truth over one second, zero-order hold on the wheel torques
        hdot = alloc.hdot_Nm
        n_sub = 4
        dt = 1.0 / n_sub
        for _ in range(n_sub):
            y = (r, v, q, w, h)
            k1 = _deriv(y, hdot)
            k2 = _deriv(tuple(a + dt / 2 * b for a, b in zip(y, k1, strict=True)), hdot)
            k3 = _deriv(tuple(a + dt / 2 * b for a, b in zip(y, k2, strict=True)), hdot)
            k4 = _deriv(tuple(a + dt * b for a, b in zip(y, k3, strict=True)), hdot)
            r, v, q, w, h = (a + dt / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
                             for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4, strict=True))
            q = q / np.linalg.norm(q)
        hmax = max(hmax, float(np.abs(h).max()))
        # --- sensors
        gyro = w + bias + rng.normal(size=3) * p.sigma_gyro_radps
        st = tuple(quat.multiply(quat.multiply(q, mt), _exp(rng.normal(size=3) * p.sigma_st_rad))
                   for mt in mounts)
        gps = r + rng.normal(size=3) * p.sigma_gps_m
        # --- FSW: navigation with the torque applied over the last second, then control
        s, _ = nav_step(s, NavInputs(omega_B_radps=gyro, q_ECI2S_st=st, r_ECEF_gps_m=gps,
                                     C_ECI2ECEF=np.eye(3), tau_B_Nm=tau_applied), p)
        d = derived_outputs(s.x, p)
        tau_cmd = att.attitude_torque(d.q_VNB2B, d.omega_BV_B_radps, s.x[10:13], h)
        alloc = act.allocate_wheels(tau_cmd, h_RW_Nms=h)
        # net actuator torque on the body (50), known to the FSW from the encoders
        tau_applied = alloc.tau_B_Nm - np.cross(s.x[10:13], att.C_RW @ h)
        q_true_err, _ = orbit.attitude_error(q, w, r, v)
        err_deg.append(math.degrees(quat.angle_rad(q_true_err)))
    e = np.array(err_deg)
    settle = int(np.nonzero(e > 0.1)[0][-1]) + 1
    rms_after = float(np.sqrt(np.mean(e[settle:] ** 2)))
    print(f"{kind}: initial error {e[0]:.1f} deg, settled to 0.1 deg at {settle} s, rms after "
          f"{rms_after * 3600:.1f} arcsec, peak wheel momentum {hmax:.4f} N m s, "
          f"gyro rejected {s.rejected[0]}, star tracker rejected {s.rejected[1]}")
    assert e[0] > 30.0
    assert settle < 600
    assert rms_after < 0.05
    assert hmax < act.H_MAX_WHEEL_Nms
    assert s.rejected[0] == 0 and s.rejected[1] == 0
