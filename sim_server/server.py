"""The simulator process: truth model + emulated devices on the harness's buses.

One loop, one tick per ``run.step_s`` of the harness:

1. serve: every link is told the time (UART pacing releases the bytes whose
   line time has passed); every emulated device answers the requests received
   before this tick with a sample of the truth at this tick (and streaming
   devices log), and publishes it on ``vleo/sim/dev/<device>``;
2. tick: announce the time to the flight software; in lockstep, block until
   it has finished its cycle and every frame it sent has arrived;
3. handle: apply the commands of that cycle (zero-order hold over the step)
   and queue the new requests;
4. step the truth model to the next tick.

In real time the clock paces step 2 instead of the FSW's ack.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from drivers.errors import RejectCounters
from drivers.links import Link, open_links
from sim_server.devices import (
    EMULATORS,
    DeviceEmulator,
    MagnetorquerEmulator,
    PpuEmulator,
    WheelEmulator,
)
from sim_server.dynamics.flat_plate import FlatPlateAero
from sim_server.faults import (
    FaultInjector,
    FaultSchedule,
    FaultState,
    cog_shift,
    density_scale,
    ppu_limits,
    wheel_limits,
)
from sim_server.link_faults import fault_backends, fault_counts
from sim_server.params import SpacecraftParams
from sim_server.truth import (
    ActuatorCommands,
    TruthConfig,
    TruthModel,
    TruthOutput,
    WheelBearings,
)
from vleo_hil.clock import (
    NS_PER_S,
    LockstepError,
    RealTimeClock,
    StopRequested,
    WallTimer,
    host_clock_id,
    host_cpu_s,
    host_monotonic_ns,
    use_realtime_thread_switching,
)
from vleo_hil.devices import wheel_column
from vleo_hil.gnc.orbit import OrbitalElements, state_from_elements
from vleo_hil.harness import Harness
from vleo_hil.lockstep import (
    SIM_TIME_KEY,
    TIME_SYNC_REPLY_KEY,
    TIME_SYNC_REQUEST_KEY,
    LeaderTransport,
    make_leader,
)
from vleo_hil.messages import (
    Message,
    MessageError,
    SimStatus,
    SimTime,
    TimeSyncReply,
    TimeSyncRequest,
    TruthState,
    WheelMode,
    decode,
    encode,
)
from vleo_hil.zenoh_session import ZenohSettings, shared_session

TRUTH_KEY = "vleo/sim/truth/state"
STATUS_KEY = "vleo/sim/status"
DEV_KEY = "vleo/sim/dev"  # + /<device>: decoded samples and commands, for monitoring
DEG = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class SimOptions:
    """How the simulator runs.

    :param lockstep: wait for the FSW every tick (else pace to the wall clock).
    :param speed: real-time factor when not in lockstep.
    :param duration_s: simulated seconds to run (None: until stopped).
    :param fidelity: ``"full"`` (EGM2008 120x120, NRLMSISE-00, IGRF, DE421) or
        ``"fast"`` (J2, analytic Sun; for quick runs and CI).
    :param aero: ``"table"`` (free-molecular panel-method table of sim_server.aero) or
        ``"flat"`` (the flat-plate placeholder).
    :param can_log_dir: write every CAN frame to ``<dir>/<bus>.asc``.
    :param fsw_rejoin: lockstep: a flight software silent past ``fsw_timeout_s`` is not
        an error; the simulator waits for a new hello and goes on from its current tick
        (:class:`vleo_hil.lockstep.RejoiningLeader`; process faults).
    """

    lockstep: bool = True
    speed: float = 1.0
    duration_s: float | None = None
    fidelity: str = "full"
    status_period_s: float = 0.5
    fsw_timeout_s: float = 30.0
    can_log_dir: Path | None = None
    publish_devices: bool = True
    aero: str = "table"
    fsw_start_timeout_s: float = 300.0
    fsw_rejoin: bool = False
    #: real time: simulated intervals (start_s, duration_s) with no SimTime edge (the bench
    #: test of a time source that drops out: an unplugged PPS line)
    time_gaps: tuple[tuple[float, float], ...] = ()


@dataclass
class SimSummary:
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    ticks: int = 0
    overruns: int = 0
    frames_tx: dict[str, int] = field(default_factory=dict)
    frames_rx: dict[str, int] = field(default_factory=dict)
    served: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    jitter: dict[str, float] = field(default_factory=dict)
    #: per link, what its faults did: frames dropped, corrupted, delayed, babbled (both
    #: directions) and UART frames with byte errors (links with no fault hit are left out)
    bus_faults: dict[str, dict[str, int]] = field(default_factory=dict)
    faults_active: int = 0       # faults active at the last tick
    faults_total: int = 0        # faults of the run (schedule + injected)
    faults_injected: int = 0     # live requests applied (inject, clear, list)
    fault_requests_rejected: int = 0
    fsw_rejoins: int = 0         # flight software processes that joined after the first
    fsw_losses: int = 0          # times the flight software fell silent (fsw_rejoin)
    frames_silenced: dict[str, int] = field(default_factory=dict)  # replies not sent
    #: real time: SimTime edges published, busy time per tick (p50/p99 [us]) and the speed
    #: the machine could keep (step / p99 busy time)
    time_edges: int = 0
    #: real time: two-way time requests answered and rejected (not a request; docs/fsw.md
    #: "Time base")
    time_answers: int = 0
    time_requests_rejected: int = 0
    tick_busy_p50_us: float = 0.0
    tick_busy_p99_us: float = 0.0
    max_speed: float = 0.0
    cpu_s: float = 0.0

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf


@dataclass(frozen=True, eq=False)  # eq: x0 is an array
class SimSetup:
    """The scenario set-up of a run (initial conditions, epoch, environment, noise, faults).

    The spacecraft parameters still come through ``Simulator(params=...)``.

    :param x0: initial 17-element truth state (None: :func:`reference_initial_state`).
    :param epoch_utc: run epoch (None: the harness's ``run.epoch_utc``); the simulator
        replaces the harness epoch with it, so the environment and every emulator (GPS
        time) see the same instant. The FSW must be given the same harness epoch.
    :param env_settings: :class:`sim_server.environment.EnvironmentConfig` fields
        (``gravity_kind``, ``gravity_degree``, ``gravity_order``, ``sun_model``, ...),
        applied on top of the ``--fidelity`` choice.
    :param corotating: corotating atmosphere (TruthConfig and EnvironmentConfig alike).
    :param space_weather_scale: factors on F10.7 (daily and 81-day) and on Ap.
    :param noise_scale: factor on every emulator's noise σ (>= 0).
    :param faults: the timed fault schedule of the scenario's ``[[faults]]``.
    """

    x0: np.ndarray | None = None
    epoch_utc: datetime | None = None
    env_settings: dict[str, Any] = field(default_factory=dict)
    corotating: bool = True
    space_weather_scale: tuple[float, float] = (1.0, 1.0)
    noise_scale: float = 1.0
    faults: FaultSchedule | None = None

    def __post_init__(self) -> None:
        if self.x0 is not None:
            x = np.asarray(self.x0, dtype=float)
            if x.shape != (17,) or not np.all(np.isfinite(x)):
                raise ValueError(f"SimSetup.x0: expected 17 finite numbers, got shape "
                                 f"{x.shape}")
            object.__setattr__(self, "x0", x.copy())
        if self.epoch_utc is not None and (not isinstance(self.epoch_utc, datetime)
                                           or self.epoch_utc.tzinfo is None):
            raise ValueError(f"SimSetup.epoch_utc: expected a time-zone-aware datetime, "
                             f"got {self.epoch_utc!r}")
        if not isinstance(self.env_settings, dict):
            raise ValueError(f"SimSetup.env_settings: expected a dict, got "
                             f"{type(self.env_settings).__name__}")
        for bad in ("epoch_utc", "duration_s", "corotating"):
            if bad in self.env_settings:
                raise ValueError(f"SimSetup.env_settings.{bad}: set it as SimSetup.{bad} "
                                 "(or SimOptions.duration_s), not as an environment setting")
        sw = tuple(self.space_weather_scale)
        if len(sw) != 2 or not all(isinstance(k, (int, float)) and math.isfinite(k) and k > 0
                                   for k in sw):
            raise ValueError(f"SimSetup.space_weather_scale: expected two positive factors "
                             f"(F10.7, Ap), got {self.space_weather_scale!r}")
        object.__setattr__(self, "space_weather_scale", (float(sw[0]), float(sw[1])))
        k = self.noise_scale
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not (
                math.isfinite(k) and k >= 0):
            raise ValueError(f"SimSetup.noise_scale: expected a finite number >= 0, got {k!r}")
        if self.faults is not None and not isinstance(self.faults, FaultSchedule):
            raise ValueError(f"SimSetup.faults: expected a FaultSchedule, got "
                             f"{type(self.faults).__name__}")


class MatchedPublisher:
    """A monitoring publisher that encodes and puts only while a subscriber matches its key
    (Zenoh's matching status): truth and device samples cost the tick nothing when
    nobody watches, and are all there from the moment somebody does."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._pub = session.declare_publisher(key)
        status: Any = self._pub.matching_status  # MatchingStatus (the stubs say bool)
        self.matching = bool(status.matching)
        self._listener = self._pub.declare_matching_listener(self._on_matching)

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self.matching = bool(status.matching)

    def put_message(self, msg: Message) -> None:
        if self.matching:
            self._pub.put(encode(msg))

    def undeclare(self) -> None:
        with contextlib.suppress(Exception):
            self._listener.undeclare()
        self._pub.undeclare()


def reference_initial_state(params: SpacecraftParams) -> np.ndarray:
    """docs/model.md section 9: dawn-dusk SSO, a = 6621 km, i = 96.5°, RAAN 296.4°, e = 0,
    ν = 0; body aligned with ECI, at rest, wheels at 0 rpm (scenario S1)."""
    el = OrbitalElements(a_m=6_621_000.0, e=0.0, i_rad=96.5 * DEG, raan_rad=296.4 * DEG,
                         argp_rad=0.0, nu_rad=0.0, arglat_rad=0.0)
    r, v = state_from_elements(el)
    x = np.zeros(17)
    x[0:3], x[3:6] = r, v
    x[6] = 1.0
    return x


def make_environment(harness: Harness, fidelity: str, duration_s: float | None,
                     env_settings: dict[str, Any] | None = None, corotating: bool = True,
                     space_weather_scale: tuple[float, float] = (1.0, 1.0)) -> Any:
    """The environment model of the given fidelity.

    :param env_settings: further ``EnvironmentConfig`` fields, applied on top of the
        fidelity's choice (an unknown field raises ``ValueError`` naming it).
    :param space_weather_scale: factors on F10.7 and Ap (the atmosphere's indices).
    """
    import dataclasses

    from sim_server.environment import Environment, EnvironmentConfig

    if fidelity == "full":
        base: dict[str, Any] = {}
    elif fidelity == "fast":
        base = {"gravity_kind": "j2", "sun_model": "analytic"}
    else:
        raise ValueError(f"unknown fidelity {fidelity!r} (full or fast)")
    known = {f.name for f in dataclasses.fields(EnvironmentConfig)}
    for k in env_settings or {}:
        if k not in known or k in ("epoch_utc", "duration_s"):
            raise ValueError(f"env_settings.{k}: not an environment setting (have: "
                             f"{', '.join(sorted(known - {'epoch_utc', 'duration_s'}))})")
    base.update(env_settings or {})
    base["corotating"] = bool(corotating)
    env = Environment(EnvironmentConfig(epoch_utc=harness.epoch_utc,
                                        duration_s=duration_s or 0.0, **base))
    if tuple(space_weather_scale) != (1.0, 1.0) and env.atmosphere is not None:
        from sim_server.environment.spaceweather import ScaledSpaceWeather

        env.atmosphere.space_weather = ScaledSpaceWeather(
            env.atmosphere.space_weather, *space_weather_scale)
    return env


class Simulator:
    """The simulator's state between ticks (see module docstring)."""

    def __init__(self, harness: Harness, settings: ZenohSettings, options: SimOptions,
                 params: SpacecraftParams | None = None,
                 stop: threading.Event | None = None, setup: SimSetup | None = None) -> None:
        self.setup = setup if setup is not None else SimSetup()
        if self.setup.epoch_utc is not None:
            harness = harness.with_overrides(epoch_utc=self.setup.epoch_utc)
        self.harness = harness
        self.stop = stop or threading.Event()
        self.options = options
        self.params = params or SpacecraftParams()
        self.rejects = RejectCounters()
        self.session = shared_session(settings)
        schedule = self.setup.faults if self.setup.faults is not None else FaultSchedule()
        schedule.check_targets(harness)  # FaultError (a ValueError) naming the fault
        #: the run's faults: schedule + live injection; the hooks read it every tick
        self.faults = FaultState.from_schedule(schedule, seed=harness.seed)
        # the simulator's side of every bus, with its bus and line faults (the drivers'
        # links carry none: they run on the OBC)
        self.links: dict[str, Link] = open_links(
            harness, "device", settings, self.rejects, can_log_dir=options.can_log_dir,
            backends=fault_backends(self.faults, harness.step_ns))
        for link in self.links.values():
            link.stop_event = self.stop
        seeds = np.random.SeedSequence(harness.seed)
        self.emulators: list[DeviceEmulator] = []
        for dev, child in zip(harness.devices.values(), seeds.spawn(len(harness.devices)),
                              strict=True):
            if dev.kind not in EMULATORS:
                raise ValueError(f"device {dev.name}: no emulator for kind {dev.kind!r} yet "
                                 f"(have: {', '.join(sorted(EMULATORS))})")
            port = self.links[dev.bus].port(dev)
            em = EMULATORS[dev.kind](
                port, self.rejects, dev.index, np.random.default_rng(child),
                harness.epoch_utc)
            em.faults = self.faults
            em.noise_scale = self.setup.noise_scale
            self.emulators.append(em)
        self.wheels = [e for e in self.emulators if isinstance(e, WheelEmulator)]
        self.magnetorquer = next((e for e in self.emulators
                                  if isinstance(e, MagnetorquerEmulator)), None)
        self.ppu = next((e for e in self.emulators if isinstance(e, PpuEmulator)), None)
        self._dev_pubs: list[MatchedPublisher] = []
        if options.publish_devices:
            for em in self.emulators:
                mp = MatchedPublisher(self.session, f"{DEV_KEY}/{em.name}")
                self._dev_pubs.append(mp)
                em.monitor = mp.put_message
        st = self.setup
        env = make_environment(harness, options.fidelity, options.duration_s,
                               st.env_settings, st.corotating, st.space_weather_scale)
        cfg = TruthConfig(corotating=st.corotating)
        aero: Any
        if options.aero == "table":
            from sim_server.aero import AeroTable

            # the panel-method table of the harness's wing layout, docs/model.md (38)-(39)
            aero = AeroTable.load(layout=harness.layout)
        elif options.aero == "flat":
            aero = FlatPlateAero(self.params.Cd_flat, layout=harness.layout)
        else:
            raise ValueError(f"unknown aero model {options.aero!r} (table or flat)")
        self.truth = TruthModel(self.params, env, aero=aero,
                                x0=(st.x0 if st.x0 is not None
                                    else reference_initial_state(self.params)), config=cfg)
        self.injector = FaultInjector(self.session, self.faults, harness)
        self._truth_pub = MatchedPublisher(self.session, TRUTH_KEY)
        self._status_pub = self.session.declare_publisher(STATUS_KEY)
        self._time_pub = self.session.declare_publisher(
            SIM_TIME_KEY, congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME, express=True)
        #: this run's time base (a restarted simulator starts a new one)
        self.time_epoch = int.from_bytes(os.urandom(4), "big") >> 1
        self._time_seq = 0
        self._host_clock = host_clock_id()
        self._rt_clock: RealTimeClock | None = None  # real time: the clock, once running
        self._time_answers = self._time_requests_rejected = 0
        if not options.lockstep:
            # the two-way time exchange: each FSW request answered with this clock
            self._sync_pub = self.session.declare_publisher(
                TIME_SYNC_REPLY_KEY, congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.REAL_TIME, express=True)
            self._sync_sub = self.session.declare_subscriber(TIME_SYNC_REQUEST_KEY,
                                                             self._on_time_request)
        self._busy_ns: list[int] = []
        self.step_ns = harness.step_ns
        self.leader = None
        self._leader_tr: LeaderTransport | None = None
        if options.lockstep:
            self.leader, self._leader_tr = make_leader(
                self.session, self._rx_barrier, options.fsw_timeout_s, self.stop,
                rejoin=options.fsw_rejoin,
                rx_counts=lambda: {n: link.rx_count for n, link in self.links.items()})

    def _rx_barrier(self, counts: dict[str, int]) -> None:
        for name, n in counts.items():
            link = self.links.get(name)
            if link is not None:
                link.wait_rx(n, self.truth.t_ns, self.options.fsw_timeout_s)

    def _tx_counts(self) -> dict[str, int]:
        """Frames sent per link, after putting every pending frame on the wire."""
        for link in self.links.values():
            link.flush()
        return {n: link.tx_count for n, link in self.links.items()}

    def _apply_truth_faults(self, t_ns: int) -> None:
        """Truth inputs of the faults active at ``t_ns`` (density factor, CoG shift); the
        truth refreshes its held aero and thrust terms when a value changes."""
        self.truth.set_density_factor(density_scale(self.faults, t_ns))
        self.truth.set_cog_shift(cog_shift(self.faults, t_ns))

    def _apply_commands(self, t_ns: int = 0) -> None:
        """The commands of the cycle at ``t_ns`` to the truth, through the actuator faults."""
        st = self.faults
        modes, torques, speeds = [0, 0, 0, 0], [0.0] * 4, [0.0] * 4
        motor_on, fric, stuck = [True] * 4, [1.0] * 4, [math.nan] * 4
        for w in self.wheels[:4]:
            i = wheel_column(w.index)
            lim = wheel_limits(st, w.name, t_ns)
            modes[i] = int(w.command.mode)
            torques[i] = (lim.clip_torque(w.command.torque_Nm)
                          if w.command.mode == WheelMode.TORQUE else 0.0)
            speeds[i] = w.command.speed_rpm if w.command.mode == WheelMode.SPEED else 0.0
            if not lim.powered:
                modes[i] = int(WheelMode.IDLE)
                motor_on[i] = False
            fric[i] = lim.friction_scale
            if lim.stuck:
                f = st.first(w.name, "wheel_stuck", t_ns)
                since_s = (t_ns - f.start_ns) / NS_PER_S if f is not None else 0.0
                stuck[i] = max(0.0, lim.stuck_ramp_s - since_s)
        self.truth.set_wheel_bearings(WheelBearings(
            (motor_on[0], motor_on[1], motor_on[2], motor_on[3]),
            (fric[0], fric[1], fric[2], fric[3]), (stuck[0], stuck[1], stuck[2], stuck[3])))
        dipole = (0.0, 0.0, 0.0)
        if self.magnetorquer is not None:
            dipole = self.magnetorquer.produced_dipole_B_Am2(t_ns)
        voltage, enable = 1500.0, False
        if self.ppu is not None:
            p = ppu_limits(st, self.ppu.name, t_ns, self.ppu.setpoint_V, self.ppu.enable)
            voltage, enable = p.voltage_V, p.thrusting
        self.truth.set_commands(ActuatorCommands(
            wheel_mode=(modes[0], modes[1], modes[2], modes[3]),
            wheel_torque_Nm=(torques[0], torques[1], torques[2], torques[3]),
            wheel_speed_rpm=(speeds[0], speeds[1], speeds[2], speeds[3]),
            dipole_B_Am2=dipole, thruster_voltage_V=voltage, thruster_enable=enable))

    def _publish_truth(self, out: TruthOutput) -> None:
        if not self._truth_pub.matching:
            return  # nobody listens: no message to build (monitoring is off the tick's path)

        def t3(a: np.ndarray) -> tuple[float, float, float]:
            return (float(a[0]), float(a[1]), float(a[2]))

        q = out.q_ECI2B
        msg = TruthState(t_ns=out.t_ns, r_ECI_m=t3(out.r_ECI_m), v_ECI_mps=t3(out.v_ECI_mps),
                         q_ECI2B=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                         omega_BN_B_radps=t3(out.omega_BN_B_radps),
                         wheel_speed_rpm=tuple(float(w) for w in out.wheel_speed_rpm))
        self._truth_pub.put_message(msg)

    def summary(self, wall: WallTimer, clock: RealTimeClock | None) -> SimSummary:
        s = SimSummary(sim_time_s=self.truth.t_ns / NS_PER_S, wall_time_s=wall.elapsed_s(),
                       cpu_s=host_cpu_s())
        s.frames_tx = self._tx_counts()
        s.frames_rx = {n: link.rx_count for n, link in self.links.items()}
        s.served = {e.name: e.frames_served for e in self.emulators}
        s.rejected = dict(self.rejects.as_pairs())
        if self._leader_tr is not None:  # malformed acks, by reason
            s.rejected.update((f"lockstep_ack/{k}", n) for k, n in self._leader_tr.rejects.items())
        s.bus_faults = {n: fault_counts(link) for n, link in self.links.items()
                        if any(fault_counts(link).values())}
        t = self.truth.t_ns
        s.faults_active = len(self.faults.active_all(t))
        s.faults_total = len(self.faults.faults)
        s.faults_injected = len(self.injector.log)
        s.fault_requests_rejected = self.injector.rejected
        s.frames_silenced = {e.name: e.frames_silenced for e in self.emulators
                             if e.frames_silenced}
        s.fsw_rejoins = int(getattr(self.leader, "rejoins", 0))
        s.fsw_losses = int(getattr(self.leader, "losses", 0))
        if clock is not None:
            s.overruns = clock.stats.overruns
            s.jitter = clock.stats.summary()
            s.time_edges = self._time_seq
            s.time_answers = self._time_answers
            s.time_requests_rejected = self._time_requests_rejected
            if self._busy_ns:
                b = np.asarray(self._busy_ns[-20_000:], dtype=float)
                s.tick_busy_p50_us = float(np.percentile(b, 50)) / 1e3
                s.tick_busy_p99_us = float(np.percentile(b, 99)) / 1e3
                s.max_speed = self.step_ns / max(float(np.percentile(b, 99)), 1.0)
        return s

    def _publish_time(self, clock: RealTimeClock, tick_ns: int, final: bool = False) -> None:
        """Real time: the time edge of the tick ``tick_ns`` (or the run's last one), unless
        a bench time gap covers the tick. It says the simulator clock's reading at the
        sending instant, not the tick's nominal time: the wake-up lateness of this
        process (scheduling, the GIL) is then not an error of the FSW's clock, as a PPS
        edge is generated on time whatever its time message does. A tick already late
        by more than half a tick says at most that much (the truth is the time master:
        a simulator that falls behind its clock drags the FSW with it, as its samples
        say; the overload is flagged)."""
        t_s = tick_ns / NS_PER_S
        if not final and any(a <= t_s < a + d for a, d in self.options.time_gaps):
            return
        sent = host_monotonic_ns()
        t_ns = min(max(clock.now_ns(), tick_ns), tick_ns + self.step_ns // 2)
        self._time_pub.put(encode(SimTime(t_ns=t_ns, seq=self._time_seq,
                                          epoch=self.time_epoch, speed=self.options.speed,
                                          final=final, host_clock=self._host_clock,
                                          host_sent_ns=sent)))
        self._time_seq += 1

    def _on_time_request(self, sample: object) -> None:
        """Zenoh callback: an FSW's two-way time request, answered at once with this
        clock's reading (t2 = t3; read first, before the decoding), unless the clock is
        not running yet or a bench time gap covers the instant (an unplugged time source
        answers nothing either). A simulator behind its clock says at most half a tick
        past the truth's time, as its edges do (the truth is the time master). Not a
        request: counted, no answer."""
        clock = self._rt_clock
        if clock is None:
            return
        rx = host_monotonic_ns()
        t_ns = min(clock.now_ns(), self.truth.t_ns + self.step_ns // 2)
        try:
            req = decode(bytes(sample.payload))  # type: ignore[attr-defined]
        except MessageError:
            req = None
        if not isinstance(req, TimeSyncRequest):
            self._time_requests_rejected += 1
            return
        t_s = t_ns / NS_PER_S
        if any(a <= t_s < a + d for a, d in self.options.time_gaps):
            return
        self._sync_pub.put(encode(TimeSyncReply(
            t_ns=max(t_ns, 0), seq=req.seq, origin_ns=req.origin_ns, epoch=self.time_epoch,
            host_clock=self._host_clock, host_rx_ns=rx)))
        self._time_answers += 1

    def status(self, wall: WallTimer, clock: RealTimeClock | None) -> SimStatus:
        s = self.summary(wall, clock)
        rtf = s.real_time_factor
        return SimStatus(t_ns=self.truth.t_ns, sim_time_s=s.sim_time_s,
                         wall_time_s=s.wall_time_s,
                         real_time_factor=rtf if math.isfinite(rtf) else 0.0,
                         overruns=s.overruns, frames_tx=tuple(sorted(s.frames_tx.items())),
                         frames_rx=tuple(sorted(s.frames_rx.items())),
                         rejected=tuple(sorted(s.rejected.items())))

    def run(self, on_status: Callable[[SimStatus], None] | None = None) -> SimSummary:
        """Run until ``duration_s``, ``stop`` or a lost FSW (:class:`LockstepError`)."""
        stop = self.stop
        opts = self.options
        end_ns = None if opts.duration_s is None else round(opts.duration_s * NS_PER_S)
        self._warm_up()
        clock: RealTimeClock | None = None
        if self.leader is not None and self._leader_tr is not None:
            waited = WallTimer()
            while not self._leader_tr.wait_hello(0.5):
                if stop.is_set():
                    return self.summary(WallTimer(), None)
                if waited.elapsed_s() > opts.fsw_start_timeout_s:
                    raise LockstepError(
                        f"no flight software said hello within {opts.fsw_start_timeout_s:.0f} s")
        realtime = self.leader is None
        if realtime:
            use_realtime_thread_switching()
        wall = WallTimer()
        status_timer = WallTimer()
        busy = WallTimer()
        t_ns = 0
        tick = 0
        while True:
            if realtime and clock is not None:
                # real time: a tick's samples leave at their time, never before it
                self._busy_ns.append(busy.elapsed_ns()) if len(self._busy_ns) < 1_000_000 \
                    else None
                if not clock.sleep_until(t_ns):
                    break
                busy.restart()
                if t_ns % NS_PER_S == 0:
                    self._publish_time(clock, t_ns)  # sent as the tick is served
            self.injector.poll(tick, t_ns)  # live faults start at this tick
            self._apply_truth_faults(t_ns)
            out = self.truth.output()
            for link in self.links.values():
                link.advance(t_ns)
            for em in self.emulators:
                em.serve(out)
            self._publish_truth(out)
            final = (end_ns is not None and t_ns >= end_ns) or stop.is_set()
            if final and not stop.is_set():  # a run's end: the FSW gets every byte
                for link in self.links.values():
                    link.advance(t_ns, flush=True)
            if self.leader is not None:
                try:
                    self.leader.tick(t_ns, self._tx_counts(), final)
                except StopRequested:
                    self.leader.tick(t_ns, self._tx_counts(), True)  # tell the FSW: run over
                    break
            else:
                for link in self.links.values():
                    link.flush()
                for link in self.links.values():
                    link.pump(t_ns)
                if clock is None:
                    # the clock starts once tick 0 is out: opening the links (the FSW
                    # opening its ptys) is not a run of overruns
                    clock = RealTimeClock(speed=opts.speed, start_ns=t_ns, stop=stop)
                    self._rt_clock = clock  # time requests answered from now on
                    busy.restart()
            if final:
                if realtime and clock is not None:
                    self._publish_time(clock, t_ns, final=True)  # the run-ending notice
                break
            for link in self.links.values():
                link.release_held(t_ns)  # frames from the FSW a bus_delay held until now
            for em in self.emulators:
                em.handle(t_ns)
            self._apply_commands(t_ns)
            self.truth.step(self.step_ns / NS_PER_S)
            t_ns = self.truth.t_ns
            tick += 1
            if status_timer.elapsed_s() >= opts.status_period_s:
                status_timer.restart()
                st = self.status(wall, clock)
                self._status_pub.put(encode(st))
                if on_status is not None:
                    on_status(st)
        summary = self.summary(wall, clock)
        self._status_pub.put(encode(self.status(wall, clock)))
        return summary

    def _warm_up(self) -> None:
        """One step of a copy of the truth before the first tick: JIT compilation and lazy
        tables happen now, not inside the FSW's lockstep deadline (slow hosts, the QEMU
        guest of the SocketCAN tests)."""
        import copy

        copy.deepcopy(self.truth).step(self.step_ns / NS_PER_S)

    def close(self, timeout_s: float = 3.0) -> None:
        """Release the links and Zenoh entities, within ``timeout_s`` of wall time.

        After a stop request (SIGTERM/SIGINT) nothing waits for a flight software that
        may be gone (no linger on the UART ptys), and whatever does not finish in time is
        left to process exit: the stop path is bounded even with the Zenoh router gone.
        """
        stopping = self.stop.is_set()

        def close_all() -> None:
            self.injector.close()
            sync = [getattr(self, n) for n in ("_sync_sub", "_sync_pub") if hasattr(self, n)]
            for pub in [*sync, *self._dev_pubs, self._truth_pub]:
                with contextlib.suppress(Exception):
                    pub.undeclare()
            for link in self.links.values():
                try:
                    if stopping and hasattr(link, "paced"):  # a UART: no linger
                        link.close(linger_s=0.0)  # type: ignore[call-arg]
                    else:
                        link.close()
                except Exception as exc:  # keep closing the others
                    print(f"sim: closing link {link.name}: {exc}", flush=True)
            if self._leader_tr is not None:
                with contextlib.suppress(Exception):
                    self._leader_tr.close()

        th = threading.Thread(target=close_all, name="sim-close", daemon=True)
        th.start()
        th.join(timeout_s)
        if th.is_alive():
            print(f"sim: closing did not finish within {timeout_s:g} s; leaving it to exit",
                  flush=True)
