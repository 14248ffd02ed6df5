"""Reaction wheels (43)-(46) and magnetorquers (49) as small pure functions.

Wheel momenta ``h_RW`` are relative to the body (``I_RW Ω``); the wheel motor torque of
wheel i is ``ḣ_i``. Saturation rules (docs/model.md section 5):

* torque (45): ``|ḣ_i| ≤ τ_max`` (1.5e-3 N m);
* speed (46): ``|Ω_i| ≤ Ω_max`` (6000 rpm). Over a step of length ``dt`` with the motor
  torque held, ḣ_i is limited so that ``h_i + ḣ_i dt`` stays inside ``±I_RW Ω_max``: a
  wheel at its limit delivers no further torque in that direction, and the momentum
  exchange stays exact (no clipping of the state, which would break conservation).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sim_server.params import SpacecraftParams

FloatArray = NDArray[np.float64]

MODE_IDLE = 0
MODE_TORQUE = 1
MODE_SPEED = 2


def wheel_rates_from_body_torque(tau_RW_B_Nm: FloatArray, C_RW: FloatArray) -> FloatArray:
    """Wheel momentum rates for a commanded body torque, ḣ_RW = −C_RW⁺ τ_RW (44) [N m]."""
    tau = np.asarray(tau_RW_B_Nm, dtype=float)
    if tau.shape != (3,) or not np.all(np.isfinite(tau)):
        raise ValueError(f"tau_RW_B_Nm: expected 3 finite numbers, got {tau_RW_B_Nm!r}")
    return np.asarray(-np.linalg.pinv(np.asarray(C_RW, dtype=float)) @ tau)


@njit(cache=True)
def wheel_motor_torques_core(
    h_Nms: FloatArray,
    mode: FloatArray,
    torque_cmd_Nm: FloatArray,
    speed_cmd_radps: FloatArray,
    dt_s: float,
    tau_max_Nm: float,
    h_max_Nms: float,
    I_RW_kgm2: float,
    speed_loop_s: float,
) -> FloatArray:
    """Motor torques ḣ_i held over ``dt_s`` after torque (45) and speed (46) saturation."""
    n = h_Nms.shape[0]
    out = np.zeros(n)
    w_max = h_max_Nms / I_RW_kgm2
    for i in range(n):
        m = int(mode[i])
        if m == MODE_TORQUE:
            tau = torque_cmd_Nm[i]
        elif m == MODE_SPEED:
            w_cmd = min(max(speed_cmd_radps[i], -w_max), w_max)
            # first-order speed loop that does not overshoot within one step
            tau = I_RW_kgm2 * (w_cmd - h_Nms[i] / I_RW_kgm2) / max(speed_loop_s, dt_s)
        else:
            tau = 0.0
        tau = min(max(tau, -tau_max_Nm), tau_max_Nm)  # (45)
        hi = (h_max_Nms - h_Nms[i]) / dt_s  # (46)
        lo = (-h_max_Nms - h_Nms[i]) / dt_s
        tau = min(max(tau, min(lo, 0.0)), max(hi, 0.0))
        out[i] = tau
    return out


def wheel_motor_torques(
    h_RW_Nms: FloatArray,
    mode: FloatArray,
    torque_cmd_Nm: FloatArray,
    speed_cmd_rpm: FloatArray,
    dt_s: float,
    params: SpacecraftParams,
) -> FloatArray:
    """Saturated wheel motor torques ḣ_RW [N m] for per-wheel commands held over ``dt_s``.

    Args:
        h_RW_Nms: wheel momenta relative to the body (4,) [N m s].
        mode: per-wheel mode (4,) 0 idle, 1 torque, 2 speed (:class:`WheelMode` values).
        torque_cmd_Nm: torque command per wheel (used in torque mode) [N m].
        speed_cmd_rpm: speed command per wheel (used in speed mode) [rpm].
        dt_s: hold time [s] (> 0).
        params: spacecraft parameters (limits and wheel inertia).
    """
    if not dt_s > 0.0:
        raise ValueError(f"dt_s: must be > 0, got {dt_s}")
    arrays = {}
    for name, val in (("h_RW_Nms", h_RW_Nms), ("mode", mode), ("torque_cmd_Nm", torque_cmd_Nm),
                      ("speed_cmd_rpm", speed_cmd_rpm)):
        a = np.asarray(val, dtype=float)
        if a.shape != (4,) or not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: expected 4 finite numbers, got {val!r}")
        arrays[name] = a
    if np.any(~np.isin(arrays["mode"], (MODE_IDLE, MODE_TORQUE, MODE_SPEED))):
        raise ValueError(f"mode: each wheel mode must be 0, 1 or 2, got {mode!r}")
    return np.asarray(
        wheel_motor_torques_core(
            arrays["h_RW_Nms"], arrays["mode"], arrays["torque_cmd_Nm"],
            arrays["speed_cmd_rpm"] * (2.0 * np.pi / 60.0), float(dt_s),
            params.wheel_torque_max_Nm, params.wheel_h_max_Nms, params.I_RW_kgm2,
            params.wheel_speed_loop_time_s,
        )
    )


def wheel_speed_rpm(h_RW_Nms: FloatArray, params: SpacecraftParams) -> FloatArray:
    """Wheel speeds relative to the body [rpm] from their momenta."""
    return np.asarray(h_RW_Nms, dtype=float) / params.I_RW_kgm2 * (60.0 / (2.0 * np.pi))


def clip_dipole(m_B_Am2: FloatArray, params: SpacecraftParams) -> FloatArray:
    """Magnetorquer dipole clipped per axis to ±dipole_max_Am2 (section 5) [A m²]."""
    m = np.asarray(m_B_Am2, dtype=float)
    if m.shape != (3,) or not np.all(np.isfinite(m)):
        raise ValueError(f"dipole_B_Am2: expected 3 finite numbers, got {m_B_Am2!r}")
    return np.clip(m, -params.dipole_max_Am2, params.dipole_max_Am2)


def magnetorquer_torque(m_B_Am2: FloatArray, B_B_T: FloatArray) -> FloatArray:
    """Magnetic torque τ_MT = m × B (49) [N m], both in body axes."""
    return np.cross(np.asarray(m_B_Am2, dtype=float), np.asarray(B_B_T, dtype=float))
