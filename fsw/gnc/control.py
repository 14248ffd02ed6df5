"""GNC stage 6, attitude control: the wheel and magnetorquer commands of the mode, and the
net actuator torque and wheel momentum the filter predicts with next cycle. Pure.

SAFE: survival on the magnetorquers (fsw.safe_mode: B-dot, then the wings to the Sun),
wheels spun down. BOOT: rate damping (wheels + ω × B dipole; B-dot without a gyro).
ACQUIRE: the rate-bounded slew (fsw.control.slew); NOMINAL: the PD law (42); both on the
error to the reference with the integral term and
the magnetorquer feed-forward, allocation (44)-(46) over the healthy wheels, unloading
dipole (47)-(49).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from fsw import safe_mode
from fsw.control.actuators import (
    H_MAX_WHEEL_Nms,
    allocate_wheels,
    bdot_dipole,
    gyro_damping_dipole,
    rate_damping_torque,
    unloading_dipole,
)
from fsw.control.attitude import C_RW, attitude_torque
from fsw.control.slew import slew_torque
from fsw.gnc.common import FloatArray, vec
from fsw.gnc.config import GncConfig, ki_axes
from fsw.gnc.state import GncState
from fsw.nav import NavState
from fsw.nav import models as nm
from icd.events import FswEvent, event
from vleo_hil.gnc.orbit import cross3
from vleo_hil.messages import Mode


@dataclass(frozen=True, slots=True)
class ControlInputs:
    """What the controllers of stage 6 read (from stages 1, 3, 4 and 5)."""

    mode: Mode
    nav: NavState | None
    #: the filter carries the disturbance torque (fsw.gnc.estimation.has_disturbance_state)
    dist_state: bool
    w_meas_B_radps: FloatArray | None
    w_hat_B_radps: FloatArray | None
    B_B_T: FloatArray | None
    s_B: FloatArray | None
    h_wheels_Nms: FloatArray
    wheels_failed: tuple[bool, ...]
    gyro_ok: bool
    mtq_ok: bool
    mtq_live: FloatArray
    q_ref: FloatArray | None
    w_ref_radps: FloatArray | None
    err_deg: float
    dt_s: float


@dataclass(frozen=True, slots=True)
class Control:
    """Stage 6's commands and the filter's prediction inputs of the next cycle."""

    dipole_B_Am2: FloatArray
    hdot_Nm: FloatArray
    tau_wheels_B_Nm: FloatArray
    #: allocation scale (< 1: the wheel torque limit cut the command)
    scale: float
    #: ∫ q_vec dt of the reference error [s]
    att_integral_s: FloatArray
    safe_phase: str
    #: a wheel at 90 % of its momentum limit
    saturated: bool
    #: net actuator torque on the body (50) without the wheels' gyroscopic term, and the
    #: wheel momentum in body axes at mid-interval [N m, N m s]
    tau_applied_B_Nm: FloatArray
    h_mid_B_Nms: FloatArray
    events: tuple[FswEvent, ...]


def control_step(state: GncState, ci: ControlInputs, cfg: GncConfig) -> Control:
    """Stage 6: the actuator commands of ``ci.mode``."""
    events: list[FswEvent] = []
    mode, nav, dist_state, dt = ci.mode, ci.nav, ci.dist_state, ci.dt_s
    w_meas, w_hat, B_B, s_B, h = (ci.w_meas_B_radps, ci.w_hat_B_radps, ci.B_B_T, ci.s_B,
                                  ci.h_wheels_Nms)
    wheels_failed, gyro_ok, mtq_ok, mtq_live = ci.wheels_failed, ci.gyro_ok, ci.mtq_ok, ci.mtq_live
    q_ref, w_ref, err_deg = ci.q_ref, ci.w_ref_radps, ci.err_deg
    dipole = np.zeros(3)
    hdot = np.zeros(len(cfg.wheel_ids))
    tau_wheels = np.zeros(3)
    scale = 1.0
    integ = vec(state.att_integral_s) if mode in (Mode.ACQUIRE, Mode.NOMINAL) else np.zeros(3)
    wheels_ok = sum(1 for f in wheels_failed if not f)
    safe_phase = state.safe_phase if mode == Mode.SAFE else "damping"
    if mode == Mode.SAFE:
        # survival: magnetorquers only (B-dot, then the wings to the Sun), wheels spun
        # down; no filter needed (the gyro rate decides the phase, when there is one)
        old_phase = state.safe_phase if state.mode.mode == Mode.SAFE else ""
        w_gyro = None if w_meas is None else (
            w_meas - nav.x[nm.IB] if nav is not None else w_meas)
        safe_phase, dip, hdot = safe_mode.safe_control(
            state.safe_phase if state.mode.mode == Mode.SAFE else "damping", w_gyro, B_B,
            vec(state.B_prev_B_T) if state.B_prev_B_T is not None else None, dt, s_B, h,
            wheels_failed, dataclasses.replace(cfg.safe, m_max_Am2=cfg.dipole_max_Am2)
            if cfg.safe.m_max_Am2 != cfg.dipole_max_Am2 else cfg.safe)
        if mtq_ok:
            dipole = mtq_live * dip
        tau_wheels = -C_RW @ hdot
        if safe_phase != old_phase:
            events.append(event("safe_phase", phase=safe_phase, entry=not old_phase))
    elif mode == Mode.BOOT:
        if w_hat is not None and gyro_ok:
            w_rel = w_hat
            if wheels_ok >= 3:
                alloc = allocate_wheels(rate_damping_torque(w_rel, cfg.safe_rate_gain_Nms),
                                        wheels_failed, h)
                hdot, tau_wheels, scale = alloc.hdot_Nm, alloc.tau_B_Nm, alloc.scale
            if B_B is not None and mtq_ok:
                dipole = mtq_live * gyro_damping_dipole(w_rel, B_B,
                                                        m_max_Am2=cfg.dipole_max_Am2)
        elif B_B is not None and state.B_prev_B_T is not None and mtq_ok:
            dipole = mtq_live * bdot_dipole(B_B, vec(state.B_prev_B_T), dt,
                                            cfg.bdot_gain_Am2sT, m_max_Am2=cfg.dipole_max_Am2)
    elif q_ref is not None and w_ref is not None and nav is not None:
        if B_B is not None and mtq_ok:
            dipole = mtq_live * unloading_dipole(B_B, h, k_MT=cfg.k_MT_per_s,
                                                 m_max_Am2=cfg.dipole_max_Am2)
        if mode == Mode.ACQUIRE and cfg.acquire_law == "slew":
            # bounded-rate slew: (42)'s spring energy would become more body momentum
            # than the wheels hold (docs/fsw_algorithms.md section 4.4)
            tau = slew_torque(q_ref, w_ref, nav.x[nm.IW], h, cfg.gains, cfg.slew_h_fraction,
                              cfg.slew_zeta_min, wheels_failed)
        else:
            tau = attitude_torque(q_ref, w_ref, nav.x[nm.IW], h, cfg.gains)
        if dist_state:
            tau = tau - nav.x[nm.ID]  # the wheels counter the estimated disturbance
        if cfg.mtq_feedforward and B_B is not None:
            # the wheels take the known unloading torque m × B at once (it is how the
            # momentum leaves them), so the integrator below sees only aero + gravity
            tau = tau - cross3(dipole, B_B)
        if err_deg < cfg.integral_below_deg and cfg.ki_Nms > 0:
            qv = q_ref[1:4] * (1.0 if q_ref[0] >= 0 else -1.0)
            lim = cfg.integral_max_Nm / ki_axes(cfg)
            integ = np.clip(integ + qv * dt, -lim, lim)
            tau = tau - ki_axes(cfg) * integ  # PID extension of (42): constant aero torque
        alloc = allocate_wheels(tau, wheels_failed, h)
        hdot, tau_wheels, scale = alloc.hdot_Nm, alloc.tau_B_Nm, alloc.scale
    saturated = bool(np.any(np.abs(h) >= 0.9 * H_MAX_WHEEL_Nms))
    # net actuator torque on the body (50) without the wheels' gyroscopic term −ω × C h,
    # which the filter evaluates itself from h (its ∂/∂ω belongs in the Jacobian): the
    # prediction inputs of the next cycle
    tau_applied = tau_wheels
    h_mid_B = C_RW @ (h + 0.5 * cfg.dt_s * hdot)
    if B_B is not None:
        tau_applied = tau_applied + cross3(dipole, B_B)
    if mode in (Mode.ACQUIRE, Mode.NOMINAL) and not dist_state:
        # without the disturbance state, the attitude integrator's steady state stands for
        # the disturbance torque the wheels counter: τ_d ≈ k_i ∫q_vec, aero + gravity
        # gradient with the feed-forward; without it, also m × B, then not added twice
        tau_applied = tau_applied + ki_axes(cfg) * integ
        if not cfg.mtq_feedforward and B_B is not None:
            tau_applied = tau_applied - cross3(dipole, B_B)
    return Control(dipole_B_Am2=dipole, hdot_Nm=hdot, tau_wheels_B_Nm=tau_wheels, scale=scale,
                   att_integral_s=integ, safe_phase=safe_phase, saturated=saturated,
                   tau_applied_B_Nm=tau_applied, h_mid_B_Nms=h_mid_B, events=tuple(events))
