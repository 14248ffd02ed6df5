"""Attitude law (42): linearised damping of the presets, gyroscopic compensation and a
nonlinear closed-loop slew with an in-test rigid-body + wheel model (docs/model.md (44), (50))."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsw.control import actuators as act
from fsw.control import attitude as att
from vleo_hil.gnc import quat

I_B = np.array([0.466, 0.432, 0.139])

# documented in docs/fsw_algorithms.md section 4 (ω_n rad/s, ζ per axis x, y, z)
DOC = {
    "paper": ((0.0567, 0.0589, 0.1039), (0.0170, 0.0177, 0.0312)),
    "tuned": ((0.0567, 0.0589, 0.1039), (0.70, 0.70, 0.70)),
}


@pytest.mark.parametrize("name", ["paper", "tuned"])
def test_linearised_damping(name: str) -> None:
    gains = att.PRESETS[name]
    # linearise the law numerically about q = 1, ω = 0 (small angle θ: q ≈ [1, θ/2])
    eps = 1e-7
    K = np.zeros((3, 3))
    D = np.zeros((3, 3))
    for j in range(3):
        th = np.zeros(3)
        th[j] = eps
        q = quat.from_axis_angle(th / eps, eps)
        K[:, j] = -att.attitude_torque(q, np.zeros(3), np.zeros(3), np.zeros(4), gains) / eps
        D[:, j] = -att.attitude_torque(quat.IDENTITY, th, th, np.zeros(4), gains) / eps
    for j in range(3):
        # I θ̈ + D θ̇ + K θ = 0: eigenvalues of the companion matrix
        A = np.array([[0.0, 1.0], [-K[j, j] / I_B[j], -D[j, j] / I_B[j]]])
        lam = np.linalg.eigvals(A)[0]
        wn = abs(lam)
        zeta = -lam.real / wn
        assert wn == pytest.approx(DOC[name][0][j], abs=1e-4)
        assert zeta == pytest.approx(DOC[name][1][j], abs=1e-4)
    wn_p, z_p = att.predicted_damping(gains)
    np.testing.assert_allclose(z_p, DOC[name][1], atol=1e-4)
    np.testing.assert_allclose(wn_p, DOC[name][0], atol=1e-4)


def test_gyroscopic_term_cancels_with_actuator_model() -> None:
    # q on target, ω_BV = 0 but the body rotates inertially with wheel momentum stored:
    # the body torque of the actuator model (50) must be zero with the default sign
    rng = np.random.default_rng(3)
    w = rng.normal(size=3) * 1e-3
    h = rng.normal(size=4) * 5e-3
    for sign, expect_zero in (("cancel", True), ("paper", False)):
        tau = att.attitude_torque(quat.IDENTITY, np.zeros(3), w, h, att.TUNED, gyro_sign=sign)
        a = act.allocate_wheels(tau)
        tau_body = -att.C_RW @ a.hdot_Nm - np.cross(w, att.C_RW @ h)  # (50)
        if expect_zero:
            np.testing.assert_allclose(tau_body, 0.0, atol=1e-18)
        else:
            np.testing.assert_allclose(tau_body, -2 * np.cross(w, att.C_RW @ h), atol=1e-18)


def test_qvec_rate_matches_kinematics() -> None:
    q = quat.normalize(np.array([0.8, 0.3, -0.4, 0.2]))
    w = np.array([0.01, -0.02, 0.03])
    np.testing.assert_allclose(att.qvec_rate(q, w), quat.kinematics(q, w)[1:], atol=1e-16)


def _slew(gains: att.AttitudeGains, angle_deg: float, t_end: float,
          failed: tuple[bool, ...] = (False,) * 4) -> dict[str, np.ndarray]:
    """Inertial-target slew (target frame = ECI, so ω_BV = ω_BN), 1 Hz control, zero-order
    hold, RK4 rigid body with wheels: I ω̇ = −C ḣ − ω × (I ω + C h)."""
    q = quat.from_axis_angle(np.array([1.0, -2.0, 0.5]), math.radians(angle_deg))
    w = np.zeros(3)
    h = np.zeros(4)
    out: dict[str, list[float]] = {"err": [], "hmax": [], "taumax": [], "H": []}

    def deriv(q: np.ndarray, w: np.ndarray, h: np.ndarray,
              hdot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        wd = (-att.C_RW @ hdot - np.cross(w, I_B * w + att.C_RW @ h)) / I_B
        return quat.kinematics(q, w), wd, hdot

    n_sub = 5
    dt = 1.0 / n_sub
    for _ in range(int(t_end)):
        tau = att.attitude_torque(q, w, w, h, gains)
        a = act.allocate_wheels(tau, failed=failed, h_RW_Nms=h)
        for _ in range(n_sub):
            k1 = deriv(q, w, h, a.hdot_Nm)
            k2 = deriv(q + dt / 2 * k1[0], w + dt / 2 * k1[1], h + dt / 2 * k1[2], a.hdot_Nm)
            k3 = deriv(q + dt / 2 * k2[0], w + dt / 2 * k2[1], h + dt / 2 * k2[2], a.hdot_Nm)
            k4 = deriv(q + dt * k3[0], w + dt * k3[1], h + dt * k3[2], a.hdot_Nm)
            q = q + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            w = w + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            h = h + dt / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
            q = q / np.linalg.norm(q)
        out["err"].append(math.degrees(quat.angle_rad(q)))
        out["hmax"].append(float(np.abs(h).max()))
        out["taumax"].append(float(np.abs(a.hdot_Nm).max()))
        # total angular momentum in inertial axes (no external torque: conserved)
        out["H"].append(float(np.linalg.norm(quat.to_dcm(q).T @ (I_B * w + att.C_RW @ h))))
    return {k: np.array(v) for k, v in out.items()}


def test_nonlinear_slew_tuned_vs_paper() -> None:
    tuned = _slew(att.TUNED, 90.0, 900)
    paper = _slew(att.PAPER, 90.0, 900)
    for r in (tuned, paper):
        assert r["taumax"].max() <= act.TAU_MAX_WHEEL_Nm * (1 + 1e-12)
        assert r["H"].max() < 1e-12  # internal torques only: momentum stays zero
    # tuned stays below half the wheel momentum; the lightly damped paper preset swings
    # into the 6000 rpm limit (the allocation then drops the wheel, overshoot < 1 step)
    assert tuned["hmax"].max() < 0.5 * act.H_MAX_WHEEL_Nms
    assert act.H_MAX_WHEEL_Nms < paper["hmax"].max() < 1.05 * act.H_MAX_WHEEL_Nms
    # settling (error < 0.1 deg for good): tuned within 300 s; the paper preset still
    # oscillates by more than a degree after 15 min
    settled = np.nonzero(tuned["err"] > 0.1)[0][-1] + 1
    print(f"tuned 90 deg slew: settling to 0.1 deg in {settled} s, peak wheel momentum "
          f"{tuned['hmax'].max():.4f} N m s; paper after 900 s: "
          f"{paper['err'][-300:].max():.2f} deg")
    assert settled < 300
    assert paper["err"][-300:].max() > 1.0
    # tuned overshoot ~ exp(-ζπ/√(1-ζ²)) ≈ 4.6 % of the initial error at most
    first_cross = np.nonzero(tuned["err"] < 1.0)[0][0]
    assert tuned["err"][first_cross:].max() < 0.1 * 90


def test_three_wheel_slew_holds() -> None:
    r = _slew(att.TUNED, 30.0, 400, failed=(False, False, True, False))
    assert r["err"][-60:].max() < 0.1


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="unit quaternion"):
        att.attitude_torque(np.array([2.0, 0, 0, 0]), np.zeros(3), np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="h_RW_Nms"):
        att.attitude_torque(quat.IDENTITY, np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="gyro_sign"):
        att.attitude_torque(quat.IDENTITY, np.zeros(3), np.zeros(3), np.zeros(4),
                            gyro_sign="x")
    with pytest.raises(ValueError, match="positive"):
        att.AttitudeGains("bad", (1.0, 0.0, 1.0), (1.0, 1.0, 1.0))


@pytest.mark.parametrize("gains", [att.TUNED, att.PAPER], ids=["tuned", "paper"])
def test_integral_gain_limit_is_where_the_pid_loses_stability(
        gains: att.AttitudeGains) -> None:
    # independent reference: the roots of I s³ + (k_d/2) s² + (k_p/2) s + k_i/2 (the
    # linearised PID, θ ≈ 2 q_vec) cross into the right half plane at the limit
    lim = att.integral_gain_limit(gains)
    for i, inertia in enumerate(att.INERTIA_kgm2):
        kp, kd = gains.kp_Nm[i], gains.kd_Nms[i]
        for f, stable in ((0.99, True), (1.01, False)):
            roots = np.roots([inertia, kd / 2, kp / 2, f * lim[i] / 2])
            assert (np.max(roots.real) < 0) == stable
    if gains is att.PAPER:
        assert lim[0] == pytest.approx(5.79e-6, rel=1e-3)


def test_fsw_integral_gain_is_capped_for_the_paper_preset() -> None:
    from fsw.gnc.config import integral_gain_axes as _ki_axes

    assert list(_ki_axes(3e-5, att.TUNED, 0.2)) == [3e-5, 3e-5, 3e-5]  # unchanged
    assert _ki_axes(3e-5, att.PAPER, 0.2) == pytest.approx(
        0.2 * att.integral_gain_limit(att.PAPER), rel=1e-12)
