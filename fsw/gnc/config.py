"""What is fixed for a run of the GNC: :class:`GncConfig`, the filter defaults, the ground
command type and result codes, the orbit targets the FSW accepts."""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from drivers.codecs.gsw600 import TORQUE_LSB_NM
from fsw import modes, safe_mode
from fsw.control.actuators import (
    K_MT,
    M_MAX_Am2,
)
from fsw.control.attitude import C_RW, TUNED, AttitudeGains, INERTIA_kgm2, integral_gain_limit
from fsw.control.orbit_law import OrbitLawParams
from fsw.control.reference import REFERENCES
from fsw.control.slew import SLEW_H_FRACTION, SLEW_ZETA_MIN
from fsw.gnc.common import DEG, IDENTITY, NS, Quat, watchdog_key

if TYPE_CHECKING:
    from vleo_hil.harness import Harness
from fsw.nav import NavParams
from vleo_hil.devices import N_WHEELS, GSW600_INERTIA_kgm2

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
_SIGMA_HOLD = np.sqrt(np.diag(C_RW @ C_RW.T)) * TORQUE_LSB_NM / math.sqrt(12.0) / INERTIA_kgm2
SIGMA_ALPHA_HOLD_radps2: tuple[float, float, float] = (
    float(_SIGMA_HOLD[0]), float(_SIGMA_HOLD[1]), float(_SIGMA_HOLD[2]))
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



def _q4(q: Sequence[float]) -> Quat:
    return (q[0], q[1], q[2], q[3])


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
    wheel_ids: tuple[int, ...] = tuple(range(1, N_WHEELS + 1))
    wheel_inertia_kgm2: float = GSW600_INERTIA_kgm2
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
    #: the integral gain per axis is at most this share of its stability limit
    #: k_d k_p/(2I) (fsw.control.attitude.integral_gain_limit): the tuned preset keeps
    #: ki_Nms (1/8 of the limit), the paper's k_d allows only 5.8e-6 about x, and 3e-5
    #: made its hold oscillate out of NOMINAL (S1: 1 deg to 5 deg in 450 s, repeated)
    ki_stability_fraction: float = 0.2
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
    #: ACQUIRE control: "slew" (fsw.control.slew: rate bounded so that no wheel is asked
    #: for more than ``slew_h_fraction`` of its momentum limit, damping ratio at least
    #: ``slew_zeta_min``) or "pd" ((42) with the preset's gains, as NOMINAL)
    acquire_law: str = "slew"
    slew_h_fraction: float = SLEW_H_FRACTION
    slew_zeta_min: float = SLEW_ZETA_MIN

    def __post_init__(self) -> None:
        if not (0.0 < self.ki_stability_fraction <= 1.0):
            raise ValueError(f"GncConfig.ki_stability_fraction: in (0, 1], got "
                             f"{self.ki_stability_fraction!r}")
        if self.acquire_law not in ("slew", "pd"):
            raise ValueError(f"GncConfig.acquire_law: 'slew' or 'pd', got "
                             f"{self.acquire_law!r}")
        if not (0.0 < self.slew_h_fraction <= 1.0) or not (
                math.isfinite(self.slew_zeta_min) and self.slew_zeta_min >= 0.0):
            raise ValueError(f"GncConfig: 0 < slew_h_fraction <= 1 and slew_zeta_min >= 0, "
                             f"got {self.slew_h_fraction!r}, {self.slew_zeta_min!r}")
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
    def from_harness(cls, harness: Harness, **overrides: object) -> GncConfig:
        """Mountings, rates and watchdog timeouts from a :class:`vleo_hil.harness.Harness`
        (timeout: three sample periods plus one control period)."""
        h = harness
        dt_s = 1.0 / float(h.control_rate_Hz)
        dt_ns = round(dt_s * NS)
        stars: list[tuple[int, Quat]] = []
        suns: list[tuple[int, Quat]] = []
        mag_q: Quat = IDENTITY
        timeouts: list[tuple[str, int]] = []
        for dev in h.devices.values():
            i = dev.index
            key = watchdog_key(dev.kind, i)
            if key is None:
                continue
            timeouts.append((key, 3 * dev.period_ns + dt_ns))
            if dev.kind == "twinkle":
                stars.append((i, _q4(dev.q_B2S)))
            elif dev.kind == "fss":
                suns.append((i, _q4(dev.q_B2S)))
            elif dev.kind == "m315":
                mag_q = _q4(dev.q_B2S)
        nav = overrides.pop("nav", None)
        if not isinstance(nav, NavParams):
            nav = nav_defaults(str(overrides.get("reference", "vnb")))
        nav = dataclasses.replace(nav, dt_s=dt_s, q_B2S_st=tuple(q for _, q in stars))
        kw: dict[str, object] = dict(
            epoch_utc=h.epoch_utc, dt_s=dt_s, nav=nav,
            star_ids=tuple(i for i, _ in stars), sun_q_B2S=tuple(suns), mag_q_B2S=mag_q,
            timeouts_ns=tuple(timeouts))
        kw.update(overrides)
        return cls(**kw)  # type: ignore[arg-type]



#: orbit targets the FSW accepts (ground command SET_ORBIT_TARGET and the on-board
#: store): semi-major axis above 100 km and below 2000 km altitude, near-circular
A_TARGET_MIN_M = 6478e3
A_TARGET_MAX_M = 8378e3
E_TARGET_MAX = 0.1


def orbit_target_ok(a_m: float, e: float) -> bool:
    return A_TARGET_MIN_M < a_m <= A_TARGET_MAX_M and 0.0 <= e < E_TARGET_MAX



@functools.lru_cache(maxsize=8)
def integral_gain_axes(ki_Nms: float, gains: AttitudeGains, fraction: float
                       ) -> NDArray[np.float64]:
    """k_i per axis: GncConfig.ki_Nms, capped at ``fraction`` of the stability limit."""
    ki = np.minimum(ki_Nms, fraction * integral_gain_limit(gains))
    ki.setflags(write=False)
    return ki


def ki_axes(cfg: GncConfig) -> NDArray[np.float64]:
    return integral_gain_axes(cfg.ki_Nms, cfg.gains, cfg.ki_stability_fraction)
