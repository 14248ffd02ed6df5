"""Attitude control law (42) with gain presets (pure functions).

``τ_RW = −K_p q0 q_vec − K_d d/dt(q_vec) + s_g ω × C_RW h_RW`` with ``q = q_VNB2B`` the
attitude error, ``d/dt q_vec = ½ (q0 ω_BV + q_vec × ω_BV)`` from the kinematics with the
rate relative to VNB, and ω = ω_BN the inertial body rate. K_p, K_d are diagonal (a
scalar is the paper's form).

Gyroscopic term sign **[fix]**: with the actuator model of docs/model.md (44) and (50)
(ḣ_RW = −C_RW⁺ τ_RW; τ_a = −C_RW ḣ_RW − ω × C_RW h_RW) the wheel gyroscopic torque is
cancelled only by ``+ ω × C_RW h_RW`` in τ_RW; the printed (42) ``− ω × C_RW h_RW``
doubles it. ``gyro_sign="cancel"`` (default) uses +, ``gyro_sign="paper"`` the printed −.

Linearised about q = [1, 0, 0, 0] (θ ≈ 2 q_vec, per axis): ``I θ̈ + (k_d/2) θ̇ + (k_p/2) θ
= 0``, so ω_n = √(k_p/(2I)) and ζ = k_d / (2 √(2 k_p I)). See docs/fsw_algorithms.md
section 4 for the presets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vleo_hil.devices import C_RW_PYRAMID, PLATFORM_INERTIA_kgm2
from vleo_hil.gnc.orbit import cross3, norm3

FloatArray = NDArray[np.float64]

#: Pyramid wheel configuration (43); columns are the wheel spin axes in body axes.
C_RW: FloatArray = np.array(C_RW_PYRAMID)
#: Principal inertia of the platform [kg m²] (docs/model.md section 1).
INERTIA_kgm2: FloatArray = np.array(PLATFORM_INERTIA_kgm2)


@dataclass(frozen=True, slots=True)
class AttitudeGains:
    """Diagonal gains of (42): ``kp_Nm`` [N m], ``kd_Nms`` [N m s], per body axis."""

    name: str
    kp_Nm: tuple[float, float, float]
    kd_Nms: tuple[float, float, float]

    def __post_init__(self) -> None:
        for label, g in (("kp_Nm", self.kp_Nm), ("kd_Nms", self.kd_Nms)):
            if len(g) != 3 or any(not (math.isfinite(v) and v > 0) for v in g):
                raise ValueError(f"AttitudeGains.{label}: three positive gains, got {g!r}")


def predicted_damping(
    gains: AttitudeGains, inertia_kgm2: FloatArray = INERTIA_kgm2
) -> tuple[FloatArray, FloatArray]:
    """Small-angle natural frequency ω_n [rad/s] and damping ratio ζ per axis."""
    kp = np.asarray(gains.kp_Nm)
    kd = np.asarray(gains.kd_Nms)
    inertia = np.asarray(inertia_kgm2, dtype=float)
    return np.sqrt(kp / (2 * inertia)), kd / (2 * np.sqrt(2 * kp * inertia))


def integral_gain_limit(
    gains: AttitudeGains, inertia_kgm2: FloatArray = INERTIA_kgm2
) -> FloatArray:
    """Largest stable integral gain k_i [N m/s] per axis of (42) plus ``−k_i ∫q_vec dt``.

    Linearised (θ ≈ 2 q_vec): ``I s³ + (k_d/2) s² + (k_p/2) s + k_i/2 = 0``; Routh:
    ``k_i < k_d k_p / (2 I)`` (2.4e-4 about x with the tuned gains, 5.8e-6 with the
    paper's)."""
    return (np.asarray(gains.kd_Nms) * np.asarray(gains.kp_Nm)
            / (2.0 * np.asarray(inertia_kgm2, dtype=float)))


def gains_for(name: str, kp_Nm: float | FloatArray, zeta: float,
              inertia_kgm2: FloatArray = INERTIA_kgm2) -> AttitudeGains:
    """Gains with stiffness ``kp_Nm`` and per-axis k_d for damping ratio ``zeta``."""
    inertia = np.asarray(inertia_kgm2, dtype=float)
    kp = np.broadcast_to(np.asarray(kp_Nm, dtype=float), (3,))
    kd = 2.0 * zeta * np.sqrt(2.0 * kp * inertia)
    return AttitudeGains(name, (float(kp[0]), float(kp[1]), float(kp[2])),
                         (float(kd[0]), float(kd[1]), float(kd[2])))


#: The paper's gains (docs/model.md section 8): ζ ≈ 0.017-0.031, lightly damped.
PAPER = AttitudeGains("paper", (3e-3, 3e-3, 3e-3), (1.8e-3, 1.8e-3, 1.8e-3))
#: Default: the paper's stiffness (same disturbance rejection and bandwidth
#: ω_n = 0.057/0.059/0.104 rad/s) with k_d per axis for ζ = 0.7.
TUNED = gains_for("tuned", 3e-3, 0.7)
PRESETS: dict[str, AttitudeGains] = {"paper": PAPER, "tuned": TUNED}


def _v3(x: FloatArray, name: str) -> FloatArray:
    a = np.asarray(x, dtype=float)
    if a.shape != (3,) or not math.isfinite(a.sum()):
        raise ValueError(f"{name}: expected a finite 3-vector, got {a!r}")
    return a


def qvec_rate(q_VNB2B: FloatArray, omega_BV_B_radps: FloatArray) -> FloatArray:
    """d/dt q_vec = ½ (q0 ω + q_vec × ω) (kinematics q̇ = ½ q ∘ [0, ω_BV])."""
    return 0.5 * (q_VNB2B[0] * omega_BV_B_radps + cross3(q_VNB2B[1:], omega_BV_B_radps))


def attitude_torque(
    q_VNB2B: FloatArray,
    omega_BV_B_radps: FloatArray,
    omega_BN_B_radps: FloatArray,
    h_RW_Nms: FloatArray,
    gains: AttitudeGains = TUNED,
    C: FloatArray = C_RW,
    gyro_sign: str = "cancel",
) -> FloatArray:
    """Commanded wheel body torque τ_RW [N m] of (42).

    ``q_VNB2B`` attitude error (scalar first), ``omega_BV_B_radps`` rate relative to VNB,
    ``omega_BN_B_radps`` inertial rate, ``h_RW_Nms`` wheel momenta (one per column of C).
    """
    q = np.asarray(q_VNB2B, dtype=float)
    if q.shape != (4,) or not math.isfinite(q.sum()):
        raise ValueError(f"q_VNB2B: expected a finite quaternion, got {q!r}")
    n = norm3(q)
    if abs(n - 1.0) > 1e-3:
        raise ValueError(f"q_VNB2B: not a unit quaternion (norm {n:.6g})")
    w_bv = _v3(omega_BV_B_radps, "omega_BV_B_radps")
    w_bn = _v3(omega_BN_B_radps, "omega_BN_B_radps")
    h = np.asarray(h_RW_Nms, dtype=float)
    if h.shape != (C.shape[1],) or not math.isfinite(h.sum()):
        raise ValueError(f"h_RW_Nms: expected {C.shape[1]} finite momenta, got {h!r}")
    if gyro_sign not in ("cancel", "paper"):
        raise ValueError(f"gyro_sign: 'cancel' or 'paper', got {gyro_sign!r}")
    q = q / n
    kp = np.asarray(gains.kp_Nm)
    kd = np.asarray(gains.kd_Nms)
    s = 1.0 if gyro_sign == "cancel" else -1.0
    return -kp * q[0] * q[1:] - kd * qvec_rate(q, w_bv) + s * cross3(w_bn, C @ h)  # (42)
