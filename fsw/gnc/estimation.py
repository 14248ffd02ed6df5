"""GNC stage 4, estimation: the navigation filter (fsw.nav.nav_step, MEKF by default) started,
stepped and watched. Pure: no I/O, no clock.

The filter starts from GPS for the orbit and a tracker (else the sun-sensor TRIAD) for
the attitude; it steps on the gyro, the trackers (or the sun-sensor fallback), and GPS,
with the torque of the previous cycle as the prediction input (and the momentum a failing
wheel dumped); its σ_α follows the mode and the degraded hold. It is reset when its
covariance or innovations leave their bounds; in SAFE a reset holds it off for a time
that doubles per reset (docs/fsw.md section 2).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from fsw.control.attitude import C_RW
from fsw.gnc.common import NS, FloatArray, vec
from fsw.gnc.config import GncConfig
from fsw.gnc.measurements import Measurements, sun_and_field_ECI, triad_q_ECI2B
from fsw.gnc.state import GncState
from fsw.nav import NavInputs, NavOutput, NavParams, NavState, init_state, nav_step
from fsw.nav import models as nm
from icd.events import FswEvent, event
from vleo_hil.gnc import frames, quat
from vleo_hil.gnc.orbit import norm3
from vleo_hil.messages import Mode


@dataclass(frozen=True, slots=True)
class Estimate:
    """Stage 4's output: the filter after this cycle (None: not running) and its health
    bookkeeping for the next one."""

    nav: NavState | None
    nav_out: NavOutput | None
    #: "none", "star_tracker" or "sun"
    attitude_source: str
    #: fading-memory mean tracker NIS per degree of freedom; end of the degraded hold [ns]
    nis_st_avg: float
    degraded_until_ns: int
    #: last time GPS was used (or the filter propagated without a stale fix) [ns]
    gps_used_ns: int | None
    rejected_cycles: int
    resets: int
    safe_nav_resets: int
    nav_holdoff_until_ns: int
    ever_navigated: bool
    events: tuple[FswEvent, ...]


def has_disturbance_state(cfg: GncConfig) -> bool:
    """Whether the filter estimates the disturbance torque itself (MEKF option): the
    controller then takes its feed-forward from that estimate, and the integrator's output
    is not passed to the filter as a known torque (docs/fsw_algorithms.md 2.5)."""
    return cfg.filter_kind == "mekf" and cfg.nav.n_state == 19


@functools.lru_cache(maxsize=16)
def _nav_params(p: NavParams, sigma_alpha: float | None, sigma_ss: float | None) -> NavParams:
    """The filter parameters of one cycle (cached: NavParams validates on construction)."""
    if sigma_alpha is not None:
        p = dataclasses.replace(p, sigma_alpha_radps2=sigma_alpha, sigma_alpha_axes_radps2=None)
    if sigma_ss is not None:
        p = dataclasses.replace(p, sigma_ss_rad=sigma_ss)
    return p


def estimation_step(state: GncState, ms: Measurements, wheels_failed: tuple[bool, ...],
                    dh_unexp: FloatArray, dt: float, t_ns: int, cfg: GncConfig,
                    ts: frames.TimeScales) -> Estimate:
    """Stage 4: start, step or reset the filter on the measurements ``ms`` (stage 3);
    ``dh_unexp`` is the momentum a failing wheel dumped (stage 1) [N m s, wheel axes]."""
    p = cfg.nav
    events: list[FswEvent] = []
    dist_state = has_disturbance_state(cfg)
    degraded_until = state.degraded_until_ns
    nav = state.nav
    w_meas, q_st, t_star, split = ms.w_meas_B_radps, list(ms.q_ECI2S_st), ms.t_star_ns, ms.split
    s_B, B_B, C_now = ms.s_B, ms.B_B_T, ms.C_ECI2ECEF
    r_gps_ECI, v_gps_ECI, r_gps_ECEF = ms.r_gps_ECI_m, ms.v_gps_ECI_mps, ms.r_gps_ECEF_m

    def sun_ref(r_ECI: FloatArray) -> tuple[FloatArray, FloatArray]:
        return sun_and_field_ECI(ts, cfg, t_ns, C_now, r_ECI)

    nav_out = None
    source = "none"
    if nav is None and t_ns < state.nav_holdoff_until_ns:
        pass  # SAFE after a reset: the filter stays off for the hold-off (no reset loop)
    elif nav is None:
        # start the filter: GPS for the orbit, a tracker (else TRIAD) for the attitude
        q0: FloatArray | None = None
        sig = np.array(cfg.sigma0_star)
        for qm, mount in zip(q_st, p.q_B2S_st, strict=True):
            if qm is not None:
                q0 = quat.normalize(quat.multiply(qm, quat.conjugate(vec(mount))))
                source = "star_tracker"
                break
        if q0 is None and r_gps_ECI is not None and s_B is not None and B_B is not None:
            s_N, B_N = sun_ref(r_gps_ECI)
            try:
                q0 = triad_q_ECI2B(s_B, B_B, s_N, B_N)
                sig[nm.ET] = cfg.sigma0_triad_att_rad
                source = "sun"
            except ValueError:
                q0 = None
        if q0 is not None and r_gps_ECI is not None and v_gps_ECI is not None \
                and w_meas is not None:
            x0 = np.concatenate((r_gps_ECI, v_gps_ECI, q0, w_meas, np.zeros(3)))
            if dist_state:
                x0 = np.concatenate((x0, np.zeros(3)))
                sig = np.concatenate((sig, [cfg.sigma0_disturbance_Nm] * 3))
            nav = init_state(cfg.filter_kind, x0, sig)
            events.append(event("nav_started", filter=cfg.filter_kind, attitude_source=source))
            nav_out = None
    else:
        q_sun = None
        s_sun_B = s_N_sun = None
        if all(q is None for q in q_st) and s_B is not None:
            s_N, B_N = sun_ref(nav.x[nm.IR])
            if B_B is not None:
                try:
                    q_sun = triad_q_ECI2B(s_B, B_B, s_N, B_N)
                except ValueError:
                    q_sun = None
            if q_sun is None:
                s_sun_B, s_N_sun = s_B, s_N
        # the slews and the settling after them count as degraded too
        degraded = (state.mode.mode != Mode.NOMINAL or any(wheels_failed)
                    or all(q is None for q in q_st) or state.nis_st_avg > cfg.nis_degraded)
        if degraded:
            degraded_until = t_ns + round(cfg.degraded_hold_s * NS)
        sigma_alpha = (cfg.sigma_alpha_safe_radps2 if state.mode.mode == Mode.SAFE
                       else cfg.sigma_alpha_slew_radps2 if state.mode.mode != Mode.NOMINAL
                       else cfg.sigma_alpha_degraded_radps2 if t_ns < degraded_until
                       else None)
        p_step = _nav_params(p, sigma_alpha, cfg.sigma_triad_rad if q_sun is not None
                             else None)
        tau_in = vec(state.tau_applied_B_Nm)
        h_in = vec(state.h_wheels_B_Nms)
        if np.any(dh_unexp) and dt > 0:
            # the momentum a failing wheel dumped went into the body over this interval
            tau_in = tau_in - (C_RW @ dh_unexp) / dt
        out1 = None
        dt2 = dt
        st_main: tuple[FloatArray | None, ...] = tuple(q_st)
        if split and state.t_last_ns is not None:
            nav, out1 = nav_step(nav, NavInputs(q_ECI2S_st=tuple(q_st), tau_B_Nm=tau_in,
                                                h_B_Nms=h_in), p_step,
                                 (t_star - state.t_last_ns) / NS)
            dt2 = (t_ns - t_star) / NS
            st_main = ()
        nav, nav_out = nav_step(nav, NavInputs(
            omega_B_radps=w_meas, q_ECI2S_st=st_main, q_ECI2B_sun=q_sun, s_B_sun=s_sun_B,
            s_ECI_sun=s_N_sun, r_ECEF_gps_m=r_gps_ECEF,
            C_ECI2ECEF=C_now if r_gps_ECEF is not None else None,
            tau_B_Nm=tau_in, h_B_Nms=h_in), p_step, dt2)
        if out1 is not None:
            nav_out = dataclasses.replace(
                nav_out, nis=(nav_out.nis[0], out1.nis[1], *nav_out.nis[2:]),
                used=(nav_out.used[0], out1.used[1], *nav_out.used[2:]),
                attitude_source="star_tracker" if out1.used[1] else nav_out.attitude_source)
        source = nav_out.attitude_source
    nis_st_avg = state.nis_st_avg
    if nav_out is not None and math.isfinite(nav_out.nis[1]):
        lam = math.exp(-dt / cfg.nis_memory_s)
        nis_st_avg = lam * nis_st_avg + (1.0 - lam) * nav_out.nis[1] / 3.0
    gps_used_ns = state.gps_used_ns
    rejected_cycles = state.rejected_cycles
    resets = state.resets
    safe_resets = state.safe_nav_resets if state.mode.mode == Mode.SAFE else 0
    holdoff_until = state.nav_holdoff_until_ns
    if nav_out is not None:
        if nav_out.used[3]:
            gps_used_ns = t_ns
        offered_att = any(q is not None for q in q_st)
        att_rejected = offered_att and not nav_out.used[1]
        gps_rejected = r_gps_ECEF is not None and not nav_out.used[3]
        rejected_cycles = rejected_cycles + 1 if (att_rejected or gps_rejected) else 0
        sig = nav_out.sigma_err
        healthy = (bool(np.all(np.isfinite(nav.x))) if nav is not None else False) and \
            norm3(sig[nm.ET]) < cfg.max_sigma_att_rad and norm3(sig[nm.ER]) < cfg.max_sigma_pos_m \
            and rejected_cycles < cfg.max_rejected_cycles
        if not healthy:
            events.append(event("nav_reset"))
            nav, nav_out, resets, rejected_cycles = None, None, resets + 1, 0
            if state.mode.mode == Mode.SAFE:
                # SAFE needs no filter: a filter that fails there (a tumbling body) is
                # restarted only after a hold-off that doubles per reset in SAFE
                safe_resets += 1
                hold = min(cfg.nav_holdoff_s * 2.0 ** (safe_resets - 1),
                           cfg.nav_holdoff_max_s)
                holdoff_until = t_ns + round(hold * NS)
                events.append(event("nav_holdoff", holdoff_s=hold))
    elif nav is not None:
        gps_used_ns = t_ns
    ever = state.ever_navigated or nav is not None
    return Estimate(nav=nav, nav_out=nav_out, attitude_source=source, nis_st_avg=nis_st_avg,
                    degraded_until_ns=degraded_until, gps_used_ns=gps_used_ns,
                    rejected_cycles=rejected_cycles, resets=resets, safe_nav_resets=safe_resets,
                    nav_holdoff_until_ns=holdoff_until, ever_navigated=ever,
                    events=tuple(events))
