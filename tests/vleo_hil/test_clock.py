"""Clock abstraction: lockstep never runs ahead of the FSW; real-time pacing and overruns."""

from __future__ import annotations

import queue
import threading
import time

import pytest

from vleo_hil.clock import (
    NS_PER_S,
    LockstepClock,
    LockstepError,
    LockstepLeader,
    RealTimeClock,
    seconds_to_ns,
)


class QueueTransport:
    """In-process lockstep transport: two queues, as Zenoh carries them in the testbed."""

    def __init__(self) -> None:
        self.ticks: queue.SimpleQueue[tuple[int, int, dict[str, int], bool]] = queue.SimpleQueue()
        self.acks: queue.SimpleQueue[tuple[int, dict[str, int], int]] = queue.SimpleQueue()

    # follower side
    def wait_tick(self, timeout_s: float) -> tuple[int, int, dict[str, int], bool] | None:
        try:
            return self.ticks.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def send_ack(self, seq: int, t_ns: int, tx: dict[str, int], cycle_ns: int) -> None:
        self.acks.put((seq, tx, cycle_ns))

    # leader side
    def publish(self, seq: int, t_ns: int, tx: dict[str, int], final: bool) -> None:
        self.ticks.put((seq, t_ns, tx, final))

    def wait_ack(self, timeout_s: float) -> tuple[int, dict[str, int], int] | None:
        try:
            return self.acks.get(timeout=timeout_s)
        except queue.Empty:
            return None


def test_lockstep_never_runs_ahead_of_the_fsw() -> None:
    """The leader cannot announce tick k+1 before the follower finished cycle k.

    The follower deliberately takes a while in its cycle; the leader's tick
    times, recorded as they are announced, must never exceed the FSW time of
    the last completed cycle plus one step.
    """
    tr = QueueTransport()
    step = seconds_to_ns(0.1)
    leader = LockstepLeader(tr.publish, tr.wait_ack, timeout_s=5.0)
    clock = LockstepClock(tr, timeout_s=5.0)
    completed: list[int] = []
    announced: list[tuple[int, int]] = []  # (tick time, cycles completed when announced)
    lock = threading.Lock()

    def fsw() -> None:
        t = 0
        while clock.sleep_until(t):
            now = clock.now_ns()
            assert now == t
            # "work" that lets the leader run if it wanted to run ahead
            for _ in range(3):
                time.sleep(0)
            with lock:
                completed.append(now)
            t += step

    th = threading.Thread(target=fsw)
    th.start()
    for k in range(50):
        with lock:
            announced.append((k * step, len(completed)))
        leader.tick(k * step, {})
    leader.tick(50 * step, {}, final=True)
    th.join(5.0)
    assert not th.is_alive()
    assert completed == [k * step for k in range(50)]
    for k, (_t, done) in enumerate(announced):
        # when tick k was announced, exactly cycles 0..k-1 had completed
        assert done == k


def test_lockstep_follower_skips_ticks_before_its_deadline() -> None:
    """An FSW sleeping until 1 s acknowledges the intermediate 0.1 s ticks at once."""
    tr = QueueTransport()
    leader = LockstepLeader(tr.publish, tr.wait_ack, timeout_s=5.0)
    clock = LockstepClock(tr, timeout_s=5.0)
    woke: list[int] = []

    def fsw() -> None:
        t = 0
        while clock.sleep_until(t):
            woke.append(clock.now_ns())
            t += NS_PER_S

    th = threading.Thread(target=fsw)
    th.start()
    for k in range(31):
        leader.tick(k * seconds_to_ns(0.1), {})
    leader.tick(31 * seconds_to_ns(0.1), {}, final=True)
    th.join(5.0)
    assert woke == [0, NS_PER_S, 2 * NS_PER_S, 3 * NS_PER_S]
    assert clock.ticks == 32


def test_lockstep_barrier_receives_counts_of_every_tick() -> None:
    tr = QueueTransport()
    seen: list[dict[str, int]] = []
    clock = LockstepClock(tr, tx_counts=lambda: {"can0": 7}, rx_barrier=seen.append,
                          timeout_s=5.0)
    got: list[tuple[int, dict[str, int], int]] = []
    leader = LockstepLeader(tr.publish, tr.wait_ack, rx_barrier=lambda c: got.append(
        (0, c, 0)), timeout_s=5.0)
    th = threading.Thread(target=lambda: [clock.sleep_until(t) for t in (0, 1, 2)])
    th.start()
    leader.tick(0, {"can0": 3})
    leader.tick(1, {"can0": 5})
    leader.tick(2, {"can0": 9}, final=True)
    th.join(5.0)
    assert seen == [{"can0": 3}, {"can0": 5}, {"can0": 9}]
    assert [c for _, c, _ in got] == [{"can0": 7}, {"can0": 7}]


def test_lockstep_silent_simulator_is_an_error_not_a_hang() -> None:
    clock = LockstepClock(QueueTransport(), timeout_s=0.2)
    with pytest.raises(LockstepError, match="no clock tick"):
        clock.sleep_until(0)


def test_lockstep_silent_fsw_is_an_error_not_a_hang() -> None:
    tr = QueueTransport()
    leader = LockstepLeader(tr.publish, tr.wait_ack, timeout_s=0.2)
    with pytest.raises(LockstepError, match="did not finish its cycle"):
        leader.tick(0, {})


def test_lockstep_rejects_time_going_back() -> None:
    tr = QueueTransport()
    clock = LockstepClock(tr, timeout_s=1.0)
    tr.publish(0, 100, {}, False)
    assert clock.sleep_until(0)
    tr.publish(1, 50, {}, False)
    with pytest.raises(LockstepError, match="went back"):
        clock.sleep_until(100)


class FakeMonotonic:
    """A monotonic clock that advances only when the clock under test sleeps."""

    def __init__(self, oversleep_ns: int = 0) -> None:
        self.t = 1_000_000_000
        self.oversleep_ns = oversleep_ns

    def __call__(self) -> int:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += round(s * NS_PER_S) + self.oversleep_ns


def test_realtime_paces_to_speed_factor_exactly_with_a_perfect_sleeper() -> None:
    mono = FakeMonotonic()
    clock = RealTimeClock(speed=4.0, _monotonic_ns=mono, _sleep=mono.sleep)
    for k in range(1, 11):
        assert clock.sleep_until(k * NS_PER_S)
        assert clock.now_ns() == k * NS_PER_S
    # 10 simulated seconds at 4x took 2.5 wall seconds
    assert mono.t - 1_000_000_000 == 2_500_000_000
    assert clock.stats.overruns == 0


def test_realtime_records_lateness_and_counts_overruns() -> None:
    mono = FakeMonotonic(oversleep_ns=200_000)  # every sleep wakes 0.2 ms late
    clock = RealTimeClock(speed=1.0, overrun_tolerance_ns=5_000_000, _monotonic_ns=mono,
                          _sleep=mono.sleep)
    for k in range(1, 6):
        clock.sleep_until(k * 10_000_000)
    s = clock.stats.summary()
    assert s["wakeups"] == 5 and s["overruns"] == 0
    assert s["p50_us"] == pytest.approx(200.0)
    # a cycle that ran 30 ms long: the next deadline is already 20 ms past
    mono.t += 30_000_000
    clock.sleep_until(60_000_000)
    assert clock.stats.overruns == 1
    assert clock.stats.summary()["max_us"] == pytest.approx(20_000.0 + 200.0, abs=1.0)


def test_realtime_on_the_host_clock_is_paced() -> None:
    """Real host time: 20 deadlines 5 ms apart at 2x take about 50 ms of wall time."""
    clock = RealTimeClock(speed=2.0)
    t0 = time.monotonic()
    for k in range(1, 21):
        clock.sleep_until(k * 5_000_000)
    wall = time.monotonic() - t0
    assert wall >= 0.049  # never early
    assert clock.now_ns() >= 100_000_000
    assert clock.stats.wakeups == 20


def test_realtime_stop_ends_sleep() -> None:
    stop = threading.Event()
    clock = RealTimeClock(stop=stop)
    threading.Timer(0.05, stop.set).start()
    assert clock.sleep_until(60 * NS_PER_S) is False


def test_realtime_rejects_bad_speed() -> None:
    with pytest.raises(ValueError, match="speed"):
        RealTimeClock(speed=0.0)


def test_parse_utc_zones_and_errors() -> None:
    from datetime import UTC, datetime, timedelta, timezone

    import pytest

    from vleo_hil.clock import parse_utc

    want = datetime(2012, 4, 18, 0, 0, tzinfo=UTC)
    assert parse_utc("2012-04-18T00:00:00Z") == want
    assert parse_utc("2012-04-18T02:00:00+02:00") == want
    assert parse_utc(datetime(2012, 4, 17, 19, 0, tzinfo=timezone(timedelta(hours=-5)))) == want
    assert parse_utc("2012-04-18T00:00:00", naive_is_utc=True) == want
    with pytest.raises(ValueError, match="needs a time zone"):
        parse_utc("2012-04-18T00:00:00")
    with pytest.raises(ValueError, match="not an ISO 8601 date-time: 'yesterday'"):
        parse_utc("yesterday")
