"""Additive 16-state EKF of the paper as pure functions (docs/model.md section 8).

A pure functional equivalent of filterpy's ``ExtendedKalmanFilter`` (no object state):
``ekf_predict(x, P, dt, params) -> (x, P)`` and ``ekf_update_<meas>(x, P, z, ...) ->
Update(x, P, innovation, S, nis, accepted, q_norm_before)``. The covariance update is
the [fix] ``P = (I − K H) P⁻`` (30)-(33) or, with ``params.joseph``, the Joseph form.
After every update the quaternion is divided by its norm and the covariance is mapped
through the Jacobian of that normalisation, so P stays singular along q (the filter's
4 quaternion components carry 3 degrees of freedom). Every update is gated on its NIS
(chi-square, ``params.gate_probability``); a rejected measurement leaves x, P unchanged.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fsw.nav import models as m
from fsw.nav.chisquare import chi2_ppf
from fsw.nav.params import NIS_DOF, NavParams
from vleo_hil.gnc.orbit import norm3

FloatArray = NDArray[np.float64]


_EYE = {n: np.eye(n) for n in (3, 4, 15, 16)}


class Update(NamedTuple):
    """Result of one measurement update (same fields for the EKF and the MEKF)."""

    x: FloatArray
    P: FloatArray
    innovation: FloatArray
    S: FloatArray
    nis: float
    accepted: bool
    #: |q| after the additive correction and before normalisation (1 for the MEKF).
    q_norm_before: float


@functools.lru_cache(maxsize=64)
def gate_threshold(probability: float, dof: int) -> float:
    """Chi-square NIS threshold for ``dof`` degrees of freedom at ``probability``."""
    return chi2_ppf(probability, dof)


def vec(z: object, n: int, name: str) -> FloatArray:
    """Validate a measurement as a finite float vector of length ``n``."""
    a = np.asarray(z, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected {n} elements, got shape {a.shape}")
    if not math.isfinite(a.sum()):
        raise ValueError(f"{name}: non-finite value in {a!r}")
    return a


def check_state(x: object, P: object, n_err: int) -> tuple[FloatArray, FloatArray]:
    """Validate the state and a covariance of size ``n_err``: the 16-state with 15 (MEKF)
    or 16 (EKF), the 19-state (disturbance torque appended) with 18 (MEKF)."""
    xa = vec(x, 19 if n_err == 18 else 16, "x")
    Pa = np.asarray(P, dtype=float)
    if Pa.shape != (n_err, n_err):
        raise ValueError(f"P: expected shape ({n_err}, {n_err}), got {Pa.shape}")
    if not math.isfinite(Pa.sum()):
        raise ValueError("P: non-finite covariance")
    return xa, Pa


def unit_quat(z: object, name: str) -> FloatArray:
    """Validate and normalise a measured quaternion."""
    q = vec(z, 4, name)
    n = norm3(q)
    if abs(n - 1.0) > 1e-3:
        raise ValueError(f"{name}: not a unit quaternion (norm {n:.6g})")
    return q / n


def unit_vector(z: object, name: str) -> FloatArray:
    """Validate and normalise a measured unit vector."""
    s = vec(z, 3, name)
    n = norm3(s)
    if abs(n - 1.0) > 1e-2:
        raise ValueError(f"{name}: not a unit vector (norm {n:.6g})")
    return s / n


def cov3(R: object | None, default_sigma: float, name: str) -> FloatArray:
    """A 3×3 measurement covariance, default σ² I."""
    if R is None:
        return default_sigma**2 * np.eye(3)
    Ra = np.asarray(R, dtype=float)
    if Ra.shape != (3, 3) or not math.isfinite(Ra.sum()):
        raise ValueError(f"{name}: expected a finite 3x3 covariance, got shape {Ra.shape}")
    return Ra


def kalman_update(
    x: FloatArray,
    P: FloatArray,
    y: FloatArray,
    H: FloatArray,
    R: FloatArray,
    dof: int,
    params: NavParams,
    inject: Callable[[FloatArray, FloatArray, FloatArray], tuple[FloatArray, FloatArray, float]],
) -> Update:
    """Generic gated update (30)-(33): S = H P Hᵀ + R, K = P Hᵀ S⁻¹, P = (I − K H) P.

    ``inject(x, P, dx) -> (x, P, q_norm_before)`` applies the correction (additive with
    normalisation for the EKF, multiplicative reset for the MEKF).
    """
    PHt = P @ H.T
    S = H @ PHt + R
    S = 0.5 * (S + S.T)
    Sinv = np.linalg.inv(S)
    nis = float(y @ Sinv @ y)
    if not math.isfinite(nis):
        raise ValueError("update: non-finite NIS (singular innovation covariance?)")
    if params.gate_probability is not None and nis > gate_threshold(params.gate_probability,
                                                                     dof):
        return Update(x, P, y, S, nis, False, norm3(x[m.IQ]))
    K = PHt @ Sinv
    dx = K @ y
    if params.joseph:
        A = _EYE[P.shape[0]] - K @ H
        Pn = A @ P @ A.T + K @ R @ K.T
    else:
        Pn = P - K @ PHt.T  # [fix] (33): (I − K H) P, with H P = (P Hᵀ)ᵀ
    Pn = 0.5 * (Pn + Pn.T)
    xn, Pn, qn = inject(x, Pn, dx)
    return Update(xn, Pn, y, S, nis, True, qn)


def _inject_additive(
    x: FloatArray, P: FloatArray, dx: FloatArray
) -> tuple[FloatArray, FloatArray, float]:
    xn = x + dx  # (32)
    q = xn[m.IQ]
    n = norm3(q)
    qh = q / n
    xn[m.IQ] = qh  # normalised after each update (docs/model.md section 8)
    # P ← N P Nᵀ with N = I except the block (I − q̂q̂ᵀ)/|q| on the quaternion rows
    Nq = (_EYE[4] - np.outer(qh, qh)) / n
    Pn = P.copy()
    Pn[m.IQ, :] = Nq @ P[m.IQ, :]
    Pn[:, m.IQ] = Pn[:, m.IQ] @ Nq.T
    return xn, Pn, n


def ekf_predict(
    x: FloatArray,
    P: FloatArray,
    dt_s: float,
    params: NavParams,
    tau_B_Nm: FloatArray | None = None,
    h_B_Nms: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Prediction (23)-(29): x⁺ = f(x), P⁺ = F P Fᵀ + W.

    W is the error-state process noise mapped to the 16-state (W = T Q Tᵀ, δq = ½Ξ(q)δθ).
    ``tau_B_Nm``, ``h_B_Nms``: optional known body torque and wheel momentum for the rate
    prediction (:func:`fsw.nav.models.angular_accel`).
    """
    x, P = check_state(x, P, 16)
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s: must be positive, got {dt_s!r}")
    if params.disturbance_tau_s is not None:
        raise ValueError("EKF: the disturbance-torque state is an option of the MEKF only "
                         "(params.disturbance_tau_s must be None)")
    xn, F = m.propagate(x, dt_s, params, tau_B_Nm, h_B_Nms)
    T = m.error_to_full(xn[m.IQ] / norm3(xn[m.IQ]))
    Pn = F @ P @ F.T + T @ m.process_noise_error(dt_s, params) @ T.T
    return xn, 0.5 * (Pn + Pn.T)


def _quat_update(
    x: FloatArray, P: FloatArray, z: FloatArray, q_B2S: FloatArray, sigma: float,
    params: NavParams, dof_key: str
) -> Update:
    h = m.h_star_tracker(x, q_B2S)
    if float(z @ h) < 0.0:  # q and −q are one attitude: take the sign nearest the prediction
        z = -z
    H = m.H_star_tracker(x, q_B2S)
    R = (0.5 * sigma) ** 2 * np.eye(4)  # (10)-(11): σ_q = σ_angle/2 per component
    return kalman_update(x, P, z - h, H, R, NIS_DOF[dof_key], params, _inject_additive)


def ekf_update_star_tracker(
    x: FloatArray, P: FloatArray, z_q_ECI2S: FloatArray, q_B2S: FloatArray,
    params: NavParams, sigma_rad: float | None = None,
) -> Update:
    """Star-tracker quaternion update (8), (10): z = q_ECI2B ∘ q_B2S ⊕ noise."""
    x, P = check_state(x, P, 16)
    z = unit_quat(z_q_ECI2S, "z_q_ECI2S")
    qm = unit_quat(q_B2S, "q_B2S")
    sig = params.sigma_st_rad if sigma_rad is None else sigma_rad
    return _quat_update(x, P, z, qm, sig, params, "star_tracker")


def ekf_update_sun_quat(
    x: FloatArray, P: FloatArray, z_q_ECI2B: FloatArray, params: NavParams,
    sigma_rad: float | None = None,
) -> Update:
    """Sun-sensor derived attitude quaternion update (9), (11) (the paper's form)."""
    x, P = check_state(x, P, 16)
    z = unit_quat(z_q_ECI2B, "z_q_ECI2B")
    sig = params.sigma_ss_rad if sigma_rad is None else sigma_rad
    return _quat_update(x, P, z, np.array([1.0, 0, 0, 0]), sig, params, "sun_quat")


def ekf_update_sun_vector(
    x: FloatArray, P: FloatArray, z_s_B: FloatArray, s_ECI: FloatArray, params: NavParams,
    R: FloatArray | None = None,
) -> Update:
    """Unit Sun vector update: z = C_BN(q) s_N + n (two attitude axes observable)."""
    x, P = check_state(x, P, 16)
    z = unit_vector(z_s_B, "z_s_B")
    s = unit_vector(s_ECI, "s_ECI")
    Rm = cov3(R, params.sigma_ss_rad, "R")
    y = z - m.h_sun_vector(x, s)
    return kalman_update(x, P, y, m.H_sun_vector(x, s), Rm, NIS_DOF["sun_vector"], params,
                         _inject_additive)


def ekf_update_gps(
    x: FloatArray, P: FloatArray, z_r_ECEF_m: FloatArray, C_ECI2ECEF: FloatArray,
    params: NavParams, R: FloatArray | None = None,
) -> Update:
    """GPS position update (12): z = C_EI r_ECI + n (C from vleo_hil.gnc.frames)."""
    x, P = check_state(x, P, 16)
    z = vec(z_r_ECEF_m, 3, "z_r_ECEF_m")
    C = np.asarray(C_ECI2ECEF, dtype=float)
    if C.shape != (3, 3) or float(np.abs(C @ C.T - _EYE[3]).max()) > 1e-9:
        raise ValueError("C_ECI2ECEF: expected a 3x3 rotation matrix")
    Rm = cov3(R, params.sigma_gps_m, "R")
    y = z - C @ x[m.IR]
    return kalman_update(x, P, y, m.H_gps(C), Rm, NIS_DOF["gps"], params, _inject_additive)


def ekf_update_gyro(
    x: FloatArray, P: FloatArray, z_omega_B_radps: FloatArray, params: NavParams,
    R: FloatArray | None = None,
) -> Update:
    """Gyro update (15): z = ω + b + n."""
    x, P = check_state(x, P, 16)
    z = vec(z_omega_B_radps, 3, "z_omega_B_radps")
    Rm = cov3(R, params.sigma_gyro_radps, "R")
    y = z - x[m.IW] - x[m.IB]
    return kalman_update(x, P, y, m.H_gyro(), Rm, NIS_DOF["gyro"], params, _inject_additive)
