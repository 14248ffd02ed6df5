"""FSW mode logic as a pure function (see docs/fsw.md for the diagram).

Modes (:class:`vleo_hil.messages.Mode`):

* ``BOOT``: no navigation solution yet (no attitude or no GPS since start); rate damping
  as in SAFE.
* ``SAFE``: rate damping (wheels on the gyro rate, magnetorquers on ω × B, or B-dot
  without a gyro); thruster off.
* ``ACQUIRE``: slew to VNB with (42); thruster off.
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

A ground SET_MODE to ACQUIRE/NOMINAL is accepted only with a healthy estimator and three
wheels (else MAV_RESULT 1, temporarily rejected); NOMINAL commanded from ACQUIRE is
taken at once (the automatic rule 5 still applies).
"""

from __future__ import annotations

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

    def __post_init__(self) -> None:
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


@dataclass(frozen=True, slots=True)
class ModeState:
    mode: Mode = Mode.BOOT
    latched_safe: bool = False
    good_cycles: int = 0


def can_point(inp: ModeInputs) -> bool:
    """Whether pointing modes are possible (estimator, gyro, three wheels)."""
    return inp.nav_healthy and inp.gyro_ok and inp.wheels_ok >= 3


def ground_mode(state: ModeState, target: Mode, inp: ModeInputs) -> tuple[ModeState, int]:
    """Apply a ground SET_MODE; returns the new state and the MAV_RESULT (0 accepted,
    1 temporarily rejected, 2 denied)."""
    if target == Mode.SAFE:
        return ModeState(Mode.SAFE, True, 0), 0
    if target not in (Mode.ACQUIRE, Mode.NOMINAL):
        return state, 2
    if not can_point(inp):
        return ModeState(state.mode, False, 0), 1
    return ModeState(target, False, 0), 0


def next_mode(state: ModeState, inp: ModeInputs, lim: ModeLimits) -> tuple[ModeState, str]:
    """One evaluation of the automatic transitions; returns (state, reason or "")."""
    mode = state.mode
    if not can_point(inp):
        new = Mode.SAFE if inp.ever_navigated else Mode.BOOT
        why = ("" if mode == new else
               "no navigation" if not inp.nav_healthy else
               "gyro failed" if not inp.gyro_ok else "fewer than 3 wheels")
        return ModeState(new, state.latched_safe, 0), why
    if state.latched_safe:
        return ModeState(Mode.SAFE, True, 0), ""
    if mode in (Mode.BOOT, Mode.SAFE):
        if inp.rate_dps < lim.safe_exit_rate_dps:
            return ModeState(Mode.ACQUIRE, False, 0), "rates damped, estimator healthy"
        return ModeState(mode, False, 0), ""
    if mode == Mode.ACQUIRE:
        good = (inp.pointing_err_deg < lim.nominal_enter_deg
                and inp.rate_err_dps < lim.nominal_rate_dps)
        n = state.good_cycles + 1 if good else 0
        if n >= lim.nominal_enter_cycles:
            return ModeState(Mode.NOMINAL, False, 0), "VNB acquired"
        return ModeState(Mode.ACQUIRE, False, n), ""
    if inp.pointing_err_deg > lim.nominal_exit_deg:
        return ModeState(Mode.ACQUIRE, False, 0), "pointing error above limit"
    return ModeState(Mode.NOMINAL, False, 0), ""


__all__ = ["ModeInputs", "ModeLimits", "ModeState", "can_point", "ground_mode", "next_mode"]
