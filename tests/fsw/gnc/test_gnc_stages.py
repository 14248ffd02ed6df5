"""Stages 2-8 of fsw.gnc as units, each on hand-made inputs against results written out
by hand (the closed loops in tests/fsw/test_gnc_closed_loop.py test them together)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fsw.control.attitude import C_RW
from fsw.control.orbit_law import OrbitLawState
from fsw.fdir import OrbitStats
from fsw.gnc import (
    ACCEPTED,
    DENIED,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    GncConfig,
    GncInputs,
    GncState,
    Telecommand,
)
from fsw.gnc.commands import commands_step
from fsw.gnc.common import RPM_TO_RADPS
from fsw.gnc.control import ControlInputs, control_step
from fsw.gnc.estimation import estimation_step
from fsw.gnc.health import health_step
from fsw.gnc.measurements import measurements_step, time_scales
from fsw.gnc.mode_logic import mode_step, pointing_error
from fsw.gnc.orbit import orbit_law_step
from fsw.gnc.telemetry import orbit_figures_step
from fsw.modes import ModeState
from fsw.nav import derived_outputs, init_state
from fsw.nav import models as nm
from icd.events import event
from vleo_hil.gnc import quat
from vleo_hil.gnc.orbit import cross3
from vleo_hil.harness import load_harness
from vleo_hil.messages import (
    GpsSample,
    GyroSample,
    MagnetometerSample,
    Mode,
    StarTrackerSample,
    WheelSample,
)

NS = 1_000_000_000


def _cfg(**kw: object) -> GncConfig:
    return GncConfig.from_harness(load_harness(), **kw)


def _nav(w: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    x0 = np.concatenate(([6.62e6, 0, 0], [0, 7.76e3, 0], [1.0, 0, 0, 0], w, np.zeros(3)))
    return init_state("mekf", x0, np.full(15, 1e-3))


# ----------------------------------------------------------------- 2. ground commands

def test_commands_results_reasons_and_settings() -> None:
    cfg = _cfg()
    co = commands_step(GncState(), cfg, [
        Telecommand("THRUSTER_ENABLE", {"enable": 1}),
        Telecommand("SET_VOLTAGE", {"voltage_V": 5000.0}),
        Telecommand("SET_VOLTAGE", {"voltage_V": 2000.0}),
        Telecommand("SET_MODE", {"mode": int(Mode.NOMINAL)}),
        Telecommand("SET_ORBIT_TARGET", {"a_target_km": 6600.0, "e_target": 0.001}),
        Telecommand("SET_ORBIT_TARGET", {"a_target_km": 6000.0, "e_target": 0.0}),
        Telecommand("SET_VOLTAGE", {}),
        Telecommand("FLY_TO_MARS"),
    ])
    assert co.results == (ACCEPTED, DENIED, ACCEPTED, ACCEPTED, ACCEPTED, DENIED, DENIED,
                          UNSUPPORTED)
    assert co.reasons[1] == "5000 V outside [1000, 3000] V"
    assert co.reasons[5] == "a <= 6478 km or e outside [0, 0.1)"
    assert co.reasons[6].startswith("bad argument")
    assert co.reasons[7] == "unknown command FLY_TO_MARS"
    assert co.pending_modes == ((3, Mode.NOMINAL),)
    # the orbit target after the voltage: the target resets the law and the manual voltage
    assert co.thruster_enabled and co.manual_voltage_V is None
    assert co.a_target_m == 6600e3 and co.e_target == 0.001 and co.orbit == OrbitLawState()
    assert co.events == (event("thruster_by_ground", enabled=True),
                         event("orbit_target", a_target_m=6600e3, e_target=0.001))
    assert [e.text for e in co.events] == ["thruster enabled by ground",
                                           "orbit target a=6600.0 km e=0.001"]


# ----------------------------------------------------------------- 3. measurements

def _health(state: GncState, inputs: GncInputs, t_ns: int, cfg: GncConfig):
    return health_step(state, inputs, t_ns, 0, cfg)


def test_tracker_sample_brought_to_the_step_time_with_the_filtered_rate() -> None:
    """A tracker sample 0.5 s old, the filter's rate 0.01 rad/s about z_B: the sample is
    rotated by 0.005 rad about the mounting's image of z_B (an identity-mounted tracker:
    q ∘ exp(ω lag))."""
    cfg0 = _cfg()
    cfg = dataclasses.replace(cfg0, star_ids=(1,), nav=dataclasses.replace(
        cfg0.nav, q_B2S_st=((1.0, 0.0, 0.0, 0.0),)))
    w = (0.0, 0.0, 0.01)
    state = GncState(nav=_nav(w), t_last_ns=NS)
    st = StarTrackerSample(t_ns=int(1.5 * NS), tracker_id=1, q_ECI2S=(1.0, 0.0, 0.0, 0.0),
                           valid=True, star_count=12)
    inputs = GncInputs(star=(st,))
    ms = measurements_step(state, _health(state, inputs, 2 * NS, cfg), inputs, 2 * NS, cfg,
                           time_scales(cfg.epoch_utc))
    q = ms.q_ECI2S_st[0]
    assert q is not None and not ms.split
    assert q == pytest.approx([math.cos(0.0025), 0.0, 0.0, math.sin(0.0025)], abs=1e-15)


def test_field_gps_and_wheel_momenta() -> None:
    cfg = _cfg(mag_q_B2S=(math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)))
    state = GncState()
    gps = GpsSample(t_ns=NS // 2, r_ECEF_m=(6.62e6, 0.0, 0.0), v_ECEF_mps=(0.0, 7.3e3, 0.0),
                    gps_week=0, gps_ms=0, valid=True, sigma_r_m=1.5)
    mag = MagnetometerSample(t_ns=NS, B_S_T=(2e-5, 0.0, 0.0), temperature_C=20.0, status=0)
    wheels = tuple(WheelSample(t_ns=NS, wheel_id=i, speed_rpm=1000.0 * i, torque_Nm=0.0,
                               current_A=0.0, status=0) for i in (1, 2, 3, 4))
    inputs = GncInputs(gps=gps, mag=mag, wheels=wheels)
    ts = time_scales(cfg.epoch_utc)
    ms = measurements_step(state, _health(state, inputs, NS, cfg), inputs, NS, cfg, ts)
    # the sensor's x axis is the body's y axis (90 deg about z): B_B = (0, 2e-5, 0)
    assert ms.B_B_T is not None and pytest.approx([0.0, 2e-5, 0.0], abs=1e-18) == ms.B_B_T
    assert ms.h_wheels_Nms == pytest.approx([cfg.wheel_inertia_kgm2 * 1000.0 * i * RPM_TO_RADPS
                                             for i in (1, 2, 3, 4)])
    # GPS propagated 0.5 s: |Δr| ≈ |v_ECI| · 0.5 s (about 3.7 km), along the velocity
    assert ms.r_gps_ECI_m is not None and ms.v_gps_ECI_mps is not None
    C = ts.C_ECI2ECEF(NS // 2)
    r_fix = C.T @ np.array(gps.r_ECEF_m)
    dr = ms.r_gps_ECI_m - r_fix
    v = ms.v_gps_ECI_mps
    assert float(np.linalg.norm(dr)) == pytest.approx(0.5 * float(np.linalg.norm(v)), rel=1e-3)
    assert ms.r_gps_ECEF_m == pytest.approx(ts.C_ECI2ECEF(NS) @ ms.r_gps_ECI_m)
    # a field below 1e-7 T is no measurement (a dead or saturated magnetometer)
    weak = GncInputs(mag=MagnetometerSample(t_ns=NS, B_S_T=(1e-8, 0.0, 0.0),
                                            temperature_C=20.0, status=0))
    assert measurements_step(state, _health(state, weak, NS, cfg), weak, NS, cfg,
                             ts).B_B_T is None


# ----------------------------------------------------------------- 4. estimation

def test_filter_starts_from_tracker_gps_and_gyro_and_resets_with_a_hold_off_in_safe() -> None:
    cfg = _cfg()
    ts = time_scales(cfg.epoch_utc)
    st = tuple(StarTrackerSample(t_ns=0, tracker_id=i, q_ECI2S=tuple(m), valid=True,
                                 star_count=12) for i, m in zip(cfg.star_ids, cfg.nav.q_B2S_st,
                                                                strict=True))
    gps = GpsSample(t_ns=0, r_ECEF_m=(6.62e6, 0.0, 0.0), v_ECEF_mps=(0.0, 7.3e3, 0.0),
                    gps_week=0, gps_ms=0, valid=True, sigma_r_m=1.5)
    gyro = GyroSample(t_ns=0, omega_B_radps=(1e-3, 0.0, 0.0), temperature_C=20.0, counter=0)
    inputs = GncInputs(gyro=gyro, star=st, gps=gps)
    state = GncState()
    hl = _health(state, inputs, 0, cfg)
    ms = measurements_step(state, hl, inputs, 0, cfg, ts)
    es = estimation_step(state, ms, hl.wheels_failed, hl.dh_unexpected_Nms, 1.0, 0, cfg, ts)
    assert es.nav is not None and es.attitude_source == "star_tracker" and es.ever_navigated
    assert es.events == (event("nav_started", filter="mekf", attitude_source="star_tracker"),)
    # the trackers see q_ECI2S = q_B2S: the body is aligned with ECI
    assert quat.angle_rad(quat.multiply(quat.conjugate(es.nav.x[nm.IQ]),
                                        np.array([1.0, 0, 0, 0]))) < 1e-12
    assert es.nav.x[nm.IR] == pytest.approx(ms.r_gps_ECI_m)
    assert es.nav.x[nm.IW] == pytest.approx([1e-3, 0.0, 0.0])
    # a filter whose attitude σ exceeds its bound is reset; in SAFE it stays off 10 min
    bad_cfg = _cfg(max_sigma_att_rad=1e-9)
    safe = GncState(nav=es.nav, t_last_ns=0, last_ns=hl.last_ns,
                    mode=dataclass_mode(Mode.SAFE))
    gyro1 = GyroSample(t_ns=NS, omega_B_radps=(1e-3, 0.0, 0.0), temperature_C=20.0, counter=1)
    in1 = GncInputs(gyro=gyro1)
    hl1 = _health(safe, in1, NS, bad_cfg)
    ms1 = measurements_step(safe, hl1, in1, NS, bad_cfg, ts)
    es1 = estimation_step(safe, ms1, hl1.wheels_failed, hl1.dh_unexpected_Nms, 1.0, NS,
                          bad_cfg, ts)
    assert es1.nav is None and es1.resets == 1 and es1.safe_nav_resets == 1
    assert es1.nav_holdoff_until_ns == NS + 600 * NS
    assert es1.events == (event("nav_reset"), event("nav_holdoff", holdoff_s=600.0))
    assert es1.events[1].text == "navigation off for 10 min (reset in SAFE)"


def dataclass_mode(mode: Mode) -> ModeState:
    return ModeState(mode=mode)


# ----------------------------------------------------------------- 5. modes

def test_pointing_error_without_a_filter_and_a_refused_set_mode() -> None:
    cfg = _cfg()
    pt = pointing_error(None, np.array([0.0, 0.0, math.radians(0.5)]), cfg)
    assert pt.err_deg == 180.0 and pt.rate_err_dps == math.inf
    assert pt.rate_dps == pytest.approx(0.5)
    mo = mode_step(GncState(), pt, False, False, True, (False,) * 4, 0.0,
                   ((0, Mode.NOMINAL),), (ACCEPTED,), ("",), NS, cfg)
    assert mo.results == (TEMPORARILY_REJECTED,) and mo.reasons == ("no navigation",)
    assert mo.mode.mode == Mode.BOOT and mo.transitions == 0
    assert mo.events == (event("ground_set_mode", mode="NOMINAL", result=1),)


def test_pointing_error_to_vnb_is_twice_the_acos_of_the_error_quaternion() -> None:
    cfg = _cfg()
    nav = _nav()
    pt = pointing_error(nav, None, cfg)
    d = derived_outputs(nav.x, cfg.nav)
    assert pt.q_ref == pytest.approx(d.q_VNB2B)
    assert pt.err_deg == pytest.approx(math.degrees(2 * math.acos(min(1.0, abs(d.q_VNB2B[0])))))


# ----------------------------------------------------------------- 6. control

def _ci(**kw: object) -> ControlInputs:
    base: dict[str, object] = dict(
        mode=Mode.BOOT, nav=None, dist_state=False, w_meas_B_radps=None, w_hat_B_radps=None,
        B_B_T=None, s_B=None, h_wheels_Nms=np.zeros(4), wheels_failed=(False,) * 4,
        gyro_ok=True, mtq_ok=True, mtq_live=np.ones(3), q_ref=None, w_ref_radps=None,
        err_deg=180.0, dt_s=1.0)
    base.update(kw)
    return ControlInputs(**base)  # type: ignore[arg-type]


def test_boot_rate_damping_on_the_wheels_and_an_open_rod_gives_no_dipole() -> None:
    """BOOT with a gyro: wheel torque −k ω (k = 0.02 N m s) through the pyramid, dipole
    k_m (ω × B)/|B|² with the failed x rod at zero; the filter's torque input is the
    wheels' plus m × B, the momentum input C (h + ½ ḣ dt)."""
    cfg = _cfg()
    w = np.array([2e-3, -1e-3, 5e-4])
    B = np.array([1e-5, 2e-5, -3e-5])
    h = np.array([1e-3, -2e-3, 0.0, 5e-4])
    ct = control_step(GncState(), _ci(w_hat_B_radps=w, B_B_T=B, h_wheels_Nms=h,
                                      mtq_live=np.array([0.0, 1.0, 1.0])), cfg)
    assert ct.tau_wheels_B_Nm == pytest.approx(-0.02 * w, rel=1e-9)
    assert C_RW @ ct.hdot_Nm == pytest.approx(0.02 * w, rel=1e-9)  # τ = −C ḣ
    m = 2e-4 * cross3(w, B) / float(B @ B)
    assert ct.dipole_B_Am2 == pytest.approx([0.0, m[1], m[2]], rel=1e-9)
    assert ct.tau_applied_B_Nm == pytest.approx(ct.tau_wheels_B_Nm
                                                + cross3(ct.dipole_B_Am2, B), rel=1e-12)
    assert ct.h_mid_B_Nms == pytest.approx(C_RW @ (h + 0.5 * ct.hdot_Nm), rel=1e-12)
    assert ct.scale == 1.0 and not ct.saturated


def test_feed_forward_puts_the_unloading_torque_on_the_wheels() -> None:
    """ACQUIRE: the wheel torque with the feed-forward differs from the one without by
    exactly −m × B (no integral, no saturation)."""
    B = np.array([1e-5, 2e-5, -3e-5])
    h = np.array([5e-3, -2e-3, 1e-3, 0.0])
    q_ref = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), math.radians(10.0))
    kw = dict(mode=Mode.ACQUIRE, nav=_nav(), B_B_T=B, h_wheels_Nms=h, q_ref=q_ref,
              w_ref_radps=np.zeros(3), err_deg=10.0)
    with_ff = control_step(GncState(), _ci(**kw), _cfg(mtq_feedforward=True))
    without = control_step(GncState(), _ci(**kw), _cfg(mtq_feedforward=False))
    assert with_ff.dipole_B_Am2 == pytest.approx(without.dipole_B_Am2)
    assert np.any(with_ff.dipole_B_Am2 != 0.0)
    assert with_ff.tau_wheels_B_Nm - without.tau_wheels_B_Nm == pytest.approx(
        -cross3(with_ff.dipole_B_Am2, B), rel=1e-9, abs=1e-18)


# ----------------------------------------------------------------- 7. orbit law

def test_orbit_law_manual_voltage_enable_and_hold_without_estimate() -> None:
    cfg = _cfg()
    d = derived_outputs(_nav().x, cfg.nav)
    args = dict(a_tgt=6.62e6, e_tgt=0.0, gps_used_ns=0, t_ns=NS, dt=1.0, cfg=cfg)
    man = orbit_law_step(OrbitLawState(), d, Mode.NOMINAL, True, 2100.0, 1500.0, **args)
    assert (man.voltage_V, man.unclipped_V, man.enable) == (2100.0, 2100.0, True)
    assert man.orbit == OrbitLawState()  # the law does not run under a manual voltage
    off = orbit_law_step(OrbitLawState(), None, Mode.ACQUIRE, True, None, 1700.0, **args)
    assert (off.voltage_V, off.enable) == (1700.0, False)  # only in NOMINAL
    fresh = orbit_law_step(OrbitLawState(), d, Mode.NOMINAL, True, None, 1500.0, **args)
    assert fresh.orbit.integral_ms != 0.0
    stale = orbit_law_step(OrbitLawState(), d, Mode.NOMINAL, True, None, 1500.0,
                           **{**args, "t_ns": NS + round((cfg.gps_stale_s + 1) * NS)})
    assert stale.orbit.integral_ms == 0.0  # integral held on stale GPS


# ----------------------------------------------------------------- 8. telemetry

def test_orbit_figures_run_while_pointing_and_drop_the_partial_orbit_after() -> None:
    cfg = _cfg()
    nav = _nav()
    d = derived_outputs(nav.x, cfg.nav)
    z3, z4 = np.zeros(3), np.zeros(4)
    stats, ev = orbit_figures_step(OrbitStats(), Mode.NOMINAL, d, nav, False, z3, z4, z3,
                                   NS, cfg)
    assert stats.t0_s == 1.0 and ev == ()
    dropped, ev = orbit_figures_step(stats, Mode.SAFE, d, nav, False, z3, z4, z3, 2 * NS, cfg)
    assert dropped.t0_s is None and dropped.number == stats.number and ev == ()
