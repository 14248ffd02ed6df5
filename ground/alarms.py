"""Limit alarms as operators know them from Yamcs and OpenC3 COSMOS.

Each dictionary channel with limits is a *limit set*: a yellow (warning) and a red
(critical) band, both ``(low, high)`` inclusive. A value leaves a band as soon as it
crosses it, but counts as back inside only when it is inside by the hysteresis margin
(:data:`HYSTERESIS_FRACTION` of the band's width), so a value sitting on a limit does
not chatter.

Alarm life cycle (per channel):

* a violation with no alarm alive **raises** the alarm: one event, count 1;
* the alarm is **latched**: it stays in the list until it is both acknowledged and
  back in limits (in either order);
* while alive, every new violation (back in limits, then out again) increments
  ``count`` without a new event; an escalation yellow -> red raises one event;
* the alarm keeps the worst level seen (``level``) and the current one (``current``).

Pure logic, no I/O and no clock: :class:`AlarmTable.update` returns the event text
for the caller (:class:`ground.station.GroundStation`) to log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from icd import teledict as td

#: Hysteresis: a value is back inside a band only when it is inside by this fraction of
#: the band's width (2 %: above the quantisation of every integer-scaled channel).
HYSTERESIS_FRACTION = 0.02

#: Level names (0 nominal).
LEVEL_NAMES = {0: "OK", 1: "YELLOW", 2: "RED"}

#: Event severities of alarm events (MAV_SEVERITY numbering, docs/ground.md).
SEVERITY_OF_LEVEL = {1: 4, 2: 2}  # yellow: WARNING, red: CRITICAL


def _inside(value: float, band: td.Limits | None, margin: bool) -> bool:
    if band is None:
        return True
    lo, hi = band
    h = HYSTERESIS_FRACTION * (hi - lo) if margin else 0.0
    return lo + h <= value <= hi - h


def level_with_hysteresis(ch: td.Channel, value: float, previous: int) -> int:
    """Limit level (0 ok, 1 yellow, 2 red) of ``value`` given the previous level.

    A band the value was already outside of (``previous >= band level``) needs the
    hysteresis margin to count as inside again. Non-finite values are red.
    """
    if not math.isfinite(value):
        return 2
    if not _inside(value, ch.red, previous >= 2):
        return 2
    if not _inside(value, ch.yellow, previous >= 1):
        return 1
    return 0


@dataclass
class Alarm:
    """One live alarm (see the module docstring)."""

    channel: str
    unit: str
    level: int  # worst level since raised
    current: int  # level of the latest value
    value: float
    first_t_ns: int
    last_t_ns: int
    count: int = 1  # violations (entries into an alarm level) since raised
    acked: bool = False

    @property
    def state(self) -> str:
        """``active`` (out of limits now) or ``returned`` (in limits, waiting for ack)."""
        return "active" if self.current > 0 else "returned"

    def as_json(self) -> dict[str, Any]:
        return {"channel": self.channel, "unit": self.unit, "level": self.level,
                "current": self.current, "value": self.value, "t_ns": self.last_t_ns,
                "first_t_ns": self.first_t_ns, "count": self.count, "acked": self.acked,
                "state": self.state, "level_name": LEVEL_NAMES[self.level]}


class AlarmTable:
    """Alarms of all channels (not thread-safe: the station holds its lock)."""

    def __init__(self) -> None:
        self._alarms: dict[int, Alarm] = {}
        self._levels: dict[int, int] = {}  # current level per channel (with hysteresis)
        self.raised = 0  # alarm events emitted (raise + escalation)

    def level(self, cid: int) -> int:
        """Current level of channel ``cid`` (0 when never seen)."""
        return self._levels.get(cid, 0)

    def update(self, cid: int, ch: td.Channel, value: float,
               t_ns: int) -> tuple[int, tuple[int, str] | None]:
        """Feed one value; returns (current level, (severity, event text) or None)."""
        prev = self._levels.get(cid, 0)
        lvl = level_with_hysteresis(ch, value, prev)
        self._levels[cid] = lvl
        a = self._alarms.get(cid)
        text: str | None = None
        if a is None:
            if lvl > 0:
                self._alarms[cid] = Alarm(ch.name, ch.unit, lvl, lvl, value, t_ns, t_ns)
                text = f"{ch.name} = {value:.6g} {ch.unit} {LEVEL_NAMES[lvl]}"
        else:
            a.value, a.last_t_ns, a.current = value, t_ns, lvl
            if lvl > 0 and prev == 0:
                a.count += 1
            if lvl > a.level:
                a.level = lvl
                text = f"{ch.name} = {value:.6g} {ch.unit} {LEVEL_NAMES[lvl]} (escalated)"
            if lvl == 0 and a.acked:
                del self._alarms[cid]
        if text is None:
            return lvl, None
        self.raised += 1
        return lvl, (SEVERITY_OF_LEVEL[lvl], text)

    def ack(self, cid: int) -> bool:
        """Operator acknowledgement; an alarm back in limits is removed at once."""
        a = self._alarms.get(cid)
        if a is None:
            return False
        a.acked = True
        if a.current == 0:
            del self._alarms[cid]
        return True

    def get(self, cid: int) -> Alarm | None:
        return self._alarms.get(cid)

    def __len__(self) -> int:
        return len(self._alarms)

    def as_json(self) -> list[dict[str, Any]]:
        """Live alarms, worst first, then by channel name."""
        return [a.as_json() for a in sorted(self._alarms.values(),
                                            key=lambda a: (-a.level, a.acked, a.channel))]
