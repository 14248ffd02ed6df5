"""Fixed-rate executive: rate groups called in a fixed order, driven by a clock.

A :class:`RateGroup` runs when ``t_ns % period_ns == offset_ns``; every tick the groups
due run in the order they were given. The clock is the abstraction of
:mod:`vleo_hil.clock` (the lockstep clock in HIL, the real-time clock on an OBC); the
executive never reads the wall clock itself, it measures execution times with
:class:`vleo_hil.clock.WallTimer` (per group and per cycle, for telemetry only: timing
never changes what is computed).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vleo_hil.clock import WallTimer


@dataclass
class RateGroup:
    """One rate group: ``fn(t_ns)`` every ``period_ns`` at phase ``offset_ns``."""

    name: str
    period_ns: int
    fn: Callable[[int], None]
    offset_ns: int = 0
    runs: int = 0
    exec_ns: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.period_ns <= 0 or not 0 <= self.offset_ns < self.period_ns:
            raise ValueError(f"rate group {self.name}: period_ns > 0 and 0 <= offset_ns < "
                             f"period_ns, got {self.period_ns}, {self.offset_ns}")

    def due(self, t_ns: int) -> bool:
        return t_ns % self.period_ns == self.offset_ns


class Executive:
    """Runs rate groups at a base tick ``tick_ns`` (every period a multiple of it)."""

    MAX_SAMPLES = 100_000

    def __init__(self, tick_ns: int, groups: list[RateGroup]) -> None:
        if tick_ns <= 0:
            raise ValueError(f"tick_ns: must be positive, got {tick_ns}")
        for g in groups:
            if g.period_ns % tick_ns or g.offset_ns % tick_ns:
                raise ValueError(f"rate group {g.name}: period {g.period_ns} ns and offset "
                                 f"are not multiples of the base tick {tick_ns} ns")
        names = [g.name for g in groups]
        if len(set(names)) != len(names):
            raise ValueError(f"rate group names must be unique: {names}")
        self.tick_ns = tick_ns
        self.groups = groups
        self.cycles = 0
        self.cycle_ns: list[int] = []

    def cycle(self, t_ns: int) -> int:
        """Run the groups due at ``t_ns`` in order; returns the cycle's execution time."""
        if t_ns % self.tick_ns:
            raise ValueError(f"t_ns {t_ns} is not on the base tick {self.tick_ns}")
        total = WallTimer()
        for g in self.groups:
            if g.due(t_ns):
                timer = WallTimer()
                g.fn(t_ns)
                g.runs += 1
                if len(g.exec_ns) < self.MAX_SAMPLES:
                    g.exec_ns.append(timer.elapsed_ns())
        ns = total.elapsed_ns()
        self.cycles += 1
        if len(self.cycle_ns) < self.MAX_SAMPLES:
            self.cycle_ns.append(ns)
        return ns

    @staticmethod
    def percentiles_us(samples: list[int], last: int = 10_000) -> tuple[float, float]:
        """(p50, p99) in µs of the last ``last`` samples (0, 0 if none)."""
        if not samples:
            return 0.0, 0.0
        a = np.asarray(samples[-last:], dtype=float) / 1e3
        return float(np.percentile(a, 50)), float(np.percentile(a, 99))

    def group(self, name: str) -> RateGroup:
        for g in self.groups:
            if g.name == name:
                return g
        raise KeyError(f"no rate group {name!r}")


__all__ = ["Executive", "RateGroup"]
