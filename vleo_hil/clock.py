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

import dataclasses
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


def host_cpu_s() -> float:
    """CPU seconds this process has used (user + system), for CPU % figures."""
    return time.process_time()


#: real time: the interpreter's thread switch interval [s]. A Zenoh callback (a time edge,
#: a device frame) waits for the GIL while another thread computes; at CPython's 5 ms
#: default that wait was the largest term of the sim-FSW clock offset and of the frame
#: receive times (docs/fsw.md "Time base").
REALTIME_SWITCH_INTERVAL_S = 1e-4


def use_realtime_thread_switching() -> None:
    """Real-time processes: hand the GIL to a waiting thread (an arriving edge or
    frame) within :data:`REALTIME_SWITCH_INTERVAL_S` instead of 5 ms."""
    import sys

    sys.setswitchinterval(REALTIME_SWITCH_INTERVAL_S)


class RealtimePriorityError(RuntimeError):
    """SCHED_FIFO was refused (no permission) or the priority is out of range."""


def _fifo_range() -> tuple[int, int]:
    import os

    return os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)


def check_realtime_priority(priority: int) -> None:
    """Whether this process may run threads under SCHED_FIFO ``priority`` (tried on a
    short-lived thread of its own, so nothing else changes).

    :raises RealtimePriorityError: out of range or not permitted (the message says why)."""
    import os

    lo, hi = _fifo_range()
    if not lo <= priority <= hi:
        raise RealtimePriorityError(f"--rt-priority {priority}: SCHED_FIFO priorities are "
                                    f"{lo}..{hi}")
    err: list[OSError] = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError as exc:
            err.append(exc)

    th = threading.Thread(target=probe, name="rt-priority-probe")
    th.start()
    th.join()
    if err:
        raise RealtimePriorityError(
            f"--rt-priority {priority}: SCHED_FIFO not permitted ({err[0].strerror}): run "
            f"as a user with an rtprio limit of at least {priority} (limits.conf "
            f"`rtprio`, systemd LimitRTPRIO) or CAP_SYS_NICE, or leave --rt-priority out")


def use_realtime_priority(priority: int) -> int:
    """Put every thread of this process under SCHED_FIFO ``priority`` (a bench's real-time
    scheduling, as PX4 on Linux and PREEMPT_RT set-ups do): the threads running now,
    and, since a new thread inherits its creator's policy, those started later (call it
    before the Zenoh session opens). Returns the number of threads set.

    :raises RealtimePriorityError: out of range or not permitted."""
    import os

    check_realtime_priority(priority)
    n = 0
    for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            n += 1
        except ProcessLookupError:  # the thread ended meanwhile
            continue
        except OSError as exc:
            raise RealtimePriorityError(
                f"--rt-priority {priority}: SCHED_FIFO refused for thread {tid}: "
                f"{exc.strerror}") from None
    return n


def host_clock_id() -> str:
    """Identity of this host's monotonic clock (the kernel's boot id): two processes
    with the same one read the same monotonic clock ("" where unknown)."""
    try:
        with open("/proc/sys/kernel/random/boot_id", encoding="ascii") as f:
            return f.read(64).strip()
    except OSError:
        return ""


def host_monotonic_ns() -> int:
    """Host monotonic nanoseconds (the stamp of :func:`host_clock_id`'s clock)."""
    return time.monotonic_ns()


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
    _recent_max_ns: int = 0

    def record(self, lateness_ns: int) -> None:
        self.wakeups += 1
        self._recent_max_ns = max(self._recent_max_ns, lateness_ns)
        if len(self._lateness_ns) < self._max_samples:
            self._lateness_ns.append(lateness_ns)

    def take_recent_max_ns(self) -> int:
        """Largest lateness since the last call (telemetry), then reset."""
        m, self._recent_max_ns = self._recent_max_ns, 0
        return m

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

    def ack(self) -> None:
        """Acknowledge the current tick now (once; :meth:`sleep_until` then does not):
        the leader goes on while this side does work that is not part of the cycle."""
        self._ack()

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


# ---------------------------------------------------------------------------- time base
# Real time: the FSW's clock disciplined to a time source (the simulator's SimTime edges,
# or the GPS receiver's time): docs/fsw.md "Time base". The estimator is a pure step
# function on (state, one edge); DisciplinedClock is the FSW's clock built on it.


@dataclass(frozen=True, slots=True)
class DisciplineConfig:
    """Bounds and gains of the clock discipline (all times in FSW/simulation ns).

    :param step_ns: an offset larger than this on two edges in a row is stepped out (an
        event); a single such edge is an outlier (ignored, counted); a smaller one is
        slewed out.
    :param max_rate: bound on the estimated oscillator rate correction (fraction).
    :param max_slew: bound on the extra rate used to slew an offset out (fraction).
    :param k_offset: fraction of the measured offset slewed out before the next edge when
        the edge came early for the clock (the clock is behind: no delay makes an edge
        early).
    :param k_offset_late: the same for an edge late for the clock once the rate has been
        measured (before, ``k_offset``: the lateness may be the oscillator's drift): a
        message delay (scheduling, transport; one-sided, heavy-tailed) looks like a
        clock ahead, so a late edge moves the clock little and the clock follows the
        earliest arrivals, the lower envelope of the delay, not its mean.
    :param k_rate: weight of each new rate measurement in the rate estimate (a low-pass:
        each measurement carries the delays of its two edges).
    :param rate_window_edges: the rate is measured between the least-delayed edges of
        two windows of this many edge intervals, from the source's own times and the
        local stamps (not from the offset loop, whose bounded slew and asymmetric gain
        make it biased under one-sided delays): the least-delayed edge of a window is the
        one with the largest source time minus scaled local stamp, and its delay is near
        the delay's floor, whatever the tail.
    :param edge_interval_ns: nominal time between edges (the PPS: 1 s).
    :param holdover_ns: time without an edge after which the clock is in holdover.
    :param settle_edges: edges of a time base before one far-off edge counts as an
        outlier rather than a step.
    :param late_step_edges: far-off edges *late* for the clock in a row before the clock
        steps back (an early edge needs two): no delay makes an edge early, but a stall
        of the sender or the host makes a few in a row late, and stepping back on them
        (then forward again) is two steps of the FSW's time for a scheduling hiccup.
    """

    step_ns: int = 20_000_000
    max_rate: float = 1e-3
    max_slew: float = 2e-3
    k_offset: float = 1.0
    k_offset_late: float = 0.01
    k_rate: float = 0.25
    rate_window_edges: int = 30
    edge_interval_ns: int = NS_PER_S
    holdover_ns: int = 3 * NS_PER_S
    settle_edges: int = 3
    late_step_edges: int = 5

    @classmethod
    def for_speed(cls, speed: float, arrival_stamped: bool = True) -> DisciplineConfig:
        """The bounds for a speed factor: host scheduling delays an edge by wall ms,
        which is speed x that in simulated time, so the step threshold and the holdover
        delay scale with the speed (holdover after 3 missed edges, never under 1 s of
        wall time). ``arrival_stamped=False``: the edges are stamped when a cycle reads
        them (the GPS time of a receiver log), not on arrival; their lateness is the
        read's tick quantisation, not a one-sided delay: one gain of 0.5 for both
        signs (an edge then moves the clock within the quantisation step, not across)."""
        base = cls()
        k_early, k_late = (base.k_offset, base.k_offset_late) if arrival_stamped else (0.5, 0.5)
        return cls(step_ns=max(20_000_000, round(speed * 20e6)),
                   holdover_ns=max(3 * NS_PER_S, round(speed * NS_PER_S)),
                   k_offset=k_early, k_offset_late=k_late)

    def __post_init__(self) -> None:
        if not (self.step_ns > 0 and self.edge_interval_ns > 0 and self.holdover_ns > 0):
            raise ValueError("DisciplineConfig: step_ns, edge_interval_ns and holdover_ns "
                             "must be positive")
        if not (0 < self.k_offset <= 1 and 0 < self.k_offset_late <= 1
                and 0 <= self.k_rate <= 1):
            raise ValueError("DisciplineConfig: k_offset and k_offset_late in (0, 1], "
                             "k_rate in [0, 1]")
        if self.rate_window_edges < 1:
            raise ValueError("DisciplineConfig: rate_window_edges must be at least 1")
        if not (0 <= self.max_rate < 0.1 and 0 <= self.max_slew < 0.1):
            raise ValueError("DisciplineConfig: max_rate and max_slew in [0, 0.1)")


@dataclass(frozen=True, slots=True)
class DisciplineState:
    """The disciplined clock between edges.

    FSW time at local oscillator reading ``L`` (ns, scaled by the speed factor ``s``):
    ``T(L) = t_ns + s (L - local_ns) (1 + rate) + s slew min(L - local_ns, D)``, with
    ``D`` the nominal edge interval in local ns: continuous and increasing in ``L`` (the
    slew lasts one edge interval, so a lost source cannot make it run away).
    """

    local_ns: int = 0       # anchor: local oscillator reading [ns]
    t_ns: int = 0           # FSW time at the anchor [ns]
    rate: float = 0.0       # oscillator rate correction (estimated)
    slew: float = 0.0       # extra rate until the next edge (offset removal)
    locked: bool = False
    holdover: bool = False
    epoch: int | None = None  # the time source's time base
    last_edge_local_ns: int = 0
    edges: int = 0
    steps: int = 0
    holdovers: int = 0
    outliers: int = 0
    step_pending: bool = False  # the last edge was off by more than step_ns
    late_pending: int = 0  # far-off late edges in a row (outliers so far)
    # the rate's baseline: the least-delayed edge of the last window (local stamp,
    # source time; base_local_ns < 0: none yet), the source time the current window
    # started at and its least-delayed edge so far
    base_local_ns: int = -1
    base_ref_ns: int = 0
    window_ref_ns: int = 0
    best_local_ns: int = -1
    best_ref_ns: int = 0
    rate_measured: bool = False  # at least one rate measurement taken since the lock


def disciplined_time_ns(st: DisciplineState, local_ns: int, speed: float,
                        cfg: DisciplineConfig) -> int:
    """FSW time [ns] at local oscillator reading ``local_ns`` (see :class:`DisciplineState`)."""
    dl = local_ns - st.local_ns
    d_slew = min(dl, cfg.edge_interval_ns / speed) if dl > 0 else dl
    return st.t_ns + round(speed * (dl * (1.0 + st.rate) + st.slew * d_slew))


def discipline_edge(st: DisciplineState, cfg: DisciplineConfig, speed: float,
                    local_ns: int, ref_ns: int, epoch: int = 0, gain: float | None = None
                    ) -> tuple[DisciplineState, int | None, tuple[str, ...]]:
    """One time edge: the source says it is ``ref_ns`` at local reading ``local_ns``.

    ``gain``: the offset gain for either sign, in place of ``k_offset`` /
    ``k_offset_late`` (a two-way measurement, :func:`two_way_gain`: its error is the
    path's asymmetry, two-sided, not a one-sided delay).

    Returns the new state, the offset measured at the edge (source minus FSW clock [ns];
    None when the clock was not locked to this time base, i.e. nothing to compare) and
    the events (lock, step, back from holdover). Pure: no clock is read.
    """
    if not st.locked or st.epoch != epoch:
        why = ("time locked" if not st.locked and st.edges == 0 else
               "time locked again" if not st.locked else "time source restarted")
        before = disciplined_time_ns(st, local_ns, speed, cfg)
        new = dataclasses.replace(
            st, local_ns=local_ns, t_ns=ref_ns, rate=st.rate if st.epoch == epoch else 0.0,
            slew=0.0, locked=True, holdover=False, epoch=epoch, step_pending=False,
            late_pending=0,
            last_edge_local_ns=local_ns, edges=st.edges + 1,
            steps=st.steps + (1 if st.edges else 0), base_local_ns=-1,
            window_ref_ns=ref_ns, best_local_ns=local_ns, best_ref_ns=ref_ns,
            rate_measured=st.rate_measured and st.epoch == epoch)
        ev = f"{why}: t = {ref_ns / NS_PER_S:.3f} s (clock stepped by " \
             f"{(ref_ns - before) / 1e6:+.1f} ms)"
        return new, None, (ev,)
    pred = disciplined_time_ns(st, local_ns, speed, cfg)
    err = ref_ns - pred
    if gain is not None and st.edges < cfg.settle_edges and not st.holdover \
            and abs(err) <= cfg.step_ns:
        # settling after the lock (the FSW waits for it before its first cycle): a
        # two-way measurement is taken whole, not slewed out at max_slew (a lock on a
        # delayed edge was ~10 ms off under load, 5 s of slewing)
        return dataclasses.replace(st, local_ns=local_ns, t_ns=ref_ns, slew=0.0,
                                   last_edge_local_ns=local_ns, edges=st.edges + 1,
                                   step_pending=False, late_pending=0), err, ()
    events: list[str] = []
    if st.holdover:
        gap = (local_ns - st.last_edge_local_ns) * speed / NS_PER_S
        events.append(f"time source back after {gap:.1f} s: offset {err / 1e6:+.3f} ms")
    settled = not st.holdover and st.edges >= cfg.settle_edges
    if abs(err) > cfg.step_ns and not st.holdover and (
            (settled and not st.step_pending)
            or (err < 0 and st.late_pending + 1 < cfg.late_step_edges)):
        # one edge far off (a delayed message on a loaded host) is not a time step: the
        # clock steps only when the next edge agrees, or the next late_step_edges - 1 for
        # late ones (an early one at once while settling after a lock: the locking edge
        # itself may have been the delayed one; a late one never)
        return dataclasses.replace(st, step_pending=True, outliers=st.outliers + 1,
                                   late_pending=st.late_pending + 1 if err < 0 else 0
                                   ), err, ()
    if abs(err) > cfg.step_ns:
        events.append(f"time step: clock stepped by {err / 1e6:+.1f} ms to t = "
                      f"{ref_ns / NS_PER_S:.3f} s")
        new = dataclasses.replace(st, local_ns=local_ns, t_ns=ref_ns, slew=0.0,
                                  holdover=False, last_edge_local_ns=local_ns,
                                  edges=st.edges + 1, steps=st.steps + 1,
                                  step_pending=False, late_pending=0, base_local_ns=-1,
                                  window_ref_ns=ref_ns, best_local_ns=local_ns,
                                  best_ref_ns=ref_ns)  # the source's time jumped
        return new, err, tuple(events)
    rate, rate_measured = st.rate, st.rate_measured
    base_local, base_ref = st.base_local_ns, st.base_ref_ns
    window_ref, best_local, best_ref = st.window_ref_ns, st.best_local_ns, st.best_ref_ns
    # the rate from the least-delayed edge of each window (a holdover inside a window is
    # fine: both stamps are real edges). A late edge is never the best of its window,
    # and neither is the run-ending notice, which repeats its second's time a fraction
    # of a millisecond later: taken as an edge of its own by the old loop estimate, its
    # jitter over that span pinned the rate to its bound.
    f = speed * (1.0 + rate)  # ranked on the rate estimate: a drift is not a delay
    if best_local < 0 or ref_ns - f * local_ns > best_ref - f * best_local:
        best_local, best_ref = local_ns, ref_ns
    if ref_ns - window_ref >= cfg.rate_window_edges * cfg.edge_interval_ns:
        if base_local >= 0 and best_local > base_local and (
                best_ref - base_ref) * 2 >= cfg.rate_window_edges * cfg.edge_interval_ns:
            measured = (best_ref - base_ref) / ((best_local - base_local) * speed) - 1.0
            rate = measured if not rate_measured else rate + cfg.k_rate * (measured - rate)
            rate = min(max(rate, -cfg.max_rate), cfg.max_rate)
            rate_measured = True
        base_local, base_ref = best_local, best_ref
        window_ref, best_local, best_ref = ref_ns, -1, 0
    # a late edge is mostly its delay once the rate is known; before, it may be the
    # oscillator's drift, which the full gain follows until the rate is measured
    k = gain if gain is not None else (
        cfg.k_offset if err >= 0 or not rate_measured else cfg.k_offset_late)
    slew = min(max(k * err / cfg.edge_interval_ns, -cfg.max_slew), cfg.max_slew)
    new = dataclasses.replace(st, local_ns=local_ns, t_ns=pred, rate=rate, slew=slew,
                              holdover=False, last_edge_local_ns=local_ns,
                              edges=st.edges + 1, step_pending=False, late_pending=0,
                              base_local_ns=base_local, base_ref_ns=base_ref,
                              window_ref_ns=window_ref, best_local_ns=best_local,
                              best_ref_ns=best_ref, rate_measured=rate_measured)
    return new, err, tuple(events)


def discipline_check(st: DisciplineState, cfg: DisciplineConfig, speed: float,
                     local_ns: int) -> tuple[DisciplineState, tuple[str, ...]]:
    """Between edges: enter holdover when the source has been silent ``holdover_ns``
    (the clock runs on with its rate estimate, no slew). Pure."""
    if not st.locked or st.holdover:
        return st, ()
    silent_ns = (local_ns - st.last_edge_local_ns) * speed
    if silent_ns <= cfg.holdover_ns:
        return st, ()
    now = disciplined_time_ns(st, local_ns, speed, cfg)
    new = dataclasses.replace(st, local_ns=local_ns, t_ns=now, slew=0.0, holdover=True,
                              holdovers=st.holdovers + 1)
    return new, (f"time source lost: no time edge for {silent_ns / NS_PER_S:.1f} s, "
                 f"holdover on the FSW oscillator (rate {st.rate * 1e6:+.1f} ppm)",)


# ----------------------------------------------------------------- path delay (two-way)
# The edges' one-way delivery delay biases the clock: the discipline follows the
# least-delayed edges, so the FSW lags the source by that delay's floor. A two-way
# exchange with the time master measures it, as IEEE 1588's delay request / response and
# NTP do: docs/fsw.md "Time base". Pure functions on a PathDelayState.


@dataclass(frozen=True, slots=True)
class PathDelayConfig:
    """The two-way exchange with the time master (local oscillator ns).

    :param window: answered exchanges kept; the path delay is half the round trip of the
        fastest of them (delay jitter is one-sided: the fastest exchange is the nearest
        to the path's own delay, as NTP's clock filter and PTP servos take it).
    :param max_round_trip_ns: an answer arriving later than this after its request is
        rejected (late, counted), as is one that matches no pending request.
    :param fixed_delay_ns: the one-way delay taken while no exchange has been answered
        (no two-way path: the GPS time as the only source, a master that does not
        answer); 0: the edges as they come.
    :param max_pending: requests awaiting their answer kept (the oldest dropped first).
    :param k_offset: offset gain of a two-way measurement (either sign: its error, half
        the difference of its two legs, is two-sided) whose round trip is within
        ``quality_margin_ns`` of the window's fastest; a slower one (its error is only
        bounded by half its round trip) gets ``k_offset x (fastest + margin) / round
        trip`` (:func:`two_way_gain`).
    :param quality_margin_ns: see ``k_offset``.
    """

    window: int = 300
    max_round_trip_ns: int = 20_000_000
    fixed_delay_ns: int = 0
    max_pending: int = 8
    k_offset: float = 0.3
    quality_margin_ns: int = 500_000

    def __post_init__(self) -> None:
        if not (self.window >= 1 and self.max_pending >= 1 and self.max_round_trip_ns > 0
                and self.fixed_delay_ns >= 0 and 0 < self.k_offset <= 1
                and self.quality_margin_ns >= 0):
            raise ValueError("PathDelayConfig: window and max_pending at least 1, "
                             "max_round_trip_ns positive, fixed_delay_ns and "
                             "quality_margin_ns not negative, k_offset in (0, 1]")


@dataclass(frozen=True, slots=True)
class PathDelayState:
    """Requests in flight and the one-way delays of the last answered exchanges."""

    seq: int = 0  # the next request's number
    pending: tuple[tuple[int, int], ...] = ()  # (seq, origin_ns) awaiting an answer
    delays_ns: tuple[int, ...] = ()  # half round trips of the last window [local ns]
    answered: int = 0
    rejected: int = 0


def path_delay_request(st: PathDelayState, cfg: PathDelayConfig, local_ns: int
                       ) -> tuple[PathDelayState, int]:
    """A request leaves at local reading ``local_ns`` (t1): the new state and its number."""
    pending = (*st.pending, (st.seq, int(local_ns)))[-cfg.max_pending:]
    return dataclasses.replace(st, seq=st.seq + 1, pending=pending), st.seq


def path_delay_answer(st: PathDelayState, cfg: PathDelayConfig, seq: int, origin_ns: int,
                      local_ns: int) -> tuple[PathDelayState, int | None]:
    """An answer to request ``seq`` echoing ``origin_ns`` arrives at local reading
    ``local_ns`` (t4). Returns the new state and the exchange's one-way delay (half its
    round trip, local ns), or None when rejected: no pending request with that number
    and origin (a stray, repeated or forged answer), arriving before its request or
    later than ``max_round_trip_ns``. A late answer also retires its request."""
    match = next((p for p in st.pending if p[0] == seq), None)
    if match is None or match[1] != origin_ns:
        return dataclasses.replace(st, rejected=st.rejected + 1), None
    pending = tuple(p for p in st.pending if p[0] != seq)
    rtt = int(local_ns) - origin_ns
    if not 0 <= rtt <= cfg.max_round_trip_ns:
        return dataclasses.replace(st, pending=pending, rejected=st.rejected + 1), None
    delay = rtt // 2
    return dataclasses.replace(st, pending=pending, answered=st.answered + 1,
                               delays_ns=(*st.delays_ns, delay)[-cfg.window:]), delay


def two_way_gain(st: PathDelayState, cfg: PathDelayConfig, round_trip_ns: int) -> float:
    """Offset gain of a two-way measurement of round trip ``round_trip_ns``: ``k_offset``
    within ``quality_margin_ns`` of the window's fastest round trip, less beyond."""
    fastest = 2 * min(st.delays_ns) if st.delays_ns else round_trip_ns
    limit = fastest + cfg.quality_margin_ns
    return cfg.k_offset * min(1.0, limit / max(round_trip_ns, 1))


def path_delay_ns(st: PathDelayState, cfg: PathDelayConfig) -> int:
    """The one-way path delay to take off the edges [local ns]: half the fastest round
    trip of the window, ``fixed_delay_ns`` before any answer."""
    return min(st.delays_ns) if st.delays_ns else cfg.fixed_delay_ns


class DisciplinedClock:
    """The FSW's real-time clock disciplined to a time source (docs/fsw.md "Time base").

    The host monotonic clock is the FSW's oscillator; :meth:`edge` (any thread) hands in
    a time edge of the source; :func:`discipline_edge` / :func:`discipline_check` keep the
    mapping. Until the first edge the clock free-runs from 0 at construction.

    :attr events: time events not yet taken by the FSW (:meth:`take_events`).
    :attr offsets_ns: offset measured at each edge (source minus FSW clock) [ns].
    :attr steps: steps so far (lock after the first, time source restarts, big offsets);
        the FSW re-aligns its executive when it changes.
    :attr path: the two-way exchange with the time master (:meth:`sync_request`,
        :meth:`sync_answer`); each edge is taken as ``speed x`` :func:`path_delay_ns`
        later than it says (its delivery delay), ``path_config.fixed_delay_ns`` (0 by
        default) while no exchange has been answered.
    :attr path_delays_ns: one-way delay (half round trip) of each answered exchange.
    :attr two_way_edges: edges measured two-way: when an exchange of the same time base
        was answered since the previous edge, the fastest of them stands for the edge
        (the source's time at the exchange's midpoint, with :func:`two_way_gain`), as
        an NTP client takes its fastest sample; the edge itself still gives the time
        base, the run-ending notice and the holdover.
    :attr sync_offsets_ns: the offset measured by each answered exchange (source time at
        the handling minus the FSW clock at the exchange's midpoint) [ns].
    """

    def __init__(self, speed: float = 1.0, config: DisciplineConfig | None = None,
                 overrun_tolerance_ns: int = 1_000_000,
                 stop: threading.Event | None = None,
                 path_config: PathDelayConfig | None = None,
                 _monotonic_ns: Callable[[], int] = time.monotonic_ns) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be positive, got {speed}")
        self.speed = float(speed)
        self.config = config or DisciplineConfig()
        self.path_config = path_config or PathDelayConfig()
        self.path = PathDelayState()
        self.path_delays_ns: list[int] = []
        self.sync_offsets_ns: list[int] = []
        self._answers: list[tuple[int, int, int]] = []  # (midpoint local, ref, epoch)
        # the fastest exchange since the last edge: (round trip, midpoint local, ref, epoch)
        self._best: tuple[int, int, int, int] | None = None
        self.two_way_edges = 0
        self.tolerance_ns = int(overrun_tolerance_ns)
        self._mono = _monotonic_ns
        self._stop = stop or threading.Event()
        self._lock = threading.Lock()
        self._edges: list[tuple[int, int, int, int | None]] = []
        self._locked_evt = threading.Event()
        self.state = DisciplineState(local_ns=_monotonic_ns())
        self.stats = TimingStats()
        self.offsets_ns: list[int] = []
        #: same host clock only: the exact offset (source clock minus FSW clock at the
        #: same instant) at each edge, before the edge is applied [ns]
        self.exact_offsets_ns: list[int] = []
        self._host_clock = host_clock_id()
        self.events: list[str] = []
        self.final = False
        self._final_pending = False

    def local_ns(self) -> int:
        """The FSW oscillator's reading now (stamp of a received edge)."""
        return self._mono()

    def edge(self, ref_ns: int, epoch: int = 0, local_ns: int | None = None,
             final: bool = False, host_clock: str = "", host_sent_ns: int = 0) -> None:
        """A time edge from the source (thread-safe; applied on the next clock read).
        ``final``: the source announces the end of the run. ``host_clock`` /
        ``host_sent_ns``: the source's host clock and its reading at the send (when it is
        this host's clock, the exact offset is recorded; the discipline ignores them)."""
        stamp = self._mono() if local_ns is None else local_ns
        sent = int(host_sent_ns) if host_clock and host_clock == self._host_clock else None
        with self._lock:
            self._edges.append((stamp, int(ref_ns), int(epoch), sent))
            if final:
                self._final_pending = True
        self._locked_evt.set()

    def sync_request(self) -> tuple[int, int]:
        """A two-way request leaves now (thread-safe): its (seq, origin_ns) to send."""
        with self._lock:
            local = self._mono()
            self.path, seq = path_delay_request(self.path, self.path_config, local)
        return seq, local

    def sync_answer(self, seq: int, origin_ns: int, ref_ns: int, epoch: int = 0,
                    local_ns: int | None = None) -> bool:
        """The master's answer to request ``seq`` (thread-safe): it said ``ref_ns`` when it
        handled the request. False when rejected (stray, forged, late; counted in
        ``path.rejected``)."""
        stamp = self._mono() if local_ns is None else local_ns
        with self._lock:
            self.path, delay = path_delay_answer(self.path, self.path_config, int(seq),
                                                 int(origin_ns), stamp)
            if delay is None:
                return False
            rtt, mid = stamp - int(origin_ns), stamp - delay
            if self._best is None or rtt < self._best[0]:
                self._best = (rtt, mid, int(ref_ns), int(epoch))
            if len(self.path_delays_ns) < 1_000_000:
                self.path_delays_ns.append(delay)
                self._answers.append((mid, int(ref_ns), int(epoch)))
        return True

    @property
    def path_delay_ns(self) -> int:
        """The one-way delay taken off the edges now [local ns]."""
        with self._lock:
            return path_delay_ns(self.path, self.path_config)

    def _update(self) -> None:
        with self._lock:
            edges, self._edges = self._edges, []
            answers, self._answers = self._answers, []
            best = self._best if edges else None
            if edges:
                self._best = None
            if self._final_pending:
                self.final = True
            path = self.path
            delay = round(path_delay_ns(path, self.path_config) * self.speed)
        cfg, st = self.config, self.state
        for mid, ref, epoch in answers:
            if st.locked and st.epoch == epoch and len(self.sync_offsets_ns) < 1_000_000:
                self.sync_offsets_ns.append(ref - disciplined_time_ns(st, mid, self.speed, cfg))
        for local, ref, epoch, sent in edges:
            if sent is not None and st.locked and st.epoch == epoch \
                    and len(self.exact_offsets_ns) < 1_000_000:
                # the source's clock at the stamp instant, on the same host clock
                src = ref + round((local - sent) * self.speed)
                self.exact_offsets_ns.append(
                    src - disciplined_time_ns(st, local, self.speed, cfg))
            if best is not None and best[3] == epoch and best[1] <= local:
                # measured two-way (the lock too): the source's time at the fastest
                # exchange's midpoint, carried to the edge's stamp on the rate estimate
                # (the clock stays continuous; the rate's error over < 1 s is negligible)
                gain = two_way_gain(path, self.path_config, best[0])
                ref2 = best[2] + round(self.speed * (1.0 + st.rate) * (local - best[1]))
                st, off, ev = discipline_edge(st, cfg, self.speed, local, ref2, epoch,
                                              gain=gain)
                self.two_way_edges += 1
            else:
                # one way: the edge left the source its path delay before it arrived
                st, off, ev = discipline_edge(st, cfg, self.speed, local, ref + delay, epoch)
            best = None
            if off is not None and len(self.offsets_ns) < 1_000_000:
                self.offsets_ns.append(off)
            self.events.extend(ev)
        st, ev = discipline_check(st, cfg, self.speed, self._mono())
        self.events.extend(ev)
        self.state = st

    def take_events(self) -> list[str]:
        self._update()
        ev, self.events = self.events, []
        return ev

    @property
    def steps(self) -> int:
        return self.state.steps + (1 if self.state.edges else 0)

    @property
    def epoch(self) -> int | None:
        return self.state.epoch

    def wait_lock(self, timeout_s: float, settle_s: float = 0.0,
                  poll: Callable[[], None] = lambda: None) -> bool:
        """Block until the first edge (True) or ``timeout_s`` / stop (False); then up to
        ``settle_s`` more until the clock has settled (``settle_edges`` edges). ``poll``
        is called every 50 ms while waiting (the two-way requests of the FSW)."""
        timer = WallTimer()
        while not self._locked_evt.wait(0.05):
            if self._stop.is_set() or timer.elapsed_s() >= timeout_s:
                return False
            poll()
        settle = WallTimer()
        self._update()
        while self.state.edges < self.config.settle_edges and settle.elapsed_s() < settle_s:
            poll()
            if self._stop.wait(0.05):
                return False
            self._update()
        return True

    def now_ns(self) -> int:
        self._update()
        return disciplined_time_ns(self.state, self._mono(), self.speed, self.config)

    def sleep_until(self, t_ns: int) -> bool:
        """Block until FSW time ``t_ns``; returns early (True) when the clock stepped, so
        the caller re-reads the time; False on stop or when the source ended the run."""
        steps = self.steps
        first = True
        while True:
            if self._stop.is_set():
                return False
            now = self.now_ns()
            if self.final:
                return False
            if self.steps != steps:
                return True
            late = now - t_ns
            if late >= 0:
                if first and late > self.tolerance_ns:
                    self.stats.overruns += 1
                self.stats.record(late)
                return True
            first = False
            # wall time to wait; at most 100 ms so an edge's correction is taken in time
            wait_s = min(-late / self.speed / (1.0 + self.state.rate) / NS_PER_S, 0.1)
            if self._stop.wait(max(wait_s, 0.0)):
                return False
