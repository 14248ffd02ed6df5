"""Truth model assembled from a test environment (closed-form J2/J3 field, fixed air, B, Sun)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from sim_server.dynamics import abep
from sim_server.dynamics import rigid_body as rb
from sim_server.dynamics.actuators import MODE_SPEED, MODE_TORQUE
from sim_server.params import SpacecraftParams
from sim_server.truth import ActuatorCommands, TruthConfig, TruthModel
from vleo_hil.gnc import quat

MU = 3.986004415e14
RE = 6378136.3
J2 = 1.0826358191967e-3
J3 = -2.5324e-6
AMU = 1.66053906660e-27
MASSES = np.array([16.0, 28.0, 32.0, 4.0, 40.0, 1.0, 14.0, 16.0]) * AMU


def zonal_accel(r: np.ndarray, j3: float) -> np.ndarray:
    """Closed-form point mass + J2 + J3 (Vallado, Fundamentals of Astrodynamics, 8-?)."""
    x, y, z = r
    rn = np.linalg.norm(r)
    a = -MU * r / rn**3
    k2 = -1.5 * J2 * MU * RE**2 / rn**5
    s = z * z / rn**2
    a = a + k2 * np.array([x * (1 - 5 * s), y * (1 - 5 * s), z * (3 - 5 * s)])
    k3 = -2.5 * j3 * MU * RE**3 / rn**7
    a = a + k3 * np.array([x * (3 * z - 7 * z**3 / rn**2), y * (3 * z - 7 * z**3 / rn**2),
                           6 * z * z - 7 * z**4 / rn**2 - 0.6 * rn**2])
    return a


@dataclass
class Sample:
    a_grav_ECI_mps2: np.ndarray
    rho_kgm3: float
    n_m3: np.ndarray
    species_mass_kg: np.ndarray
    wind_ECI_mps: np.ndarray
    v_rel_ECI_mps: np.ndarray
    B_ECI_T: np.ndarray
    r_sun_ECI_m: np.ndarray
    eclipse_factor: float


class ZonalEnv:
    """Test environment: zonal gravity, uniform air, constant B and Sun."""

    def __init__(self, j3: float = J3, n_O: float = 0.0, B: tuple = (0.0, 0.0, 0.0)) -> None:
        self.j3 = j3
        self.n = np.array([n_O, 0.3 * n_O, 0, 0, 0, 0, 0, 0.0])
        self.B = np.array(B, dtype=float)
        self.calls = 0

    def gravity_only(self, t_ns: int, r: np.ndarray) -> np.ndarray:
        self.calls += 1
        return zonal_accel(np.asarray(r), self.j3)

    def evaluate(self, t_ns: int, r: np.ndarray, v: np.ndarray) -> Sample:
        return Sample(zonal_accel(r, self.j3), float(self.n @ MASSES), self.n, MASSES,
                      np.zeros(3), v - np.cross([0, 0, 7.292115e-5], r), self.B,
                      np.array([0.0, -1.496e11, 0.0]), 1.0)


def _circular_state(alt_m: float = 250e3, inc_deg: float = 96.5) -> np.ndarray:
    r = RE + alt_m
    v = math.sqrt(MU / r)
    inc = math.radians(inc_deg)
    return rb.make_state(np.array([r, 0, 0]), v * np.array([0, math.cos(inc), math.sin(inc)]))


def test_accel_central_j2_is_gradient_of_potential() -> None:
    r = np.array([5.1e6, -2.2e6, 3.9e6])

    def U(p: np.ndarray) -> float:
        rn = np.linalg.norm(p)
        s = p[2] / rn
        return MU / rn * (1 - J2 * (RE / rn) ** 2 * 0.5 * (3 * s * s - 1))

    h = 10.0
    g = np.array([(U(r + h * e) - U(r - h * e)) / (2 * h) for e in np.eye(3)])
    assert np.allclose(rb.accel_central_j2(r, MU, J2, RE), g, rtol=1e-8, atol=0)
    assert np.allclose(zonal_accel(r, 0.0), g, rtol=1e-8, atol=0)


def test_gravity_interpolation_error_is_second_order_and_small() -> None:
    """Interpolated residual vs the full field at every RK4 stage, over 20 min."""
    params = SpacecraftParams()
    x0 = _circular_state(inc_deg=60.0)
    ref = TruthModel(params, ZonalEnv(j3=J3 * 200), x0=x0,
                     config=TruthConfig(gravity_every_stage=True, env_dt_s=60.0))
    errs = []
    models = [TruthModel(params, ZonalEnv(j3=J3 * 200), x0=x0,
                         config=TruthConfig(gravity_dt_s=g, env_dt_s=60.0))
              for g in (20.0, 10.0)]
    for _ in range(1200):
        ref.step(1.0)
        for m in models:
            m.step(1.0)
    for m in models:
        errs.append(np.linalg.norm(m.state[0:3] - ref.state[0:3]))
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.25)
    # 200x J3 gives a residual of ~1e-2 m/s² (a hundred times the real 120x120 one)
    assert errs[1] < 1.0


def test_wheels_and_momentum_in_truth_model() -> None:
    params = SpacecraftParams(inertia_B_kgm2=((0.3, 0, 0), (0, 0.3, 0), (0, 0, 0.3)))
    tm = TruthModel(params, ZonalEnv(), x0=_circular_state())
    H0 = tm.output().H_ECI_Nms
    cmd = ActuatorCommands(wheel_mode=(MODE_SPEED,) * 4, wheel_speed_rpm=(2000, -1000, 7000, 0))
    for _ in range(1500):
        tm.step(0.1, cmd)
    out = tm.output()
    assert np.allclose(out.wheel_speed_rpm, [2000, -1000, 6000, 0], atol=1e-6)
    assert np.linalg.norm(out.H_ECI_Nms - H0) < 1e-10
    assert np.linalg.norm(out.omega_BN_B_radps) > 0.01  # momentum went into the body


def test_body_torque_command_delivers_torque() -> None:
    """(44): ḣ = −C⁺ τ, so the wheel reaction −C ḣ equals the commanded body torque."""
    params = SpacecraftParams()
    tm = TruthModel(params, ZonalEnv(), x0=_circular_state())
    tau = (1e-3, -5e-4, 2e-4)
    tm.step(0.1, ActuatorCommands(body_torque_B_Nm=tau))
    out = tm.output()
    assert np.allclose(-params.C_RW_array @ out.wheel_torque_Nm, tau, atol=1e-15)


def test_thrust_and_power_match_abep_functions() -> None:
    params = SpacecraftParams(dr_cog_B_m=(0.0, 0.03, 0.0), dissociation=True)
    env = ZonalEnv(n_O=2e15)
    x0 = _circular_state()
    # body x along the velocity relative to the co-rotating air, z away from Earth
    v_rel = x0[3:6] - np.cross([0, 0, params.omega_earth_radps], x0[0:3])
    xb = v_rel / np.linalg.norm(v_rel)
    zb = x0[0:3] / np.linalg.norm(x0[0:3])
    zb = zb - xb * (zb @ xb)
    zb /= np.linalg.norm(zb)
    C_BN = np.vstack((xb, np.cross(zb, xb), zb))
    x0[6:10] = quat.from_dcm(C_BN)
    tm = TruthModel(params, env, x0=x0, config=TruthConfig(env_dt_s=0.1))
    tm.step(0.1, ActuatorCommands(thruster_voltage_V=2000.0, thruster_enable=True))
    out = tm.output()
    perf = abep.abep_performance(out.u_rel_B_mps, env.n, MASSES, 2000.0, params)
    assert out.thrust_B_N == pytest.approx(perf.thrust_B_N, rel=1e-12)
    assert out.abep_power_W == pytest.approx(perf.power_W, rel=1e-12)
    assert out.tau_thrust_B_Nm == pytest.approx(perf.torque_B_Nm, rel=1e-12, abs=1e-20)
    assert out.mdot_thr_kgps == pytest.approx(perf.mdot_thr_kgps, rel=1e-12)
    # voltage outside the envelope is clamped by the PPU
    tm.step(0.1, ActuatorCommands(thruster_voltage_V=5000.0, thruster_enable=True))
    assert tm.output().thruster_voltage_V == 3000.0


def test_drag_work_equals_energy_loss() -> None:
    """Specific energy change (J2 field, static in ECI) equals the drag work per mass."""
    params = SpacecraftParams()
    env = ZonalEnv(j3=0.0, n_O=5e15)
    tm = TruthModel(params, env, x0=_circular_state(),
                    config=TruthConfig(corotating=False, aero_dt_s=0.0))

    def energy(x: np.ndarray) -> float:
        r = x[0:3]
        rn = np.linalg.norm(r)
        s = r[2] / rn
        return 0.5 * x[3:6] @ x[3:6] - MU / rn * (1 - J2 * (RE / rn) ** 2 * 0.5 * (3 * s * s - 1))

    E0 = energy(tm.state)
    work = 0.0
    dt = 0.1
    for _ in range(1000):
        o0 = tm.output()
        F0 = quat.to_dcm(o0.q_ECI2B).T @ o0.drag_B_N @ o0.v_ECI_mps
        tm.step(dt)
        o1 = tm.output()
        F1 = quat.to_dcm(o1.q_ECI2B).T @ o1.drag_B_N @ o1.v_ECI_mps
        work += float(0.5 * (F0 + F1) * dt / params.mass_kg)
    dE = energy(tm.state) - E0
    assert dE < 0
    assert dE == pytest.approx(work, rel=2e-3)


def test_magnetorquer_in_truth_clipped_and_perpendicular() -> None:
    params = SpacecraftParams()
    tm = TruthModel(params, ZonalEnv(B=(1e-5, -2e-5, 3e-5)), x0=_circular_state())
    tm.step(0.1, ActuatorCommands(dipole_B_Am2=(1.0, -0.1, -2.0)))
    out = tm.output()
    assert np.allclose(out.dipole_B_Am2, [0.3, -0.1, -0.3])
    assert abs(out.tau_mt_B_Nm @ out.B_B_T) < 1e-25
    assert np.allclose(out.tau_mt_B_Nm, np.cross(out.dipole_B_Am2, out.B_B_T), rtol=1e-12)


def test_power_output_hand_geometry() -> None:
    """Sun along −y_ECI, identity attitude: n_SA,B = −y_B faces the Sun, P = P_max."""
    params = SpacecraftParams()
    tm = TruthModel(params, ZonalEnv(), x0=_circular_state())
    power_W = tm.output().P_SA_W
    assert power_W == pytest.approx(100.0, rel=1e-6)


def test_bad_commands_and_config_raise() -> None:
    with pytest.raises(ValueError, match="wheel_mode"):
        ActuatorCommands(wheel_mode=(MODE_TORQUE, 3, 0, 0))
    with pytest.raises(ValueError, match="dipole_B_Am2"):
        ActuatorCommands(dipole_B_Am2=(1.0, 2.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="env_dt_s"):
        TruthConfig(env_dt_s=0.0)
    with pytest.raises(ValueError, match="gravity_dt_s"):
        TruthConfig(gravity_dt_s=120.0)
    tm = TruthModel(SpacecraftParams(), ZonalEnv(), x0=_circular_state())
    with pytest.raises(ValueError, match="dt_s"):
        tm.step(-0.1)


def test_real_environment_and_aero_table_wired() -> None:
    """build_truth_model runs on sim_server.environment and the aero table (J2 field)."""
    from datetime import UTC, datetime

    from sim_server.truth import build_truth_model
    from vleo_hil.gnc.orbit import q_ECI2VNB

    x0 = _circular_state()
    x0[6:10] = q_ECI2VNB(x0[0:3], x0[3:6])  # x_B along the velocity
    tm = build_truth_model(SpacecraftParams(), datetime(2012, 4, 18, tzinfo=UTC), x0,
                           duration_s=60.0, gravity_kind="j2", sun_model="analytic")
    for _ in range(20):
        tm.step(0.1, ActuatorCommands(thruster_enable=True))
    out = tm.output()
    assert 1e-12 < out.rho_kgm3 < 1e-9  # NRLMSISE-00 at 250 km
    assert 1e-5 < np.linalg.norm(out.B_ECI_T) < 6e-5
    assert out.drag_B_N[0] < 0.0 < out.thrust_B_N[0]
    assert np.linalg.norm(out.r_sun_ECI_m) == pytest.approx(1.496e11, rel=0.02)
    with pytest.raises(ValueError, match="corotating"):
        TruthModel(SpacecraftParams(), tm.env, x0=x0, config=TruthConfig(corotating=False))


class RampEnv(ZonalEnv):
    """B linear and density exponential in time: the interpolation reproduces both."""

    def evaluate(self, t_ns: int, r: np.ndarray, v: np.ndarray) -> Sample:
        s = super().evaluate(t_ns, r, v)
        t = t_ns * 1e-9
        s.B_ECI_T = np.array([2e-5, -1e-5, 3e-5]) + np.array([1e-8, 2e-8, -3e-8]) * t
        s.n_m3 = np.array([1e15 * math.exp(-t / 300.0), 0, 0, 0, 0, 0, 0, 0])
        return s


def test_environment_interpolation_exact_for_linear_field_and_exponential_density() -> None:
    tm = TruthModel(SpacecraftParams(), RampEnv(), x0=_circular_state(),
                    config=TruthConfig(env_dt_s=10.0))
    for k in range(57):
        tm.step(0.1)
        if k % 7 == 0:
            out = tm.output()
            t = out.t_ns * 1e-9
            B_ref = np.array([2e-5, -1e-5, 3e-5]) + np.array([1e-8, 2e-8, -3e-8]) * t
            assert np.allclose(out.B_ECI_T, B_ref, rtol=1e-12, atol=0)
            assert out.rho_kgm3 == pytest.approx(1e15 * MASSES[0] * math.exp(-t / 300.0),
                                                 rel=1e-12)


def test_commands_from_messages() -> None:
    from vleo_hil.messages import MagnetorquerCommand, PpuCommand, WheelCommand, WheelMode

    c = ActuatorCommands.from_messages(
        [WheelCommand(t_ns=0, wheel_id=3, mode=WheelMode.SPEED, torque_Nm=0.0, speed_rpm=1200.0),
         WheelCommand(t_ns=0, wheel_id=1, mode=WheelMode.TORQUE, torque_Nm=1e-4, speed_rpm=0.0)],
        MagnetorquerCommand(t_ns=0, dipole_B_Am2=(0.1, 0.0, -0.2)),
        PpuCommand(t_ns=0, voltage_setpoint_V=1800.0, enable=True))
    assert c.wheel_mode == (MODE_TORQUE, 0, MODE_SPEED, 0)
    assert c.wheel_torque_Nm[0] == 1e-4 and c.wheel_speed_rpm[2] == 1200.0
    assert c.dipole_B_Am2 == (0.1, 0.0, -0.2)
    assert c.thruster_voltage_V == 1800.0 and c.thruster_enable
    c2 = ActuatorCommands.from_messages(previous=c, ppu=PpuCommand(
        t_ns=1, voltage_setpoint_V=1500.0, enable=False))
    assert c2.wheel_mode == c.wheel_mode and not c2.thruster_enable
    with pytest.raises(ValueError, match="wheel_id"):
        ActuatorCommands.from_messages(
            [WheelCommand(t_ns=0, wheel_id=5, mode=WheelMode.IDLE, torque_Nm=0.0, speed_rpm=0.0)])
    with pytest.raises(ValueError, match="wheel_id"):  # the harness numbering is 1-based
        ActuatorCommands.from_messages(
            [WheelCommand(t_ns=0, wheel_id=0, mode=WheelMode.IDLE, torque_Nm=0.0, speed_rpm=0.0)])


def test_advance_equals_stepping() -> None:
    """advance() runs the same scheme as a loop of step(): identical states."""
    params = SpacecraftParams()
    cmd = ActuatorCommands(wheel_mode=(MODE_TORQUE,) * 4, wheel_torque_Nm=(1e-4, -2e-4, 0, 3e-4),
                           dipole_B_Am2=(0.1, 0, 0), thruster_enable=True)
    env_kw = dict(j3=J3, n_O=1e15, B=(1e-5, 2e-5, -3e-5))
    a = TruthModel(params, RampEnv(**env_kw), x0=_circular_state(),
                   config=TruthConfig(gravity_dt_s=1.0, env_dt_s=5.0, aero_dt_s=0.5))
    b = TruthModel(params, RampEnv(**env_kw), x0=_circular_state(),
                   config=TruthConfig(gravity_dt_s=1.0, env_dt_s=5.0, aero_dt_s=0.5))
    for _ in range(237):
        a.step(0.1, cmd)
    b.advance(23.7, 0.1, cmd)
    assert a.t_ns == b.t_ns
    assert np.allclose(a.state, b.state, rtol=1e-13, atol=1e-12)


def test_output_calls_do_not_change_the_run() -> None:
    params = SpacecraftParams()
    runs = []
    for ask in (False, True):
        tm = TruthModel(params, RampEnv(n_O=1e15), x0=_circular_state(),
                        config=TruthConfig(aero_dt_s=0.3))
        for k in range(50):
            if ask and k % 3 == 0:
                tm.output()
            tm.step(0.1, ActuatorCommands(thruster_enable=True))
        runs.append(tm.state)
    assert np.array_equal(runs[0], runs[1])


class QuadEnv(ZonalEnv):
    """B quadratic in time, ln ρ quadratic in time."""

    def evaluate(self, t_ns: int, r: np.ndarray, v: np.ndarray) -> Sample:
        s = super().evaluate(t_ns, r, v)
        t = t_ns * 1e-9
        s.B_ECI_T = np.array([2e-5, -1e-5, 3e-5]) + np.array([1e-10, -2e-10, 5e-11]) * t * t
        s.n_m3 = np.array([1e15 * math.exp(-((t / 200.0) ** 2)), 0, 0, 0, 0, 0, 0, 0])
        return s


@pytest.mark.parametrize("quad", [True, False])
def test_quadratic_environment_interpolation(quad: bool) -> None:
    """From the second interval on, quadratic data are reproduced exactly; linear is not."""
    tm = TruthModel(SpacecraftParams(), QuadEnv(), x0=_circular_state(),
                    config=TruthConfig(env_dt_s=10.0, quadratic_env=quad))
    errs = []
    for k in range(400):
        tm.step(0.1)
        if k > 100 and k % 7 == 0:
            out = tm.output()
            t = out.t_ns * 1e-9
            B_ref = np.array([2e-5, -1e-5, 3e-5]) + np.array([1e-10, -2e-10, 5e-11]) * t * t
            rho_ref = 1e15 * MASSES[0] * math.exp(-((t / 200.0) ** 2))
            errs.append((np.linalg.norm(out.B_ECI_T - B_ref), abs(out.rho_kgm3 / rho_ref - 1)))
    eB, erho = np.max(errs, axis=0)
    if quad:
        assert eB < 1e-17 and erho < 1e-11
    else:
        # linear interpolation: |B''| Δ²/8 = 2 · 2.3e-10 · 100 / 8 = 5.7e-9 T at most
        assert 1e-9 < eB < 6e-9
