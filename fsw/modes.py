"""FSW mode logic as a pure function (see docs/fsw.md for the diagram).

Modes (:class:`vleo_hil.messages.Mode`):

* ``BOOT``: no navigation solution yet (no attitude or no GPS since start); rate damping
  as in SAFE.
* ``SAFE``: rate damping (wheels on the gyro rate, magnetorquers on ω × B, or B-dot
  without a gyro); thruster off.
* ``ACQUIRE``: slew to VNB (fsw.control.slew: rate bounded by the wheel momentum
  capacity); thruster off.
* ``NOMINAL``: VNB hold with (42), momentum unloading (47), orbit control (57).

Automatic transitions (evaluated every control cycle, in this order):

1. estimator unhealthy (no solution, covariance above the limits, persistent NIS
   rejections), gyro failed, or fewer than three wheels → SAFE (BOOT while there has
   never been a solution);
2. a ground SAFE is latched: stay in SAFE until the ground commands ACQUIRE or NOMINAL;
3. SAFE/BOOT with a healthy estimator and |ω| below ``safe_exit_rate`` → ACQUIRE;
4. ACQUIRE with pointing error < ``nominal_enter_deg`` and rate error < ``nominal_rate``
   for ``nominal_enter_cycles`` cycles → NOMINAL;
5. NOMINAL with pointing error > ``nominal_exit_deg`` → ACQUIRE.

Survival (docs/fsw.md): rule 1 also fires in ACQUIRE/NOMINAL when a healthy wheel
stays at ``saturation_fraction`` of its momentum limit for ``saturated_cycles_*`` cycles
("wheel saturation"). Every SAFE
entry from a pointing mode is a failed hold: the next re-acquisition (rule 3) waits
``reacquire_backoff_s[k]`` after the entry (k = failed holds since the last hold that
lasted ``hold_success_s``; 0, 2, 4, 8, 16 min by default: a single fault recovers at once,
a recurring one backs off), after a saturation also until the wheels are dumped, and after
the last entry of the schedule the FSW stays SAFE ("re-acquisition attempts exhausted").
A saturation that ends a hold shorter than ``hold_success_s`` recurs with the same
torques: no attempt is made ("wheel saturation recurs"). A ground ACQUIRE/NOMINAL clears
the count.

A ground SET_MODE to ACQUIRE/NOMINAL is accepted only with a healthy estimator and three
wheels (else MAV_RESULT 1, temporarily rejected); NOMINAL commanded from ACQUIRE is
taken at once (the automatic rule 5 still applies).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from vleo_hil.messages import Mode

DEG = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class ModeLimits:
    """Thresholds of the automatic transitions (angles in deg, rates in deg/s)."""

    safe_exit_rate_dps: float = 1.0
    nominal_enter_deg: float = 1.0
    nominal_rate_dps: float = 0.05
    nominal_enter_cycles: int = 10
    nominal_exit_deg: float = 5.0
    #: survival: waits before re-acquisition attempts after SAFE entries [s], the hold
    #: that counts as a success (one orbit at 250 km) [s], the |h| fraction of the wheel
    #: limit that is a saturation and the one below which the wheels count as dumped
    reacquire_backoff_s: tuple[float, ...] = (0.0, 120.0, 240.0, 480.0, 960.0)
    hold_success_s: float = 5400.0
    saturation_fraction: float = 0.95
    dumped_fraction: float = 0.3
    #: cycles in a row at the saturation fraction that make a saturation: a few in the
    #: hold, many in ACQUIRE (a slew's momentum peak passes and returns to the body)
    saturated_cycles_nominal: int = 10
    saturated_cycles_acquire: int = 300

    def __post_init__(self) -> None:
        if any(not (math.isfinite(v) and v >= 0) for v in self.reacquire_backoff_s):
            raise ValueError("ModeLimits.reacquire_backoff_s: non-negative waits")
        if not (0 < self.dumped_fraction < self.saturation_fraction <= 1.0):
            raise ValueError("ModeLimits: 0 < dumped_fraction < saturation_fraction <= 1")
        for name in ("safe_exit_rate_dps", "nominal_enter_deg", "nominal_rate_dps",
                     "nominal_exit_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"ModeLimits.{name}: must be positive, got {v!r}")
        if self.nominal_exit_deg <= self.nominal_enter_deg:
            raise ValueError("ModeLimits: nominal_exit_deg must exceed nominal_enter_deg "
                             "(hysteresis)")
        if self.nominal_enter_cycles < 1:
            raise ValueError("ModeLimits.nominal_enter_cycles: at least 1")


@dataclass(frozen=True, slots=True)
class ModeInputs:
    """What the mode logic looks at in one cycle."""

    nav_healthy: bool
    ever_navigated: bool
    gyro_ok: bool
    wheels_ok: int
    rate_dps: float
    pointing_err_deg: float
    rate_err_dps: float
    t_ns: int = 0
    #: largest |h| of a healthy wheel over its momentum limit
    wheel_h_fraction: float = 0.0


@dataclass(frozen=True, slots=True)
class ModeState:
    mode: Mode = Mode.BOOT
    latched_safe: bool = False
    good_cycles: int = 0
    #: survival: failed holds since the last successful one, the earliest time of the
    #: next re-acquisition [ns], the cause of the last SAFE entry, start of the current
    #: hold [ns] (None outside one), and whether the FSW has given up (stays SAFE)
    failed_holds: int = 0
    next_attempt_ns: int = 0
    safe_cause: str = ""
    hold_since_ns: int | None = None
    gave_up: bool = False
    saturated_cycles: int = 0


def can_point(inp: ModeInputs) -> bool:
    """Whether pointing modes are possible (estimator, gyro, three wheels)."""
    return inp.nav_healthy and inp.gyro_ok and inp.wheels_ok >= 3


def ground_mode(state: ModeState, target: Mode, inp: ModeInputs) -> tuple[ModeState, int]:
    """Apply a ground SET_MODE; returns the new state and the MAV_RESULT (0 accepted,
    1 temporarily rejected, 2 denied)."""
    if target == Mode.SAFE:
        return dataclasses.replace(state, mode=Mode.SAFE, latched_safe=True, good_cycles=0,
                                   hold_since_ns=None), 0
    if target not in (Mode.ACQUIRE, Mode.NOMINAL):
        return state, 2
    if not can_point(inp):
        return dataclasses.replace(state, latched_safe=False, good_cycles=0), 1
    # the ground takes over: the failed-hold count and a give-up are cleared
    return ModeState(target, False, 0, hold_since_ns=inp.t_ns), 0


def _safe_entry(state: ModeState, inp: ModeInputs, lim: ModeLimits, new: Mode, why: str
                ) -> tuple[ModeState, str]:
    """A fault ends a hold (or an acquisition): schedule the next attempt or give up."""
    held_s = ((inp.t_ns - state.hold_since_ns) / 1e9 if state.hold_since_ns is not None
              else 0.0)
    failed = 0 if held_s >= lim.hold_success_s else state.failed_holds
    wait = (lim.reacquire_backoff_s[failed] if failed < len(lim.reacquire_backoff_s)
            else None)
    gave_up = state.gave_up
    if why == "wheel saturation" and state.mode == Mode.NOMINAL and \
            held_s < lim.hold_success_s:
        gave_up = True
        why += (f" after a hold of {held_s / 60:.0f} min (< {lim.hold_success_s / 60:.0f}"
                f" min): wheel saturation recurs, staying SAFE (no re-acquisition "
                f"until commanded)")
    elif wait is None:
        gave_up = True
        why += (f"; re-acquisition attempts exhausted ({len(lim.reacquire_backoff_s)}): "
                f"staying SAFE until commanded")
    elif wait > 0:
        why += f"; re-acquisition attempt {failed + 1} in {wait / 60:.0f} min"
    return dataclasses.replace(
        state, mode=new, good_cycles=0, failed_holds=failed + 1, saturated_cycles=0,
        next_attempt_ns=inp.t_ns + round((wait or 0.0) * 1e9), safe_cause=why.split(";")[0]
        .split(" after")[0], hold_since_ns=None, gave_up=gave_up), why


def next_mode(state: ModeState, inp: ModeInputs, lim: ModeLimits) -> tuple[ModeState, str]:
    """One evaluation of the automatic transitions; returns (state, reason or "")."""
    mode = state.mode
    pointing = mode in (Mode.ACQUIRE, Mode.NOMINAL)
    n_sat = state.saturated_cycles + 1 if (
        pointing and inp.wheel_h_fraction >= lim.saturation_fraction) else 0
    state = dataclasses.replace(state, saturated_cycles=n_sat)
    saturated = n_sat >= (lim.saturated_cycles_nominal if mode == Mode.NOMINAL
                          else lim.saturated_cycles_acquire)
    if not can_point(inp) or saturated:
        new = Mode.SAFE if inp.ever_navigated else Mode.BOOT
        why = ("" if mode == new else
               "no navigation" if not inp.nav_healthy else
               "gyro failed" if not inp.gyro_ok else
               "fewer than 3 wheels" if inp.wheels_ok < 3 else "wheel saturation")
        if pointing:
            return _safe_entry(state, inp, lim, new, why)
        return dataclasses.replace(state, mode=new, good_cycles=0), why
    if state.latched_safe:
        return dataclasses.replace(state, mode=Mode.SAFE, good_cycles=0), ""
    if mode in (Mode.BOOT, Mode.SAFE):
        ready = (inp.rate_dps < lim.safe_exit_rate_dps and not state.gave_up
                 and inp.t_ns >= state.next_attempt_ns
                 and inp.wheel_h_fraction < lim.saturation_fraction
                 and (state.safe_cause != "wheel saturation"
                      or inp.wheel_h_fraction <= lim.dumped_fraction))
        if ready:
            why = "rates damped, estimator healthy"
            if state.failed_holds:
                why += f" (re-acquisition attempt {state.failed_holds})"
            return dataclasses.replace(state, mode=Mode.ACQUIRE, latched_safe=False,
                                       good_cycles=0, hold_since_ns=inp.t_ns), why
        return dataclasses.replace(state, latched_safe=False, good_cycles=0), ""
    if state.hold_since_ns is None:  # a state from before the survival fields
        state = dataclasses.replace(state, hold_since_ns=inp.t_ns)
    if state.failed_holds and state.hold_since_ns is not None and \
            inp.t_ns - state.hold_since_ns >= lim.hold_success_s * 1e9:
        state = dataclasses.replace(state, failed_holds=0, safe_cause="")
    if mode == Mode.ACQUIRE:
        good = (inp.pointing_err_deg < lim.nominal_enter_deg
                and inp.rate_err_dps < lim.nominal_rate_dps)
        n = state.good_cycles + 1 if good else 0
        if n >= lim.nominal_enter_cycles:
            return dataclasses.replace(state, mode=Mode.NOMINAL, good_cycles=0), "VNB acquired"
        return dataclasses.replace(state, good_cycles=n), ""
    if inp.pointing_err_deg > lim.nominal_exit_deg:
        return dataclasses.replace(state, mode=Mode.ACQUIRE, good_cycles=0), \
            "pointing error above limit"
    return dataclasses.replace(state, good_cycles=0), ""


__all__ = ["ModeInputs", "ModeLimits", "ModeState", "can_point", "ground_mode", "next_mode"]
