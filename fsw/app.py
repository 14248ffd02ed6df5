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

The GNC rate group calls the pure :func:`fsw.gnc.gnc_step` (navigation filter,
modes, watchdogs, control laws; see docs/fsw.md) with the latest samples and the
ground commands received since the last cycle, and sends its wheel, dipole and
PPU commands. The executive is :class:`fsw.executive.Executive`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import threading
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import zenoh

from fsw import modes
from fsw.comms.link import GroundCommand, LinkConfig, SpacecraftLink
from fsw.device_io import DeviceIO, SensorSnapshot
from fsw.executive import Executive, RateGroup
from fsw.fdir import OrbitFigures
from fsw.gnc import GncInputs, GncState, GncTelemetry, gnc_step
from fsw.nav import models as nm
from fsw.storage import PersistedState, Store, epoch_iso, gnc_config
from icd import events, teledict
from icd.events import FswEvent
from vleo_hil.clock import (
    NS_PER_S,
    Clock,
    DisciplineConfig,
    DisciplinedClock,
    LockstepClock,
    RealTimeClock,
    StopRequested,
    WallTimer,
    host_cpu_s,
    use_realtime_thread_switching,
)
from vleo_hil.devices import N_WHEELS
from vleo_hil.gnc import frames
from vleo_hil.harness import Harness
from vleo_hil.lockstep import (
    SIM_TIME_KEY,
    TIME_SYNC_REPLY_KEY,
    TIME_SYNC_REQUEST_KEY,
    FollowerTransport,
    HoldoverFollowerClock,
    make_follower_clock,
    make_holdover_follower_clock,
)
from vleo_hil.messages import (
    AttitudeEstimate,
    FswStatus,
    MagnetorquerCommand,
    Message,
    MessageError,
    Mode,
    OrbitEstimate,
    PpuCommand,
    PpuTelemetry,
    SimTime,
    TelemetryPoint,
    TimeSyncReply,
    TimeSyncRequest,
    WheelSample,
    decode,
    encode,
)
from vleo_hil.zenoh_session import ZenohSettings, shared_session

_AXES = ("x", "y", "z")


def _at(values: tuple[float, ...], i: int) -> float:
    return values[i] if i < len(values) else math.nan

#: GNC telemetry as dictionary channels (TelemetryPoint): the estimator's covariance
#: diagonal (error state: δr, δv, δθ, δω, δb), NIS per measurement kind, gyro bias, mean
#: elements, wheel failures. A channel is sent once icd/teledict.py defines it.
#: "no wheel grows": the forecast channel's value for an infinite time [min]
MTS_CAP_MIN = 1e4


def _orbit_end(tm: GncTelemetry, fn: Callable[[OrbitFigures], float]) -> float:
    """A per-orbit figure, sent once, in the cycle that completes the orbit."""
    o = tm.orbit
    return fn(o) if o is not None and round(o.t1_s * NS_PER_S) == tm.t_ns else math.nan


GNC_CHANNELS: tuple[tuple[str, Callable[[GncTelemetry], float]], ...] = (
    *((f"nav.sigma_{blk}_{ax}", (lambda tm, i=blk_slice.start + j: tm.sigma_err[i]))
      for blk, blk_slice in (("r_m", nm.ER), ("v_mps", nm.EV), ("att_rad", nm.ET),
                             ("omega_radps", nm.EW), ("bias_radps", nm.EB))
      for j, ax in enumerate(_AXES)),
    *((f"nav.nis_{name}", (lambda tm, i=i: tm.nis[i]))
      for i, name in enumerate(("gyro", "star_tracker", "sun", "gps"))),
    *((f"nav.gyro_bias_{ax}_radps", (lambda tm, i=nm.IB.start + j: tm.x[i]))
      for j, ax in enumerate(_AXES)),
    # the filter's disturbance-torque estimate and its 1σ (absent, hence not sent, without
    # the disturbance state)
    *((f"nav.dist_torque_{ax}_Nm", (lambda tm, i=nm.ID.start + j: _at(tm.x, i)))
      for j, ax in enumerate(_AXES)),
    *((f"nav.sigma_dist_{ax}_Nm", (lambda tm, i=nm.ED.start + j: _at(tm.sigma_err, i)))
      for j, ax in enumerate(_AXES)),
    ("nav.attitude_source", lambda tm: {"none": 0.0, "star_tracker": 1.0, "sun": 2.0}.get(
        tm.attitude_source, -1.0)),
    ("orbit.a_mean_km", lambda tm: tm.a_mean_m / 1e3),
    ("orbit.e_mean", lambda tm: tm.e_mean),
    ("abep.voltage_unclipped_V", lambda tm: tm.voltage_unclipped_V),
    ("fsw.wheels_failed_mask", lambda tm: float(sum(int(f) << i
                                                   for i, f in enumerate(tm.wheels_failed)))),
    # survival and the per-orbit figures of the hold (fsw.fdir, fsw.safe_mode)
    ("fsw.minutes_to_saturation_min", lambda tm: min(tm.minutes_to_saturation, MTS_CAP_MIN)),
    ("fsw.safe_phase", lambda tm: {"": 0.0, "damping": 1.0, "sun": 2.0}.get(tm.safe_phase,
                                                                             -1.0)),
    ("fsw.safe_entries", lambda tm: float(tm.safe_entries)),
    ("fsw.failed_holds", lambda tm: float(tm.failed_holds)),
    ("fsw.safe_gave_up", lambda tm: float(tm.safe_gave_up)),
    ("fsw.nav_resets", lambda tm: float(tm.nav_resets)),
    *((f"orbit.tau_res_{ax}_Nm", (lambda tm, j=j: _orbit_end(tm, lambda o: o.tau_res_B_Nm[j])))
      for j, ax in enumerate(_AXES)),
    ("orbit.rpm_max", lambda tm: _orbit_end(tm, lambda o: max(o.rpm_max))),
    ("orbit.rpm_mean", lambda tm: _orbit_end(tm, lambda o: max(o.rpm_mean))),
    ("orbit.dipole_use_pct", lambda tm: _orbit_end(tm, lambda o: 100.0 * o.dipole_use)),
)


def gnc_inputs(sensors: SensorSnapshot,
               device_ok: tuple[tuple[str, bool], ...] = (),
               samples_late: bool = False) -> GncInputs:
    """The GNC step's inputs from the drivers' latest samples (sensor frames)."""
    return GncInputs(samples_late=samples_late,
        gyro=sensors.gyro, star=tuple(sensors.star[i] for i in sorted(sensors.star)),
        sun=tuple(sensors.sun[i] for i in sorted(sensors.sun)), mag=sensors.mag,
        gps=sensors.gps, wheels=tuple(sensors.wheels[i] for i in sorted(sensors.wheels)),
        magnetorquer=sensors.magnetorquer, ppu=sensors.ppu, device_ok=device_ok)


def _path_delay_figures(clk: DisciplinedClock) -> dict[str, float | int] | None:
    """Real-time summary: the two-way exchange's one-way path delay p50/p99/min [ms of
    wall time] and counts; None when no exchange was answered (GPS time, an old master)."""
    import numpy as np

    p = clk.path
    if not clk.path_delays_ns:
        return None if not p.rejected else {"answered": 0, "rejected": p.rejected}
    d = np.asarray(clk.path_delays_ns, dtype=float) / 1e6
    return {"p50": float(np.percentile(d, 50)), "p99": float(np.percentile(d, 99)),
            "min": float(d.min()), "answered": p.answered, "rejected": p.rejected,
            "two_way_edges": clk.two_way_edges}


@dataclass(frozen=True, slots=True)
class FswOptions:
    """How the flight software runs.

    :param lockstep: follow the simulator's clock (HIL); else the real-time clock.
    :param speed: real-time factor when not in lockstep (1.0 on an OBC).
    :param duration_s: stop after this much flight time (None: until stopped).
    :param ground: send telemetry to / take commands from the ground link.
    :param record: write every actuator command (one JSON line each) to this file.
    :param gnc_overrides: keyword arguments applied over ``GncConfig.from_harness`` (the
        ``[gnc]`` table of the configuration file, :func:`fsw.storage.load_config`).
    :param epoch_utc: run epoch replacing the harness's (the file's ``epoch_utc``).
    :param config_name: the configuration file's name, for error messages.
    :param store_dir: on-board store directory (:class:`fsw.storage.Store`): the orbit
        controller's state is restored from it at start (boot in SAFE) and written to it
        every ``store_period_s`` of flight time, on a ground change of the targets and on
        a clean exit; also the downlink log ``downlink.jsonl``.
    :param can_log_dir: write every CAN frame of the FSW side to ``<dir>/<bus>.asc``.
    :param tick_timeout_s: lockstep: wall seconds without a tick before the leader (the
        simulator) counts as lost.
    :param hold_on_leader_loss: lockstep: when the leader is lost, hold safe on the
        FSW's own real-time clock and resume when ticks return (also from a new
        simulator); False: stop with an error (no rejoining).
    """

    lockstep: bool = True
    speed: float = 1.0
    duration_s: float | None = None
    ground: bool = True
    key_file: Path | None = None
    #: explicit: run the MAVLink uplink without signatures (no key file). Without it a
    #: ground link with no key is refused (fail closed)
    unsigned: bool = False
    record: Path | None = None
    tick_timeout_s: float = 30.0
    verbose: bool = False
    gnc_overrides: Mapping[str, object] = field(default_factory=dict)
    epoch_utc: datetime | None = None
    config_name: str = "fsw.toml"
    store_dir: Path | None = None
    store_period_s: float = 60.0
    can_log_dir: Path | None = None
    hold_on_leader_loss: bool = True
    #: real time: wall seconds to wait for the time source before the first cycle (then
    #: the FSW flies on its own clock from 0 and steps when the source appears)
    time_lock_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        if self.ground and self.key_file is None and not self.unsigned:
            raise ValueError("FswOptions: no signing key file for the ground link "
                             "(give a key file, or unsigned=True / --unsigned to accept "
                             "unsigned commands)")
        if self.unsigned and self.key_file is not None:
            raise ValueError("FswOptions: unsigned=True together with a key file")
        if not (math.isfinite(self.store_period_s) and self.store_period_s > 0):
            raise ValueError(f"FswOptions.store_period_s: must be positive, got "
                             f"{self.store_period_s!r}")
        if not (math.isfinite(self.tick_timeout_s) and self.tick_timeout_s > 0):
            raise ValueError(f"FswOptions.tick_timeout_s: must be positive, got "
                             f"{self.tick_timeout_s!r}")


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
    #: process faults: leader (simulator) losses, time bases after the first, boot on the store.
    leader_losses: int = 0
    new_time_bases: int = 0
    boots: int = 0
    #: the figures of every completed orbit of the hold (fsw.fdir.OrbitFigures
    #: as dicts), SAFE entries from a pointing mode, filter resets, the first saturation
    #: forecast [flight s, minutes], whether the FSW gave up re-acquiring
    orbits: list[dict[str, object]] = field(default_factory=list)
    safe_entries: int = 0
    nav_resets: int = 0
    saturation_forecast: list[float] = field(default_factory=list)
    safe_gave_up: bool = False
    #: telemetry downlink steps sent after the ack (lockstep: off the tick's chain) and
    #: in a cycle (real time; or the slack before the next use of the link was too short)
    downlink_steps: dict[str, int] = field(default_factory=dict)
    #: real time: the time base and the real-time quality as the FSW saw it
    realtime: dict[str, object] = field(default_factory=dict)
    #: where it ran: platform.machine() (x86_64, aarch64 on the OBC or under emulation)
    machine: str = field(default_factory=platform.machine)
    python: str = field(default_factory=platform.python_version)


class FlightSoftware:
    """The FSW's state between cycles (see module docstring)."""

    def __init__(self, harness: Harness, settings: ZenohSettings, options: FswOptions,
                 link_config: LinkConfig | None = None,
                 stop: threading.Event | None = None) -> None:
        if options.epoch_utc is not None:
            harness = harness.with_overrides(epoch_utc=options.epoch_utc)
        self.harness = harness
        self.stop = stop or threading.Event()
        self.options = options
        # configuration first: a bad file fails before any link opens
        self.gnc_config = gnc_config(harness, options.gnc_overrides, options.config_name)
        law = self.gnc_config.orbit_law
        self.store = (Store(options.store_dir, voltage_range_V=(law.phi_min_V, law.phi_max_V))
                      if options.store_dir is not None else None)
        self.restored: PersistedState | None = None
        self.gnc_state = GncState()
        if self.store is not None:
            self.restored = self.store.load()
            if self.restored is not None and self.restored.epoch_utc not in (
                    "", epoch_iso(harness.epoch_utc)):
                print(f"fsw: store {self.store.path}: saved for run epoch "
                      f"{self.restored.epoch_utc}, this run's is "
                      f"{epoch_iso(harness.epoch_utc)}: not restored, starting from the "
                      "configuration's defaults", flush=True)
                self.restored = None
            if self.restored is not None:
                self.restored = dataclasses.replace(self.restored,
                                                    boots=self.restored.boots + 1)
                self.gnc_state = self.restored.boot_state()
                r = self.restored
                print(f"fsw: store {self.store.path}: restored orbit-control state saved at "
                      f"t = {r.t_ns / NS_PER_S:.1f} s in {r.mode} (boot {r.boots}): "
                      f"integral {r.orbit_integral_ms!r} m s, a_target {r.a_target_m!r} m, "
                      f"e_target {r.e_target!r}, thruster {r.thruster_enabled!r}; "
                      "booting in SAFE", flush=True)
            else:
                self.restored = PersistedState(boots=1)
        self._store_period_ns = round(options.store_period_s * NS_PER_S)
        self._next_save_ns: int | None = None
        self._saved_control: tuple[object, ...] | None = None
        self.leader_losses = 0
        # device frames accepted by DeviceIOs closed at a new time base (this process)
        self._accepted_before: dict[str, int] = {}
        self.session = shared_session(settings)
        # every event reaches the campaign's subscriber (the run waits for it, as for acks)
        self._event_pub: zenoh.Publisher | None = self.session.declare_publisher(
            events.EVENT_KEY, reliability=zenoh.Reliability.RELIABLE,
            congestion_control=zenoh.CongestionControl.BLOCK)
        self._settings = settings
        self.io = DeviceIO(harness, settings, options.record, can_log_dir=options.can_log_dir)
        self.time_scales = frames.TimeScales(harness.epoch_utc)
        self.mode = Mode.BOOT
        self.cycles = 0
        self.last_gnc: GncTelemetry | None = None
        self.events: list[tuple[int, str]] = []
        self.orbits: list[dict[str, object]] = []
        self.first_forecast: list[float] = []
        self._pending: list[GroundCommand] = []
        self._transport: FollowerTransport | None = None
        self.clock: Clock
        self._tick_ns = round(NS_PER_S / harness.fsw_rate_Hz)
        self._epoch = 0
        self.holding = False
        if options.lockstep:
            # the downlink runs after the ack while the next tick and its frames arrive:
            # their Zenoh callbacks must get the GIL within 0.1 ms, not 5 ms
            use_realtime_thread_switching()
        if options.lockstep and options.hold_on_leader_loss:
            self.clock, self._transport = make_holdover_follower_clock(
                self.session, lambda: self.io.tx_counts(), lambda: self.io.rx_counts(),
                self._pump,
                self._rx_barrier, self._tick_ns, options.tick_timeout_s, self.stop,
                log=lambda m: print(f"fsw: {m}", flush=True))
        elif options.lockstep:
            self.clock, self._transport = make_follower_clock(
                self.session, self.io.tx_counts, self._rx_barrier, options.tick_timeout_s,
                self.stop)
        else:
            use_realtime_thread_switching()
            self.clock = DisciplinedClock(speed=options.speed, stop=self.stop,
                                          config=DisciplineConfig.for_speed(
                                              options.speed, harness.time_source == "sim"))
            self.time_source = harness.time_source
            if self.time_source == "sim":
                self._time_sub = self.session.declare_subscriber(SIM_TIME_KEY,
                                                                 self._on_sim_time)
                # the two-way exchange that measures the edges' path delay
                self._sync_sub = self.session.declare_subscriber(TIME_SYNC_REPLY_KEY,
                                                                 self._on_sync_answer)
                self._sync_pub = self.session.declare_publisher(
                    TIME_SYNC_REQUEST_KEY, congestion_control=zenoh.CongestionControl.DROP,
                    priority=zenoh.Priority.REAL_TIME, express=True)
        self._gps_edge_ns = -1
        self._late_read = False  # real time: a late read or a step since the last GNC step
        self._wall = WallTimer()
        self.link: SpacecraftLink | None = None
        if options.ground:
            cfg = link_config or LinkConfig(
                ground_addr=(harness.ground_host, harness.mavlink_port),
                listen_addr=(harness.fsw_host, harness.fsw_command_port),
                key_file=options.key_file, epoch_utc=harness.epoch_utc,
                sent_log=(options.store_dir / "downlink.jsonl"
                          if options.store_dir is not None else None))
            self.link = SpacecraftLink(cfg)
        self._ctrl_period_ns = round(NS_PER_S / harness.control_rate_Hz)
        self._folded = (0, 0)  # GNC transitions and filter resets of earlier time bases
        self._last_attitude: AttitudeEstimate | None = None
        self._last_orbit: OrbitEstimate | None = None
        self._wheel_tm_ns: dict[int, int] = {}
        self._raw_tm_ns: dict[str, int] = {}  # raw sensor samples downlinked, by type
        self._ppu_tm_ns = -1
        #: downlink work queued by the telemetry group (generators, one frame per step)
        self._downlink_jobs: deque[Iterator[None]] = deque()
        #: downlink steps done after the ack (off the tick's chain) and drained in a cycle
        self.downlink_steps = {"after_ack": 0, "in_cycle": 0}
        self.executive = Executive(self._tick_ns, [
            RateGroup("io", self._tick_ns, self.io_group),
            RateGroup("gnc", self._ctrl_period_ns, self.gnc_group),
            RateGroup("telemetry", NS_PER_S, self.telemetry_group),
        ])

    def _on_sim_time(self, sample: object) -> None:
        """Zenoh callback: a SimTime edge, stamped on the FSW oscillator on arrival."""
        clk = self.clock
        assert isinstance(clk, DisciplinedClock)
        local = clk.local_ns()
        try:
            msg = decode(bytes(sample.payload))  # type: ignore[attr-defined]
        except MessageError:
            return
        if isinstance(msg, SimTime):
            clk.edge(msg.t_ns, msg.epoch, local, final=msg.final, host_clock=msg.host_clock,
                     host_sent_ns=msg.host_sent_ns)

    def _on_sync_answer(self, sample: object) -> None:
        """Zenoh callback: the simulator's answer to a time request, stamped on arrival
        (t4); a bad one is counted with the rejected answers."""
        clk = self.clock
        assert isinstance(clk, DisciplinedClock)
        local = clk.local_ns()
        try:
            msg = decode(bytes(sample.payload))  # type: ignore[attr-defined]
        except MessageError:
            msg = None
        if not isinstance(msg, TimeSyncReply):
            clk.sync_answer(-1, -1, 0, local_ns=local)  # matches no request: a reject
            return
        clk.sync_answer(msg.seq, msg.origin_ns, msg.t_ns, msg.epoch, local)

    def _sync_request(self, clk: DisciplinedClock) -> None:
        """Real time, after a cycle (the FSW then idles, so the answer is stamped on
        arrival): one two-way time request to the simulator."""
        pub = getattr(self, "_sync_pub", None)
        if pub is not None:
            t_ns = max(clk.now_ns(), 0)
            seq, origin = clk.sync_request()  # t1 as late as can be before the send
            pub.put(encode(TimeSyncRequest(t_ns=t_ns, seq=seq, origin_ns=origin)))

    def _rx_barrier(self, counts: dict[str, int]) -> None:
        # stamped with the tick being delivered (the simulator sent them at that time),
        # not the previous one: the two sides' CAN logs agree
        now = getattr(self.clock, "arriving_ns", None)
        if now is None:
            now = self.clock.now_ns() if self.cycles else 0
        self.io.wait_rx(counts, now, self.options.tick_timeout_s)

    def _pump(self) -> None:
        """Receive what is waiting on every link (before a lockstep resync). On a new
        time base (a new simulator) the device links are opened again first: the old
        simulator's ends are gone (a pty UART hangs up for good)."""
        if isinstance(self.clock, HoldoverFollowerClock) and self.clock.epoch != self._epoch:
            self._reopen_links()
        now = max(self.clock.now_ns(), 0) if self.cycles else 0
        for link in self.io.links.values():
            link.pump(now)

    def _reopen_links(self) -> None:
        """A new DeviceIO on the harness's buses; the command record, digest and count
        carry on (the reject counters and CAN logs start again)."""
        old = self.io
        for name, n in old.accepted().items():
            self._accepted_before[name] = self._accepted_before.get(name, 0) + n
        for link in old.links.values():
            link.close()
        new = DeviceIO(self.harness, self._settings, None, can_log_dir=self.options.can_log_dir)
        new._record, new._digest = old._record, old._digest
        new.commands_sent = old.commands_sent
        self.io = new
        print("fsw: device links opened again for the new simulator", flush=True)

    # ------------------------------------------------------------------ process faults
    def _clear_samples(self) -> None:
        """Forget every device sample (they belong to a lost leader or an old time base)."""
        old = self.io.sensors
        self.io.sensors = SensorSnapshot(star_q_B2S=old.star_q_B2S, sun_q_B2S=old.sun_q_B2S,
                                         mag_q_B2S=old.mag_q_B2S)
        for d in self.io.drivers:
            d.last_rx_ns = None

    def enter_holdover(self, t_ns: int) -> None:
        """The leader is lost: hold safe. Every device counts as failed at once (the
        leader timeout is far beyond every watchdog timeout), the filter stops (it
        restarts when measurements return), mode SAFE: no wheel torque, no dipole,
        thruster off. Nothing is sent on the device buses until ticks return."""
        self._drain_downlink()  # the old time base's telemetry first
        self.holding = True
        self.leader_losses += 1
        self._clear_samples()
        never = -(1 << 62)
        self.gnc_state = dataclasses.replace(
            self.gnc_state, nav=None, mode=modes.ModeState(Mode.SAFE), ever_navigated=True,
            t_start_ns=never, last_ns=tuple((k, never) for k, _ in self.gnc_config.timeouts_ns),
            att_integral_s=(0.0, 0.0, 0.0))
        print(f"fsw: t = {t_ns / NS_PER_S:.1f} s: simulator lost: holding SAFE on the FSW "
              f"clock (thruster off, no wheel torque, no dipole) until ticks return",
              flush=True)
        self.save_store(t_ns)

    def new_time_base(self, t_ns: int) -> None:
        """Ticks returned (or a new leader) with a new time: restart the GNC as after a
        reboot (SAFE, filter and watchdogs from ``t_ns``, orbit-control state kept)."""
        self._drain_downlink()  # the old time base's telemetry first
        g = self.gnc_state
        self._folded = (self._folded[0] + g.transitions, self._folded[1] + g.resets)
        self.gnc_state = PersistedState.from_gnc(g, max(t_ns, 0)).boot_state()
        self._clear_samples()
        self._last_attitude = self._last_orbit = None
        self._wheel_tm_ns.clear()
        self._raw_tm_ns.clear()
        self._ppu_tm_ns = -1
        self._next_save_ns = None
        self.holding = False
        print(f"fsw: t = {t_ns / NS_PER_S:.1f} s: ticks back (time base "
              f"{self._epoch}): restarting GNC in SAFE with the orbit-control state kept",
              flush=True)

    @property
    def cycle_ns(self) -> list[int]:
        return self.executive.cycle_ns

    # ------------------------------------------------------------------ rate groups
    def io_group(self, t_ns: int) -> None:
        if isinstance(self.clock, DisciplinedClock):
            local = self.clock.local_ns()
            read_ns = self.clock.now_ns()
            # a read after the next tick (a stall, then catch-up cycles) may take several
            # samples of a device at once: their receive stamps are not their times
            self._late_read |= read_ns > t_ns + self._tick_ns
            self.io.receive(t_ns, read_ns)
            # or samples arrived in a burst (the simulator catching up after a stall)
            self._late_read |= self.io.burst
            self.io.burst = False
            gps = self.io.sensors.gps
            if self.time_source == "gps" and gps is not None and gps.t_ns > self._gps_edge_ns:
                # the OBC case: the receiver's GPS time is the time source
                self._gps_edge_ns = gps.t_ns
                self.clock.edge(gps.t_ns, 0, local)
        else:
            self.io.receive(t_ns)
        if not self.holding:
            self.io.poll_due(t_ns)

    def gnc_group(self, t_ns: int) -> None:
        """One pure GNC step on the latest samples; commands to every actuator."""
        self._drain_downlink()  # the link's frames stay in the order of an inline downlink
        if self.link is not None:
            self._pending.extend(self.link.poll_commands())
        ground, self._pending = self._pending, []
        health = self.io.health(t_ns, self._tick_ns)
        late, self._late_read = self._late_read, False
        self.gnc_state, cmd, tm = gnc_step(self.gnc_state,
                                           gnc_inputs(self.io.sensors, health, late),
                                           t_ns, self.gnc_config, ground)
        self.last_gnc = tm
        self.mode = tm.mode
        self._store_step(t_ns)
        self.events.extend((t_ns, e) for e in tm.events)
        if tm.orbit is not None and round(tm.orbit.t1_s * NS_PER_S) == t_ns:
            self.orbits.append(dataclasses.asdict(tm.orbit))
        if not self.first_forecast and any(e.name == "saturation_predicted"
                                           for e in tm.fsw_events):
            self.first_forecast = [t_ns / NS_PER_S, tm.minutes_to_saturation]
        for e in tm.fsw_events:
            self._publish_event(t_ns, e)
            if self.link is not None:  # every GNC event to the console and the archive
                self.link.fsw_event(e)
        if self.options.verbose and t_ns % (20 * NS_PER_S) == 0:
            print(f"fsw: t = {t_ns / NS_PER_S:.0f} s {tm.mode.name} err "
                  f"{tm.pointing_err_deg:.3f} deg src {tm.attitude_source} used {tm.used} "
                  f"nis {tuple(round(v, 1) for v in tm.nis)} h {tm.h_RW_Nms}", flush=True)
        if not self.holding:
            self.io.command_wheel_torques(t_ns, list(cmd.hdot_Nm))
            self.io.command_dipole(t_ns, list(cmd.dipole_B_Am2))
            self.io.command_ppu(t_ns, cmd.ppu_voltage_V, cmd.ppu_enable)
        if self.link is not None:
            reasons = tm.command_reasons or ("",) * len(ground)
            for c, res, why in zip(ground, tm.command_results, reasons, strict=True):
                self.link.ack(c, res, why, tm.mode if c.name == "SET_MODE" else None)
        if tm.nav_valid:
            q, w, r, v = tm.x[nm.IQ], tm.x[nm.IW], tm.x[nm.IR], tm.x[nm.IV]
            self._last_attitude = AttitudeEstimate(
                t_ns=t_ns, q_ECI2B=(q[0], q[1], q[2], q[3]),
                omega_BN_B_radps=(w[0], w[1], w[2]), q_VNB2B=tm.q_VNB2B)
            self._last_orbit = OrbitEstimate(t_ns=t_ns, r_ECI_m=(r[0], r[1], r[2]),
                                             v_ECI_mps=(v[0], v[1], v[2]), a_m=tm.a_osc_m,
                                             e=tm.e_osc)

    def rejected(self) -> dict[str, int]:
        """Frames rejected: the devices' by decoder and reason, malformed ticks by reason."""
        out = dict(self.io.rejects.as_pairs())
        if self._transport is not None:
            out.update((f"lockstep_tick/{k}", n) for k, n in self._transport.rejects.items())
        return out

    def accepted(self) -> dict[str, int]:
        """Device frames accepted in this process (over every DeviceIO it opened)."""
        acc = dict(self._accepted_before)
        for name, n in self.io.accepted().items():
            acc[name] = acc.get(name, 0) + n
        return acc

    #: per-boot counters in the store directory, rewritten every telemetry second: what
    #: a killed boot accepted is still known (the supervisor sums the boots)
    COUNTS_FILE = "boot_counts.json"

    def _write_counts(self, t_ns: int, accepted: dict[str, int]) -> None:
        if self.options.store_dir is None:
            return
        path = self.options.store_dir / self.COUNTS_FILE
        tmp = path.with_name(f".{path.name}.tmp")
        body = json.dumps({"boot": self.restored.boots if self.restored else 0,
                           "t_ns": t_ns, "accepted": accepted})
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(body)
            os.replace(tmp, path)
        except OSError:
            pass  # accounting only: a full disk must not stop the flight software

    def telemetry_group(self, t_ns: int) -> None:
        """The 1 Hz downlink. What it reports is taken here, in the cycle; the work of
        sending it (MAVLink mapping, packing, signing, the downlink log) is a queued job:
        in lockstep it runs after the ack, while the simulator steps (off the tick's
        chain, docs/tick_budget.md), in real time at once. The frames and their order are
        those of sending inline: every other use of the link drains the queue first."""
        self._drain_downlink()  # last second's, if the slack did not suffice
        s = self.io.sensors
        link = self.link is not None
        self._downlink_jobs.append(self._telemetry_job(
            t_ns, accepted=self.accepted(), mode=self.mode, cycles=self.cycles,
            cycle_samples=len(self.executive.cycle_ns), overruns=self.overruns,
            health=self.io.health(t_ns, self._tick_ns) if link else (),
            rejected=self.io.rejects.total, raws=(s.gyro, s.mag, s.gps), ppu=s.ppu,
            wheels=sorted(s.wheels.values(), key=lambda w: w.wheel_id),
            attitude=self._last_attitude, orbit=self._last_orbit, tm=self.last_gnc,
            # (taken only where the inline downlink took it: it resets the recent maximum)
            realtime=self.realtime_points() if link and self.last_gnc is not None else []))
        if not self.options.lockstep:
            self._drain_downlink()

    def _telemetry_job(self, t_ns: int, accepted: dict[str, int], mode: Mode, cycles: int,
                       cycle_samples: int, overruns: int,
                       health: tuple[tuple[str, bool], ...], rejected: int,
                       raws: tuple[Message | None, ...], ppu: PpuTelemetry | None,
                       wheels: list[WheelSample], attitude: AttitudeEstimate | None,
                       orbit: OrbitEstimate | None, tm: GncTelemetry | None,
                       realtime: list[tuple[str, float]]) -> Iterator[None]:
        """The downlink of the telemetry cycle at ``t_ns`` from the state taken then (the
        GNC's outputs and the samples are immutable): one frame's work per step."""
        self._write_counts(t_ns, accepted)
        if self.link is None:
            return
        yield
        self.link.heartbeat(t_ns, mode)
        yield
        if attitude is not None:
            self.link.publish(attitude)
        if orbit is not None:
            self.link.publish(orbit)
        yield
        p = Executive.percentiles_us(self.executive.cycle_ns[:cycle_samples])
        self.link.publish(FswStatus(
            t_ns=t_ns, mode=mode, cycle_count=cycles,
            cycle_time_ns=int(p[1] * 1e3), overruns=overruns,
            device_ok=health, rejected_frames=rejected))
        yield
        if tm is None:
            return
        self.link.publish(MagnetorquerCommand(t_ns=tm.t_ns, dipole_B_Am2=tm.dipole_B_Am2))
        self.link.publish(PpuCommand(t_ns=tm.t_ns, voltage_setpoint_V=tm.voltage_V,
                                     enable=tm.thruster_enabled))
        if ppu is not None and ppu.t_ns > self._ppu_tm_ns:  # voltage, current, fault flags
            self._ppu_tm_ns = ppu.t_ns
            self.link.publish(ppu)
        yield
        # raw sensors as mapped (HIGHRES_IMU, GPS_RAW_INT): the newest sample, once
        for raw in raws:
            if raw is not None and raw.t_ns > self._raw_tm_ns.get(type(raw).__name__, -1):
                self._raw_tm_ns[type(raw).__name__] = raw.t_ns
                self.link.publish(raw)
                yield
        for w in wheels:
            # downlink channels rw0..rw3 (by wheel column); a silent wheel's last sample
            # is not sent again (VLEO_ACTUATORS carries all four wheels under one time
            # stamp: a stale one would stamp the others' fresh values with its old time)
            if w.wheel_id <= N_WHEELS and w.t_ns > self._wheel_tm_ns.get(w.wheel_id, -1):
                self._wheel_tm_ns[w.wheel_id] = w.t_ns
                self.link.publish(w)
        yield
        seq = cycles
        points = [("orbit.a_target_km", tm.a_target_m / 1e3), ("orbit.e_target", tm.e_target)]
        if tm.nav_valid:
            points.append(("orbit.a_err_km", (tm.a_mean_m - tm.a_target_m) / 1e3))
        for ch, fn in GNC_CHANNELS:
            if ch in teledict.CHANNEL_ID:
                points.append((ch, fn(tm)))
        points.extend(realtime)
        for ch, val in points:
            if not math.isfinite(val):
                continue
            self.link.publish(TelemetryPoint(t_ns=tm.t_ns, channel=ch, value=float(val),
                                             seq=seq))
            yield

    def _downlink_step(self) -> None:
        """One step of the oldest queued downlink job."""
        try:
            next(self._downlink_jobs[0])
        except StopIteration:
            self._downlink_jobs.popleft()

    def _drain_downlink(self) -> None:
        """Every queued downlink job, now (before anything else uses the link)."""
        while self._downlink_jobs:
            self._downlink_step()
            self.downlink_steps["in_cycle"] += 1

    def _downlink_in_slack(self, tick_waiting: Callable[[], bool]) -> None:
        """Queued downlink steps until a tick is waiting (the FSW's turn again) or none
        is left; the rest goes on after the next ack."""
        while self._downlink_jobs and not tick_waiting():
            self._downlink_step()
            self.downlink_steps["after_ack"] += 1

    # ------------------------------------------------------------------ on-board store
    def persisted(self, t_ns: int) -> PersistedState:
        """What the store holds for the current GNC state (counters over all boots)."""
        saves = self.store.saves + 1 if self.store is not None else 0
        prev = self.restored or PersistedState()
        prev = dataclasses.replace(prev, transitions=prev.transitions + self._folded[0],
                                   nav_resets=prev.nav_resets + self._folded[1])
        return PersistedState.from_gnc(self.gnc_state, t_ns, prev,
                                       leader_losses=self.leader_losses, saves=saves,
                                       epoch_utc=self.harness.epoch_utc)

    def save_store(self, t_ns: int) -> None:
        """Write the store now (a failing medium is logged, never fatal)."""
        if self.store is None:
            return
        ps = self.persisted(t_ns)
        try:
            self.store.save(ps)
        except OSError as exc:
            print(f"fsw: store {self.store.path}: write failed: {exc}", flush=True)
            return
        self._saved_control = ps.control_part()[1:]

    def _store_step(self, t_ns: int) -> None:
        """Periodic write (every ``store_period_s`` of flight time) and a write at once
        when a ground command changed a target, the thruster enable or the voltage."""
        if self.store is None:
            return
        if self._next_save_ns is None:
            self._next_save_ns = t_ns + self._store_period_ns
        g = self.gnc_state
        changed = (g.a_target_m, g.e_target, g.thruster_enabled,
                   g.manual_voltage_V) != self._saved_control
        if t_ns >= self._next_save_ns or (changed and self._saved_control is not None):
            self.save_store(t_ns)
            self._next_save_ns = t_ns + self._store_period_ns
        elif self._saved_control is None:
            self._saved_control = (g.a_target_m, g.e_target, g.thruster_enabled,
                                   g.manual_voltage_V)

    @property
    def overruns(self) -> int:
        return self.clock.stats.overruns if isinstance(
            self.clock, (RealTimeClock, DisciplinedClock)) else 0

    def cycle_percentiles(self) -> tuple[float, float]:
        return Executive.percentiles_us(self.executive.cycle_ns)

    # ------------------------------------------------------------------ executive
    def run(self) -> FswSummary:
        if isinstance(self.clock, DisciplinedClock):
            return self.run_realtime(self.clock)
        return self.run_lockstep()

    # ------------------------------------------------------------------ real time
    def _publish_event(self, t_ns: int, ev: FswEvent) -> None:
        """An event's human rendering on stdout, its typed form on Zenoh (icd.events)."""
        print(f"fsw: t = {t_ns / NS_PER_S:.1f} s: {ev.text}", flush=True)
        if self._event_pub is not None:
            self._event_pub.put(events.encode(ev, t_ns))

    def _clock_events(self, clk: DisciplinedClock) -> None:
        for e in clk.take_events():
            t = clk.now_ns()
            self.events.append((t, e))
            self._publish_event(t, events.event("clock", text=e))

    def _wait_time_source(self, clk: DisciplinedClock) -> bool:
        """Before the first cycle: wait (bounded) for the time source. The GPS receiver
        streams its logs unpolled: read them until one gives the time."""
        timeout = self.options.time_lock_timeout_s
        if self.time_source == "sim":
            # settle over a few edges (the first one may have come late)
            return clk.wait_lock(timeout, settle_s=(clk.config.settle_edges + 0.5)
                                 * clk.config.edge_interval_ns / NS_PER_S / clk.speed,
                                 poll=lambda: self._sync_request(clk))
        timer = WallTimer()
        while timer.elapsed_s() < timeout and not self.stop.is_set():
            local = clk.local_ns()
            self.io.receive(0)
            gps = self.io.sensors.gps
            if gps is not None:
                self._gps_edge_ns = gps.t_ns
                clk.edge(gps.t_ns, 0, local)
                self._clear_samples()
                return clk.wait_lock(0.0)
            self.stop.wait(0.005)
        return False

    #: real time: a clock step back by more than this restarts the GNC (new time base);
    #: a smaller one only holds the executive until the clock is back at its next tick
    MAX_BACK_STEP_NS = 2 * NS_PER_S

    def run_realtime(self, clk: DisciplinedClock) -> FswSummary:
        """The executive on the disciplined clock (docs/fsw.md "Time base").

        Cycle ``t`` runs at FSW time ``t + tick/2``: the samples of simulated time ``t``
        have arrived and the polls sent reach the devices before their next tick (half
        a tick of margin either way). A clock step re-aligns the executive to the next
        tick; time going back (a restarted simulator) is a new time base."""
        tick = self._tick_ns
        phase = tick // 2
        end_ns = None if self.options.duration_s is None else round(
            self.options.duration_s * NS_PER_S)
        if not self._wait_time_source(clk):
            if self.stop.is_set():
                return self.summary(0)
            print(f"fsw: no time from the {self.time_source} time source within "
                  f"{self.options.time_lock_timeout_s:g} s: flying on the FSW clock",
                  flush=True)
        self._clock_events(clk)

        def next_tick() -> int:
            return max(0, (clk.now_ns() - phase) // tick + 1) * tick

        t_ns = next_tick()
        if end_ns is not None:
            end_ns += t_ns  # flight time counts from the first cycle
        steps, epoch = clk.steps, clk.epoch
        last_t = -1
        while not self.stop.is_set():
            ok = clk.sleep_until(t_ns + phase)
            self._clock_events(clk)
            if not ok:
                if clk.final:
                    print(f"fsw: t = {clk.now_ns() / NS_PER_S:.1f} s: run ending (the "
                          f"simulator's last time edge): stopping in {self.mode.name}",
                          flush=True)
                break
            if clk.steps != steps:
                steps = clk.steps
                # the samples' cycle stamps across a step do not give their intervals
                self._late_read = True
                new_t = next_tick()
                restarted = clk.epoch != epoch
                if restarted or new_t < last_t - self.MAX_BACK_STEP_NS:
                    # a new time base: a restarted simulator, or time far back
                    epoch = clk.epoch
                    self._epoch += 1
                    self.io.rx_timing.reset_reads()
                    if restarted and self.time_source == "sim":
                        self._reopen_links()  # the old simulator's ends are gone
                    self.new_time_base(new_t)
                    if end_ns is not None:
                        end_ns = new_t + (end_ns - max(last_t, 0))
                    last_t = new_t - tick
                # a small step back: the next cycle waits until the clock is there again
                t_ns = max(new_t, last_t + tick)
                continue
            self.executive.cycle(t_ns)
            self.io.flush()
            self._sync_request(clk)
            self.cycles += 1
            last_t = t_ns
            if end_ns is not None and t_ns >= end_ns:
                break
            t_ns += tick
        if self.cycles:
            self.save_store(last_t)
        return self.summary(max(last_t, 0))

    def realtime_points(self) -> list[tuple[str, float]]:
        """Real-time telemetry of the last second (none in lockstep): the console's real
        time panel and alarms."""
        clk = self.clock
        if not isinstance(clk, DisciplinedClock):
            return []
        st = clk.state
        out = [("fsw.cycle_late_ms", clk.stats.take_recent_max_ns() / 1e6),
               ("fsw.overrun_pct", 100.0 * clk.stats.overruns / max(self.cycles, 1)),
               ("fsw.clock_steps", float(clk.steps)),
               ("fsw.time_holdover", 1.0 if st.holdover else 0.0)]
        if clk.offsets_ns and st.edges > clk.config.settle_edges:
            out.append(("fsw.clock_offset_ms", clk.offsets_ns[-1] / 1e6))
        return out

    def realtime_quality(self) -> dict[str, object]:
        """Real-time figures of this run as the FSW saw them (summary)."""
        import numpy as np

        clk = self.clock
        if not isinstance(clk, DisciplinedClock):
            return {}
        off = np.abs(np.asarray(clk.offsets_ns[3:] or [0], dtype=float)) / 1e6
        exact = np.abs(np.asarray(clk.exact_offsets_ns[3:], dtype=float)) / 1e6
        st = clk.state
        wake = clk.stats.summary()
        return {
            "time_source": self.time_source, "speed": clk.speed,
            "cpu_s": host_cpu_s(), "wall_s": self._wall.elapsed_s(),
            "clock_offset_ms": {"p50": float(np.percentile(off, 50)),
                                "p99": float(np.percentile(off, 99)),
                                "max": float(off.max()), "edges": st.edges},
            "clock_offset_exact_ms": ({"p50": float(np.percentile(exact, 50)),
                                       "p99": float(np.percentile(exact, 99)),
                                       "max": float(exact.max()), "edges": int(exact.size)}
                                      if exact.size else None),
            "path_delay_ms": _path_delay_figures(clk),
            "clock_steps": clk.steps, "clock_outliers": st.outliers,
            "holdovers": st.holdovers, "rate_ppm": st.rate * 1e6,
            "cycle_start_jitter_us": {k: wake[k] for k in ("p50_us", "p99_us", "max_us")},
            "overruns": wake["overruns"],
            "devices": self.io.rx_timing.summary(
                {d.name: d.port.device.period_ns for d in self.io.drivers}),
        }

    def run_lockstep(self) -> FswSummary:
        stop = self.stop
        end_ns = None if self.options.duration_s is None else round(
            self.options.duration_s * NS_PER_S)
        t_ns = 0
        while not stop.is_set():
            try:
                if not self.clock.sleep_until(t_ns):
                    if isinstance(self.clock, (LockstepClock, HoldoverFollowerClock)) \
                            and self.clock.final:
                        self.io.receive(self.clock.now_ns())  # frames of the final tick
                    break
            except StopRequested:
                break
            if isinstance(self.clock, HoldoverFollowerClock):
                t_ns = self.clock.now_ns()
                if self.clock.epoch != self._epoch:
                    self._epoch = self.clock.epoch
                    self.new_time_base(t_ns)
                elif self.clock.lost and not self.holding:
                    self.enter_holdover(t_ns)
                elif self.holding and not self.clock.lost:  # same leader, time went on
                    self.holding = False
            elif isinstance(self.clock, LockstepClock):
                t_ns = self.clock.now_ns()
            self.executive.cycle(t_ns)
            self.io.flush()  # real time: the cycle's frames leave now
            self.cycles += 1
            if end_ns is not None and t_ns >= end_ns:
                break
            if self._downlink_jobs and self._transport is not None and isinstance(
                    self.clock, (LockstepClock, HoldoverFollowerClock)):
                # the simulator steps on now; the downlink is sent meanwhile
                self.clock.ack()
                self._downlink_in_slack(self._transport.tick_waiting)
            t_ns += self._tick_ns
        self._drain_downlink()
        if self.cycles:
            self.save_store(t_ns)  # clean exit
        return self.summary(t_ns)

    def summary(self, t_ns: int) -> FswSummary:
        self._drain_downlink()
        p50, p99 = self.cycle_percentiles()
        return FswSummary(
            flight_time_s=t_ns / NS_PER_S, cycles=self.cycles, overruns=self.overruns,
            mode=self.mode.name,
            frames_tx=self.io.tx_counts(), frames_rx=self.io.rx_counts(),
            accepted=self.accepted(), rejected=self.rejected(),
            commands_sent=self.io.commands_sent, command_digest=self.io.command_digest,
            cycle_p50_us=p50, cycle_p99_us=p99,
            link=self.link.stats if self.link is not None else {},
            downlink_steps=dict(self.downlink_steps),
            leader_losses=self.leader_losses, new_time_bases=self._epoch,
            boots=self.restored.boots if self.restored is not None else 0,
            orbits=list(self.orbits),
            safe_entries=self.last_gnc.safe_entries if self.last_gnc is not None else 0,
            nav_resets=self.last_gnc.nav_resets if self.last_gnc is not None else 0,
            saturation_forecast=list(self.first_forecast),
            safe_gave_up=bool(self.last_gnc.safe_gave_up) if self.last_gnc is not None
            else False,
            realtime=self.realtime_quality(),
        )

    def close(self) -> None:
        for name in ("_time_sub", "_sync_sub", "_sync_pub"):
            ent = getattr(self, name, None)
            if ent is not None:
                ent.undeclare()
        if self.link is not None:
            self.link.close()
        self.io.close()
        if self._transport is not None:
            self._transport.close()
        pub, self._event_pub = self._event_pub, None
        if pub is not None:
            pub.undeclare()


__all__ = ["FlightSoftware", "FswOptions", "FswSummary", "gnc_inputs"]
