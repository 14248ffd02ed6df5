"""Navigation filter parameters; defaults from docs/model.md section 1 (3σ figures, σ = 3σ/3).

Noise interpretation (stated once; the in-test truth model uses the same one):

* gyro: ``z = ω + b + n``, ``n ~ N(0, σ_g² I)`` per 1 Hz sample, σ_g = 0.15/3 deg/s.
* gyro bias (first-order Gauss-Markov, paper (27)):
  ``b_k+1 = (1 − Δt/τ_b) b_k + w``, ``w ~ N(0, σ_bd² Δt I)`` with σ_bd = 0.015/3
  [deg/s per √s]; at Δt = 1 s this is the per-second bias increment of docs/model.md. The
  stationary bias σ is σ_bd √(τ_b/2) ≈ 0.087 deg/s.
* star tracker: small rotation ``n ~ N(0, σ_st² I)`` in the sensor frame,
  σ_st = 0.03/3 deg; the sun-sensor derived quaternion likewise with σ_ss = 2/3 deg;
  the sun unit vector with σ_ss per component.
* GPS: ECEF position ``z = C_EI r + n``, ``n ~ N(0, σ_gps² I)``, σ_gps = 4.5/3 m.
* process noise (no figure in docs/model.md; engineering choice, documented in
  docs/fsw_algorithms.md): a piecewise-constant random acceleration per step, σ_a
  (unmodelled drag, thrust, harmonics above J2, ~1e-5..1e-4 m/s² at 250 km) and a
  piecewise-constant random angular acceleration σ_α (unknown torques).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from vleo_hil.devices import (
    FSS_SIGMA_rad,
    MPU3300_BIAS_TAU_s,
    MPU3300_SIGMA_BIAS_DRIFT_radps2,
    MPU3300_SIGMA_RATE_radps,
    OEM719_SIGMA_R_m,
    PLATFORM_INERTIA_kgm2,
    TWINKLE_SIGMA_rad,
)
from vleo_hil.gnc.orbit import J2_EARTH, MU_EARTH_m3ps2, R_EARTH_m

DEG = math.pi / 180.0

MEAS_NAMES: tuple[str, ...] = ("gyro", "star_tracker", "sun", "gps")
"""Measurement kinds with NIS and gating statistics, in the order of the health tuples."""

NIS_DOF: dict[str, int] = {"gyro": 3, "star_tracker": 3, "sun_quat": 3, "sun_vector": 2,
                           "gps": 3}
"""Effective degrees of freedom of each NIS (a unit quaternion or unit vector innovation
has one component that is zero to second order, see docs/fsw_algorithms.md)."""


@dataclass(frozen=True, slots=True)
class NavParams:
    """Parameters of the EKF / MEKF (SI units, angles in rad)."""

    dt_s: float = 1.0
    mu_m3ps2: float = MU_EARTH_m3ps2
    J2: float = J2_EARTH
    R_E_m: float = R_EARTH_m
    tau_bias_s: float = MPU3300_BIAS_TAU_s
    sigma_accel_mps2: float = 1e-4
    sigma_alpha_radps2: float = 5e-5
    #: per-body-axis σ_α [rad/s²] replacing the scalar when set (the unmodelled torque of
    #: the wings acts mainly on pitch; docs/fsw_algorithms.md section 2.2).
    sigma_alpha_axes_radps2: tuple[float, float, float] | None = None
    #: the sensors' datasheet noise (vleo_hil/devices.py)
    sigma_bias_drift: float = MPU3300_SIGMA_BIAS_DRIFT_radps2
    sigma_gyro_radps: float = MPU3300_SIGMA_RATE_radps
    sigma_st_rad: float = TWINKLE_SIGMA_rad
    sigma_ss_rad: float = FSS_SIGMA_rad
    sigma_gps_m: float = OEM719_SIGMA_R_m
    #: translational propagation: "rk4" (default, with its exact variational Jacobian)
    #: or "euler" (the paper's (23)-(24)).
    translational: str = "rk4"
    #: quaternion propagation: "exp" (exact at constant rate) or "euler" (paper's (25)).
    attitude: str = "exp"
    #: rate prediction with Euler's equation ω̇ = I⁻¹(τ − ω × Iω) (default) or the paper's
    #: ω⁺ = ω (+ I⁻¹τΔt with a torque input).
    rigid_body: bool = True
    #: Joseph-form covariance update instead of the [fix] P = (I − K H) P.
    joseph: bool = False
    #: chi-square gate probability per measurement; None disables gating.
    gate_probability: float | None = 0.9999
    #: Earth rotation rate for the co-rotating-atmosphere wind angles [rad/s].
    omega_earth_radps: float = 2.0 * math.pi * 1.00273781191135448 / 86400.0
    #: disturbance-torque state (MEKF only): None keeps the paper's 16-element state; a
    #: correlation time [s] appends d_B [N m] (first-order Gauss-Markov, ḋ = −d/τ_d + w)
    #: to the state, 19 elements and 18 error states (docs/fsw_algorithms.md 2.5).
    disturbance_tau_s: float | None = None
    #: stationary σ of each disturbance-torque axis [N m] (body x, y, z).
    sigma_disturbance_Nm: tuple[float, float, float] = (1e-6, 1e-6, 1e-6)
    #: inertia of the rate prediction [kg m²].
    inertia_kgm2: tuple[float, float, float] = PLATFORM_INERTIA_kgm2
    #: star-tracker mountings q_B2S (one per tracker).
    q_B2S_st: tuple[tuple[float, float, float, float], ...] = field(
        default=(
            (math.cos(math.pi / 8), 0.0, math.sin(math.pi / 8), 0.0),
            (math.cos(math.pi / 8), math.sin(math.pi / 8), 0.0, 0.0),
        )
    )

    @property
    def n_state(self) -> int:
        """Length of the nominal state: 16, or 19 with the disturbance torque."""
        return 16 if self.disturbance_tau_s is None else 19

    def __post_init__(self) -> None:
        for name in ("dt_s", "mu_m3ps2", "R_E_m", "tau_bias_s", "sigma_gyro_radps",
                     "sigma_st_rad", "sigma_ss_rad", "sigma_gps_m"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0):
                raise ValueError(f"NavParams.{name}: must be positive and finite, got {val!r}")
        for name in ("sigma_accel_mps2", "sigma_alpha_radps2", "sigma_bias_drift", "J2"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0):
                raise ValueError(f"NavParams.{name}: must be >= 0, got {val!r}")
        if self.translational not in ("rk4", "euler"):
            raise ValueError(f"NavParams.translational: 'rk4' or 'euler', got "
                             f"{self.translational!r}")
        if self.attitude not in ("exp", "euler"):
            raise ValueError(f"NavParams.attitude: 'exp' or 'euler', got {self.attitude!r}")
        if self.gate_probability is not None and not (0.0 < self.gate_probability < 1.0):
            raise ValueError(f"NavParams.gate_probability: in (0, 1) or None, got "
                             f"{self.gate_probability!r}")
        ax = self.sigma_alpha_axes_radps2
        if ax is not None and (len(ax) != 3 or any(not (math.isfinite(a) and a >= 0)
                                                   for a in ax)):
            raise ValueError(f"NavParams.sigma_alpha_axes_radps2: three values >= 0 or None, "
                             f"got {ax!r}")
        tau_d = self.disturbance_tau_s
        if tau_d is not None and not (math.isfinite(tau_d) and tau_d > 0):
            raise ValueError(f"NavParams.disturbance_tau_s: positive or None, got {tau_d!r}")
        sd = self.sigma_disturbance_Nm
        if len(sd) != 3 or any(not (math.isfinite(v) and v >= 0) for v in sd):
            raise ValueError(f"NavParams.sigma_disturbance_Nm: three values >= 0, got {sd!r}")
        if any(not (math.isfinite(j) and j > 0) for j in self.inertia_kgm2):
            raise ValueError(f"NavParams.inertia_kgm2: positive, got {self.inertia_kgm2!r}")
