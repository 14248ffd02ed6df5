"""vleo_hil.lockstep: a leader that lets a new follower rejoin, a follower that survives
the loss of its leader. In-process queue transports; the Zenoh transports are
exercised by tests/integration/test_process_faults.py."""

from __future__ import annotations

import queue
import threading

import pytest

from vleo_hil.clock import NS_PER_S, LockstepError, StopRequested, WallTimer
from vleo_hil.lockstep import HoldoverFollowerClock, LeaderTransport, RejoiningLeader

Tick = tuple[int, int, dict[str, int], bool]
Ack = tuple[int, dict[str, int], int]


class Wire:
    """Leader side of an in-process lockstep: ticks out, acks and hellos in."""

    def __init__(self) -> None:
        self.ticks: queue.SimpleQueue[Tick] = queue.SimpleQueue()
        self.acks: queue.SimpleQueue[Ack] = queue.SimpleQueue()
        self.hellos: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.follower_id: str | None = None
        self.last: Tick | None = None
        self.repeats = 0

    def publish_tick(self, seq: int, t_ns: int, tx: dict[str, int], final: bool) -> None:
        self.last = (seq, t_ns, tx, final)
        self.ticks.put(self.last)

    def wait_ack(self, timeout_s: float) -> Ack | None:
        try:
            return self.acks.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def new_follower(self) -> bool:
        while True:
            try:
                fid = self.hellos.get_nowait()
            except queue.Empty:
                return False
            if fid != self.follower_id:
                self.follower_id = fid
                return True

    def repeat_last_tick(self) -> None:
        self.repeats += 1
        assert self.last is not None
        self.ticks.put(self.last)


class FollowerEnd:
    """Follower side on the same wire (what FollowerTransport does over Zenoh)."""

    def __init__(self, wire: Wire, fid: str) -> None:
        self.wire, self.fid = wire, fid
        self.hello_on = True
        self.last_seq = -1

    def resume_hello(self) -> None:
        self.hello_on = True

    def wait_tick(self, timeout_s: float) -> Tick | None:
        timer = WallTimer()
        while True:
            if self.hello_on:
                self.wire.hellos.put(self.fid)
            left = timeout_s - timer.elapsed_s()
            if left <= 0:
                return None
            try:
                t = self.wire.ticks.get(timeout=min(left, 0.02))
            except queue.Empty:
                continue
            if t[0] == self.last_seq:
                continue  # repeated tick
            self.hello_on = False
            self.last_seq = t[0]
            return t

    def send_ack(self, seq: int, t_ns: int, tx: dict[str, int], cycle_ns: int) -> None:
        self.wire.acks.put((seq, dict(tx), cycle_ns))


def test_rejoining_leader_waits_for_a_new_follower_and_repeats_its_tick() -> None:
    wire = Wire()
    seen: list[dict[str, int]] = []
    log: list[str] = []
    stop = threading.Event()
    leader = RejoiningLeader(wire, seen.append, timeout_s=0.3, stop=stop,
                             rx_counts=lambda: {"can0": 100}, log=log.append, poll_s=0.02)
    wire.follower_id = "old"
    # the first follower answers ticks 0 and 1, then dies
    for seq in (0, 1):
        wire.acks.put((seq, {"can0": 10 * (seq + 1)}, 5))
        leader.tick(seq * NS_PER_S, {"can0": 7})
    new = FollowerEnd(wire, "new")

    def late_follower() -> None:
        # says hello only after the leader timed out, then acks the repeated tick
        while not any("silent" in m for m in log):
            threading.Event().wait(0.01)
        while True:
            t = new.wait_tick(5.0)
            assert t is not None
            if t[0] == 2:
                break
        new.send_ack(2, t[1], {"can0": 3}, 1)

    th = threading.Thread(target=late_follower)
    th.start()
    for _ in range(3):  # ticks 0 and 1 are in the queue before tick 2: drain them first
        if wire.ticks.qsize() == 0:
            break
        wire.ticks.get()
    leader.tick(2 * NS_PER_S, {"can0": 9})
    th.join(5.0)
    assert leader.losses == 1 and leader.rejoins == 1 and wire.repeats <= 1
    assert any("silent for 0 s" in m for m in log) and any("joined" in m for m in log)
    # barrier: the old follower's counts as they are; the new one's from the rejoin on
    assert seen == [{"can0": 10}, {"can0": 20}, {"can0": 103}]
    assert leader.seq == 2  # simulated time did not restart


def test_a_new_hello_replaces_the_follower_at_once_and_stale_hellos_do_not() -> None:
    wire = Wire()
    log: list[str] = []
    leader = RejoiningLeader(wire, lambda c: None, timeout_s=30.0, log=log.append,
                             poll_s=0.02)
    wire.follower_id = "a"
    wire.hellos.put("a")  # a late hello of the current follower: ignored
    wire.acks.put((0, {}, 1))
    leader.tick(0, {})
    assert leader.rejoins == 0
    wire.hellos.put("b")  # a restarted FSW: no need to wait 30 s
    timer = WallTimer()
    threading.Timer(0.1, lambda: wire.acks.put((1, {}, 1))).start()
    leader.tick(NS_PER_S, {})
    assert leader.rejoins == 1 and timer.elapsed_s() < 5.0 and leader.losses == 0


def test_rejoining_leader_stops_on_request_and_rejects_future_acks() -> None:
    wire = Wire()
    stop = threading.Event()
    leader = RejoiningLeader(wire, lambda c: None, timeout_s=0.05, stop=stop, poll_s=0.01)
    threading.Timer(0.2, stop.set).start()
    with pytest.raises(StopRequested):
        leader.tick(0, {})
    leader2 = RejoiningLeader(Wire(), lambda c: None, timeout_s=1.0, poll_s=0.01)
    leader2._tr.acks.put((5, {}, 1))  # type: ignore[attr-defined]
    with pytest.raises(LockstepError, match="future tick"):
        leader2.tick(0, {})


class Counts:
    """Frame counters of the follower side (what DeviceIO holds)."""

    def __init__(self) -> None:
        self.tx = {"can0": 0}
        self.rx = {"can0": 0}
        self.arrived = 0  # frames on the wire, not yet pumped
        self.barriers: list[dict[str, int]] = []

    def pump(self) -> None:
        self.rx["can0"] += self.arrived
        self.arrived = 0

    def barrier(self, counts: dict[str, int]) -> None:
        self.pump()
        self.barriers.append(dict(counts))
        assert self.rx["can0"] >= counts["can0"], (self.rx, counts)


def _follower(wire: Wire, c: Counts, timeout_s: float = 0.2, speed: float = 50.0
              ) -> tuple[HoldoverFollowerClock, FollowerEnd, list[str]]:
    end = FollowerEnd(wire, "fsw")
    log: list[str] = []
    clock = HoldoverFollowerClock(end, lambda: dict(c.tx), lambda: dict(c.rx), c.pump,
                                  c.barrier, tick_ns=NS_PER_S // 10, timeout_s=timeout_s,
                                  speed=speed, log=log.append)
    return clock, end, log


def test_follower_holds_on_its_own_clock_and_resyncs_on_a_new_leader() -> None:
    wire, c = Wire(), Counts()
    clock, end, log = _follower(wire, c)
    step = NS_PER_S // 10
    # leader 1: ticks 0..2 with 4 frames each
    for k in range(3):
        c.arrived += 4
        wire.publish_tick(k, k * step, {"can0": 4 * (k + 1)}, False)
        assert clock.sleep_until(k * step) and clock.now_ns() == k * step
        c.tx["can0"] += 6  # the FSW's commands of the cycle
    assert clock.epoch == 0 and not clock.lost
    # leader 1 dies: after the timeout the clock runs on (50x real time here)
    t = 3 * step
    timer = WallTimer()
    assert clock.sleep_until(t) and clock.lost and clock.losses == 1
    assert clock.now_ns() == t and any("leader lost" in m for m in log)
    for k in range(4, 14):
        assert clock.sleep_until(k * step) and clock.now_ns() == k * step
    # paced: 10 ticks of 0.1 s at 50x take >= 20 ms of wall time after the timeout
    assert timer.elapsed_s() >= 0.2 + 10 * 0.1 / 50 * 0.9
    assert end.hello_on  # saying hello again for a new leader
    # the acks of the lost leader's last tick went out with the full counts
    acks = []
    while not wire.acks.empty():
        acks.append(wire.acks.get())
    assert [a[0] for a in acks] == [0, 1, 2] and acks[-1][1] == {"can0": 18}
    # a new leader starts at seq 0, t = 0, with its own counts from 0
    c.arrived += 5
    wire.publish_tick(0, 0, {"can0": 5}, False)
    assert clock.sleep_until(14 * step)
    assert clock.now_ns() == 0 and clock.epoch == 1 and not clock.lost
    assert any("new time base 1" in m for m in log)
    c.tx["can0"] += 6
    c.arrived += 4
    wire.publish_tick(1, step, {"can0": 9}, False)
    assert clock.sleep_until(step) and clock.now_ns() == step
    # barrier shifted onto this side's counters: 12 old + 5 + 4 = 21
    assert c.barriers[-1] == {"can0": 21}
    # acks count from the resync: 6 frames sent since
    assert wire.acks.get(timeout=1) == (0, {"can0": 6}, pytest.approx(0, abs=10**9))
    wire.publish_tick(2, 2 * step, {"can0": 9}, True)
    assert not clock.sleep_until(2 * step) and clock.final


def test_follower_detects_a_restarted_leader_within_its_timeout() -> None:
    wire, c = Wire(), Counts()
    clock, _, log = _follower(wire, c, timeout_s=5.0)
    step = NS_PER_S // 10
    for k in range(3):
        wire.publish_tick(k, (10 + k) * step, {"can0": 0}, False)
        assert clock.sleep_until(0)
    wire.publish_tick(0, 0, {"can0": 0}, False)  # seq and time back: a new simulator
    assert clock.sleep_until(13 * step)
    assert clock.now_ns() == 0 and clock.epoch == 1 and clock.losses == 0
    assert any("new leader" in m for m in log)


def test_follower_joining_mid_run_keeps_the_time_base() -> None:
    wire, c = Wire(), Counts()
    clock, _, log = _follower(wire, c)
    c.arrived = 3  # the frames of the tick it joins at (earlier ones it never saw)
    wire.publish_tick(4000, 400 * NS_PER_S, {"can0": 52_000}, False)
    assert clock.sleep_until(0)
    assert clock.now_ns() == 400 * NS_PER_S and clock.epoch == 0 and clock.resyncs == 1
    assert any("joined a running leader" in m for m in log)
    c.arrived += 2
    wire.publish_tick(4001, 400 * NS_PER_S + NS_PER_S // 10, {"can0": 52_002}, False)
    assert clock.sleep_until(400 * NS_PER_S + 1)
    assert c.barriers == [{"can0": 5}]


def test_follower_skips_ticks_before_its_deadline_and_never_had_a_leader_waits() -> None:
    wire, c = Wire(), Counts()
    clock, _, _ = _follower(wire, c, timeout_s=0.05)
    stop_after = threading.Timer(0.3, lambda: wire.publish_tick(0, 0, {"can0": 0}, False))
    stop_after.start()
    assert clock.sleep_until(0) and not clock.lost  # no leader yet is not a loss
    for k in range(1, 4):
        wire.publish_tick(k, k * NS_PER_S // 10, {"can0": 0}, False)
    assert clock.sleep_until(3 * NS_PER_S // 10) and clock.now_ns() == 3 * NS_PER_S // 10
    assert [wire.acks.get()[0] for _ in range(3)] == [0, 1, 2]


def test_leader_transport_tells_followers_apart_by_hello_id() -> None:
    assert LeaderTransport._hello_id(b"fsw 0123abcd") == "0123abcd"
    assert LeaderTransport._hello_id(b"fsw") == ""


def test_make_leader_with_rejoin_needs_the_simulators_rx_counts() -> None:
    from vleo_hil.lockstep import make_leader

    with pytest.raises(ValueError, match="rejoin=True needs rx_counts"):
        make_leader(None, lambda c: None, rejoin=True)  # type: ignore[arg-type]
