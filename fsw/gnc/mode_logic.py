"""GNC stage 5, modes: the attitude error to the control reference, the ground's SET_MODE
requests and the automatic transitions (fsw.modes). Pure: no I/O, no clock."""

from __future__ import annotations

import math
from dataclasses import dataclass

from fsw import modes
from fsw.control.reference import reference_error, reference_frame
from fsw.gnc.common import FloatArray
from fsw.gnc.config import ACCEPTED, FAILED, GncConfig
from fsw.gnc.state import GncState
from fsw.nav import DerivedNav, NavState, derived_outputs
from fsw.nav import models as nm
from icd.events import FswEvent, event
from vleo_hil.gnc import quat
from vleo_hil.gnc.orbit import norm3
from vleo_hil.messages import Mode


@dataclass(frozen=True, slots=True)
class Pointing:
    """The estimate's derived quantities and its error to the control reference
    (GncConfig.reference: VNB, or the wind-aligned frame); None without a filter."""

    derived: DerivedNav | None
    #: estimated body rate (the gyro's without a filter) [rad/s]
    w_hat_B_radps: FloatArray | None
    #: attitude and rate error to the reference (q_R2B, ω_BR_B)
    q_ref: FloatArray | None
    w_ref_radps: FloatArray | None
    #: 2 acos|q0| of q_ref (180 without), |w_ref| and |w_hat| [deg, deg/s] (inf without)
    err_deg: float
    rate_err_dps: float
    rate_dps: float


@dataclass(frozen=True, slots=True)
class ModeOutcome:
    """The mode after this cycle, its reason, and every command's final result/reason."""

    mode: modes.ModeState
    reason: str
    results: tuple[int, ...]
    reasons: tuple[str, ...]
    transitions: int
    safe_entries: int
    events: tuple[FswEvent, ...]


def _cannot_point_reason(inp: modes.ModeInputs) -> str:
    """Why a ground SET_MODE to a pointing mode was refused (see modes.can_point)."""
    return ("no navigation" if not inp.nav_healthy else "gyro failed" if not inp.gyro_ok
            else "fewer than 3 wheels" if inp.wheels_ok < 3 else "mode not allowed")



def pointing_error(nav: NavState | None, w_meas: FloatArray | None, cfg: GncConfig
                   ) -> Pointing:
    """The attitude and rate error of the estimate ``nav`` to the control reference."""
    p = cfg.nav
    d = derived_outputs(nav.x, p) if nav is not None else None
    w_hat = nav.x[nm.IW] if nav is not None else w_meas
    q_ref: FloatArray | None = None
    w_ref: FloatArray | None = None
    if d is not None and nav is not None:
        if cfg.reference == "vnb":
            q_ref, w_ref = d.q_VNB2B, d.omega_BV_B_radps
        else:
            r_hat = nav.x[nm.IR]
            q_R, w_R = reference_frame(cfg.reference, r_hat, nav.x[nm.IV],
                                       nm.accel_gravity(r_hat, p), p.mu_m3ps2,
                                       p.omega_earth_radps)
            q_ref, w_ref = reference_error(nav.x[nm.IQ], nav.x[nm.IW], q_R, w_R)
    err_deg = math.degrees(quat.angle_rad(q_ref)) if q_ref is not None else 180.0
    rate_err = math.degrees(norm3(w_ref)) if w_ref is not None else math.inf
    rate = math.degrees(norm3(w_hat)) if w_hat is not None else math.inf
    return Pointing(derived=d, w_hat_B_radps=w_hat, q_ref=q_ref, w_ref_radps=w_ref,
                    err_deg=err_deg, rate_err_dps=rate_err, rate_dps=rate)


def mode_step(state: GncState, pt: Pointing, nav_healthy: bool, ever_navigated: bool,
              gyro_ok: bool, wheels_failed: tuple[bool, ...], h_fraction: float,
              pending_modes: tuple[tuple[int, Mode], ...], results: tuple[int, ...],
              reasons: tuple[str, ...], t_ns: int, cfg: GncConfig) -> ModeOutcome:
    """Stage 5: the ground's SET_MODE requests (``pending_modes``, indices into the
    command ``results``/``reasons`` of stage 2), then the automatic transitions."""
    events: list[FswEvent] = []
    mstate = state.mode
    res_l, why_l = list(results), list(reasons)
    err_deg, rate_err, rate = pt.err_deg, pt.rate_err_dps, pt.rate_dps
    minp = modes.ModeInputs(nav_healthy=nav_healthy, ever_navigated=ever_navigated, gyro_ok=gyro_ok,
                            wheels_ok=sum(1 for f in wheels_failed if not f), rate_dps=rate,
                            pointing_err_deg=err_deg, rate_err_dps=rate_err, t_ns=t_ns,
                            wheel_h_fraction=h_fraction)
    for idx, target in pending_modes:
        mstate, res = modes.ground_mode(mstate, target, minp)
        res_l[idx] = res
        why_l[idx] = "" if res == ACCEPTED else _cannot_point_reason(minp)
        events.append(event("ground_set_mode", mode=target.name, result=res))
    old_mode = mstate.mode
    mstate, reason = modes.next_mode(mstate, minp, cfg.limits)
    for idx, target in pending_modes:
        # the ack tells the outcome of the whole step: a mode the automatic transitions
        # left again in the same cycle is reported FAILED with their reason
        if res_l[idx] == ACCEPTED:
            if mstate.mode != target:
                res_l[idx] = FAILED
                why_l[idx] = f"-> {mstate.mode.name}" + (f": {reason}" if reason else "")
            else:
                why_l[idx] = f"-> {mstate.mode.name}"
    if mstate.mode != old_mode or (pending_modes and mstate.mode != state.mode.mode):
        events.append(event("mode_change", from_mode=state.mode.mode.name,
                            to_mode=mstate.mode.name, reason=reason))
    transitions = state.transitions + (mstate.mode != state.mode.mode)
    safe_entries = state.safe_entries + (mstate.mode == Mode.SAFE and state.mode.mode in (
        Mode.ACQUIRE, Mode.NOMINAL))
    return ModeOutcome(mode=mstate, reason=reason, results=tuple(res_l), reasons=tuple(why_l),
                       transitions=transitions, safe_entries=safe_entries,
                       events=tuple(events))
