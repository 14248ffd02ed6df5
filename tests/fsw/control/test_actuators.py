"""Wheel allocation (44)-(46), magnetorquer unloading (47)-(49), SAFE damping laws."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from fsw.control import actuators as act
from fsw.control.attitude import C_RW
from vleo_hil.gnc import quat

RNG = np.random.default_rng(11)


def test_pyramid_matrix_is_43() -> None:
    s = math.sqrt(3) / 2
    np.testing.assert_allclose(C_RW, [[-s, s, 0, 0], [0, 0, -s, s], [0.5, 0.5, 0.5, 0.5]])
    np.testing.assert_allclose(np.linalg.norm(C_RW, axis=0), 1.0)


def test_unsaturated_allocation_is_exact() -> None:
    for _ in range(20):
        tau = RNG.normal(size=3) * 3e-4
        a = act.allocate_wheels(tau)
        assert a.scale == 1.0
        np.testing.assert_allclose(-C_RW @ a.hdot_Nm, tau, atol=1e-18)  # (44)
        np.testing.assert_allclose(a.tau_B_Nm, tau, atol=1e-18)
        # minimum-norm solution: orthogonal to the null space of C (≈ [1,1,-1,-1]/2)
        null = np.linalg.svd(C_RW)[2][-1]
        assert abs(a.hdot_Nm @ null) < 1e-18


def test_saturated_allocation_keeps_direction() -> None:
    for _ in range(20):
        tau = RNG.normal(size=3) * 1e-2
        a = act.allocate_wheels(tau)
        assert a.scale < 1.0
        assert np.abs(a.hdot_Nm).max() == pytest.approx(act.TAU_MAX_WHEEL_Nm, rel=1e-12)
        cosang = a.tau_B_Nm @ tau / (np.linalg.norm(a.tau_B_Nm) * np.linalg.norm(tau))
        assert cosang == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(a.tau_B_Nm, a.scale * tau, rtol=1e-12)


@pytest.mark.parametrize("k", range(4))
def test_three_wheel_allocation_exact(k: int) -> None:
    failed = tuple(i == k for i in range(4))
    for _ in range(10):
        tau = RNG.normal(size=3) * 2e-4
        a = act.allocate_wheels(tau, failed=failed)
        assert a.hdot_Nm[k] == 0.0 and not a.used[k]
        np.testing.assert_allclose(-C_RW @ a.hdot_Nm, tau, atol=1e-17)
        # the three remaining columns are square: the solution is the unique inverse
        cols = [i for i in range(4) if i != k]
        np.testing.assert_allclose(a.hdot_Nm[cols], -np.linalg.solve(C_RW[:, cols], tau),
                                   atol=1e-17)


def test_speed_limited_wheel_dropped() -> None:
    h = np.array([act.H_MAX_WHEEL_Nms, 0.0, 0.0, 0.0])
    # a torque that wants wheel 1 to spin further in the same sense
    tau = -C_RW[:, 0] * 1e-4
    a0 = act.allocate_wheels(tau)
    assert a0.hdot_Nm[0] > 0
    a = act.allocate_wheels(tau, h_RW_Nms=h)
    assert a.hdot_Nm[0] == 0.0 and not a.used[0]
    np.testing.assert_allclose(a.tau_B_Nm, tau, atol=1e-17)  # three wheels still do it
    # the opposite torque (spinning the wheel down) keeps all four wheels
    assert all(act.allocate_wheels(-tau, h_RW_Nms=h).used)


def test_unloading_opposes_momentum_and_respects_limits() -> None:
    for _ in range(200):
        B = quat.normalize(RNG.normal(size=4))[1:] * RNG.uniform(1.5e-5, 5e-5)
        h = RNG.normal(size=4) * RNG.choice([1e-4, 1e-2, 1e-1])
        m = act.unloading_dipole(B, h)
        tau = np.cross(m, B)
        hb = C_RW @ h
        assert tau @ hb <= 0.0  # (47): unloading torque opposes the stored momentum
        assert np.abs(m).max() <= act.M_MAX_Am2
    # unclipped: τ = −k_MT (C h)⊥B exactly
    B = np.array([2e-5, -1e-5, 3e-5])
    h = np.array([1e-4, -2e-4, 5e-5, 0.0])
    m = act.unloading_dipole(B, h)
    assert np.abs(m).max() < act.M_MAX_Am2
    hb = C_RW @ h
    Bh = B / np.linalg.norm(B)
    np.testing.assert_allclose(np.cross(m, B), -act.K_MT * (hb - Bh * (Bh @ hb)), atol=1e-20)
    with pytest.raises(ValueError, match="zero magnetic field"):
        act.unloading_dipole(np.zeros(3), h)


def test_rate_damping_laws_dissipate() -> None:
    for _ in range(100):
        w = RNG.normal(size=3) * 0.05
        B_N = RNG.normal(size=3) * 3e-5
        q = quat.normalize(RNG.normal(size=4))
        B_B = quat.rotate(q, B_N)
        m = act.gyro_damping_dipole(w, B_B)
        assert np.cross(m, B_B) @ w <= 0.0
        assert np.abs(m).max() <= act.M_MAX_Am2
        # B-dot: field fixed in ECI seen from a body turning at ω over a short interval
        dt = 0.1
        q2 = quat.propagate(q, w, dt)
        B_B2 = quat.rotate(q2, B_N)
        mb = act.bdot_dipole(B_B2, B_B, dt)
        assert np.cross(mb, B_B2) @ w <= 1e-30
        assert act.rate_damping_torque(w) @ w < 0


def test_bdot_magnitude_matches_closed_form() -> None:
    # Ḃ_B = −ω × B for an inertially fixed field: m = k ω × B
    w = np.array([0.0, 0.0, 0.01])
    B_N = np.array([2e-5, 0.0, 0.0])
    dt = 1e-3
    B0 = B_N
    B1 = quat.rotate(quat.from_axis_angle(w, float(np.linalg.norm(w)) * dt), B_N)
    m = act.bdot_dipole(B1, B0, dt, k_Am2sT=1e4)
    np.testing.assert_allclose(m, 1e4 * np.cross(w, B_N), rtol=1e-4, atol=5e-8)  # O(ω²Δt)


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="failed"):
        act.allocate_wheels(np.zeros(3), failed=(False,) * 3)
    with pytest.raises(ValueError, match="tau_B_Nm"):
        act.allocate_wheels(np.array([np.nan, 0, 0]))
    with pytest.raises(ValueError, match="dt_s"):
        act.bdot_dipole(np.ones(3), np.ones(3), 0.0)
    for combo in itertools.product([False, True], repeat=4):
        if sum(combo) == 4:
            a = act.allocate_wheels(np.ones(3) * 1e-4, failed=combo)
            assert not a.hdot_Nm.any()


def test_all_wheels_speed_limited_gives_no_torque() -> None:
    h = np.full(4, act.H_MAX_WHEEL_Nms)
    tau = -C_RW @ np.ones(4) * 1e-4  # wants every wheel to spin up further
    a = act.allocate_wheels(tau, h_RW_Nms=h)
    assert not any(a.used)
    assert not a.hdot_Nm.any()
