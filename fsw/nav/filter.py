"""One navigation cycle as a pure step: ``state, output = nav_step(state, inputs, params)``.

Order inside a cycle: predict over ``dt_s`` (with the commanded torque if given), gyro,
every valid star tracker, then — only if no star-tracker update was accepted this cycle —
the sun sensor (derived quaternion, else unit vector), then GPS. The filter kind
("ekf" additive, the paper's; "mekf" multiplicative) is part of the state, so the caller
switches by re-initialising. Health: per measurement kind the last NIS, accepted and
rejected counts (chi-square gating).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fsw.nav import ekf, mekf
from fsw.nav import models as m
from fsw.nav.params import MEAS_NAMES, NavParams
from vleo_hil.gnc import orbit, quat
from vleo_hil.gnc.orbit import norm3

FloatArray = NDArray[np.float64]

_FUN: dict[str, dict[str, Callable[..., Any]]] = {
    "ekf": {"predict": ekf.ekf_predict, "gyro": ekf.ekf_update_gyro,
            "star_tracker": ekf.ekf_update_star_tracker, "sun_quat": ekf.ekf_update_sun_quat,
            "sun_vector": ekf.ekf_update_sun_vector, "gps": ekf.ekf_update_gps},
    "mekf": {"predict": mekf.mekf_predict, "gyro": mekf.mekf_update_gyro,
             "star_tracker": mekf.mekf_update_star_tracker,
             "sun_quat": mekf.mekf_update_sun_quat,
             "sun_vector": mekf.mekf_update_sun_vector, "gps": mekf.mekf_update_gps},
}


@dataclass(frozen=True, slots=True)
class NavState:
    """Filter state: kind, 16-state x, covariance P (16×16 EKF / 15×15 MEKF), health."""

    kind: str
    x: FloatArray
    P: FloatArray
    accepted: tuple[int, ...] = (0, 0, 0, 0)
    rejected: tuple[int, ...] = (0, 0, 0, 0)

    def __post_init__(self) -> None:
        if self.kind not in _FUN:
            raise ValueError(f"NavState.kind: 'ekf' or 'mekf', got {self.kind!r}")
        n = 16 if self.kind == "ekf" else np.shape(self.x)[0] - 1
        ekf.check_state(self.x, self.P, n)


@dataclass(frozen=True, slots=True)
class NavInputs:
    """Measurements of one cycle; None means not available (invalid or absent)."""

    omega_B_radps: FloatArray | None = None
    #: one entry per star tracker (``params.q_B2S_st`` gives the mountings).
    q_ECI2S_st: tuple[FloatArray | None, ...] = ()
    q_ECI2B_sun: FloatArray | None = None
    s_B_sun: FloatArray | None = None
    s_ECI_sun: FloatArray | None = None
    r_ECEF_gps_m: FloatArray | None = None
    C_ECI2ECEF: FloatArray | None = None
    #: known body torque over the step: wheel reaction −C ḣ and m × B (a 16-state filter
    #: also gets the attitude integrator's disturbance estimate here).
    tau_B_Nm: FloatArray | None = None
    #: wheel angular momentum in body axes over the step, for the gyroscopic term.
    h_B_Nms: FloatArray | None = None


@dataclass(frozen=True, slots=True)
class NavOutput:
    """Per-cycle outputs: estimate, covariance diagonal (error-state, 15), health."""

    x: FloatArray
    sigma_err: FloatArray
    nis: tuple[float, ...]
    used: tuple[bool, ...]
    attitude_source: str
    q_norm_before: float


def init_state(kind: str, x0: FloatArray, sigma0_err: FloatArray) -> NavState:
    """Initial state with a diagonal error-state covariance ``sigma0_err`` (15, SI/rad);
    an MEKF with the disturbance torque takes the 19-state and 18 sigmas."""
    n = 19 if kind == "mekf" and np.shape(x0) == (19,) else 16
    x = ekf.vec(x0, n, "x0").copy()
    x[m.IQ] = x[m.IQ] / norm3(x[m.IQ])
    s = ekf.vec(sigma0_err, n - 1, "sigma0_err")
    P15 = np.diag(s**2)
    if kind == "ekf":
        T = m.error_to_full(x[m.IQ])
        return NavState(kind, x, T @ P15 @ T.T)
    return NavState(kind, x, P15)


def error_covariance(state: NavState) -> FloatArray:
    """Covariance in error-state coordinates (for NEES, telemetry): 15×15, or 18×18 for
    the MEKF with the disturbance torque (its first 15 rows are the common error state)."""
    if state.kind == "mekf":
        return state.P
    Tp = m.full_to_error(state.x[m.IQ] / norm3(state.x[m.IQ]))
    return Tp @ state.P @ Tp.T


def nav_step(state: NavState, inputs: NavInputs, params: NavParams,
             dt_s: float | None = None) -> tuple[NavState, NavOutput]:
    """Predict over ``dt_s`` (default ``params.dt_s``) and apply the cycle's measurements."""
    f = _FUN[state.kind]
    dt = params.dt_s if dt_s is None else dt_s
    x, P = f["predict"](state.x, state.P, dt, params, inputs.tau_B_Nm, inputs.h_B_Nms)
    acc = list(state.accepted)
    rej = list(state.rejected)
    nis = [math.nan] * len(MEAS_NAMES)
    used = [False] * len(MEAS_NAMES)
    qn_max = 1.0

    def record(k: int, u: ekf.Update) -> None:
        nonlocal x, P, qn_max
        nis[k] = u.nis
        if u.accepted:
            x, P = u.x, u.P
            acc[k] += 1
            used[k] = True
            if abs(u.q_norm_before - 1.0) > abs(qn_max - 1.0):
                qn_max = u.q_norm_before
        else:
            rej[k] += 1

    if inputs.omega_B_radps is not None:
        record(0, f["gyro"](x, P, inputs.omega_B_radps, params))
    if len(inputs.q_ECI2S_st) > len(params.q_B2S_st):
        raise ValueError(f"q_ECI2S_st: {len(inputs.q_ECI2S_st)} trackers given, "
                         f"{len(params.q_B2S_st)} mountings configured")
    for z, mount in zip(inputs.q_ECI2S_st, params.q_B2S_st, strict=False):
        if z is not None:
            record(1, f["star_tracker"](x, P, z, np.asarray(mount), params))
    source = "star_tracker" if used[1] else "none"
    if not used[1]:
        if inputs.q_ECI2B_sun is not None:
            record(2, f["sun_quat"](x, P, inputs.q_ECI2B_sun, params))
        elif inputs.s_B_sun is not None:
            if inputs.s_ECI_sun is None:
                raise ValueError("s_B_sun given without s_ECI_sun")
            record(2, f["sun_vector"](x, P, inputs.s_B_sun, inputs.s_ECI_sun, params))
        if used[2]:
            source = "sun"
    if inputs.r_ECEF_gps_m is not None:
        if inputs.C_ECI2ECEF is None:
            raise ValueError("r_ECEF_gps_m given without C_ECI2ECEF")
        record(3, f["gps"](x, P, inputs.r_ECEF_gps_m, inputs.C_ECI2ECEF, params))
    new = dataclasses.replace(state, x=x, P=P, accepted=tuple(acc), rejected=tuple(rej))
    sig = np.sqrt(np.clip(np.diag(error_covariance(new)), 0.0, None))
    return new, NavOutput(x.copy(), sig, tuple(nis), tuple(used), source, qn_max)


@dataclass(frozen=True, slots=True)
class DerivedNav:
    """FSW-derived quantities (36)-(37): elements, mean a, attitude/rate relative to VNB,
    and the wind angles of the velocity relative to a co-rotating atmosphere (no wind)."""

    elements: orbit.OrbitalElements
    a_mean_m: float
    #: mean eccentricity and argument of perigee (near-circular J2 correction); with
    #: ``nu_mean_rad = arglat − argp_mean`` these are the inputs of the orbit law (57).
    e_mean: float
    argp_mean_rad: float
    nu_mean_rad: float
    q_VNB2B: FloatArray
    omega_BV_B_radps: FloatArray
    v_rel_B_mps: FloatArray
    alpha_rad: float
    beta_rad: float


def derived_outputs(x: FloatArray, params: NavParams) -> DerivedNav:
    """Osculating elements, mean semi-major axis and attitude error from the estimate."""
    r, v = x[m.IR], x[m.IV]
    el = orbit.elements_from_state(r, v, params.mu_m3ps2)
    a_mean = orbit.mean_semi_major_axis(r, v, params.mu_m3ps2, params.J2, params.R_E_m, el)
    ex, ey = orbit.mean_eccentricity_vector(r, v, params.mu_m3ps2, params.J2, params.R_E_m, el)
    argp_mean = math.atan2(ey, ex) % (2.0 * math.pi)
    nu_mean = (el.arglat_rad - argp_mean) % (2.0 * math.pi)
    acc = m.accel_gravity(r, params)
    q_err, w_err = orbit.attitude_error(x[m.IQ], x[m.IW], r, v, acc, params.mu_m3ps2)
    # docs/model.md section 4 [fix]: u = C_BN (v − ω⊕ × r); α = atan2(u_z, u_x), β = asin(u_y/|u|)
    w_e = np.array([0.0, 0.0, params.omega_earth_radps])
    u = quat.to_dcm(x[m.IQ] / norm3(x[m.IQ])) @ (v - orbit.cross3(w_e, r))
    un = norm3(u)
    alpha = math.atan2(float(u[2]), float(u[0]))
    beta = math.asin(max(-1.0, min(1.0, float(u[1]) / un))) if un > 0 else 0.0
    return DerivedNav(el, a_mean, math.hypot(ex, ey), argp_mean, nu_mean, q_err, w_err, u,
                      alpha, beta)
