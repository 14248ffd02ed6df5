"""Lockstep over Zenoh: ticks from the simulator, acks from the flight software.

Keys: ``vleo/clock/tick`` (:class:`~vleo_hil.messages.ClockTick`),
``vleo/clock/ack`` (:class:`~vleo_hil.messages.ClockAck`), both in the binary layout of
:mod:`vleo_hil.lockstep_wire`, and ``vleo/clock/hello`` (the FSW announcing itself until
the first tick arrives). A malformed tick or ack is counted by reason (``rejects``) and
skipped.
Ticks and acks go through the same shared session as the Zenoh-carried buses,
so for Zenoh links they even arrive in order with the frames; the frame-count
barrier makes the protocol correct for any transport (SocketCAN included).

Process faults (docs/fsw.md "Process faults"):

* :class:`RejoiningLeader` (``make_leader(..., rejoin=True)``): a follower that goes silent
  is not an error; the leader waits for a hello from a new follower (each follower process
  says hello with its own random id) and continues from its current tick, which it repeats
  until the new follower acknowledges it. With ``rx_counts`` the leader's frame barrier
  counts the new follower's frames from the rejoin on.
* :class:`HoldoverFollowerClock` (``make_holdover_follower_clock``): the FSW's clock keeps
  cycling on its own real-time clock while the leader is silent past its timeout (as an
  OBC's oscillator would), says hello again, and resynchronises on the next tick of any
  leader (the same one back, or a new simulator whose time starts at 0): a new *time
  base* (``epoch``), new frame-count baselines.
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable
from typing import Protocol

import zenoh

from vleo_hil.clock import (
    NS_PER_S,
    LockstepClock,
    LockstepError,
    LockstepLeader,
    LockstepTransport,
    RealTimeClock,
    StopRequested,
    WallTimer,
)
from vleo_hil.lockstep_wire import WireError, decode_ack, decode_tick, encode_ack, encode_tick

TICK_KEY = "vleo/clock/tick"
ACK_KEY = "vleo/clock/ack"
HELLO_KEY = "vleo/clock/hello"
#: real time: the simulator's SimTime edges (time message + PPS, once per simulated second)
SIM_TIME_KEY = "vleo/sim/time"
#: real time: the FSW's two-way time requests and the simulator's answers (path delay,
#: docs/fsw.md "Time base")
TIME_SYNC_REQUEST_KEY = "vleo/clock/sync"
TIME_SYNC_REPLY_KEY = "vleo/sim/time/sync"


def _reliable_pub(session: zenoh.Session, key: str) -> zenoh.Publisher:
    return session.declare_publisher(
        key, reliability=zenoh.Reliability.RELIABLE,
        congestion_control=zenoh.CongestionControl.BLOCK,
        priority=zenoh.Priority.DATA)


class FollowerTransport:
    """FSW side: receives ticks, sends acks and hellos."""

    def __init__(self, session: zenoh.Session, stop: threading.Event | None = None) -> None:
        self._stop = stop or threading.Event()
        self._ticks: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self._sub = session.declare_subscriber(TICK_KEY, lambda s: self._ticks.put(
            bytes(s.payload)))
        self._ack = _reliable_pub(session, ACK_KEY)
        self._hello = _reliable_pub(session, HELLO_KEY)
        self._last_seq = -1
        self._last_t_ns = -1
        #: malformed ticks skipped, by reason (vleo_hil.lockstep_wire.WireError.reason)
        self.rejects: dict[str, int] = {}
        self.started = False
        #: this process's id in its hellos (a leader tells a new follower from an old one).
        self.follower_id = os.urandom(8).hex()

    def tick_waiting(self) -> bool:
        """Whether a tick has arrived and waits to be taken (non-blocking)."""
        return not self._ticks.empty()

    def resume_hello(self) -> None:
        """Say hello again while waiting (the leader was lost: a new one may come)."""
        self.started = False

    def wait_tick(self, timeout_s: float) -> tuple[int, int, dict[str, int], bool] | None:
        timer = WallTimer()
        while True:
            if self._stop.is_set():
                raise StopRequested
            left = timeout_s - timer.elapsed_s()
            if left <= 0:
                return None
            try:
                # Before the first tick, say hello every 50 ms so a simulator
                # that starts later (or missed us) finds us.
                wait = min(left, 0.05) if not self.started else min(left, 0.25)
                if not self.started:
                    self._hello.put(b"fsw " + self.follower_id.encode())
                raw = self._ticks.get(timeout=wait)
            except queue.Empty:
                continue
            try:
                msg = decode_tick(raw)
            except WireError as exc:
                self.rejects[exc.reason] = self.rejects.get(exc.reason, 0) + 1
                continue
            if msg.seq == self._last_seq and msg.t_ns == self._last_t_ns:
                continue  # repeated tick (see LeaderTransport)
            # a lower seq is a new leader (a restarted simulator): the clock decides
            self.started = True
            self._last_seq = msg.seq
            self._last_t_ns = msg.t_ns
            return msg

    def send_ack(self, seq: int, t_ns: int, tx_counts: dict[str, int], cycle_ns: int) -> None:
        self._ack.put(encode_ack(seq, t_ns, tx_counts, cycle_ns))

    def close(self) -> None:
        self._sub.undeclare()
        self._ack.undeclare()
        self._hello.undeclare()


class LeaderTransport:
    """Simulator side: publishes ticks, waits for hellos and acks."""

    def __init__(self, session: zenoh.Session, stop: threading.Event | None = None) -> None:
        self._stop = stop or threading.Event()
        self._acks: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self._hellos: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self._ack_sub = session.declare_subscriber(ACK_KEY, lambda s: self._acks.put(
            bytes(s.payload)))
        self._hello_sub = session.declare_subscriber(HELLO_KEY, lambda s: self._hellos.put(
            bytes(s.payload)))
        self._tick = _reliable_pub(session, TICK_KEY)
        self._first: bytes | None = None
        self._last: bytes | None = None
        #: malformed acks skipped, by reason (vleo_hil.lockstep_wire.WireError.reason)
        self.rejects: dict[str, int] = {}
        #: id of the follower whose hello started (or last rejoined) the run.
        self.follower_id: str | None = None

    @staticmethod
    def _hello_id(raw: bytes) -> str:
        return raw[4:].decode("ascii", "replace") if raw.startswith(b"fsw ") else ""

    def wait_hello(self, timeout_s: float) -> bool:
        """Block until a flight software has said hello."""
        try:
            raw = self._hellos.get(timeout=timeout_s)
        except queue.Empty:
            return False
        self.follower_id = self._hello_id(raw)
        return True

    def new_follower(self) -> bool:
        """Whether a follower other than the current one has said hello (non-blocking);
        it becomes the current one. Hellos of the current follower are discarded."""
        while True:
            try:
                raw = self._hellos.get_nowait()
            except queue.Empty:
                return False
            fid = self._hello_id(raw)
            if fid != self.follower_id:
                self.follower_id = fid
                return True

    def repeat_last_tick(self) -> None:
        """Publish the last tick again and keep repeating it until acknowledged (a new
        follower may not have subscribed when it said hello)."""
        self._first = self._last
        if self._last is not None:
            self._tick.put(self._last)

    def publish_tick(self, seq: int, t_ns: int, tx_counts: dict[str, int], final: bool) -> None:
        raw = encode_tick(seq, t_ns, tx_counts, final)
        self._first = raw if seq == 0 else None
        self._last = raw
        self._tick.put(raw)

    def wait_ack(self, timeout_s: float) -> tuple[int, dict[str, int], int] | None:
        timer = WallTimer()
        while True:
            if self._stop.is_set():
                raise StopRequested
            left = timeout_s - timer.elapsed_s()
            if left <= 0:
                return None
            try:
                # The first tick is repeated until acknowledged: it may race the
                # FSW's subscription on a fresh network. Later ticks are not.
                raw = self._acks.get(timeout=min(left, 0.2 if self._first else 0.25))
            except queue.Empty:
                if self._first is not None:
                    self._tick.put(self._first)
                continue
            try:
                msg = decode_ack(raw)
            except WireError as exc:
                self.rejects[exc.reason] = self.rejects.get(exc.reason, 0) + 1
                continue
            return msg.seq, msg.tx_counts, msg.cycle_ns

    def close(self) -> None:
        self._ack_sub.undeclare()
        self._hello_sub.undeclare()
        self._tick.undeclare()


class _LeaderSide(Protocol):
    """What :class:`RejoiningLeader` needs of its transport (LeaderTransport or a test's)."""

    def publish_tick(self, seq: int, t_ns: int, tx_counts: dict[str, int],
                     final: bool) -> None: ...

    def wait_ack(self, timeout_s: float) -> tuple[int, dict[str, int], int] | None: ...

    def new_follower(self) -> bool: ...

    def repeat_last_tick(self) -> None: ...


class _FollowerSide(LockstepTransport, Protocol):
    """What :class:`HoldoverFollowerClock` needs of its transport (FollowerTransport or a
    test's): ticks in, acks out, and hellos again after the leader is lost."""

    def resume_hello(self) -> None: ...


class RejoiningLeader(LockstepLeader):
    """A lockstep leader whose follower may die and be replaced.

    Waiting for the ack of tick k, the leader polls for hellos: a hello from a follower
    other than the current one (a restarted FSW) makes that one the follower at once; a
    follower silent for ``timeout_s`` is logged and the leader waits (until ``stop``:
    :class:`~vleo_hil.clock.StopRequested`) for a new hello. Either way the leader then
    repeats tick k, the new follower's first tick, until it is acknowledged, and goes on
    from there: simulated time does not restart.

    Acks are matched by seq (the new follower acknowledges tick k with seq k). The frame
    barrier takes the new follower's counts (from 0) plus ``rx_counts()`` at the rejoin.
    """

    def __init__(self, transport: _LeaderSide, rx_barrier: Callable[[dict[str, int]], None],
                 timeout_s: float = 30.0, stop: threading.Event | None = None,
                 rx_counts: Callable[[], dict[str, int]] | None = None,
                 log: Callable[[str], None] = print, poll_s: float = 0.25) -> None:
        super().__init__(transport.publish_tick, transport.wait_ack, rx_barrier, timeout_s)
        self._tr = transport
        self._stop = stop or threading.Event()
        self._rx_counts = rx_counts
        self._log = log
        self._poll_s = poll_s
        self._rx_offset: dict[str, int] | None = {}
        self.rejoins = 0
        self.losses = 0

    def _rejoin(self, t_ns: int, repeat: bool) -> None:
        self.rejoins += 1
        self._rx_offset = self._rx_counts() if self._rx_counts is not None else None
        self._log(f"lockstep: a flight software joined at t = {t_ns / NS_PER_S:.3f} s "
                  f"(rejoin {self.rejoins}, tick {self.seq})")
        if repeat:
            self._tr.repeat_last_tick()

    def tick(self, t_ns: int, tx_counts: dict[str, int], final: bool = False) -> None:
        """Announce ``t_ns``; block until a follower finished its cycle for it."""
        self.seq += 1
        self._publish(self.seq, t_ns, tx_counts, final)
        if final:
            return
        silent = WallTimer()
        lost = False
        while True:
            if self._stop.is_set():
                raise StopRequested
            got = self._wait(self._poll_s)
            if self._tr.new_follower():  # its hello came before its first ack
                self._rejoin(t_ns, repeat=got is None or got[0] != self.seq)
                silent.restart()
                lost = False
            if got is None:
                if not lost and silent.elapsed_s() > self.timeout_s:
                    lost = True
                    self.losses += 1
                    self._log(f"lockstep: flight software silent for {self.timeout_s:.0f} s "
                              f"at t = {t_ns / NS_PER_S:.3f} s; waiting for a flight "
                              "software to say hello")
                continue
            seq, counts, cycle_ns = got
            if seq == self.seq:
                break
            if seq > self.seq:
                raise LockstepError(f"ack for future tick {seq} (current {self.seq})")
        if self._rx_offset is not None:
            self._rx_barrier({k: v + self._rx_offset.get(k, 0) for k, v in counts.items()})
        if len(self.fsw_cycle_ns) < 1_000_000:
            self.fsw_cycle_ns.append(cycle_ns)


class HoldoverFollowerClock:
    """The FSW's clock: lockstep while ticks come, its own oscillator while they do not.

    :param transport: :class:`FollowerTransport` (or a test's with ``wait_tick``,
        ``send_ack`` and ``resume_hello``).
    :param tx_counts: cumulative frames this side sent per link.
    :param rx_counts: cumulative frames this side received per link.
    :param pump: receive every frame waiting now (non-blocking), before a resync.
    :param rx_barrier: as for :class:`~vleo_hil.clock.LockstepClock` (called with the
        leader's counts shifted onto this side's).
    :param tick_ns: the FSW's base tick (the holdover clock's step).
    :param timeout_s: wall seconds without a tick before the leader counts as lost.
    :param speed: simulated seconds per wall second of the holdover clock.

    Behaviour:

    * ticks in sequence: exactly :class:`~vleo_hil.clock.LockstepClock` (ack, barrier,
      skip ticks before the deadline);
    * no tick for ``timeout_s``: **leader lost** (``lost``, ``losses``, a log line): time goes
      on from the last tick at ``speed`` on the host clock, ``sleep_until`` paces to it and
      returns True, hellos are sent again;
    * the first tick of any leader after a loss, a tick whose seq went back or jumped,
      or a first tick with seq > 0 (joining mid-run): **resync**: ``pump()``, then the
      frame baselines are taken (this side's received minus the leader's sent; this side's
      sent), so the barrier and the acks count from here. After a loss or with time going
      back, ``epoch`` is incremented: a new time base (the FSW restarts its executive's
      time, its filter and its watchdogs);
    * the final tick ends the run (``sleep_until`` returns False) as before.
    """

    def __init__(self, transport: _FollowerSide, tx_counts: Callable[[], dict[str, int]],
                 rx_counts: Callable[[], dict[str, int]], pump: Callable[[], None],
                 rx_barrier: Callable[[dict[str, int]], None], tick_ns: int,
                 timeout_s: float = 30.0, speed: float = 1.0,
                 stop: threading.Event | None = None,
                 log: Callable[[str], None] = print) -> None:
        if tick_ns <= 0:
            raise ValueError(f"tick_ns: must be positive, got {tick_ns}")
        self._tr = transport
        self._tx_counts = tx_counts
        self._rx_counts = rx_counts
        self._pump = pump
        self._rx_barrier = rx_barrier
        self.tick_ns = tick_ns
        self.timeout_s = timeout_s
        self.speed = speed
        self._stop = stop or threading.Event()
        self._log = log
        self._t_ns = -1
        self.arriving_ns: int | None = None  # tick whose frames the barrier waits for
        self._seq = -1
        self._acked = True
        self._rx_off: dict[str, int] = {}
        self._tx_base: dict[str, int] = {}
        self._hold: RealTimeClock | None = None
        self._cycle = WallTimer()
        self.final = False
        self.ticks = 0
        self.lost = False
        self.losses = 0
        self.resyncs = 0
        #: time base: incremented when simulated time restarts (new leader after a loss).
        self.epoch = 0

    def now_ns(self) -> int:
        if self._t_ns < 0:
            raise LockstepError("no tick received yet: call sleep_until first")
        return self._t_ns

    def _ack(self) -> None:
        if not self._acked:
            tx = self._tx_counts()
            self._tr.send_ack(self._seq, self._t_ns,
                              {k: v - self._tx_base.get(k, 0) for k, v in tx.items()},
                              self._cycle.elapsed_ns())
            self._acked = True

    def ack(self) -> None:
        """Acknowledge the current tick now (once; :meth:`sleep_until` then does not):
        the leader goes on while this side does work that is not part of the cycle."""
        self._ack()

    def _lose(self) -> None:
        self.lost = True
        self.losses += 1
        start = max(self._t_ns, 0)
        self._hold = RealTimeClock(speed=self.speed, start_ns=start, stop=self._stop)
        self._tr.resume_hello()
        self._log(f"lockstep: no clock tick within {self.timeout_s:.0f} s (last tick t = "
                  f"{self._t_ns / NS_PER_S:.3f} s): leader lost; holding on the FSW clock")

    def _resync(self, seq: int, tick_ns: int, counts: dict[str, int], why: str) -> None:
        new_base = self.lost or (self._t_ns >= 0 and tick_ns <= self._t_ns)
        if new_base:
            self.epoch += 1
        self.resyncs += 1
        self._pump()
        rx = self._rx_counts()
        self._rx_off = {k: rx.get(k, 0) - n for k, n in counts.items()}
        self._tx_base = dict(self._tx_counts())
        self._log(f"lockstep: {why}: resynchronised at tick {seq}, t = "
                  f"{tick_ns / NS_PER_S:.3f} s" + (f" (new time base {self.epoch})"
                                                    if new_base else ""))
        self.lost = False
        self._hold = None

    def _take(self, got: tuple[int, int, dict[str, int], bool]) -> None:
        seq, tick_ns, counts, final = got
        if self.lost:
            self._resync(seq, tick_ns, counts, "leader back")
        elif self._seq < 0 and seq > 0:
            self._resync(seq, tick_ns, counts, "joined a running leader")
        elif self._seq >= 0 and (seq != self._seq + 1 or tick_ns < self._t_ns):
            self._resync(seq, tick_ns, counts, "new leader" if seq <= self._seq
                         else f"tick sequence jumped from {self._seq} to {seq}")
        else:
            self.arriving_ns = tick_ns  # the barrier's frames were sent at this tick
            self._rx_barrier({k: n + self._rx_off.get(k, 0) for k, n in counts.items()})
        self._seq, self._t_ns, self.final = seq, tick_ns, final
        self._acked = False
        self.ticks += 1
        self._cycle.restart()

    def sleep_until(self, t_ns: int) -> bool:
        """Ack the current tick; wait for a tick at or after ``t_ns`` (or, with the leader
        lost, until ``t_ns`` on the holdover clock unless a tick comes first)."""
        self._ack()
        while True:
            if self.final:
                return False
            if self.lost and self._hold is not None:
                hold = self._hold
                left_s = (t_ns - hold.now_ns()) / NS_PER_S / self.speed
                got = self._tr.wait_tick(max(left_s, 0.0) + 1e-3)
                if got is None:
                    if self._stop.is_set():
                        raise StopRequested
                    if hold.now_ns() >= t_ns:
                        self._t_ns = t_ns
                        return True
                    continue
                self._take(got)
                return not self.final  # new time base: the caller takes now_ns()
            got = self._tr.wait_tick(self.timeout_s)
            if got is None:
                if self._t_ns < 0:
                    continue  # never had a leader: keep saying hello
                self._lose()
                continue
            epoch, resyncs = self.epoch, self.resyncs
            self._take(got)
            if self.epoch != epoch or self.resyncs != resyncs or self._t_ns >= t_ns:
                return not self.final
            self._ack()  # not our time yet: nothing to do for this tick


def make_follower_clock(
    session: zenoh.Session, tx_counts: Callable[[], dict[str, int]],
    rx_barrier: Callable[[dict[str, int]], None], timeout_s: float = 30.0,
    stop: threading.Event | None = None,
) -> tuple[LockstepClock, FollowerTransport]:
    """The FSW's lockstep clock on Zenoh."""
    tr = FollowerTransport(session, stop)
    return LockstepClock(tr, tx_counts, rx_barrier, timeout_s), tr


def make_holdover_follower_clock(
    session: zenoh.Session, tx_counts: Callable[[], dict[str, int]],
    rx_counts: Callable[[], dict[str, int]], pump: Callable[[], None],
    rx_barrier: Callable[[dict[str, int]], None], tick_ns: int, timeout_s: float = 30.0,
    stop: threading.Event | None = None, log: Callable[[str], None] = print,
) -> tuple[HoldoverFollowerClock, FollowerTransport]:
    """The FSW's lockstep clock on Zenoh that survives the loss of its leader."""
    tr = FollowerTransport(session, stop)
    return HoldoverFollowerClock(tr, tx_counts, rx_counts, pump, rx_barrier, tick_ns,
                                 timeout_s, stop=stop, log=log), tr


def make_leader(
    session: zenoh.Session, rx_barrier: Callable[[dict[str, int]], None],
    timeout_s: float = 30.0, stop: threading.Event | None = None, rejoin: bool = False,
    rx_counts: Callable[[], dict[str, int]] | None = None,
    log: Callable[[str], None] = print,
) -> tuple[LockstepLeader, LeaderTransport]:
    """The simulator's lockstep leader on Zenoh.

    :param rejoin: a follower silent past ``timeout_s`` (or replaced by a new one that says
        hello) is not an error: see :class:`RejoiningLeader`.
    :param rx_counts: the simulator's cumulative frames received per link; required with
        ``rejoin`` (the barrier counts a new follower's frames, which start at 0, on top of
        what was received before it arrived; the barrier is also what pumps the links).
    """
    if rejoin and rx_counts is None:
        raise ValueError("make_leader: rejoin=True needs rx_counts (the simulator's frames "
                         "received per link, e.g. lambda: {n: l.rx_count for n, l in "
                         "links.items()}) for the frame barrier of a rejoined follower")
    tr = LeaderTransport(session, stop)
    if rejoin:
        return RejoiningLeader(tr, rx_barrier, timeout_s, stop, rx_counts, log), tr
    return LockstepLeader(tr.publish_tick, tr.wait_ack, rx_barrier, timeout_s), tr


__all__ = ["NS_PER_S", "SIM_TIME_KEY", "TIME_SYNC_REPLY_KEY", "TIME_SYNC_REQUEST_KEY",
           "FollowerTransport", "HoldoverFollowerClock",
           "LeaderTransport", "RejoiningLeader", "make_follower_clock",
           "make_holdover_follower_clock", "make_leader"]
