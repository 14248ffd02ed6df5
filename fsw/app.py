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

import math
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fsw.comms.link import LinkConfig, SpacecraftLink
from fsw.control.actuators import allocate_wheels
from fsw.control.attitude import TUNED, attitude_torque
from fsw.device_io import DeviceIO, SensorSnapshot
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
    Mode,
    OrbitEstimate,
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


def placeholder_gnc(
    inputs: SensorSnapshot, time_scales: frames.TimeScales, t_ns: int,
) -> tuple[np.ndarray | None, AttitudeEstimate | None, OrbitEstimate | None]:
    """Spine GNC step (pure): wheel torques [N m] from the latest samples.

    Returns (hdot per wheel or None when the inputs are incomplete, the attitude
    estimate, the orbit estimate).
    """
    stars = [s for s in inputs.star.values() if s.valid]
    if inputs.gyro is None or not stars or inputs.gps is None or not inputs.gps.valid:
        return None, None, None
    star = max(stars, key=lambda s: s.t_ns)
    C = time_scales.C_ECI2ECEF(inputs.gps.t_ns)
    r_ecef = np.asarray(inputs.gps.r_ECEF_m)
    r = frames.r_ECEF_to_ECI(r_ecef, C)
    v = frames.v_ECEF_to_ECI(r_ecef, np.asarray(inputs.gps.v_ECEF_mps), C)
    # Propagate the GPS fix to now with constant velocity (placeholder).
    dt = (t_ns - inputs.gps.t_ns) / NS_PER_S
    r = r + v * dt
    q_ECI2B = quat.normalize(np.asarray(star.q_ECI2S))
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
        self.session = shared_session(settings)
        self.io = DeviceIO(harness, settings, options.record)
        self.time_scales = frames.TimeScales(harness.epoch_utc)
        self.mode = Mode.SAFE
        self.cycles = 0
        self.cycle_ns: list[int] = []
        self._transport: FollowerTransport | None = None
        self.clock: Clock
        if options.lockstep:
            self.clock, self._transport = make_follower_clock(
                self.session, self.io.tx_counts, self._rx_barrier, options.tick_timeout_s,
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

    def _rx_barrier(self, counts: dict[str, int]) -> None:
        now = self.clock.now_ns() if self.cycles else 0
        self.io.wait_rx(counts, now, self.options.tick_timeout_s)

    # ------------------------------------------------------------------ rate groups
    def io_group(self, t_ns: int) -> None:
        self.io.receive(t_ns)
        self.io.poll_due(t_ns)

    def gnc_group(self, t_ns: int) -> None:
        hdot, att, orb = placeholder_gnc(self.io.sensors, self.time_scales, t_ns)
        self._last_attitude, self._last_orbit = att, orb
        if hdot is None:
            self.mode = Mode.SAFE
            hdot = np.zeros(4)
        else:
            self.mode = Mode.NOMINAL
        self.io.command_wheel_torques(t_ns, [float(x) for x in hdot])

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
            device_ok=self.io.health(t_ns, self._tick_ns),
            rejected_frames=self.io.rejects.total))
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
                        self.io.receive(self.clock.now_ns())  # frames of the final tick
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
            self.io.flush()  # real time: the cycle's frames leave now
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
            frames_tx=self.io.tx_counts(), frames_rx=self.io.rx_counts(),
            accepted=self.io.accepted(), rejected=dict(self.io.rejects.as_pairs()),
            commands_sent=self.io.commands_sent, command_digest=self.io.command_digest,
            cycle_p50_us=p50, cycle_p99_us=p99,
            link=self.link.stats if self.link is not None else {},
        )

    def close(self) -> None:
        if self.link is not None:
            self.link.close()
        self.io.close()
        if self._transport is not None:
            self._transport.close()


__all__ = ["FlightSoftware", "FswOptions", "FswSummary", "placeholder_gnc"]
