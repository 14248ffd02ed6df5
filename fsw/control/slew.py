"""The ACQUIRE slew law: an eigen-axis slew whose rate is bounded by the wheels' momentum
capacity (pure functions; derivation in docs/fsw_algorithms.md section 4.4).

(42) as printed has no rate bound: from a large error the PD spring's energy becomes body
rate, the wheels take the body momentum, and with the paper's lightly damped gains
(ζ ≈ 0.02-0.03) the 140-deg S1 slew drives a wheel to 6000 rpm. The slew law is the
small-angle form of (42) written on the rotation vector φ = θ ê of the error q_R2B,

    τ = −(k_d,s / 2) ⊙ (ω_BR − ω_cmd) + ω_BN × C h,   ω_cmd = −(k_p / k_d,s) ⊙ φ,

with two changes for the slew:

* the commanded rate is scaled down (direction kept) so that the body momentum it needs,
  I ω_cmd, asks no healthy wheel for more than ``h_fraction`` of its momentum limit under
  the pseudo-inverse allocation (44): |C_a⁺ I ω_cmd|_∞ ≤ f h_max. Along a principal axis
  of the pyramid (43) that is ω_max,x = √3 f h_max / I_x, ω_max,y = √3 f h_max / I_y,
  ω_max,z = 2 f h_max / I_z;
* the rate gain is at least the one giving the damping ratio ``zeta_min`` with the
  preset's stiffness, k_d,s = max(k_d, 2 ζ_min √(2 k_p I)): a lightly damped preset
  cannot brake a bounded-rate slew (its rate-loop time constant 2 I / k_d is 518 s about
  x with the paper's k_d), so the paper gains hold the attitude in NOMINAL, the slew
  gets the damping.

Linearised about φ = 0 with ω_cmd unscaled the law is (42) with k_d,s (q_vec ≈ φ/2,
d/dt q_vec ≈ ω_BR/2). Inside the rate bound the body rate follows ω_cmd with the
first-order lag 2 I / k_d,s (12.6 s about x with the tuned gains), approaching a saturated
command from below, so |ω_BR| stays at the bound and the wheels below f h_max plus the
momentum they already hold and the orbit rate's I ω_RN (3 % of h_max).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fsw.control.actuators import H_MAX_WHEEL_Nms, _pinv
from fsw.control.attitude import C_RW, AttitudeGains, INERTIA_kgm2
from vleo_hil.gnc.orbit import cross3, norm3

FloatArray = NDArray[np.float64]

#: default share of the wheel momentum limit a slew may ask of a wheel, and the damping
#: floor of the slew (docs/fsw_algorithms.md section 4.4)
SLEW_H_FRACTION = 0.6
SLEW_ZETA_MIN = 0.7


def rotation_vector(q_R2B: FloatArray) -> FloatArray:
    """φ = θ ê of the error quaternion (scalar first), the shorter way round (θ ≤ π)."""
    q = np.asarray(q_R2B, dtype=float)
    s = 1.0 if q[0] >= 0 else -1.0
    v = s * q[1:4]
    n = norm3(v)
    if n < 1e-12:
        return 2.0 * v  # small angle: φ ≈ 2 q_vec
    return (2.0 * math.atan2(n, s * float(q[0])) / n) * v


def momentum_demand(omega_B_radps: FloatArray, failed: tuple[bool, ...] = (False,) * 4,
                    inertia_kgm2: FloatArray = INERTIA_kgm2, C: FloatArray = C_RW
                    ) -> float:
    """Largest wheel momentum [N m s] the body momentum I ω asks of a healthy wheel under
    the pseudo-inverse allocation (44): |C_a⁺ I ω|_∞."""
    avail = tuple(not f for f in failed)
    h = _pinv(C, avail) @ (np.asarray(inertia_kgm2, dtype=float) * omega_B_radps)
    return float(np.max(np.abs(h)))


def slew_rate_bound(axis_B: FloatArray, h_fraction: float = SLEW_H_FRACTION,
                    failed: tuple[bool, ...] = (False,) * 4,
                    inertia_kgm2: FloatArray = INERTIA_kgm2, C: FloatArray = C_RW,
                    h_max_Nms: float = H_MAX_WHEEL_Nms) -> float:
    """Largest body rate [rad/s] about ``axis_B`` whose momentum needs at most
    ``h_fraction`` of the wheel limit from any healthy wheel."""
    e = np.asarray(axis_B, dtype=float)
    n = norm3(e)
    if not (math.isfinite(n) and n > 0):
        raise ValueError(f"axis_B: a finite non-zero 3-vector, got {e!r}")
    return h_fraction * h_max_Nms / momentum_demand(e / n, failed, inertia_kgm2, C)


def slew_damping(gains: AttitudeGains, zeta_min: float = SLEW_ZETA_MIN,
                 inertia_kgm2: FloatArray = INERTIA_kgm2) -> FloatArray:
    """k_d,s = max(k_d, 2 ζ_min √(2 k_p I)) per axis [N m s]."""
    kp = np.asarray(gains.kp_Nm)
    return np.maximum(np.asarray(gains.kd_Nms),
                      2.0 * zeta_min * np.sqrt(2.0 * kp * np.asarray(inertia_kgm2, float)))


def slew_rate_command(q_R2B: FloatArray, gains: AttitudeGains,
                      h_fraction: float = SLEW_H_FRACTION, zeta_min: float = SLEW_ZETA_MIN,
                      failed: tuple[bool, ...] = (False,) * 4,
                      inertia_kgm2: FloatArray = INERTIA_kgm2, C: FloatArray = C_RW,
                      h_max_Nms: float = H_MAX_WHEEL_Nms) -> FloatArray:
    """ω_cmd [rad/s, body axes, relative to the reference] of the slew law."""
    kd = slew_damping(gains, zeta_min, inertia_kgm2)
    w = -(np.asarray(gains.kp_Nm) / kd) * rotation_vector(q_R2B)
    need = momentum_demand(w, failed, inertia_kgm2, C)
    cap = h_fraction * h_max_Nms
    return w * (cap / need) if need > cap else w


def slew_torque(q_R2B: FloatArray, omega_BR_B_radps: FloatArray,
                omega_BN_B_radps: FloatArray, h_RW_Nms: FloatArray, gains: AttitudeGains,
                h_fraction: float = SLEW_H_FRACTION, zeta_min: float = SLEW_ZETA_MIN,
                failed: tuple[bool, ...] = (False,) * 4,
                inertia_kgm2: FloatArray = INERTIA_kgm2, C: FloatArray = C_RW) -> FloatArray:
    """Commanded wheel body torque τ_RW [N m] of the slew law (module docstring)."""
    q = np.asarray(q_R2B, dtype=float)
    if q.shape != (4,) or not math.isfinite(q.sum()) or abs(norm3(q) - 1.0) > 1e-3:
        raise ValueError(f"q_R2B: expected a finite unit quaternion, got {q!r}")
    w_br = np.asarray(omega_BR_B_radps, dtype=float)
    w_bn = np.asarray(omega_BN_B_radps, dtype=float)
    h = np.asarray(h_RW_Nms, dtype=float)
    for name, a, n in (("omega_BR_B_radps", w_br, 3), ("omega_BN_B_radps", w_bn, 3),
                       ("h_RW_Nms", h, C.shape[1])):
        if a.shape != (n,) or not math.isfinite(a.sum()):
            raise ValueError(f"{name}: expected {n} finite values, got {a!r}")
    if not (0.0 < h_fraction <= 1.0) or not (math.isfinite(zeta_min) and zeta_min >= 0):
        raise ValueError(f"slew: 0 < h_fraction <= 1 and zeta_min >= 0, got {h_fraction!r},"
                         f" {zeta_min!r}")
    kd = slew_damping(gains, zeta_min, inertia_kgm2)
    w_cmd = slew_rate_command(q / norm3(q), gains, h_fraction, zeta_min, failed,
                              inertia_kgm2, C)
    return -0.5 * kd * (w_br - w_cmd) + cross3(w_bn, C @ h)


__all__ = ["SLEW_H_FRACTION", "SLEW_ZETA_MIN", "momentum_demand", "rotation_vector",
           "slew_damping", "slew_rate_bound", "slew_rate_command", "slew_torque"]
