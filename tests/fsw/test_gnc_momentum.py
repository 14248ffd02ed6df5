"""Wheel-momentum budget of VNB / wind-aligned hold at the campaign level (S1: full
environment, EGM2008 120, NRLMSISE-00, IGRF, DE421, panel-method aero table; truth +
sensors + fsw.gnc.gnc_step, testbed/scenarios/attitude_sim.py).

Independent references: (1) angular-momentum conservation: the change of the wheel
momentum C h equals the time integral of the external torques the truth reports (aero +
magnetorquer + gravity gradient) in inertial axes; (2) the torque
budget of docs/fsw_algorithms.md section 4.2: the largest orbit-mean magnetorquer torque
about the orbit normal, m_max · mean(|B_x| + |B_z|), against the aerodynamic pitch torque
of the wings (closed-form Schaaf-Chambré shear, checked against the table below)."""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
import pytest

from sim_server.aero import AeroTable
from testbed.scenarios import derive
from testbed.scenarios.attitude_sim import AttitudeRunSettings, initial_state, run_attitude
from testbed.scenarios.config import epoch_of, load_scenario, spacecraft_of

H_WHEEL_MAX = 3e-5 * 6000 * 2 * math.pi / 60
#: The acceptance configuration (docs/fsw_algorithms.md section 4.2): wind-aligned
#: reference, unloading gain 10 × the docs/model.md k_MT, 1 A m² torquers in truth and FSW.
ACCEPT_OPTIONS = (("reference", "wind"), ("k_MT_per_s", 8.7e-3))
ACCEPT_DIPOLE_Am2 = 1.0


def _run(duration_s: float, attitude0: str, options: tuple[tuple[str, Any], ...],
         dipole_max_Am2: float) -> list[dict[str, float]]:
    cfg = load_scenario("S1", {"scenario.duration_s": duration_s,
                               "orbit.attitude0": attitude0,
                               "spacecraft.dipole_max_Am2": dipole_max_Am2})
    p = spacecraft_of(cfg)
    r, v = derive.initial_rv(cfg)
    s = AttitudeRunSettings(duration_s=duration_s, output_dt_s=10.0, gnc_options=options)
    return run_attitude(initial_state(r, v, attitude0), epoch_of(cfg), p, s,
                        derive.env_settings(cfg))


def _cols(rows: list[dict[str, float]], fmt: str, keys: str = "xyz") -> np.ndarray:
    return np.array([[r[fmt.format(c)] for c in keys] for r in rows])


def test_wing_shear_pitch_torque_matches_closed_form() -> None:
    """The table's zero-incidence pitch coefficient is the free-molecular shear of the
    wings (4 faces of 0.262 × 0.6 m, centroid 0.35 m above the centre): diffuse shear per
    face p_τ/q = 1/(s√π) at speed ratio s (Schaaf & Chambré 1961), times area and lever.
    That is the ``wings_up`` layout (both wings above +z_B); in the default symmetric
    layout the two wings' shear torques cancel (the lever of one is minus the other's)."""
    _, ct_sym = AeroTable.load().coefficients(0.0, 0.0)
    assert abs(ct_sym[1]) < 1e-6  # symmetric default: zero pitch coefficient
    up = AeroTable.load(layout="wings_up")
    _, ct = up.coefficients(0.0, 0.0)
    # speed ratio of the table's reference state: 7.7 km/s over the most probable
    # thermal speed √(2kT/m) at T ≈ 950 K, m ≈ 20 u (O/N2 at 250 km) -> s ≈ 8.7
    s_ratio = 7.7e3 / math.sqrt(2 * 1.380649e-23 * 950 / (20 * 1.66054e-27))
    c_shear = 4 * 0.262 * 0.6 / (s_ratio * math.sqrt(math.pi)) / 0.03  # per A_f
    c_tau_y = -c_shear * 0.35 / 0.2
    print(f"C_tau_y table {ct[1]:.3f}, closed form {c_tau_y:.3f} (s = {s_ratio:.2f})")
    assert ct[1] == pytest.approx(c_tau_y, rel=0.1)
    # wind alignment (beta -> 0) is the minimum of |C_tau_y| over yaw
    for b in (1.0, 2.0, 3.5):
        assert abs(up.coefficients(0.0, math.radians(b))[1][1]) > abs(ct[1])


@pytest.mark.timeout(900)
def test_momentum_budget_30_min() -> None:
    """30 min of VNB hold from a VNB start in the default configuration (symmetric
    platform, docs/model.md k_MT, 0.3 A m² torquers): the wheel momentum follows the external
    torques (conservation), and its secular growth stays below the rate that would take a
    wheel to 80 % of its speed limit in 6 h. (Before the symmetric default, this needed the
    "acceptance configuration" below: with both wings above +z_B the pitch torque,
    -2.4e-5 N m, exceeds what 0.3 A m² can dump.)"""
    rows = _run(1800.0, "vnb", (), 0.3)
    t = np.array([r["t_s"] for r in rows])
    H_N = _cols(rows, "H_ECI_Nms_{}")
    tau_N = _cols(rows, "tau_ext_ECI_Nm_{}")
    i0 = int(np.searchsorted(t, 300.0))
    # (1) conservation in inertial axes: ΔH = ∫ τ_ext dt (10-s trapezoid of the truth's
    # aero + magnetorquer + gravity-gradient torques)
    dH = H_N[-1] - H_N[i0]
    integral = np.trapezoid(tau_N[i0:], t[i0:], axis=0)
    print(f"ΔH {dH} N m s, ∫τ_ext dt {integral} N m s")
    # the torques are small here (|ΔH| ~ 3e-7 N m s over 25 min): the absolute term is the
    # 10-s trapezoid's error on them (measured 6e-8 N m s), not the 1e-4 of the wings_up run
    assert np.allclose(dH, integral, atol=0.05 * np.max(np.abs(integral)) + 1.5e-7)
    # (2) secular growth about the orbit normal (body y in the hold; there ω × H has no
    # y component, so dH_y/dt = τ_y): after the unloading transient the remaining mean
    # torque (aero + magnetorquer + gravity gradient) and the fitted growth of the wheels'
    # y momentum must both stay below the rate that fills the y wheel pair (wheels 3, 4 at
    # √3/2) to 80 % of its speed limit in 6 h
    i1 = int(np.searchsorted(t, 900.0))
    rpm = _cols(rows, "wheel_rpm_{}", "1234")
    h_y = math.sqrt(3) / 2 * (rpm[:, 3] - rpm[:, 2]) * 3e-5 * 2 * math.pi / 60
    slope = float(np.polyfit(t[i1:], h_y[i1:], 1)[0])
    tau_y = (_cols(rows, "tau_aero_B_Nm_{}") + _cols(rows, "tau_mt_B_Nm_{}")
             + _cols(rows, "tau_gg_B_Nm_{}"))[:, 1]
    tau_left = float(np.mean(tau_y[i1:]))
    bound = 0.8 * H_WHEEL_MAX * math.sqrt(3) / (6 * 3600)
    aero = _cols(rows, "tau_aero_B_Nm_{}")[i1:]
    print(f"mean aero torque {aero.mean(axis=0)} N m; remaining torque y {tau_left:.3e} N m,"
          f" wheel y-momentum growth {slope:.3e} N m s/s, bound {bound:.3e}")
    # the symmetric wings' shear pitch torques cancel (wings_up: -2.4e-5 N m)
    assert abs(float(aero[:, 1].mean())) < 1e-7
    assert abs(tau_left) < bound
    assert abs(slope) < bound
    # and the VNB hold holds
    qe = np.array([r["q_err_deg"] for r in rows[i0:]])
    print(f"VNB error rms {float(np.sqrt(np.mean(qe**2))):.3f} deg")
    assert float(np.sqrt(np.mean(qe**2))) < 0.3


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_s1_six_hours_wheels_below_80_percent() -> None:
    """Momentum-budget acceptance (docs/fsw_algorithms.md 4.2): S1 (ECI-aligned start,
    wheels at rest) for 6 h in the acceptance configuration holds the wind-aligned
    reference with no wheel above 80 % of 6000 rpm."""
    rows = _run(6 * 3600.0, "eci", ACCEPT_OPTIONS, ACCEPT_DIPOLE_Am2)
    t = np.array([r["t_s"] for r in rows])
    rpm = np.abs(_cols(rows, "wheel_rpm_{}", "1234"))
    al = np.radians([r["alpha_deg"] for r in rows])
    be = np.radians([r["beta_deg"] for r in rows])
    x_err = np.degrees(np.arccos(np.cos(al) * np.cos(be)))
    after = t >= 600.0
    slope = np.polyfit(t[after], _cols(rows, "H_ECI_Nms_{}")[after], 1)[0]
    for h in range(6):
        m = (t >= h * 3600) & (t < (h + 1) * 3600)
        print(f"hour {h}: max |rpm| {rpm[m].max():.0f}, x-to-wind rms "
              f"{float(np.sqrt(np.mean(x_err[m] ** 2))):.3f} deg")
    qe = np.array([r["q_err_deg"] for r in rows])
    print(f"secular momentum trend (ECI, after 600 s) {slope} N m s/s; mean |dipole| "
          f"{np.abs(_cols(rows, 'dipole_Am2_{}')[after]).mean(axis=0)} A m2; mean unloading "
          f"torque {_cols(rows, 'tau_mt_B_Nm_{}')[after].mean(axis=0)} N m, mean aero torque "
          f"{_cols(rows, 'tau_aero_B_Nm_{}')[after].mean(axis=0)} N m; pointing after 600 s: "
          f"x_B to wind rms {float(np.sqrt(np.mean(x_err[after] ** 2))):.3f} deg, VNB error "
          f"rms {float(np.sqrt(np.mean(qe[after] ** 2))):.3f} deg (includes the wind yaw)")
    assert rpm[after].max() < 0.8 * 6000
    assert float(np.sqrt(np.mean(x_err[after] ** 2))) < 0.3
    assert x_err[-1] < 1.0


@pytest.mark.slow
@pytest.mark.timeout(6 * 3600)
def test_campaign_hold_seven_days_default_platform() -> None:
    """7 days of VNB hold at the campaign level (S1 set-up with
    ``campaign.attitude = "simulated"``: full environment, panel-method table, symmetric
    layout, docs/model.md k_MT, 0.3 A m², tuned gains) from the ECI-aligned start: NOMINAL-class
    pointing after the acquisition, wheel speeds under 50 % of 6000 rpm after the slew,
    no secular momentum growth. ``VLEO_CAMPAIGN_HOLD_S`` shortens it."""
    duration = float(os.environ.get("VLEO_CAMPAIGN_HOLD_S", 7 * 86400))
    rows = _run(duration, "eci", (), 0.3)
    t = np.array([r["t_s"] for r in rows])
    rpm = np.abs(_cols(rows, "wheel_rpm_{}", "1234"))
    qe = np.array([r["q_err_deg"] for r in rows])
    after = t >= 900.0
    per_orbit = []
    for k in range(int(duration // 5400)):
        m = (t >= k * 5400) & (t < (k + 1) * 5400)
        per_orbit.append((float(rpm[m].max()),
                          _cols(rows, "tau_aero_B_Nm_{}")[m].mean(axis=0),
                          np.abs(_cols(rows, "dipole_Am2_{}")[m]).mean() / 0.3))
    for k, (rmax, tau, use) in enumerate(per_orbit, 1):
        print(f"orbit {k}: max |rpm| {rmax:.0f}, mean aero torque {tau} N m, dipole use "
              f"{100 * use:.1f} %")
    rms = float(np.sqrt(np.mean(qe[after] ** 2)))
    print(f"{duration / 86400:.2f} d: max |rpm| after 900 s {rpm[after].max():.0f}, VNB rms "
          f"{rms:.4f} deg, max {qe[after].max():.3f} deg")
    assert rpm[after].max() < 0.5 * 6000
    assert rms < 0.3 and qe[after].max() < 1.0
    if len(per_orbit) >= 6:  # bounded: late orbits do not outgrow the early ones
        assert max(p[0] for p in per_orbit[-2:]) < max(2 * max(p[0] for p in
                                                               per_orbit[1:3]), 1500.0)
