"""Campaign level with the attitude simulated (S1, S2): truth + sensors + FSW GNC.

In process, no buses. With ``fsw="gnc_step"`` (default) each 1 Hz cycle generates the
device messages (:mod:`vleo_hil.messages`: gyro, both star trackers, GPS, magnetometer,
wheels, magnetorquer status) from the truth with the noise below and calls the FSW's
own cycle :func:`fsw.gnc.gnc_step` (watchdogs, MEKF, modes, (42), allocation,
unloading, (57)) exactly as the HIL FSW does behind its drivers. With ``fsw="direct"``
the algorithms are chained here:

1. sensor samples from the truth state with the noise of docs/model.md section 1 (Gaussian,
   σ = 3σ-figure / 3, times ``sensors.noise_scale``): star-tracker quaternions of both
   trackers (0.03 deg), gyro rate + first-order Gauss-Markov bias (0.15 deg/s noise,
   0.015 deg/s² drift, τ_b = 600 s), GPS position in ECEF (4.5 m), magnetometer (5 nT),
   wheel encoders (exact momenta);
2. :func:`fsw.nav.filter.nav_step` (EKF at Δt = 1 s) and
   :func:`fsw.nav.filter.derived_outputs` (36)-(37);
3. attitude law (42) (:func:`fsw.control.attitude.attitude_torque`), wheel allocation
   (44)-(46), magnetorquer unloading (47)-(49), and the orbit law (57) on the mean
   elements of the estimate;
4. the truth (:class:`sim_server.truth.TruthModel`, full environment, aero table)
   advances 1 s in steps of ``sensors.truth_dt_s`` under the held commands.

The "direct" chain uses the EKF (``nav_kind``) and no mode logic; "gnc_step" uses the
FSW defaults (MEKF unless ``nav_kind="ekf"``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fsw.control import PRESETS, allocate_wheels, attitude_torque, unloading_dipole
from fsw.control.orbit_law import OrbitLawParams, OrbitLawState, law_elements, voltage_step
from fsw.gnc import gnc_step
from fsw.nav.filter import NavInputs, derived_outputs, init_state, nav_step
from fsw.nav.params import NavParams
from sim_server.dynamics import rigid_body as rb
from sim_server.environment.spaceweather import ScaledSpaceWeather
from sim_server.truth import ActuatorCommands, TruthConfig, build_truth_model
from vleo_hil.devices import (
    M315_SIGMA_T,
    MPU3300_SIGMA_BIAS_DRIFT_radps2,
    MPU3300_SIGMA_RATE_radps,
    OEM719_SIGMA_R_m,
    TWINKLE_SIGMA_rad,
)
from vleo_hil.gnc import orbit, quat

FloatArray = NDArray[np.float64]
DEG = math.pi / 180.0
RPM = 60.0 / (2.0 * math.pi)


@dataclass(frozen=True, slots=True)
class AttitudeRunSettings:
    """Settings of a closed-loop attitude run (see the module docstring)."""

    duration_s: float
    output_dt_s: float = 1.0
    seed: int = 1
    noise_scale: float = 1.0
    truth_dt_s: float = 0.1
    preset: str = "tuned"
    nav_kind: str = "ekf"
    thruster_on: bool = False
    a_target_m: float | None = None
    e_target: float = 0.0
    law: OrbitLawParams | None = None
    unloading: bool = True
    #: "gnc_step": the FSW's whole GNC cycle (fsw.gnc.gnc_step: watchdogs, MEKF/EKF,
    #: modes, (42), allocation, unloading, (57)) fed with device messages generated here;
    #: "direct": the chain nav_step -> (42) -> allocation -> unloading -> (57) called here.
    fsw: str = "gnc_step"
    #: aero model of the truth: the (alpha, beta) table (default) or the flat-plate
    #: placeholder (what the HIL simulator uses today, see hil.compare_hil_campaign).
    use_aero_table: bool = True
    #: further fsw.gnc.GncConfig fields as (name, value) pairs for fsw="gnc_step" (e.g.
    #: ("reference", "wind"), ("k_MT_per_s", 8.7e-3)); the FSW's dipole limit is always
    #: the spacecraft's ``dipole_max_Am2``.
    gnc_options: tuple[tuple[str, Any], ...] = ()
    #: named wing layout of the truth's aero model (sim_server.aero.layouts)
    layout: str = "symmetric"


def _small_rotation(rng: np.random.Generator, sigma_rad: float) -> FloatArray:
    """Quaternion of a random rotation with Gaussian σ per axis [rad]."""
    phi = rng.normal(0.0, sigma_rad, 3) if sigma_rad > 0 else np.zeros(3)
    ang = float(np.linalg.norm(phi))
    if ang == 0.0:
        return quat.IDENTITY.copy()
    return quat.from_axis_angle(phi / ang, ang)


def run_attitude(x0: FloatArray, epoch_utc: datetime, params: Any, s: AttitudeRunSettings,
                 env_settings: dict[str, Any], sw_scale: tuple[float, float] = (1.0, 1.0),
                 progress: Callable[[float], None] | None = None,
                 on_row: Callable[[dict[str, float]], None] | None = None
                 ) -> list[dict[str, float]]:
    """Closed-loop run; returns one row per ``output_dt_s`` with the S1/S2 columns
    (``on_row`` also receives each row as it is made: checkpoints of long runs)."""
    if s.fsw not in ("gnc_step", "direct"):
        raise ValueError(f"campaign.fsw: 'gnc_step' or 'direct', got {s.fsw!r}")
    truth = build_truth_model(params, epoch_utc, x0, duration_s=s.duration_s + 10.0,
                              config=TruthConfig(corotating=env_settings.pop("corotating",
                                                                             True)),
                              use_aero_table=s.use_aero_table, layout=s.layout,
                              **env_settings)
    atm = getattr(truth.env, "atmosphere", None)
    if atm is not None and sw_scale != (1.0, 1.0):
        atm.space_weather = ScaledSpaceWeather(atm.space_weather, *sw_scale)
    rng = np.random.default_rng(s.seed)
    ns = s.noise_scale
    npar = NavParams()
    sig_st = TWINKLE_SIGMA_rad * ns
    sig_g = MPU3300_SIGMA_RATE_radps * ns
    sig_b = MPU3300_SIGMA_BIAS_DRIFT_radps2 * ns
    sig_gps = OEM719_SIGMA_R_m * ns
    sig_mag = M315_SIGMA_T * ns
    bias = rng.normal(0.0, sig_b * math.sqrt(npar.tau_bias_s / 2.0), 3)
    # initial estimate: truth plus one-sigma-scale errors
    xn = np.zeros(16)
    xn[0:3] = x0[0:3] + rng.normal(0, max(sig_gps, 1e-3), 3)
    xn[3:6] = x0[3:6]
    xn[6:10] = quat.normalize(quat.multiply(x0[6:10], _small_rotation(rng, max(sig_st, 1e-6))))
    xn[10:13] = x0[10:13]
    sig0 = np.array([10.0] * 3 + [0.1] * 3 + [0.01] * 3 + [0.01] * 3 + [1e-3] * 3)
    nav = init_state(s.nav_kind, xn, sig0)
    gains = PRESETS[s.preset]
    C_RW = params.C_RW_array
    law_state = OrbitLawState()
    cmds = ActuatorCommands()
    n_cycles = round(s.duration_s)
    every = max(1, round(s.output_dt_s))
    rows: list[dict[str, float]] = []
    tau_cmd = np.zeros(3)
    tau_del = np.zeros(3)  # body torque the wheels deliver (44)-(45), for the EKF
    dip = np.zeros(3)
    voltage = params.voltage_nominal_V
    q_b2s = [np.asarray(q) for q in npar.q_B2S_st]
    gcfg: Any = None
    gstate: Any = None
    gps_ms0 = 0
    if s.fsw == "gnc_step":
        from drivers.devices import gps_ms_at
        from fsw.gnc import GncConfig, initial_state

        gkw: dict[str, Any] = {"epoch_utc": epoch_utc, "gains": gains,
                               "thruster_enabled": bool(s.thruster_on),
                               "dipole_max_Am2": float(params.dipole_max_Am2)}
        if s.nav_kind != "mekf":
            gkw["filter_kind"] = s.nav_kind
        if s.a_target_m is not None:
            gkw["a_target_m"] = float(s.a_target_m)
            gkw["e_target"] = float(s.e_target)
        if s.law is not None:
            gkw["orbit_law"] = s.law
        gkw.update(dict(s.gnc_options))
        gcfg = GncConfig(**gkw)
        gstate = initial_state()
        gps_ms0 = gps_ms_at(epoch_utc)
    for k in range(n_cycles + 1):
        out = truth.output()
        r, v, q, w = out.r_ECI_m, out.v_ECI_mps, out.q_ECI2B, out.omega_BN_B_radps
        h_rw = truth.state[13:17]
        if k % every == 0:
            q_err, w_err = orbit.attitude_error(q, w, r, v)
            ang = 2.0 * math.degrees(math.atan2(np.linalg.norm(q_err[1:]), abs(q_err[0])))
            u = out.u_rel_B_mps
            un = float(np.linalg.norm(u))
            hdot = out.wheel_torque_Nm
            wheel_w = h_rw / params.I_RW_kgm2
            tau_dist = out.tau_aero_B_Nm + out.tau_gg_B_Nm + out.tau_thrust_B_Nm
            row = {
                "t_s": k * 1.0, "q_err_deg": ang,
                "omega_err_dps": math.degrees(float(np.linalg.norm(w_err))),
                "alpha_deg": math.degrees(math.atan2(u[2], u[0])),
                "beta_deg": math.degrees(math.asin(max(-1.0, min(1.0, u[1] / un)))),
            }
            for i in range(4):
                row[f"wheel_rpm_{i + 1}"] = float(out.wheel_speed_rpm[i])
            for i, c in enumerate("xyz"):
                row[f"dipole_Am2_{c}"] = float(out.dipole_B_Am2[i])
            for i, c in enumerate("xyz"):
                row[f"tau_rw_Nm_{c}"] = float(tau_cmd[i])
            row["power_actuators_W"] = float(np.sum(np.abs(hdot * wheel_w)))
            row["tau_dist_Nm"] = float(np.linalg.norm(tau_dist))
            row["tau_aero_Nm"] = float(np.linalg.norm(out.tau_aero_B_Nm))
            for i, c in enumerate("xyz"):  # body-axis components (momentum budgets)
                row[f"tau_aero_B_Nm_{c}"] = float(out.tau_aero_B_Nm[i])
                row[f"tau_mt_B_Nm_{c}"] = float(out.tau_mt_B_Nm[i])
                row[f"tau_gg_B_Nm_{c}"] = float(out.tau_gg_B_Nm[i])
            # total angular momentum (body + wheels) and external torque in ECI axes
            tau_ext_N = quat.rotate(quat.conjugate(q), out.tau_aero_B_Nm + out.tau_mt_B_Nm
                                    + out.tau_gg_B_Nm)
            for i, c in enumerate("xyz"):
                row[f"H_ECI_Nms_{c}"] = float(out.H_ECI_Nms[i])
                row[f"tau_ext_ECI_Nm_{c}"] = float(tau_ext_N[i])
            row["a_mean_km"] = orbit.mean_semi_major_axis(r, v) * 1e-3
            for i, c in enumerate("xyz"):
                row[f"r_ECI_m_{c}"] = float(r[i])
            row["voltage_V"] = voltage
            row["thrust_N"] = float(out.thrust_B_N[0])
            row["drag_N"] = float(-out.drag_B_N[0])
            rows.append(row)
            if on_row is not None:
                on_row(row)
            if progress is not None:
                progress(k * 1.0)
        if k == n_cycles:
            break
        if s.fsw == "gnc_step":
            bias = bias + (-bias / npar.tau_bias_s) + rng.normal(0.0, sig_b, 3)
            inputs = _gnc_inputs(out, h_rw, params, bias, rng, sig_g, sig_st, sig_gps,
                                 sig_mag, gcfg, gps_ms0, k, truth)
            gstate, gcmd, _ = gnc_step(gstate, inputs, out.t_ns, gcfg)
            voltage = gcmd.ppu_voltage_V
            tau_cmd = -C_RW @ np.asarray(gcmd.hdot_Nm)
            cmds = ActuatorCommands(
                wheel_mode=(1, 1, 1, 1), wheel_torque_Nm=gcmd.hdot_Nm,
                dipole_B_Am2=gcmd.dipole_B_Am2, thruster_voltage_V=voltage,
                thruster_enable=gcmd.ppu_enable)
            truth.advance(1.0, s.truth_dt_s, cmds)
            continue
        if k > 0:
            # -------- sensors at t_k (docs/model.md section 1); the filter predicts t_k-1 -> t_k
            bias = bias + (-bias / npar.tau_bias_s) + rng.normal(0.0, sig_b, 3)
            gyro = w + bias + rng.normal(0.0, sig_g, 3)
            # (8): q_ECI2S = q_ECI2B ∘ q_B2S, perturbed by a small rotation
            st_meas = tuple(quat.normalize(quat.multiply(quat.multiply(q, qb),
                                                         _small_rotation(rng, sig_st)))
                            for qb in q_b2s)
            C_ef = truth.env.time.C_ECI2ECEF(out.t_ns)  # type: ignore[attr-defined]
            gps = C_ef @ r + rng.normal(0.0, sig_gps, 3)
            # -------- navigation (19)-(33)
            nav, _ = nav_step(nav, NavInputs(omega_B_radps=gyro, q_ECI2S_st=st_meas,
                                             r_ECEF_gps_m=gps, C_ECI2ECEF=C_ef,
                                             tau_B_Nm=tau_del), npar)
        B_meas = out.B_B_T + rng.normal(0.0, sig_mag, 3)
        d = derived_outputs(nav.x, npar)
        # -------- attitude control (42), allocation (44)-(46), unloading (47)-(49)
        tau_cmd = attitude_torque(d.q_VNB2B, d.omega_BV_B_radps, nav.x[10:13], h_rw, gains,
                                  C_RW)
        alloc = allocate_wheels(tau_cmd, h_RW_Nms=h_rw, C=C_RW,
                                tau_max_Nm=params.wheel_torque_max_Nm,
                                h_max_Nms=params.wheel_h_max_Nms)
        # total actuator torque (50) without the magnetorquer: −C ḣ − ω × C h
        tau_del = alloc.tau_B_Nm - np.cross(nav.x[10:13], C_RW @ h_rw)
        dip = unloading_dipole(B_meas, h_rw, m_max_Am2=params.dipole_max_Am2, C=C_RW) \
            if s.unloading else np.zeros(3)
        # -------- orbit control (57)
        if s.thruster_on and s.law is not None and s.a_target_m is not None:
            law_state, vc = voltage_step(law_state, *law_elements(d, s.law), s.a_target_m,
                                         s.e_target, 1.0, s.law)
            voltage = vc.voltage_V
        hd = alloc.hdot_Nm
        cmds = ActuatorCommands(
            wheel_mode=(1, 1, 1, 1),
            wheel_torque_Nm=(float(hd[0]), float(hd[1]), float(hd[2]), float(hd[3])),
            dipole_B_Am2=(float(dip[0]), float(dip[1]), float(dip[2])),
            thruster_voltage_V=voltage, thruster_enable=s.thruster_on)
        truth.advance(1.0, s.truth_dt_s, cmds)
    return rows


def _gnc_inputs(out: Any, h_rw: FloatArray, params: Any, bias: FloatArray,
                rng: np.random.Generator, sig_g: float, sig_st: float, sig_gps: float,
                sig_mag: float, gcfg: Any, gps_ms0: int, k: int, truth: Any) -> Any:
    """Device messages of one cycle from the truth (noise of docs/model.md section 1)."""
    from fsw.gnc import GncInputs
    from vleo_hil.messages import (
        GpsSample,
        GyroSample,
        MagnetometerSample,
        MagnetorquerStatus,
        StarTrackerSample,
        WheelSample,
    )

    t = out.t_ns
    q = out.q_ECI2B
    w = out.omega_BN_B_radps + bias + rng.normal(0.0, sig_g, 3)
    stars = []
    for sid, mount in zip(gcfg.star_ids, gcfg.nav.q_B2S_st, strict=True):
        z = quat.normalize(quat.multiply(quat.multiply(q, np.asarray(mount)),
                                         _small_rotation(rng, sig_st)))  # (8)
        stars.append(StarTrackerSample(t, sid, _t4(z), True, 12))
    C = truth.env.time.C_ECI2ECEF(t)
    r_ef = C @ out.r_ECI_m + rng.normal(0.0, sig_gps, 3)
    v_ef = C @ out.v_ECI_mps - np.cross([0.0, 0.0, 7.292115e-5], C @ out.r_ECI_m)
    gms = gps_ms0 + t // 1_000_000
    gps = GpsSample(t, _t3(r_ef), _t3(v_ef), gms // 604_800_000, gms % 604_800_000, True,
                    sig_gps)
    B_S = quat.rotate(np.asarray(gcfg.mag_q_B2S), out.B_B_T)  # sensor frame
    mag = MagnetometerSample(t, _t3(np.asarray(B_S) + rng.normal(0.0, sig_mag, 3)), 20.0, 0)
    wheels = tuple(WheelSample(t, i + 1, float(out.wheel_speed_rpm[i]),
                               float(out.wheel_torque_Nm[i]), 0.0, 0) for i in range(4))
    return GncInputs(gyro=GyroSample(t, _t3(w), 20.0, k), star=tuple(stars), mag=mag,
                     gps=gps, wheels=wheels,
                     magnetorquer=MagnetorquerStatus(t, _t3(out.dipole_B_Am2), 0))


def _t3(a: Any) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


def _t4(a: Any) -> tuple[float, float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]), float(a[3]))


def initial_state(r: FloatArray, v: FloatArray, attitude0: str) -> FloatArray:
    """17-element truth state: attitude aligned with ECI ("eci") or VNB ("vnb"), at rest
    relative to that frame, wheels at 0 rpm."""
    if attitude0 == "eci":
        return rb.make_state(r, v)
    q = orbit.q_ECI2VNB(r, v)
    w_vn = orbit.omega_VN_ECI(r, v)
    return rb.make_state(r, v, q, quat.to_dcm(q) @ w_vn)


def attitude_figures(rows: list[dict[str, float]], threshold_deg: float,
                     wheel_max_rpm: float) -> dict[str, Any]:
    """settling_time_s (q error below the threshold for good), first_below_threshold_s,
    pointing_rms_deg after settling, mean disturbance torque, mean actuator power,
    maximum wheel speed and the wheel saturation flag (|Ω| ≥ 99 % of the limit)."""
    t = np.array([r["t_s"] for r in rows])
    qe = np.array([r["q_err_deg"] for r in rows])
    above = np.nonzero(qe > threshold_deg)[0]
    if above.size == 0:
        i0 = 0
    elif above[-1] == len(qe) - 1:
        i0 = -1
    else:
        i0 = int(above[-1]) + 1
    wmax = max(max(abs(r[f"wheel_rpm_{i}"]) for i in range(1, 5)) for r in rows)
    below = np.nonzero(qe <= threshold_deg)[0]
    out: dict[str, Any] = {
        "settling_time_s": float(t[i0]) if i0 >= 0 else None,
        "first_below_threshold_s": float(t[below[0]]) if below.size else None,
        "pointing_rms_deg": float(np.sqrt(np.mean(qe[i0:] ** 2))) if i0 >= 0 else None,
        "mean_disturbance_torque_Nm": float(np.mean([r["tau_dist_Nm"] for r in rows])),
        "mean_actuator_power_W": float(np.mean([r["power_actuators_W"] for r in rows])),
        "max_wheel_rpm": float(wmax),
        "wheel_saturation": bool(wmax >= 0.99 * wheel_max_rpm),
        "final_q_err_deg": float(qe[-1]),
    }
    return out
