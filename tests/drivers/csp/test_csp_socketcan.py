"""CspNode on a real SocketCAN vcan0 (run inside the QEMU guest by .ci/run).

Skipped, with the reason, where SocketCAN or vcan0 is missing.
"""

from __future__ import annotations

import can
import pytest

from drivers.csp.header import CspPacket
from drivers.csp.node import CspNode

pytestmark = pytest.mark.socketcan


def open_vcan0() -> can.BusABC:
    try:
        return can.Bus(interface="socketcan", channel="vcan0", receive_own_messages=False)
    except (OSError, can.CanError, ImportError, AttributeError) as exc:
        pytest.skip(f"SocketCAN vcan0 not available here: {exc}")


@pytest.mark.parametrize("version", [1, 2])
@pytest.mark.parametrize("crc", [False, True])
def test_packets_over_vcan0(version: int, crc: bool) -> None:
    a = open_vcan0()
    b = open_vcan0()
    try:
        tx = CspNode(a, 5, version=version, crc=crc)
        rx = CspNode(b, 12, version=version, crc=crc)
        # an empty packet cannot carry a CRC32 (see drivers/csp/node.py check_crc)
        payloads = ([] if crc else [b""]) + [b"x", bytes(range(40)), bytes(200)]
        for p in payloads:
            tx.send(12, 7, p, sport=33)
        got: list[CspPacket] = []
        while len(got) < len(payloads):
            m = b.recv(timeout=2.0)
            assert m is not None, "vcan0 delivered fewer frames than sent"
            assert m.is_extended_id
            got.extend(rx.feed(m, 0))
        assert [g.payload for g in got] == payloads
        assert rx.rejects.total == 0
    finally:
        a.shutdown()
        b.shutdown()
