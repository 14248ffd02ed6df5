"""The one clock abstraction of vleo-hil (integer nanoseconds).

Nothing outside this module reads the wall clock for simulation or flight
purposes. Two kinds of clock:

* :class:`RealTimeClock` - simulation time paced to the host's monotonic
  clock with a speed factor; counts overruns (a deadline already missed when
  asked for) and records wake-up lateness so jitter can be reported. With
  ``speed=1`` it is the flight clock of an OBC prototype.
* :class:`LockstepClock` - the flight software's clock in lockstep with the
  simulator (as PX4 SITL): time is whatever the simulator's last tick said;
  ``sleep_until`` first acknowledges the tick (the FSW cycle for it is done),
  then blocks until the simulator announces a tick at or after the target. The
  simulator never steps past a tick the FSW has not acknowledged, so the FSW
  can never fall behind or run ahead of simulated time.

The simulator side of lockstep is :class:`LockstepLeader`.

:class:`WallTimer` and the ``host_*`` functions are the only other wall-clock
readers: they measure how long code took (cycle times, benchmarks, timeouts),
pace replays and label outputs, never what time it is in the simulation.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Protocol

import numpy as np

NS_PER_S = 1_000_000_000


def seconds_to_ns(t_s: float) -> int:
    """Seconds to integer nanoseconds, rounded to the nearest nanosecond."""
    return round(t_s * NS_PER_S)


class Clock(Protocol):
    """What every component may ask of time."""

    def now_ns(self) -> int:
        """Current simulation (or flight) time [ns]."""
        ...

    def sleep_until(self, t_ns: int) -> bool:
        """Block until time ``t_ns``; False when the run is over (stop or end)."""
        ...


def host_monotonic_s() -> float:
    """Host monotonic seconds (arbitrary origin): expiry, pacing, staleness; never sim time."""
    return time.monotonic()


def host_unix_time_s() -> float:
    """Host time of day (Unix seconds), for protocols that define it (MAVLink signing
    timestamps) and for labelling outputs; never simulation or flight time."""
    return time.time()


def host_utc_now() -> datetime:
    """Host time of day as an aware UTC datetime (labels of run outputs)."""
    return datetime.now(UTC)


def parse_utc(value: str | datetime, naive_is_utc: bool = False) -> datetime:
    """An ISO 8601 date-time (``...Z`` allowed) or a datetime, as an aware UTC datetime
    (run epochs of harness, scenario, FSW configuration and command line).

    :raises ValueError: not ISO 8601, or without a time zone (unless ``naive_is_utc``);
        the message is meant to follow the caller's key, e.g. ``run.epoch_utc: ...``.
    """
    if isinstance(value, datetime):
        dt = value
    else:
        try:
            dt = datetime.fromisoformat(str(value).replace("Z", "+00:00"))
        except ValueError:
            raise ValueError(f"not an ISO 8601 date-time: {value!r}") from None
    if dt.tzinfo is None:
        if not naive_is_utc:
            raise ValueError(f"needs a time zone (end it with Z for UTC): {value!r}")
        return dt.replace(tzinfo=UTC)
    return dt.astimezone(UTC)


def host_sleep_s(dt_s: float) -> None:
    """Sleep on the host (pacing of replays and retries); never for synchronisation."""
    if dt_s > 0:
        time.sleep(dt_s)


class WallTimer:
    """Elapsed host time, for measuring durations only (cycle time, timeouts)."""

    __slots__ = ("_t0",)

    def __init__(self) -> None:
        self._t0 = time.perf_counter_ns()

    def elapsed_ns(self) -> int:
        return time.perf_counter_ns() - self._t0

    def elapsed_s(self) -> float:
        return self.elapsed_ns() / NS_PER_S

    def restart(self) -> int:
        now = time.perf_counter_ns()
        dt = now - self._t0
        self._t0 = now
        return dt


@dataclass
class TimingStats:
    """Lateness of wake-ups and the number of missed deadlines."""

    overruns: int = 0
    wakeups: int = 0
    _lateness_ns: list[int] = field(default_factory=list)
    _max_samples: int = 100_000

    def record(self, lateness_ns: int) -> None:
        self.wakeups += 1
        if len(self._lateness_ns) < self._max_samples:
            self._lateness_ns.append(lateness_ns)

    def summary(self) -> dict[str, float]:
        """p50/p99/max wake-up lateness [µs] and counts."""
        if not self._lateness_ns:
            return {"wakeups": 0, "overruns": self.overruns, "p50_us": 0.0, "p99_us": 0.0,
                    "max_us": 0.0}
        a = np.asarray(self._lateness_ns, dtype=float) / 1e3
        return {
            "wakeups": self.wakeups,
            "overruns": self.overruns,
            "p50_us": float(np.percentile(a, 50)),
            "p99_us": float(np.percentile(a, 99)),
            "max_us": float(a.max()),
        }


class RealTimeClock:
    """Simulation time paced to the host monotonic clock.

    :param speed: simulated seconds per wall second (1.0 = real time).
    :param start_ns: simulation time at construction [ns].
    :param overrun_tolerance_ns: a deadline asked for more than this late
        counts as an overrun (in simulation time).
    :param stop: optional event that ends ``sleep_until`` early (returns False).
    """

    def __init__(
        self,
        speed: float = 1.0,
        start_ns: int = 0,
        overrun_tolerance_ns: int = 1_000_000,
        stop: threading.Event | None = None,
        _monotonic_ns: Callable[[], int] = time.monotonic_ns,
        _sleep: Callable[[float], None] | None = None,
    ) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be positive, got {speed}")
        self.speed = float(speed)
        self._mono = _monotonic_ns
        self._wall0 = _monotonic_ns()
        self._start_ns = int(start_ns)
        self.tolerance_ns = int(overrun_tolerance_ns)
        self._stop = stop or threading.Event()
        self._sleep = _sleep
        self.stats = TimingStats()

    def now_ns(self) -> int:
        return self._start_ns + round((self._mono() - self._wall0) * self.speed)

    def _wall_deadline(self, t_ns: int) -> int:
        return self._wall0 + round((t_ns - self._start_ns) / self.speed)

    def sleep_until(self, t_ns: int) -> bool:
        if self._stop.is_set():
            return False
        late = self.now_ns() - t_ns
        if late > self.tolerance_ns:
            # Missed the deadline before we even started waiting.
            self.stats.overruns += 1
            self.stats.record(late)
            return True
        deadline = self._wall_deadline(t_ns)
        while True:
            remaining = deadline - self._mono()
            if remaining <= 0:
                break
            if self._sleep is not None:
                self._sleep(remaining / NS_PER_S)
            elif self._stop.wait(remaining / NS_PER_S):
                return False
        self.stats.record(self.now_ns() - t_ns)
        return not self._stop.is_set()


class LockstepTransport(Protocol):
    """How lockstep ticks and acks travel (Zenoh in the testbed, a queue in tests)."""

    def wait_tick(self, timeout_s: float) -> tuple[int, int, dict[str, int], bool] | None:
        """Next tick as (seq, t_ns, tx_counts, final), or None on timeout."""
        ...

    def send_ack(self, seq: int, t_ns: int, tx_counts: dict[str, int], cycle_ns: int) -> None:
        ...


class LockstepError(RuntimeError):
    """The lockstep partner went silent or broke the protocol."""


class StopRequested(Exception):  # noqa: N818 - a request, not an error
    """The process was asked to stop while waiting on its lockstep partner."""


class LockstepClock:
    """The flight software's clock in lockstep with the simulator.

    :param transport: carries ticks in and acks out.
    :param tx_counts: returns the FSW's cumulative frames sent per link; sent
        with each ack so the simulator waits until it has received them all.
    :param rx_barrier: called with the simulator's cumulative frames sent per
        link for a tick; must return once this side has received that many
        (it pumps the buses), so the FSW cycle for a tick always sees every
        frame of that tick and nothing later: deterministic by construction.
    :param timeout_s: wall time to wait for a tick before declaring the
        simulator lost.
    """

    def __init__(
        self,
        transport: LockstepTransport,
        tx_counts: Callable[[], dict[str, int]] = dict,
        rx_barrier: Callable[[dict[str, int]], None] = lambda counts: None,
        timeout_s: float = 30.0,
    ) -> None:
        self._transport = transport
        self._tx_counts = tx_counts
        self._rx_barrier = rx_barrier
        self.timeout_s = timeout_s
        self._t_ns = -1
        self.arriving_ns: int | None = None  # tick whose frames the barrier waits for
        self._seq = -1
        self._acked = True
        self.final = False
        self.ticks = 0
        self._cycle = WallTimer()

    def now_ns(self) -> int:
        if self._t_ns < 0:
            raise LockstepError("no tick received yet: call sleep_until first")
        return self._t_ns

    def _ack(self) -> None:
        if not self._acked:
            self._transport.send_ack(self._seq, self._t_ns, self._tx_counts(),
                                     self._cycle.elapsed_ns())
            self._acked = True

    def sleep_until(self, t_ns: int) -> bool:
        """Acknowledge the current tick, then wait for a tick at or after ``t_ns``."""
        self._ack()
        while True:
            if self.final:
                return False
            got = self._transport.wait_tick(self.timeout_s)
            if got is None:
                raise LockstepError(
                    f"no clock tick from the simulator within {self.timeout_s:.0f} s "
                    f"(last tick t = {self._t_ns / NS_PER_S:.3f} s)"
                )
            seq, tick_ns, counts, final = got
            if seq != self._seq + 1 and self._seq >= 0:
                raise LockstepError(f"tick sequence jumped from {self._seq} to {seq}")
            if tick_ns < self._t_ns:
                raise LockstepError(f"simulation time went back: {tick_ns} < {self._t_ns}")
            self.arriving_ns = tick_ns  # the barrier's frames were sent at this tick
            self._rx_barrier(counts)
            self._seq, self._t_ns, self.final = seq, tick_ns, final
            self._acked = False
            self.ticks += 1
            self._cycle.restart()
            if tick_ns >= t_ns:
                return not final
            # Not our time yet: nothing to do for this tick.
            self._ack()


class LockstepLeader:
    """The simulator's side of lockstep: announce a tick, wait for its ack.

    :param publish_tick: sends (seq, t_ns, tx_counts, final).
    :param wait_ack: returns the ack (seq, tx_counts, cycle_ns) or None on timeout.
    :param rx_barrier: called with the FSW's cumulative tx counts; returns once
        the simulator has received them all.
    """

    def __init__(
        self,
        publish_tick: Callable[[int, int, dict[str, int], bool], None],
        wait_ack: Callable[[float], tuple[int, dict[str, int], int] | None],
        rx_barrier: Callable[[dict[str, int]], None] = lambda counts: None,
        timeout_s: float = 30.0,
    ) -> None:
        self._publish = publish_tick
        self._wait = wait_ack
        self._rx_barrier = rx_barrier
        self.timeout_s = timeout_s
        self.seq = -1
        self.fsw_cycle_ns: list[int] = []

    def tick(self, t_ns: int, tx_counts: dict[str, int], final: bool = False) -> None:
        """Announce time ``t_ns`` and block until the FSW has finished its cycle."""
        self.seq += 1
        self._publish(self.seq, t_ns, tx_counts, final)
        if final:
            return
        while True:
            got = self._wait(self.timeout_s)
            if got is None:
                raise LockstepError(
                    f"flight software did not finish its cycle for t = {t_ns / NS_PER_S:.3f} s "
                    f"within {self.timeout_s:.0f} s"
                )
            seq, counts, cycle_ns = got
            if seq == self.seq:
                break
            if seq > self.seq:
                raise LockstepError(f"ack for future tick {seq} (current {self.seq})")
        self._rx_barrier(counts)
        if len(self.fsw_cycle_ns) < 1_000_000:
            self.fsw_cycle_ns.append(cycle_ns)
