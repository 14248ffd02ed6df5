"""Dispatch of rparam payloads to the right device codec, and its rejects."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.codecs import fss, gst600, gsw600, m315, mpu3300, ppu
from drivers.codecs.devices import DEVICES, decode_packet
from drivers.errors import REASONS, DecodeError
from vleo_hil.messages import (
    GyroSample,
    MagnetometerSample,
    MagnetorquerCommand,
    MagnetorquerStatus,
    Message,
    PpuCommand,
    PpuTelemetry,
    SunSensorSample,
    WheelCommand,
    WheelMode,
    WheelSample,
)

CASES: list[tuple[str, bytes, str, Message | None]] = [
    ("gsw600", gsw600.encode_command(
        c := WheelCommand(t_ns=1, wheel_id=3, mode=WheelMode.TORQUE, torque_Nm=1e-4,
                          speed_rpm=0.0), 1), "command", c),
    ("gsw600", gsw600.encode_sample(
        w := WheelSample(t_ns=2, wheel_id=3, speed_rpm=100.0, torque_Nm=1e-4, current_A=0.25,
                         status=1), 2), "telemetry", w),
    ("gst600", gst600.encode_command(m := MagnetorquerCommand(t_ns=3,
                                                              dipole_B_Am2=(0.1, 0.0, -0.1)), 3),
     "command", m),
    ("gst600", gst600.encode_status(s := MagnetorquerStatus(t_ns=3, dipole_B_Am2=(0.1, 0.0, -0.1),
                                                            status=0), 3), "telemetry", s),
    ("fss", fss.encode_sample(f := SunSensorSample(t_ns=4, sensor_id=3, sun_S=(0.0, 0.0, 1.0),
                                                   valid=True), 4), "telemetry", f),
    ("m315", m315.encode_sample(b := MagnetometerSample(t_ns=5, B_S_T=(1e-5, 2e-5, -3e-5),
                                                        temperature_C=21.0, status=0), 5),
     "telemetry", b),
    ("ppu", ppu.encode_command(p := PpuCommand(t_ns=6, voltage_setpoint_V=1200.0, enable=True),
                               6), "command", p),
    ("ppu", ppu.encode_telemetry(t := PpuTelemetry(t_ns=6, voltage_V=1200.0, beam_current_A=0.02,
                                                   power_W=24.0, enabled=True, fault_flags=0), 6),
     "telemetry", t),
    ("mpu3300", mpu3300.encode_sample(g := GyroSample(t_ns=7, omega_B_radps=(0.0, 0.0, 0.0),
                                                      temperature_C=36.53, counter=9), 7),
     "telemetry", g),
]


@pytest.mark.parametrize(("device", "payload", "kind", "msg"), CASES,
                         ids=[f"{c[0]}-{c[2]}" for c in CASES])
def test_dispatch(device: str, payload: bytes, kind: str, msg: Message) -> None:
    d = decode_packet(device, 7, payload, instance=3)
    assert (d.device, d.kind) == (device, kind)
    assert d.message == msg


@pytest.mark.parametrize("device", sorted(DEVICES))
def test_dispatch_requests(device: str) -> None:
    for tid, table in DEVICES[device].tables.items():
        d = decode_packet(device, 7, table.encode_get(), 0)
        assert d.kind == "request" and d.table_id == tid
        assert d.names == tuple(p.name for p in table.params)


def test_dispatch_rejects() -> None:
    payload = CASES[0][1]
    for dport, data, dev, reason in [
        (8, payload, "gsw600", "port"),
        (7, payload[:5], "gsw600", "length"),
        (7, payload, "fss", "command"),          # fss has no SET table
        (7, bytes([0x00, 9]) + payload[2:10], "gsw600", "command"),  # GET of unknown table
        (7, bytes([0x44]) + payload[1:], "gsw600", "command"),       # RPARAM_TABLE: unsupported
    ]:
        with pytest.raises(DecodeError) as ei:
            decode_packet(dev, dport, data)
        assert ei.value.reason == reason
    with pytest.raises(ValueError, match="unknown device"):
        decode_packet("nope", 7, payload)


@pytest.mark.parametrize("device", sorted(DEVICES))
@given(junk=st.binary(max_size=64), port=st.integers(0, 63))
@settings(max_examples=60, deadline=None)
def test_fuzz_dispatch(device: str, junk: bytes, port: int) -> None:
    try:
        d = decode_packet(device, port, junk)
    except DecodeError as exc:
        assert exc.reason in REASONS
        return
    assert port == 7 and d.kind in ("command", "telemetry", "request")
