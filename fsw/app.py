"""The flight-software process: drivers, executive, GNC, link to the ground.

It sees the world only through :mod:`drivers` (device drivers on the
harness's buses) and :mod:`fsw.comms` (the MAVLink link), and it takes time
only from its clock: the lockstep clock in HIL, the real-time clock on an OBC
prototype. Nothing here imports the simulator.

The executive calls rate groups in a fixed order at fixed rates:

* ``io`` (every tick, ``fsw.rate_Hz``): read every link, decode every device,
  send the polls that are due;
* ``gnc`` (``fsw.control_rate_Hz``): attitude determination and control,
  wheel commands;
* ``telemetry`` (1 Hz): HEARTBEAT, attitude, orbit and status to the ground.

The GNC step here is the spine's placeholder (star-tracker attitude, gyro
rate, GPS orbit, PD law (42) with the tuned preset, pyramid allocation (44));
the navigation filter and mode logic of issue 6 replace it without changing
the wiring.
"""

from __future__ import annotations

import hashlib
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers.devices import (
    DeviceDriver,
    GpsDriver,
    GyroDriver,
    StarTrackerDriver,
    WheelDriver,
    make_driver,
)
from drivers.errors import RejectCounters
from drivers.links import Link, open_links
from fsw.comms.link import LinkConfig, SpacecraftLink
from fsw.control.actuators import allocate_wheels
from fsw.control.attitude import TUNED, attitude_torque
from vleo_hil.clock import (
    NS_PER_S,
    Clock,
    LockstepClock,
    RealTimeClock,
    StopRequested,
    WallTimer,
)
from vleo_hil.gnc import frames, orbit, quat
from vleo_hil.harness import Harness
from vleo_hil.lockstep import FollowerTransport, make_follower_clock
from vleo_hil.messages import (
    AttitudeEstimate,
    FswStatus,
    GpsSample,
    GyroSample,
    Message,
    Mode,
    OrbitEstimate,
    StarTrackerSample,
    WheelCommand,
    WheelMode,
    WheelSample,
    encode,
)
from vleo_hil.zenoh_session import ZenohSettings, shared_session

WHEEL_INERTIA_kgm2 = 3e-5
RPM_TO_RADPS = 2.0 * math.pi / 60.0


@dataclass(frozen=True, slots=True)
class FswOptions:
    """How the flight software runs.

    :param lockstep: follow the simulator's clock (HIL); else the real-time clock.
    :param speed: real-time factor when not in lockstep (1.0 on an OBC).
    :param duration_s: stop after this much flight time (None: until stopped).
    :param ground: send telemetry to / take commands from the ground link.
    :param record: write every actuator command (one JSON line each) to this file.
    """

    lockstep: bool = True
    speed: float = 1.0
    duration_s: float | None = None
    ground: bool = True
    key_file: Path | None = None
    record: Path | None = None
    tick_timeout_s: float = 30.0


@dataclass
class FswSummary:
    flight_time_s: float = 0.0
    cycles: int = 0
    overruns: int = 0
    mode: str = "BOOT"
    frames_tx: dict[str, int] = field(default_factory=dict)
    frames_rx: dict[str, int] = field(default_factory=dict)
    accepted: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    commands_sent: int = 0
    command_digest: str = ""
    cycle_p50_us: float = 0.0
    cycle_p99_us: float = 0.0
    link: dict[str, int] = field(default_factory=dict)


@dataclass
class GncInputs:
    """The latest sample of each sensor, as decoded by the drivers."""

    gyro: GyroSample | None = None
    star: StarTrackerSample | None = None
    gps: GpsSample | None = None
    wheels: dict[int, WheelSample] = field(default_factory=dict)


def placeholder_gnc(
    inputs: GncInputs, time_scales: frames.TimeScales, t_ns: int,
) -> tuple[np.ndarray | None, AttitudeEstimate | None, OrbitEstimate | None]:
    """Spine GNC step (pure): wheel torques [N m] from the latest samples.

    Returns (hdot per wheel or None when the inputs are incomplete, the attitude
    estimate, the orbit estimate).
    """
    if inputs.gyro is None or inputs.star is None or inputs.gps is None \
            or not inputs.star.valid or not inputs.gps.valid:
        return None, None, None
    C = time_scales.C_ECI2ECEF(inputs.gps.t_ns)
    r_ecef = np.asarray(inputs.gps.r_ECEF_m)
    r = frames.r_ECEF_to_ECI(r_ecef, C)
    v = frames.v_ECEF_to_ECI(r_ecef, np.asarray(inputs.gps.v_ECEF_mps), C)
    # Propagate the GPS fix to now with constant velocity (placeholder).
    dt = (t_ns - inputs.gps.t_ns) / NS_PER_S
    r = r + v * dt
    q_ECI2B = quat.normalize(np.asarray(inputs.star.q_ECI2S))
    w_BN = np.asarray(inputs.gyro.omega_B_radps)
    q_err, w_BV = orbit.attitude_error(q_ECI2B, w_BN, r, v)
    h = np.zeros(4)
    for i, s in inputs.wheels.items():
        h[i - 1] = WHEEL_INERTIA_kgm2 * s.speed_rpm * RPM_TO_RADPS
    tau = attitude_torque(q_err, w_BV, w_BN, h, TUNED)
    alloc = allocate_wheels(tau, h_RW_Nms=h)
    el = orbit.elements_from_state(r, v)

    def t3(a: np.ndarray) -> tuple[float, float, float]:
        return (float(a[0]), float(a[1]), float(a[2]))

    def t4(a: np.ndarray) -> tuple[float, float, float, float]:
        return (float(a[0]), float(a[1]), float(a[2]), float(a[3]))

    att = AttitudeEstimate(t_ns=t_ns, q_ECI2B=t4(q_ECI2B), omega_BN_B_radps=t3(w_BN),
                           q_VNB2B=t4(quat.normalize(q_err)))
    orb = OrbitEstimate(t_ns=t_ns, r_ECI_m=t3(r), v_ECI_mps=t3(v), a_m=el.a_m, e=el.e)
    return alloc.hdot_Nm, att, orb


class FlightSoftware:
    """The FSW's state between cycles (see module docstring)."""

    def __init__(self, harness: Harness, settings: ZenohSettings, options: FswOptions,
                 link_config: LinkConfig | None = None,
                 stop: threading.Event | None = None) -> None:
        self.harness = harness
        self.stop = stop or threading.Event()
        self.options = options
        self.rejects = RejectCounters()
        self.session = shared_session(settings)
        self.links: dict[str, Link] = open_links(harness, "fsw", settings, self.rejects)
        self.drivers: list[DeviceDriver] = []
        kinds_seen: dict[str, int] = {}
        for dev in harness.devices.values():
            kinds_seen[dev.kind] = kinds_seen.get(dev.kind, 0) + 1
            self.drivers.append(make_driver(dev.kind, self.links[dev.bus].port(dev), self.rejects,
                                            kinds_seen[dev.kind], harness.epoch_utc))
        self.wheels = [d for d in self.drivers if isinstance(d, WheelDriver)]
        self.time_scales = frames.TimeScales(harness.epoch_utc)
        self.inputs = GncInputs()
        self.mode = Mode.SAFE
        self.cycles = 0
        self.commands_sent = 0
        self._digest = hashlib.sha256()
        self._record = options.record.open("w") if options.record else None
        self.cycle_ns: list[int] = []
        self._transport: FollowerTransport | None = None
        self.clock: Clock
        if options.lockstep:
            self.clock, self._transport = make_follower_clock(
                self.session, self._tx_counts, self._rx_barrier, options.tick_timeout_s,
                self.stop)
        else:
            self.clock = RealTimeClock(speed=options.speed, stop=self.stop)
        self.link: SpacecraftLink | None = None
        if options.ground:
            cfg = link_config or LinkConfig(
                ground_addr=("127.0.0.1", harness.mavlink_port),
                listen_addr=("127.0.0.1", harness.fsw_command_port),
                key_file=options.key_file, epoch_utc=harness.epoch_utc)
            self.link = SpacecraftLink(cfg)
        self._ctrl_period_ns = round(NS_PER_S / harness.control_rate_Hz)
        self._tick_ns = round(NS_PER_S / harness.fsw_rate_Hz)
        self._last_attitude: AttitudeEstimate | None = None
        self._last_orbit: OrbitEstimate | None = None

    # ------------------------------------------------------------------ lockstep hooks
    def _tx_counts(self) -> dict[str, int]:
        return {n: link.tx_count for n, link in self.links.items()}

    def _rx_barrier(self, counts: dict[str, int]) -> None:
        now = self.clock.now_ns() if self.cycles else 0
        for name, n in counts.items():
            link = self.links.get(name)
            if link is not None:
                link.wait_rx(n, now, self.options.tick_timeout_s)

    # ------------------------------------------------------------------ rate groups
    def io_group(self, t_ns: int) -> None:
        for link in self.links.values():
            link.pump(t_ns)
        for d in self.drivers:
            for msg in d.poll():
                self._ingest(msg)
        for d in self.drivers:
            if t_ns % d.port.device.period_ns == 0:
                d.request(t_ns)

    def _drain(self, t_ns: int) -> None:
        """Decode what arrived with the final tick, so no frame is left unread."""
        for link in self.links.values():
            link.pump(t_ns)
        for d in self.drivers:
            for msg in d.poll():
                self._ingest(msg)

    def _ingest(self, msg: Message) -> None:
        if isinstance(msg, GyroSample):
            self.inputs.gyro = msg
        elif isinstance(msg, StarTrackerSample):
            self.inputs.star = msg
        elif isinstance(msg, GpsSample):
            self.inputs.gps = msg
        elif isinstance(msg, WheelSample):
            self.inputs.wheels[msg.wheel_id] = msg

    def gnc_group(self, t_ns: int) -> None:
        hdot, att, orb = placeholder_gnc(self.inputs, self.time_scales, t_ns)
        self._last_attitude, self._last_orbit = att, orb
        if hdot is None:
            self.mode = Mode.SAFE
            hdot = np.zeros(4)
        else:
            self.mode = Mode.NOMINAL
        for w in self.wheels[:4]:
            cmd = WheelCommand(t_ns=t_ns, wheel_id=w.index, mode=WheelMode.TORQUE,
                               torque_Nm=float(hdot[w.index - 1]), speed_rpm=0.0)
            if w.command(cmd):
                self.commands_sent += 1
                raw = encode(cmd)
                self._digest.update(raw)
                if self._record is not None:
                    self._record.write(raw.decode() + "\n")

    def device_health(self, t_ns: int) -> tuple[tuple[str, bool], ...]:
        """A device is healthy when it answered within three of its periods."""
        out = []
        for d in self.drivers:
            limit = 3 * d.port.device.period_ns + self._tick_ns
            ok = d.last_rx_ns is not None and t_ns - d.last_rx_ns <= limit
            out.append((d.name, ok))
        return tuple(out)

    def telemetry_group(self, t_ns: int) -> None:
        if self.link is None:
            return
        self.link.heartbeat(t_ns, self.mode)
        if self._last_attitude is not None:
            self.link.publish(self._last_attitude)
        if self._last_orbit is not None:
            self.link.publish(self._last_orbit)
        p = self.cycle_percentiles()
        self.link.publish(FswStatus(
            t_ns=t_ns, mode=self.mode, cycle_count=self.cycles,
            cycle_time_ns=int(p[1] * 1e3), overruns=self.overruns,
            device_ok=self.device_health(t_ns), rejected_frames=self.rejects.total))
        for cmd in self.link.poll_commands():
            self.link.ack(cmd, 0)

    @property
    def overruns(self) -> int:
        return self.clock.stats.overruns if isinstance(self.clock, RealTimeClock) else 0

    def cycle_percentiles(self) -> tuple[float, float]:
        if not self.cycle_ns:
            return 0.0, 0.0
        a = np.asarray(self.cycle_ns[-10000:], dtype=float) / 1e3
        return float(np.percentile(a, 50)), float(np.percentile(a, 99))

    # ------------------------------------------------------------------ executive
    def run(self) -> FswSummary:
        stop = self.stop
        end_ns = None if self.options.duration_s is None else round(
            self.options.duration_s * NS_PER_S)
        t_ns = 0
        tele_period_ns = NS_PER_S
        while not stop.is_set():
            try:
                if not self.clock.sleep_until(t_ns):
                    if isinstance(self.clock, LockstepClock) and self.clock.final:
                        self._drain(self.clock.now_ns())
                    break
            except StopRequested:
                break
            t_ns = self.clock.now_ns() if isinstance(self.clock, LockstepClock) else t_ns
            timer = WallTimer()
            self.io_group(t_ns)
            if t_ns % self._ctrl_period_ns == 0:
                self.gnc_group(t_ns)
            if t_ns % tele_period_ns == 0:
                self.telemetry_group(t_ns)
            self.cycles += 1
            if len(self.cycle_ns) < 1_000_000:
                self.cycle_ns.append(timer.elapsed_ns())
            if end_ns is not None and t_ns >= end_ns:
                break
            t_ns += self._tick_ns
        return self.summary(t_ns)

    def summary(self, t_ns: int) -> FswSummary:
        p50, p99 = self.cycle_percentiles()
        return FswSummary(
            flight_time_s=t_ns / NS_PER_S, cycles=self.cycles, overruns=self.overruns,
            mode=self.mode.name,
            frames_tx=self._tx_counts(),
            frames_rx={n: link.rx_count for n, link in self.links.items()},
            accepted={d.name: d.accepted for d in self.drivers},
            rejected=dict(self.rejects.as_pairs()),
            commands_sent=self.commands_sent, command_digest=self._digest.hexdigest(),
            cycle_p50_us=p50, cycle_p99_us=p99,
            link=self.link.stats if self.link is not None else {},
        )

    def close(self) -> None:
        if self._record is not None:
            self._record.close()
        if self.link is not None:
            self.link.close()
        for link in self.links.values():
            link.close()
        if self._transport is not None:
            self._transport.close()


__all__ = ["FlightSoftware", "FswOptions", "FswSummary", "GncInputs", "GpsDriver",
           "GyroDriver", "StarTrackerDriver", "placeholder_gnc"]
