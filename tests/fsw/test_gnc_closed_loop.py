"""In-process closed loop: sim_server's TruthModel (fast fidelity: J2, analytic Sun, IGRF,
NRLMSISE aero and torques) -> sensors made here with the docs/model.md noise figures ->
fsw.gnc.gnc_step -> actuator commands -> TruthModel. Tests may import sim_server; fsw/ may
not. Scenario S1: ECI-aligned start at rest, wheels at 0 rpm."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.stats import chi2

from drivers.codecs.gsw600 import TORQUE_LSB_NM
from fsw.control.actuators import H_MAX_WHEEL_Nms
from fsw.control.reference import reference_error, reference_frame
from fsw.gnc import (
    GncCommands,
    GncConfig,
    GncInputs,
    GncState,
    GncTelemetry,
    Telecommand,
    gnc_step,
)
from fsw.nav import NavParams, error_covariance
from fsw.nav import models as nm
from fsw.safe_mode import SafeParams
from sim_server.aero import AeroTable
from sim_server.dynamics.flat_plate import _DEFAULT_PLATES, FlatPlateAero
from sim_server.params import SpacecraftParams
from sim_server.server import make_environment, reference_initial_state
from sim_server.truth import ActuatorCommands, TruthModel
from vleo_hil.gnc import frames, orbit, quat
from vleo_hil.harness import load_harness
from vleo_hil.messages import (
    GpsSample,
    GyroSample,
    MagnetometerSample,
    MagnetorquerStatus,
    Mode,
    StarTrackerSample,
    SunSensorSample,
    WheelSample,
)

FloatArray = NDArray[np.float64]
NS = 1_000_000_000
DEG = math.pi / 180


def _exp(phi: FloatArray) -> FloatArray:
    n = float(np.linalg.norm(phi))
    return quat.from_axis_angle(phi, n) if n > 0 else quat.IDENTITY.copy()


#: magnetometer white noise per axis [T] (docs/model.md section 1: M315, 5e-9 T 3σ)
SIGMA_MAG_T = 5e-9 / 3


@dataclass
class Faults:
    """Sensor/actuator outages as [start, end) in seconds."""

    star_off: tuple[float, float] | None = None
    gps_off: tuple[float, float] | None = None
    wheel_dead: int | None = None  # wheel id silent (and not driven) from t = 0
    wheel_dead_from_s: float = 0.0
    #: wheel id whose bearing seizes at ``wheel_stuck_from_s``: it keeps reporting, but
    #: its speed is driven to 0 and it no longer follows torque commands
    wheel_stuck: int | None = None
    wheel_stuck_from_s: float = 0.0
    gyro_off_from_s: float | None = None
    #: star-tracker samples taken one control cycle before the GNC step (stamped so)
    star_lag: bool = False
    #: trackers (ids) that report invalid for the whole run
    star_ids_off: tuple[int, ...] = ()
    #: (wheel id, t): that wheel's sample at t reports 2000 rpm more than the truth (a
    #: corrupted speed that passes the frame checks); the wheel itself is unaffected
    wheel_glitch: tuple[int, float] | None = None
    #: (wheel id, start, end): the wheel is silent (no samples) in [start, end) but keeps
    #: executing its last torque command (a bus outage)
    wheel_gap: tuple[int, float, float] | None = None
    #: (axis 0-2, t): that magnetorquer rod is open from t on (it produces no dipole, and
    #: the status reports the dipole produced)
    mtq_axis_off: tuple[int, float] | None = None


@dataclass
class Run:
    tm: list[GncTelemetry] = field(default_factory=list)
    cmds: list[GncCommands] = field(default_factory=list)
    truth_err_deg: list[float] = field(default_factory=list)
    #: truth error to the configured reference (VNB or wind-aligned) [deg]
    truth_ref_err_deg: list[float] = field(default_factory=list)
    att_est_err_rad: list[FloatArray] = field(default_factory=list)
    pos_err_m: list[FloatArray] = field(default_factory=list)
    nees: list[float] = field(default_factory=list)
    #: per-block NEES (δr, δv, δθ, δω, δb) with the block's own covariance
    nees_blocks: list[FloatArray] = field(default_factory=list)
    h_max: float = 0.0
    state: GncState | None = None
    #: every GNC event (cycle, text), also of the cycles not recorded (record_every)
    events: list[tuple[int, str]] = field(default_factory=list)
    #: time of each recorded cycle [s]
    truth_t_s: list[float] = field(default_factory=list)
    #: true angle between the wings' normal −y_B and the Sun at each recorded cycle [deg]
    sun_angle_deg: list[float] = field(default_factory=list)


def closed_loop(duration_s: int, faults: Faults | None = None, seed: int = 7,
                ground: dict[int, list[Telecommand]] | None = None,
                config_overrides: dict[str, object] | None = None,
                wings: bool = True, dipole_max_Am2: float = 0.3,
                fidelity: str = "fast", aero_table: bool = False,
                layout: str = "symmetric", record_every: int = 1) -> Run:
    faults = faults or Faults()
    harness = load_harness()
    cfg = GncConfig.from_harness(harness, **(config_overrides or {}))
    p = cfg.nav
    rng = np.random.default_rng(seed)
    params = SpacecraftParams(dipole_max_Am2=dipole_max_Am2)
    env = make_environment(harness, fidelity, float(duration_s) + 10.0)
    # layout: the named wing layout (sim_server.aero.layouts): "symmetric" (default, the
    # wings' pitch torques cancel in VNB) or "wings_up" (both above +z_B: a steady pitch
    # torque that saturates the wheels within the first hour, docs/fsw.md);
    # wings=False: the body plates only
    aero = FlatPlateAero(params.Cd_flat, layout=layout) if wings else FlatPlateAero(
        params.Cd_flat, plates=tuple(p_ for p_ in _DEFAULT_PLATES if p_[2] == (0.0, 0.0, 0.0)))
    if aero_table:  # the simulator's panel-method table, as in HIL
        aero = AeroTable.load(layout=layout)
    truth = TruthModel(params, env, aero=aero, x0=reference_initial_state(params))
    ts = frames.TimeScales(harness.epoch_utc)
    star_mounts = {i: np.asarray(q) for i, q in zip(cfg.star_ids, p.q_B2S_st, strict=True)}
    sun_mounts = {i: np.asarray(q) for i, q in cfg.sun_q_B2S}
    bias = rng.normal(size=3) * 1e-3
    state = GncState()
    cmds: GncCommands | None = None
    run = Run()
    prev: tuple[FloatArray, int] | None = None
    held_torque = 0.0
    for k in range(duration_s + 1):
        t_ns = k * NS
        t = float(k)
        out = truth.output()
        q, w, r, v = out.q_ECI2B, out.omega_BN_B_radps, out.r_ECI_m, out.v_ECI_mps
        # ---- sensors (docs/model.md section 1 noise; sample time = now)
        bias = (1 - 1 / p.tau_bias_s) * bias + rng.normal(size=3) * p.sigma_bias_drift
        gyro = GyroSample(t_ns=t_ns, omega_B_radps=tuple(w + bias + rng.normal(size=3)
                                                           * p.sigma_gyro_radps),
                          temperature_C=20.0, counter=k)
        star_on = not (faults.star_off and faults.star_off[0] <= t < faults.star_off[1])
        stars = []
        q_st, t_st = (prev[0], prev[1]) if faults.star_lag and prev is not None else (q, t_ns)
        prev = (q.copy(), t_ns)
        for i, m in star_mounts.items():
            qs = quat.multiply(quat.multiply(q_st, m),
                               _exp(rng.normal(size=3) * p.sigma_st_rad))
            on_i = star_on and i not in faults.star_ids_off
            stars.append(StarTrackerSample(t_ns=t_st, tracker_id=i, q_ECI2S=tuple(qs),
                                           valid=on_i, star_count=12 if on_i else 0))
        s_N = out.r_sun_ECI_m - r
        s_N = s_N / np.linalg.norm(s_N)
        s_B = quat.rotate(q, s_N)
        suns = []
        for i, m in sun_mounts.items():
            s_S = quat.rotate(m, s_B)
            ok = s_S[2] > math.cos(60 * DEG) and out.eclipse_factor > 0.5
            s_S = s_S + rng.normal(size=3) * p.sigma_ss_rad
            s_S = s_S / np.linalg.norm(s_S)
            suns.append(SunSensorSample(t_ns=t_ns, sensor_id=i, sun_S=tuple(s_S), valid=bool(ok)))
        mag = MagnetometerSample(t_ns=t_ns,
                                 B_S_T=tuple(out.B_B_T + rng.normal(size=3) * SIGMA_MAG_T),
                                 temperature_C=20.0, status=0)
        C = ts.C_ECI2ECEF(t_ns)
        gps = None
        if not (faults.gps_off and faults.gps_off[0] <= t < faults.gps_off[1]):
            r_E = C @ r + rng.normal(size=3) * p.sigma_gps_m
            v_E = frames.v_ECI_to_ECEF(r, v, C) + rng.normal(size=3) * 0.03
            gps = GpsSample(t_ns=t_ns, r_ECEF_m=tuple(r_E), v_ECEF_mps=tuple(v_E), gps_week=0,
                            gps_ms=0, valid=True, sigma_r_m=p.sigma_gps_m)
        glitch = [2000.0 if faults.wheel_glitch == (i + 1, t) else 0.0 for i in range(4)]
        gap = faults.wheel_gap
        wheels = tuple(WheelSample(t_ns=t_ns, wheel_id=i + 1,
                                   speed_rpm=float(out.wheel_speed_rpm[i]) + glitch[i],
                                   torque_Nm=0.0, current_A=0.0, status=0)
                       for i in range(4)
                       if not (faults.wheel_dead == i + 1 and t >= faults.wheel_dead_from_s)
                       and not (gap is not None and gap[0] == i + 1 and gap[1] <= t < gap[2]))
        mtq = MagnetorquerStatus(t_ns=t_ns, dipole_B_Am2=tuple(out.dipole_B_Am2), status=0)
        gyro_in: GyroSample | None = gyro
        if faults.gyro_off_from_s is not None and t >= faults.gyro_off_from_s:
            gyro_in = None
        inputs = GncInputs(gyro=gyro_in, star=tuple(stars), sun=tuple(suns), mag=mag, gps=gps,
                           wheels=wheels, magnetorquer=mtq)
        state, cmds, tm = gnc_step(state, inputs, t_ns, cfg, (ground or {}).get(k, []))
        run.events.extend((k, e) for e in tm.events)
        run.h_max = max(run.h_max, float(np.max(np.abs(out.wheel_speed_rpm))) * 3e-5
                        * 2 * math.pi / 60)
        if k % record_every == 0:
            _record(run, tm, cmds, state, cfg, p, q, w, r, v, bias)
            run.sun_angle_deg.append(math.degrees(math.acos(max(-1.0, min(1.0, -s_B[1])))))
        # ---- actuators (a dead wheel is not driven: idle)
        modes_w = [1, 1, 1, 1]
        # each wheel receives its set-point at the GSW-600 interface's resolution
        torques = [round(t / TORQUE_LSB_NM) * TORQUE_LSB_NM for t in cmds.hdot_Nm]
        if faults.wheel_dead is not None and t >= faults.wheel_dead_from_s:
            modes_w[faults.wheel_dead - 1] = 0
            torques[faults.wheel_dead - 1] = 0.0
        if gap is not None and gap[1] <= t < gap[2]:
            torques[gap[0] - 1] = held_torque  # no command reaches it: the last one holds
        elif gap is not None:
            held_torque = torques[gap[0] - 1]
        speeds = [0.0, 0.0, 0.0, 0.0]
        dipole_cmd = cmds.dipole_B_Am2
        if faults.mtq_axis_off is not None and t >= faults.mtq_axis_off[1]:
            d_l = list(dipole_cmd)
            d_l[faults.mtq_axis_off[0]] = 0.0
            dipole_cmd = (d_l[0], d_l[1], d_l[2])
        if faults.wheel_stuck is not None and t >= faults.wheel_stuck_from_s:
            modes_w[faults.wheel_stuck - 1] = 2  # speed mode at 0 rpm: the seized bearing
        truth.step(1.0, ActuatorCommands(
            wheel_mode=(modes_w[0], modes_w[1], modes_w[2], modes_w[3]),
            wheel_torque_Nm=(torques[0], torques[1], torques[2], torques[3]),
            wheel_speed_rpm=(speeds[0], speeds[1], speeds[2], speeds[3]),
            dipole_B_Am2=dipole_cmd, thruster_voltage_V=cmds.ppu_voltage_V,
            thruster_enable=cmds.ppu_enable))
    run.state = state
    return run


def _record(run: Run, tm: GncTelemetry, cmds: GncCommands, state: GncState, cfg: GncConfig,
            p: NavParams, q: FloatArray, w: FloatArray, r: FloatArray, v: FloatArray,
            bias: FloatArray) -> None:
    """Keep one cycle's telemetry, commands and truth comparison."""
    run.tm.append(tm)
    run.cmds.append(cmds)
    run.truth_t_s.append(tm.t_ns / NS)
    # ---- truth comparison
    q_err, _ = orbit.attitude_error(q, w, r, v)
    run.truth_err_deg.append(math.degrees(quat.angle_rad(q_err)))
    q_R, w_R = reference_frame(cfg.reference, r, v, nm.accel_gravity(r, p))
    run.truth_ref_err_deg.append(math.degrees(quat.angle_rad(
        reference_error(q, w, q_R, w_R)[0])))
    if state.nav is not None:
        x = state.nav.x
        dq = quat.multiply(quat.conjugate(x[nm.IQ]), q)  # true = est ∘ dq
        dth = 2 * dq[1:4] * (1 if dq[0] >= 0 else -1)
        e = np.concatenate((r - x[nm.IR], v - x[nm.IV], dth, w - x[nm.IW],
                            bias - x[nm.IB]))
        P = error_covariance(state.nav)[:15, :15]  # the common error state
        run.nees.append(float(e @ np.linalg.solve(P, e)))
        run.nees_blocks.append(np.array([
            float(e[i:i + 3] @ np.linalg.solve(P[i:i + 3, i:i + 3], e[i:i + 3]))
            for i in range(0, 15, 3)]))
        run.att_est_err_rad.append(dth)
        run.pos_err_m.append(e[0:3])
    else:
        run.nees.append(math.nan)
        run.nees_blocks.append(np.full(5, math.nan))
        run.att_est_err_rad.append(np.full(3, math.nan))
        run.pos_err_m.append(np.full(3, math.nan))


def _tc(name: str, **args: float) -> Telecommand:
    return Telecommand(name, args)


def run_state_integral(tm: GncTelemetry) -> float:
    return tm.orbit_integral_ms


def settle_time(err_deg: list[float], tol_deg: float) -> int:
    e = np.asarray(err_deg)
    above = np.nonzero(e > tol_deg)[0]
    return int(above[-1]) + 1 if above.size else 0


def test_s1_acquires_vnb_and_holds() -> None:
    """S1: ECI-aligned start, wheels at rest -> ACQUIRE -> NOMINAL, then holds VNB."""
    run = closed_loop(600)
    e = np.asarray(run.truth_err_deg)
    modes = [tm.mode for tm in run.tm]
    t_nominal = modes.index(Mode.NOMINAL)
    settle = settle_time(run.truth_err_deg, 0.5)
    rms = float(np.sqrt(np.mean(e[settle:] ** 2)))
    att = np.degrees(np.asarray(run.att_est_err_rad[10:]))
    print(f"S1 in-process: initial error {e[0]:.1f} deg, NOMINAL at {t_nominal} s, settled "
          f"to 0.5 deg at {settle} s, rms after {rms:.3f} deg, estimate error rms per axis "
          f"{np.sqrt(np.mean(att**2, axis=0))} deg, peak |h| {run.h_max:.4f} N m s, "
          f"final h {run.tm[-1].h_RW_Nms}, final dipole {run.tm[-1].dipole_B_Am2}")
    assert modes[0] == Mode.ACQUIRE
    assert e[0] > 30
    assert settle < 300
    assert rms < 0.3
    assert modes[-1] == Mode.NOMINAL and t_nominal < 300
    assert run.h_max < H_MAX_WHEEL_Nms
    # attitude estimate well inside the star-tracker accuracy (0.01 deg 1σ per axis)
    assert float(np.sqrt(np.mean(att**2))) < 0.01


def _rms(a: NDArray[np.float64]) -> float:
    return float(np.sqrt(np.nanmean(np.square(a))))


@pytest.mark.parametrize("law", ["slew", "pd"])
def test_s1_paper_gains_slew_bounds_the_wheels(law: str) -> None:
    """The ACQUIRE law through gnc_step (fsw/control/slew.py): with the paper gains, (42)
    in ACQUIRE (``acquire_law="pd"``) takes a wheel to its limit in the S1 slew; the
    rate-bounded slew keeps every wheel below 0.6 of it (plus the orbit rate's momentum and
    the command lag) and acquires VNB."""
    from fsw.control.attitude import PAPER

    run = closed_loop(300, config_overrides={"gains": PAPER, "acquire_law": law})
    modes = [tm.mode for tm in run.tm]
    frac = run.h_max / H_MAX_WHEEL_Nms
    print(f"S1 paper gains, ACQUIRE {law}: peak |h| {frac:.3f} of the limit, final error "
          f"{run.truth_err_deg[-1]:.2f} deg, NOMINAL at "
          f"{modes.index(Mode.NOMINAL) if Mode.NOMINAL in modes else None} s")
    if law == "pd":
        assert frac > 0.95
    else:
        assert frac < 0.65
        assert Mode.NOMINAL in modes and modes.index(Mode.NOMINAL) < 200
        assert run.truth_err_deg[-1] < 1.0


def test_star_trackers_lost_falls_back_to_sun_sensors_and_recovers() -> None:
    run = closed_loop(700, Faults(star_off=(300.0, 500.0)))
    src = [tm.attitude_source for tm in run.tm]
    est = np.degrees(np.linalg.norm(np.asarray(run.att_est_err_rad), axis=1))
    before, during, after = est[250:300], est[320:500], est[560:700]
    e = np.asarray(run.truth_err_deg)
    print(f"star trackers off 300-500 s: estimate error rms before {_rms(before):.4f} deg, "
          f"during {_rms(during):.3f} deg (max {during.max():.3f}), after {_rms(after):.4f} "
          f"deg; pointing rms during {_rms(e[320:500]):.3f} deg; modes during "
          f"{sorted({tm.mode.name for tm in run.tm[300:500]})}")
    assert all(s == "sun" for s in src[301:500])
    assert src[600] == "star_tracker"
    # total angle (3 axes); σ_st = 0.01 deg per axis is 0.017 deg in total
    assert _rms(before) < 0.015
    assert 0.05 < _rms(during) < 2.0  # the expected accuracy loss (σ_ss = 0.67 deg)
    assert _rms(after) < 0.015
    assert all(tm.mode != Mode.SAFE for tm in run.tm[300:700])


def test_separated_trackers_each_alone_and_both() -> None:
    """The harness mountings are separated (69° between boresights); the FSW undoes each
    one: with either tracker alone the attitude estimate stays inside σ_st, and with both
    (two independent samples per cycle) the estimate error is smaller."""
    q1, q2 = (np.asarray(q) for q in GncConfig.from_harness(load_harness()).nav.q_B2S_st)
    z = np.array([0.0, 0.0, 1.0])
    b1, b2 = quat.rotate(quat.conjugate(q1), z), quat.rotate(quat.conjugate(q2), z)
    assert math.degrees(math.acos(float(b1 @ b2))) == pytest.approx(69.05, abs=0.1)
    est = {}
    for off in ((), (1,), (2,)):
        run = closed_loop(450, Faults(star_ids_off=off))
        att = np.degrees(np.linalg.norm(np.asarray(run.att_est_err_rad[250:]), axis=1))
        est[off] = _rms(att)
        assert all(tm.attitude_source == "star_tracker" for tm in run.tm[1:])
        assert settle_time(run.truth_err_deg, 0.5) < 300
    print(f"estimate error rms (total angle): both {est[()]:.4f} deg, tracker 2 only "
          f"{est[(1,)]:.4f} deg, tracker 1 only {est[(2,)]:.4f} deg")
    assert est[(1,)] < 0.02 and est[(2,)] < 0.02
    assert est[()] < 0.9 * min(est[(1,)], est[(2,)])


def test_one_failed_wheel_three_wheels_hold_vnb() -> None:
    run = closed_loop(600, Faults(wheel_dead=3))
    e = np.asarray(run.truth_err_deg)
    tm = run.tm[-1]
    settle = settle_time(run.truth_err_deg, 0.5)
    print(f"wheel 3 failed: NOMINAL at {[t.mode for t in run.tm].index(Mode.NOMINAL)} s, "
          f"settled to 0.5 deg at {settle} s, rms after {_rms(e[settle:]):.3f} deg, "
          f"h {tm.h_RW_Nms}")
    assert tm.wheels_failed == (False, False, True, False)
    assert tm.mode == Mode.NOMINAL
    assert settle < 400 and _rms(e[settle:]) < 0.3


def test_seized_wheel_is_failed_by_the_tracking_check_and_three_wheels_hold() -> None:
    """Wheel 2 seizes in NOMINAL: it keeps answering (no watchdog), but its momentum no
    longer follows the commanded ḣ; the tracking check fails it at the momentum dump and
    the other three hold VNB. In the nominal part no wheel is failed (no false alarm).

    The premise is a loaded wheel: with ``wings_up`` the wings' torque has spun wheel 2 up
    by 400 s, so the seizure dumps that momentum at once. On the symmetric platform the
    wheels are near rest at 400 s and the seized wheel is only seen when the commanded
    momentum change accumulates (426 s, see the test below)."""
    run = closed_loop(700, Faults(wheel_stuck=2, wheel_stuck_from_s=400.0), layout="wings_up")
    failed_at = [i for i, t in enumerate(run.tm) if t.wheels_failed[1]]
    assert failed_at and 400 <= failed_at[0] <= 402, failed_at[:3]
    # the dumped momentum goes into the filter's torque input: no filter reset, no SAFE
    assert all(t.mode == Mode.NOMINAL for t in run.tm[380:])
    assert not any(any(t.wheels_failed) for t in run.tm[:400])
    events = [e for t in run.tm for e in t.events if "not following" in e]
    assert len(events) == 1 and events[0].startswith("wheel2 failed")
    tm = run.tm[-1]
    assert tm.wheels_failed == (False, True, False, False) and tm.mode == Mode.NOMINAL
    e = np.asarray(run.truth_err_deg)
    assert float(np.max(e[450:])) < 1.0 and _rms(e[500:]) < 0.3


def test_seized_wheel_on_the_symmetric_platform_is_failed_once_its_command_builds() -> None:
    """The same seizure on the default (symmetric) platform: wheel 2 is near rest at 400 s,
    so there is no momentum dump to see; the check fails the wheel once the commanded
    momentum change it does not follow exceeds the tolerance (2e-6 N m s plus 10 % of the
    command) in 3 cycles in a row: measured at 426 s; bound 60 s after the seizure. No
    false alarm before, and the three others hold VNB."""
    run = closed_loop(700, Faults(wheel_stuck=2, wheel_stuck_from_s=400.0))
    failed_at = [i for i, t in enumerate(run.tm) if t.wheels_failed[1]]
    print(f"symmetric: wheel 2 failed at {failed_at[:1]} s")
    assert failed_at and 400 < failed_at[0] <= 460, failed_at[:3]
    assert not any(any(t.wheels_failed) for t in run.tm[:400])
    assert all(t.mode == Mode.NOMINAL for t in run.tm[380:])
    e = np.asarray(run.truth_err_deg)
    assert float(np.max(e[380:])) < 1.0 and _rms(e[500:]) < 0.3


def test_corrupted_wheel_sample_and_wheel_gap_do_not_fail_the_wheel() -> None:
    """A wheel speed 2000 rpm off for one sample (a flipped bit that passes the frame
    checks) and a wheel silent for 20 s while it keeps spinning (a bus outage) are not
    a failing wheel: the gyro sees no body-rate jump behind the first, and the check
    does not compare across the second's gap. (The seized wheel above, whose momentum
    jump the gyro does see, is still failed at once.)"""
    run = closed_loop(700, Faults(wheel_glitch=(3, 400.0), wheel_gap=(4, 500.0, 520.0)))
    assert run.state is not None and run.state.wheels_latched == ()
    assert not any("not following" in e for t in run.tm for e in t.events)
    rejected = [(i, e) for i, t in enumerate(run.tm) for e in t.events if "rejected" in e]
    assert [i for i, _ in rejected] == [400] and rejected[0][1].startswith("wheel3 sample")
    # the gap is the watchdog's: failed while silent, back afterwards, loop in NOMINAL
    assert any(t.wheels_failed[3] for t in run.tm[505:520])
    assert not any(t.wheels_failed[3] for t in run.tm[530:])
    assert all(t.mode == Mode.NOMINAL for t in run.tm[380:])
    e = np.asarray(run.truth_err_deg)
    assert float(np.max(e[380:])) < 0.5


def test_open_magnetorquer_rod_is_failed_and_its_dipole_no_longer_counted() -> None:
    """The x rod opens at 400 s (the status reports the dipole produced): the tracking
    check fails the axis within a few cycles, later commands leave it at zero, and the
    hold is unaffected. No axis is failed before (no false alarm in the slews).

    The premise is an x rod in use (> 0.05 A m² before 400 s): with ``wings_up`` the
    unloading of the wings' torque keeps it busy; on the symmetric platform the unloading
    dipole at 400 s is below the check's tolerance (nothing to detect)."""
    run = closed_loop(700, Faults(mtq_axis_off=(0, 400.0)), layout="wings_up")
    events = [(i, e) for i, t in enumerate(run.tm) for e in t.events if e.startswith("mtq axis")]
    assert len(events) == 1 and events[0][1].startswith("mtq axis x failed"), events
    assert 400 < events[0][0] <= 410, events
    assert run.state is not None and run.state.mtq_axes_failed == (True, False, False)
    assert all(c.dipole_B_Am2[0] == 0.0 for c in run.cmds[events[0][0]:])
    assert any(abs(c.dipole_B_Am2[0]) > 0.05 for c in run.cmds[300:400])  # it was in use
    assert all(t.mode == Mode.NOMINAL for t in run.tm[380:])
    e = np.asarray(run.truth_err_deg)
    assert float(np.max(e[380:])) < 0.5


def test_gps_outage_10_min_orbit_control_holds_and_recovers() -> None:
    ground = {150: [_tc("THRUSTER_ENABLE", enable=1)]}
    run = closed_loop(1100, Faults(gps_off=(300.0, 900.0)), ground=ground)
    pos = np.linalg.norm(np.asarray(run.pos_err_m), axis=1)
    volt = np.array([tm.voltage_V for tm in run.tm])
    integ = np.array([run_state_integral(tm) for tm in run.tm])
    print(f"GPS off 300-900 s: position error before {pos[290]:.2f} m, at the end of the "
          f"outage {pos[899]:.1f} m, 100 s after {pos[1000]:.2f} m; voltage "
          f"{volt[299]:.0f} -> {volt[899]:.0f} V (range during {volt[300:900].min():.0f}-"
          f"{volt[300:900].max():.0f}); used GPS during outage "
          f"{sum(tm.used[3] for tm in run.tm[300:900])}")
    assert run.tm[-1].mode == Mode.NOMINAL and run.tm[-1].thruster_enabled
    assert not any(tm.used[3] for tm in run.tm[301:900])
    assert all(tm.nav_valid for tm in run.tm[300:900])
    assert pos[899] < 2000.0  # propagated estimate held through the outage
    assert pos[1000] < 10.0  # and corrected when GPS returns
    assert np.all((volt >= 1000.0) & (volt <= 3000.0))
    # integral of (57) held once GPS is older than gps_stale_s (5 s)
    assert np.all(integ[306:900] == integ[306])
    assert integ[1099] != integ[901]


def _nees_check(run: Run, label: str, full_fidelity: bool = False) -> None:
    """NEES time-averaged over 60-s samples after a 10-min transient (close to independent
    samples), against the two-sided 95 % bounds χ²(k N)/N of the 15-dof error state
    common to every filter configuration (the MEKF's disturbance state is left out).

    At full fidelity (the unmodelled EGM2008 gravity σ_a is sized for) the full state and
    every 3-dof block must lie inside their bounds. At fast fidelity the J2 truth leaves
    only drag, so the velocity block is conservative; there the attitude, position and
    rate blocks must lie inside and the full state must not be optimistic
    (docs/fsw_algorithms.md 2.2)."""
    n = np.asarray(run.nees)
    idx = np.arange(600, len(n), 60)
    N = len(idx)
    mean = float(np.mean(n[idx]))
    blocks = np.mean(np.asarray(run.nees_blocks)[idx], axis=0)

    def bounds(k: int) -> tuple[float, float]:
        return float(chi2.ppf(0.025, k * N)) / N, float(chi2.ppf(0.975, k * N)) / N

    lo, hi = bounds(15)
    lo3, hi3 = bounds(3)
    att = np.degrees(np.asarray(run.att_est_err_rad[600:]))
    pos = np.asarray(run.pos_err_m[600:])
    att_rms = np.sqrt(np.mean(att**2, axis=0))
    pos_rms = np.sqrt(np.mean(pos**2, axis=0))
    print(f"{label}: NEES {mean:.2f} over {N} samples, 95 % [{lo:.2f}, {hi:.2f}]; blocks "
          f"r/v/att/omega/bias {np.round(blocks, 2)}, 3-dof 95 % [{lo3:.2f}, {hi3:.2f}]; "
          f"attitude error rms per axis {att_rms} deg; position error rms per axis "
          f"{pos_rms} m, max {np.abs(pos).max():.2f} m")
    assert mean < hi
    assert lo3 < blocks[0] < hi3 and lo3 < blocks[2] < hi3 and lo3 < blocks[3] < hi3
    if full_fidelity:
        assert lo < mean
        assert np.all((lo3 < blocks) & (blocks < hi3))
    assert np.all(att_rms < 0.01 / 1.5)  # well inside σ_st = 0.01 deg per axis
    assert np.all(pos_rms < 1.5 / 3)  # inside σ_gps = 1.5 m per axis
    assert np.abs(pos).max() < 3 * 1.5


def test_ekf_consistency_20_min() -> None:
    """Default-suite variant: 20 min, full flat-plate aero (wings included)."""
    _nees_check(closed_loop(1200), "MEKF 20 min")


#: the momentum-closing configuration of docs/fsw_algorithms.md section 4.2 (wind-aligned
#: reference, 10 × k_MT, 1 A m² torquers in truth and FSW): the wings stay on for 1 h.
ACCEPT = {"reference": "wind", "k_MT_per_s": 8.7e-3, "dipole_max_Am2": 1.0}


def test_ekf_consistency_1_h() -> None:
    """1 h of hold at full fidelity (EGM2008 120, DE421: the unmodelled gravity σ_a is sized
    for) with the wings (the panel-method aero table, as in HIL) in the momentum-closing
    configuration (with the docs/model.md torquers the wing torque saturates the wheels after
    ~40 min, a controllability limit, not an estimator one)."""
    _nees_check(closed_loop(3600, config_overrides=dict(ACCEPT), dipole_max_Am2=1.0,
                            fidelity="full", aero_table=True),
                "MEKF 1 h (full fidelity, aero table, wind-aligned, 1 A m2)",
                full_fidelity=True)


def test_ekf_vs_mekf_closed_loop_20_min() -> None:
    """The additive EKF and the MEKF in the same closed loop (S1 from the ECI-aligned start,
    wings, momentum-closing configuration): consistency, pointing and normalisation drift
    (docs/fsw_algorithms.md section 3)."""
    out = {}
    for kind in ("ekf", "mekf"):
        run = closed_loop(1200, config_overrides=dict(ACCEPT, filter_kind=kind),
                          dipole_max_Am2=1.0)
        n = np.asarray(run.nees)
        idx = np.arange(600, len(n), 60)
        e = np.asarray(run.truth_ref_err_deg)
        settle = settle_time(run.truth_ref_err_deg, 0.5)
        drift = max(abs(tm.q_norm_before - 1.0) for tm in run.tm)
        att = np.degrees(np.linalg.norm(np.asarray(run.att_est_err_rad[600:]), axis=1))
        out[kind] = (float(np.mean(n[idx])), np.mean(np.asarray(run.nees_blocks)[idx], axis=0),
                     settle, _rms(e[settle:]), _rms(att), drift)
        print(f"{kind}: NEES {out[kind][0]:.2f} blocks {np.round(out[kind][1], 2)}, settled "
              f"0.5 deg at {settle} s, pointing error rms after {out[kind][3]:.3f} deg, "
              f"estimate error rms {out[kind][4]:.4f} deg, max |q|-1 before "
              f"normalisation {drift:.2e}")
    assert out["mekf"][5] < 1e-12 < out["ekf"][5]
    for kind in ("ekf", "mekf"):
        assert out[kind][2] < 300 and out[kind][4] < 0.015


def test_gyro_silent_safe_mode_with_b_dot() -> None:
    run = closed_loop(420, Faults(gyro_off_from_s=300.0))
    tms = run.tm
    t_fail = next(tm.t_ns // NS for tm in tms if "gyro" in tm.failed)
    after = [tm for tm in tms if tm.t_ns // NS > t_fail]
    print(f"gyro silent from 300 s: failed at {t_fail} s, modes after "
          f"{sorted({tm.mode.name for tm in after})}, max |dipole| "
          f"{max(max(abs(d) for d in tm.dipole_B_Am2) for tm in after):.3f} A m2")
    assert 300 < t_fail <= 302  # 3 periods (0.3 s) + 1 s
    assert tms[299].mode == Mode.NOMINAL
    assert all(tm.mode == Mode.SAFE for tm in after)
    # B-dot: dipoles from the field change; the wheels are only spun down (survival SAFE,
    # fsw.safe_mode): each command opposes the wheel's momentum, within the slow ceiling
    lim = SafeParams().spin_down_max_Nm
    for c, tm in zip(run.cmds[t_fail + 1:], tms[t_fail + 1:], strict=True):
        assert all(abs(hd) <= lim * (1 + 1e-9) and hd * h <= 0.0
                   for hd, h in zip(c.hdot_Nm, tm.h_RW_Nms, strict=True))
    assert any(max(abs(x) for x in c.hdot_Nm) > 10 * lim for c in run.cmds[:300])
    assert any(max(abs(d) for d in tm.dipole_B_Am2) > 0 for tm in after[1:])
    assert all(tm.voltage_V >= 1000.0 and not tm.thruster_enabled for tm in after)
