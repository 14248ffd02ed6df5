"""fsw.app: the snapshot -> GNC inputs conversion and the rate groups of the executive."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

from fsw.app import GNC_CHANNELS, gnc_inputs
from fsw.device_io import SensorSnapshot
from fsw.fdir import OrbitFigures
from icd import teledict
from vleo_hil.messages import StarTrackerSample, WheelSample


def test_gnc_inputs_take_every_latest_sample_in_id_order() -> None:
    snap = SensorSnapshot()
    for i in (2, 1):
        snap.ingest(StarTrackerSample(t_ns=5, tracker_id=i, q_ECI2S=(1.0, 0.0, 0.0, 0.0),
                                      valid=True, star_count=9))
    for i in (4, 3, 1, 2):
        snap.ingest(WheelSample(t_ns=5, wheel_id=i, speed_rpm=10.0 * i, torque_Nm=0.0,
                                current_A=0.0, status=0))
    inp = gnc_inputs(snap, (("gyro", False),))
    assert [s.tracker_id for s in inp.star] == [1, 2]
    assert [w.wheel_id for w in inp.wheels] == [1, 2, 3, 4]
    assert inp.gyro is None and inp.gps is None and inp.device_ok == (("gyro", False),)


def test_gnc_channel_names_are_unique() -> None:
    names = [n for n, _ in GNC_CHANNELS]
    assert len(names) == len(set(names)) == 45
    # each getter reads its own element (no late binding of the loop index)
    tm = SimpleNamespace(sigma_err=tuple(float(i) for i in range(18)),
                         nis=(10.0, 11.0, 12.0, 13.0), x=tuple(float(i) for i in range(19)))
    get: dict[str, Any] = dict(GNC_CHANNELS)
    assert get["nav.sigma_r_m_x"](tm) == 0.0
    assert get["nav.sigma_att_rad_z"](tm) == 8.0
    assert get["nav.sigma_bias_radps_z"](tm) == 14.0
    assert get["nav.nis_gps"](tm) == 13.0
    assert get["nav.gyro_bias_y_radps"](tm) == 14.0
    assert get["nav.dist_torque_z_Nm"](tm) == 18.0
    assert get["nav.sigma_dist_x_Nm"](tm) == 15.0
    # the 16-state filter has no disturbance: not a value (the app does not send it)
    tm16 = SimpleNamespace(sigma_err=tm.sigma_err[:15], nis=tm.nis, x=tm.x[:16])
    assert math.isnan(get["nav.dist_torque_x_Nm"](tm16))
    assert math.isnan(get["nav.sigma_dist_z_Nm"](tm16))
    # per-orbit figures: sent once, in the cycle that completes the orbit
    fig = OrbitFigures(2, 5400.0, 10800.0, (1e-7, 2e-7, 3e-7), (10.0, 20.0, 30.0, 40.0),
                       (50.0, 60.0, 70.0, 80.0), 0.25)
    tmo = SimpleNamespace(orbit=fig, t_ns=10800 * 10**9)
    assert get["orbit.tau_res_y_Nm"](tmo) == 2e-7 and get["orbit.tau_res_z_Nm"](tmo) == 3e-7
    assert get["orbit.rpm_max"](tmo) == 80.0 and get["orbit.dipole_use_pct"](tmo) == 25.0
    assert math.isnan(get["orbit.rpm_max"](SimpleNamespace(orbit=fig, t_ns=10801 * 10**9)))
    assert get["fsw.minutes_to_saturation_min"](SimpleNamespace(
        minutes_to_saturation=math.inf)) == 1e4
    assert all(n in teledict.CHANNEL_ID for n in names)  # every channel is downlinked


# --------------------------------------------------------------------------- restart


def _restart_loop(first_s: int, second_s: int) -> tuple[list[Any], list[Any], Any]:
    """In-process: sim_server's truth (fast fidelity) -> noise-free samples -> gnc_step.
    The FSW flies ``first_s`` seconds from a cold start, its persisted state is taken
    (PersistedState.from_gnc, through the file format), then a new FSW starts from
    PersistedState.boot_state() while the truth runs on (a restart mid-run)."""
    import numpy as np

    from fsw.gnc import GncConfig, GncInputs, GncState, gnc_step
    from fsw.storage import PersistedState, decode_state, encode_state
    from sim_server.params import SpacecraftParams
    from sim_server.server import make_environment, reference_initial_state
    from sim_server.truth import ActuatorCommands, TruthModel
    from vleo_hil.gnc import frames, quat
    from vleo_hil.harness import load_harness
    from vleo_hil.messages import GpsSample, GyroSample, MagnetometerSample

    harness = load_harness()
    cfg = GncConfig.from_harness(harness, thruster_enabled=True, a_target_m=6_621_500.0)
    params = SpacecraftParams()
    truth = TruthModel(params, make_environment(harness, "fast", first_s + second_s + 10.0),
                       x0=reference_initial_state(params))
    ts = frames.TimeScales(harness.epoch_utc)
    mounts = dict(zip(cfg.star_ids, cfg.nav.q_B2S_st, strict=True))
    state = GncState()
    before: list[Any] = []
    after: list[Any] = []
    persisted = None
    for k in range(first_s + second_s):
        if k == first_s:
            persisted = decode_state(encode_state(PersistedState.from_gnc(state, k * 10**9)))
            state = persisted.boot_state()
        t_ns = k * 10**9
        out = truth.output()
        q, r, v = out.q_ECI2B, out.r_ECI_m, out.v_ECI_mps
        C = ts.C_ECI2ECEF(t_ns)
        stars = tuple(StarTrackerSample(t_ns=t_ns, tracker_id=i, valid=True, star_count=9,
                                        q_ECI2S=tuple(quat.multiply(q, np.asarray(m))))
                      for i, m in mounts.items())
        wheels = tuple(WheelSample(t_ns=t_ns, wheel_id=i + 1,
                                   speed_rpm=float(out.wheel_speed_rpm[i]), torque_Nm=0.0,
                                   current_A=0.0, status=0) for i in range(4))
        inputs = GncInputs(
            gyro=GyroSample(t_ns=t_ns, omega_B_radps=tuple(out.omega_BN_B_radps),
                            temperature_C=20.0, counter=k),
            star=stars, mag=MagnetometerSample(t_ns=t_ns, B_S_T=tuple(out.B_B_T),
                                               temperature_C=20.0, status=0),
            gps=GpsSample(t_ns=t_ns, r_ECEF_m=tuple(C @ r),
                          v_ECEF_mps=tuple(frames.v_ECI_to_ECEF(r, v, C)), gps_week=0,
                          gps_ms=0, valid=True, sigma_r_m=1.5),
            wheels=wheels)
        state, cmd, tm = gnc_step(state, inputs, t_ns, cfg)
        (before if k < first_s else after).append(tm)
        truth.step(1.0, ActuatorCommands(
            wheel_mode=(1, 1, 1, 1), wheel_torque_Nm=cmd.hdot_Nm, dipole_B_Am2=cmd.dipole_B_Am2,
            thruster_voltage_V=cmd.ppu_voltage_V, thruster_enable=cmd.ppu_enable))
    return before, after, persisted


def test_restart_from_the_store_boots_safe_reacquires_and_keeps_the_integral() -> None:
    """After a restart the FSW comes back in SAFE, reacquires (ACQUIRE) and
    returns to NOMINAL with the persisted integral of (57) and its targets; the integral
    is held (not reset, not integrated) until NOMINAL."""
    from vleo_hil.messages import Mode

    before, after, persisted = _restart_loop(200, 120)
    assert before[-1].mode == Mode.NOMINAL and before[-1].thruster_enabled
    assert persisted.orbit_integral_ms != 0.0  # the law was integrating
    assert persisted.orbit_integral_ms == before[-1].orbit_integral_ms
    modes = [tm.mode for tm in after]
    i_acq = modes.index(Mode.ACQUIRE)  # here every sample is in at once: the first cycle
    i_nom = modes.index(Mode.NOMINAL)
    assert 0 <= i_acq < i_nom < 60
    assert set(modes[:i_acq]) <= {Mode.SAFE}
    assert "mode SAFE -> ACQUIRE" in " ".join(after[i_acq].events)
    assert "mode ACQUIRE -> NOMINAL" in " ".join(after[i_nom].events)
    for tm in after[:i_nom]:
        assert tm.orbit_integral_ms == persisted.orbit_integral_ms
        assert not tm.thruster_enabled
    assert after[i_nom].thruster_enabled
    assert all(tm.a_target_m == 6_621_500.0 for tm in after)
    # a cold start instead: the integral starts from 0 (what the store avoids)
    assert before[0].orbit_integral_ms == 0.0
