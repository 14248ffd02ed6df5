"""GNC stage 8, telemetry: the per-orbit figures of the hold (fsw.fdir.orbit_stats_step) and
the cycle's :class:`~fsw.gnc.state.GncTelemetry` from the outputs of the other stages. Pure."""

from __future__ import annotations

import math
from dataclasses import dataclass

from fsw import fdir
from fsw.gnc.commands import CommandOutcome
from fsw.gnc.common import IDENTITY, NS, RPM_TO_RADPS, FloatArray, t3, t4
from fsw.gnc.config import GncConfig, ki_axes
from fsw.gnc.control import Control
from fsw.gnc.estimation import Estimate
from fsw.gnc.health import Health
from fsw.gnc.mode_logic import ModeOutcome, Pointing
from fsw.gnc.orbit import OrbitCommand
from fsw.gnc.state import GncTelemetry
from fsw.nav import MEAS_NAMES, DerivedNav, NavState
from fsw.nav import models as nm
from icd.events import FswEvent
from vleo_hil.messages import Mode

#: orbit period used before the mean semi-major axis is known [s]
DEFAULT_PERIOD_S = 5400.0


@dataclass(frozen=True, slots=True)
class CycleOutputs:
    """Every stage's output of one cycle (what the telemetry reports)."""

    health: Health
    commands: CommandOutcome
    estimate: Estimate
    pointing: Pointing
    modes: ModeOutcome
    control: Control
    orbit: OrbitCommand
    h_wheels_Nms: FloatArray
    minutes_to_saturation: float
    orbit_stats: fdir.OrbitStats


def orbit_figures_step(stats: fdir.OrbitStats, mode: Mode, d: DerivedNav | None,
                       nav: NavState | None, dist_state: bool, integ: FloatArray,
                       h_Nms: FloatArray, dipole_B_Am2: FloatArray, t_ns: int, cfg: GncConfig
                       ) -> tuple[fdir.OrbitStats, tuple[FswEvent, ...]]:
    """The running per-orbit figures (only while pointing, with a navigation solution):
    residual torque (the disturbance estimate, or the integrator's k_i ∫q_vec), wheel
    speeds, dipole use; an event per completed orbit."""
    events: list[FswEvent] = []
    if mode in (Mode.ACQUIRE, Mode.NOMINAL) and d is not None and nav is not None:
        tau_res = (nav.x[nm.ID] if dist_state else ki_axes(cfg) * integ)
        period = 2.0 * math.pi * math.sqrt(d.a_mean_m ** 3 / cfg.nav.mu_m3ps2) \
            if d.a_mean_m > 0 else DEFAULT_PERIOD_S
        rpm = tuple(float(x) / (cfg.wheel_inertia_kgm2 * RPM_TO_RADPS) for x in h_Nms)
        stats, fig = fdir.orbit_stats_step(stats, t_ns / NS, period, t3(tau_res), rpm,
                                           t3(dipole_B_Am2), cfg.dipole_max_Am2)
        if fig is not None:
            events.append(fig.event())
    elif stats.t0_s is not None:  # a hold ended: the partial orbit is dropped
        stats = fdir.OrbitStats(number=stats.number, last=stats.last)
    return stats, tuple(events)


def telemetry_step(t_ns: int, out: CycleOutputs, events: tuple[FswEvent, ...],
                   device_ok: tuple[tuple[str, bool], ...], cfg: GncConfig) -> GncTelemetry:
    """Stage 8: the cycle's telemetry (NaN / identity where there is no estimate: the
    16 states without the disturbance, the 15 common error states)."""
    nav, nav_out = out.estimate.nav, out.estimate.nav_out
    d, mo, ct, oc = out.pointing.derived, out.modes, out.control, out.orbit
    mode = mo.mode.mode
    wf = out.health.wheels_failed
    q_ref = out.pointing.q_ref
    return GncTelemetry(
        t_ns=t_ns, mode=mode, mode_reason=mo.reason, nav_valid=nav is not None,
        x=tuple(float(v) for v in nav.x) if nav is not None else (math.nan,) * nm.IB.stop,
        sigma_err=tuple(float(v) for v in nav_out.sigma_err) if nav_out is not None
        else (math.nan,) * nm.EB.stop,
        nis=tuple(nav_out.nis) if nav_out is not None else (math.nan,) * len(MEAS_NAMES),
        used=tuple(nav_out.used) if nav_out is not None else (False,) * len(MEAS_NAMES),
        attitude_source=out.estimate.attitude_source,
        q_VNB2B=t4(d.q_VNB2B) if d is not None else IDENTITY,
        omega_BV_B_radps=t3(d.omega_BV_B_radps) if d is not None else (0.0, 0.0, 0.0),
        pointing_err_deg=out.pointing.err_deg,
        a_osc_m=d.elements.a_m if d is not None else math.nan,
        e_osc=d.elements.e if d is not None else math.nan,
        a_mean_m=d.a_mean_m if d is not None else math.nan,
        e_mean=d.e_mean if d is not None else math.nan,
        a_target_m=out.commands.a_target_m, e_target=out.commands.e_target,
        voltage_V=float(oc.voltage_V), voltage_unclipped_V=float(oc.unclipped_V),
        orbit_integral_ms=oc.orbit.integral_ms, thruster_enabled=oc.enable,
        h_RW_Nms=t4(out.h_wheels_Nms), wheel_scale=float(ct.scale),
        wheels_failed=(wf[0], wf[1], wf[2], wf[3]),
        wheel_saturated=ct.saturated, dipole_B_Am2=t3(ct.dipole_B_Am2),
        failed=out.health.failed, device_ok=device_ok, command_results=mo.results,
        events=tuple(e.text for e in events), fsw_events=events, command_reasons=mo.reasons,
        reference=cfg.reference, q_R2B=t4(q_ref) if q_ref is not None else IDENTITY,
        q_norm_before=float(nav_out.q_norm_before) if nav_out is not None else 1.0,
        minutes_to_saturation=out.minutes_to_saturation,
        safe_phase=ct.safe_phase if mode == Mode.SAFE else "",
        failed_holds=mo.mode.failed_holds, safe_gave_up=mo.mode.gave_up,
        orbit=out.orbit_stats.last, safe_entries=mo.safe_entries,
        nav_resets=out.estimate.resets)
