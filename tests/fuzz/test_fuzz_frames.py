"""Fuzzing every frame decoder in-process: random and mutated inputs, zero crashes, all counted.

Interfaces: the Zenoh-carried CAN wire format, CFP (CAN -> CSP) reassembly in both
CSP versions, every CAN device codec (rparam tables) behind ``decode_packet`` and a
:class:`Receiver`, the star tracker's SLIP stream and the GPS's OEM7 stream (bytes
-> deframer -> decoder), the typed Zenoh messages and the fault-injection requests.

The contract checked for each input: the decoder either returns a well-formed
result or raises its own error type (``FrameError``, ``DecodeError``,
``MessageError``, ``FaultError``), which the receiving layer counts; no other
exception ever escapes; accepted + rejected equals the number of inputs.

Default suite: 10,000 inputs per interface; ``-m slow``: 100,000.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from typing import Any

import can
import numpy as np
import pytest
from _mutate import inputs, mutate

from drivers.can.zenoh_bus import FrameError, decode_frames, encode_frame
from drivers.codecs import fss, gst600, gsw600, m315, mpu3300, oem719, ppu, twinkle
from drivers.codecs.common import Receiver
from drivers.codecs.devices import DEVICES, Decoded, decode_packet
from drivers.codecs.rparam import GS_CSP_PORT_RPARAM
from drivers.codecs.slip import SlipDeframer
from drivers.csp.cfp import Reassembler, fragment_v1, fragment_v2
from drivers.csp.header import CspHeader, CspPacket
from drivers.errors import DecodeError, RejectCounters
from sim_server.faults import FaultError, parse_request
from vleo_hil import messages as m

N = [10_000, pytest.param(100_000, marks=pytest.mark.slow, id="100k")]


def _gyro(i: int) -> m.GyroSample:
    return m.GyroSample(t_ns=i * 100_000_000, omega_B_radps=(1e-3 * i, -2e-3, 3e-4),
                        temperature_C=21.5, counter=i)


def _device_pool() -> dict[str, list[bytes]]:
    """Valid CSP payloads of every CAN device codec (commands, telemetry, requests)."""
    pools: dict[str, list[bytes]] = {k: [] for k in DEVICES}
    for i in range(1, 5):
        t = i * 100_000_000
        pools["mpu3300"] += [mpu3300.encode_sample(_gyro(i), i), mpu3300.encode_request()]
        pools["gsw600"] += [
            gsw600.encode_command(m.WheelCommand(t_ns=t, wheel_id=1, mode=m.WheelMode.TORQUE,
                                                 torque_Nm=1e-4 * i, speed_rpm=0.0), i),
            gsw600.encode_sample(m.WheelSample(t_ns=t, wheel_id=1, speed_rpm=100.0 * i,
                                               torque_Nm=1e-4, current_A=0.05, status=0), i),
            gsw600.encode_request()]
        pools["gst600"] += [
            gst600.encode_command(m.MagnetorquerCommand(t_ns=t, dipole_B_Am2=(0.01 * i, 0, 0)),
                                  i),
            gst600.encode_status(m.MagnetorquerStatus(t_ns=t, dipole_B_Am2=(0.0, 0.01, 0.0),
                                                      status=0), i),
            gst600.encode_request()]
        pools["fss"] += [
            fss.encode_sample(m.SunSensorSample(t_ns=t, sensor_id=1, sun_S=(0.0, 0.6, 0.8),
                                                valid=True), i), fss.encode_request()]
        pools["m315"] += [
            m315.encode_sample(m.MagnetometerSample(t_ns=t, B_S_T=(2e-5, -1e-5, 3e-5),
                                                    temperature_C=10.0, status=0), i),
            m315.encode_request()]
        pools["ppu"] += [
            ppu.encode_command(m.PpuCommand(t_ns=t, voltage_setpoint_V=1200.0, enable=True), i),
            ppu.encode_telemetry(m.PpuTelemetry(t_ns=t, voltage_V=1200.0, beam_current_A=0.01,
                                                power_W=30.0, enabled=True, fault_flags=0), i),
            ppu.encode_request()]
    return pools


POOLS = _device_pool()
INSTANCE = {"gsw600": 1, "fss": 1}


def _run(decode: Callable[[bytes], Any], errors: type[Exception] | tuple[type[Exception], ...],
         feed: list[bytes]) -> tuple[int, int]:
    """(accepted, rejected); any exception outside ``errors`` fails the test with its input."""
    ok = bad = 0
    for i, raw in enumerate(feed):
        try:
            decode(raw)
        except errors:
            bad += 1
        except Exception as exc:  # the finding: report the input that crashed
            raise AssertionError(f"input {i} {raw.hex()} raised {exc!r}") from exc
        else:
            ok += 1
    return ok, bad


@pytest.mark.parametrize("n", N)
def test_zenoh_can_wire_decoder(n: int) -> None:
    rng = np.random.default_rng(1)
    pool = [encode_frame(7, can.Message(arbitration_id=0x1000 + i, data=bytes(range(i % 9)),
                                        is_extended_id=True)) for i in range(16)]
    pool += [b"".join(pool[:4]), encode_frame(3, can.Message(arbitration_id=0x42, is_fd=True,
                                                             data=bytes(64), is_extended_id=False))]

    def dec(raw: bytes) -> None:
        for _sender, msg in decode_frames(raw, "can0"):
            assert isinstance(msg, can.Message) and 0 <= msg.dlc <= 64

    ok, bad = _run(dec, FrameError, list(inputs(rng, pool, n)))
    assert ok + bad == n and bad > n // 4 and ok > 0


@pytest.mark.parametrize("version", [1, 2])
@pytest.mark.parametrize("n", N)
def test_cfp_reassembly(n: int, version: int) -> None:
    """Random and mutated CAN frames into the CSP reassembler: packets or counted rejects."""
    rng = np.random.default_rng(2 + version)
    rc = RejectCounters()
    rs = Reassembler(version, rc)
    frames: list[tuple[int, bytes]] = []
    for i, payload in enumerate(POOLS["gsw600"] + POOLS["ppu"]):
        h = CspHeader(2, 21, 1, GS_CSP_PORT_RPARAM, 10 + i, version=version)
        frames += (fragment_v1(h, payload, i) if version == 1 else fragment_v2(h, payload, 21, i))
    ids = [f[0] for f in frames]
    datas = [f[1] for f in frames]
    packets = 0
    for k in range(n):
        r = rng.random()
        if r < 0.2:
            can_id, data = int(rng.integers(0, 1 << 29)), rng.bytes(int(rng.integers(0, 9)))
        elif r < 0.3:  # out of range ids and oversize data
            can_id, data = int(rng.integers(-5, 1 << 31)), rng.bytes(int(rng.integers(0, 20)))
        else:
            j = int(rng.integers(len(frames)))
            can_id = ids[j] ^ (int(rng.random() < 0.3) << int(rng.integers(29)))
            data = mutate(rng, datas[j], datas) if rng.random() < 0.5 else datas[j]
        out = rs.feed(can_id, data, k * 1_000_000)
        if out is not None:
            assert isinstance(out, CspPacket) and len(out.payload) <= 256
            packets += 1
        if k % 1000 == 0:
            rs.expire(k * 1_000_000)
    assert packets > 0 and rc.total > 0
    assert rs.pending <= rs.max_buffers


@pytest.mark.parametrize("device", sorted(DEVICES))
@pytest.mark.parametrize("n", N)
def test_can_device_codecs(n: int, device: str) -> None:
    """decode_packet behind RejectCounters.guard: each input accepted or counted once."""
    rng = np.random.default_rng(zlib.crc32(device.encode()))
    rc = RejectCounters()
    feed = list(inputs(rng, POOLS[device], n))
    ok = 0
    for i, raw in enumerate(feed):
        try:
            out = rc.guard(device, decode_packet, device, GS_CSP_PORT_RPARAM, raw,
                           INSTANCE.get(device, 0))
        except Exception as exc:
            raise AssertionError(f"{device} input {i} {raw.hex()} raised {exc!r}") from exc
        if out is not None:
            assert isinstance(out, Decoded)
            ok += 1
    assert ok + rc.get(device) == n
    assert rc.get(device) > n // 4


@pytest.mark.parametrize("n", N)
def test_gyro_receiver_counts_every_reject(n: int) -> None:
    """The Receiver of the FSW (decoder + sequence check) never raises and counts."""
    rng = np.random.default_rng(9)
    rc = RejectCounters()
    rx = Receiver("gyro", mpu3300.decode_sample, rc)
    pool = [mpu3300.encode_sample(_gyro(i), i) for i in range(1, 50)]
    accepted = sum(rx(raw) is not None for raw in inputs(rng, pool, n))
    assert accepted == rx.accepted and accepted + rc.get("gyro") == n


def _twinkle_pool() -> list[bytes]:
    q = (0.9, 0.1, -0.3, 0.2)
    nq = sum(x * x for x in q) ** 0.5
    qn = (q[0] / nq, q[1] / nq, q[2] / nq, q[3] / nq)
    return [twinkle.encode_solution(m.StarTrackerSample(t_ns=i * 500_000_000, tracker_id=1,
                                                        q_ECI2S=qn, valid=bool(i % 2),
                                                        star_count=10), i)
            for i in range(1, 9)] + [twinkle.encode_request(1, 3)]


@pytest.mark.parametrize("n", N)
def test_star_tracker_uart_stream(n: int) -> None:
    """Bytes on the UART -> SLIP deframer -> solution decoder: no crash, rejects counted."""
    rng = np.random.default_rng(11)
    rc = RejectCounters()
    slip = SlipDeframer(counters=rc, name="slip")
    rx = Receiver("twinkle", twinkle.decode_solution, rc)
    pool = [twinkle.frame(b) for b in _twinkle_pool()]
    frames = 0
    for chunk in inputs(rng, pool, n):
        for fr in slip.feed(chunk):
            frames += 1
            rx(fr, tracker_id=1)
    assert frames > 0 and rx.accepted > 0
    assert rx.accepted + rc.get("twinkle") == frames  # every deframed frame accounted for
    assert rc.get("slip") > 0  # garbage between frames is counted by the deframer

    # the decoder alone, on unframed inputs
    ok, bad = _run(lambda raw: twinkle.decode_solution(raw, tracker_id=1), DecodeError,
                   list(inputs(rng, _twinkle_pool(), n)))
    assert ok + bad == n and bad > n // 4


def _gps_pool() -> list[bytes]:
    out = []
    for i in range(1, 6):
        g = m.GpsSample(t_ns=i * 1_000_000_000, r_ECEF_m=(6.6e6, 1e3 * i, -2e3),
                        v_ECEF_mps=(1.0, 7.6e3, 10.0), gps_week=1684, gps_ms=1000 * i,
                        valid=i != 3, sigma_r_m=1.5)
        out.append(oem719.encode_bestxyz(g))
    return out


@pytest.mark.parametrize("n", N)
def test_gps_uart_stream(n: int) -> None:
    """Bytes on the UART -> OEM7 deframer -> BESTXYZ decoder: no crash, rejects counted."""
    rng = np.random.default_rng(12)
    rc = RejectCounters()
    dfr = oem719.Oem7Deframer(rc, "oem7")
    rx = Receiver("gps", oem719.decode_bestxyz, rc, seq_bits=None)
    pool = _gps_pool()
    frames = 0
    for k, chunk in enumerate(inputs(rng, pool, n, max_len=160)):
        for fr in dfr.feed(chunk):
            frames += 1
            rx(fr, t_ns=k)
    assert frames > 0 and rx.accepted > 0
    assert rx.accepted + rc.get("gps") == frames
    assert rc.get("oem7") > 0


@pytest.mark.parametrize("n", N)
def test_typed_zenoh_messages(n: int) -> None:
    """The typed-message links (JSON on vleo/link/...): MessageError or a valid message."""
    rng = np.random.default_rng(13)
    pool = [m.encode(_gyro(i)) for i in range(1, 5)]
    pool += [m.encode(m.ClockTick(t_ns=5, seq=3, tx_counts=(("can0", 12),)))]
    pool += [m.encode(m.GpsSample(t_ns=1, r_ECEF_m=(1.0, 2.0, 3.0), v_ECEF_mps=(0, 0, 0),
                                  gps_week=1, gps_ms=2, valid=True, sigma_r_m=1.0))]
    ok, bad = _run(lambda raw: isinstance(m.decode(raw), m.Message) or 1 / 0,
                   m.MessageError, list(inputs(rng, pool, n, max_len=200)))
    assert ok + bad == n and bad > n // 2


@pytest.mark.parametrize("n", N)
def test_fault_injection_requests(n: int) -> None:
    rng = np.random.default_rng(14)
    pool = [b'{"request_id":"a","kind":"bus_drop","target":"can0","params":{"rate":0.5}}',
            b'{"request_id":"b","op":"clear","fault_id":null}', b'{"request_id":"c","op":"list"}',
            b'{"request_id":"d","kind":"cog_shift","target":"spacecraft","duration_s":3,'
            b'"params":{"dr_B_m":[0,0,0.01]}}']
    ok, bad = _run(parse_request, FaultError, list(inputs(rng, pool, n, max_len=120)))
    assert ok + bad == n and bad > n // 2 and ok > 0
