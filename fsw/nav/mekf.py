"""Multiplicative (error-state) EKF: the 16-element nominal state, 15 error states
(19 and 18 with the disturbance-torque option, ``NavParams.disturbance_tau_s``).

Same inputs and outputs as :mod:`fsw.nav.ekf` (functions ``mekf_*`` mirror ``ekf_*``),
but P is 15×15 over ``[δr, δv, δθ, δω, δb]`` with the true attitude
``q = q̂ ∘ exp(δθ)``. The correction δθ is applied by quaternion multiplication (the
"reset"), so the quaternion stays unit by construction instead of by renormalisation;
the covariance is mapped through the reset Jacobian ``I − ½[δθ×]``. Quaternion
measurements use the 3-vector innovation ``2 vec(ẑ* ∘ z)`` with covariance σ² I.
Derivation and comparison with the additive filter: docs/fsw_algorithms.md section 3.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fsw.nav import models as m
from fsw.nav.ekf import Update, check_state, cov3, kalman_update, unit_quat, unit_vector, vec
from fsw.nav.params import NIS_DOF, NavParams
from vleo_hil.gnc import quat
from vleo_hil.gnc.orbit import norm3

FloatArray = NDArray[np.float64]


def _inject_mult(
    x: FloatArray, P: FloatArray, dx: FloatArray
) -> tuple[FloatArray, FloatArray, float]:
    xn = x.copy()
    xn[0:6] += dx[0:6]
    dth = dx[m.ET]
    xn[m.IQ] = quat.propagate(x[m.IQ], dth, 1.0)  # q ← q̂ ∘ exp(δθ), unit by construction
    xn[10:] += dx[9:]  # rate, bias (and disturbance)
    # reset Jacobian G = I except I − ½[δθ×] on the attitude block: P ← G P Gᵀ
    M = np.eye(3) - 0.5 * m.skew(dth)
    Pn = P.copy()
    Pn[m.ET, :] = M @ P[m.ET, :]
    Pn[:, m.ET] = Pn[:, m.ET] @ M.T
    return xn, Pn, norm3(xn[m.IQ])


def _n_err(params: NavParams) -> int:
    """Error-state size for ``params``: 15, or 18 with the disturbance torque."""
    return params.n_state - 1


def mekf_predict(
    x: FloatArray,
    P: FloatArray,
    dt_s: float,
    params: NavParams,
    tau_B_Nm: FloatArray | None = None,
    h_B_Nms: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Prediction: nominal state by (23)-(27) (exponential attitude map), P⁺ = Φ P Φᵀ + Q.

    ``tau_B_Nm``, ``h_B_Nms``: known body torque and wheel momentum, as in
    :func:`fsw.nav.models.angular_accel`."""
    x, P = check_state(x, P, _n_err(params))
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s: must be positive, got {dt_s!r}")
    if params.attitude != "exp":
        raise ValueError("MEKF: params.attitude must be 'exp' (the additive Euler form is "
                         "an option of the additive EKF only)")
    xn, F = m.propagate(x, dt_s, params, tau_B_Nm, h_B_Nms)
    w_step = 0.5 * (x[m.IW] + xn[m.IW])  # ω + ½ω̇Δt, the mean rate propagate used
    Phi = m.error_transition(w_step, F, dt_s)
    Pn = Phi @ P @ Phi.T + m.process_noise_error(dt_s, params)
    return xn, 0.5 * (Pn + Pn.T)


def _quat_update(x: FloatArray, P: FloatArray, z: FloatArray, q_B2S: FloatArray,
                 sigma: float, params: NavParams, dof_key: str) -> Update:
    zh = m.h_star_tracker(x, q_B2S)
    dq = quat.multiply(quat.conjugate(zh), z)
    if dq[0] < 0.0:
        dq = -dq
    y = 2.0 * dq[1:]  # small rotation from predicted to measured sensor attitude
    H = np.zeros((3, P.shape[0]))
    H[:, m.ET] = quat.to_dcm(q_B2S)  # δθ_S = C_SB δθ_B
    return kalman_update(x, P, y, H, sigma**2 * np.eye(3), NIS_DOF[dof_key], params,
                         _inject_mult)


def mekf_update_star_tracker(
    x: FloatArray, P: FloatArray, z_q_ECI2S: FloatArray, q_B2S: FloatArray,
    params: NavParams, sigma_rad: float | None = None,
) -> Update:
    """Star-tracker quaternion update (8), (10)."""
    x, P = check_state(x, P, _n_err(params))
    z = unit_quat(z_q_ECI2S, "z_q_ECI2S")
    qm = unit_quat(q_B2S, "q_B2S")
    sig = params.sigma_st_rad if sigma_rad is None else sigma_rad
    return _quat_update(x, P, z, qm, sig, params, "star_tracker")


def mekf_update_sun_quat(
    x: FloatArray, P: FloatArray, z_q_ECI2B: FloatArray, params: NavParams,
    sigma_rad: float | None = None,
) -> Update:
    """Sun-sensor derived attitude quaternion update (9), (11)."""
    x, P = check_state(x, P, _n_err(params))
    z = unit_quat(z_q_ECI2B, "z_q_ECI2B")
    sig = params.sigma_ss_rad if sigma_rad is None else sigma_rad
    return _quat_update(x, P, z, np.array([1.0, 0, 0, 0]), sig, params, "sun_quat")


def mekf_update_sun_vector(
    x: FloatArray, P: FloatArray, z_s_B: FloatArray, s_ECI: FloatArray, params: NavParams,
    R: FloatArray | None = None,
) -> Update:
    """Unit Sun vector update: z = C_BN(q) s_N + n; H_θ = [ŝ_B ×]."""
    x, P = check_state(x, P, _n_err(params))
    z = unit_vector(z_s_B, "z_s_B")
    s = unit_vector(s_ECI, "s_ECI")
    Rm = cov3(R, params.sigma_ss_rad, "R")
    sb = m.h_sun_vector(x, s)
    H = np.zeros((3, P.shape[0]))
    H[:, m.ET] = m.skew(sb)
    return kalman_update(x, P, z - sb, H, Rm, NIS_DOF["sun_vector"], params, _inject_mult)


def mekf_update_gps(
    x: FloatArray, P: FloatArray, z_r_ECEF_m: FloatArray, C_ECI2ECEF: FloatArray,
    params: NavParams, R: FloatArray | None = None,
) -> Update:
    """GPS position update (12)."""
    x, P = check_state(x, P, _n_err(params))
    z = vec(z_r_ECEF_m, 3, "z_r_ECEF_m")
    C = np.asarray(C_ECI2ECEF, dtype=float)
    if C.shape != (3, 3) or float(np.abs(C @ C.T - np.eye(3)).max()) > 1e-9:
        raise ValueError("C_ECI2ECEF: expected a 3x3 rotation matrix")
    Rm = cov3(R, params.sigma_gps_m, "R")
    H = np.zeros((3, P.shape[0]))
    H[:, m.ER] = C
    return kalman_update(x, P, z - C @ x[m.IR], H, Rm, NIS_DOF["gps"], params, _inject_mult)


def mekf_update_gyro(
    x: FloatArray, P: FloatArray, z_omega_B_radps: FloatArray, params: NavParams,
    R: FloatArray | None = None,
) -> Update:
    """Gyro update (15): z = ω + b + n."""
    x, P = check_state(x, P, _n_err(params))
    z = vec(z_omega_B_radps, 3, "z_omega_B_radps")
    Rm = cov3(R, params.sigma_gyro_radps, "R")
    H = np.zeros((3, P.shape[0]))
    H[:, m.EW] = np.eye(3)
    H[:, m.EB] = np.eye(3)
    return kalman_update(x, P, z - x[m.IW] - x[m.IB], H, Rm, NIS_DOF["gyro"], params,
                         _inject_mult)
