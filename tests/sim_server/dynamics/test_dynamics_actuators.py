"""Wheel saturation (44)-(46), magnetorquer clipping and torque (49), flat-plate drag."""

from __future__ import annotations

import numpy as np
import pytest

from sim_server.dynamics.actuators import (
    MODE_IDLE,
    MODE_SPEED,
    MODE_TORQUE,
    clip_dipole,
    magnetorquer_torque,
    wheel_motor_torques,
    wheel_rates_from_body_torque,
    wheel_speed_rpm,
)
from sim_server.dynamics.flat_plate import FlatPlateAero
from sim_server.params import SpacecraftParams

P = SpacecraftParams()
TORQUE = np.full(4, MODE_TORQUE)


def test_body_torque_allocation_is_minimum_norm_inverse() -> None:
    """(44): −C ḣ = τ exactly, and ḣ ⟂ null space of C (minimum norm)."""
    C = P.C_RW_array
    tau = np.array([1e-3, -2e-3, 5e-4])
    hdot = wheel_rates_from_body_torque(tau, C)
    assert np.allclose(-C @ hdot, tau, atol=1e-18)
    null = np.linalg.svd(C)[2][-1]
    assert abs(null @ hdot) < 1e-18


def test_torque_saturation_45() -> None:
    h = np.zeros(4)
    cmd = np.array([2e-3, -3e-3, 1e-3, -1.5e-3])
    out = wheel_motor_torques(h, TORQUE, cmd, np.zeros(4), 0.1, P)
    assert np.allclose(out, [1.5e-3, -1.5e-3, 1e-3, -1.5e-3], atol=0)


def test_speed_saturation_46_blocks_one_direction_only() -> None:
    hmax = P.wheel_h_max_Nms
    h = np.array([hmax, -hmax, hmax - 1e-5, 0.0])
    cmd = np.array([1e-3, -1e-3, 1e-3, 1e-3])
    out = wheel_motor_torques(h, TORQUE, cmd, np.zeros(4), 0.1, P)
    assert out[0] == 0.0 and out[1] == 0.0
    assert out[2] == pytest.approx(1e-4)  # lands exactly on the limit within the step
    assert out[3] == 1e-3
    back = wheel_motor_torques(h, TORQUE, -cmd, np.zeros(4), 0.1, P)
    assert back[0] == -1e-3 and back[1] == 1e-3  # away from the limit: full torque
    assert hmax == pytest.approx(3e-5 * 6000 * 2 * np.pi / 60)


def test_speed_mode_and_idle() -> None:
    h = np.zeros(4)
    mode = np.array([MODE_SPEED, MODE_SPEED, MODE_IDLE, MODE_SPEED])
    out = wheel_motor_torques(h, mode, np.ones(4), np.array([1.0, 8000.0, 100.0, -0.01]), 0.1, P)
    # 1 rpm: I_RW Δω / 0.1 s = 3e-5 · 0.1047 / 0.1 = 3.14e-5 N m (under the limit)
    assert out[0] == pytest.approx(3e-5 * 2 * np.pi / 60 / 0.1)
    assert out[1] == 1.5e-3
    assert out[2] == 0.0
    assert out[3] < 0.0
    assert wheel_speed_rpm(np.array([P.wheel_h_max_Nms]), P)[0] == pytest.approx(6000.0)


def test_wheel_bad_input_raises() -> None:
    with pytest.raises(ValueError, match="mode"):
        wheel_motor_torques(np.zeros(4), np.array([0, 1, 5, 0]), np.zeros(4), np.zeros(4), 0.1, P)
    with pytest.raises(ValueError, match="h_RW_Nms"):
        wheel_motor_torques(np.zeros(3), TORQUE, np.zeros(4), np.zeros(4), 0.1, P)
    with pytest.raises(ValueError, match="dt_s"):
        wheel_motor_torques(np.zeros(4), TORQUE, np.zeros(4), np.zeros(4), 0.0, P)


def test_dipole_clip_and_torque_perpendicular() -> None:
    m = clip_dipole(np.array([0.5, -0.2, -1.0]), P)
    assert np.array_equal(m, [0.3, -0.2, -0.3])
    B = np.array([2e-5, -1e-5, 4e-5])
    tau = magnetorquer_torque(m, B)
    assert abs(tau @ B) < 1e-24 and abs(tau @ m) < 1e-20
    # closed form for m ⟂ B: |τ| = |m||B|
    tau2 = magnetorquer_torque(np.array([0.3, 0, 0]), np.array([0, 3e-5, 0]))
    assert np.allclose(tau2, [0, 0, 9e-6])
    with pytest.raises(ValueError, match="dipole_B_Am2"):
        clip_dipole(np.array([np.nan, 0, 0]), P)


def test_flat_plate_drag_closed_form() -> None:
    """Flow along +x_B hits only the front plate: F = −½ ρ u² C_D A_f x̂, no torque."""
    aero = FlatPlateAero(Cd=2.2)
    F, tau = aero.force_torque(np.array([7700.0, 0, 0]), 1e-10, np.zeros(3))
    assert np.allclose(F, [-0.5 * 1e-10 * 7700.0**2 * 2.2 * 0.03, 0, 0], rtol=1e-12)
    assert np.allclose(tau, 0.0, atol=1e-20)
    # CoG offset along y_B: τ = (r_cp − Δr) × F
    _, tau = aero.force_torque(np.array([7700.0, 0, 0]), 1e-10, np.array([0, 0.02, 0]))
    assert np.allclose(tau, np.cross([0, -0.02, 0], F), rtol=1e-12)
    # drag opposes the relative velocity
    u = np.array([7000.0, 2000.0, -500.0])
    F, _ = aero.force_torque(u, 1e-10, np.zeros(3))
    assert np.allclose(np.cross(F, u), 0, atol=1e-12 * np.linalg.norm(F) * 7300) and F @ u < 0
