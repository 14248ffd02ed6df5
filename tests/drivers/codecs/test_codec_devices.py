"""Round trips, bad input and fuzzing of every device codec (CAN devices and Twinkle).

Round trip: ``decode(encode(m))`` equals ``m`` to one least-significant bit of
each field's scaling (half an LSB inside the range; at a limit the raw value is
rounded inward, so up to one LSB), and re-encoding the decoded message gives the same bytes.
Fuzz: random bytes and mutated valid frames never raise anything but
DecodeError, and every rejected input is counted.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.codecs import fss, gst600, gsw600, m315, mpu3300, ppu, twinkle
from drivers.codecs.common import Receiver
from drivers.errors import REASONS, DecodeError, EncodeError, RejectCounters
from vleo_hil.messages import (
    GyroSample,
    MagnetometerSample,
    MagnetorquerCommand,
    MagnetorquerStatus,
    Message,
    PpuCommand,
    PpuTelemetry,
    StarTrackerSample,
    SunSensorSample,
    WheelCommand,
    WheelMode,
    WheelSample,
)

T_NS = st.integers(0, 2**63 - 1)
SEQ = st.integers(0, 0xFFFF)


def fl(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def vec3(lo: float, hi: float) -> st.SearchStrategy[tuple[float, float, float]]:
    return st.tuples(fl(lo, hi), fl(lo, hi), fl(lo, hi))


@st.composite
def unit(draw: st.DrawFn, n: int) -> tuple[float, ...]:
    v = draw(st.lists(fl(-1.0, 1.0), min_size=n, max_size=n).filter(
        lambda x: math.sqrt(sum(c * c for c in x)) > 0.1))
    norm = math.sqrt(sum(c * c for c in v))
    return tuple(c / norm for c in v)


@dataclass(frozen=True)
class Spec:
    name: str
    encode: Callable[..., bytes]
    decode: Callable[..., tuple[Any, int]]
    messages: st.SearchStrategy[Message]
    tol: dict[str, float]
    kw: dict[str, int]


SPECS = [
    Spec("gsw600.command", gsw600.encode_command, gsw600.decode_command,
         st.builds(WheelCommand, t_ns=T_NS, wheel_id=st.just(2),
                   mode=st.sampled_from(list(WheelMode)), torque_Nm=fl(-1.5e-3, 1.5e-3),
                   speed_rpm=fl(-6000, 6000)),
         {"torque_Nm": 0.5e-7, "speed_rpm": 0.005}, {"wheel_id": 2}),
    Spec("gsw600.sample", gsw600.encode_sample, gsw600.decode_sample,
         st.builds(WheelSample, t_ns=T_NS, wheel_id=st.just(3), speed_rpm=fl(-6500, 6500),
                   torque_Nm=fl(-3e-3, 3e-3), current_A=fl(-3, 3), status=st.integers(0, 255)),
         {"speed_rpm": 0.005, "torque_Nm": 0.5e-7, "current_A": 0.5e-4}, {"wheel_id": 3}),
    Spec("gst600.command", gst600.encode_command, gst600.decode_command,
         st.builds(MagnetorquerCommand, t_ns=T_NS, dipole_B_Am2=vec3(-0.3, 0.3)),
         {"dipole_B_Am2": 0.5e-5}, {}),
    Spec("gst600.status", gst600.encode_status, gst600.decode_status,
         st.builds(MagnetorquerStatus, t_ns=T_NS, dipole_B_Am2=vec3(-0.3, 0.3),
                   status=st.integers(0, 255)),
         {"dipole_B_Am2": 0.5e-5}, {}),
    Spec("fss.sample", fss.encode_sample, fss.decode_sample,
         st.one_of(
             st.builds(SunSensorSample, t_ns=T_NS, sensor_id=st.just(1), sun_S=unit(3),
                       valid=st.just(True)),
             st.builds(SunSensorSample, t_ns=T_NS, sensor_id=st.just(1), sun_S=vec3(-1, 1),
                       valid=st.just(False))),
         {"sun_S": 0.5 / 32767}, {"sensor_id": 1}),
    Spec("m315.sample", m315.encode_sample, m315.decode_sample,
         st.builds(MagnetometerSample, t_ns=T_NS, B_S_T=vec3(-1e-3, 1e-3),
                   temperature_C=fl(-60, 125), status=st.integers(0, 255)),
         {"B_S_T": 0.5e-11, "temperature_C": 0.005}, {}),
    Spec("ppu.command", ppu.encode_command, ppu.decode_command,
         st.builds(PpuCommand, t_ns=T_NS, voltage_setpoint_V=fl(0, 2000), enable=st.booleans()),
         {"voltage_setpoint_V": 0.05}, {}),
    Spec("ppu.telemetry", ppu.encode_telemetry, ppu.decode_telemetry,
         st.builds(PpuTelemetry, t_ns=T_NS, voltage_V=fl(0, 2500), beam_current_A=fl(0, 0.6),
                   power_W=fl(0, 600), enabled=st.booleans(), fault_flags=SEQ),
         {"voltage_V": 0.05, "beam_current_A": 0.5e-5, "power_W": 0.005}, {}),
    Spec("mpu3300.sample", mpu3300.encode_sample, mpu3300.decode_sample,
         st.builds(GyroSample, t_ns=T_NS, omega_B_radps=vec3(-7.85, 7.85),
                   temperature_C=fl(-40, 105), counter=st.integers(0, 2**32 - 1)),
         {"omega_B_radps": 0.5 * mpu3300.RATE_SCALE_RADPS,
          "temperature_C": 0.5 * mpu3300.TEMP_SCALE_C}, {}),
    Spec("twinkle.solution", twinkle.encode_solution, twinkle.decode_solution,
         st.one_of(
             st.builds(StarTrackerSample, t_ns=T_NS, tracker_id=st.integers(0, 1),
                       q_ECI2S=unit(4), valid=st.just(True), star_count=st.integers(0, 255)),
             st.builds(StarTrackerSample, t_ns=T_NS, tracker_id=st.integers(0, 1),
                       q_ECI2S=st.tuples(*[fl(-1, 1)] * 4), valid=st.just(False),
                       star_count=st.just(0))),
         {"q_ECI2S": 1e-7}, {}),
]
IDS = [s.name for s in SPECS]


def assert_close(a: Message, b: Message, tol: dict[str, float]) -> None:
    da, db = a.to_dict(), b.to_dict()
    assert da.keys() == db.keys()
    for k, va in da.items():
        vb = db[k]
        t = tol.get(k, 0.0)
        if isinstance(va, list):
            assert len(va) == len(vb)
            for x, y in zip(va, vb, strict=True):
                assert abs(x - y) <= t * (1 + 1e-9) + 1e-15, (k, va, vb)
        elif isinstance(va, float):
            assert abs(va - vb) <= t * (1 + 1e-9) + 1e-15, (k, va, vb)
        else:
            assert va == vb, (k, va, vb)


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
@given(data=st.data(), seq=SEQ)
@settings(max_examples=60, deadline=None)
def test_roundtrip(spec: Spec, data: st.DataObject, seq: int) -> None:
    msg = data.draw(spec.messages)
    raw = spec.encode(msg, seq)
    back, seq2 = spec.decode(raw, **spec.kw)
    assert seq2 == seq
    assert type(back) is type(msg)
    assert_close(back, msg, {k: 2 * v for k, v in spec.tol.items()})  # tol = half an LSB
    assert spec.encode(back, seq) == raw


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
@given(junk=st.binary(max_size=80))
@settings(max_examples=150, deadline=None)
def test_fuzz_random_bytes(spec: Spec, junk: bytes) -> None:
    try:
        msg, seq = spec.decode(junk, **spec.kw)
    except DecodeError as exc:
        assert exc.reason in REASONS
        return
    spec.encode(msg, seq)  # anything accepted is a well-formed, re-encodable message


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
@given(data=st.data(), seq=SEQ, edits=st.lists(st.tuples(st.integers(0, 10**6),
                                                          st.integers(0, 255)),
                                                min_size=1, max_size=4),
       cut=st.integers(-3, 3))
@settings(max_examples=120, deadline=None)
def test_fuzz_mutated_frames(spec: Spec, data: st.DataObject, seq: int,
                             edits: list[tuple[int, int]], cut: int) -> None:
    raw = bytearray(spec.encode(data.draw(spec.messages), seq))
    for pos, val in edits:
        raw[pos % len(raw)] = val
    if cut < 0:
        raw = raw[:cut]
    elif cut > 0:
        raw += bytes(cut)
    counters = RejectCounters()
    rx = Receiver(spec.name, spec.decode, counters, seq_bits=None)
    out = rx(bytes(raw), **spec.kw)
    # either a well-formed message came out, or the reject was counted once
    assert (out is None) == (counters.total == 1)
    if out is not None:
        spec.encode(out, 0)  # what a decoder accepts, the encoder can send (no EncodeError)


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
@given(inputs=st.lists(st.binary(max_size=60), max_size=20))
@settings(max_examples=40, deadline=None)
def test_every_reject_is_counted(spec: Spec, inputs: list[bytes]) -> None:
    counters = RejectCounters()
    rx = Receiver(spec.name, spec.decode, counters)
    results = [rx(x, **spec.kw) for x in inputs]
    assert counters.get(spec.name) == sum(r is None for r in results)
    assert rx.accepted == sum(r is not None for r in results)


def test_sequence_stale_and_repeated() -> None:
    counters = RejectCounters()
    rx = Receiver("wheel", gsw600.decode_sample, counters)
    s = WheelSample(t_ns=1, wheel_id=0, speed_rpm=1.0, torque_Nm=0.0, current_A=0.1, status=0)
    feed = [(5, True), (5, False), (4, False), (6, True), (0xFFFF, False), (6 + 0x7FFF, True),
            (3, True)]
    for seq, ok in feed:
        assert (rx(gsw600.encode_sample(s, seq), wheel_id=0) is not None) == ok, seq
    assert counters.by_reason("wheel") == {"repeated_seq": 1, "stale_seq": 2}
    # wrap-around 65535 -> 0 is progress, not staleness
    rx2 = Receiver("w2", gsw600.decode_sample, counters)
    assert rx2(gsw600.encode_sample(s, 0xFFFF), wheel_id=0) is not None
    assert rx2(gsw600.encode_sample(s, 0), wheel_id=0) is not None


def test_wheel_command_golden_bytes() -> None:
    # SET (0xFF) on table 1; items: t_ns=1_000_000_000 -> 000000003b9aca00,
    # seq=7 -> 0007, mode SPEED=2 -> 02, torque 0 -> 0000,
    # speed -1234.56 rpm -> raw -123456 -> int32 BE fffe1dc0
    body = bytes.fromhex("0000" "000000003b9aca00" "0008" "0007" "000a" "02" "000b" "0000"
                         "000d" "fffe1dc0")
    msg = WheelCommand(t_ns=10**9, wheel_id=0, mode=WheelMode.SPEED, torque_Nm=0.0,
                       speed_rpm=-1234.56)
    raw = gsw600.encode_command(msg, 7)
    assert raw[:4] == bytes([0xFF, 1]) + len(body).to_bytes(2, "big")
    assert raw[4:6] == gsw600.COMMAND.checksum.to_bytes(2, "big")
    assert raw[10:] == body


def test_gyro_raw_scaling_matches_datasheet() -> None:
    # 72.8 LSB per deg/s: 100 deg/s -> raw 7280; temperature 36.53 degC -> raw 0
    msg = GyroSample(t_ns=0, omega_B_radps=(math.radians(100.0), 0.0, 0.0), temperature_C=36.53,
                     counter=1)
    raw = mpu3300.encode_sample(msg, 0)
    assert raw[10 + 2 + 8 + 2 + 2 + 2 : 10 + 2 + 8 + 2 + 2 + 2 + 2] == (7280).to_bytes(2, "big")
    # tail: addr 0x0010, temperature (2), addr 0x0012, counter (4)
    assert raw[-10:] == bytes.fromhex("0010" "0000" "0012" "00000001")


@pytest.mark.parametrize(
    ("fn", "msg"),
    [
        (gsw600.encode_command, WheelCommand(t_ns=0, wheel_id=0, mode=WheelMode.SPEED,
                                             torque_Nm=0.0, speed_rpm=6000.1)),
        (gsw600.encode_command, WheelCommand(t_ns=0, wheel_id=0, mode=WheelMode.TORQUE,
                                             torque_Nm=2e-3, speed_rpm=0.0)),
        (gst600.encode_command, MagnetorquerCommand(t_ns=0, dipole_B_Am2=(0.31, 0.0, 0.0))),
        (ppu.encode_command, PpuCommand(t_ns=0, voltage_setpoint_V=-1.0, enable=True)),
        (fss.encode_sample, SunSensorSample(t_ns=0, sensor_id=0, sun_S=(0.5, 0.5, 0.5),
                                            valid=True)),
        (twinkle.encode_solution, StarTrackerSample(t_ns=0, tracker_id=0,
                                                    q_ECI2S=(0.9, 0.0, 0.0, 0.0), valid=True,
                                                    star_count=5)),
    ],
)
def test_encoders_refuse_out_of_range(fn: Callable[..., bytes], msg: Message) -> None:
    with pytest.raises(EncodeError):
        fn(msg, 0)


def test_fss_rejects_non_unit_valid_vector() -> None:
    # an invalid sample may carry any vector; flipping 'valid' on makes it bad
    raw = bytearray(fss.encode_sample(SunSensorSample(t_ns=0, sensor_id=0,
                                                      sun_S=(0.5, 0.5, 0.5), valid=False), 1))
    raw[-1] = 1
    with pytest.raises(DecodeError) as ei:
        fss.decode_sample(bytes(raw), sensor_id=0)
    assert ei.value.reason == "range"


def test_request_roundtrip_for_every_can_device() -> None:
    for mod, table in ((gsw600, gsw600.TELEMETRY), (gst600, gst600.STATUS),
                       (fss, fss.TELEMETRY), (m315, m315.TELEMETRY), (ppu, ppu.TELEMETRY),
                       (mpu3300, mpu3300.TELEMETRY)):
        req = mod.encode_request()
        assert mod.decode_request(req) == tuple(p.name for p in table.params)
        with pytest.raises(DecodeError):
            mod.decode_request(req[:4] + bytes([req[4] ^ 0x5A]) + req[5:])  # checksum changed


def test_sequence_resyncs_after_a_corrupted_number_far_ahead() -> None:
    """A frame that passes the checks with a corrupted sequence number (bit 14 flipped:
    16384 ahead) must not make the device's good frames stale for the next 16k frames:
    three consecutive advancing "stale" numbers are the stream itself."""
    counters = RejectCounters()
    rx = Receiver("wheel", gsw600.decode_sample, counters)
    s = WheelSample(t_ns=1, wheel_id=0, speed_rpm=1.0, torque_Nm=0.0, current_A=0.1, status=0)
    got = [rx(gsw600.encode_sample(s, seq), wheel_id=0) is not None
           for seq in (100, 101, 101 | 0x4000, 102, 103, 104, 105, 106)]
    assert got == [True, True, True, False, False, True, True, True]
    assert counters.by_reason("wheel") == {"stale_seq": 2}
    assert rx.seq is not None and rx.seq.resyncs == 1 and rx.seq.last == 106
    # numbers going back and forth are not a stream: no resync on them
    rx2 = Receiver("wheel", gsw600.decode_sample, RejectCounters())
    got2 = [rx2(gsw600.encode_sample(s, seq), wheel_id=0) is not None
            for seq in (500, 400, 300, 401, 350)]
    assert got2 == [True, False, False, False, False]
