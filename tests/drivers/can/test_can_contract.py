"""One CAN bus contract, run on every backend: Zenoh-carried, python-can virtual, SocketCAN.

The SocketCAN variant needs a real ``vcan0``; it is marked ``socketcan`` and
skipped where the kernel has none (``.ci/run`` runs it in a QEMU guest).
"""

from __future__ import annotations

import itertools
import os
import socket
import time
from collections.abc import Iterator

import can
import pytest

from drivers.can.zenoh_bus import ZenohCanBus, decode_frame, encode_frame
from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint, open_session

_channels = itertools.count()
PROBE_ID = 0x7FF


def connect(a: can.BusABC, b: can.BusABC, timeout_s: float = 10.0) -> None:
    """Handshake instead of a sleep: a probes until b hears it, then both are drained."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        a.send(can.Message(arbitration_id=PROBE_ID, data=b"", is_extended_id=False))
        msg = b.recv(0.02)
        if msg is not None and msg.arbitration_id == PROBE_ID:
            break
    else:
        raise AssertionError("buses never connected")
    for bus in (a, b):
        while bus.recv(0.05) is not None:
            pass


class BusContract:
    """Subclasses provide ``pair()``: two nodes on one bus, already connected."""

    fd_capable = True
    rate_frames: int = 10_000

    @pytest.fixture
    def buses(self) -> Iterator[tuple[can.BusABC, can.BusABC]]:
        raise NotImplementedError

    def test_frame_arrives_intact(self, buses: tuple[can.BusABC, can.BusABC]) -> None:
        a, b = buses
        a.send(can.Message(arbitration_id=0x1ABCDEF0 & 0x1FFFFFFF, data=b"\x01\x02\x03",
                           is_extended_id=True, timestamp=12.5))
        m = b.recv(2.0)
        assert m is not None
        assert m.arbitration_id == 0x1ABCDEF0 & 0x1FFFFFFF and m.is_extended_id
        assert bytes(m.data) == b"\x01\x02\x03" and m.dlc == 3

    def test_standard_and_remote_frames(self, buses: tuple[can.BusABC, can.BusABC]) -> None:
        a, b = buses
        a.send(can.Message(arbitration_id=0x123, data=b"", is_extended_id=False))
        a.send(can.Message(arbitration_id=0x124, is_remote_frame=True, dlc=4,
                           is_extended_id=False))
        m1, m2 = b.recv(2.0), b.recv(2.0)
        assert m1 is not None and m1.arbitration_id == 0x123 and not m1.is_extended_id
        assert m2 is not None and m2.is_remote_frame and m2.dlc == 4

    def test_no_own_frames_and_timeout(self, buses: tuple[can.BusABC, can.BusABC]) -> None:
        a, b = buses
        a.send(can.Message(arbitration_id=0x10, data=b"x", is_extended_id=False))
        assert b.recv(2.0) is not None
        assert a.recv(0.1) is None  # a node does not hear itself

    def test_order_and_no_loss_at_10k_frames_per_second(
        self, buses: tuple[can.BusABC, can.BusABC]
    ) -> None:
        """One second of traffic at 10,000 frames/s, paced: all arrive, in order."""
        a, b = buses
        n = self.rate_frames
        got: list[int] = []
        t0 = time.monotonic()
        for i in range(n):
            a.send(can.Message(arbitration_id=0x18FF0000 | (i & 0xFFFF),
                               data=i.to_bytes(4, "little"), is_extended_id=True))
            # pace to 10 kHz (the bus's frame rate, not a synchronisation sleep)
            lead = (i + 1) / 10_000 - (time.monotonic() - t0)
            if lead > 0.002:
                time.sleep(lead)
            while (m := b.recv(0.0)) is not None:
                got.append(int.from_bytes(m.data, "little"))
        deadline = time.monotonic() + 10.0
        while len(got) < n and time.monotonic() < deadline:
            m = b.recv(0.5)
            if m is not None:
                got.append(int.from_bytes(m.data, "little"))
        assert got == list(range(n))

    def test_filters(self, buses: tuple[can.BusABC, can.BusABC]) -> None:
        a, b = buses
        b.set_filters([{"can_id": 0x100, "can_mask": 0x700, "extended": False}])
        for cid in (0x0FF, 0x100, 0x1FE, 0x200, 0x17F):
            a.send(can.Message(arbitration_id=cid, data=b"f", is_extended_id=False))
        a.send(can.Message(arbitration_id=0xFFF, data=b"end", is_extended_id=True))
        seen = []
        while (m := b.recv(0.5)) is not None:
            seen.append(m.arbitration_id)
        assert seen == [0x100, 0x1FE, 0x17F]

    def test_can_fd(self, buses: tuple[can.BusABC, can.BusABC]) -> None:
        if not self.fd_capable:
            pytest.skip("backend opened without CAN FD")
        a, b = buses
        payload = bytes(range(64))
        a.send(can.Message(arbitration_id=0x42, data=payload, is_fd=True, bitrate_switch=True,
                           is_extended_id=False))
        m = b.recv(2.0)
        assert m is not None and m.is_fd and m.bitrate_switch and bytes(m.data) == payload


class TestZenohBus(BusContract):
    @pytest.fixture
    def buses(self) -> Iterator[tuple[can.BusABC, can.BusABC]]:
        ep = loopback_endpoint(free_tcp_port())
        router = open_session(ZenohSettings("router", (), (ep,)))
        ch = f"contract{next(_channels)}"
        a = can.Bus(interface="zenoh", channel=ch, zenoh_endpoint=ep)
        b = can.Bus(interface="zenoh", channel=ch, zenoh_endpoint=ep)
        assert isinstance(a, ZenohCanBus)
        connect(a, b)
        yield a, b
        a.shutdown()
        b.shutdown()
        router.close()


    def test_raw_frames_are_the_same_frames(self, buses: tuple[can.BusABC, can.BusABC]) -> None:
        """send_raw / recv_raw (the link layer's batch path) carry exactly what send / recv
        carry: the same bytes on the wire, the same fields on arrival, in order."""
        a, b = buses
        assert isinstance(a, ZenohCanBus) and isinstance(b, ZenohCanBus)
        frames = [(0x1ABCDEF0 & 0x1FFFFFFF, b"\x01\x02"), (0x12345, b""), (0x7, bytes(range(8)))]
        for cid, data in frames:
            want = encode_frame(7, can.Message(arbitration_id=cid, data=data,
                                               is_extended_id=True, dlc=len(data)))
            a._pending.clear()
            a._batch = True
            a.send_raw(cid, data)
            assert a._pending[-1][8:] == want[8:]  # all but the sender id
            a._pending.clear()
            a._batch = False
        for cid, data in frames:
            a.send_raw(cid, data, timestamp=1.5)
        a.send(can.Message(arbitration_id=0x42, data=b"m", is_extended_id=False))
        got: list = []
        for _ in range(100):
            got += b.recv_raw(0.05)
            if len(got) == 4:
                break
        assert [(f[0], f[4]) for f in got[:3]] == frames
        assert all(f[1] == 1 and f[2] == 1.5 for f in got[:3])  # extended, sender's time
        assert got[3][:2] == (0x42, 0) and got[3][4] == b"m"
        assert b.recv_raw(0.0) == []
        with pytest.raises(can.CanOperationError, match=r"not an extended CAN 2\.0"):
            a.send_raw(0x42, bytes(9))
        b.set_filters([{"can_id": 0x100, "can_mask": 0x700, "extended": False}])
        with pytest.raises(can.CanOperationError, match="filters"):
            b.recv_raw(0.0)


class TestVirtualBus(BusContract):
    @pytest.fixture
    def buses(self) -> Iterator[tuple[can.BusABC, can.BusABC]]:
        ch = f"virtual{os.getpid()}_{next(_channels)}"
        a = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        b = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        connect(a, b)
        yield a, b
        a.shutdown()
        b.shutdown()


def _have_vcan0() -> bool:
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError:
        return False
    try:
        s.bind(("vcan0",))
    except OSError:
        return False
    finally:
        s.close()
    return True


@pytest.mark.socketcan
@pytest.mark.skipif(not _have_vcan0(), reason="no SocketCAN vcan0 on this kernel "
                    "(.ci/run runs these tests in a QEMU guest that has one)")
class TestSocketCan(BusContract):
    # The QEMU guest is ~30x slower: keep the rate, shorten the burst.
    rate_frames = 2_000

    @pytest.fixture
    def buses(self) -> Iterator[tuple[can.BusABC, can.BusABC]]:
        a = can.Bus(interface="socketcan", channel="vcan0", fd=True, receive_own_messages=False)
        b = can.Bus(interface="socketcan", channel="vcan0", fd=True, receive_own_messages=False)
        b.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 * 1024 * 1024)
        connect(a, b)
        yield a, b
        a.shutdown()
        b.shutdown()


@pytest.mark.parametrize("raw", [
    b"", b"\x00" * 10,
    encode_frame(1, can.Message(arbitration_id=0x123, data=b"abc", is_extended_id=False))[:-1],
    encode_frame(1, can.Message(arbitration_id=0x800, data=b"", is_extended_id=False,
                                check=False)),
    encode_frame(1, can.Message(arbitration_id=1, data=bytes(9), is_extended_id=False,
                                check=False)),
])
def test_malformed_zenoh_frames_are_refused(raw: bytes) -> None:
    from drivers.can.zenoh_bus import FrameError

    with pytest.raises(FrameError):
        decode_frame(raw, "can0")


def test_malformed_frames_on_the_wire_are_counted_and_dropped() -> None:
    ep = loopback_endpoint(free_tcp_port())
    router = open_session(ZenohSettings("router", (), (ep,)))
    ch = f"bad{next(_channels)}"
    a = can.Bus(interface="zenoh", channel=ch, zenoh_endpoint=ep)
    b = can.Bus(interface="zenoh", channel=ch, zenoh_endpoint=ep)
    try:
        connect(a, b)
        router.put(f"vleo/can/{ch}", b"\x01\x02garbage")
        a.send(can.Message(arbitration_id=0x55, data=b"ok", is_extended_id=False))
        m = b.recv(2.0)
        assert m is not None and bytes(m.data) == b"ok"
        # the garbage came from another session: it may arrive after the good frame
        deadline = time.monotonic() + 5.0
        while b.rejected == 0 and time.monotonic() < deadline:  # type: ignore[attr-defined]
            b.recv(0.01)
        assert b.rejected == 1  # type: ignore[attr-defined]
        assert b.recv(0.1) is None  # and nothing of it was delivered
    finally:
        a.shutdown()
        b.shutdown()
        router.close()


def test_batched_frames_travel_as_one_sample_in_order() -> None:
    """tx_batch keeps frames until flush_tx, then delivers all of them, in order."""
    ep = loopback_endpoint(free_tcp_port())
    router = open_session(ZenohSettings("router", (), (ep,)))
    ch = f"batch{next(_channels)}"
    a = can.Bus(interface="zenoh", channel=ch, zenoh_endpoint=ep, tx_batch=True,
                batch_max=10_000)
    b = can.Bus(interface="zenoh", channel=ch, zenoh_endpoint=ep)
    sizes: list[int] = []  # payload size of every sample the router sees on the key
    counter = router.declare_subscriber(f"vleo/can/{ch}", lambda s: sizes.append(
        len(bytes(s.payload))))
    try:
        # handshake through the batched sender
        for _ in range(500):
            a.send(can.Message(arbitration_id=PROBE_ID, data=b"", is_extended_id=False))
            a.flush_tx()  # type: ignore[attr-defined]
            if b.recv(0.02) is not None:
                break
        while b.recv(0.05) is not None:
            pass
        frames = [can.Message(arbitration_id=i, data=i.to_bytes(2, "little"),
                              is_extended_id=True) for i in range(1000)]
        frames.insert(500, can.Message(arbitration_id=0x10, is_remote_frame=True, dlc=3,
                                       is_extended_id=False))
        for f in frames:
            a.send(f)
        assert b.recv(0.2) is None  # nothing leaves before the flush
        a.flush_tx()  # type: ignore[attr-defined]
        got = []
        while len(got) < len(frames) and (m := b.recv(2.0)) is not None:
            got.append(m)
        assert [m.arbitration_id for m in got] == [f.arbitration_id for f in frames]
        assert got[500].is_remote_frame and got[500].dlc == 3
        assert bytes(got[999 + 1].data) == (999).to_bytes(2, "little")
        # one Zenoh sample carried the whole batch (probes are single 22-byte frames)
        deadline = time.monotonic() + 5.0
        while not any(n > 1000 for n in sizes) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert [n for n in sizes if n > 22] == [sum(22 + len(f.data) for f in frames)]
    finally:
        counter.undeclare()
        a.shutdown()
        b.shutdown()
        router.close()
