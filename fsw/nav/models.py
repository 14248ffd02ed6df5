"""Process and measurement models shared by the additive EKF and the MEKF (pure maths).

State (docs/model.md (19)), 16 elements: ``x = [r_ECI_m(3), v_ECI_mps(3), q_ECI2B(4),
omega_BN_B_radps(3), b_gyro_B_radps(3)]``. The MEKF error state has 15 elements:
``[δr, δv, δθ, δω, δb]`` with the true attitude ``q = q̂ ∘ exp(δθ)`` (δθ a small
rotation in body axes). With ``NavParams.disturbance_tau_s`` the MEKF appends the
disturbance torque ``tau_dist_B_Nm(3)`` (19 elements, error state ``[…, δd]``, 18).
Jacobians are analytic; derivations in docs/fsw_algorithms.md section 2. The J2 model
here is the FSW's own (independent of the simulator).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fsw.nav.params import NavParams
from vleo_hil.gnc import quat
from vleo_hil.gnc.orbit import cross3, norm3

FloatArray = NDArray[np.float64]

IR = slice(0, 3)
IV = slice(3, 6)
IQ = slice(6, 10)
IW = slice(10, 13)
IB = slice(13, 16)
ID = slice(16, 19)
# error-state slices
ER = slice(0, 3)
EV = slice(3, 6)
ET = slice(6, 9)
EW = slice(9, 12)
EB = slice(12, 15)
ED = slice(15, 18)

_I3 = np.eye(3)
_I6 = np.eye(6)


def skew(v: FloatArray) -> FloatArray:
    """Cross-product matrix ``[v×]`` with ``[v×] w = v × w``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def qmat_left(q: FloatArray) -> FloatArray:
    """``L(q)`` with ``q ∘ p = L(q) p``."""
    q0, q1, q2, q3 = q
    return np.array([[q0, -q1, -q2, -q3], [q1, q0, -q3, q2], [q2, q3, q0, -q1],
                     [q3, -q2, q1, q0]])


def qmat_right(p: FloatArray) -> FloatArray:
    """``R(p)`` with ``q ∘ p = R(p) q``."""
    p0, p1, p2, p3 = p
    return np.array([[p0, -p1, -p2, -p3], [p1, p0, p3, -p2], [p2, -p3, p0, p1],
                     [p3, p2, -p1, p0]])


def xi(q: FloatArray) -> FloatArray:
    """``Ξ(q)`` (4×3) with ``q ∘ [0, v] = Ξ(q) v``."""
    return qmat_left(q)[:, 1:]


def _gravity(r_ECI_m: FloatArray, p: NavParams) -> tuple[
        tuple[float, float, float], list[list[float]]]:
    """Two-body + J2 acceleration and its gradient in scalar arithmetic (fast for 3×3).

    a = −μ r/r³ + s u, s = −(3/2) J2 μ R²/r⁵, u = [x f1, y f1, z f3], f1 = 1 − 5z²/r²,
    f3 = 3 − 5z²/r²;  G_ij = δ_ij (s f_i − μ/r³) + r_i (3μ r_j/r⁵ + s g_j) + u_i ∂s/∂r_j,
    ∂s/∂r_j = −5 s r_j/r², g_j = ∂f/∂r_j = −5 ∂(z²/r²)/∂r_j.
    """
    x, y, z = float(r_ECI_m[0]), float(r_ECI_m[1]), float(r_ECI_m[2])
    r2 = x * x + y * y + z * z
    rn = math.sqrt(r2)
    mu_r3 = p.mu_m3ps2 / (rn * r2)
    s = -1.5 * p.J2 * p.mu_m3ps2 * p.R_E_m**2 / (r2 * r2 * rn)
    z2 = z * z / r2
    f = (1.0 - 5.0 * z2, 1.0 - 5.0 * z2, 3.0 - 5.0 * z2)
    rr = (x, y, z)
    u = (x * f[0], y * f[1], z * f[2])
    a = (-mu_r3 * x + s * u[0], -mu_r3 * y + s * u[1], -mu_r3 * z + s * u[2])
    c = -5.0 * s / r2
    g = [10.0 * z2 * rj / r2 for rj in rr]  # −5 · (−2 z² r_j / r⁴)
    g[2] -= 10.0 * z / r2  # −5 · (2 z / r²)
    w = [3.0 * mu_r3 * rr[j] / r2 + s * g[j] for j in range(3)]
    G = [[rr[i] * w[j] + u[i] * c * rr[j] for j in range(3)] for i in range(3)]
    for i in range(3):
        G[i][i] += s * f[i] - mu_r3
    return a, G


def accel_gravity(r_ECI_m: FloatArray, p: NavParams) -> FloatArray:
    """Two-body + J2 acceleration [m/s²] (ECI z taken as the Earth's axis)."""
    return np.array(_gravity(r_ECI_m, p)[0])


def gravity_gradient(r_ECI_m: FloatArray, p: NavParams) -> FloatArray:
    """``G = ∂a/∂r`` (3×3) of :func:`accel_gravity` [1/s²]."""
    return np.array(_gravity(r_ECI_m, p)[1])


def _rk4_translational(
    r: FloatArray, v: FloatArray, dt: float, p: NavParams
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One RK4 step of (r, v) and, by the same stages, its exact 6×6 Jacobian.

    The variational equation dΦ/dt = [[0, I], [G, 0]] Φ integrated with the same RK4
    stages gives exactly the derivative of the discrete RK4 map.
    """

    def deriv(rr: FloatArray, vv: FloatArray, Phi: FloatArray) -> tuple[
            FloatArray, FloatArray, FloatArray]:
        a, G = _gravity(rr, p)
        dPhi = np.empty((6, 6))
        dPhi[0:3] = Phi[3:6]
        dPhi[3:6] = np.array(G) @ Phi[0:3]
        return vv, np.array(a), dPhi

    Phi0 = _I6
    k1r, k1v, K1 = deriv(r, v, Phi0)
    k2r, k2v, K2 = deriv(r + 0.5 * dt * k1r, v + 0.5 * dt * k1v, Phi0 + 0.5 * dt * K1)
    k3r, k3v, K3 = deriv(r + 0.5 * dt * k2r, v + 0.5 * dt * k2v, Phi0 + 0.5 * dt * K2)
    k4r, k4v, K4 = deriv(r + dt * k3r, v + dt * k3v, Phi0 + dt * K3)
    c = dt / 6.0
    r1 = r + c * (k1r + 2 * k2r + 2 * k3r + k4r)
    v1 = v + c * (k1v + 2 * k2v + 2 * k3v + k4v)
    Phi = Phi0 + c * (K1 + 2 * K2 + 2 * K3 + K4)
    return r1, v1, Phi


def _exp_quat_and_jacobian(omega: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """``dq = exp(½ ω Δt)`` = [cos(θ/2), sin(θ/2) φ/θ] (φ = ωΔt, θ = |φ|) and ∂dq/∂ω (4×3)."""
    phi = omega * dt
    th = norm3(phi)
    h = 0.5 * th
    if th < 1e-4:
        s = 0.5 - th * th / 48.0
        c2 = -1.0 / 24.0
        cosh = 1.0 - h * h / 2.0
    else:
        s = math.sin(h) / th
        c2 = (0.5 * math.cos(h) * th - math.sin(h)) / th**3
        cosh = math.cos(h)
    dq = np.concatenate(([cosh], s * phi))
    D = np.empty((4, 3))
    D[0] = -0.5 * s * phi
    D[1:] = s * _I3 + c2 * np.outer(phi, phi)
    return dq, D * dt


def right_jacobian(phi: FloatArray) -> FloatArray:
    """Right Jacobian of the rotation-vector exponential: exp(φ+δ) ≈ exp(φ) ∘ exp(J_r δ)."""
    th = norm3(phi)
    S = skew(phi)
    if th < 1e-5:
        return _I3 - 0.5 * S + S @ S / 6.0
    return _I3 - (1 - math.cos(th)) / th**2 * S + (th - math.sin(th)) / th**3 * (S @ S)


def angular_accel(
    omega_B_radps: FloatArray, tau_B_Nm: FloatArray | None, p: NavParams,
    h_B_Nms: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Angular acceleration [rad/s²] and its Jacobian ∂ω̇/∂ω for the rate prediction.

    ``p.rigid_body``: Euler's equation with the wheels' momentum ``h_B_Nms`` (body axes),
    ω̇ = I⁻¹(τ − ω × (Iω + h)), ∂ω̇/∂ω = −I⁻¹([ω×]I − [(Iω + h)×]); otherwise the
    paper's ω̇ = I⁻¹τ (zero without a torque). ``tau_B_Nm`` is the known net external
    and wheel-reaction torque on the body, −C ḣ + m × B (None: zero). The gyroscopic
    term of the wheels is the filter's, not an input: evaluated at the estimate and
    passed in, its ∂/∂ω = [h×] would be missing from F, and the rate error would
    precess at |h|/I (0.04 rad/s at 5 mN m s) unseen (docs/fsw_algorithms.md 2.1).
    """
    inertia = np.asarray(p.inertia_kgm2, dtype=float)
    alpha = np.zeros(3) if tau_B_Nm is None else np.asarray(tau_B_Nm, dtype=float) / inertia
    if not p.rigid_body:
        return alpha, np.zeros((3, 3))
    H = inertia * omega_B_radps
    if h_B_Nms is not None:
        H = H + np.asarray(h_B_Nms, dtype=float)
    alpha = alpha - cross3(omega_B_radps, H) / inertia
    J = -(skew(omega_B_radps) * inertia[None, :] - skew(H)) / inertia[:, None]
    return alpha, J


def propagate(
    x: FloatArray, dt: float, p: NavParams, tau_B_Nm: FloatArray | None = None,
    h_B_Nms: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Prediction (23)-(27) of the 16-state and its Jacobian F = ∂x⁺/∂x (16×16).

    Translational: RK4 (default) or the paper's Euler (23)-(24). Attitude: the
    exponential ``q⁺ = q ∘ exp(½ω̄Δt)`` (default) or the paper's additive Euler (25)
    ``q⁺ = q + ½ q ∘ [0, ω̄] Δt`` (not normalised), with ω̄ = ω + ½ I⁻¹τ Δt the mean rate
    over the step. ω⁺ = ω + ω̇Δt (26) with ω̇ from :func:`angular_accel` (the paper's
    ω⁺ = ω is ``rigid_body=False`` without a torque); b⁺ = b − b Δt/τ_b (27).
    """
    r, v, q, w, b = x[IR], x[IV], x[IQ], x[IW], x[IB]
    n = x.shape[0]
    F = np.zeros((n, n))
    xn = np.empty(n)
    inv_I = 1.0 / np.asarray(p.inertia_kgm2, dtype=float)
    if n == 19:
        # the estimated disturbance torque acts like the known torque input
        d = x[ID]
        tau_B_Nm = d if tau_B_Nm is None else np.asarray(tau_B_Nm, dtype=float) + d
    if p.translational == "rk4":
        xn[IR], xn[IV], F[0:6, 0:6] = _rk4_translational(r, v, dt, p)
    else:
        xn[IR] = r + v * dt  # (23)
        xn[IV] = v + accel_gravity(r, p) * dt  # (24)
        F[IR, IR] = _I3
        F[IR, IV] = dt * _I3
        F[IV, IR] = gravity_gradient(r, p) * dt
        F[IV, IV] = _I3
    alpha, J = angular_accel(w, tau_B_Nm, p, h_B_Nms)
    w_step = w + 0.5 * dt * alpha  # mean rate over the step
    dstep = _I3 + 0.5 * dt * J  # ∂w_step/∂ω
    if p.attitude == "exp":
        dq, D = _exp_quat_and_jacobian(w_step, dt)
        xn[IQ] = quat.multiply(q, dq)  # (25) with the exponential map
        F[IQ, IQ] = qmat_right(dq)
        F[IQ, IW] = qmat_left(q) @ D @ dstep
        if n == 19:
            F[IQ, ID] = qmat_left(q) @ D * (0.5 * dt * inv_I)[None, :]
    else:
        Xq = xi(q)
        xn[IQ] = q + 0.5 * dt * (Xq @ w_step)  # (25) as printed
        F[IQ, IQ] = np.eye(4) + 0.5 * dt * qmat_right(np.concatenate(([0.0], w_step)))
        F[IQ, IW] = 0.5 * dt * Xq @ dstep
        if n == 19:
            F[IQ, ID] = 0.5 * dt * Xq * (0.5 * dt * inv_I)[None, :]
    xn[IW] = w + alpha * dt  # (26), with Euler's equation if p.rigid_body
    F[IW, IW] = _I3 + dt * J
    fb = 1.0 - dt / p.tau_bias_s
    xn[IB] = fb * b  # (27)
    F[IB, IB] = fb * _I3
    if n == 19:
        F[IW, ID] = np.diag(dt * inv_I)  # ∂ω⁺/∂d
        fd = math.exp(-dt / p.disturbance_tau_s) if p.disturbance_tau_s else 1.0
        xn[ID] = fd * x[ID]
        F[ID, ID] = fd * _I3
    return xn, F


def error_transition(omega_step: FloatArray, F16: FloatArray, dt: float) -> FloatArray:
    """Error-state transition Φ (15×15, or 18×18 with the disturbance) of the MEKF from the
    16-state (19-state) Jacobian.

    Translational, rate, bias and disturbance blocks are those of F; attitude
    (exponential map with the step's mean rate ``omega_step``): δθ⁺ = C(dq) δθ +
    J_r(ωΔt) Δt δω̄ with C(dq) the DCM of the step rotation and δω̄ = ½(I + Φ_ωω) δω
    + ½ Δt I⁻¹ δd the error of the mean rate.
    """
    w = omega_step
    n = F16.shape[0] - 1
    Phi = np.zeros((n, n))
    Phi[0:6, 0:6] = F16[0:6, 0:6]
    dq = quat.propagate(quat.IDENTITY, w, dt)
    Phi[ET, ET] = quat.to_dcm(dq)
    Phi[EW, EW] = F16[IW, IW]
    Phi[ET, EW] = right_jacobian(w * dt) * dt @ (0.5 * (_I3 + Phi[EW, EW]))
    Phi[EB, EB] = F16[IB, IB]
    if n == 18:
        Phi[EW, ED] = F16[IW, ID]
        Phi[ET, ED] = right_jacobian(w * dt) * dt @ (0.5 * F16[IW, ID])
        Phi[ED, ED] = F16[ID, ID]
    return Phi


def process_noise_error(dt: float, p: NavParams) -> FloatArray:
    """Process noise Q (15×15, 18×18 with the disturbance) in the error-state coordinates
    [δr, δv, δθ, δω, δb(, δd)].

    Piecewise-constant random acceleration σ_a and angular acceleration σ_α per step
    (discrete white-noise acceleration model; σ_α per body axis if
    ``sigma_alpha_axes_radps2`` is set) and bias random walk σ_bd² Δt.
    """
    n = 15 if p.disturbance_tau_s is None else 18
    Q = np.zeros((n, n))
    s_alpha = (np.asarray(p.sigma_alpha_axes_radps2, dtype=float)
               if p.sigma_alpha_axes_radps2 is not None else p.sigma_alpha_radps2)
    for sl0, sl1, sig in ((ER, EV, p.sigma_accel_mps2), (ET, EW, s_alpha)):
        S2 = np.diag(np.broadcast_to(np.square(sig), 3))
        Q[sl0, sl0] = 0.25 * dt**4 * S2
        Q[sl0, sl1] = 0.5 * dt**3 * S2
        Q[sl1, sl0] = 0.5 * dt**3 * S2
        Q[sl1, sl1] = dt**2 * S2
    Q[EB, EB] = p.sigma_bias_drift**2 * dt * _I3
    if p.disturbance_tau_s is not None:
        # discrete first-order Gauss-Markov: stationary σ_d², Q = σ_d² (1 − e^(−2Δt/τ_d))
        Q[ED, ED] = np.diag(np.square(p.sigma_disturbance_Nm)) * (
            1.0 - math.exp(-2.0 * dt / p.disturbance_tau_s))
    return Q


def error_to_full(q: FloatArray) -> FloatArray:
    """T (16×15): first-order map from the error state to the additive 16-state,
    δq = ½ Ξ(q) δθ."""
    T = np.zeros((16, 15))
    T[0:6, 0:6] = np.eye(6)
    T[IQ, ET] = 0.5 * xi(q)
    T[10:16, 9:15] = np.eye(6)
    return T


def full_to_error(q: FloatArray) -> FloatArray:
    """T⁺ (15×16): δθ = 2 Ξ(q)ᵀ δq for a unit quaternion (left inverse of :func:`error_to_full`)."""
    T = np.zeros((15, 16))
    T[0:6, 0:6] = np.eye(6)
    T[ET, IQ] = 2.0 * xi(q).T
    T[9:15, 10:16] = np.eye(6)
    return T


# ---------------------------------------------------------------- measurement models


def h_star_tracker(x: FloatArray, q_B2S: FloatArray) -> FloatArray:
    """Predicted star-tracker quaternion ``q_ECI2S = q_ECI2B ∘ q_B2S`` (8)."""
    return quat.multiply(x[IQ], q_B2S)


def H_star_tracker(x: FloatArray, q_B2S: FloatArray) -> FloatArray:
    """∂h/∂x (4×16) of :func:`h_star_tracker` (linear in q: R(q_B2S))."""
    H = np.zeros((4, 16))
    H[:, IQ] = qmat_right(q_B2S)
    return H


def h_sun_vector(x: FloatArray, s_ECI: FloatArray) -> FloatArray:
    """Predicted unit Sun vector in body axes ``s_B = C_BN(q) s_N``."""
    return quat.to_dcm(x[IQ]) @ s_ECI


def H_sun_vector(x: FloatArray, s_ECI: FloatArray) -> FloatArray:
    """∂(C(q) s)/∂x (3×16), with C(q) s = (q0² − q_v·q_v) s + 2 q_v (q_v·s) − 2 q0 q_v × s."""
    q0 = x[6]
    qv = x[7:10]
    s = s_ECI
    H = np.zeros((3, 16))
    H[:, 6] = 2.0 * q0 * s - 2.0 * cross3(qv, s)
    H[:, 7:10] = (-2.0 * np.outer(s, qv) + 2.0 * float(qv @ s) * _I3 + 2.0 * np.outer(qv, s)
                  + 2.0 * q0 * skew(s))
    return H


def H_gps(C_ECI2ECEF: FloatArray) -> FloatArray:
    """∂(C_EI r)/∂x (3×16) for the GPS ECEF position (12)."""
    H = np.zeros((3, 16))
    H[:, IR] = C_ECI2ECEF
    return H


def H_gyro() -> FloatArray:
    """∂(ω + b)/∂x (3×16) for the gyro (15)."""
    H = np.zeros((3, 16))
    H[:, IW] = _I3
    H[:, IB] = _I3
    return H


def to_error_H(H16: FloatArray, q: FloatArray) -> FloatArray:
    """Measurement Jacobian in error-state coordinates for non-attitude rows: H16 T(q)."""
    return H16 @ error_to_full(q)
