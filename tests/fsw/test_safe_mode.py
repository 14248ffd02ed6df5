"""fsw.safe_mode and the survival rules of fsw.modes, against analytic references:
B-dot damping rate in a known field, sun pointing against the linear second-order
response, the back-off schedule, the wheel spin-down."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fsw.control.actuators import bdot_dipole
from fsw.modes import ModeInputs, ModeLimits, ModeState, ground_mode, next_mode
from fsw.safe_mode import SafeParams, backoff_s, safe_control, spin_down, sun_pointing_dipole
from vleo_hil.gnc import quat
from vleo_hil.messages import Mode

INERTIA = np.array([0.466, 0.432, 0.139])
P = SafeParams()


def _propagate(q: np.ndarray, w: np.ndarray, tau: np.ndarray, dt: float, n: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """Euler's equations (diagonal inertia) and q_ECI2B kinematics, n RK-free substeps."""
    h = dt / n
    for _ in range(n):
        w = w + h * (tau - np.cross(w, INERTIA * w)) / INERTIA
        ang = float(np.linalg.norm(w)) * h
        dq = quat.from_axis_angle(w, ang) if ang > 0 else quat.IDENTITY.copy()
        q = quat.normalize(quat.multiply(q, dq))
    return q, w


def test_bdot_damps_at_the_analytic_rate() -> None:
    """Spin ω about y_B, inertial field B ⊥ y: m = −k Ḃ_B = k ω × B, τ = −k|B|² ω, so
    ω(t) = ω0 exp(−k|B|² t / I_yy) (time constant 1100 s here)."""
    B_N = np.array([3e-5, 0.0, 0.0])
    q = quat.IDENTITY.copy()
    w = np.array([0.0, 0.01, 0.0])
    k = 2e5
    B_prev = quat.rotate(q, B_N)
    for _ in range(2000):
        B_B = quat.rotate(q, B_N)
        m = bdot_dipole(B_B, B_prev, 1.0, k)
        B_prev = B_B
        q, w = _propagate(q, w, np.cross(m, B_B), 1.0, 4)
    expected = 0.01 * math.exp(-k * 9e-10 * 2000 / INERTIA[1])
    print(f"B-dot: omega_y {w[1]:.5f} rad/s, analytic {expected:.5f}")
    # the finite difference over 1 s lags the field by half a step (0.005 rad): 1 %
    assert w[1] == pytest.approx(expected, rel=0.01)
    assert abs(w[0]) < 1e-6 and abs(w[2]) < 1e-6


def test_sun_pointing_follows_the_linear_second_order_response() -> None:
    """Planar case: rotation about z_B, Sun and field in the x_B-y_B plane, so the
    wanted torque (along z) is normal to B and fully available: I θ'' = −k_p sin θ − k_d θ'.
    For θ0 = 3° the linear solution (overdamped here: ζ = k_d / 2√(k_p I) = 1.3) is the
    reference."""
    s_N = np.array([0.0, -1.0, 0.0])
    th0 = math.radians(3.0)
    q = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), th0)  # body turned by +θ0 about z
    w = np.zeros(3)
    I_z = INERTIA[2]
    wn = math.sqrt(P.k_p_Nm / I_z)
    zeta = P.k_d_Nms / (2 * math.sqrt(P.k_p_Nm * I_z))
    r1 = -wn * (zeta - math.sqrt(zeta**2 - 1))
    r2 = -wn * (zeta + math.sqrt(zeta**2 - 1))
    # initial conditions: θ = θ0 and θ' = 0 at t = 0
    c1, c2 = th0 * r2 / (r2 - r1), -th0 * r1 / (r2 - r1)
    B_N = np.array([2e-5, 2e-5, 0.0])
    errs = []
    for k in range(1, 1801):
        s_B = quat.rotate(q, s_N)
        m = sun_pointing_dipole(s_B, w, quat.rotate(q, B_N), P)
        q, w = _propagate(q, w, np.cross(m, quat.rotate(q, B_N)), 1.0, 2)
        n_B = np.array([0.0, -1.0, 0.0])
        ang = math.acos(float(np.clip(n_B @ quat.rotate(q, s_N), -1, 1)))
        ref = c1 * math.exp(r1 * k) + c2 * math.exp(r2 * k)
        errs.append((ang, ref))
    for ang, ref in errs[299::300]:
        print(f"theta {math.degrees(ang):.4f} deg, linear {math.degrees(ref):.4f} deg")
        assert ang == pytest.approx(abs(ref), rel=0.03, abs=math.radians(0.002))


def test_sun_pointing_converges_in_a_sweeping_field() -> None:
    """3-D: the field turns about an inertial axis at twice the orbit rate (the dipole
    field seen along a polar orbit), the Sun fixed; from 60° off with 0.1°/s the wings'
    normal stays within 1° of the Sun over the third hour, and the rate is damped (the
    projection on B⊥ averages 2/3 of the torque: ω_n 1.2e-3 rad/s, ζ 0.6 about x)."""
    s_N = np.array([0.0, -1.0, 0.0])
    q = quat.from_axis_angle(np.array([1.0, 0.0, 1.0]) / math.sqrt(2), math.radians(60.0))
    w = np.radians([0.1, -0.05, 0.05])
    rate = 2 * 2 * math.pi / 5400.0
    ang = math.pi
    worst = 0.0
    for k in range(3 * 3600):
        ph = rate * k
        B_N = 3e-5 * np.array([math.cos(ph), 0.3, math.sin(ph)])
        B_B = quat.rotate(q, B_N)
        m = sun_pointing_dipole(quat.rotate(q, s_N), w, B_B, P)
        q, w = _propagate(q, w, np.cross(m, B_B), 1.0, 1)
        ang = math.acos(float(np.clip(np.array([0, -1.0, 0]) @ quat.rotate(q, s_N), -1, 1)))
        if k >= 2 * 3600:
            worst = max(worst, math.degrees(ang))
    print(f"after 3 h: {math.degrees(ang):.3f} deg (third hour max {worst:.3f}), "
          f"|w| {math.degrees(np.linalg.norm(w)):.5f} dps")
    assert worst < 1.0
    assert math.degrees(np.linalg.norm(w)) < 0.01
    assert np.all(np.abs(sun_pointing_dipole(np.array([1.0, 0, 0]), np.zeros(3),
                                             np.array([0, 0, 1e-5]), P)) <= P.m_max_Am2)


def test_safe_control_phases_and_spin_down() -> None:
    h = np.array([0.018, -3e-4, 0.0, 1e-4])
    hd = spin_down(h, (False, False, False, True), P)
    # ceiling on the loaded wheel, time constant on the small one, failed wheel untouched
    assert hd[0] == pytest.approx(-P.spin_down_max_Nm)
    assert hd[1] == pytest.approx(3e-4 / P.spin_down_tau_s)
    assert hd[2] == 0.0 and hd[3] == 0.0
    B = np.array([2e-5, 0.0, 1e-5])
    ph, m, _ = safe_control("damping", np.radians([2.0, 0, 0]), B, B * 0.99, 1.0,
                            np.array([0, -1.0, 0]), h, (False,) * 4, P)
    assert ph == "damping" and np.allclose(m, bdot_dipole(B, B * 0.99, 1.0, P.bdot_gain_Am2sT))
    ph, _, _ = safe_control("damping", np.radians([0.3, 0, 0]), B, B, 1.0,
                            np.array([0, -1.0, 0]), h, (False,) * 4, P)
    assert ph == "sun"
    ph, _, _ = safe_control("sun", np.radians([0.8, 0, 0]), B, B, 1.0,  # hysteresis
                            np.array([0, -1.0, 0]), h, (False,) * 4, P)
    assert ph == "sun"
    ph, _, _ = safe_control("sun", np.radians([0.3, 0, 0]), B, B, 1.0, None, h,
                            (False,) * 4, P)
    assert ph == "damping"  # no Sun (eclipse): damping only


OK = ModeInputs(nav_healthy=True, ever_navigated=True, gyro_ok=True, wheels_ok=4,
                rate_dps=0.1, pointing_err_deg=0.2, rate_err_dps=0.01)
LIM = ModeLimits()
NS = 1_000_000_000


def test_backoff_schedule() -> None:
    assert [backoff_s(k, LIM.reacquire_backoff_s) for k in range(6)] == [
        0.0, 120.0, 240.0, 480.0, 960.0, None]
    with pytest.raises(ValueError):
        backoff_s(-1, LIM.reacquire_backoff_s)


def test_recurring_fault_backs_off_then_stays_safe() -> None:
    """Navigation lost again and again right after each re-acquisition: the attempts wait
    0, 2, 4, 8, 16 min after the SAFE entries, then the FSW stays SAFE and says so (never
    a tight loop). A hold of one orbit clears the count."""
    s = ModeState(Mode.NOMINAL, hold_since_ns=0)
    t = 10 * NS
    waits = []
    for _ in range(6):
        s, why = next_mode(s, dataclasses.replace(OK, nav_healthy=False, t_ns=t), LIM)
        assert s.mode == Mode.SAFE and why.startswith("no navigation")
        if s.gave_up:
            assert "attempts exhausted" in why
            break
        t_entry = t
        for _ in range(2000):  # healthy again at once: when does it re-acquire?
            s2, _ = next_mode(s, dataclasses.replace(OK, t_ns=t), LIM)
            if s2.mode == Mode.ACQUIRE:
                break
            t += NS
        else:
            raise AssertionError("no re-acquisition within 2000 s")
        waits.append((t - t_entry) / NS)
        s = s2
        t += 5 * NS
    assert waits == [0.0, 120.0, 240.0, 480.0, 960.0]
    assert s.gave_up
    for k in range(100):
        s, _ = next_mode(s, dataclasses.replace(OK, t_ns=t + k * 60 * NS), LIM)
        assert s.mode == Mode.SAFE
    s, res = ground_mode(s, Mode.ACQUIRE, dataclasses.replace(OK, t_ns=t))
    assert res == 0 and s.mode == Mode.ACQUIRE and not s.gave_up and s.failed_holds == 0
    # a failure after one orbit of hold is a first failure again (no wait)
    s = dataclasses.replace(s, failed_holds=3)
    t1 = t + round(LIM.hold_success_s * NS) + NS
    s, _ = next_mode(s, dataclasses.replace(OK, t_ns=t1), LIM)
    assert s.failed_holds == 0
    s, _ = next_mode(s, dataclasses.replace(OK, nav_healthy=False, t_ns=t1 + NS), LIM)
    assert s.next_attempt_ns == t1 + NS and not s.gave_up


def test_saturation_enters_safe_and_waits_for_the_dump() -> None:
    """A wheel at 95 % for 300 cycles in ACQUIRE: SAFE; re-acquired only once the wheels
    are below 30 %.
    In NOMINAL after a hold shorter than an orbit the saturation recurs: stay SAFE."""
    s = ModeState(Mode.ACQUIRE, hold_since_ns=0)
    for k in range(LIM.saturated_cycles_acquire):  # a slew's peak passes: not yet
        assert s.mode == Mode.ACQUIRE
        s, why = next_mode(s, dataclasses.replace(OK, wheel_h_fraction=0.96, t_ns=k * NS,
                                                  pointing_err_deg=3.0), LIM)
    assert s.mode == Mode.SAFE and why == "wheel saturation" and not s.gave_up
    s, _ = next_mode(s, dataclasses.replace(OK, wheel_h_fraction=0.5, t_ns=600 * NS), LIM)
    assert s.mode == Mode.SAFE
    s, why = next_mode(s, dataclasses.replace(OK, wheel_h_fraction=0.29, t_ns=700 * NS), LIM)
    assert s.mode == Mode.ACQUIRE and "attempt 1" in why
    s = ModeState(Mode.NOMINAL, hold_since_ns=0)
    for k in range(LIM.saturated_cycles_nominal):
        s, why = next_mode(s, dataclasses.replace(OK, wheel_h_fraction=0.95,
                                                  t_ns=(3000 + k) * NS), LIM)
    assert s.mode == Mode.SAFE and s.gave_up and "recurs" in why
    s, _ = next_mode(s, dataclasses.replace(OK, wheel_h_fraction=0.0, t_ns=9000 * NS), LIM)
    assert s.mode == Mode.SAFE
    # whatever the cause, no re-acquisition on saturated wheels
    s, _ = next_mode(ModeState(Mode.SAFE), dataclasses.replace(OK, wheel_h_fraction=0.99),
                     LIM)
    assert s.mode == Mode.SAFE
