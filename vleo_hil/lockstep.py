"""Lockstep over Zenoh: ticks from the simulator, acks from the flight software.

Keys: ``vleo/clock/tick`` (:class:`~vleo_hil.messages.ClockTick`),
``vleo/clock/ack`` (:class:`~vleo_hil.messages.ClockAck`) and
``vleo/clock/hello`` (the FSW announcing itself until the first tick arrives).
Ticks and acks go through the same shared session as the Zenoh-carried buses,
so for Zenoh links they even arrive in order with the frames; the frame-count
barrier makes the protocol correct for any transport (SocketCAN included).
"""

from __future__ import annotations

import queue
import threading

import zenoh

from vleo_hil.clock import NS_PER_S, LockstepClock, LockstepLeader, StopRequested, WallTimer
from vleo_hil.messages import ClockAck, ClockTick, MessageError, decode, encode

TICK_KEY = "vleo/clock/tick"
ACK_KEY = "vleo/clock/ack"
HELLO_KEY = "vleo/clock/hello"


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
                    self._hello.put(b"fsw")
                raw = self._ticks.get(timeout=wait)
            except queue.Empty:
                continue
            try:
                msg = decode(raw)
            except MessageError:
                continue
            if not isinstance(msg, ClockTick) or msg.seq <= self._last_seq:
                continue  # repeated first tick (see LeaderTransport) or stray data
            self.started = True
            self._last_seq = msg.seq
            return msg.seq, msg.t_ns, dict(msg.tx_counts), msg.final

    def send_ack(self, seq: int, t_ns: int, tx_counts: dict[str, int], cycle_ns: int) -> None:
        self._ack.put(encode(ClockAck(t_ns=t_ns, seq=seq, tx_counts=tuple(sorted(
            tx_counts.items())), cycle_ns=cycle_ns)))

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

    def wait_hello(self, timeout_s: float) -> bool:
        """Block until a flight software has said hello."""
        try:
            self._hellos.get(timeout=timeout_s)
            return True
        except queue.Empty:
            return False

    def publish_tick(self, seq: int, t_ns: int, tx_counts: dict[str, int], final: bool) -> None:
        raw = encode(ClockTick(t_ns=t_ns, seq=seq, tx_counts=tuple(sorted(tx_counts.items())),
                               final=final))
        self._first = raw if seq == 0 else None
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
                msg = decode(raw)
            except MessageError:
                continue
            if isinstance(msg, ClockAck):
                return msg.seq, dict(msg.tx_counts), msg.cycle_ns

    def close(self) -> None:
        self._ack_sub.undeclare()
        self._hello_sub.undeclare()
        self._tick.undeclare()


def make_follower_clock(
    session: zenoh.Session, tx_counts: object, rx_barrier: object, timeout_s: float = 30.0,
    stop: threading.Event | None = None,
) -> tuple[LockstepClock, FollowerTransport]:
    """The FSW's lockstep clock on Zenoh."""
    tr = FollowerTransport(session, stop)
    return LockstepClock(tr, tx_counts, rx_barrier, timeout_s), tr  # type: ignore[arg-type]


def make_leader(
    session: zenoh.Session, rx_barrier: object, timeout_s: float = 30.0,
    stop: threading.Event | None = None,
) -> tuple[LockstepLeader, LeaderTransport]:
    """The simulator's lockstep leader on Zenoh."""
    tr = LeaderTransport(session, stop)
    return LockstepLeader(tr.publish_tick, tr.wait_ack, rx_barrier, timeout_s), tr  # type: ignore[arg-type]


__all__ = ["NS_PER_S", "FollowerTransport", "LeaderTransport", "make_follower_clock",
           "make_leader"]
