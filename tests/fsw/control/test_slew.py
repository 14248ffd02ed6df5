"""The ACQUIRE slew law (fsw/control/slew.py) against analytic references: the rate bound
from the wheel momentum capacity along the pyramid's axes (with four and with three
wheels), the momentum the bounded slew needs (minimum-norm solution of C h = I ω by
least squares, not the allocation's pseudo-inverse), the small-angle equivalence with
(42), and a rigid-body slew integrated in the test (RK4, wheels, the allocation limits)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsw.control import actuators as act
from fsw.control import attitude as att
from fsw.control import slew
from vleo_hil.gnc import quat

I_B = np.array([0.466, 0.432, 0.139])
H_MAX = 3e-5 * 6000 * 2 * math.pi / 60  # I_RW × 6000 rpm


@pytest.mark.parametrize("f", [0.3, 0.6, 1.0])
def test_rate_bound_along_the_principal_axes(f: float) -> None:
    # x: wheels 1, 2 at ∓√3/2 share I_x ω; C Cᵀ = diag(3/2, 3/2, 1) gives each wheel
    # I_x ω (√3/2)/(3/2) = I_x ω/√3, so ω_max = √3 f h_max / I_x; likewise y; z: four
    # wheels at 1/2 each carry I_z ω / 2, so ω_max = 2 f h_max / I_z
    assert slew.slew_rate_bound(np.array([1.0, 0, 0]), f) == pytest.approx(
        math.sqrt(3) * f * H_MAX / 0.466, rel=1e-12)
    assert slew.slew_rate_bound(np.array([0, -2.0, 0]), f) == pytest.approx(
        math.sqrt(3) * f * H_MAX / 0.432, rel=1e-12)
    assert slew.slew_rate_bound(np.array([0, 0, 1.0]), f) == pytest.approx(
        2 * f * H_MAX / 0.139, rel=1e-12)
    # the default 0.6 of the limit: 2.41 deg/s about x, 2.60 about y, 9.32 about z
    if f == 0.6:
        assert [math.degrees(slew.slew_rate_bound(e)) for e in np.eye(3)] == \
            pytest.approx([2.41, 2.60, 9.32], abs=0.01)


def test_rate_bound_with_a_failed_wheel() -> None:
    # wheel 1 failed: about x only wheel 2 has an x component (√3/2); z balance
    # h2 + h3 + h4 = 0 and y balance h3 = h4 give h3 = h4 = -h2/2, so h2 = 2 I_x ω/√3
    failed = (True, False, False, False)
    assert slew.slew_rate_bound(np.array([1.0, 0, 0]), 0.5, failed) == pytest.approx(
        math.sqrt(3) * 0.5 * H_MAX / (2 * 0.466), rel=1e-12)


def test_the_momentum_a_bounded_slew_needs() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        e = rng.normal(size=3)
        e /= np.linalg.norm(e)
        w = slew.slew_rate_bound(e, 0.6)
        # minimum-norm wheel momenta taking the body momentum I ω e (lstsq, independent
        # of the pseudo-inverse the allocation uses)
        h, *_ = np.linalg.lstsq(att.C_RW, I_B * w * e, rcond=None)
        assert np.max(np.abs(h)) == pytest.approx(0.6 * H_MAX, rel=1e-9)
        assert att.C_RW @ h == pytest.approx(I_B * w * e, abs=1e-15)


def test_rotation_vector() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        e = rng.normal(size=3)
        e /= np.linalg.norm(e)
        th = rng.uniform(0, math.pi)
        q = quat.from_axis_angle(e, th)
        assert slew.rotation_vector(q) == pytest.approx(th * e, abs=1e-12)
        assert slew.rotation_vector(-q) == pytest.approx(th * e, abs=1e-12)  # same attitude
    # beyond π the shorter way round
    q = quat.from_axis_angle(np.array([0, 0, 1.0]), math.radians(200))
    assert slew.rotation_vector(q) == pytest.approx([0, 0, math.radians(-160)], abs=1e-12)


@pytest.mark.parametrize("gains", [att.TUNED, att.PAPER], ids=["tuned", "paper"])
def test_small_angle_form_is_42_with_the_slew_damping(gains: att.AttitudeGains) -> None:
    rng = np.random.default_rng(5)
    kd_s = slew.slew_damping(gains)
    g_s = att.AttitudeGains("s", gains.kp_Nm, tuple(float(k) for k in kd_s))  # type: ignore[arg-type]
    for _ in range(10):
        phi = rng.normal(size=3) * 1e-3
        q = _exp(phi)
        w_br = rng.normal(size=3) * 1e-4
        w_bn = w_br + np.array([0, -1.1e-3, 0])
        h = rng.normal(size=4) * 1e-3
        ref = att.attitude_torque(q, w_br, w_bn, h, g_s)
        got = slew.slew_torque(q, w_br, w_bn, h, gains)
        # equal to first order: the difference (the ½ q_vec × ω kinematics term, the
        # q0 factor) is below 0.1 % of the linear P and D terms
        lin = float(np.max(gains.kp_Nm) * np.linalg.norm(phi) + np.max(kd_s) * np.linalg.norm(w_br))
        assert np.max(np.abs(got - ref)) < 1e-3 * lin


def test_damping_floor() -> None:
    # tuned: already ζ = 0.7, unchanged; paper: raised to ζ = 0.7 with its k_p
    assert slew.slew_damping(att.TUNED) == pytest.approx(att.TUNED.kd_Nms, rel=1e-12)
    _, zeta = att.predicted_damping(att.AttitudeGains(
        "p", att.PAPER.kp_Nm, tuple(float(k) for k in slew.slew_damping(att.PAPER))))  # type: ignore[arg-type]
    assert zeta == pytest.approx([0.7, 0.7, 0.7], rel=1e-12)


def test_large_error_command_is_at_the_bound() -> None:
    q = quat.from_axis_angle(np.array([0.3, -0.9, 0.3]) / math.sqrt(0.99), math.radians(140))
    for g in (att.TUNED, att.PAPER):
        w = slew.slew_rate_command(q, g)
        assert slew.momentum_demand(w) == pytest.approx(0.6 * H_MAX, rel=1e-12)
        assert float(w @ slew.rotation_vector(q)) < 0  # towards the reference


def test_bad_input() -> None:
    q = np.array([1.0, 0, 0, 0])
    z = np.zeros(3)
    with pytest.raises(ValueError, match="unit quaternion"):
        slew.slew_torque(np.array([2.0, 0, 0, 0]), z, z, np.zeros(4), att.TUNED)
    with pytest.raises(ValueError, match="omega_BR"):
        slew.slew_torque(q, np.array([math.nan, 0, 0]), z, np.zeros(4), att.TUNED)
    with pytest.raises(ValueError, match="h_fraction"):
        slew.slew_torque(q, z, z, np.zeros(4), att.TUNED, h_fraction=1.5)
    with pytest.raises(ValueError, match="axis_B"):
        slew.slew_rate_bound(z)


def _exp(phi: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(phi))
    return quat.from_axis_angle(phi / n, n) if n > 0 else quat.IDENTITY.copy()


def _slew_run(law: str, gains: att.AttitudeGains, t_end: float = 900.0
              ) -> tuple[float, float, float]:
    """Rigid body with wheels, I ω̇ = −C ḣ − ω × (I ω + C h), from 140 deg off an
    inertially fixed reference, at rest, wheels at rest; control at 1 Hz (zero-order
    hold), allocation (44)-(46), RK4 at 0.1 s. Returns the largest |h_i| / h_max, the
    error at the end [deg] and the largest body rate [rad/s]."""
    axis = np.array([0.3, -0.9, 0.3]) / math.sqrt(0.99)
    q = quat.from_axis_angle(axis, math.radians(140))  # q_R2B, R inertial
    w = np.zeros(3)
    h = np.zeros(4)

    def deriv(q: np.ndarray, w: np.ndarray, h: np.ndarray, hdot: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        wd = (-att.C_RW @ hdot - np.cross(w, I_B * w + att.C_RW @ h)) / I_B
        return quat.kinematics(q, w), wd, hdot

    h_peak = w_peak = 0.0
    for _ in range(round(t_end)):
        if law == "slew":
            tau = slew.slew_torque(q, w, w, h, gains)
        else:
            tau = att.attitude_torque(q, w, w, h, gains)
        hdot = act.allocate_wheels(tau, h_RW_Nms=h).hdot_Nm
        for _ in range(10):
            dt = 0.1
            k1 = deriv(q, w, h, hdot)
            k2 = deriv(q + 0.5 * dt * k1[0], w + 0.5 * dt * k1[1], h + 0.5 * dt * k1[2], hdot)
            k3 = deriv(q + 0.5 * dt * k2[0], w + 0.5 * dt * k2[1], h + 0.5 * dt * k2[2], hdot)
            k4 = deriv(q + dt * k3[0], w + dt * k3[1], h + dt * k3[2], hdot)
            q = q + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            q = q / np.linalg.norm(q)
            w = w + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            h = np.clip(h + dt / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]), -H_MAX, H_MAX)
        h_peak = max(h_peak, float(np.max(np.abs(h))) / H_MAX)
        w_peak = max(w_peak, float(np.linalg.norm(w)))
    return h_peak, math.degrees(quat.angle_rad(q)), w_peak


def test_paper_gains_saturate_with_42_and_not_with_the_slew() -> None:
    peak_pd, _, _ = _slew_run("pd", att.PAPER)
    peak_slew, err_slew, _ = _slew_run("slew", att.PAPER)
    print(f"paper gains: (42) peak |h| {peak_pd:.3f} h_max; slew {peak_slew:.3f} h_max, "
          f"error after 900 s {err_slew:.3f} deg")
    assert peak_pd >= 0.99  # (42) with the paper gains: a wheel at its limit
    # the slew's body momentum is bounded at 0.6 h_max (+ the command lag's overshoot)
    assert peak_slew < 0.65
    assert err_slew < 0.1


def test_tuned_slew_peak_at_the_bound() -> None:
    peak_pd, _, _ = _slew_run("pd", att.TUNED, 400.0)
    peak_slew, err_slew, w_peak = _slew_run("slew", att.TUNED, 400.0)
    print(f"tuned gains: (42) peak |h| {peak_pd:.3f} h_max; slew {peak_slew:.3f} h_max, "
          f"peak rate {math.degrees(w_peak):.2f} deg/s, error after 400 s {err_slew:.4f} deg")
    # in this slew (42) stays at 0.57 h_max (in S1, from the rotating VNB, 0.75); the
    # slew law is bounded and no slower to converge
    assert peak_slew < min(0.65, peak_pd)
    assert err_slew < 0.1
