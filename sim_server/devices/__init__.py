"""Emulated devices: the simulator's side of every device port.

Each emulator answers the flight software the way the real part would, over
the link the harness gives it, through the same codec module the driver uses:
polled sensors reply to a GET with a sample of the truth taken *at the tick
that follows the request* (so the FSW sees a one-tick transport delay, as on
hardware); actuators accept commands and report their state; the GPS streams
its log at its rate.

Sensor errors follow docs/model.md section 1 (3σ figures; σ is a third of them),
drawn from one seeded generator per device so a run is reproducible
(:mod:`sim_server.devices.errors`). Mounted sensors (star trackers, sun
sensors, magnetometer) report in their sensor frame S, ``v_S =
rotate(q_B2S, v_B)`` with ``q_B2S`` from the harness; the FSW undoes it.

Each emulator hands every sample it serves (and every command it accepts) to
``monitor`` (the simulator publishes them on ``vleo/sim/dev/<device>``).

Faults (docs/faults.md, "Where each layer applies it"): with ``faults`` set, every
reply goes through :meth:`DeviceEmulator._deliver`: ``apply_sensor`` on the sample
(after the noise draws, so a faulted run keeps the nominal noise sequence; ``None``:
the device stays silent), then ``sensor_frame_bytes`` on the codec's output. Every
noise σ is multiplied by :meth:`DeviceEmulator.noise_k`: the run's ``noise_scale``
times ``noise_factor`` of the active ``sensor_noise_scale`` faults.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from datetime import datetime
from typing import Any, ClassVar

import numpy as np

from drivers.codecs import fss, gst600, gsw600, m315, mpu3300, oem719, ppu, twinkle
from drivers.codecs.common import Receiver
from drivers.devices import TWINKLE_PORT, UART_PORT, gps_ms_at
from drivers.errors import DecodeError, EncodeError, RejectCounters
from drivers.links import DevicePort
from icd import faults as icd_faults
from sim_server.devices import errors
from sim_server.faults import (
    FaultState,
    apply_dipole,
    apply_sensor,
    noise_factor,
    ppu_limits,
    sensor_frame_bytes,
)
from sim_server.truth import TruthOutput
from vleo_hil.devices import (
    M315_SIGMA_T,
    MPU3300_BIAS_TAU_s,
    MPU3300_SIGMA_BIAS_DRIFT_radps2,
    MPU3300_SIGMA_RATE_radps,
    OEM719_SIGMA_R_m,
    wheel_column,
)
from vleo_hil.gnc import frames, quat
from vleo_hil.messages import (
    GpsSample,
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
        self.frames_silenced = 0  # replies a fault kept from the wire
        self._seq = 0
        self.q_B2S = np.asarray(port.device.q_B2S, dtype=float)
        self.monitor: Callable[[Message], None] | None = None
        #: the run's fault state (None: no faults) and the factor on every noise σ
        self.faults: FaultState | None = None
        self.noise_scale = 1.0

    def noise_k(self, t_ns: int) -> float:
        """Factor on the noise σ at ``t_ns``: ``noise_scale`` × active noise faults."""
        if self.faults is None:
            return self.noise_scale
        return self.noise_scale * noise_factor(self.faults, self.name, t_ns)

    def _deliver(self, msg: Message, encode: Callable[[Any, int], bytes], port: int,
                 t_ns: int) -> bool:
        """Send one sample through the sensor faults; False: the device stayed silent."""
        if self.faults is not None:
            faulted = apply_sensor(self.faults, self.name, t_ns, msg)
            if faulted is None:
                return False
            msg = faulted
        raw = encode(msg, self._next_seq())
        if self.faults is not None:
            raw = sensor_frame_bytes(self.faults, self.name, t_ns, raw)
        self.port.send(raw, port)
        self._emit(msg)
        return True

    def _emit(self, msg: Message) -> None:
        if self.monitor is not None:
            self.monitor(msg)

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
            if self._reply(truth):
                self.frames_served += 1
            else:
                self.frames_silenced += 1

    def _reply(self, truth: TruthOutput) -> bool:
        """Answer one request; False if nothing was sent (a silenced device)."""
        raise NotImplementedError


class GyroEmulator(DeviceEmulator):
    """MPU-3300: ω_B + b + white noise; b a first-order Gauss-Markov (OU) process."""

    kind = "mpu3300"
    sigma_rate_radps = MPU3300_SIGMA_RATE_radps  # docs/model.md: rate noise 3σ 0.15 deg/s
    bias = errors.GaussMarkovParams(sigma_drift=MPU3300_SIGMA_BIAS_DRIFT_radps2,
                                    tau_s=MPU3300_BIAS_TAU_s)

    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)  # type: ignore[arg-type]
        self._rx = Receiver(self.name, self._decode_request, self.rejects, seq_bits=None)
        # start in the stationary distribution of the Gauss-Markov bias
        self.bias_radps = self.rng.normal(0.0, self.bias.sigma_stationary, 3)
        self._last_ns: int | None = None
        self._counter = 0

    def _decode_request(self, data: bytes) -> tuple[tuple[str, ...], int]:
        return mpu3300.decode_request(data), 0

    def _on_packet(self, payload: bytes, port: int, t_ns: int) -> None:
        if port != mpu3300.PORT:
            self.rejects.count(self.name, "port")
        elif self._rx(payload) is not None:
            self.pending_requests += 1

    def _reply(self, truth: TruthOutput) -> bool:
        k = self.noise_k(truth.t_ns)
        if self._last_ns is not None:
            dt = (truth.t_ns - self._last_ns) / 1e9
            if dt > 0:
                # the run's noise_scale scales the bias drift too; a sensor_noise_scale
                # fault only the white noise (the bias after the fault stays nominal)
                ks = self.noise_scale
                gm = self.bias if ks == 1.0 else errors.GaussMarkovParams(
                    sigma_drift=self.bias.sigma_drift * ks, tau_s=self.bias.tau_s)
                self.bias_radps = errors.gauss_markov_step(self.bias_radps, dt, gm, self.rng)
        self._last_ns = truth.t_ns
        w = truth.omega_BN_B_radps + self.bias_radps + self.rng.normal(
            0.0, self.sigma_rate_radps * k, 3)
        w = np.clip(w, -450 * DEG, 450 * DEG)
        self._counter = (self._counter + 1) & 0xFFFFFFFF
        msg = GyroSample(t_ns=truth.t_ns, omega_B_radps=(float(w[0]), float(w[1]), float(w[2])),
                         temperature_C=20.0, counter=self._counter)
        return self._deliver(msg, mpu3300.encode_sample, mpu3300.PORT, truth.t_ns)


class StarTrackerEmulator(DeviceEmulator):
    """arcsec Twinkle: q_ECI2S of its mounted sensor frame, noise, Sun/Earth exclusion.

    Inside the Sun or Earth exclusion cone, and at random with ``p_invalid``,
    the frame is sent with ``valid = 0``, no stars and the identity quaternion.
    """

    kind = "twinkle"
    model = errors.StarTrackerErrors()
    stars_when_valid = 12

    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)  # type: ignore[arg-type]
        self._rx = Receiver(self.name, self._decode_request, self.rejects)
        self._sigma = np.array([self.model.sigma_cross_rad, self.model.sigma_cross_rad,
                                self.model.sigma_roll_rad])
        self._boresight_B = quat.rotate(quat.conjugate(self.q_B2S), np.array([0.0, 0.0, 1.0]))
        self.invalid: dict[str, int] = {"sun": 0, "earth": 0, "random": 0}

    def _decode_request(self, data: bytes) -> tuple[int, int]:
        tracker, seq = twinkle.decode_request(data, tracker_id=self.index)
        return tracker, seq

    def _on_packet(self, payload: bytes, port: int, t_ns: int) -> None:
        if port not in (TWINKLE_PORT, UART_PORT):
            self.rejects.count(self.name, "port")
        elif self._rx(payload) is not None:
            self.pending_requests += 1

    def _reply(self, truth: TruthOutput) -> bool:
        boresight_ECI = quat.rotate(quat.conjugate(truth.q_ECI2B), self._boresight_B)
        why = errors.star_tracker_blinded(boresight_ECI, truth.r_ECI_m, truth.r_sun_ECI_m,
                                          self.model)
        # one uniform draw per frame whatever the outcome, so the noise stream stays aligned
        if self.rng.random() < self.model.p_invalid and why is None:
            why = "random"
        if why is None:
            q_true = quat.multiply(truth.q_ECI2B, self.q_B2S)  # q_ECI2S = q_ECI2B ∘ q_B2S
            q = errors.noisy_attitude(q_true, self._sigma * self.noise_k(truth.t_ns), self.rng)
            q_t = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
            valid, stars = True, self.stars_when_valid
        else:
            self.invalid[why] += 1
            q_t, valid, stars = (1.0, 0.0, 0.0, 0.0), False, 0
        msg = StarTrackerSample(t_ns=truth.t_ns, tracker_id=self.index, q_ECI2S=q_t,
                                valid=valid, star_count=stars)
        return self._deliver(msg, twinkle.encode_solution, TWINKLE_PORT, truth.t_ns)


class WheelEmulator(DeviceEmulator):
    """GSW-600: accepts torque/speed commands, reports speed, torque and current.

    The reported speed is quantised to the encoder resolution ``speed_quantum_rpm``.
    """

    kind = "gsw600"
    speed_quantum_rpm = 0.1
    TM_MAX_TORQUE_NM = gsw600.TM_MAX_TORQUE_NM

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
                self._emit(cmd)
            return
        self.pending_requests += 1

    def _reply(self, truth: TruthOutput) -> bool:
        i = wheel_column(self.index)
        # the telemetry field holds ±3 mN m: a seized bearing's torque is reported clipped
        torque = min(max(float(truth.wheel_torque_Nm[i]), -self.TM_MAX_TORQUE_NM),
                     self.TM_MAX_TORQUE_NM)
        speed = errors.quantise(float(truth.wheel_speed_rpm[i]), self.speed_quantum_rpm)
        msg = WheelSample(t_ns=truth.t_ns, wheel_id=self.index, speed_rpm=speed,
                          torque_Nm=torque, current_A=min(abs(torque) / 0.01, 3.0), status=0)
        return self._deliver(msg, gsw600.encode_sample, gsw600.PORT, truth.t_ns)


class GpsEmulator(DeviceEmulator):
    """OEM719: streams BESTXYZB at its log rate; 1.5 m (1σ) position noise."""

    kind = "oem719"
    sigma_r_m = OEM719_SIGMA_R_m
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
        k = self.noise_k(truth.t_ns)
        r = frames.r_ECI_to_ECEF(truth.r_ECI_m, C) + self.rng.normal(0.0, self.sigma_r_m * k, 3)
        v = frames.v_ECI_to_ECEF(truth.r_ECI_m, truth.v_ECI_mps, C) + self.rng.normal(
            0.0, self.sigma_v_mps * k, 3)
        gps_ms = self._gps_ms0 + truth.t_ns // 1_000_000
        msg = GpsSample(t_ns=truth.t_ns, r_ECEF_m=(float(r[0]), float(r[1]), float(r[2])),
                        v_ECEF_mps=(float(v[0]), float(v[1]), float(v[2])),
                        gps_week=gps_ms // oem719.MS_PER_WEEK,
                        gps_ms=gps_ms % oem719.MS_PER_WEEK, valid=True, sigma_r_m=self.sigma_r_m)
        try:
            sent = self._deliver(
                msg, lambda m, seq: oem719.encode_bestxyz(m, sigma_v_mps=self.sigma_v_mps), 0,
                truth.t_ns)
        except EncodeError:
            self.rejects.count(f"{self.name}.tx", "range")
            return
        if sent:
            self.frames_served += 1
        else:
            self.frames_silenced += 1

    def _reply(self, truth: TruthOutput) -> bool:  # pragma: no cover - streamed device
        return False


class _RparamEmulator(DeviceEmulator):
    """A GomSpace-style node: GET of its telemetry table, optional SET of a command table."""

    codec: ClassVar[Any]

    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)  # type: ignore[arg-type]
        self._get_rx = Receiver(self.name, self._decode_get, self.rejects, seq_bits=None)
        self._cmd_rx = Receiver(self.name, self._decode_command, self.rejects)

    def _decode_get(self, data: bytes) -> tuple[tuple[str, ...], int]:
        return self.codec.decode_request(data), 0

    def _decode_command(self, data: bytes) -> tuple[Message, int]:
        raise DecodeError("command", f"{self.name}: takes no commands")

    def _accept(self, cmd: Message) -> None:
        raise NotImplementedError

    def _on_packet(self, payload: bytes, port: int, t_ns: int) -> None:
        if port != self.codec.PORT:
            self.rejects.count(self.name, "port")
            return
        if len(payload) >= 1 and payload[0] == 0x00:  # rparam GET
            if self._get_rx(payload) is not None:
                self.pending_requests += 1
            return
        cmd = self._cmd_rx(payload)
        if cmd is not None:
            self._accept(cmd)
            self._emit(cmd)


class SunSensorEmulator(_RparamEmulator):
    """NanoSense FSS: Sun vector in its sensor frame; field of view and eclipse validity."""

    kind = "fss"
    codec: ClassVar[Any] = fss
    model = errors.SunSensorErrors()

    def _reply(self, truth: TruthOutput) -> bool:
        sun_ECI = np.asarray(truth.r_sun_ECI_m) - np.asarray(truth.r_ECI_m)
        sun_S = quat.rotate(self.q_B2S, quat.rotate(truth.q_ECI2B, sun_ECI))
        k = self.noise_k(truth.t_ns)
        model = self.model if k == 1.0 else dataclasses.replace(
            self.model, sigma_rad=self.model.sigma_rad * k)
        s, valid = errors.sun_sensor_reading(sun_S, float(truth.eclipse_factor), model,
                                             self.rng)
        msg = SunSensorSample(t_ns=truth.t_ns, sensor_id=self.index,
                              sun_S=(float(s[0]), float(s[1]), float(s[2])), valid=valid)
        return self._deliver(msg, fss.encode_sample, fss.PORT, truth.t_ns)


class MagnetometerEmulator(_RparamEmulator):
    """NanoSense M315: the field in its sensor frame + white noise (5e-9 T 3σ)."""

    kind = "m315"
    codec: ClassVar[Any] = m315
    sigma_T = M315_SIGMA_T

    def _reply(self, truth: TruthOutput) -> bool:
        B_S = errors.magnetometer_reading(quat.rotate(self.q_B2S, truth.B_B_T),
                                          self.sigma_T * self.noise_k(truth.t_ns), self.rng)
        B_S = np.clip(B_S, -m315.MAX_FIELD_T, m315.MAX_FIELD_T)
        msg = MagnetometerSample(t_ns=truth.t_ns, B_S_T=(float(B_S[0]), float(B_S[1]),
                                                         float(B_S[2])),
                                 temperature_C=20.0, status=0)
        return self._deliver(msg, m315.encode_sample, m315.PORT, truth.t_ns)


class MagnetorquerEmulator(_RparamEmulator):
    """NanoTorque GST-600: holds the commanded dipole (clipped to ±0.3 A m², (49))."""

    kind = "gst600"
    codec: ClassVar[Any] = gst600
    STATUS_SATURATED = 0x01

    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)
        self.dipole_B_Am2 = np.zeros(3)
        self.commands_received = 0

    def _decode_command(self, data: bytes) -> tuple[Message, int]:
        return gst600.decode_command(data)

    def _accept(self, cmd: Message) -> None:
        assert isinstance(cmd, MagnetorquerCommand)
        self.dipole_B_Am2 = np.clip(np.asarray(cmd.dipole_B_Am2), -gst600.MAX_DIPOLE_AM2,
                                    gst600.MAX_DIPOLE_AM2)
        self.commands_received += 1

    def produced_dipole_B_Am2(self, t_ns: int) -> tuple[float, float, float]:
        """The dipole the rods produce [A m²]: the command with open axes at zero."""
        d = self.dipole_B_Am2
        if self.faults is None:
            return (float(d[0]), float(d[1]), float(d[2]))
        return apply_dipole(self.faults, self.name, t_ns, (float(d[0]), float(d[1]), float(d[2])))

    def _reply(self, truth: TruthOutput) -> bool:
        d = np.asarray(truth.dipole_B_Am2, dtype=float)
        sat = bool(np.any(np.abs(d) >= gst600.MAX_DIPOLE_AM2 - 1e-12))
        msg = MagnetorquerStatus(t_ns=truth.t_ns, dipole_B_Am2=(float(d[0]), float(d[1]),
                                                                float(d[2])),
                                 status=self.STATUS_SATURATED if sat else 0)
        return self._deliver(msg, gst600.encode_status, gst600.PORT, truth.t_ns)


class PpuEmulator(_RparamEmulator):
    """Thruster PPU: voltage set-point and enable to the truth's ABEP; its telemetry back.

    Fault flags: bit 0 set-point outside the 1000-3000 V envelope (the truth
    clamps it), bit 1 enabled but no intake flow, bit 2 a telemetry value beyond
    its field (reported clipped), bit 3 ABEP power above the solar-array power.
    """

    kind = "ppu"
    codec: ClassVar[Any] = ppu
    FAULT_SETPOINT_CLAMPED = icd_faults.PPU_FLAG_SETPOINT_CLAMPED
    FAULT_NO_FLOW = icd_faults.PPU_FLAG_NO_FLOW
    FAULT_TM_OVERRANGE = icd_faults.PPU_FLAG_TM_OVERRANGE
    FAULT_POWER_OVER_SA = icd_faults.PPU_FLAG_POWER_OVER_SA
    V_MIN, V_MAX = 1000.0, 3000.0

    def __init__(self, *a: object, **k: object) -> None:
        super().__init__(*a, **k)
        self.setpoint_V = 1500.0
        self.enable = False
        self.commands_received = 0

    def _decode_command(self, data: bytes) -> tuple[Message, int]:
        return ppu.decode_command(data)

    def _accept(self, cmd: Message) -> None:
        assert isinstance(cmd, PpuCommand)
        self.setpoint_V = cmd.voltage_setpoint_V
        self.enable = cmd.enable
        self.commands_received += 1

    def limits(self, t_ns: int) -> Any:
        """:class:`sim_server.faults.PpuState` for the held set-point and enable."""
        return ppu_limits(self.faults if self.faults is not None else _NO_FAULTS, self.name,
                          t_ns, self.setpoint_V, self.enable)

    def _reply(self, truth: TruthOutput) -> bool:
        pl = self.limits(truth.t_ns)
        faults = pl.fault_flags
        on = bool(truth.thruster_on)
        if self.enable and not self.V_MIN <= self.setpoint_V <= self.V_MAX:
            faults |= self.FAULT_SETPOINT_CLAMPED
        if self.enable and truth.mdot_thr_kgps <= 0.0:
            faults |= self.FAULT_NO_FLOW
        v = float(truth.thruster_voltage_V) if on else 0.0
        p = float(truth.abep_power_W) if on else 0.0
        if on and p > truth.P_SA_W:
            faults |= self.FAULT_POWER_OVER_SA
        i_beam = p / v if v > 0 else 0.0
        lim = {"voltage_V": 3500.0, "beam_current_A": 0.6, "power_W": 600.0}
        vals = {"voltage_V": v, "beam_current_A": i_beam, "power_W": p}
        for key, hi in lim.items():
            if vals[key] > hi:
                vals[key] = hi
                faults |= self.FAULT_TM_OVERRANGE
        msg = PpuTelemetry(t_ns=truth.t_ns, voltage_V=vals["voltage_V"],
                           beam_current_A=vals["beam_current_A"], power_W=vals["power_W"],
                           enabled=pl.enabled if pl.fault_flags else on,
                           fault_flags=faults)
        return self._deliver(msg, ppu.encode_telemetry, ppu.PORT, truth.t_ns)


_NO_FAULTS = FaultState()

EMULATORS: dict[str, type[DeviceEmulator]] = {
    e.kind: e for e in (GyroEmulator, StarTrackerEmulator, WheelEmulator, GpsEmulator,
                        SunSensorEmulator, MagnetometerEmulator, MagnetorquerEmulator,
                        PpuEmulator)
}
