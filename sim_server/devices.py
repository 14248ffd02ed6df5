"""Emulated devices: the simulator's side of every device port.

Each emulator answers the flight software the way the real part would, over
the link the harness gives it, through the same codec module the driver uses:
polled sensors reply to a GET with a sample of the truth taken *at the tick
that follows the request* (so the FSW sees a one-tick transport delay, as on
hardware); actuators accept commands and report their state; the GPS streams
its log at its rate.

Sensor errors follow MODEL.md section 1 (3σ figures; σ is a third of them),
drawn from one seeded generator per device so a run is reproducible.
"""

from __future__ import annotations

import math
from datetime import datetime
from typing import ClassVar

import numpy as np

from drivers.codecs import gsw600, mpu3300, oem719, twinkle
from drivers.codecs.common import Receiver
from drivers.devices import StarTrackerDriver, gps_ms_at
from drivers.errors import DecodeError, EncodeError, RejectCounters
from drivers.links import DevicePort
from sim_server.truth import TruthOutput
from vleo_hil.gnc import frames, quat
from vleo_hil.messages import (
    GpsSample,
    GyroSample,
    StarTrackerSample,
    WheelCommand,
    WheelMode,
    WheelSample,
)

DEG = math.pi / 180.0


class DeviceEmulator:
    """Base of every emulated device."""

    kind: ClassVar[str] = ""

    def __init__(self, port: DevicePort, rejects: RejectCounters, index: int,
                 rng: np.random.Generator, epoch_utc: datetime) -> None:
        self.port = port
        self.name = port.device.name
        self.rejects = rejects
        self.index = index
        self.rng = rng
        self.epoch_utc = epoch_utc
        self.pending_requests = 0
        self.frames_served = 0
        self._seq = 0

    def _next_seq(self) -> int:
        s = self._seq
        self._seq = (self._seq + 1) & 0xFFFF
        return s

    def handle(self, t_ns: int) -> None:
        """Process every packet from the FSW received so far (requests, commands)."""
        for pkt in self.port.receive():
            self._on_packet(pkt.payload, pkt.port, t_ns)

    def _on_packet(self, payload: bytes, port: int, t_ns: int) -> None:
        raise NotImplementedError

    def serve(self, truth: TruthOutput) -> None:
        """Answer the requests received before this tick with samples of ``truth``."""
        while self.pending_requests:
            self.pending_requests -= 1
            self._reply(truth)
            self.frames_served += 1

    def _reply(self, truth: TruthOutput) -> None:
        raise NotImplementedError


class GyroEmulator(DeviceEmulator):
    """MPU-3300: ω_B + b + white noise; b a first-order Gauss-Markov (OU) process."""

    kind = "mpu3300"
    sigma_rate_radps = 0.15 / 3 * DEG        # MODEL.md: rate noise 3σ 0.15 deg/s
    sigma_bias_drift_radps2 = 0.015 / 3 * DEG  # bias-drift noise 3σ 0.015 deg/s²
    tau_bias_s = 600.0

    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)  # type: ignore[arg-type]
        self._rx = Receiver(self.name, self._decode_request, self.rejects, seq_bits=None)
        self.bias_radps = self.rng.normal(0.0, 0.05 * DEG, 3)
        self._last_ns: int | None = None
        self._counter = 0

    def _decode_request(self, data: bytes) -> tuple[tuple[str, ...], int]:
        return mpu3300.decode_request(data), 0

    def _on_packet(self, payload: bytes, port: int, t_ns: int) -> None:
        if port != mpu3300.PORT:
            self.rejects.count(self.name, "port")
        elif self._rx(payload) is not None:
            self.pending_requests += 1

    def _reply(self, truth: TruthOutput) -> None:
        if self._last_ns is not None:
            dt = (truth.t_ns - self._last_ns) / 1e9
            if dt > 0:
                phi = math.exp(-dt / self.tau_bias_s)
                self.bias_radps = phi * self.bias_radps + self.rng.normal(
                    0.0, self.sigma_bias_drift_radps2 * math.sqrt(dt), 3)
        self._last_ns = truth.t_ns
        w = truth.omega_BN_B_radps + self.bias_radps + self.rng.normal(
            0.0, self.sigma_rate_radps, 3)
        w = np.clip(w, -450 * DEG, 450 * DEG)
        self._counter = (self._counter + 1) & 0xFFFFFFFF
        msg = GyroSample(t_ns=truth.t_ns, omega_B_radps=(float(w[0]), float(w[1]), float(w[2])),
                         temperature_C=20.0, counter=self._counter)
        self.port.send(mpu3300.encode_sample(msg, self._next_seq()), mpu3300.PORT)


class StarTrackerEmulator(DeviceEmulator):
    """arcsec Twinkle: q_ECI2S with 0.01 deg (1σ) noise per axis; sensor frame = body."""

    kind = "twinkle"
    sigma_rad = 0.03 / 3 * DEG

    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)  # type: ignore[arg-type]
        self._rx = Receiver(self.name, self._decode_request, self.rejects)

    def _decode_request(self, data: bytes) -> tuple[int, int]:
        tracker, seq = twinkle.decode_request(data, tracker_id=self.index)
        return tracker, seq

    def _on_packet(self, payload: bytes, port: int, t_ns: int) -> None:
        if port != StarTrackerDriver.PORT:
            self.rejects.count(self.name, "port")
        elif self._rx(payload) is not None:
            self.pending_requests += 1

    def _reply(self, truth: TruthOutput) -> None:
        err = self.rng.normal(0.0, self.sigma_rad, 3)
        dq = np.concatenate(([1.0], 0.5 * err))
        q = quat.normalize(quat.multiply(truth.q_ECI2B, dq))
        msg = StarTrackerSample(t_ns=truth.t_ns, tracker_id=self.index,
                                q_ECI2S=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                                valid=True, star_count=12)
        self.port.send(twinkle.encode_solution(msg, self._next_seq()), StarTrackerDriver.PORT)


class WheelEmulator(DeviceEmulator):
    """GSW-600: accepts torque/speed commands, reports speed, torque and current."""

    kind = "gsw600"

    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)  # type: ignore[arg-type]
        self._cmd_rx = Receiver(self.name, self._decode_command, self.rejects)
        self.command = WheelCommand(t_ns=0, wheel_id=self.index, mode=WheelMode.IDLE,
                                    torque_Nm=0.0, speed_rpm=0.0)
        self.commands_received = 0

    def _decode_command(self, data: bytes) -> tuple[WheelCommand, int]:
        return gsw600.decode_command(data, wheel_id=self.index)

    def _on_packet(self, payload: bytes, port: int, t_ns: int) -> None:
        if port != gsw600.PORT:
            self.rejects.count(self.name, "port")
            return
        try:
            gsw600.decode_request(payload)
        except DecodeError:
            cmd = self._cmd_rx(payload)
            if cmd is not None:
                self.command = cmd
                self.commands_received += 1
            return
        self.pending_requests += 1

    def _reply(self, truth: TruthOutput) -> None:
        i = self.index - 1
        torque = float(truth.wheel_torque_Nm[i])
        msg = WheelSample(t_ns=truth.t_ns, wheel_id=self.index,
                          speed_rpm=float(truth.wheel_speed_rpm[i]), torque_Nm=torque,
                          current_A=min(abs(torque) / 0.01, 3.0), status=0)
        self.port.send(gsw600.encode_sample(msg, self._next_seq()), gsw600.PORT)


class GpsEmulator(DeviceEmulator):
    """OEM719: streams BESTXYZB at its log rate; 1.5 m (1σ) position noise."""

    kind = "oem719"
    sigma_r_m = 4.5 / 3
    sigma_v_mps = 0.03

    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)  # type: ignore[arg-type]
        self._ts = frames.TimeScales(self.epoch_utc)
        self._gps_ms0 = gps_ms_at(self.epoch_utc)
        self._period_ns = self.port.device.period_ns
        self._next_ns = 0

    def _on_packet(self, payload: bytes, port: int, t_ns: int) -> None:
        self.rejects.count(self.name, "command")  # the log is streamed; nothing to ask

    def serve(self, truth: TruthOutput) -> None:
        if truth.t_ns < self._next_ns:
            return
        self._next_ns = truth.t_ns + self._period_ns
        C = self._ts.C_ECI2ECEF(truth.t_ns)
        r = frames.r_ECI_to_ECEF(truth.r_ECI_m, C) + self.rng.normal(0.0, self.sigma_r_m, 3)
        v = frames.v_ECI_to_ECEF(truth.r_ECI_m, truth.v_ECI_mps, C) + self.rng.normal(
            0.0, self.sigma_v_mps, 3)
        gps_ms = self._gps_ms0 + truth.t_ns // 1_000_000
        msg = GpsSample(t_ns=truth.t_ns, r_ECEF_m=(float(r[0]), float(r[1]), float(r[2])),
                        v_ECEF_mps=(float(v[0]), float(v[1]), float(v[2])),
                        gps_week=gps_ms // oem719.MS_PER_WEEK,
                        gps_ms=gps_ms % oem719.MS_PER_WEEK, valid=True, sigma_r_m=self.sigma_r_m)
        try:
            self.port.send(oem719.encode_bestxyz(msg, sigma_v_mps=self.sigma_v_mps), 0)
        except EncodeError:
            self.rejects.count(f"{self.name}.tx", "range")
            return
        self.frames_served += 1

    def _reply(self, truth: TruthOutput) -> None:  # pragma: no cover - streamed device
        pass


EMULATORS: dict[str, type[DeviceEmulator]] = {
    e.kind: e for e in (GyroEmulator, StarTrackerEmulator, WheelEmulator, GpsEmulator)
}
