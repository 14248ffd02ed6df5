"""Analytic Jacobians of fsw.nav.models against central finite differences, and the
update equations against filterpy's ExtendedKalmanFilter."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from fsw.nav import ekf, mekf
from fsw.nav import models as m
from fsw.nav.filter import NavInputs, derived_outputs, init_state, nav_step
from fsw.nav.params import NavParams
from vleo_hil.gnc import orbit, quat

P0 = NavParams()


def _state(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    el = orbit.OrbitalElements(6621e3, 0.001, math.radians(96.5), 5.2, 0.3, 1.1, 1.4)
    r, v = orbit.state_from_elements(el)
    q = quat.normalize(rng.normal(size=4))
    w = rng.normal(size=3) * 0.02
    b = rng.normal(size=3) * 1e-3
    return np.concatenate((r, v, q, w, b))


def _num_jac(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, steps: np.ndarray) -> np.ndarray:
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = steps[j]
        cols.append((f(x + e) - f(x - e)) / (2 * steps[j]))
    return np.array(cols).T


STEPS16 = np.array([100.0] * 3 + [1.0] * 3 + [1e-6] * 4 + [1e-6] * 3 + [1e-6] * 3)


P_NOJ2 = dataclasses.replace(P0, J2=0.0)


def test_gravity_gradient() -> None:
    for seed in range(3):
        r = _state(seed)[0:3] * (1 + 0.1 * seed)
        r[2] += 1e6 * seed
        G = m.gravity_gradient(r, P0)
        Gn = _num_jac(lambda rr: m.accel_gravity(rr, P0), r, np.full(3, 1.0))
        np.testing.assert_allclose(G, Gn, rtol=0, atol=1e-12 * np.abs(G).max() * 1e3)
        # J2 part is ~1e-3 of the two-body part: check it separately against J2 = 0
        Gj = G - m.gravity_gradient(r, P_NOJ2)
        Gjn = Gn - _num_jac(lambda rr: m.accel_gravity(rr, P_NOJ2), r, np.full(3, 1.0))
        np.testing.assert_allclose(Gj, Gjn, rtol=1e-5, atol=1e-14)
        assert np.abs(Gj).max() > 1e-10


@pytest.mark.parametrize(("trans", "att"), [("rk4", "exp"), ("euler", "euler"),
                                            ("rk4", "euler"), ("euler", "exp")])
@pytest.mark.parametrize("torque", [None, np.array([1e-3, -2e-3, 5e-4])])
@pytest.mark.parametrize("rigid", [True, False])
def test_propagation_jacobian(trans: str, att: str, torque: np.ndarray | None,
                              rigid: bool) -> None:
    p = dataclasses.replace(P0, translational=trans, attitude=att, rigid_body=rigid)
    x = _state(1)
    _, F = m.propagate(x, 1.0, p, torque)
    Fn = _num_jac(lambda xx: m.propagate(xx, 1.0, p, torque)[0], x, STEPS16)
    np.testing.assert_allclose(F[0:6, 0:6], Fn[0:6, 0:6], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(F[6:, 6:], Fn[6:, 6:], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(F, Fn, rtol=1e-5, atol=1e-8)


def test_exp_jacobian_small_rate_branch() -> None:
    x = _state(2)
    x[10:13] = [1e-7, -2e-7, 3e-8]  # below the series threshold
    _, F = m.propagate(x, 1.0, P0)
    Fn = _num_jac(lambda xx: m.propagate(xx, 1.0, P0)[0], x, STEPS16 * 1e-2)
    np.testing.assert_allclose(F[6:10, 10:13], Fn[6:10, 10:13], rtol=0, atol=5e-8)
    # the series branch joins the closed form continuously at the threshold
    w = np.array([0.6, -0.8, 0.0])
    dq_a, D_a = m._exp_quat_and_jacobian(w * (1e-4 * (1 - 1e-9)), 1.0)
    dq_b, D_b = m._exp_quat_and_jacobian(w * (1e-4 * (1 + 1e-9)), 1.0)
    np.testing.assert_allclose(dq_a, dq_b, atol=1e-12)
    np.testing.assert_allclose(D_a, D_b, atol=1e-12)


def _boxplus(x: np.ndarray, d: np.ndarray) -> np.ndarray:
    y = x.copy()
    y[0:6] += d[0:6]
    y[6:10] = quat.multiply(x[6:10], quat.propagate(quat.IDENTITY, d[6:9], 1.0))
    y[10:16] += d[9:15]
    return y


def _boxminus(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    dq = quat.multiply(quat.conjugate(x[6:10]), y[6:10])
    dq = dq if dq[0] >= 0 else -dq
    ang = 2 * math.atan2(np.linalg.norm(dq[1:]), dq[0])
    n = np.linalg.norm(dq[1:])
    dth = dq[1:] * (ang / n) if n > 0 else np.zeros(3)
    return np.concatenate((y[0:6] - x[0:6], dth, y[10:16] - x[10:16]))


@pytest.mark.parametrize("torque", [None, np.array([1e-3, -2e-3, 5e-4])])
def test_error_state_transition(torque: np.ndarray | None) -> None:
    x = _state(3)
    x[10:13] = [0.05, -0.03, 0.08]  # large rate so the J_r term matters
    xn, F = m.propagate(x, 1.0, P0, torque)
    w_step = x[10:13] + 0.5 * m.angular_accel(x[10:13], torque, P0)[0]
    Phi = m.error_transition(w_step, F, 1.0)
    steps = np.array([100.0] * 3 + [1.0] * 3 + [1e-6] * 9)
    cols = []
    for j in range(15):
        e = np.zeros(15)
        e[j] = steps[j]
        yp = m.propagate(_boxplus(x, e), 1.0, P0, torque)[0]
        ym = m.propagate(_boxplus(x, -e), 1.0, P0, torque)[0]
        cols.append((_boxminus(yp, xn) - _boxminus(ym, xn)) / (2 * steps[j]))
    Phin = np.array(cols).T
    np.testing.assert_allclose(Phi, Phin, rtol=1e-5, atol=1e-8)


def test_measurement_jacobians_additive() -> None:
    x = _state(4)
    s = np.array([0.3, -0.5, 0.8])
    s /= np.linalg.norm(s)
    Hn = _num_jac(lambda xx: m.h_sun_vector(xx, s), x, STEPS16)
    np.testing.assert_allclose(m.H_sun_vector(x, s), Hn, rtol=0, atol=1e-9)
    mount = np.array(P0.q_B2S_st[0])
    Hn = _num_jac(lambda xx: m.h_star_tracker(xx, mount), x, STEPS16)
    np.testing.assert_allclose(m.H_star_tracker(x, mount), Hn, rtol=0, atol=1e-9)
    C = quat.to_dcm(quat.from_axis_angle(np.array([0, 0, 1.0]), 0.7))
    Hn = _num_jac(lambda xx: C @ xx[0:3], x, STEPS16)
    np.testing.assert_allclose(m.H_gps(C), Hn, atol=1e-9)
    Hn = _num_jac(lambda xx: xx[10:13] + xx[13:16], x, STEPS16)
    np.testing.assert_allclose(m.H_gyro(), Hn, atol=1e-9)


def test_measurement_jacobians_multiplicative() -> None:
    # the MEKF's H is what the update uses internally: check it via the update's own
    # innovation, which is linear in the true error to first order
    x = _state(5)
    s = np.array([0.3, -0.5, 0.8])
    s /= np.linalg.norm(s)
    mount = np.array(P0.q_B2S_st[1])
    zh = m.h_star_tracker(x, mount)
    eps = 1e-6
    Hq, Hs = np.zeros((3, 3)), np.zeros((3, 3))
    for j in range(3):
        d = np.zeros(15)
        d[6 + j] = eps
        xp, xm = _boxplus(x, d), _boxplus(x, -d)
        dqp = quat.multiply(quat.conjugate(zh), m.h_star_tracker(xp, mount))
        dqm = quat.multiply(quat.conjugate(zh), m.h_star_tracker(xm, mount))
        Hq[:, j] = (2 * dqp[1:] - 2 * dqm[1:]) / (2 * eps)
        Hs[:, j] = (m.h_sun_vector(xp, s) - m.h_sun_vector(xm, s)) / (2 * eps)
    np.testing.assert_allclose(Hq, quat.to_dcm(mount), atol=1e-8)
    np.testing.assert_allclose(Hs, m.skew(m.h_sun_vector(x, s)), atol=1e-8)


def test_update_matches_filterpy() -> None:
    # GPS update of the additive EKF vs filterpy's ExtendedKalmanFilter (Joseph form)
    rng = np.random.default_rng(7)
    x = _state(6)
    sig = np.array([30.0] * 3 + [0.3] * 3 + [1e-2] * 3 + [1e-3] * 3 + [1e-3] * 3)
    st = init_state("ekf", x, sig)
    C = quat.to_dcm(quat.from_axis_angle(np.array([0, 0, 1.0]), 1.3))
    z = C @ x[0:3] + rng.normal(size=3) * 10
    R = np.diag([4.0, 9.0, 1.0])
    p = dataclasses.replace(P0, joseph=True, gate_probability=None)
    u = ekf.ekf_update_gps(st.x, st.P, z, C, p, R=R)
    f = ExtendedKalmanFilter(dim_x=16, dim_z=3)
    f.x = st.x.copy()
    f.P = st.P.copy()
    f.R = R
    f.update(z, HJacobian=lambda xx: m.H_gps(C), Hx=lambda xx: C @ xx[0:3])
    np.testing.assert_allclose(u.x, f.x, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(u.P, f.P, rtol=1e-9, atol=1e-15)
    # the simple [fix] form agrees with Joseph for the optimal gain
    u2 = ekf.ekf_update_gps(st.x, st.P, z, C, dataclasses.replace(p, joseph=False), R=R)
    np.testing.assert_allclose(u2.P, u.P, rtol=1e-6, atol=1e-12)
    assert u.nis == pytest.approx(float(u.innovation @ np.linalg.solve(u.S, u.innovation)))


def test_quaternion_normalised_and_mekf_unit() -> None:
    x = _state(8)
    sig = np.array([10.0] * 3 + [0.1] * 3 + [0.1] * 3 + [1e-3] * 3 + [1e-3] * 3)
    z = quat.multiply(x[6:10], quat.from_axis_angle(np.array([1.0, 1, 0]), 0.2))
    mount = np.array([1.0, 0, 0, 0])
    p = dataclasses.replace(P0, gate_probability=None)
    se = init_state("ekf", x, sig)
    u = ekf.ekf_update_star_tracker(se.x, se.P, z, mount, p)
    assert abs(u.q_norm_before - 1) > 1e-4  # the additive correction leaves the unit sphere
    assert np.linalg.norm(u.x[6:10]) == pytest.approx(1.0, abs=1e-15)
    # P stays singular along q after the normalisation projection
    assert abs(u.x[6:10] @ u.P[6:10, 6:10] @ u.x[6:10]) < 1e-18
    sm = init_state("mekf", x, sig)
    um = mekf.mekf_update_star_tracker(sm.x, sm.P, z, mount, p)
    assert um.q_norm_before == pytest.approx(1.0, abs=1e-15)
    # both corrections rotate toward the measurement by about the same angle
    ang_e = quat.angle_rad(quat.multiply(quat.conjugate(u.x[6:10]), z))
    ang_m = quat.angle_rad(quat.multiply(quat.conjugate(um.x[6:10]), z))
    assert ang_e < 0.01 and ang_m < 0.01


def test_gating_rejects_outlier_and_counts() -> None:
    x = _state(9)
    sig = np.array([2.0] * 3 + [0.01] * 3 + [1e-3] * 3 + [1e-4] * 3 + [1e-4] * 3)
    C = np.eye(3)
    for kind in ("ekf", "mekf"):
        st = init_state(kind, x, sig)
        good = NavInputs(r_ECEF_gps_m=m.propagate(x, 1.0, P0)[0][0:3], C_ECI2ECEF=C)
        st1, out1 = nav_step(st, good, P0)
        assert out1.used[3] and st1.accepted[3] == 1 and st1.rejected[3] == 0
        bad = NavInputs(r_ECEF_gps_m=good.r_ECEF_gps_m + np.array([1000.0, 0, 0]),
                        C_ECI2ECEF=C)
        st2, out2 = nav_step(st1, bad, P0)
        assert not out2.used[3] and st2.rejected[3] == 1
        assert out2.nis[3] > 1e4
        # the rejected fix did not move the estimate: equal to a predict-only step
        st3, _ = nav_step(st1, NavInputs(), P0)
        np.testing.assert_allclose(st2.x, st3.x, atol=1e-9)


def test_bad_inputs_raise() -> None:
    x = _state(10)
    st = init_state("ekf", x, np.ones(15))
    with pytest.raises(ValueError, match="unit quaternion"):
        ekf.ekf_update_star_tracker(st.x, st.P, np.array([2.0, 0, 0, 0]),
                                    np.array([1.0, 0, 0, 0]), P0)
    with pytest.raises(ValueError, match="P: expected shape"):
        mekf.mekf_predict(st.x, st.P, 1.0, P0)
    with pytest.raises(ValueError, match="3 elements"):
        ekf.ekf_update_gyro(st.x, st.P, np.zeros(2), P0)
    with pytest.raises(ValueError, match="rotation"):
        ekf.ekf_update_gps(st.x, st.P, np.zeros(3), 2 * np.eye(3), P0)
    with pytest.raises(ValueError, match="kind"):
        init_state("ukf", x, np.ones(15))
    with pytest.raises(ValueError, match="translational"):
        NavParams(translational="rk45")
    with pytest.raises(ValueError, match="C_ECI2ECEF"):
        nav_step(st, NavInputs(r_ECEF_gps_m=np.zeros(3)), P0)


def test_sun_vector_observes_two_axes_only() -> None:
    # a unit-vector measurement carries no information about a rotation about itself
    x = _state(11)
    s_N = np.array([0.0, -1.0, 0.2])
    s_N /= np.linalg.norm(s_N)
    sig = np.array([2.0] * 3 + [0.01] * 3 + [0.05] * 3 + [1e-4] * 3 + [1e-4] * 3)
    s_B = m.h_sun_vector(x, s_N)
    for kind, upd, cov in (("ekf", ekf.ekf_update_sun_vector, None),
                           ("mekf", mekf.mekf_update_sun_vector, None)):
        st = init_state(kind, x, sig)
        u = upd(st.x, st.P, s_B, s_N, P0, cov)
        Pt = (u.P if kind == "mekf" else m.full_to_error(u.x[6:10]) @ u.P
              @ m.full_to_error(u.x[6:10]).T)[6:9, 6:9]
        var_along = s_B @ Pt @ s_B
        assert var_along == pytest.approx(0.05**2, rel=1e-6)
        perp = np.cross(s_B, [1.0, 0, 0])
        perp /= np.linalg.norm(perp)
        assert perp @ Pt @ perp < 0.2 * 0.05**2


def test_derived_outputs_wind_angles_and_vnb() -> None:
    x = _state(12)
    r, v = x[0:3], x[3:6]
    w_e = np.array([0.0, 0.0, P0.omega_earth_radps])
    u_N = v - np.cross(w_e, r)
    # body x along the relative velocity, then a pitch θ about y_B and a yaw ψ about z_B
    C = orbit.C_ECI2VNB(r, u_N)  # rows: û, orbit-normal-like, completing axis
    q0 = quat.from_dcm(C)
    for th, psi in ((0.0, 0.0), (0.2, 0.0), (0.0, 0.1), (-0.3, 0.0)):
        q = quat.multiply(quat.multiply(q0, quat.from_axis_angle(np.array([0, 1.0, 0]), th)),
                          quat.from_axis_angle(np.array([0, 0, 1.0]), psi))
        xx = x.copy()
        xx[6:10] = q
        d = derived_outputs(xx, P0)
        assert d.alpha_rad == pytest.approx(th, abs=1e-12)
        assert d.beta_rad == pytest.approx(-psi, abs=1e-12)
        assert np.linalg.norm(d.v_rel_B_mps) == pytest.approx(np.linalg.norm(u_N), rel=1e-12)
    el = orbit.elements_from_state(r, v)
    assert d.elements.a_m == pytest.approx(el.a_m)
    assert abs(d.a_mean_m - el.a_m) < 20e3


def test_derived_mean_elements_near_circular() -> None:
    # an osculating-circular state has a mean eccentricity of order (3/2) J2 (R/a)² ≈ 1.5e-3
    el = orbit.OrbitalElements(6621e3, 0.0, math.radians(96.5), 5.2, 0.0, 0.4, 0.4)
    r, v = orbit.state_from_elements(el)
    x = np.concatenate((r, v, quat.IDENTITY, np.zeros(6)))
    d = derived_outputs(x, P0)
    ex, ey = orbit.mean_eccentricity_vector(r, v)
    assert d.e_mean == pytest.approx(math.hypot(ex, ey))
    assert 1e-4 < d.e_mean < 3e-3
    assert (d.argp_mean_rad + d.nu_mean_rad) % (2 * math.pi) == pytest.approx(0.4, abs=1e-9)


# ------------------------------------------- wheel momentum and disturbance-torque state

P_DIST = dataclasses.replace(P0, disturbance_tau_s=500.0, sigma_disturbance_Nm=(1e-6, 3e-5, 1e-8))
H_WHEELS = np.array([4e-3, -7e-3, 1.1e-2])  # N m s, body axes
STEPS19 = np.concatenate((STEPS16, [1e-7] * 3))


def _state19(seed: int) -> np.ndarray:
    return np.concatenate((_state(seed), [2e-6, -2.5e-5, 4e-7]))


def test_angular_accel_with_wheel_momentum() -> None:
    # Euler's equation with internal momentum, written out: I ω̇ = τ − ω × (Iω + h)
    w = np.array([0.01, -0.02, 0.005])
    tau = np.array([1e-5, 2e-5, -3e-5])
    inertia = np.asarray(P0.inertia_kgm2)
    alpha, J = m.angular_accel(w, tau, P0, H_WHEELS)
    np.testing.assert_allclose(alpha, (tau - np.cross(w, inertia * w + H_WHEELS)) / inertia,
                               rtol=1e-12)
    Jn = _num_jac(lambda ww: m.angular_accel(ww, tau, P0, H_WHEELS)[0], w, np.full(3, 1e-6))
    np.testing.assert_allclose(J, Jn, rtol=1e-7, atol=1e-12)
    # the [h×] part of the Jacobian is the one a torque input evaluated at ω̂ would miss
    J0 = m.angular_accel(w, tau, P0)[1]
    np.testing.assert_allclose((J - J0) * inertia[:, None], m.skew(H_WHEELS), atol=1e-15)


@pytest.mark.parametrize(("trans", "att"), [("rk4", "exp"), ("euler", "euler")])
def test_propagation_jacobian_with_disturbance_and_wheels(trans: str, att: str) -> None:
    p = dataclasses.replace(P_DIST, translational=trans, attitude=att)
    x = _state19(6)
    tau = np.array([1e-4, -2e-4, 5e-5])
    xn, F = m.propagate(x, 1.0, p, tau, H_WHEELS)
    assert xn.shape == (19,) and F.shape == (19, 19)
    Fn = _num_jac(lambda xx: m.propagate(xx, 1.0, p, tau, H_WHEELS)[0], x, STEPS19)
    np.testing.assert_allclose(F, Fn, rtol=1e-5, atol=1e-8)
    # the disturbance acts as a torque: same ω⁺ as with d added to the input
    x16 = x[:16]
    xn16, _ = m.propagate(x16, 1.0, dataclasses.replace(p, disturbance_tau_s=None),
                          tau + x[16:19], H_WHEELS)
    np.testing.assert_allclose(xn[:16], xn16, rtol=0, atol=1e-15)
    np.testing.assert_allclose(xn[16:19], math.exp(-1.0 / 500.0) * x[16:19], rtol=1e-15)


def test_error_state_transition_with_disturbance() -> None:
    x = _state19(7)
    x[10:13] = [0.05, -0.03, 0.08]
    tau = np.array([1e-3, -2e-3, 5e-4])
    xn, F = m.propagate(x, 1.0, P_DIST, tau, H_WHEELS)
    w_step = x[10:13] + 0.5 * m.angular_accel(x[10:13], tau + x[16:19], P_DIST, H_WHEELS)[0]
    Phi = m.error_transition(w_step, F, 1.0)
    assert Phi.shape == (18, 18)
    steps = np.array([100.0] * 3 + [1.0] * 3 + [1e-6] * 9 + [1e-6] * 3)

    def plus(xx: np.ndarray, d: np.ndarray) -> np.ndarray:
        y = _boxplus(xx[:16], d[:15])
        return np.concatenate((y, xx[16:19] + d[15:18]))

    def minus(y: np.ndarray, xx: np.ndarray) -> np.ndarray:
        return np.concatenate((_boxminus(y[:16], xx[:16]), y[16:19] - xx[16:19]))

    cols = []
    for j in range(18):
        e = np.zeros(18)
        e[j] = steps[j]
        yp = m.propagate(plus(x, e), 1.0, P_DIST, tau, H_WHEELS)[0]
        ym = m.propagate(plus(x, -e), 1.0, P_DIST, tau, H_WHEELS)[0]
        cols.append((minus(yp, xn) - minus(ym, xn)) / (2 * steps[j]))
    np.testing.assert_allclose(Phi, np.array(cols).T, rtol=1e-5, atol=1e-8)


def test_disturbance_process_noise_keeps_its_stationary_sigma() -> None:
    # discrete first-order Gauss-Markov: f² σ² + Q = σ² for every step length
    for dt in (0.1, 1.0, 7.0):
        Q = m.process_noise_error(dt, P_DIST)
        assert Q.shape == (18, 18)
        f = math.exp(-dt / P_DIST.disturbance_tau_s)
        s2 = np.square(P_DIST.sigma_disturbance_Nm)
        np.testing.assert_allclose(f**2 * s2 + np.diag(Q)[15:18], s2, rtol=1e-12)
        np.testing.assert_array_equal(Q[:15, :15], m.process_noise_error(dt, P0))
        assert not Q[:15, 15:].any()


def test_disturbance_option_sizes_and_errors() -> None:
    x = _state19(8)
    sig = np.concatenate((np.ones(15), [1e-5] * 3))
    st = init_state("mekf", x, sig)
    assert st.x.shape == (19,) and st.P.shape == (18, 18)
    st2, out = nav_step(st, NavInputs(omega_B_radps=x[10:13] + x[13:16], tau_B_Nm=np.zeros(3),
                                      h_B_Nms=H_WHEELS), P_DIST)
    assert st2.P.shape == (18, 18) and out.sigma_err.shape == (18,)
    assert P_DIST.n_state == 19 and P0.n_state == 16
    with pytest.raises(ValueError, match="MEKF only"):
        ekf.ekf_predict(_state(8), np.eye(16), 1.0, P_DIST)
    with pytest.raises(ValueError, match="x: expected 19 elements"):
        mekf.mekf_predict(_state(8), np.eye(18), 1.0, P_DIST)  # 16-state with the option
    with pytest.raises(ValueError, match="disturbance_tau_s"):
        NavParams(disturbance_tau_s=0.0)
    with pytest.raises(ValueError, match="sigma_disturbance_Nm"):
        NavParams(sigma_disturbance_Nm=(1e-6, math.nan, 1e-6))
