"""The flight software's GNC cycle as one pure step (no I/O, no clock, no globals):

    state, commands, telemetry = gnc_step(state, inputs, t_ns, config, ground)

``inputs`` hold the latest samples of every device as plain :mod:`vleo_hil.messages`
messages (a sample is used once: only if its ``t_ns`` is newer than the last one used).
The step is a pipeline of pure stages, each in its own module with typed outputs:

1. FDIR on the inputs (:mod:`fsw.gnc.health`): fresh samples, device watchdogs (a device
   whose last sample is older than its timeout is failed; it recovers when it speaks
   again), the wheel and magnetorquer tracking checks;
2. ground commands (:mod:`fsw.gnc.commands`: SET_MODE, THRUSTER_ENABLE, SET_VOLTAGE,
   SET_ORBIT_TARGET, PING);
3. measurements (:mod:`fsw.gnc.measurements`): star trackers brought to the step time,
   Sun, field, GPS propagated from its fix time, wheel momenta;
4. estimation (:mod:`fsw.gnc.estimation`, fsw.nav.nav_step, MEKF by default): filter
   start, step (the sun-sensor TRIAD when no tracker is valid; the torque of the previous
   cycle is the prediction input), health check and reset; then the wheel-saturation
   forecast (:func:`fsw.gnc.health.saturation_forecast`);
5. modes (:mod:`fsw.gnc.mode_logic`, fsw.modes): the error to the reference, ground
   SET_MODE, automatic transitions;
6. attitude control (:mod:`fsw.gnc.control`): SAFE survival, BOOT rate damping,
   ACQUIRE/NOMINAL PD law (42) with the integral term and the magnetorquer feed-forward,
   allocation (44)-(46), unloading dipole (47)-(49);
7. orbit law (:mod:`fsw.gnc.orbit`): (57) on the mean elements, thruster only in NOMINAL;
8. telemetry (:mod:`fsw.gnc.telemetry`): per-orbit figures, the cycle's telemetry.

See docs/fsw.md.
"""

from __future__ import annotations

from collections.abc import Sequence

from fsw.gnc.commands import commands_step
from fsw.gnc.common import NS, t3, t4
from fsw.gnc.config import GncConfig, GroundRequest
from fsw.gnc.control import ControlInputs, control_step
from fsw.gnc.estimation import estimation_step, has_disturbance_state
from fsw.gnc.health import health_step, saturation_forecast
from fsw.gnc.measurements import measurements_step, time_scales
from fsw.gnc.mode_logic import mode_step, pointing_error
from fsw.gnc.orbit import orbit_law_step
from fsw.gnc.state import GncCommands, GncInputs, GncState, GncTelemetry
from fsw.gnc.telemetry import CycleOutputs, orbit_figures_step, telemetry_step


def gnc_step(state: GncState, inputs: GncInputs, t_ns: int, config: GncConfig,
             ground: Sequence[GroundRequest] = ()) -> tuple[GncState, GncCommands,
                                                            GncTelemetry]:
    """One GNC cycle at ``t_ns`` (see the module docstring)."""
    if not isinstance(t_ns, int) or t_ns < 0:
        raise ValueError(f"t_ns: a non-negative integer, got {t_ns!r}")
    if state.t_last_ns is not None and t_ns <= state.t_last_ns:
        raise ValueError(f"t_ns {t_ns} not after the previous cycle {state.t_last_ns}")
    cfg = config
    ts = time_scales(cfg.epoch_utc)
    t_start = t_ns if state.t_start_ns is None else state.t_start_ns
    dt = cfg.dt_s if state.t_last_ns is None else (t_ns - state.t_last_ns) / NS
    dist_state = has_disturbance_state(cfg)

    hl = health_step(state, inputs, t_ns, t_start, cfg)                          # 1
    co = commands_step(state, cfg, ground)                                       # 2
    ms = measurements_step(state, hl, inputs, t_ns, cfg, ts)                     # 3
    es = estimation_step(state, ms, hl.wheels_failed, hl.dh_unexpected_Nms, dt,  # 4
                         t_ns, cfg, ts)
    h = ms.h_wheels_Nms
    forecast, min_to_sat, fc_events = saturation_forecast(state.forecast, t_ns, h,
                                                          hl.wheels_failed, cfg)
    pt = pointing_error(es.nav, ms.w_meas_B_radps, cfg)                          # 5
    mo = mode_step(state, pt, es.nav is not None, es.ever_navigated, hl.gyro_ok,
                   hl.wheels_failed, ms.h_fraction, co.pending_modes, co.results,
                   co.reasons, t_ns, cfg)
    mode = mo.mode.mode
    ct = control_step(state, ControlInputs(                                      # 6
        mode=mode, nav=es.nav, dist_state=dist_state, w_meas_B_radps=ms.w_meas_B_radps,
        w_hat_B_radps=pt.w_hat_B_radps, B_B_T=ms.B_B_T, s_B=ms.s_B, h_wheels_Nms=h,
        wheels_failed=hl.wheels_failed, gyro_ok=hl.gyro_ok, mtq_ok=hl.mtq_ok,
        mtq_live=hl.mtq_live, q_ref=pt.q_ref, w_ref_radps=pt.w_ref_radps,
        err_deg=pt.err_deg, dt_s=dt), cfg)
    oc = orbit_law_step(co.orbit, pt.derived, mode, co.thruster_enabled,          # 7
                        co.manual_voltage_V, state.voltage_V, co.a_target_m, co.e_target,
                        es.gps_used_ns, t_ns, dt, cfg)
    orbit_stats, orbit_events = orbit_figures_step(                              # 8
        state.orbit_stats, mode, pt.derived, es.nav, dist_state, ct.att_integral_s, h,
        ct.dipole_B_Am2, t_ns, cfg)
    # the events in the order of the stages (the forecast's after the filter's)
    events = (*hl.events, *co.events, *es.events, *fc_events, *mo.events, *ct.events,
              *orbit_events)

    dipole, hdot = ct.dipole_B_Am2, ct.hdot_Nm
    B_B = ms.B_B_T
    new_state = GncState(
        nav=es.nav, mode=mo.mode, ever_navigated=es.ever_navigated, t_last_ns=t_ns,
        t_start_ns=t_start, last_ns=hl.last_ns, failed=hl.failed,
        tau_applied_B_Nm=t3(ct.tau_applied_B_Nm), h_wheels_B_Nms=t3(ct.h_mid_B_Nms),
        dipole_cmd_prev=(t3(dipole), state.dipole_cmd_prev[0] if state.dipole_cmd_prev
                         is not None else t3(dipole)),
        mtq_off_track=hl.mtq_off_track, mtq_axes_failed=hl.mtq_axes_failed,
        B_prev_B_T=t3(B_B) if B_B is not None else None, orbit=oc.orbit,
        a_target_m=co.a_target_m, e_target=co.e_target, thruster_enabled=co.thruster_enabled,
        manual_voltage_V=co.manual_voltage_V, voltage_V=oc.voltage_V,
        gps_used_ns=es.gps_used_ns, rejected_cycles=es.rejected_cycles, resets=es.resets,
        transitions=mo.transitions, att_integral_s=t3(ct.att_integral_s),
        wheel_h_prev=hl.wheel_h_prev,
        wheel_hdot_cmd=(tuple(float(x) for x in hdot),
                        state.wheel_hdot_cmd[0] if state.wheel_hdot_cmd is not None
                        else tuple(float(x) for x in hdot)),
        wheel_off_track=hl.wheel_off_track, wheels_latched=hl.wheels_latched,
        ppu_flags=hl.ppu_flags, nis_st_avg=es.nis_st_avg,
        degraded_until_ns=es.degraded_until_ns, gps_fix=hl.gps_fix, safe_phase=ct.safe_phase,
        forecast=forecast, orbit_stats=orbit_stats, safe_entries=mo.safe_entries,
        safe_nav_resets=es.safe_nav_resets, nav_holdoff_until_ns=es.nav_holdoff_until_ns)
    cmds = GncCommands(t4(hdot), t3(dipole), float(oc.voltage_V), oc.enable)
    tm = telemetry_step(t_ns, CycleOutputs(
        health=hl, commands=co, estimate=es, pointing=pt, modes=mo, control=ct, orbit=oc,
        h_wheels_Nms=h, minutes_to_saturation=min_to_sat, orbit_stats=orbit_stats),
        events, inputs.device_ok, cfg)
    return new_state, cmds, tm


__all__ = ["gnc_step"]
