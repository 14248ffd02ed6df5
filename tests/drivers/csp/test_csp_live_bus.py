"""A live exchange on a python-can virtual bus: the FSW polls a wheel, random frames interleaved.

Two nodes on one virtual channel (the emulated wheel and the FSW). The FSW
sends a GET, the wheel answers with its telemetry; an attacker node floods the
bus with random extended and standard frames in between. The FSW loop must
keep decoding every genuine reply, never raise, and count the junk.
"""

from __future__ import annotations

import os
import random
import tempfile

import can
import pytest

from drivers.codecs import gsw600
from drivers.codecs.common import Receiver
from drivers.codecs.devices import decode_log_packets, decode_packet
from drivers.csp.canlog import iter_packets, read_log
from drivers.csp.node import CspNode
from drivers.errors import RejectCounters
from vleo_hil.messages import WheelSample

WHEEL, FSW = 10, 1


def recv_all(bus: can.BusABC) -> list[can.Message]:
    out = []
    m = bus.recv(timeout=0.2)
    while m is not None:
        out.append(m)
        m = bus.recv(timeout=0.01)
    return out


@pytest.mark.parametrize("version", [1, 2])
@pytest.mark.parametrize("crc", [False, True])
def test_poll_wheel_with_junk_on_the_bus(version: int, crc: bool) -> None:
    ch = f"live-{os.getpid()}-{version}-{crc}"
    rng = random.Random(1234)
    with can.Bus(interface="virtual", channel=ch) as b_fsw, \
            can.Bus(interface="virtual", channel=ch) as b_wheel, \
            can.Bus(interface="virtual", channel=ch) as b_junk:
        rc = RejectCounters()
        fsw = CspNode(b_fsw, FSW, version=version, crc=crc, name="fsw", rejects=rc)
        wheel = CspNode(b_wheel, WHEEL, version=version, crc=crc, name="wheel")
        rx = Receiver("fsw.gsw600", gsw600.decode_sample, rc)
        got: list[WheelSample] = []
        junk_sent = 0
        for cycle in range(20):
            t_ns = cycle * 100_000_000
            fsw.send(WHEEL, gsw600.PORT, gsw600.encode_request(), sport=20)
            for m in recv_all(b_wheel):
                for pkt in wheel.feed(m, t_ns):
                    assert decode_packet("gsw600", pkt.dport, pkt.payload).kind == "request"
                    s = WheelSample(t_ns=t_ns, wheel_id=0, speed_rpm=10.0 * cycle,
                                    torque_Nm=1e-5, current_A=0.1, status=0)
                    wheel.send(pkt.src, pkt.sport, gsw600.encode_sample(s, cycle),
                               sport=gsw600.PORT)
            for _ in range(5):  # junk addressed to anyone, including the FSW
                ext = rng.random() < 0.8
                cid = rng.getrandbits(29 if ext else 11)
                if ext and rng.random() < 0.5:  # aim some of it at the FSW node
                    cid = (cid & ~(0x1F << 19)) | (FSW << 19) if version == 1 else (
                        (cid & ~(0x3FFF << 13)) | (FSW << 13))
                b_junk.send(can.Message(arbitration_id=cid, is_extended_id=ext,
                                        data=rng.randbytes(rng.randint(0, 8))))
                junk_sent += 1
            for m in recv_all(b_fsw):
                for pkt in fsw.feed(m, t_ns + 50_000_000):
                    if pkt.sport == gsw600.PORT and pkt.src == WHEEL:
                        s2 = rx(pkt.payload, wheel_id=0)
                        if s2 is not None:
                            got.append(s2)
        fsw.expire(10**12)
        assert [s.speed_rpm for s in got] == [10.0 * c for c in range(20)]
        assert rc.total > 0  # junk aimed at the FSW was seen and counted
        assert fsw.pending == 0


def test_log_roundtrip_through_asc_file() -> None:
    # frames of a request and a reply, written to a Vector ASC log and decoded back
    with can.Bus(interface="virtual", channel=f"asc-{os.getpid()}") as bus:
        fsw = CspNode(bus, FSW, crc=True)
        wheel = CspNode(bus, WHEEL, crc=True)
        s = WheelSample(t_ns=5, wheel_id=2, speed_rpm=-123.45, torque_Nm=0.0, current_A=0.0,
                        status=4)
        frames = fsw.frames_for(WHEEL, 7, gsw600.encode_request(), sport=20) + \
            wheel.frames_for(FSW, 20, gsw600.encode_sample(s, 77), sport=7)
    for i, f in enumerate(frames):
        f.timestamp = 0.001 * i
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "run.asc")
        with can.ASCWriter(path) as w:
            for f in frames:
                w.on_message_received(f)
        rc = RejectCounters()
        pkts = list(read_log(path, counters=rc))
        assert rc.total == 0 and len(pkts) == 2
        out = list(decode_log_packets(pkts, {WHEEL: ("gsw600", 2)}))
    assert [o[3].kind for o in out] == ["request", "telemetry"]
    assert out[1][3].message == s and out[1][3].seq == 77
    assert (out[1][1], out[1][2]) == (WHEEL, FSW)


def test_iter_packets_counts_junk() -> None:
    rc = RejectCounters()
    frames = [can.Message(arbitration_id=0x7FF, data=b"x", is_extended_id=False),
              can.Message(arbitration_id=(1 << 18) | 5, data=b"abc", is_extended_id=True)]
    assert list(iter_packets(frames, counters=rc, name="log")) == []
    assert rc.by_reason("log") == {"address": 1, "fragment": 1}
