"""Pure-function tests of fsw.gnc.gnc_step: start-up, watchdogs, ground commands, TRIAD,
determinism, bad input."""

from __future__ import annotations

import dataclasses
import math
from datetime import UTC, datetime

import numpy as np
import pytest

from drivers.codecs.gsw600 import TORQUE_LSB_NM
from fsw.control.attitude import C_RW, INERTIA_kgm2
from fsw.gnc import (
    ACCEPTED,
    DENIED,
    DISTURBANCE_BUDGET,
    FAILED,
    UNSUPPORTED,
    GncConfig,
    GncInputs,
    GncState,
    SIGMA_ALPHA_HOLD_radps2,
    Telecommand,
    gnc_step,
    triad_q_ECI2B,
)
from vleo_hil.gnc import quat
from vleo_hil.harness import load_harness
from vleo_hil.messages import GyroSample, Mode, WheelSample

NS = 1_000_000_000


def _cfg() -> GncConfig:
    return GncConfig.from_harness(load_harness())


def _gyro(t_ns: int) -> GyroSample:
    return GyroSample(t_ns=t_ns, omega_B_radps=(0.01, 0.0, 0.0), temperature_C=20.0, counter=0)


def test_from_harness_takes_mountings_and_timeouts() -> None:
    h = load_harness()
    cfg = GncConfig.from_harness(h)
    assert cfg.star_ids == (1, 2)
    assert cfg.nav.q_B2S_st == tuple(d.q_B2S for d in h.devices_of("twinkle"))
    to = dict(cfg.timeouts_ns)
    assert to["gyro"] == 3 * 100_000_000 + NS  # 10 Hz: three periods + one control cycle
    assert to["gps"] == 4 * NS
    assert {"wheel1", "wheel4", "star1", "sun2", "mag", "mtq", "ppu"} <= set(to)


def test_filter_tuning_follows_the_filter_and_the_reference() -> None:
    h = load_harness()
    vnb = GncConfig.from_harness(h)
    wind = GncConfig.from_harness(h, reference="wind")
    ekf = GncConfig.from_harness(h, filter_kind="ekf")
    # the MEKF carries the disturbance torque with the budget of its reference attitude
    assert (vnb.nav.disturbance_tau_s, vnb.nav.sigma_disturbance_Nm) == DISTURBANCE_BUDGET["vnb"]
    assert (wind.nav.disturbance_tau_s,
            wind.nav.sigma_disturbance_Nm) == DISTURBANCE_BUDGET["wind"]
    assert vnb.nav.n_state == 19
    # its white σ_α in the hold is the wheel set-point rounding: uniform, LSB/√12 per
    # wheel, through the pyramid (body torque covariance σ² C Cᵀ), over the inertia
    for i in range(3):
        var = sum(C_RW[i, j] ** 2 for j in range(4)) * TORQUE_LSB_NM**2 / 12.0
        assert SIGMA_ALPHA_HOLD_radps2[i] == pytest.approx(math.sqrt(var) / INERTIA_kgm2[i])
    assert vnb.nav.sigma_alpha_axes_radps2 == SIGMA_ALPHA_HOLD_radps2
    # the paper's 16-state EKF has no disturbance state and keeps the scalar hold σ_α
    assert ekf.nav.disturbance_tau_s is None and ekf.nav.n_state == 16
    assert ekf.nav.sigma_alpha_axes_radps2 is None and ekf.nav.sigma_alpha_radps2 == 2e-5
    # so does an MEKF configured without it (its σ_α stays the robust scalar one)
    m16 = GncConfig.from_harness(h, nav=dataclasses.replace(vnb.nav, disturbance_tau_s=None))
    assert m16.nav.n_state == 16 and m16.nav.sigma_alpha_axes_radps2 is None


def test_boot_without_navigation_damps_rates_with_the_gyro() -> None:
    cfg = _cfg()
    wheels = tuple(WheelSample(t_ns=0, wheel_id=i, speed_rpm=0.0, torque_Nm=0.0,
                               current_A=0.0, status=0) for i in range(1, 5))
    _, cmd, tm = gnc_step(GncState(), GncInputs(gyro=_gyro(0), wheels=wheels), 0, cfg)
    assert tm.mode == Mode.BOOT and not tm.nav_valid
    # τ = −k ω (rate damping) delivered by the wheels: body torque along −x
    from fsw.control.attitude import C_RW

    tau = -C_RW @ np.asarray(cmd.hdot_Nm)
    np.testing.assert_allclose(tau, [-cfg.safe_rate_gain_Nms * 0.01, 0.0, 0.0], atol=1e-12)
    assert not cmd.ppu_enable


def test_watchdog_marks_silent_devices_failed_and_recovers() -> None:
    cfg = _cfg()
    s = GncState()
    s, _, tm = gnc_step(s, GncInputs(gyro=_gyro(0)), 0, cfg)
    assert tm.failed == ()
    # the gyro keeps talking, nothing else does: after 3 periods + 1 s everything else fails
    s, _, tm = gnc_step(s, GncInputs(gyro=_gyro(NS)), NS, cfg)
    assert "gyro" not in tm.failed
    s, _, tm = gnc_step(s, GncInputs(gyro=_gyro(5 * NS)), 5 * NS, cfg)
    assert "gps" in tm.failed and "wheel1" in tm.failed and "gyro" not in tm.failed
    assert any("gps failed" in e for e in tm.events)
    # the gyro goes silent (same sample again is not new)
    s, _, tm = gnc_step(s, GncInputs(gyro=_gyro(5 * NS)), 7 * NS, cfg)
    assert "gyro" in tm.failed
    s, _, tm = gnc_step(s, GncInputs(gyro=_gyro(8 * NS)), 8 * NS, cfg)
    assert "gyro" not in tm.failed and any("gyro recovered" in e for e in tm.events)


def test_ground_commands_results_and_effects() -> None:
    cfg = _cfg()
    cmds = [Telecommand("SET_ORBIT_TARGET", {"a_target_km": 6600.0, "e_target": 0.001}),
            Telecommand("SET_ORBIT_TARGET", {"a_target_km": 6000.0, "e_target": 0.0}),
            Telecommand("THRUSTER_ENABLE", {"enable": 1}),
            Telecommand("SET_VOLTAGE", {"voltage_V": 5000.0}),
            Telecommand("SET_VOLTAGE", {"voltage_V": 2000.0}),
            Telecommand("PING"), Telecommand("FOO"), Telecommand("SET_MODE", {}),
            Telecommand("SET_MODE", {"mode": 1})]
    s, cmd, tm = gnc_step(GncState(), GncInputs(), 0, cfg, cmds)
    # SET_MODE SAFE before any navigation: the step ends in BOOT, and the ack says so
    assert tm.command_results == (ACCEPTED, DENIED, ACCEPTED, DENIED, ACCEPTED, ACCEPTED,
                                  UNSUPPORTED, DENIED, FAILED)
    assert tm.command_reasons[3] == "5000 V outside [1000, 3000] V"
    assert tm.command_reasons[6] == "unknown command FOO"
    assert tm.command_reasons[8] == "-> BOOT: no navigation" and tm.mode.name == "BOOT"
    assert tm.a_target_m == 6600e3 and tm.e_target == 0.001
    assert s.thruster_enabled and s.manual_voltage_V == 2000.0
    assert cmd.ppu_voltage_V == 2000.0
    assert not cmd.ppu_enable  # thruster only in NOMINAL
    assert s.mode.latched_safe


def test_triad_recovers_a_rotation() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = quat.normalize(rng.normal(size=4))
        s_N = rng.normal(size=3)
        B_N = rng.normal(size=3)
        q_est = triad_q_ECI2B(quat.rotate(q, s_N), quat.rotate(q, B_N), s_N, B_N)
        assert quat.angle_rad(quat.multiply(quat.conjugate(q), q_est)) < 1e-9
    with pytest.raises(ValueError, match="parallel"):
        triad_q_ECI2B(np.ones(3), 2 * np.ones(3), np.ones(3), np.ones(3))


def test_same_inputs_same_outputs_and_bad_input() -> None:
    cfg = _cfg()
    a = gnc_step(GncState(), GncInputs(gyro=_gyro(0)), 0, cfg)
    b = gnc_step(GncState(), GncInputs(gyro=_gyro(0)), 0, cfg)
    assert a[1] == b[1]
    with pytest.raises(ValueError, match="not after"):
        gnc_step(a[0], GncInputs(), 0, cfg)
    with pytest.raises(ValueError, match="t_ns"):
        gnc_step(GncState(), GncInputs(), -1, cfg)
    with pytest.raises(ValueError, match="filter_kind"):
        GncConfig(epoch_utc=datetime(2012, 4, 18, tzinfo=UTC), filter_kind="ukf")
    assert math.isnan(a[2].a_mean_m)


@pytest.mark.parametrize("mode", ["propagate", "update_at_sample"])
def test_old_tracker_samples_are_brought_to_their_time(mode: str) -> None:
    """Constant-rate rotation, exact sensors, tracker samples 0.4 s older than the step:
    the estimate stays on the truth (ignoring the lag would be 0.4 s × 0.01 rad/s = 0.23°
    off, 23 σ_st)."""
    from fsw.control.attitude import AttitudeGains
    from fsw.refmodels import gravity_J2_mps2
    from vleo_hil.gnc import frames, orbit
    from vleo_hil.messages import GpsSample, StarTrackerSample

    # control off (the truth here is a free rotation that ignores actuator commands)
    off = AttitudeGains("off", (1e-12,) * 3, (1e-12,) * 3)
    cfg = dataclasses.replace(_cfg(), tracker_time=mode, gains=off, ki_Nms=0.0,
                              safe_rate_gain_Nms=1e-12)
    ts = frames.TimeScales(cfg.epoch_utc)
    el = orbit.OrbitalElements(6621e3, 0.0, math.radians(96.5), 0.0, 0.0, 0.0, 0.0)
    r, v = orbit.state_from_elements(el)
    w = np.array([0.0, 0.0, 0.01])  # about a principal axis: torque-free
    q0 = quat.normalize(np.array([0.9, 0.1, -0.3, 0.2]))

    def q_at(t: float) -> np.ndarray:
        return quat.propagate(q0, w, t)

    def step_orbit(r: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        for _ in range(10):  # RK2 substeps, good to mm over 1 s
            h = dt / 10
            a1 = gravity_J2_mps2(r)
            rm, vm = r + 0.5 * h * v, v + 0.5 * h * a1
            r, v = r + h * vm, v + h * gravity_J2_mps2(rm)
        return r, v

    s = GncState()
    errs = []
    for k in range(40):
        t_ns = k * NS
        t_st = max(0, t_ns - 400_000_000)
        C = ts.C_ECI2ECEF(t_ns)
        stars = tuple(StarTrackerSample(t_ns=t_st, tracker_id=i, q_ECI2S=tuple(
            quat.multiply(q_at(t_st / NS), np.asarray(m))), valid=True, star_count=12)
            for i, m in zip(cfg.star_ids, cfg.nav.q_B2S_st, strict=True))
        gps = GpsSample(t_ns=t_ns, r_ECEF_m=tuple(C @ r),
                        v_ECEF_mps=tuple(frames.v_ECI_to_ECEF(r, v, C)), gps_week=0,
                        gps_ms=0, valid=True, sigma_r_m=1.5)
        s, _, tm = gnc_step(s, GncInputs(gyro=GyroSample(t_ns=t_ns, omega_B_radps=tuple(w),
                                                         temperature_C=20.0, counter=k),
                                         star=stars, gps=gps), t_ns, cfg)
        if s.nav is not None:
            dq = quat.multiply(quat.conjugate(s.nav.x[6:10]), q_at(k))
            errs.append(math.degrees(quat.angle_rad(dq)))
            assert tm.used[1] or k == 0
        r, v = step_orbit(r, v, 1.0)
    print(mode, "max attitude error after 5 s", max(errs[5:]), "deg")
    assert max(errs[5:]) < 0.003  # 0.3 σ_st


def test_ppu_fault_flags_and_gps_fix_are_reported_on_change() -> None:
    """The PPU monitor names the fault bits (icd.faults.FAULT_BITS) once per
    change; a GPS log without a solution is reported once, and its return."""
    from vleo_hil.messages import GpsSample, PpuTelemetry

    cfg = _cfg()

    def ppu(t: int, flags: int) -> PpuTelemetry:
        return PpuTelemetry(t_ns=t, voltage_V=0.0, beam_current_A=0.0, power_W=0.0,
                            enabled=False, fault_flags=flags)

    def gps(t: int, valid: bool) -> GpsSample:
        return GpsSample(t_ns=t, r_ECEF_m=(6.6e6, 0.0, 0.0) if valid else (0.0, 0.0, 0.0),
                         v_ECEF_mps=(0.0, 7.7e3, 0.0) if valid else (0.0, 0.0, 0.0),
                         gps_week=1684, gps_ms=t // 1_000_000, valid=valid, sigma_r_m=1.5)

    s = GncState()
    feed = [(0, 0, True), (1, 0x10, True), (2, 0x10, False), (3, 0x10, False), (4, 0x60, True),
            (5, 0, True)]
    seen = []
    for k, flags, fix in feed:
        s, _, tm = gnc_step(s, GncInputs(gyro=_gyro(k * NS), ppu=ppu(k * NS, flags),
                                         gps=gps(k * NS, fix)), k * NS, cfg)
        seen.append([e for e in tm.events if e.startswith(("ppu", "gps fix", "gps no fix"))])
    assert seen[0] == []
    assert seen[1] == ["ppu fault flags 0x10 (tripped)"]
    assert seen[2] == ["gps no fix (receiver reports no solution: orbit estimate propagated)"]
    assert seen[3] == []
    assert seen[4] == ["gps fix", "ppu fault flags 0x60 (voltage limited, flame-out)"]
    assert seen[5] == ["ppu fault flags 0x00 (none)"]


def test_acquire_law_and_slew_settings_are_checked() -> None:
    from datetime import UTC, datetime

    from fsw.gnc import GncConfig

    ep = datetime(2012, 4, 18, tzinfo=UTC)
    assert GncConfig(epoch_utc=ep).acquire_law == "slew"
    with pytest.raises(ValueError, match="acquire_law"):
        GncConfig(epoch_utc=ep, acquire_law="bang")
    with pytest.raises(ValueError, match="slew_h_fraction"):
        GncConfig(epoch_utc=ep, slew_h_fraction=0.0)
    with pytest.raises(ValueError, match="ki_stability_fraction"):
        GncConfig(epoch_utc=ep, ki_stability_fraction=1.5)
