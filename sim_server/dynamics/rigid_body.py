"""Translational and rotational equations of motion (docs/model.md (1)-(4), (50), (54)-(55)).

State vector (17 floats, SI)::

    x = [r_ECI_m (3), v_ECI_mps (3), q_ECI2B (4), omega_BN_B_radps (3), h_RW_Nms (4)]

``h_RW`` is the momentum of each wheel about its spin axis *relative to the body*
(``I_RW Ω_i``), so the total angular momentum about the CoG is
``H_B = I ω + C_RW h_RW`` with ``I`` the inertia of the whole spacecraft (wheels
included). Quaternions: scalar first, Hamilton, passive ``q_ECI2B``
(:mod:`vleo_hil.gnc.quat`), kinematics ``q̇ = ½ q ∘ [0, ω_B]``.

The numeric core is numba-compiled and works on flat arrays:

* ``p`` (:data:`N_P` floats), the spacecraft/Earth constants packed by :func:`pack_params`;
* ``u`` (:data:`N_U` floats), the inputs held constant over one step (zero-order hold)
  packed by :func:`pack_inputs`.

:func:`derivatives` is the pure, documented entry point on Python objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sim_server.dynamics.actuators import wheel_motor_torques_core
from sim_server.params import SpacecraftParams

FloatArray = NDArray[np.float64]

N_X = 17
N_P = 42
N_U = 25

# --- layout of the parameter vector p
P_MU, P_J2, P_RE, P_MASS = 0, 1, 2, 3
P_I = 4  # 9, row-major
P_IINV = 13  # 9, row-major
P_CRW = 22  # 12, row-major (3 x 4)
P_DRCOG = 34  # 3, thrust lever arm about the CoG: −Δr_CoG (or +Δr_CoG printed (55))
P_WE = 37  # Earth rotation rate [rad/s]
P_TAUMAX, P_HMAX, P_IRW, P_SPEEDLOOP = 38, 39, 40, 41

# --- layout of the input vector u
U_ARES = 0  # 3, gravity beyond central + J2 [m/s²], ECI
U_FAERO = 3  # 3, aerodynamic force [N], body
U_TAUAERO = 6  # 3, aerodynamic torque about the CoG [N m], body
U_B = 9  # 3, magnetic field [T], ECI
U_DIPOLE = 12  # 3, magnetorquer dipole (already clipped) [A m²], body
U_HDOT = 15  # 4, wheel motor torques ḣ_RW [N m]
U_THRCOEF = 19  # η_c A_itk u_e (0 when off) [m³/s]; T = coef ρ max(0, u_x)  (51)-(54)
U_RHO = 20  # Σ n_s m_s [kg/m³]
U_WIND = 21  # 3, wind [m/s], ECI
U_COROT = 24  # 1.0: air co-rotates with the Earth (40) [fix]; 0.0: printed (40)


def pack_params(params: SpacecraftParams) -> FloatArray:
    """Pack :class:`SpacecraftParams` into the flat vector ``p`` used by the core."""
    p = np.zeros(N_P)
    I = params.inertia
    p[P_MU] = params.mu_m3ps2
    p[P_J2] = params.J2
    p[P_RE] = params.R_earth_m
    p[P_MASS] = params.mass_kg
    p[P_I : P_I + 9] = I.ravel()
    p[P_IINV : P_IINV + 9] = np.linalg.inv(I).ravel()
    p[P_CRW : P_CRW + 12] = params.C_RW_array.ravel()
    # lever arm of the thrust about the CoG (55): −Δr_CoG [fix], +Δr_CoG as printed
    sign = 1.0 if params.printed_eq55_sign else -1.0
    p[P_DRCOG : P_DRCOG + 3] = sign * np.asarray(params.dr_cog_B_m)
    p[P_WE] = params.omega_earth_radps
    p[P_TAUMAX] = params.wheel_torque_max_Nm
    p[P_HMAX] = params.wheel_h_max_Nms
    p[P_IRW] = params.I_RW_kgm2
    p[P_SPEEDLOOP] = params.wheel_speed_loop_time_s
    return p


@dataclass(frozen=True, slots=True)
class DynamicsInputs:
    """Inputs held constant over one integration step (all SI, frames in the names).

    ``a_grav_residual_ECI_mps2`` is the gravity beyond the central term and J2
    (full field minus what the core computes analytically); zero gives a J2 field.
    ``thrust_coef_m3ps`` is η_c A_itk u_e (0 with the thruster off), so that the
    thrust along +x_B is ``coef · ρ · max(0, u_x)`` (51)-(54).
    """

    a_grav_residual_ECI_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    F_aero_B_N: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tau_aero_B_Nm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    B_ECI_T: tuple[float, float, float] = (0.0, 0.0, 0.0)
    dipole_B_Am2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    hdot_RW_Nm: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    thrust_coef_m3ps: float = 0.0
    rho_kgm3: float = 0.0
    wind_ECI_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    corotating: bool = True


def pack_inputs(inputs: DynamicsInputs) -> FloatArray:
    """Pack :class:`DynamicsInputs` into the flat vector ``u``."""
    u = np.zeros(N_U)
    u[U_ARES : U_ARES + 3] = inputs.a_grav_residual_ECI_mps2
    u[U_FAERO : U_FAERO + 3] = inputs.F_aero_B_N
    u[U_TAUAERO : U_TAUAERO + 3] = inputs.tau_aero_B_Nm
    u[U_B : U_B + 3] = inputs.B_ECI_T
    u[U_DIPOLE : U_DIPOLE + 3] = inputs.dipole_B_Am2
    u[U_HDOT : U_HDOT + 4] = inputs.hdot_RW_Nm
    u[U_THRCOEF] = inputs.thrust_coef_m3ps
    u[U_RHO] = inputs.rho_kgm3
    u[U_WIND : U_WIND + 3] = inputs.wind_ECI_mps
    u[U_COROT] = 1.0 if inputs.corotating else 0.0
    if not np.all(np.isfinite(u)):
        raise ValueError(f"DynamicsInputs: non-finite input in {inputs!r}")
    return u


# ----------------------------------------------------------------------------- numba core


@njit(cache=True)
def dcm_from_quat(q: FloatArray) -> FloatArray:
    """C_BA of ``q_A2B`` (same formula as :func:`vleo_hil.gnc.quat.to_dcm`)."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    C = np.empty((3, 3))
    C[0, 0] = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    C[0, 1] = 2.0 * (q1 * q2 + q0 * q3)
    C[0, 2] = 2.0 * (q1 * q3 - q0 * q2)
    C[1, 0] = 2.0 * (q1 * q2 - q0 * q3)
    C[1, 1] = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    C[1, 2] = 2.0 * (q2 * q3 + q0 * q1)
    C[2, 0] = 2.0 * (q1 * q3 + q0 * q2)
    C[2, 1] = 2.0 * (q2 * q3 - q0 * q1)
    C[2, 2] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    return C


@njit(cache=True)
def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit(cache=True)
def accel_central_j2(r: FloatArray, mu: float, J2: float, Re: float) -> FloatArray:
    """Point-mass plus J2 gravity [m/s²] in a frame whose z is the Earth's pole (1)-(2)."""
    x, y, z = r[0], r[1], r[2]
    r2 = x * x + y * y + z * z
    rn = math.sqrt(r2)
    k = -mu / (r2 * rn)
    f = 1.5 * J2 * Re * Re / r2
    zz = 5.0 * z * z / r2
    a = np.empty(3)
    a[0] = k * x * (1.0 + f * (1.0 - zz))
    a[1] = k * y * (1.0 + f * (1.0 - zz))
    a[2] = k * z * (1.0 + f * (3.0 - zz))
    return a


@njit(cache=True)
def relative_velocity_B(x: FloatArray, u: FloatArray, p: FloatArray) -> FloatArray:
    """Body-frame velocity of the spacecraft relative to the air, u = −u_∞ (40) [fix]."""
    r = x[0:3]
    we = p[P_WE] * u[U_COROT]
    v_rel = np.empty(3)
    v_rel[0] = x[3] + we * r[1] - u[U_WIND]
    v_rel[1] = x[4] - we * r[0] - u[U_WIND + 1]
    v_rel[2] = x[5] - u[U_WIND + 2]
    return dcm_from_quat(x[6:10]) @ v_rel


@njit(cache=True)
def torques_B(x: FloatArray, u: FloatArray, p: FloatArray) -> FloatArray:
    """Body torques (3, 6) columns: gravity gradient, aero, thrust, magnetic, wheel, total.

    Row-stacked as ``out[k]`` for k in (τ_g, τ_D, τ_T, τ_MT, τ_RW, τ_total) where
    τ_RW = −C_RW ḣ − ω × C_RW h (50) and τ_total also contains −ω × I ω (4).
    """
    r = x[0:3]
    q = x[6:10]
    w = x[10:13]
    h = x[13:17]
    C = dcm_from_quat(q)
    I = p[P_I : P_I + 9].reshape((3, 3))
    Crw = p[P_CRW : P_CRW + 12].reshape((3, 4))
    out = np.zeros((6, 3))
    # gravity gradient (4): 3 μ / |r|^5 r_B × I r_B
    r_B = C @ r
    rn = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    out[0] = 3.0 * p[P_MU] / rn**5 * _cross(r_B, I @ r_B)
    out[1] = u[U_TAUAERO : U_TAUAERO + 3]
    # thrust (54)-(55): T_B = [ṁ_thr u_e, 0, 0], τ_T = lever × T (lever = −Δr_CoG [fix])
    u_B = relative_velocity_B(x, u, p)
    T = np.zeros(3)
    T[0] = u[U_THRCOEF] * u[U_RHO] * max(0.0, u_B[0])
    out[2] = _cross(p[P_DRCOG : P_DRCOG + 3], T)
    # magnetorquer (49): m × B
    out[3] = _cross(u[U_DIPOLE : U_DIPOLE + 3], C @ u[U_B : U_B + 3])
    # wheels (50): −C ḣ − ω × C h
    out[4] = -(Crw @ u[U_HDOT : U_HDOT + 4]) - _cross(w, Crw @ h)
    out[5] = out[0] + out[1] + out[2] + out[3] + out[4] - _cross(w, I @ w)
    return out


@njit(cache=True)
def thrust_B(x: FloatArray, u: FloatArray, p: FloatArray) -> FloatArray:
    """Thrust vector in body axes (54) [N]."""
    u_B = relative_velocity_B(x, u, p)
    T = np.zeros(3)
    T[0] = u[U_THRCOEF] * u[U_RHO] * max(0.0, u_B[0])
    return T


@njit(cache=True)
def derivatives_into(x: FloatArray, u: FloatArray, p: FloatArray, xd: FloatArray) -> None:
    """ẋ of the 17-element state into ``xd``, (1)-(4) with (50), (54), (55).

    Written out in scalars (no temporary arrays): this is the inner loop of the
    hardware-in-the-loop tick. :func:`torques_B` is the readable twin used for outputs
    and tests.
    """
    rx, ry, rz = x[0], x[1], x[2]
    vx, vy, vz = x[3], x[4], x[5]
    q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    # DCM C_BN of q_ECI2B (same formula as vleo_hil.gnc.quat.to_dcm)
    c00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    c01 = 2.0 * (q1 * q2 + q0 * q3)
    c02 = 2.0 * (q1 * q3 - q0 * q2)
    c10 = 2.0 * (q1 * q2 - q0 * q3)
    c11 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    c12 = 2.0 * (q2 * q3 + q0 * q1)
    c20 = 2.0 * (q1 * q3 + q0 * q2)
    c21 = 2.0 * (q2 * q3 - q0 * q1)
    c22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    # (1)-(2): central + J2 (z = pole) + held residual
    mu = p[P_MU]
    r2 = rx * rx + ry * ry + rz * rz
    rn = math.sqrt(r2)
    k = -mu / (r2 * rn)
    f = 1.5 * p[P_J2] * p[P_RE] * p[P_RE] / r2
    zz = 5.0 * rz * rz / r2
    ax = k * rx * (1.0 + f * (1.0 - zz)) + u[U_ARES]
    ay = k * ry * (1.0 + f * (1.0 - zz)) + u[U_ARES + 1]
    az = k * rz * (1.0 + f * (3.0 - zz)) + u[U_ARES + 2]
    # relative velocity in body axes (40) [fix] and thrust (51)-(54) along +x_B
    we = p[P_WE] * u[U_COROT]
    ux = vx + we * ry - u[U_WIND]
    uy = vy - we * rx - u[U_WIND + 1]
    uz = vz - u[U_WIND + 2]
    uBx = c00 * ux + c01 * uy + c02 * uz
    T = u[U_THRCOEF] * u[U_RHO] * max(0.0, uBx)
    Fx = u[U_FAERO] + T
    Fy = u[U_FAERO + 1]
    Fz = u[U_FAERO + 2]
    im = 1.0 / p[P_MASS]
    ax += (c00 * Fx + c10 * Fy + c20 * Fz) * im
    ay += (c01 * Fx + c11 * Fy + c21 * Fz) * im
    az += (c02 * Fx + c12 * Fy + c22 * Fz) * im
    xd[0] = vx
    xd[1] = vy
    xd[2] = vz
    xd[3] = ax
    xd[4] = ay
    xd[5] = az
    # (3): q̇ = ½ q ∘ [0, ω]
    xd[6] = 0.5 * (-q1 * wx - q2 * wy - q3 * wz)
    xd[7] = 0.5 * (q0 * wx + q2 * wz - q3 * wy)
    xd[8] = 0.5 * (q0 * wy - q1 * wz + q3 * wx)
    xd[9] = 0.5 * (q0 * wz + q1 * wy - q2 * wx)
    # torques in body axes
    I = p[P_I : P_I + 9]
    # gravity gradient (4): 3 μ / |r|^5 r_B × I r_B
    bx = c00 * rx + c01 * ry + c02 * rz
    by = c10 * rx + c11 * ry + c12 * rz
    bz = c20 * rx + c21 * ry + c22 * rz
    Ibx = I[0] * bx + I[1] * by + I[2] * bz
    Iby = I[3] * bx + I[4] * by + I[5] * bz
    Ibz = I[6] * bx + I[7] * by + I[8] * bz
    g = 3.0 * mu / (r2 * r2 * rn)
    tx = g * (by * Ibz - bz * Iby) + u[U_TAUAERO]
    ty = g * (bz * Ibx - bx * Ibz) + u[U_TAUAERO + 1]
    tz = g * (bx * Iby - by * Ibx) + u[U_TAUAERO + 2]
    # thrust torque (55): lever × [T, 0, 0], lever = −Δr_CoG [fix] (see pack_params)
    ty += p[P_DRCOG + 2] * T
    tz -= p[P_DRCOG + 1] * T
    # magnetorquer (49): m × B_B
    Bx, By, Bz = u[U_B], u[U_B + 1], u[U_B + 2]
    BBx = c00 * Bx + c01 * By + c02 * Bz
    BBy = c10 * Bx + c11 * By + c12 * Bz
    BBz = c20 * Bx + c21 * By + c22 * Bz
    mx, my, mz = u[U_DIPOLE], u[U_DIPOLE + 1], u[U_DIPOLE + 2]
    tx += my * BBz - mz * BBy
    ty += mz * BBx - mx * BBz
    tz += mx * BBy - my * BBx
    # wheels (50): −C ḣ − ω × (C h), and the body's own −ω × I ω (4)
    Hx = I[0] * wx + I[1] * wy + I[2] * wz
    Hy = I[3] * wx + I[4] * wy + I[5] * wz
    Hz = I[6] * wx + I[7] * wy + I[8] * wz
    for j in range(4):
        hj = x[13 + j]
        dj = u[U_HDOT + j]
        ex = p[P_CRW + j]
        ey = p[P_CRW + 4 + j]
        ez = p[P_CRW + 8 + j]
        Hx += ex * hj
        Hy += ey * hj
        Hz += ez * hj
        tx -= ex * dj
        ty -= ey * dj
        tz -= ez * dj
        xd[13 + j] = dj
    tx -= wy * Hz - wz * Hy
    ty -= wz * Hx - wx * Hz
    tz -= wx * Hy - wy * Hx
    J = p[P_IINV : P_IINV + 9]
    xd[10] = J[0] * tx + J[1] * ty + J[2] * tz
    xd[11] = J[3] * tx + J[4] * ty + J[5] * tz
    xd[12] = J[6] * tx + J[7] * ty + J[8] * tz


@njit(cache=True)
def derivatives_core(x: FloatArray, u: FloatArray, p: FloatArray) -> FloatArray:
    """ẋ of the 17-element state (allocating wrapper of :func:`derivatives_into`)."""
    xd = np.empty(N_X)
    derivatives_into(x, u, p, xd)
    return xd


@njit(cache=True)
def normalize_quat_inplace(x: FloatArray) -> None:
    """Renormalise the quaternion slot x[6:10] (sign kept for continuity)."""
    n = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= n


@njit(cache=True)
def rk4_step_core(x: FloatArray, u: FloatArray, p: FloatArray, dt: float) -> FloatArray:
    """One classical RK4 step of :func:`derivatives_into`, quaternion renormalised."""
    n = x.shape[0]
    k = np.empty((4, n))
    xt = np.empty(n)
    derivatives_into(x, u, p, k[0])
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k[0, i]
    derivatives_into(xt, u, p, k[1])
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k[1, i]
    derivatives_into(xt, u, p, k[2])
    for i in range(n):
        xt[i] = x[i] + dt * k[2, i]
    derivatives_into(xt, u, p, k[3])
    xn = np.empty(n)
    h6 = dt / 6.0
    for i in range(n):
        xn[i] = x[i] + h6 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
    normalize_quat_inplace(xn)
    return xn


# ----------------------------------------------------------------------------- Python API


def check_state(x: FloatArray) -> FloatArray:
    """Validate a state vector; return it as a float array of length 17."""
    arr = np.asarray(x, dtype=float)
    if arr.shape != (N_X,):
        raise ValueError(f"state: expected {N_X} elements, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("state: non-finite element")
    if np.linalg.norm(arr[0:3]) < 1.0e5:
        raise ValueError(f"state: |r_ECI_m| = {np.linalg.norm(arr[0:3]):.3g} m is inside the Earth")
    qn = np.linalg.norm(arr[6:10])
    if abs(qn - 1.0) > 1e-6:
        raise ValueError(f"state: q_ECI2B not unit (norm {qn})")
    return arr


def make_state(
    r_ECI_m: FloatArray,
    v_ECI_mps: FloatArray,
    q_ECI2B: FloatArray | None = None,
    omega_BN_B_radps: FloatArray | None = None,
    h_RW_Nms: FloatArray | None = None,
) -> FloatArray:
    """Assemble the 17-element state vector (defaults: identity attitude, at rest)."""
    x = np.zeros(N_X)
    x[0:3] = r_ECI_m
    x[3:6] = v_ECI_mps
    x[6:10] = (1.0, 0.0, 0.0, 0.0) if q_ECI2B is None else q_ECI2B
    x[10:13] = 0.0 if omega_BN_B_radps is None else omega_BN_B_radps
    x[13:17] = 0.0 if h_RW_Nms is None else h_RW_Nms
    return check_state(x)


def derivatives(
    t_s: float, x: FloatArray, inputs: DynamicsInputs, params: SpacecraftParams
) -> FloatArray:
    """Time derivative of the state (pure function).

    Args:
        t_s: time [s] (the equations are autonomous given held inputs; kept for the
            integrator signature).
        x: 17-element state (see module docstring).
        inputs: inputs held over the step.
        params: spacecraft parameters.

    Returns:
        ẋ (17,), units of the state per second.
    """
    del t_s
    return np.asarray(derivatives_core(check_state(x), pack_inputs(inputs), pack_params(params)))


def angular_momentum_ECI(x: FloatArray, params: SpacecraftParams) -> FloatArray:
    """Total angular momentum about the CoG in ECI axes, C_BN^T (I ω + C_RW h) [N m s]."""
    C = dcm_from_quat(np.asarray(x[6:10], dtype=float))
    H_B = params.inertia @ x[10:13] + params.C_RW_array @ x[13:17]
    return np.asarray(C.T @ H_B)


def rotational_energy_J(x: FloatArray, params: SpacecraftParams) -> float:
    """Kinetic energy of the body rotation ½ ωᵀ I ω [J] (wheels excluded)."""
    w = x[10:13]
    return float(0.5 * w @ params.inertia @ w)


# ----------------------------------------------------------------------------- fused tick

# layout of the interpolated environment vector E (see sim_server.truth)
E_B = 0  # 3, magnetic field [T], ECI
E_RHO = 3  # Σ n_s m_s [kg/m³]
E_WIND = 4  # 3, wind [m/s], ECI
E_SUN = 7  # 3, Earth -> Sun [m], ECI
E_ECL = 10  # eclipse factor
N_E = 11


@njit(cache=True)
def env_weights(fe: float, quad: bool) -> tuple[float, float, float]:
    """Interpolation weights of the samples (previous, start, end) at fraction ``fe``.

    ``quad``: quadratic Lagrange through the three equally spaced samples (error
    O(Δ³)); otherwise linear between start and end (error f''Δ²/8).
    """
    if quad:
        return 0.5 * fe * (fe - 1.0), 1.0 - fe * fe, 0.5 * fe * (fe + 1.0)
    return 0.0, 1.0 - fe, fe


@njit(cache=True)
def interp_inputs_core(
    u: FloatArray, fg: float, Ga: FloatArray, Gb: FloatArray, fe: float, Es: FloatArray,
    quad: bool,
) -> None:
    """Write the interpolated gravity residual, field, density and wind into ``u``.

    Gravity residual: linear in time between ``Ga`` and ``Gb`` (fraction ``fg``).
    Environment: rows of ``Es`` are the samples (previous, start, end) of the interval;
    weights from :func:`env_weights`; the density is interpolated in its logarithm when
    all samples used are positive.
    """
    wc, wa, wb = env_weights(fe, quad)
    for i in range(3):
        u[U_ARES + i] = Ga[i] + fg * (Gb[i] - Ga[i])
        j = E_B + i
        u[U_B + i] = wc * Es[0, j] + wa * Es[1, j] + wb * Es[2, j]
        j = E_WIND + i
        u[U_WIND + i] = wc * Es[0, j] + wa * Es[1, j] + wb * Es[2, j]
    rc, ra, rb_ = Es[0, E_RHO], Es[1, E_RHO], Es[2, E_RHO]
    if ra > 0.0 and rb_ > 0.0 and (rc > 0.0 or not quad):
        lc = math.log(rc) if quad else 0.0
        u[U_RHO] = math.exp(wc * lc + wa * math.log(ra) + wb * math.log(rb_))
    else:
        u[U_RHO] = max(0.0, wc * rc + wa * ra + wb * rb_)


@njit(cache=True)
def truth_step_core(
    x: FloatArray, u: FloatArray, p: FloatArray, mode: FloatArray, torque_cmd: FloatArray,
    speed_cmd: FloatArray, dt: float, fg: float, Ga: FloatArray, Gb: FloatArray, fe: float,
    Es: FloatArray, quad: bool,
) -> FloatArray:
    """One hardware-in-the-loop tick: interpolate inputs, saturate wheels (45)-(46), RK4."""
    interp_inputs_core(u, fg, Ga, Gb, fe, Es, quad)
    hdot = wheel_motor_torques_core(x[13:17], mode, torque_cmd, speed_cmd, dt, p[P_TAUMAX],
                                    p[P_HMAX], p[P_IRW], p[P_SPEEDLOOP])
    for i in range(4):
        u[U_HDOT + i] = hdot[i]
    return rk4_step_core(x, u, p, dt)


@njit(cache=True)
def truth_multi_step_core(
    x: FloatArray, u: FloatArray, p: FloatArray, mode: FloatArray, torque_cmd: FloatArray,
    speed_cmd: FloatArray, dt: float, n: int, fg0: float, dfg: float, Ga: FloatArray,
    Gb: FloatArray, fe0: float, dfe: float, Es: FloatArray, quad: bool,
) -> FloatArray:
    """``n`` ticks of :func:`truth_step_core`; tick k uses fractions fg0 + k dfg, fe0 + k dfe."""
    for k in range(n):
        x = truth_step_core(x, u, p, mode, torque_cmd, speed_cmd, dt, fg0 + k * dfg, Ga, Gb,
                            fe0 + k * dfe, Es, quad)
    return x
