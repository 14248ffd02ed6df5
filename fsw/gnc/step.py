"""The flight software's GNC cycle as one pure step (no I/O, no clock, no globals):

    state, commands, telemetry = gnc_step(state, inputs, t_ns, config, ground)

``inputs`` hold the latest samples of every device as plain :mod:`vleo_hil.messages`
messages (a sample is used once: only if its ``t_ns`` is newer than the last one used).
Order inside a cycle:

1. device watchdogs: a device whose last sample is older than its timeout is failed
   (it recovers when it speaks again);
2. ground commands (SET_MODE, THRUSTER_ENABLE, SET_VOLTAGE, SET_ORBIT_TARGET, PING);
3. navigation (fsw.nav.nav_step, MEKF by default): gyro, star trackers (sample times
   brought to ``t_ns`` with the gyro rate), the sun-sensor fallback (TRIAD from Sun +
   magnetometer against fsw.refmodels when no tracker is valid), GPS (propagated from its
   fix time to ``t_ns``); the torque of the previous cycle is the prediction input;
4. mode logic (fsw.modes);
5. control: SAFE/BOOT rate damping (wheels + ω × B dipole, B-dot without a gyro);
   ACQUIRE/NOMINAL PD law (42) on the error to the reference (VNB, or the wind-aligned
   frame with ``reference="wind"``) with the integral term and the magnetorquer
   feed-forward, allocation (44)-(46) over the healthy wheels, unloading dipole
   (47)-(49); NOMINAL with the thruster enabled: (57) on the mean elements (integral held
   when GPS is stale).

See docs/fsw.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from fsw import fdir
from fsw.gnc.commands import commands_step
from fsw.gnc.common import (
    IDENTITY,
    NS,
    RPM_TO_RADPS,
    t3,
    t4,
)
from fsw.gnc.config import (
    GncConfig,
    GroundRequest,
)
from fsw.gnc.control import ControlInputs, control_step
from fsw.gnc.estimation import estimation_step, has_disturbance_state
from fsw.gnc.health import health_step, saturation_forecast
from fsw.gnc.measurements import (
    _time_scales,
    measurements_step,
    triad_q_ECI2B,
)
from fsw.gnc.mode_logic import mode_step, pointing_error
from fsw.gnc.orbit import orbit_law_step
from fsw.gnc.state import GncCommands, GncInputs, GncState, GncTelemetry
from fsw.nav import models as nm
from vleo_hil.messages import (
    Mode,
)

# --------------------------------------------------------------------------- the step


def gnc_step(state: GncState, inputs: GncInputs, t_ns: int, config: GncConfig,
             ground: Sequence[GroundRequest] = ()) -> tuple[GncState, GncCommands,
                                                            GncTelemetry]:
    """One GNC cycle at ``t_ns`` (see the module docstring)."""
    if not isinstance(t_ns, int) or t_ns < 0:
        raise ValueError(f"t_ns: a non-negative integer, got {t_ns!r}")
    if state.t_last_ns is not None and t_ns <= state.t_last_ns:
        raise ValueError(f"t_ns {t_ns} not after the previous cycle {state.t_last_ns}")
    cfg = config
    p = cfg.nav
    ts = _time_scales(cfg.epoch_utc)
    events: list[str] = []
    t_start = t_ns if state.t_start_ns is None else state.t_start_ns
    dt = cfg.dt_s if state.t_last_ns is None else (t_ns - state.t_last_ns) / NS

    # ---- 1. FDIR on the inputs: fresh samples, watchdogs, tracking checks
    hl = health_step(state, inputs, t_ns, t_start, cfg)
    events.extend(hl.events)
    gyro_ok, mtq_ok = hl.gyro_ok, hl.mtq_ok
    wheel_h_prev, dh_unexp = hl.wheel_h_prev, hl.dh_unexpected_Nms
    mtq_live, wheels_failed, failed = hl.mtq_live, hl.wheels_failed, hl.failed

    # ---- 2. ground commands
    co = commands_step(state, cfg, ground)
    events.extend(co.events)
    mstate = state.mode
    a_tgt, e_tgt, thr = co.a_target_m, co.e_target, co.thruster_enabled
    manual_V, orbit_state = co.manual_voltage_V, co.orbit
    results, reasons = list(co.results), list(co.reasons)
    pending_modes = co.pending_modes

    # ---- 3. measurements
    ms = measurements_step(state, hl, inputs, t_ns, cfg, ts)
    w_meas, s_B, B_B = ms.w_meas_B_radps, ms.s_B, ms.B_B_T
    h, h_frac = ms.h_wheels_Nms, ms.h_fraction

    # ---- 4. estimation
    es = estimation_step(state, ms, wheels_failed, dh_unexp, dt, t_ns, cfg, ts)
    events.extend(es.events)
    dist_state = has_disturbance_state(cfg)
    nav, nav_out, source = es.nav, es.nav_out, es.attitude_source
    nis_st_avg, degraded_until = es.nis_st_avg, es.degraded_until_ns
    gps_used_ns, rejected_cycles, resets = es.gps_used_ns, es.rejected_cycles, es.resets
    safe_resets, holdoff_until = es.safe_nav_resets, es.nav_holdoff_until_ns
    ever = es.ever_navigated

    # FDIR: the wheel-saturation forecast from the momentum trend
    forecast, min_to_sat, fc_events = saturation_forecast(state.forecast, t_ns, h,
                                                          wheels_failed, cfg)
    events.extend(fc_events)

    # ---- 5. modes
    pt = pointing_error(nav, w_meas, cfg)
    d, w_hat, q_ref, w_ref = pt.derived, pt.w_hat_B_radps, pt.q_ref, pt.w_ref_radps
    err_deg = pt.err_deg
    mo = mode_step(state, pt, nav is not None, ever, gyro_ok, wheels_failed, h_frac,
                   pending_modes, tuple(results), tuple(reasons), t_ns, cfg)
    events.extend(mo.events)
    mstate, reason, results, reasons = mo.mode, mo.reason, list(mo.results), list(mo.reasons)
    transitions, safe_entries = mo.transitions, mo.safe_entries
    mode = mstate.mode

    # ---- 6. attitude control
    ct = control_step(state, ControlInputs(
        mode=mode, nav=nav, dist_state=dist_state, w_meas_B_radps=w_meas, w_hat_B_radps=w_hat,
        B_B_T=B_B, s_B=s_B, h_wheels_Nms=h, wheels_failed=wheels_failed, gyro_ok=gyro_ok,
        mtq_ok=mtq_ok, mtq_live=mtq_live, q_ref=q_ref, w_ref_radps=w_ref, err_deg=err_deg,
        dt_s=dt), cfg)
    events.extend(ct.events)
    dipole, hdot, scale, integ = ct.dipole_B_Am2, ct.hdot_Nm, ct.scale, ct.att_integral_s
    safe_phase, saturated = ct.safe_phase, ct.saturated
    tau_applied, h_mid_B = ct.tau_applied_B_Nm, ct.h_mid_B_Nms

    # ---- 7. orbit law
    oc = orbit_law_step(orbit_state, d, mode, thr, manual_V, state.voltage_V, a_tgt, e_tgt,
                        gps_used_ns, t_ns, dt, cfg)
    orbit_state, volt, unclipped, enable = oc.orbit, oc.voltage_V, oc.unclipped_V, oc.enable

    # per-orbit figures of the hold (only while pointing, with a navigation solution)
    orbit_stats = state.orbit_stats
    fig = None
    if mode in (Mode.ACQUIRE, Mode.NOMINAL) and d is not None and nav is not None:
        tau_res = (nav.x[nm.ID] if dist_state else cfg.ki_Nms * integ)
        period = 2.0 * math.pi * math.sqrt(d.a_mean_m ** 3 / p.mu_m3ps2) \
            if d.a_mean_m > 0 else 5400.0
        rpm = tuple(float(x) / (cfg.wheel_inertia_kgm2 * RPM_TO_RADPS) for x in h)
        orbit_stats, fig = fdir.orbit_stats_step(orbit_stats, t_ns / NS, period,
                                                 t3(tau_res), rpm, t3(dipole),
                                                 cfg.dipole_max_Am2)
        if fig is not None:
            events.append(fig.text())
    elif orbit_stats.t0_s is not None:  # a hold ended: the partial orbit is dropped
        orbit_stats = fdir.OrbitStats(number=orbit_stats.number, last=orbit_stats.last)

    new_state = GncState(
        nav=nav, mode=mstate, ever_navigated=ever, t_last_ns=t_ns, t_start_ns=t_start,
        last_ns=hl.last_ns, failed=failed, tau_applied_B_Nm=t3(tau_applied),
        h_wheels_B_Nms=t3(h_mid_B),
        dipole_cmd_prev=(t3(dipole), state.dipole_cmd_prev[0] if state.dipole_cmd_prev
                         is not None else t3(dipole)),
        mtq_off_track=hl.mtq_off_track, mtq_axes_failed=hl.mtq_axes_failed,
        B_prev_B_T=t3(B_B) if B_B is not None else None, orbit=orbit_state,
        a_target_m=a_tgt, e_target=e_tgt, thruster_enabled=thr, manual_voltage_V=manual_V,
        voltage_V=volt, gps_used_ns=gps_used_ns, rejected_cycles=rejected_cycles,
        resets=resets, transitions=transitions, att_integral_s=t3(integ),
        wheel_h_prev=wheel_h_prev,
        wheel_hdot_cmd=(tuple(float(x) for x in hdot),
                        state.wheel_hdot_cmd[0] if state.wheel_hdot_cmd is not None
                        else tuple(float(x) for x in hdot)),
        wheel_off_track=hl.wheel_off_track, wheels_latched=hl.wheels_latched,
        ppu_flags=hl.ppu_flags,
        nis_st_avg=nis_st_avg, degraded_until_ns=degraded_until,
        gps_fix=hl.gps_fix, safe_phase=safe_phase, forecast=forecast, orbit_stats=orbit_stats,
        safe_entries=safe_entries, safe_nav_resets=safe_resets,
        nav_holdoff_until_ns=holdoff_until)
    cmds = GncCommands(t4(hdot), t3(dipole), float(volt), enable)
    nan15 = (math.nan,) * 15
    tm = GncTelemetry(
        t_ns=t_ns, mode=mode, mode_reason=reason, nav_valid=nav is not None,
        x=tuple(float(v) for v in nav.x) if nav is not None else (math.nan,) * 16,
        sigma_err=tuple(float(v) for v in nav_out.sigma_err) if nav_out is not None else nan15,
        nis=tuple(nav_out.nis) if nav_out is not None else (math.nan,) * 4,
        used=tuple(nav_out.used) if nav_out is not None else (False,) * 4,
        attitude_source=source,
        q_VNB2B=t4(d.q_VNB2B) if d is not None else IDENTITY,
        omega_BV_B_radps=t3(d.omega_BV_B_radps) if d is not None else (0.0, 0.0, 0.0),
        pointing_err_deg=err_deg,
        a_osc_m=d.elements.a_m if d is not None else math.nan,
        e_osc=d.elements.e if d is not None else math.nan,
        a_mean_m=d.a_mean_m if d is not None else math.nan,
        e_mean=d.e_mean if d is not None else math.nan,
        a_target_m=a_tgt, e_target=e_tgt, voltage_V=float(volt),
        voltage_unclipped_V=float(unclipped), orbit_integral_ms=orbit_state.integral_ms,
        thruster_enabled=enable, h_RW_Nms=t4(h),
        wheel_scale=float(scale),
        wheels_failed=(wheels_failed[0], wheels_failed[1], wheels_failed[2], wheels_failed[3]),
        wheel_saturated=saturated, dipole_B_Am2=t3(dipole), failed=failed,
        device_ok=inputs.device_ok, command_results=tuple(results), events=tuple(events),
        command_reasons=tuple(reasons),
        reference=cfg.reference, q_R2B=t4(q_ref) if q_ref is not None else IDENTITY,
        q_norm_before=float(nav_out.q_norm_before) if nav_out is not None else 1.0,
        minutes_to_saturation=min_to_sat, safe_phase=safe_phase if mode == Mode.SAFE else "",
        failed_holds=mstate.failed_holds, safe_gave_up=mstate.gave_up,
        orbit=orbit_stats.last, safe_entries=safe_entries, nav_resets=resets)
    return new_state, cmds, tm


__all__ = ["gnc_step", "triad_q_ECI2B"]
