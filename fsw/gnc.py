"""The flight software's GNC cycle as one pure step (no I/O, no clock, no globals):

    state, commands, telemetry = gnc_step(state, inputs, t_ns, config, ground)

``inputs`` hold the latest samples of every device as plain :mod:`vleo_hil.messages`
messages (a sample is used once: only if its ``t_ns`` is newer than the last one used).
Order inside a cycle:

1. device watchdogs: a device whose last sample is older than its timeout is failed
   (it recovers when it speaks again);
2. ground commands (SET_MODE, THRUSTER_ENABLE, SET_VOLTAGE, SET_ORBIT_TARGET, PING);
3. navigation (fsw.nav.nav_step, MEKF by default): gyro, star trackers (sample times
   brought to ``t_ns`` with the gyro rate), the sun-sensor fallback (TRIAD from Sun +
   magnetometer against fsw.refmodels when no tracker is valid), GPS (propagated from its
   fix time to ``t_ns``); the torque of the previous cycle is the prediction input;
4. mode logic (fsw.modes);
5. control: SAFE/BOOT rate damping (wheels + ω × B dipole, B-dot without a gyro);
   ACQUIRE/NOMINAL PD law (42) on the error to the reference (VNB, or the wind-aligned
   frame with ``reference="wind"``) with the integral term and the magnetorquer
   feed-forward, allocation (44)-(46) over the healthy wheels, unloading dipole
   (47)-(49); NOMINAL with the thruster enabled: (57) on the mean elements (integral held
   when GPS is stale).

See docs/fsw.md.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from drivers.codecs.gsw600 import TORQUE_LSB_NM
from fsw import fdir, modes, refmodels, safe_mode
from fsw.control.actuators import (
    K_MT,
    H_MAX_WHEEL_Nms,
    M_MAX_Am2,
    allocate_wheels,
    bdot_dipole,
    gyro_damping_dipole,
    rate_damping_torque,
    unloading_dipole,
)
from fsw.control.attitude import C_RW, TUNED, AttitudeGains, INERTIA_kgm2, attitude_torque
from fsw.control.orbit_law import OrbitLawParams, OrbitLawState, law_elements, voltage_step
from fsw.control.reference import REFERENCES, reference_error, reference_frame
from fsw.nav import NavInputs, NavParams, NavState, derived_outputs, init_state, nav_step
from fsw.nav import models as nm
from icd.faults import describe_fault_flags
from vleo_hil.gnc import frames, quat
from vleo_hil.gnc.orbit import cross3, norm3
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

FloatArray = NDArray[np.float64]
Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]
IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)
NS = 1_000_000_000
RPM_TO_RADPS = 2.0 * math.pi / 60.0
DEG = math.pi / 180.0
#: The FSW's filter parameters (docs/fsw_algorithms.md section 2.2):
#: σ_a = 1.2e-3 m/s²: the gravity the J2 model omits (EGM2008 to degree 120 minus J2 at
#: 250 km: σ_u = 1.5e-4 m/s² per axis, correlation time τ ≈ 100 s) as the equivalent
#: white acceleration over the filter's memory with 1-Hz GPS (σ_gps = 1.5 m):
#: σ_a = (σ_u⁴ · 2 σ_gps)^(1/5) = 1.1e-3. The nav default 1e-4 left the position and
#: velocity blocks at NEES 353 / 784 (3 dof) in the full-fidelity 1-h run.
#: Angular acceleration and disturbance torque (docs/fsw_algorithms.md 2.2 and 2.5): the
#: filter carries the disturbance torque as a first-order Gauss-Markov state, so the white
#: σ_α of the hold is only what the FSW cannot know about its own actuation: each wheel
#: receives its torque rounded to the GSW-600 set-point resolution (uniform error,
#: σ = LSB/√12), through the pyramid to body axes and divided by the inertia.
SIGMA_ALPHA_HOLD_radps2: tuple[float, float, float] = tuple(  # type: ignore[assignment]
    float(v) for v in np.sqrt(np.diag(C_RW @ C_RW.T)) * TORQUE_LSB_NM / math.sqrt(12.0)
    / INERTIA_kgm2)
#: Disturbance-torque budget per reference attitude: (τ_d [s], stationary σ_d per body
#: axis [N m]), from the truth's aerodynamic torque with the panel-method table (the
#: simulator's model) over 1-h holds (docs/fsw_algorithms.md 2.5). σ_d covers the
#: largest mean torque of the axis (the wings' skin-friction pitch torque, −2.3e-5 to
#: −2.9e-5 N m in either attitude), or else the σ whose drift σ_d √(2/τ_d) matches the
#: torque's measured change over 10-300 s: VNB roll (crosswind on the wings) 3e-6 N m std,
#: 3e-8..1.5e-7 N m/√s; wind-aligned roll 8e-9 std, 1.4-1.9e-9 N m/√s. Yaw carries no
#: aerodynamic torque (truth below 1e-13 N m); its 3e-8 N m is a floor for what the
#: model leaves (at 1e-8 in the wind-aligned hold the yaw rate is optimistic, 1.2-1.3).
DISTURBANCE_BUDGET: dict[str, tuple[float, tuple[float, float, float]]] = {
    "vnb": (2e4, (3e-6, 3e-5, 3e-8)),
    "wind": (2e4, (1e-7, 3e-5, 3e-8)),
}
NAV_DEFAULTS = NavParams(sigma_accel_mps2=1.2e-3, sigma_alpha_radps2=2e-5,
                         sigma_alpha_axes_radps2=SIGMA_ALPHA_HOLD_radps2,
                         disturbance_tau_s=DISTURBANCE_BUDGET["vnb"][0],
                         sigma_disturbance_Nm=DISTURBANCE_BUDGET["vnb"][1])


def nav_defaults(reference: str = "vnb") -> NavParams:
    """The FSW's filter parameters for a reference attitude (its disturbance budget)."""
    tau_d, sigma_d = DISTURBANCE_BUDGET.get(reference, DISTURBANCE_BUDGET["vnb"])
    return dataclasses.replace(NAV_DEFAULTS, disturbance_tau_s=tau_d,
                               sigma_disturbance_Nm=sigma_d)


#: MAV_RESULT codes returned per ground command.
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4


class GroundRequest(Protocol):
    """A verified ground command (fsw.comms.link.GroundCommand satisfies this)."""

    @property
    def name(self) -> str: ...

    @property
    def args(self) -> Mapping[str, float]: ...


def _cannot_point_reason(inp: modes.ModeInputs) -> str:
    """Why a ground SET_MODE to a pointing mode was refused (see modes.can_point)."""
    return ("no navigation" if not inp.nav_healthy else "gyro failed" if not inp.gyro_ok
            else "fewer than 3 wheels" if inp.wheels_ok < 3 else "mode not allowed")


@dataclass(frozen=True, slots=True)
class Telecommand:
    """A plain ground command for in-process callers (name and args as in
    icd/teledict.py, e.g. ``Telecommand("SET_MODE", {"mode": 3})``)."""

    name: str
    args: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class GncConfig:
    """Everything fixed for a run.

    :param star_ids: tracker ids in the order of ``nav.q_B2S_st`` (the mountings).
    :param sun_q_B2S: (sensor id, mounting) of every sun sensor.
    :param timeouts_ns: watchdog timeout per device key (``gyro``, ``star<i>``,
        ``sun<i>``, ``mag``, ``gps``, ``wheel<i>``, ``mtq``, ``ppu``); devices not listed
        are not watched.
    """

    epoch_utc: datetime
    dt_s: float = 1.0
    #: filter parameters (NAV_DEFAULTS: σ_a and σ_α of the flight environment, see there).
    nav: NavParams = field(default_factory=lambda: NAV_DEFAULTS)
    filter_kind: str = "mekf"
    gains: AttitudeGains = TUNED
    star_ids: tuple[int, ...] = (1, 2)
    sun_q_B2S: tuple[tuple[int, Quat], ...] = ()
    mag_q_B2S: Quat = IDENTITY
    wheel_ids: tuple[int, ...] = (1, 2, 3, 4)
    wheel_inertia_kgm2: float = 3e-5
    timeouts_ns: tuple[tuple[str, int], ...] = ()
    orbit_law: OrbitLawParams = field(default_factory=OrbitLawParams)
    a_target_m: float = 6_611_000.0
    e_target: float = 0.0
    thruster_enabled: bool = False
    limits: modes.ModeLimits = field(default_factory=modes.ModeLimits)
    #: estimator health limits: attitude σ (norm of 3 axes) [rad], position σ [m].
    max_sigma_att_rad: float = 2.0 * DEG
    max_sigma_pos_m: float = 2000.0
    #: cycles in a row with every star/GPS update rejected before the filter is reset.
    max_rejected_cycles: int = 10
    #: tracker samples older than the step: "propagate" (rotate them to the step time with
    #: the filtered rate; its error σ_ω·lag is < 0.1 σ_st in VNB hold) or "update_at_sample"
    #: (a separate filter update at the sample time: exact, twice the prediction cost).
    tracker_time: str = "propagate"
    #: σ_α [rad/s²] of the rate prediction outside NOMINAL: slews sweep the aero torque
    #: through 1e-4..2e-4 N m (unknown to the filter), far above the VNB-hold value.
    sigma_alpha_slew_radps2: float = 1e-4
    #: white σ_α of a degraded hold [rad/s²]: while a wheel is failed, the attitude comes
    #: from the sun sensors, or the trackers' innovations say the model is off (their
    #: fading-memory NIS above ``nis_degraded``), and for ``degraded_hold_s`` after, the
    #: torque model is not trusted to the actuation resolution (the pre-disturbance-state
    #: hold value, robust in every fault test).
    sigma_alpha_degraded_radps2: float = 2e-5
    #: tracker NIS per degree of freedom, fading-memory mean over ``nis_memory_s``.
    nis_degraded: float = 2.0
    nis_memory_s: float = 30.0
    degraded_hold_s: float = 120.0
    #: GPS older than this holds the integral of (57) [s].
    gps_stale_s: float = 5.0
    #: the TRIAD sun-sensor quaternion measurement noise (Sun σ and field-model error) [rad].
    sigma_triad_rad: float = 1.0 * DEG
    #: initial 1σ error of a filter start from a star tracker / TRIAD attitude.
    sigma0_star: tuple[float, ...] = (10.0,) * 3 + (0.1,) * 3 + (1e-3,) * 3 + (3e-3,) * 3 + (
        2e-3,) * 3
    sigma0_triad_att_rad: float = 3.0 * DEG
    #: initial 1σ of the disturbance-torque state (filter option) [N m]: the torque budget
    #: of the worst attitude (the wings' pitch torque in VNB, 2.6e-5 N m).
    sigma0_disturbance_Nm: float = 3e-5
    safe_rate_gain_Nms: float = 0.02
    #: integral gain on q_vec of the VNB error [N m/s] (added to (42) below
    #: ``integral_below_deg``; stable for k_i < k_d k_p/(2I) = 2.4e-4) and its torque clamp.
    ki_Nms: float = 3e-5
    integral_below_deg: float = 5.0
    integral_max_Nm: float = 1e-4
    bdot_gain_Am2sT: float = 2e5
    #: attitude reference of ACQUIRE/NOMINAL: "vnb" (docs/model.md (5)-(7), default) or "wind"
    #: (x_B into the estimated co-rotating relative wind: minimum wing torque, see
    #: fsw.control.reference and docs/fsw_algorithms.md section 4.2).
    reference: str = "vnb"
    #: unloading gain k_MT of (47) [1/s] (docs/model.md default 8.7e-4) and the magnetorquer
    #: dipole limit per axis [A m²] (GST-600: 0.3) used by every dipole law.
    k_MT_per_s: float = K_MT
    dipole_max_Am2: float = M_MAX_Am2
    #: ACQUIRE/NOMINAL: subtract the commanded unloading torque m × B (measured field) from
    #: the wheel torque of (42) (feed-forward). Without it the attitude integrator learns
    #: m × B too, and the filter's torque input counted it twice (aero pitch residual
    #: 9e-6 N m in the winged 20-min run): docs/fsw_algorithms.md section 2.2.
    mtq_feedforward: bool = True
    #: wheel tracking check: a wheel whose momentum change between two of its samples
    #: departs from the commanded rate × time by more than ``wheel_track_tol_Nms`` plus
    #: 10 % of the command (plus a quarter of the command change, for the command's
    #: one-tick latency) in ``wheel_track_cycles`` cycles in a row (or by 50 times that in
    #: one) is failed and latched (seized bearing, torque limit, friction): allocation
    #: continues on the others.
    wheel_track_tol_Nms: float = 2e-6
    wheel_track_cycles: int = 3
    #: magnetorquer tracking check: an axis whose reported dipole (GST-600 status)
    #: matches neither of the last two commands within ``mtq_track_tol_Am2`` plus 5 % in
    #: ``mtq_track_cycles`` cycles in a row is failed and latched (an open rod); its
    #: command is then zero, so the feed-forward and the filter's torque input count
    #: only the dipole that acts.
    mtq_track_tol_Am2: float = 0.02
    mtq_track_cycles: int = 3
    #: survival SAFE control (fsw.safe_mode: B-dot, sun pointing on the magnetorquers,
    #: wheel spin-down) and the wheel-saturation forecast (fsw.fdir; its limit is the
    #: mode logic's saturation fraction of the wheel momentum limit)
    safe: safe_mode.SafeParams = field(default_factory=safe_mode.SafeParams)
    #: SAFE: σ_α of the rate prediction [rad/s²] (a tumbling or sun-pointing body sweeps
    #: the aero torque through up to 2e-4 N m: 1.4e-3 rad/s² about z), and the filter's
    #: hold-off after a reset in SAFE [s] (doubling per reset, capped)
    sigma_alpha_safe_radps2: float = 2e-3
    nav_holdoff_s: float = 600.0
    nav_holdoff_max_s: float = 3600.0
    forecast_sample_s: float = 30.0
    forecast_window: int = 40
    forecast_warn_min: float = 30.0

    def __post_init__(self) -> None:
        if self.reference not in REFERENCES:
            raise ValueError(f"GncConfig.reference: one of {REFERENCES}, got "
                             f"{self.reference!r}")
        if not (math.isfinite(self.k_MT_per_s) and self.k_MT_per_s >= 0):
            raise ValueError(f"GncConfig.k_MT_per_s: non-negative, got {self.k_MT_per_s!r}")
        if not (math.isfinite(self.dipole_max_Am2) and self.dipole_max_Am2 > 0):
            raise ValueError(f"GncConfig.dipole_max_Am2: positive, got "
                             f"{self.dipole_max_Am2!r}")
        if not (math.isfinite(self.dt_s) and self.dt_s > 0):
            raise ValueError(f"GncConfig.dt_s: must be positive, got {self.dt_s!r}")
        if self.filter_kind not in ("ekf", "mekf"):
            raise ValueError(f"GncConfig.filter_kind: 'ekf' or 'mekf', got "
                             f"{self.filter_kind!r}")
        if self.filter_kind == "ekf" or self.nav.disturbance_tau_s is None:
            # a 16-state filter (the paper's EKF always) has no disturbance state: it takes
            # the integrator's estimate as a torque input and the scalar white σ_α of the
            # hold, not the actuation-resolution σ_α that belongs to the disturbance state
            axes = self.nav.sigma_alpha_axes_radps2
            object.__setattr__(self, "nav", dataclasses.replace(
                self.nav, disturbance_tau_s=None,
                sigma_alpha_axes_radps2=None if axes == SIGMA_ALPHA_HOLD_radps2 else axes))
        if len(self.star_ids) != len(self.nav.q_B2S_st):
            raise ValueError(f"GncConfig.star_ids: {len(self.star_ids)} ids for "
                             f"{len(self.nav.q_B2S_st)} mountings in nav.q_B2S_st")
        if len(self.wheel_ids) != C_RW.shape[1]:
            raise ValueError(f"GncConfig.wheel_ids: expected {C_RW.shape[1]} wheels")
        if self.a_target_m <= 6378e3 or not (0.0 <= self.e_target < 0.1):
            raise ValueError("GncConfig: a_target_m above the Earth and 0 <= e_target < 0.1")
        if self.tracker_time not in ("propagate", "update_at_sample"):
            raise ValueError(f"GncConfig.tracker_time: 'propagate' or 'update_at_sample', "
                             f"got {self.tracker_time!r}")
        if len(self.sigma0_star) != 15:
            raise ValueError("GncConfig.sigma0_star: 15 values")

    @classmethod
    def from_harness(cls, harness: object, **overrides: object) -> GncConfig:
        """Mountings, rates and watchdog timeouts from a :class:`vleo_hil.harness.Harness`
        (timeout: three sample periods plus one control period)."""
        h = harness
        dt_s = 1.0 / float(h.control_rate_Hz)  # type: ignore[attr-defined]
        dt_ns = round(dt_s * NS)
        counts: dict[str, int] = {}
        stars: list[tuple[int, Quat]] = []
        suns: list[tuple[int, Quat]] = []
        mag_q: Quat = IDENTITY
        timeouts: list[tuple[str, int]] = []
        keys = {"mpu3300": "gyro", "twinkle": "star", "fss": "sun", "m315": "mag",
                "oem719": "gps", "gsw600": "wheel", "gst600": "mtq", "ppu": "ppu"}
        for dev in h.devices.values():  # type: ignore[attr-defined]
            counts[dev.kind] = counts.get(dev.kind, 0) + 1
            i = counts[dev.kind]
            base = keys.get(dev.kind)
            if base is None:
                continue
            key = base + (str(i) if base in ("star", "sun", "wheel") else "")
            timeouts.append((key, 3 * dev.period_ns + dt_ns))
            if dev.kind == "twinkle":
                stars.append((i, tuple(dev.q_B2S)))
            elif dev.kind == "fss":
                suns.append((i, tuple(dev.q_B2S)))
            elif dev.kind == "m315":
                mag_q = tuple(dev.q_B2S)
        nav = overrides.pop("nav", None)
        if not isinstance(nav, NavParams):
            nav = nav_defaults(str(overrides.get("reference", "vnb")))
        nav = dataclasses.replace(nav, dt_s=dt_s, q_B2S_st=tuple(q for _, q in stars))
        kw: dict[str, object] = dict(
            epoch_utc=h.epoch_utc, dt_s=dt_s, nav=nav,  # type: ignore[attr-defined]
            star_ids=tuple(i for i, _ in stars), sun_q_B2S=tuple(suns), mag_q_B2S=mag_q,
            timeouts_ns=tuple(timeouts))
        kw.update(overrides)
        return cls(**kw)  # type: ignore[arg-type]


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


# --------------------------------------------------------------------------- helpers


def _a(x: Sequence[float]) -> FloatArray:
    return np.asarray(x, dtype=float)


def _t3(a: FloatArray) -> Vec3:
    return (float(a[0]), float(a[1]), float(a[2]))


def _t4(a: FloatArray) -> tuple[float, float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]), float(a[3]))


def _exp_q(phi: FloatArray) -> FloatArray:
    n = norm3(phi)
    return quat.from_axis_angle(phi, n) if n > 1e-15 else quat.IDENTITY.copy()


def triad_q_ECI2B(s_B: FloatArray, B_B: FloatArray, s_ECI: FloatArray, B_ECI: FloatArray
                  ) -> FloatArray:
    """TRIAD attitude q_ECI2B: Sun exact (primary), field fixes the roll about it."""
    def frame(a: FloatArray, b: FloatArray) -> FloatArray:
        t1 = a / norm3(a)
        t2 = cross3(a, b)
        n2 = norm3(t2)
        if n2 < 1e-6 * norm3(a) * norm3(b):
            raise ValueError("TRIAD: Sun and field directions are parallel")
        t2 = t2 / n2
        return np.column_stack((t1, t2, cross3(t1, t2)))

    C = frame(s_B, B_B) @ frame(s_ECI, B_ECI).T  # v_B = C v_ECI
    return quat.normalize(quat.from_dcm(C))


def _fresh(last: dict[str, int], key: str, t_ns: int) -> bool:
    if t_ns > last.get(key, -1):
        last[key] = t_ns
        return True
    return False


def _year(epoch: datetime, t_ns: int) -> float:
    return refmodels.decimal_year(epoch.astimezone(UTC)) + t_ns / NS / (365.25 * 86400.0)


_TS_CACHE: dict[datetime, frames.TimeScales] = {}


def _time_scales(epoch: datetime) -> frames.TimeScales:
    ts = _TS_CACHE.get(epoch)
    if ts is None:
        ts = frames.TimeScales(epoch)
        _TS_CACHE[epoch] = ts
    return ts


@functools.lru_cache(maxsize=16)
def _nav_params(p: NavParams, sigma_alpha: float | None, sigma_ss: float | None) -> NavParams:
    """The filter parameters of one cycle (cached: NavParams validates on construction)."""
    if sigma_alpha is not None:
        p = dataclasses.replace(p, sigma_alpha_radps2=sigma_alpha, sigma_alpha_axes_radps2=None)
    if sigma_ss is not None:
        p = dataclasses.replace(p, sigma_ss_rad=sigma_ss)
    return p


def _forecast_params(cfg: GncConfig) -> fdir.ForecastParams:
    return _forecast_params_of(cfg.limits.saturation_fraction * H_MAX_WHEEL_Nms,
                               cfg.forecast_sample_s, cfg.forecast_window,
                               cfg.forecast_warn_min)


@functools.lru_cache(maxsize=8)
def _forecast_params_of(h_limit: float, sample_s: float, window: int, warn_min: float
                        ) -> fdir.ForecastParams:
    return fdir.ForecastParams(h_limit, sample_s, window, warn_min)


def initial_state() -> GncState:
    return GncState()


# --------------------------------------------------------------------------- the step


def _mtq_tracking(state: GncState, inputs: GncInputs, cfg: GncConfig, silent: set[str],
                  events: list[str]) -> tuple[tuple[int, int, int], tuple[bool, bool, bool]]:
    """The magnetorquer tracking check (GncConfig.mtq_track_*): does each axis produce the
    dipole commanded to it? Compares a fresh GST-600 status with the last two commands
    (the status may precede the newest one being applied)."""
    off = list(state.mtq_off_track)
    failed = list(state.mtq_axes_failed)
    m = inputs.magnetorquer
    cmd = state.dipole_cmd_prev
    fresh = m is not None and m.t_ns > dict(state.last_ns).get("mtq", -1)
    if m is None or cmd is None or not fresh or "mtq" in silent:
        return state.mtq_off_track, state.mtq_axes_failed
    for i, ax in enumerate("xyz"):
        if failed[i]:
            continue
        rep, c0, c1 = float(m.dipole_B_Am2[i]), cmd[0][i], cmd[1][i]
        tol = cfg.mtq_track_tol_Am2 + 0.05 * max(abs(c0), abs(c1))
        off[i] = off[i] + 1 if min(abs(rep - c0), abs(rep - c1)) > tol else 0
        if off[i] >= cfg.mtq_track_cycles:
            failed[i] = True
            events.append(f"mtq axis {ax} failed (not producing its dipole: reports "
                          f"{rep:.3g} A m2, commanded {c0:.3g} A m2)")
    return (off[0], off[1], off[2]), (failed[0], failed[1], failed[2])


def _rate_jump_supports_dump(state: GncState, inputs: GncInputs, cfg: GncConfig, j: int,
                             dh_Nms: float, dt: float) -> bool:
    """Does the gyro see the body-rate jump a wheel's momentum jump ``dh_Nms`` implies?

    A seizing bearing dumps the wheel's momentum into the body within a step,
    Δω = −I⁻¹ c_j Δh (0.03 rad/s from 4000 rpm, 35 σ of the gyro); a corrupted speed
    sample (a flipped bit that passes the frame checks) moves nothing. The measured rate
    (gyro minus the estimated bias) is compared with the filter's prediction without and
    with the jump; without a usable gyro or filter the jump is believed."""
    nav = state.nav
    gyro = inputs.gyro
    if nav is None or gyro is None:
        return True
    w_prev = nav.x[nm.IW]
    inertia = cfg.nav.inertia_kgm2
    w_pred = w_prev + _a(state.tau_applied_B_Nm) / np.asarray(inertia) * dt
    w_meas = _a(gyro.omega_B_radps) - nav.x[nm.IB]
    w_dump = w_pred - C_RW[:, j] * dh_Nms / np.asarray(inertia)
    return bool(norm3(w_meas - w_dump) < norm3(w_meas - w_pred))


def _wheel_tracking(state: GncState, inputs: GncInputs, cfg: GncConfig, silent: set[str],
                    events: list[str]
                    ) -> tuple[tuple[tuple[int, float], ...] | None, tuple[int, ...],
                               tuple[str, ...], FloatArray, tuple[int, ...]]:
    """The wheel tracking check (GncConfig.wheel_track_*): does each wheel's momentum
    follow the ḣ commanded to it? Compares h(t_k) − h(t_{k−1}) of its two latest samples
    with ḣ_cmd (t_k − t_{k−1}). Skipped for a silent wheel, across a gap in its samples
    (the commands of the gap are not the last one: after a bus outage the first sample
    is compared with nothing), and near full speed (a saturated wheel stops accelerating
    by design). A jump far beyond any command fails the wheel at once only if the gyro
    sees the body-rate jump it implies; otherwise the sample is rejected as corrupted
    (its wheel id is returned, and its previous sample is kept). Skipped for samples read
    late (``inputs.samples_late``) and for the next interval."""
    if inputs.samples_late:
        # a stall is not a wheel fault: nothing is compared now, nor against these
        # samples next step (their stamps are not their times); the counts stand
        return (tuple((-1, math.nan) for _ in cfg.wheel_ids), state.wheel_off_track,
                state.wheels_latched, np.zeros(len(cfg.wheel_ids)), ())
    samples = {w.wheel_id: w for w in inputs.wheels if w.wheel_id in cfg.wheel_ids}
    prev, cmd = state.wheel_h_prev, state.wheel_hdot_cmd
    now = [(samples[i].t_ns, cfg.wheel_inertia_kgm2 * samples[i].speed_rpm * RPM_TO_RADPS)
           if i in samples else (prev[j] if prev is not None else (-1, math.nan))
           for j, i in enumerate(cfg.wheel_ids)]
    off = list(state.wheel_off_track)
    latched = list(state.wheels_latched)
    rejected: list[int] = []
    #: momentum a wheel took unexpectedly over the last interval, for the failing cycle
    #: (a seizing bearing dumps its momentum into the body) [N m s, wheel axes]
    dh_unexpected = np.zeros(len(cfg.wheel_ids))
    gap_ns = 1.5 * cfg.dt_s * NS
    if prev is not None and cmd is not None:
        for j, wid in enumerate(cfg.wheel_ids):
            key = f"wheel{wid}"
            (t1, h1), (t0, h0) = now[j], prev[j]
            if key in latched or key in silent or t1 <= t0 or t0 < 0:
                continue
            if max(abs(h0), abs(h1)) > 0.97 * H_MAX_WHEEL_Nms or t1 - t0 > gap_ns:
                off[j] = 0
                continue
            dt = (t1 - t0) / NS
            expected = cmd[0][j] * dt
            tol = (cfg.wheel_track_tol_Nms + 0.1 * abs(cmd[0][j]) * dt
                   + 0.25 * abs(cmd[0][j] - cmd[1][j]) * dt)
            resid = abs((h1 - h0) - expected)
            if resid > 50.0 * tol:
                # a bearing seizing dumps the wheel's momentum within a step: fail at once,
                # if the body felt it
                if not _rate_jump_supports_dump(state, inputs, cfg, j, (h1 - h0) - expected,
                                                dt):
                    rejected.append(wid)
                    now[j] = prev[j]
                    continue
                off[j] = cfg.wheel_track_cycles
            elif resid > tol:
                off[j] += 1
            else:
                off[j] = 0
            if off[j] >= cfg.wheel_track_cycles:
                latched.append(key)
                dh_unexpected[j] = (h1 - h0) - expected
                events.append(f"{key} failed (not following its torque command: "
                              f"dh {h1 - h0:.3g} N m s, commanded {expected:.3g} N m s "
                              f"over {dt:.2f} s)")
    return (tuple(now), tuple(off), tuple(sorted(latched)), dh_unexpected,
            tuple(rejected))


#: orbit targets the FSW accepts (ground command SET_ORBIT_TARGET and the on-board
#: store): semi-major axis above 100 km and below 2000 km altitude, near-circular
A_TARGET_MIN_M = 6478e3
A_TARGET_MAX_M = 8378e3
E_TARGET_MAX = 0.1


def orbit_target_ok(a_m: float, e: float) -> bool:
    return A_TARGET_MIN_M < a_m <= A_TARGET_MAX_M and 0.0 <= e < E_TARGET_MAX


def gnc_step(state: GncState, inputs: GncInputs, t_ns: int, config: GncConfig,
             ground: Sequence[GroundRequest] = ()) -> tuple[GncState, GncCommands,
                                                            GncTelemetry]:
    """One GNC cycle at ``t_ns`` (see the module docstring)."""
    if not isinstance(t_ns, int) or t_ns < 0:
        raise ValueError(f"t_ns: a non-negative integer, got {t_ns!r}")
    if state.t_last_ns is not None and t_ns <= state.t_last_ns:
        raise ValueError(f"t_ns {t_ns} not after the previous cycle {state.t_last_ns}")
    cfg = config
    p = cfg.nav
    ts = _time_scales(cfg.epoch_utc)
    events: list[str] = []
    t_start = t_ns if state.t_start_ns is None else state.t_start_ns
    dt = cfg.dt_s if state.t_last_ns is None else (t_ns - state.t_last_ns) / NS
    last = dict(state.last_ns)

    # ---- 1. fresh samples and watchdogs
    gyro = inputs.gyro if inputs.gyro is not None and _fresh(last, "gyro", inputs.gyro.t_ns) \
        else None
    stars = {s.tracker_id: s for s in inputs.star if _fresh(last, f"star{s.tracker_id}", s.t_ns)}
    suns = [s for s in inputs.sun if _fresh(last, f"sun{s.sensor_id}", s.t_ns)]
    if inputs.mag is not None:
        _fresh(last, "mag", inputs.mag.t_ns)
    gps = inputs.gps if inputs.gps is not None and _fresh(last, "gps", inputs.gps.t_ns) \
        else None
    gps_fix = state.gps_fix
    if gps is not None and bool(gps.valid) != gps_fix:
        if gps_fix is not None or not gps.valid:
            events.append("gps fix" if gps.valid else "gps no fix (receiver reports no "
                          "solution: orbit estimate propagated)")
        gps_fix = bool(gps.valid)
    for w in inputs.wheels:
        _fresh(last, f"wheel{w.wheel_id}", w.t_ns)
    if inputs.magnetorquer is not None:
        _fresh(last, "mtq", inputs.magnetorquer.t_ns)
    ppu_flags = state.ppu_flags
    if inputs.ppu is not None:
        _fresh(last, "ppu", inputs.ppu.t_ns)
        ppu_flags = int(inputs.ppu.fault_flags)
        if ppu_flags != state.ppu_flags:
            events.append(f"ppu fault flags {describe_fault_flags(ppu_flags)}")
    failed = tuple(sorted(k for k, tmo in cfg.timeouts_ns
                          if t_ns - max(last.get(k, -1), t_start) > tmo))
    for k in sorted(set(failed) - set(state.failed)):
        events.append(f"{k} failed (silent)")
    for k in sorted(set(state.failed) - set(failed)):
        events.append(f"{k} recovered")
    fset = set(failed)
    gyro_ok = "gyro" not in fset
    mag_ok = "mag" not in fset and inputs.mag is not None
    mtq_ok = "mtq" not in fset
    wheel_h_prev, off_track, latched, dh_unexp, wheel_bad = _wheel_tracking(
        state, inputs, cfg, fset, events)
    for wid in wheel_bad:
        events.append(f"wheel{wid} sample rejected (momentum jump without a body-rate jump)")
    mtq_off, mtq_failed = _mtq_tracking(state, inputs, cfg, fset, events)
    mtq_live = np.array([0.0 if f else 1.0 for f in mtq_failed])  # open rods: no dipole
    wheels_failed = tuple(f"wheel{i}" in fset or f"wheel{i}" in latched for i in cfg.wheel_ids)

    # ---- 2. ground commands
    mstate = state.mode
    a_tgt = cfg.a_target_m if state.a_target_m is None else state.a_target_m
    e_tgt = cfg.e_target if state.e_target is None else state.e_target
    thr = cfg.thruster_enabled if state.thruster_enabled is None else state.thruster_enabled
    manual_V = state.manual_voltage_V
    orbit_state = state.orbit
    results: list[int] = []
    reasons: list[str] = []  # per command: why (downlinked with the ack, docs/ground.md)
    pending_modes: list[tuple[int, Mode]] = []
    for cmd in ground:
        name, args = cmd.name, cmd.args
        why = ""
        try:
            if name == "SET_MODE":
                pending_modes.append((len(results), Mode(int(args["mode"]))))
                results.append(ACCEPTED)
            elif name == "THRUSTER_ENABLE":
                thr = bool(round(float(args["enable"])))
                results.append(ACCEPTED)
                why = f"thruster {'enabled' if thr else 'disabled'}"
                events.append(f"{why} by ground")
            elif name == "SET_VOLTAGE":
                v = float(args["voltage_V"])
                lo_V, hi_V = cfg.orbit_law.phi_min_V, cfg.orbit_law.phi_max_V
                if not (lo_V <= v <= hi_V):
                    results.append(DENIED)
                    why = f"{v:g} V outside [{lo_V:g}, {hi_V:g}] V"
                else:
                    manual_V = v
                    results.append(ACCEPTED)
                    why = f"voltage {v:g} V"
            elif name == "SET_ORBIT_TARGET":
                a_new, e_new = float(args["a_target_km"]) * 1e3, float(args["e_target"])
                if not orbit_target_ok(a_new, e_new):
                    results.append(DENIED)
                    why = "a <= 6478 km or e outside [0, 0.1)"
                else:
                    a_tgt, e_tgt, manual_V = a_new, e_new, None
                    orbit_state = OrbitLawState()
                    results.append(ACCEPTED)
                    why = f"target a={a_new / 1e3:.1f} km e={e_new:.4g}"
                    events.append(f"orbit target a={a_new / 1e3:.1f} km e={e_new:.4g}")
            elif name == "PING":
                results.append(ACCEPTED)
            else:
                results.append(UNSUPPORTED)
                why = f"unknown command {name}"
        except (KeyError, ValueError) as exc:
            results.append(DENIED)
            why = f"bad argument {exc}"
        reasons.append(why)

    # ---- 3. navigation
    # the filter estimates the disturbance torque itself (MEKF option): the controller
    # takes its feed-forward from that estimate, and the integrator's output is not
    # passed to the filter as a known torque (docs/fsw_algorithms.md 2.5)
    dist_state = cfg.filter_kind == "mekf" and p.n_state == 19
    degraded_until = state.degraded_until_ns
    nav = state.nav
    w_meas = None if gyro is None or not gyro_ok else _a(gyro.omega_B_radps)
    # body rate for bringing a tracker sample to another time: the filtered estimate
    # (the raw gyro's 0.05 deg/s noise times a 0.5 s lag would be twice the tracker σ)
    w_for_prop = nav.x[nm.IW] if nav is not None else w_meas
    C_now = ts.C_ECI2ECEF(t_ns)
    valid_st = {sid: s for sid, s in stars.items()
                if s.valid and f"star{sid}" not in fset and sid in cfg.star_ids}
    t_star = max((s.t_ns for s in valid_st.values()), default=t_ns)
    # a tracker sample from inside the last cycle gets its own filter update at its time
    split = (cfg.tracker_time == "update_at_sample" and nav is not None
             and state.t_last_ns is not None and state.t_last_ns < t_star < t_ns)
    t_ref = t_star if split else t_ns
    q_st: list[FloatArray | None] = []
    for sid, mount in zip(cfg.star_ids, p.q_B2S_st, strict=True):
        s = valid_st.get(sid)
        if s is None:
            q_st.append(None)
            continue
        q = quat.normalize(_a(s.q_ECI2S))
        lag = (t_ref - s.t_ns) / NS
        if w_for_prop is not None and lag != 0.0:
            m = _a(mount)
            dq = quat.multiply(quat.multiply(quat.conjugate(m), _exp_q(w_for_prop * lag)), m)
            q = quat.normalize(quat.multiply(q, dq))
        q_st.append(q)
    s_B = None
    sun_vecs = []
    for ss in suns:
        if ss.valid and f"sun{ss.sensor_id}" not in fset:
            mount_s = dict(cfg.sun_q_B2S).get(ss.sensor_id, IDENTITY)
            vs = quat.rotate(quat.conjugate(_a(mount_s)), _a(ss.sun_S))
            if norm3(vs) > 0.5:
                sun_vecs.append(vs / norm3(vs))
    if sun_vecs:
        sv = np.sum(sun_vecs, axis=0)
        s_B = sv / norm3(sv)
    B_B = None
    if inputs.mag is not None and mag_ok:
        B_B = quat.rotate(quat.conjugate(_a(cfg.mag_q_B2S)), _a(inputs.mag.B_S_T))
        if norm3(B_B) < 1e-7:
            B_B = None
    r_gps_ECEF = None
    r_gps_ECI = v_gps_ECI = None
    if gps is not None and gps.valid and "gps" not in fset:
        C_fix = ts.C_ECI2ECEF(gps.t_ns)
        r_fix = frames.r_ECEF_to_ECI(_a(gps.r_ECEF_m), C_fix)
        v_fix = frames.v_ECEF_to_ECI(_a(gps.r_ECEF_m), _a(gps.v_ECEF_mps), C_fix)
        lag = (t_ns - gps.t_ns) / NS
        acc = refmodels.gravity_J2_mps2(r_fix, p.mu_m3ps2, p.J2, p.R_E_m)
        r_gps_ECI = r_fix + v_fix * lag + 0.5 * acc * lag * lag
        v_gps_ECI = v_fix + acc * lag
        r_gps_ECEF = C_now @ r_gps_ECI

    def sun_ref(r_ECI: FloatArray) -> tuple[FloatArray, FloatArray]:
        s_N = refmodels.sun_direction_ECI(ts.tt_days_since_j2000(t_ns), r_ECI)
        B_N = refmodels.field_ECI_T(r_ECI, C_now, _year(cfg.epoch_utc, t_ns))
        return s_N, B_N

    nav_out = None
    source = "none"
    if nav is None and t_ns < state.nav_holdoff_until_ns:
        pass  # SAFE after a reset: the filter stays off for the hold-off (no reset loop)
    elif nav is None:
        # start the filter: GPS for the orbit, a tracker (else TRIAD) for the attitude
        q0: FloatArray | None = None
        sig = np.array(cfg.sigma0_star)
        for qm, mount in zip(q_st, p.q_B2S_st, strict=True):
            if qm is not None:
                q0 = quat.normalize(quat.multiply(qm, quat.conjugate(_a(mount))))
                source = "star_tracker"
                break
        if q0 is None and r_gps_ECI is not None and s_B is not None and B_B is not None:
            s_N, B_N = sun_ref(r_gps_ECI)
            try:
                q0 = triad_q_ECI2B(s_B, B_B, s_N, B_N)
                sig[6:9] = cfg.sigma0_triad_att_rad
                source = "sun"
            except ValueError:
                q0 = None
        if q0 is not None and r_gps_ECI is not None and v_gps_ECI is not None \
                and w_meas is not None:
            x0 = np.concatenate((r_gps_ECI, v_gps_ECI, q0, w_meas, np.zeros(3)))
            if dist_state:
                x0 = np.concatenate((x0, np.zeros(3)))
                sig = np.concatenate((sig, [cfg.sigma0_disturbance_Nm] * 3))
            nav = init_state(cfg.filter_kind, x0, sig)
            events.append(f"navigation started ({cfg.filter_kind}, attitude from {source})")
            nav_out = None
    else:
        q_sun = None
        s_sun_B = s_N_sun = None
        if all(q is None for q in q_st) and s_B is not None:
            s_N, B_N = sun_ref(nav.x[nm.IR])
            if B_B is not None:
                try:
                    q_sun = triad_q_ECI2B(s_B, B_B, s_N, B_N)
                except ValueError:
                    q_sun = None
            if q_sun is None:
                s_sun_B, s_N_sun = s_B, s_N
        # the slews and the settling after them count as degraded too
        degraded = (state.mode.mode != Mode.NOMINAL or any(wheels_failed)
                    or all(q is None for q in q_st) or state.nis_st_avg > cfg.nis_degraded)
        if degraded:
            degraded_until = t_ns + round(cfg.degraded_hold_s * NS)
        sigma_alpha = (cfg.sigma_alpha_safe_radps2 if state.mode.mode == Mode.SAFE
                       else cfg.sigma_alpha_slew_radps2 if state.mode.mode != Mode.NOMINAL
                       else cfg.sigma_alpha_degraded_radps2 if t_ns < degraded_until
                       else None)
        p_step = _nav_params(p, sigma_alpha, cfg.sigma_triad_rad if q_sun is not None
                             else None)
        tau_in = _a(state.tau_applied_B_Nm)
        h_in = _a(state.h_wheels_B_Nms)
        if np.any(dh_unexp) and dt > 0:
            # the momentum a failing wheel dumped went into the body over this interval
            tau_in = tau_in - (C_RW @ dh_unexp) / dt
        out1 = None
        dt2 = dt
        st_main: tuple[FloatArray | None, ...] = tuple(q_st)
        if split and state.t_last_ns is not None:
            nav, out1 = nav_step(nav, NavInputs(q_ECI2S_st=tuple(q_st), tau_B_Nm=tau_in,
                                                h_B_Nms=h_in), p_step,
                                 (t_star - state.t_last_ns) / NS)
            dt2 = (t_ns - t_star) / NS
            st_main = ()
        nav, nav_out = nav_step(nav, NavInputs(
            omega_B_radps=w_meas, q_ECI2S_st=st_main, q_ECI2B_sun=q_sun, s_B_sun=s_sun_B,
            s_ECI_sun=s_N_sun, r_ECEF_gps_m=r_gps_ECEF,
            C_ECI2ECEF=C_now if r_gps_ECEF is not None else None,
            tau_B_Nm=tau_in, h_B_Nms=h_in), p_step, dt2)
        if out1 is not None:
            nav_out = dataclasses.replace(
                nav_out, nis=(nav_out.nis[0], out1.nis[1], *nav_out.nis[2:]),
                used=(nav_out.used[0], out1.used[1], *nav_out.used[2:]),
                attitude_source="star_tracker" if out1.used[1] else nav_out.attitude_source)
        source = nav_out.attitude_source
    nis_st_avg = state.nis_st_avg
    if nav_out is not None and math.isfinite(nav_out.nis[1]):
        lam = math.exp(-dt / cfg.nis_memory_s)
        nis_st_avg = lam * nis_st_avg + (1.0 - lam) * nav_out.nis[1] / 3.0
    gps_used_ns = state.gps_used_ns
    rejected_cycles = state.rejected_cycles
    resets = state.resets
    safe_resets = state.safe_nav_resets if state.mode.mode == Mode.SAFE else 0
    holdoff_until = state.nav_holdoff_until_ns
    if nav_out is not None:
        if nav_out.used[3]:
            gps_used_ns = t_ns
        offered_att = any(q is not None for q in q_st)
        att_rejected = offered_att and not nav_out.used[1]
        gps_rejected = r_gps_ECEF is not None and not nav_out.used[3]
        rejected_cycles = rejected_cycles + 1 if (att_rejected or gps_rejected) else 0
        sig = nav_out.sigma_err
        healthy = (bool(np.all(np.isfinite(nav.x))) if nav is not None else False) and \
            norm3(sig[6:9]) < cfg.max_sigma_att_rad and norm3(sig[0:3]) < cfg.max_sigma_pos_m \
            and rejected_cycles < cfg.max_rejected_cycles
        if not healthy:
            events.append("navigation reset (covariance or innovations out of bounds)")
            nav, nav_out, resets, rejected_cycles = None, None, resets + 1, 0
            if state.mode.mode == Mode.SAFE:
                # SAFE needs no filter: a filter that fails there (a tumbling body) is
                # restarted only after a hold-off that doubles per reset in SAFE
                safe_resets += 1
                hold = min(cfg.nav_holdoff_s * 2.0 ** (safe_resets - 1),
                           cfg.nav_holdoff_max_s)
                holdoff_until = t_ns + round(hold * NS)
                events.append(f"navigation off for {hold / 60:.0f} min (reset in SAFE)")
    elif nav is not None:
        gps_used_ns = t_ns
    ever = state.ever_navigated or nav is not None

    # wheel momenta from the encoders (34)-(35)
    h = np.zeros(len(cfg.wheel_ids))
    for wsmp in inputs.wheels:
        if wsmp.wheel_id in cfg.wheel_ids:
            h[cfg.wheel_ids.index(wsmp.wheel_id)] = (cfg.wheel_inertia_kgm2 * wsmp.speed_rpm
                                                     * RPM_TO_RADPS)
    for wid in wheel_bad:  # a rejected sample: the wheel's previous momentum stands
        k_w = cfg.wheel_ids.index(wid)
        h[k_w] = wheel_h_prev[k_w][1] if wheel_h_prev is not None else 0.0
    h_frac = max((abs(float(x)) for x, f in zip(h, wheels_failed, strict=True) if not f),
                 default=0.0) / H_MAX_WHEEL_Nms
    # FDIR: the wheel-saturation forecast from the momentum trend
    fc_params = _forecast_params(cfg)
    forecast, min_to_sat, _, fc_events = fdir.forecast_step(
        state.forecast, t_ns / NS, tuple(float(x) for x in h), wheels_failed, fc_params)
    events.extend(fc_events)

    # ---- 4. modes
    d = derived_outputs(nav.x, p) if nav is not None else None
    w_hat = nav.x[nm.IW] if nav is not None else w_meas
    q_ref: FloatArray | None = None
    w_ref: FloatArray | None = None
    if d is not None and nav is not None:
        if cfg.reference == "vnb":
            q_ref, w_ref = d.q_VNB2B, d.omega_BV_B_radps
        else:
            r_hat = nav.x[nm.IR]
            q_R, w_R = reference_frame(cfg.reference, r_hat, nav.x[nm.IV],
                                       nm.accel_gravity(r_hat, p), p.mu_m3ps2,
                                       p.omega_earth_radps)
            q_ref, w_ref = reference_error(nav.x[nm.IQ], nav.x[nm.IW], q_R, w_R)
    err_deg = math.degrees(quat.angle_rad(q_ref)) if q_ref is not None else 180.0
    rate_err = math.degrees(norm3(w_ref)) if w_ref is not None else math.inf
    rate = math.degrees(norm3(w_hat)) if w_hat is not None else math.inf
    minp = modes.ModeInputs(nav_healthy=nav is not None, ever_navigated=ever, gyro_ok=gyro_ok,
                            wheels_ok=sum(1 for f in wheels_failed if not f), rate_dps=rate,
                            pointing_err_deg=err_deg, rate_err_dps=rate_err, t_ns=t_ns,
                            wheel_h_fraction=h_frac)
    for idx, target in pending_modes:
        mstate, res = modes.ground_mode(mstate, target, minp)
        results[idx] = res
        reasons[idx] = "" if res == ACCEPTED else _cannot_point_reason(minp)
        events.append(f"ground SET_MODE {target.name}: result {res}")
    old_mode = mstate.mode
    mstate, reason = modes.next_mode(mstate, minp, cfg.limits)
    for idx, target in pending_modes:
        # the ack tells the outcome of the whole step: a mode the automatic transitions
        # left again in the same cycle is reported FAILED with their reason
        if results[idx] == ACCEPTED:
            if mstate.mode != target:
                results[idx] = FAILED
                reasons[idx] = f"-> {mstate.mode.name}" + (f": {reason}" if reason else "")
            else:
                reasons[idx] = f"-> {mstate.mode.name}"
    if mstate.mode != old_mode or (pending_modes and mstate.mode != state.mode.mode):
        events.append(f"mode {state.mode.mode.name} -> {mstate.mode.name}"
                      + (f" ({reason})" if reason else ""))
    transitions = state.transitions + (mstate.mode != state.mode.mode)
    safe_entries = state.safe_entries + (mstate.mode == Mode.SAFE and state.mode.mode in (
        Mode.ACQUIRE, Mode.NOMINAL))
    mode = mstate.mode

    # ---- 5. control
    dipole = np.zeros(3)
    hdot = np.zeros(len(cfg.wheel_ids))
    tau_wheels = np.zeros(3)
    scale = 1.0
    integ = _a(state.att_integral_s) if mode in (Mode.ACQUIRE, Mode.NOMINAL) else np.zeros(3)
    wheels_ok = sum(1 for f in wheels_failed if not f)
    safe_phase = state.safe_phase if mode == Mode.SAFE else "damping"
    if mode == Mode.SAFE:
        # survival: magnetorquers only (B-dot, then the wings to the Sun), wheels spun
        # down; no filter needed (the gyro rate decides the phase, when there is one)
        old_phase = state.safe_phase if state.mode.mode == Mode.SAFE else ""
        w_gyro = None if w_meas is None else (
            w_meas - nav.x[nm.IB] if nav is not None else w_meas)
        safe_phase, dip, hdot = safe_mode.safe_control(
            state.safe_phase if state.mode.mode == Mode.SAFE else "damping", w_gyro, B_B,
            _a(state.B_prev_B_T) if state.B_prev_B_T is not None else None, dt, s_B, h,
            wheels_failed, dataclasses.replace(cfg.safe, m_max_Am2=cfg.dipole_max_Am2)
            if cfg.safe.m_max_Am2 != cfg.dipole_max_Am2 else cfg.safe)
        if mtq_ok:
            dipole = mtq_live * dip
        tau_wheels = -C_RW @ hdot
        if safe_phase != old_phase:
            what = ("rate damping (B-dot)" if safe_phase == "damping"
                    else "sun pointing (wings to the Sun)")
            events.append(f"safe: {what}" + ("" if old_phase else ", wheels spinning down"))
    elif mode == Mode.BOOT:
        if w_hat is not None and gyro_ok:
            w_rel = w_hat
            if wheels_ok >= 3:
                alloc = allocate_wheels(rate_damping_torque(w_rel, cfg.safe_rate_gain_Nms),
                                        wheels_failed, h)
                hdot, tau_wheels, scale = alloc.hdot_Nm, alloc.tau_B_Nm, alloc.scale
            if B_B is not None and mtq_ok:
                dipole = mtq_live * gyro_damping_dipole(w_rel, B_B,
                                                        m_max_Am2=cfg.dipole_max_Am2)
        elif B_B is not None and state.B_prev_B_T is not None and mtq_ok:
            dipole = mtq_live * bdot_dipole(B_B, _a(state.B_prev_B_T), dt,
                                            cfg.bdot_gain_Am2sT, m_max_Am2=cfg.dipole_max_Am2)
    elif q_ref is not None and w_ref is not None and nav is not None:
        if B_B is not None and mtq_ok:
            dipole = mtq_live * unloading_dipole(B_B, h, k_MT=cfg.k_MT_per_s,
                                                 m_max_Am2=cfg.dipole_max_Am2)
        tau = attitude_torque(q_ref, w_ref, nav.x[nm.IW], h, cfg.gains)
        if dist_state:
            tau = tau - nav.x[nm.ID]  # the wheels counter the estimated disturbance
        if cfg.mtq_feedforward and B_B is not None:
            # the wheels take the known unloading torque m × B at once (it is how the
            # momentum leaves them), so the integrator below sees only aero + gravity
            tau = tau - cross3(dipole, B_B)
        if err_deg < cfg.integral_below_deg and cfg.ki_Nms > 0:
            qv = q_ref[1:4] * (1.0 if q_ref[0] >= 0 else -1.0)
            lim = cfg.integral_max_Nm / cfg.ki_Nms
            integ = np.clip(integ + qv * dt, -lim, lim)
            tau = tau - cfg.ki_Nms * integ  # PID extension of (42): constant aero torque
        alloc = allocate_wheels(tau, wheels_failed, h)
        hdot, tau_wheels, scale = alloc.hdot_Nm, alloc.tau_B_Nm, alloc.scale
    saturated = bool(np.any(np.abs(h) >= 0.9 * H_MAX_WHEEL_Nms))
    # voltage law (57) on the elements of cfg.orbit_law.elements; thruster only in NOMINAL
    volt = manual_V if manual_V is not None else state.voltage_V
    unclipped = volt
    enable = bool(thr and mode == Mode.NOMINAL)
    if d is not None and manual_V is None:
        fresh_gps = gps_used_ns is not None and (t_ns - gps_used_ns) / NS <= cfg.gps_stale_s
        orbit_state, vc = voltage_step(orbit_state, *law_elements(d, cfg.orbit_law),
                                       a_tgt, e_tgt, dt, cfg.orbit_law,
                                       integrate=enable and fresh_gps)
        volt, unclipped = vc.voltage_V, vc.unclipped_V
    # net actuator torque on the body (50) without the wheels' gyroscopic term −ω × C h,
    # which the filter evaluates itself from h (its ∂/∂ω belongs in the Jacobian): the
    # prediction inputs of the next cycle
    tau_applied = tau_wheels
    h_mid_B = C_RW @ (h + 0.5 * cfg.dt_s * hdot)
    if B_B is not None:
        tau_applied = tau_applied + cross3(dipole, B_B)
    if mode in (Mode.ACQUIRE, Mode.NOMINAL) and not dist_state:
        # without the disturbance state, the attitude integrator's steady state stands for
        # the disturbance torque the wheels counter: τ_d ≈ k_i ∫q_vec, aero + gravity
        # gradient with the feed-forward; without it, also m × B, then not added twice
        tau_applied = tau_applied + cfg.ki_Nms * integ
        if not cfg.mtq_feedforward and B_B is not None:
            tau_applied = tau_applied - cross3(dipole, B_B)

    # per-orbit figures of the hold (only while pointing, with a navigation solution)
    orbit_stats = state.orbit_stats
    fig = None
    if mode in (Mode.ACQUIRE, Mode.NOMINAL) and d is not None and nav is not None:
        tau_res = (nav.x[nm.ID] if dist_state else cfg.ki_Nms * integ)
        period = 2.0 * math.pi * math.sqrt(d.a_mean_m ** 3 / p.mu_m3ps2) \
            if d.a_mean_m > 0 else 5400.0
        rpm = tuple(float(x) / (cfg.wheel_inertia_kgm2 * RPM_TO_RADPS) for x in h)
        orbit_stats, fig = fdir.orbit_stats_step(orbit_stats, t_ns / NS, period,
                                                 _t3(tau_res), rpm, _t3(dipole),
                                                 cfg.dipole_max_Am2)
        if fig is not None:
            events.append(fig.text())
    elif orbit_stats.t0_s is not None:  # a hold ended: the partial orbit is dropped
        orbit_stats = fdir.OrbitStats(number=orbit_stats.number, last=orbit_stats.last)

    new_state = GncState(
        nav=nav, mode=mstate, ever_navigated=ever, t_last_ns=t_ns, t_start_ns=t_start,
        last_ns=tuple(sorted(last.items())), failed=failed, tau_applied_B_Nm=_t3(tau_applied),
        h_wheels_B_Nms=_t3(h_mid_B),
        dipole_cmd_prev=(_t3(dipole), state.dipole_cmd_prev[0] if state.dipole_cmd_prev
                         is not None else _t3(dipole)),
        mtq_off_track=mtq_off, mtq_axes_failed=mtq_failed,
        B_prev_B_T=_t3(B_B) if B_B is not None else None, orbit=orbit_state,
        a_target_m=a_tgt, e_target=e_tgt, thruster_enabled=thr, manual_voltage_V=manual_V,
        voltage_V=volt, gps_used_ns=gps_used_ns, rejected_cycles=rejected_cycles,
        resets=resets, transitions=transitions, att_integral_s=_t3(integ),
        wheel_h_prev=wheel_h_prev,
        wheel_hdot_cmd=(tuple(float(x) for x in hdot),
                        state.wheel_hdot_cmd[0] if state.wheel_hdot_cmd is not None
                        else tuple(float(x) for x in hdot)),
        wheel_off_track=off_track, wheels_latched=latched, ppu_flags=ppu_flags,
        nis_st_avg=nis_st_avg, degraded_until_ns=degraded_until,
        gps_fix=gps_fix, safe_phase=safe_phase, forecast=forecast, orbit_stats=orbit_stats,
        safe_entries=safe_entries, safe_nav_resets=safe_resets,
        nav_holdoff_until_ns=holdoff_until)
    cmds = GncCommands(_t4(hdot), _t3(dipole), float(volt), enable)
    nan15 = (math.nan,) * 15
    tm = GncTelemetry(
        t_ns=t_ns, mode=mode, mode_reason=reason, nav_valid=nav is not None,
        x=tuple(float(v) for v in nav.x) if nav is not None else (math.nan,) * 16,
        sigma_err=tuple(float(v) for v in nav_out.sigma_err) if nav_out is not None else nan15,
        nis=tuple(nav_out.nis) if nav_out is not None else (math.nan,) * 4,
        used=tuple(nav_out.used) if nav_out is not None else (False,) * 4,
        attitude_source=source,
        q_VNB2B=_t4(d.q_VNB2B) if d is not None else IDENTITY,
        omega_BV_B_radps=_t3(d.omega_BV_B_radps) if d is not None else (0.0, 0.0, 0.0),
        pointing_err_deg=err_deg,
        a_osc_m=d.elements.a_m if d is not None else math.nan,
        e_osc=d.elements.e if d is not None else math.nan,
        a_mean_m=d.a_mean_m if d is not None else math.nan,
        e_mean=d.e_mean if d is not None else math.nan,
        a_target_m=a_tgt, e_target=e_tgt, voltage_V=float(volt),
        voltage_unclipped_V=float(unclipped), orbit_integral_ms=orbit_state.integral_ms,
        thruster_enabled=enable, h_RW_Nms=_t4(h),
        wheel_scale=float(scale),
        wheels_failed=(wheels_failed[0], wheels_failed[1], wheels_failed[2], wheels_failed[3]),
        wheel_saturated=saturated, dipole_B_Am2=_t3(dipole), failed=failed,
        device_ok=inputs.device_ok, command_results=tuple(results), events=tuple(events),
        command_reasons=tuple(reasons),
        reference=cfg.reference, q_R2B=_t4(q_ref) if q_ref is not None else IDENTITY,
        q_norm_before=float(nav_out.q_norm_before) if nav_out is not None else 1.0,
        minutes_to_saturation=min_to_sat, safe_phase=safe_phase if mode == Mode.SAFE else "",
        failed_holds=mstate.failed_holds, safe_gave_up=mstate.gave_up,
        orbit=orbit_stats.last, safe_entries=safe_entries, nav_resets=resets)
    return new_state, cmds, tm


__all__ = ["GncCommands", "GncConfig", "GncInputs", "GncState", "GncTelemetry",
           "GroundRequest", "Telecommand", "gnc_step", "initial_state", "triad_q_ECI2B"]
