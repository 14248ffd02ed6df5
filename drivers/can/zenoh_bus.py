"""A CAN bus carried over Zenoh, registered as the python-can interface ``zenoh``.

Where the kernel has no SocketCAN (this machine, macOS desks, a simulator and
an OBC on different hosts) the testbed's CAN traffic rides on Zenoh: every
``can.Message`` sent on channel ``can0`` is published, reliably and in order,
on the key ``vleo/can/can0`` and received by every other bus instance on that
channel, as on a real wire. Code only ever sees ``can.Bus``::

    bus = can.Bus(interface="zenoh", channel="can0",
                  zenoh_endpoint="tcp/127.0.0.1:7447")

A testbed started by ``vleo-hil up`` refuses anonymous sessions: give the run's
credentials file (``vleo-hil creds RUN_DIR`` prints the arguments)::

    python -m can.logger -i zenoh -c can0 --bus-kwargs \
        zenoh_endpoint=tcp/127.0.0.1:PORT zenoh_credentials=RUN_DIR/zenoh/operator.json

Semantics kept from a real CAN bus: total order of frames from one sender,
no loss (reliable transport, blocking congestion control, unbounded receive
queue), a node does not receive its own frames unless
``receive_own_messages=True``, acceptance filters (python-can's software
filters). Frame timestamps are the sender's (our simulation time), never the
receiver's wall clock.

Wire format of one frame (little endian), 22 + len(data) bytes::

    u64 sender id | u32 arbitration id | f64 timestamp [s] | u8 flags | u8 dlc | data

flags: bit0 extended id, bit1 remote, bit2 error frame, bit3 FD, bit4 BRS,
bit5 ESI. One Zenoh sample carries one frame, or with ``tx_batch=True`` every
frame sent since the last :meth:`ZenohCanBus.flush_tx` (or since the batch
filled), concatenated in order: a lockstep testbed sends a tick's frames as one
sample instead of dozens, which is what makes it fast. Malformed samples are
counted in ``rejected`` and dropped whole.

Freshness: every sample carries, as its Zenoh attachment, the sender's sample
number (u64 little endian, from 0 per bus instance). A receiver drops and counts
(``replayed``, also in ``rejected``) a sample whose number is not above the last
one it took from that sender, and one without a number: a captured sample
published again is never taken as fresh. (Who may publish at all is the router's
ACL: only the simulator and the FSW, docs/security.md "Zenoh".)
"""

from __future__ import annotations

import itertools
import math
import os
import queue
import struct
import threading
from typing import Any

import can
import zenoh

from vleo_hil.zenoh_session import (
    DEFAULT_ENDPOINT,
    ZenohCredentials,
    ZenohSettings,
    load_credentials,
    shared_session,
    with_credentials,
)

_HEADER = struct.Struct("<QIdBB")
_FD_LENGTHS = frozenset({0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64})
_EXT, _RTR, _ERR, _FD, _BRS, _ESI = (1 << i for i in range(6))
_SEQ = struct.Struct("<Q")
#: senders whose last sample number a bus keeps (a restarted process is a new sender)
_MAX_SENDERS = 1024

KEY_PREFIX = "vleo/can"
_sender_ids = itertools.count(1)


class FrameError(ValueError):
    """A received Zenoh CAN frame was malformed."""


def encode_frame(sender_id: int, msg: can.Message) -> bytes:
    """Serialise one ``can.Message`` (see module docstring for the layout)."""
    flags = (
        (_EXT if msg.is_extended_id else 0)
        | (_RTR if msg.is_remote_frame else 0)
        | (_ERR if msg.is_error_frame else 0)
        | (_FD if msg.is_fd else 0)
        | (_BRS if msg.bitrate_switch else 0)
        | (_ESI if msg.error_state_indicator else 0)
    )
    data = bytes(msg.data) if not msg.is_remote_frame else b""
    dlc = msg.dlc if msg.is_remote_frame else len(data)
    return _HEADER.pack(sender_id, msg.arbitration_id, float(msg.timestamp), flags, dlc) + data


def decode_frame(payload: bytes, channel: str) -> tuple[int, can.Message]:
    """Parse exactly one frame; raises :class:`FrameError` naming the problem."""
    sender, msg, end = _decode_at(payload, 0, channel)
    if end != len(payload):
        raise FrameError(f"{len(payload) - end} bytes after the frame")
    return sender, msg


#: one received frame before it is a ``can.Message``: arbitration id, flags, timestamp,
#: dlc, data (what the link layer reads in a batch, :meth:`ZenohCanBus.recv_raw`)
RawFrame = tuple[int, int, float, int, bytes]


def decode_frames(payload: bytes, channel: str) -> list[tuple[int, can.Message]]:
    """Parse a sample of one or more concatenated frames (all or nothing)."""
    return [(sender, message_of(f, channel)) for sender, f in decode_raw_frames(payload)]


def decode_raw_frames(payload: bytes) -> list[tuple[int, RawFrame]]:
    """:func:`decode_frames` as ``(sender, raw frame)`` pairs (no per-frame objects)."""
    out: list[tuple[int, RawFrame]] = []
    pos = 0
    while pos < len(payload) or not out:
        sender, frame, pos = _decode_raw_at(payload, pos)
        out.append((sender, frame))
    return out


def _decode_at(payload: bytes, pos: int, channel: str) -> tuple[int, can.Message, int]:
    sender, frame, end = _decode_raw_at(payload, pos)
    return sender, message_of(frame, channel), end


def _decode_raw_at(payload: bytes, pos: int) -> tuple[int, RawFrame, int]:
    if len(payload) - pos < _HEADER.size:
        raise FrameError(f"frame too short: {len(payload) - pos} bytes")
    sender, arb, ts, flags, dlc = _HEADER.unpack_from(payload, pos)
    start = pos + _HEADER.size
    n = 0 if flags & _RTR else dlc
    data = payload[start : start + n]
    if len(data) != n:
        raise FrameError(f"dlc {dlc} but only {len(data)} data bytes")
    ext, rtr, fd = bool(flags & _EXT), bool(flags & _RTR), bool(flags & _FD)
    if flags >> 6:
        raise FrameError(f"unknown flags 0x{flags:02x}")
    if arb >= (1 << 29 if ext else 1 << 11):
        raise FrameError(f"arbitration id 0x{arb:x} out of range")
    if not math.isfinite(ts):
        raise FrameError("non-finite timestamp")
    if rtr:
        if data or dlc > 8 or fd:
            raise FrameError("malformed remote frame")
    else:
        if (fd and dlc not in _FD_LENGTHS) or (not fd and dlc > 8):
            raise FrameError(f"invalid data length {dlc}")
    return sender, (arb, flags, ts, dlc, data), start + n


def message_of(frame: RawFrame, channel: str) -> can.Message:
    """The ``can.Message`` of a raw frame (for python-can users: :meth:`recv`)."""
    arb, flags, ts, dlc, data = frame
    return can.Message(
        timestamp=ts,
        arbitration_id=arb,
        is_extended_id=bool(flags & _EXT),
        is_remote_frame=bool(flags & _RTR),
        is_error_frame=bool(flags & _ERR),
        is_fd=bool(flags & _FD),
        bitrate_switch=bool(flags & _BRS),
        error_state_indicator=bool(flags & _ESI),
        dlc=dlc,
        data=data,
        channel=channel,
        check=False,
    )


class ZenohCanBus(can.BusABC):
    """python-can bus whose wire is a Zenoh key (see module docstring).

    :param channel: bus name, e.g. ``"can0"``; frames go on ``vleo/can/<channel>``.
    :param zenoh_endpoint: Zenoh endpoint to connect to (or listen on, with
        ``zenoh_mode="router"``), on loopback unless configured otherwise.
    :param receive_own_messages: deliver this instance's own frames back to it.
    :param tx_batch: keep sent frames until :meth:`flush_tx` (or ``batch_max``
        frames) and publish them as one sample; order is kept.
    :param zenoh_credentials: a credentials file (``RUN_DIR/zenoh/<identity>.json``,
        mode 0600) or :class:`~vleo_hil.zenoh_session.ZenohCredentials`; without it
        the process's credentials apply (``--zenoh-credentials``,
        ``$VLEO_ZENOH_CREDENTIALS``), and an authenticating router refuses the bus.
    """

    def __init__(
        self,
        channel: Any = "can0",
        can_filters: Any = None,
        *,
        zenoh_endpoint: str = DEFAULT_ENDPOINT,
        zenoh_mode: str = "client",
        receive_own_messages: bool = False,
        fd: bool = True,
        tx_batch: bool = False,
        batch_max: int = 256,
        zenoh_credentials: str | ZenohCredentials | None = None,
        **kwargs: Any,
    ) -> None:
        self.channel_info = f"zenoh CAN {channel} via {zenoh_endpoint}"
        self.channel = str(channel)
        listen = zenoh_mode == "router"
        try:
            creds = (load_credentials(zenoh_credentials)
                     if isinstance(zenoh_credentials, (str, os.PathLike)) else zenoh_credentials)
            self._settings = with_credentials(
                ZenohSettings().with_endpoint(zenoh_endpoint, listen=listen), creds)
            self._session = shared_session(self._settings)
        except (ValueError, zenoh.ZError) as exc:  # bad file, or the router refused us
            raise can.CanInitializationError(
                f"zenoh CAN {channel} via {zenoh_endpoint}: {exc}") from None
        # Unique per process and instance; the pid keeps processes apart.
        self._sender_id = (os.getpid() << 24) | next(_sender_ids)
        self._receive_own = receive_own_messages
        self._fd = fd
        self._queue: queue.SimpleQueue[RawFrame] = queue.SimpleQueue()
        self._batch = tx_batch
        self._batch_max = batch_max
        self._pending: list[bytes] = []
        self._lock = threading.Lock()
        self.rejected = 0
        #: samples dropped as replays (number not above the sender's last, or none)
        self.replayed = 0
        self._tx_seq = 0
        self._tx_lock = threading.Lock()
        self._rx_seq: dict[int, int] = {}
        key = f"{KEY_PREFIX}/{self.channel}"
        self._pub = self._session.declare_publisher(
            key,
            reliability=zenoh.Reliability.RELIABLE,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.DATA,
        )
        self._sub = self._session.declare_subscriber(key, self._on_sample)
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    # Zenoh delivers on its own thread; we only enqueue there.
    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            frames = decode_raw_frames(bytes(sample.payload))
        except FrameError:
            with self._lock:
                self.rejected += 1
            return
        att = sample.attachment
        raw = bytes(att) if att is not None else b""
        sender0 = frames[0][0]
        with self._lock:
            if len(raw) != _SEQ.size or any(s != sender0 for s, _ in frames):
                self.replayed += 1
                self.rejected += 1
                return
            (seq,) = _SEQ.unpack(raw)
            if seq <= self._rx_seq.get(sender0, -1):
                self.replayed += 1
                self.rejected += 1
                return
            if sender0 not in self._rx_seq and len(self._rx_seq) >= _MAX_SENDERS:
                self._rx_seq.pop(next(iter(self._rx_seq)))  # the oldest sender
            self._rx_seq[sender0] = seq
        for sender, frame in frames:
            if sender == self._sender_id and not self._receive_own:
                continue
            self._queue.put(frame)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            if timeout is None:
                frame = self._queue.get()
            elif timeout <= 0:
                frame = self._queue.get_nowait()
            else:
                frame = self._queue.get(timeout=timeout)
        except queue.Empty:
            return None, False
        return message_of(frame, self.channel), False

    def recv_raw(self, timeout: float = 0.0) -> list[RawFrame]:
        """Every frame waiting, as raw frames, waiting up to ``timeout`` for the first one
        (the link layer's batch read: no ``can.Message`` per frame). Only without
        acceptance filters (use :meth:`recv` with filters)."""
        if self.filters:
            raise can.CanOperationError("recv_raw: this bus has acceptance filters")
        q = self._queue
        try:
            first = q.get(timeout=timeout) if timeout > 0 else q.get_nowait()
        except queue.Empty:
            return []
        out = [first]
        try:
            while True:
                out.append(q.get_nowait())
        except queue.Empty:
            return out

    def send_raw(self, arbitration_id: int, data: bytes, timestamp: float = 0.0) -> None:
        """Send one extended CAN 2.0 data frame given by id and data (what :meth:`send`
        does for the same ``can.Message``, without building it)."""
        n = len(data)
        if n > 8 or not 0 <= arbitration_id < 1 << 29:
            raise can.CanOperationError(f"send_raw: id 0x{arbitration_id:x} with {n} bytes "
                                        "is not an extended CAN 2.0 data frame")
        self._enqueue(_HEADER.pack(self._sender_id, arbitration_id, timestamp, _EXT, n) + data)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_fd and not self._fd:
            raise can.CanOperationError("this bus was opened with fd=False")
        self._enqueue(encode_frame(self._sender_id, msg))

    def _enqueue(self, raw: bytes) -> None:
        """One encoded frame out: at once, or kept for the tick's batch (``tx_batch``)."""
        if not self._batch:
            self._put(raw)
            return
        self._pending.append(raw)
        if len(self._pending) >= self._batch_max:
            self.flush_tx()

    def flush_tx(self) -> None:
        """Publish the frames kept by ``tx_batch`` as one sample (no-op when empty)."""
        if self._pending:
            self._put(b"".join(self._pending))
            self._pending.clear()

    def _put(self, payload: bytes) -> None:
        # numbered and published under one lock: the numbers go out in order
        with self._tx_lock:
            seq = self._tx_seq
            self._tx_seq += 1
            self._pub.put(payload, attachment=_SEQ.pack(seq))

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        self.flush_tx()
        try:
            self._sub.undeclare()
            self._pub.undeclare()
        except zenoh.ZError:  # session already closed at exit
            pass
        super().shutdown()

    @property
    def protocol(self) -> can.CanProtocol:
        return can.CanProtocol.CAN_FD if self._fd else can.CanProtocol.CAN_20

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        return [{"interface": "zenoh", "channel": "can0"}]
