"""Flight-software device drivers: one class per device kind, any link.

A driver turns a :class:`~drivers.links.DevicePort` into typed messages: it
sends the device's requests and commands through the device's codec and
decodes its replies, counting every reject and never raising on bad bytes.
The same driver runs in HIL (the port is an emulated device in the simulator)
and on an OBC prototype (the port is the real device on a real bus): which
link carries it is the harness's business, not the driver's.

Drivers are chosen by the harness ``kind`` through :data:`DRIVERS`, as
python-can chooses a backend by ``interface``.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, ClassVar

from drivers.codecs import fss, gst600, gsw600, m315, mpu3300, oem719, ppu, twinkle
from drivers.codecs.common import Receiver
from drivers.errors import DecodeError, EncodeError, RejectCounters
from drivers.links import DevicePort
from vleo_hil.messages import (
    GpsSample,
    MagnetorquerCommand,
    MagnetorquerStatus,
    Message,
    PpuCommand,
    PpuTelemetry,
    StarTrackerSample,
    WheelCommand,
    WheelSample,
)

#: CSP port of the star tracker when it sits on a packet link (CAN, Zenoh); on a
#: UART there are no ports and packets carry :data:`drivers.uart.link.UART_PORT`.
TWINKLE_PORT = 8
UART_PORT = 0


class DeviceDriver:
    """Base of every FSW-side driver.

    :attr last_rx_ns: sample time of the last accepted message (watchdogs).
    :attr accepted: messages accepted so far.
    """

    kind: ClassVar[str] = ""

    def __init__(self, port: DevicePort, rejects: RejectCounters, index: int,
                 epoch_utc: datetime | None = None) -> None:
        self.port = port
        self.epoch_utc = epoch_utc or datetime(2012, 4, 18, tzinfo=UTC)
        self.name = port.device.name
        self.rejects = rejects
        self.index = index
        self.last_rx_ns: int | None = None
        self.accepted = 0
        self._seq = 0

    def _next_seq(self) -> int:
        s = self._seq
        self._seq = (self._seq + 1) & 0xFFFF
        return s

    def request(self, t_ns: int) -> None:
        """Ask the device for its next sample (polled devices)."""

    def _decode(self, payload: bytes, port: int) -> Message | None:
        raise NotImplementedError

    def poll(self) -> list[Message]:
        """Decode every packet received since the last call."""
        out: list[Message] = []
        for pkt in self.port.receive():
            msg = self._decode(pkt.payload, pkt.port)
            if msg is not None:
                out.append(msg)
                self.accepted += 1
                self.last_rx_ns = msg.t_ns
        return out


class _RparamSensor(DeviceDriver):
    """A GomSpace-style sensor: GET its telemetry table, decode the REPLY."""

    codec: ClassVar[Any]

    def __init__(self, port: DevicePort, rejects: RejectCounters, index: int,
                 epoch_utc: datetime | None = None) -> None:
        super().__init__(port, rejects, index, epoch_utc)
        self._rx = Receiver(self.name, self._decode_sample, rejects)
        self._req = self.codec.encode_request()

    def _decode_sample(self, data: bytes) -> tuple[Message, int]:
        msg, seq = self.codec.decode_sample(data)
        return msg, seq

    def request(self, t_ns: int) -> None:
        self.port.send(self._req, self.codec.PORT)

    def _decode(self, payload: bytes, port: int) -> Message | None:
        if port != self.codec.PORT:
            self.rejects.count(self.name, "port")
            return None
        out: Message | None = self._rx(payload)
        return out


class GyroDriver(_RparamSensor):
    """InvenSense MPU-3300 on the IMU node."""

    kind = "mpu3300"
    codec: ClassVar[Any] = mpu3300


class WheelDriver(DeviceDriver):
    """GomSpace GSW-600 reaction wheel: SET commands, GET telemetry."""

    kind = "gsw600"

    def __init__(self, port: DevicePort, rejects: RejectCounters, index: int,
                 epoch_utc: datetime | None = None) -> None:
        super().__init__(port, rejects, index, epoch_utc)
        self._rx = Receiver(self.name, self._decode_sample, rejects)
        self._req = gsw600.encode_request()

    def _decode_sample(self, data: bytes) -> tuple[WheelSample, int]:
        return gsw600.decode_sample(data, wheel_id=self.index)

    def request(self, t_ns: int) -> None:
        self.port.send(self._req, gsw600.PORT)

    def command(self, cmd: WheelCommand) -> bool:
        """Send a torque or speed command; False (and counted) if out of range."""
        try:
            payload = gsw600.encode_command(cmd, self._next_seq())
        except (EncodeError, ValueError):
            self.rejects.count(f"{self.name}.tx", "range")
            return False
        self.port.send(payload, gsw600.PORT)
        return True

    def _decode(self, payload: bytes, port: int) -> Message | None:
        if port != gsw600.PORT:
            self.rejects.count(self.name, "port")
            return None
        out: Message | None = self._rx(payload)
        return out


class SunSensorDriver(_RparamSensor):
    """GomSpace NanoSense FSS: Sun vector in its sensor frame + validity."""

    kind = "fss"
    codec: ClassVar[Any] = fss

    def _decode_sample(self, data: bytes) -> tuple[Message, int]:
        msg, seq = fss.decode_sample(data, sensor_id=self.index)
        return msg, seq


class MagnetometerDriver(_RparamSensor):
    """GomSpace NanoSense M315: field in its sensor frame, temperature, status."""

    kind = "m315"
    codec: ClassVar[Any] = m315


class _RparamActuator(DeviceDriver):
    """A GomSpace-style actuator: SET its command table, GET its status table."""

    codec: ClassVar[Any]

    def __init__(self, port: DevicePort, rejects: RejectCounters, index: int,
                 epoch_utc: datetime | None = None) -> None:
        super().__init__(port, rejects, index, epoch_utc)
        self._rx = Receiver(self.name, self._decode_status, rejects)
        self._req = self.codec.encode_request()

    def _decode_status(self, data: bytes) -> tuple[Message, int]:
        raise NotImplementedError

    def _encode_command(self, cmd: Message, seq: int) -> bytes:
        raise NotImplementedError

    def request(self, t_ns: int) -> None:
        self.port.send(self._req, self.codec.PORT)

    def command(self, cmd: Message) -> bool:
        """Send a command; False (and counted under ``<name>.tx``) if out of range."""
        try:
            payload = self._encode_command(cmd, self._next_seq())
        except (EncodeError, ValueError):
            self.rejects.count(f"{self.name}.tx", "range")
            return False
        self.port.send(payload, self.codec.PORT)
        return True

    def _decode(self, payload: bytes, port: int) -> Message | None:
        if port != self.codec.PORT:
            self.rejects.count(self.name, "port")
            return None
        out: Message | None = self._rx(payload)
        return out


class MagnetorquerDriver(_RparamActuator):
    """GomSpace NanoTorque GST-600: dipole per body axis; status reports the dipole."""

    kind = "gst600"
    codec: ClassVar[Any] = gst600

    def _decode_status(self, data: bytes) -> tuple[MagnetorquerStatus, int]:
        return gst600.decode_status(data)

    def _encode_command(self, cmd: Message, seq: int) -> bytes:
        if not isinstance(cmd, MagnetorquerCommand):
            raise EncodeError(f"{self.name}: expected a MagnetorquerCommand")
        return gst600.encode_command(cmd, seq)


class PpuDriver(_RparamActuator):
    """Thruster PPU: screen-voltage set-point and enable; voltage/current/power/faults."""

    kind = "ppu"
    codec: ClassVar[Any] = ppu

    def _decode_status(self, data: bytes) -> tuple[PpuTelemetry, int]:
        return ppu.decode_telemetry(data)

    def _encode_command(self, cmd: Message, seq: int) -> bytes:
        if not isinstance(cmd, PpuCommand):
            raise EncodeError(f"{self.name}: expected a PpuCommand")
        return ppu.encode_command(cmd, seq)


class StarTrackerDriver(DeviceDriver):
    """arcsec Twinkle: request the attitude solution, decode the reply.

    The solution is ``q_ECI2S`` of the tracker's sensor frame; turning it into a
    body attitude (the mounting ``q_B2S`` of the harness) is the FSW's business
    (:meth:`fsw.device_io.SensorSnapshot.star_q_ECI2B`).
    """

    kind = "twinkle"
    PORT: ClassVar[int] = TWINKLE_PORT

    def __init__(self, port: DevicePort, rejects: RejectCounters, index: int,
                 epoch_utc: datetime | None = None) -> None:
        super().__init__(port, rejects, index, epoch_utc)
        self._rx = Receiver(self.name, self._decode_solution, rejects)

    def _decode_solution(self, data: bytes) -> tuple[StarTrackerSample, int]:
        return twinkle.decode_solution(data, tracker_id=self.index)

    def request(self, t_ns: int) -> None:
        self.port.send(twinkle.encode_request(self.index, self._next_seq()), self.PORT)

    def _decode(self, payload: bytes, port: int) -> Message | None:
        if port not in (self.PORT, UART_PORT):
            self.rejects.count(self.name, "port")
            return None
        out: Message | None = self._rx(payload)
        return out


class GpsDriver(DeviceDriver):
    """NovAtel OEM719: BESTXYZB logs, streamed by the receiver at its log rate."""

    kind = "oem719"

    def __init__(self, port: DevicePort, rejects: RejectCounters, index: int,
                 epoch_utc: datetime | None = None) -> None:
        super().__init__(port, rejects, index, epoch_utc)
        self._rx = Receiver(self.name, self._decode_log, rejects, seq_bits=None)
        self._last_gps_ms: int | None = None

    def _decode_log(self, data: bytes) -> tuple[GpsSample, int]:
        # GPS time is the receiver's time reference: the sample time follows
        # from it and the run epoch, as an OBC would time-tag the fix.
        msg, gps_ms = oem719.decode_bestxyz(data, t_ns=0)
        if self._last_gps_ms is not None and gps_ms <= self._last_gps_ms:
            raise DecodeError("stale_seq" if gps_ms < self._last_gps_ms else "repeated_seq",
                              f"oem719: GPS time {gps_ms} ms not after {self._last_gps_ms}")
        t_ns = (gps_ms - gps_ms_at(self.epoch_utc)) * 1_000_000
        if t_ns < 0:
            raise DecodeError("range", f"oem719: GPS time {gps_ms} ms before the run epoch")
        self._last_gps_ms = gps_ms
        return _with_time(msg, t_ns), gps_ms

    def _decode(self, payload: bytes, port: int) -> Message | None:
        out: Message | None = self._rx(payload)
        return out


GPS_EPOCH = datetime(1980, 1, 6, tzinfo=UTC)
GPS_MINUS_TAI_S = -19


def gps_ms_at(utc: datetime) -> int:
    """GPS time [ms since 1980-01-06] of a UTC instant (leap seconds from frames)."""
    from vleo_hil.gnc.frames import delta_at_s

    dt = utc - GPS_EPOCH
    return (dt.days * 86400 + dt.seconds + delta_at_s(utc) + GPS_MINUS_TAI_S) * 1000 + (
        dt.microseconds // 1000)


def _with_time(msg: GpsSample, t_ns: int) -> GpsSample:
    import dataclasses

    return dataclasses.replace(msg, t_ns=t_ns)


DRIVERS: dict[str, type[DeviceDriver]] = {
    d.kind: d for d in (GyroDriver, WheelDriver, StarTrackerDriver, GpsDriver, SunSensorDriver,
                        MagnetometerDriver, MagnetorquerDriver, PpuDriver)
}


def make_driver(kind: str, port: DevicePort, rejects: RejectCounters, index: int,
                epoch_utc: datetime | None = None) -> DeviceDriver:
    """The driver for a harness device kind (KeyError names what exists)."""
    try:
        cls = DRIVERS[kind]
    except KeyError:
        raise KeyError(f"no flight-software driver for device kind {kind!r} "
                       f"(have: {', '.join(sorted(DRIVERS))})") from None
    return cls(port, rejects, index, epoch_utc)
