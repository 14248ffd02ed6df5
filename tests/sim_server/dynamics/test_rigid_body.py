"""Rigid-body dynamics against conservation laws and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_server.dynamics import rigid_body as rb
from sim_server.dynamics.actuators import MODE_TORQUE, wheel_motor_torques_core
from sim_server.params import SpacecraftParams
from vleo_hil.gnc import quat


def _rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    """Active rotation matrix about a unit axis (independent of the quaternion code)."""
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _free_p(params: SpacecraftParams) -> np.ndarray:
    """Packed parameters with μ = 0: no gravity, no gravity-gradient torque."""
    p = rb.pack_params(params)
    p[rb.P_MU] = 0.0
    return p


def _run(x: np.ndarray, u: np.ndarray, p: np.ndarray, dt: float, n: int) -> np.ndarray:
    for _ in range(n):
        x = rb.rk4_step_core(x, u, p, dt)
    return x


def test_dcm_matches_quat_library() -> None:
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = quat.normalize(rng.normal(size=4))
        assert np.allclose(rb.dcm_from_quat(q), quat.to_dcm(q), atol=1e-15)


def test_derivative_kinematics_matches_quat_library() -> None:
    params = SpacecraftParams()
    q = quat.normalize(np.array([0.9, 0.1, -0.3, 0.2]))
    w = np.array([0.01, -0.02, 0.03])
    x = rb.make_state(np.array([6.9e6, 0, 0]), np.array([0, 7.6e3, 0]), q, w)
    xd = rb.derivatives(0.0, x, rb.DynamicsInputs(), params)
    assert np.allclose(xd[6:10], quat.kinematics(q, w), atol=1e-16)


def test_torque_free_conserves_momentum_and_energy() -> None:
    params = SpacecraftParams()
    p = _free_p(params)
    u = np.zeros(rb.N_U)
    q0 = quat.normalize(np.array([0.7, 0.2, -0.5, 0.4]))
    x = rb.make_state(np.array([7e6, 0, 0]), np.array([0, 7.5e3, 0]), q0,
                      np.array([0.05, -0.2, 0.1]))
    H0 = rb.angular_momentum_ECI(x, params)
    E0 = rb.rotational_energy_J(x, params)
    x = _run(x, u, p, 0.01, 3000)
    H1 = rb.angular_momentum_ECI(x, params)
    E1 = rb.rotational_energy_J(x, params)
    assert np.linalg.norm(H1 - H0) / np.linalg.norm(H0) < 1e-9
    assert abs(E1 - E0) / E0 < 1e-9
    assert abs(np.linalg.norm(x[6:10]) - 1.0) < 1e-14


def test_axisymmetric_body_matches_analytic_solution() -> None:
    It, Ia = 0.4, 0.15
    params = SpacecraftParams(inertia_B_kgm2=((It, 0, 0), (0, It, 0), (0, 0, Ia)))
    p = _free_p(params)
    u = np.zeros(rb.N_U)
    wt, wz = 0.03, 0.2
    q0 = quat.from_axis_angle(np.array([1.0, 2.0, -0.5]), 0.8)
    x = rb.make_state(np.array([7e6, 0, 0]), np.zeros(3), q0, np.array([wt, 0.0, wz]))
    R_NB0 = quat.to_dcm(q0).T
    H_N = R_NB0 @ (params.inertia @ x[10:13])
    lam = (Ia - It) / It * wz
    Omega_p = np.linalg.norm(H_N) / It
    dt, n = 0.02, 1000
    for k in range(1, 6):
        x = _run(x, u, p, dt, n // 5)
        t = k * dt * n / 5
        w_ref = np.array([wt * math.cos(lam * t), wt * math.sin(lam * t), wz])
        assert np.allclose(x[10:13], w_ref, atol=1e-11)
        R_NB = _rodrigues(H_N, Omega_p * t) @ R_NB0 @ _rodrigues(np.array([0, 0, 1.0]), -lam * t)
        assert np.allclose(rb.dcm_from_quat(x[6:10]).T, R_NB, atol=1e-10)


@pytest.mark.parametrize("theta_deg", [0.0, 20.0, 45.0, 110.0])
def test_gravity_gradient_closed_form(theta_deg: float) -> None:
    params = SpacecraftParams()
    p = rb.pack_params(params)
    th = math.radians(theta_deg)
    r = 6.8e6
    q = quat.from_axis_angle(np.array([0, 0, 1.0]), th)
    x = rb.make_state(np.array([r, 0, 0]), np.array([0, 7.6e3, 0]), q)
    tau = rb.torques_B(x, np.zeros(rb.N_U), p)[0]
    Ixx, Iyy = 0.466, 0.432
    ref = 1.5 * params.mu_m3ps2 / r**3 * (Ixx - Iyy) * math.sin(2 * th)
    assert tau[0] == pytest.approx(0.0, abs=1e-22)
    assert tau[1] == pytest.approx(0.0, abs=1e-22)
    assert tau[2] == pytest.approx(ref, rel=1e-12, abs=1e-22)


def test_gravity_gradient_about_pitch_for_tilted_y_axis() -> None:
    """r along x_ECI, body tilted about y by θ.

    r_B = r(cos θ, 0, sin θ), so τ_y = 3μ/(2r³)(I_xx − I_zz) sin 2θ.
    """
    params = SpacecraftParams()
    p = rb.pack_params(params)
    th = math.radians(30.0)
    r = 6.8e6
    q = quat.from_axis_angle(np.array([0, 1.0, 0]), th)
    x = rb.make_state(np.array([r, 0, 0]), np.array([0, 7.6e3, 0]), q)
    tau = rb.torques_B(x, np.zeros(rb.N_U), p)[0]
    ref = 1.5 * params.mu_m3ps2 / r**3 * (0.466 - 0.139) * math.sin(2 * th)
    assert tau[1] == pytest.approx(ref, rel=1e-12)


def test_wheel_momentum_exchange_conserves_total_momentum() -> None:
    params = SpacecraftParams()
    p = _free_p(params)
    q0 = quat.normalize(np.array([0.3, 0.5, -0.1, 0.8]))
    x = rb.make_state(np.array([7e6, 0, 0]), np.zeros(3), q0, np.array([0.01, 0.0, -0.02]),
                      np.array([0.002, -0.001, 0.0, 0.004]))
    H0 = rb.angular_momentum_ECI(x, params)
    dt = 0.1
    mode = np.full(4, float(MODE_TORQUE))
    cmd = np.array([1.5e-3, -1.0e-4, 2.0e-3, 0.7e-3])  # wheel 3 above the torque limit
    h_max = params.wheel_h_max_Nms
    for _ in range(400):
        u = np.zeros(rb.N_U)
        u[rb.U_HDOT : rb.U_HDOT + 4] = wheel_motor_torques_core(
            x[13:17], mode, cmd, np.zeros(4), dt, params.wheel_torque_max_Nm, h_max,
            params.I_RW_kgm2, params.wheel_speed_loop_time_s)
        assert np.all(np.abs(u[rb.U_HDOT : rb.U_HDOT + 4]) <= params.wheel_torque_max_Nm)
        x = rb.rk4_step_core(x, u, p, dt)
        assert np.all(np.abs(x[13:17]) <= h_max * (1 + 1e-12))
    H1 = rb.angular_momentum_ECI(x, params)
    # RK4 truncation only (a wrong gyroscopic or reaction sign gives O(1) errors)
    assert np.linalg.norm(H1 - H0) / np.linalg.norm(H0) < 1e-8
    # wheels 0, 2, 3 ran into the speed limit (46) and stayed there
    assert x[13] == pytest.approx(h_max, rel=1e-12)
    assert x[15] == pytest.approx(h_max, rel=1e-12)
    assert x[16] == pytest.approx(h_max, rel=1e-12)
    assert abs(x[14]) < h_max


def test_magnetorquer_torque_perpendicular_to_field() -> None:
    params = SpacecraftParams()
    p = rb.pack_params(params)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = quat.normalize(rng.normal(size=4))
        x = rb.make_state(np.array([7e6, 1e5, 0]), np.array([0, 7.5e3, 0]), q)
        u = np.zeros(rb.N_U)
        B_ECI = rng.normal(size=3) * 3e-5
        m = rng.uniform(-0.3, 0.3, size=3)
        u[rb.U_B : rb.U_B + 3] = B_ECI
        u[rb.U_DIPOLE : rb.U_DIPOLE + 3] = m
        tau = rb.torques_B(x, u, p)[3]
        B_B = quat.rotate(q, B_ECI)
        assert abs(tau @ B_B) < 1e-12 * np.linalg.norm(tau) * np.linalg.norm(B_B) + 1e-30
        assert abs(tau @ m) < 1e-12 * np.linalg.norm(tau) * np.linalg.norm(m) + 1e-30
        assert np.allclose(tau, np.cross(m, B_B), rtol=1e-12, atol=1e-20)


def test_thrust_force_and_torque_from_core() -> None:
    """Thrust (54) along +x_B, acceleration T/M in ECI; torque about the CoG.

    CoG at +2 cm y_B, thrust through the geometric centre: lever (0, −0.02, 0) m, so
    τ = (0, −0.02, 0) × (T, 0, 0) = (0, 0, +0.02 T); the printed (55) gives the opposite.
    """
    params = SpacecraftParams(dr_cog_B_m=(0.0, 0.02, 0.0))
    p = rb.pack_params(params)
    p[rb.P_MU] = 0.0
    v = 7.7e3
    x = rb.make_state(np.array([7e6, 0, 0]), np.array([0, v, 0]),
                      quat.from_axis_angle(np.array([0, 0, 1.0]), math.pi / 2))
    u = np.zeros(rb.N_U)
    u[rb.U_THRCOEF] = 0.33 * 0.01 * 1.2e5
    u[rb.U_RHO] = 1e-10
    u[rb.U_COROT] = 0.0
    T_ref = 0.33 * 0.01 * 1.2e5 * 1e-10 * v
    tau = rb.torques_B(x, u, p)[2]
    assert tau == pytest.approx([0.0, 0.0, 0.02 * T_ref], rel=1e-12, abs=1e-20)
    p_printed = rb.pack_params(params.replace(printed_eq55_sign=True))
    tau_printed = rb.torques_B(x, u, p_printed)[2]
    assert tau_printed == pytest.approx([0.0, 0.0, -0.02 * T_ref], rel=1e-12, abs=1e-20)
    xd = rb.derivatives_core(x, u, p)
    assert xd[3:6] == pytest.approx([0.0, T_ref / 14.0, 0.0], rel=1e-9, abs=1e-20)


def test_state_validation_names_problem() -> None:
    with pytest.raises(ValueError, match="17 elements"):
        rb.check_state(np.zeros(5))
    bad = rb.make_state(np.array([7e6, 0, 0]), np.zeros(3))
    bad[6] = 2.0
    with pytest.raises(ValueError, match="not unit"):
        rb.check_state(bad)


def test_scalar_core_matches_array_torques_and_forces() -> None:
    """The unrolled derivative equals the readable array form on random inputs."""
    params = SpacecraftParams(inertia_B_kgm2=((0.466, 0.01, -0.02), (0.01, 0.432, 0.005),
                                              (-0.02, 0.005, 0.139)),
                              dr_cog_B_m=(0.01, 0.02, -0.03))
    p = rb.pack_params(params)
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = quat.normalize(rng.normal(size=4))
        x = rb.make_state(rng.normal(size=3) * 4e6, rng.normal(size=3) * 5e3, q,
                          rng.normal(size=3) * 0.05, rng.normal(size=4) * 0.01)
        u = rng.normal(size=rb.N_U) * 1e-4
        u[rb.U_THRCOEF] = 400.0
        u[rb.U_RHO] = 1e-10
        u[rb.U_COROT] = 1.0
        u[rb.U_WIND : rb.U_WIND + 3] = rng.normal(size=3) * 100
        xd = rb.derivatives_core(x, u, p)
        tau = rb.torques_B(x, u, p)[5]
        assert np.allclose(params.inertia @ xd[10:13], tau, rtol=1e-10, atol=1e-18)
        C = rb.dcm_from_quat(x[6:10])
        F_B = u[rb.U_FAERO : rb.U_FAERO + 3] + rb.thrust_B(x, u, p)
        a_ref = (rb.accel_central_j2(x[0:3], params.mu_m3ps2, params.J2, params.R_earth_m)
                 + u[rb.U_ARES : rb.U_ARES + 3] + C.T @ F_B / params.mass_kg)
        assert np.allclose(xd[3:6], a_ref, rtol=1e-12, atol=1e-15)
        assert np.allclose(xd[13:17], u[rb.U_HDOT : rb.U_HDOT + 4])
