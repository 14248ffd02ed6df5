"""What the GNC reads, keeps and produces per cycle: inputs, state, commands, telemetry."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from fsw import fdir, modes
from fsw.control.orbit_law import OrbitLawState
from fsw.gnc.common import IDENTITY, Quat, Vec3
from fsw.nav import NavState
from icd.events import FswEvent
from vleo_hil.messages import (
    GpsSample,
    GyroSample,
    MagnetometerSample,
    MagnetorquerStatus,
    Mode,
    PpuTelemetry,
    StarTrackerSample,
    SunSensorSample,
    WheelSample,
)


@dataclass(frozen=True, slots=True)
class GncInputs:
    """Latest sample of every device (None / empty: never received). Samples are in
    their sensor frames (the mountings are in :class:`GncConfig`)."""

    gyro: GyroSample | None = None
    star: tuple[StarTrackerSample, ...] = ()
    sun: tuple[SunSensorSample, ...] = ()
    mag: MagnetometerSample | None = None
    gps: GpsSample | None = None
    wheels: tuple[WheelSample, ...] = ()
    magnetorquer: MagnetorquerStatus | None = None
    ppu: PpuTelemetry | None = None
    #: drivers' own health flags (passed through to telemetry).
    device_ok: tuple[tuple[str, bool], ...] = ()
    #: real time: a read since the last step ran late past the next tick (a scheduling
    #: stall), a read took two samples of one device (a sender catching up), or the FSW
    #: clock stepped: the receive stamps do not give the intervals the samples span (the
    #: wheel tracking check skips them).
    samples_late: bool = False


@dataclass(frozen=True, slots=True)
class GncState:
    """Everything the GNC keeps between cycles."""

    nav: NavState | None = None
    mode: modes.ModeState = field(default_factory=modes.ModeState)
    ever_navigated: bool = False
    t_last_ns: int | None = None
    t_start_ns: int | None = None
    #: last sample time used per device key.
    last_ns: tuple[tuple[str, int], ...] = ()
    failed: tuple[str, ...] = ()
    tau_applied_B_Nm: Vec3 = (0.0, 0.0, 0.0)
    #: wheel momentum in body axes at mid-interval (h + ½ḣΔt), the filter's gyroscopic
    #: input for the next prediction [N m s].
    h_wheels_B_Nms: Vec3 = (0.0, 0.0, 0.0)
    B_prev_B_T: Vec3 | None = None
    orbit: OrbitLawState = field(default_factory=OrbitLawState)
    a_target_m: float | None = None
    e_target: float | None = None
    thruster_enabled: bool | None = None
    manual_voltage_V: float | None = None
    voltage_V: float = 1500.0
    gps_used_ns: int | None = None
    rejected_cycles: int = 0
    resets: int = 0
    transitions: int = 0
    #: ∫ q_vec dt of the VNB error [s].
    att_integral_s: Vec3 = (0.0, 0.0, 0.0)
    #: wheel tracking check: per wheel (t_ns, h [N m s]) of the last sample used, the
    #: commanded ḣ of the last two cycles [N m], cycles in a row off the command, and
    #: the keys of the wheels it failed (latched until the FSW restarts).
    wheel_h_prev: tuple[tuple[int, float], ...] | None = None
    wheel_hdot_cmd: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    wheel_off_track: tuple[int, ...] = (0, 0, 0, 0)
    wheels_latched: tuple[str, ...] = ()
    #: fault_flags of the last PPU telemetry (events on change)
    ppu_flags: int = 0
    #: whether the last GPS log had a fix (events on change; None before the first)
    gps_fix: bool | None = None
    #: fading-memory mean of the star-tracker NIS per degree of freedom, and the end of
    #: the degraded-hold tuning (GncConfig.sigma_alpha_degraded_radps2) [ns].
    nis_st_avg: float = 1.0
    degraded_until_ns: int = 0
    #: magnetorquer tracking check: the last two dipole commands (newest first), cycles
    #: in a row off per axis, and the axes it failed (latched until the FSW restarts).
    dipole_cmd_prev: tuple[Vec3, Vec3] | None = None
    mtq_off_track: tuple[int, int, int] = (0, 0, 0)
    mtq_axes_failed: tuple[bool, bool, bool] = (False, False, False)
    #: survival SAFE phase ("damping" / "sun"), the wheel-saturation forecast and the
    #: running per-orbit figures (fsw.fdir)
    safe_phase: str = "damping"
    safe_entries: int = 0
    #: filter resets in the current SAFE stay and the end of the filter's hold-off [ns]
    safe_nav_resets: int = 0
    nav_holdoff_until_ns: int = 0
    forecast: fdir.ForecastState = field(default_factory=fdir.ForecastState)
    orbit_stats: fdir.OrbitStats = field(default_factory=fdir.OrbitStats)


@dataclass(frozen=True, slots=True)
class GncCommands:
    """Actuator commands of one cycle."""

    hdot_Nm: tuple[float, float, float, float]
    dipole_B_Am2: Vec3
    ppu_voltage_V: float
    ppu_enable: bool


@dataclass(frozen=True, slots=True)
class GncTelemetry:
    """What the cycle did (estimator state, errors, elements, mode, health)."""

    t_ns: int
    mode: Mode
    mode_reason: str
    nav_valid: bool
    x: tuple[float, ...]
    sigma_err: tuple[float, ...]
    nis: tuple[float, ...]
    used: tuple[bool, ...]
    attitude_source: str
    q_VNB2B: Quat
    omega_BV_B_radps: Vec3
    pointing_err_deg: float
    a_osc_m: float
    e_osc: float
    a_mean_m: float
    e_mean: float
    a_target_m: float
    e_target: float
    voltage_V: float
    voltage_unclipped_V: float
    orbit_integral_ms: float
    thruster_enabled: bool
    h_RW_Nms: tuple[float, float, float, float]
    wheel_scale: float
    wheels_failed: tuple[bool, bool, bool, bool]
    wheel_saturated: bool
    dipole_B_Am2: Vec3
    failed: tuple[str, ...]
    device_ok: tuple[tuple[str, bool], ...]
    command_results: tuple[int, ...]
    #: the cycle's events as text (the human rendering of ``fsw_events``)
    events: tuple[str, ...]
    #: per command, why it got its result (downlinked with the ack); "" when nothing to say
    command_reasons: tuple[str, ...] = ()
    #: the control reference (GncConfig.reference) and the attitude error q_R2B to it
    #: (pointing_err_deg is 2 acos|q0| of this; equal to q_VNB2B for "vnb").
    reference: str = "vnb"
    q_R2B: Quat = IDENTITY
    #: |q| of the estimate before the last normalisation (1 for the MEKF by construction;
    #: the additive EKF's drift, docs/fsw_algorithms.md section 3).
    q_norm_before: float = 1.0
    #: FDIR: minutes until the fastest-growing wheel reaches the saturation limit (inf:
    #: none grows), the SAFE phase, failed holds since the last success, whether the FSW
    #: gave up re-acquiring, and the figures of the last completed orbit
    minutes_to_saturation: float = math.inf
    safe_phase: str = ""
    failed_holds: int = 0
    safe_gave_up: bool = False
    orbit: fdir.OrbitFigures | None = None
    #: SAFE entries from ACQUIRE/NOMINAL and filter resets since the start
    safe_entries: int = 0
    nav_resets: int = 0
    #: the cycle's typed events (icd/events.py), in stage order
    fsw_events: tuple[FswEvent, ...] = ()



def initial_state() -> GncState:
    return GncState()

