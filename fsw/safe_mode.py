"""The survival SAFE mode's control (pure functions; docs/fsw_algorithms.md section 4.3).

SAFE needs no navigation filter and no wheel torque:

1. ``damping``: B-dot on the magnetometer, m = −k Ḃ_B (fsw.control.actuators.bdot_dipole),
   until the gyro says |ω| is below ``sun_enter_rate``;
2. ``sun``: the power-safe attitude, the wings' normal n = −y_B onto the Sun seen by the
   sun sensors, with the magnetorquers only: the wanted torque τ = k_p (n × ŝ) − k_d ω is
   projected on the plane normal to B, m = (B × τ)/|B|² (clipped per axis), since m × B
   can only act there. The rotation about the Sun line is left free (it changes no power).
   Without a Sun (eclipse, sensors failed) or without the gyro it stays in ``damping``.

Meanwhile the wheels are spun down slowly, ḣ_i = −sign(h_i) min(|h_i|/τ, ḣ_max): the
momentum they hand to the body is what the damping removes through the magnetorquers.
ḣ_max = 1e-6 N m (a saturated wheel takes 5 h): measured on ``wings_up`` in the
in-process loop, 1e-6 keeps the wings within 8° of the Sun (power ≥ 99 W) over 47 min of
SAFE, 2e-6 loses the Sun after 30 min and 4e-6 after 20 min (the transferred momentum and
the wheels' gyroscopic coupling then ask more than the torquers give).

Re-acquisition back-off (fsw.modes): attempt k waits ``backoff_s[k]`` after the SAFE entry,
and after the last one the FSW stays SAFE and says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fsw.control.actuators import M_MAX_Am2, bdot_dipole, clip_dipole
from vleo_hil.gnc.orbit import cross3

FloatArray = NDArray[np.float64]
#: the wings' normal in body axes (docs/model.md section 1: n_SA,B = [0, −1, 0])
N_WINGS_B = np.array([0.0, -1.0, 0.0])


@dataclass(frozen=True, slots=True)
class SafeParams:
    """Gains and thresholds of the survival SAFE control.

    k_p, k_d: with the mean projection on the plane normal to B (2/3 of the torque for a
    field sweeping all directions) the small-angle loop about an axis of inertia I has
    ω_n = √(2 k_p / 3I), ζ = (2/3) k_d / (2 I ω_n); the defaults give ω_n ≈ 1.2e-3 rad/s
    and ζ ≈ 0.6 at I = 0.45 kg m². Higher gains are worse, not better: with ω_n near the
    field's sweep rate (twice the orbit rate, 2.3e-3 rad/s) the projection pumps the
    motion (parametric), and a k_d that clips the dipole loses the damping; measured in
    tests/fsw/test_safe_mode.py (k_p 1e-6, k_d 1e-3: 0.2° after 2 h; k_p 5e-6, k_d 3e-3:
    no convergence).
    """

    bdot_gain_Am2sT: float = 2e5
    k_p_Nm: float = 1e-6
    k_d_Nms: float = 1e-3
    #: |ω| below which the Sun is acquired (hysteresis: back to damping above 2×) [rad/s]
    sun_enter_rate_radps: float = math.radians(0.5)
    #: wheel spin-down: time constant [s] and per-wheel torque ceiling [N m]
    spin_down_tau_s: float = 600.0
    spin_down_max_Nm: float = 1e-6
    m_max_Am2: float = M_MAX_Am2

    def __post_init__(self) -> None:
        for name in ("bdot_gain_Am2sT", "k_p_Nm", "k_d_Nms", "sun_enter_rate_radps",
                     "spin_down_tau_s", "spin_down_max_Nm", "m_max_Am2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SafeParams.{name}: positive, got {v!r}")


def backoff_s(attempt: int, schedule_s: tuple[float, ...]) -> float | None:
    """Wait before re-acquisition attempt ``attempt`` (0-based) after a SAFE entry, or
    None when the attempts are used up (stay SAFE)."""
    if attempt < 0:
        raise ValueError(f"attempt: non-negative, got {attempt}")
    return float(schedule_s[attempt]) if attempt < len(schedule_s) else None


def sun_pointing_dipole(s_B: FloatArray, omega_B_radps: FloatArray, B_B_T: FloatArray,
                        p: SafeParams, n_B: FloatArray = N_WINGS_B) -> FloatArray:
    """Magnetorquer dipole turning ``n_B`` onto the Sun direction ``s_B`` with rate
    damping: τ = k_p (n × ŝ) − k_d ω, m = (B × τ)/|B|², clipped per axis."""
    s = np.asarray(s_B, dtype=float)
    w = np.asarray(omega_B_radps, dtype=float)
    B = np.asarray(B_B_T, dtype=float)
    ns = float(np.linalg.norm(s))
    b2 = float(B @ B)
    if not (ns > 0 and b2 > 0 and np.all(np.isfinite(w))):
        raise ValueError("sun_pointing_dipole: a Sun direction, a field and a finite rate")
    tau = p.k_p_Nm * cross3(n_B, s / ns) - p.k_d_Nms * w
    return clip_dipole(cross3(B, tau) / b2, p.m_max_Am2)


def spin_down(h_Nms: FloatArray, failed: tuple[bool, ...], p: SafeParams) -> FloatArray:
    """Wheel momentum rates [N m] that bring each healthy wheel slowly to rest."""
    h = np.asarray(h_Nms, dtype=float)
    rate = np.minimum(np.abs(h) / p.spin_down_tau_s, p.spin_down_max_Nm)
    out = -np.sign(h) * rate
    out[np.array(failed, dtype=bool)] = 0.0
    return out


def safe_control(phase: str, omega_B_radps: FloatArray | None, B_B_T: FloatArray | None,
                 B_prev_B_T: FloatArray | None, dt_s: float, s_B: FloatArray | None,
                 h_Nms: FloatArray, failed: tuple[bool, ...], p: SafeParams
                 ) -> tuple[str, FloatArray, FloatArray]:
    """One SAFE cycle: (phase, dipole [A m²], wheel ḣ [N m]). ``phase`` is the previous
    one ("damping" or "sun"); the gyro rate decides the switch with hysteresis."""
    rate = float(np.linalg.norm(omega_B_radps)) if omega_B_radps is not None else math.inf
    if phase == "sun":
        new = "sun" if rate < 2 * p.sun_enter_rate_radps else "damping"
    else:
        new = "sun" if rate < p.sun_enter_rate_radps else "damping"
    if s_B is None or omega_B_radps is None:
        new = "damping"
    dipole = np.zeros(3)
    if B_B_T is not None:
        if new == "sun" and s_B is not None and omega_B_radps is not None:
            dipole = sun_pointing_dipole(s_B, omega_B_radps, B_B_T, p)
        elif B_prev_B_T is not None:
            dipole = bdot_dipole(B_B_T, B_prev_B_T, dt_s, p.bdot_gain_Am2sT,
                                 m_max_Am2=p.m_max_Am2)
    return new, dipole, spin_down(h_Nms, failed, p)


__all__ = ["N_WINGS_B", "SafeParams", "backoff_s", "safe_control", "spin_down",
           "sun_pointing_dipole"]
