"""Device datasheet facts are defined once: every user takes the same numbers, and the
wheel numbering has one conversion (vleo_hil/devices.py)."""

from __future__ import annotations

import math

import pytest

from vleo_hil import devices as dv


def test_datasheet_values_and_the_derived_momentum_limit() -> None:
    # docs/model.md Table 1: I_RW = 3e-5 kg m², 6000 rpm, 1.5 mN m, 0.3 A m²
    assert (dv.GSW600_INERTIA_kgm2, dv.GSW600_SPEED_MAX_rpm) == (3e-5, 6000.0)
    assert (dv.GSW600_TORQUE_MAX_Nm, dv.GST600_DIPOLE_MAX_Am2) == (1.5e-3, 0.3)
    # 6000 rpm = 100 rev/s = 200π rad/s, so h_max = 3e-5 · 200π = 6π·1e-3 N m s
    assert dv.GSW600_H_MAX_Nms == pytest.approx(6e-3 * math.pi, rel=1e-15)
    per_rev = 60.0 * dv.RPM_TO_RADPS
    assert per_rev == pytest.approx(2.0 * math.pi, rel=1e-15)


def test_every_user_takes_the_one_definition() -> None:
    from drivers.codecs import gst600, gsw600
    from fsw.control import actuators
    from fsw.gnc.config import GncConfig
    from icd import teledict
    from sim_server.params import SpacecraftParams

    codec = (gsw600.MAX_SPEED_RPM, gsw600.MAX_TORQUE_NM, gst600.MAX_DIPOLE_AM2)
    assert codec == (dv.GSW600_SPEED_MAX_rpm, dv.GSW600_TORQUE_MAX_Nm,
                     dv.GST600_DIPOLE_MAX_Am2)
    assert actuators.H_MAX_WHEEL_Nms == dv.GSW600_H_MAX_Nms
    assert actuators.TAU_MAX_WHEEL_Nm == dv.GSW600_TORQUE_MAX_Nm
    assert actuators.M_MAX_Am2 == dv.GST600_DIPOLE_MAX_Am2
    p = SpacecraftParams()
    assert (p.I_RW_kgm2, p.wheel_speed_max_rpm, p.wheel_torque_max_Nm, p.dipole_max_Am2) == (
        dv.GSW600_INERTIA_kgm2, dv.GSW600_SPEED_MAX_rpm, dv.GSW600_TORQUE_MAX_Nm,
        dv.GST600_DIPOLE_MAX_Am2)
    assert p.wheel_h_max_Nms == pytest.approx(dv.GSW600_H_MAX_Nms, rel=1e-15)
    fields = GncConfig.__dataclass_fields__
    assert fields["wheel_inertia_kgm2"].default == dv.GSW600_INERTIA_kgm2
    for i in range(dv.N_WHEELS):
        speed = teledict.BY_NAME[f"rw{i}.speed_rpm"]
        torque = teledict.BY_NAME[f"rw{i}.torque_Nm"]
        assert tuple(speed.red) == (-dv.GSW600_SPEED_MAX_rpm, dv.GSW600_SPEED_MAX_rpm)
        assert tuple(torque.red) == (-dv.GSW600_TORQUE_MAX_Nm, dv.GSW600_TORQUE_MAX_Nm)
        assert abs(speed.yellow[1]) < speed.red[1] and abs(torque.yellow[1]) < torque.red[1]


def test_wheel_column_is_the_one_conversion() -> None:
    assert [dv.wheel_column(i) for i in range(1, dv.N_WHEELS + 1)] == [0, 1, 2, 3]
    for c in range(dv.N_WHEELS):
        assert dv.wheel_column(dv.wheel_id_of_column(c)) == c
    for bad in (0, 5, -1, True, 1.0):
        with pytest.raises(ValueError, match="wheel_id"):
            dv.wheel_column(bad)  # type: ignore[arg-type]
    for bad_col in (-1, 4):
        with pytest.raises(ValueError, match="column"):
            dv.wheel_id_of_column(bad_col)


def test_sensor_noise_and_platform_facts_are_shared_by_sim_fsw_and_campaign() -> None:
    from fsw.control.attitude import C_RW, INERTIA_kgm2
    from fsw.nav.params import NavParams
    from sim_server.devices import GpsEmulator, GyroEmulator, MagnetometerEmulator
    from sim_server.devices.errors import StarTrackerErrors, SunSensorErrors
    from sim_server.params import SpacecraftParams

    deg = math.pi / 180.0
    # docs/model.md section 1, 3σ: 0.15 deg/s, 0.015 deg/s², 0.03 deg, 2 deg, 4.5 m, 5 nT
    assert dv.MPU3300_SIGMA_RATE_radps == pytest.approx(0.05 * deg, rel=1e-15)
    assert dv.MPU3300_SIGMA_BIAS_DRIFT_radps2 == pytest.approx(0.005 * deg, rel=1e-15)
    assert dv.TWINKLE_SIGMA_rad == pytest.approx(0.01 * deg, rel=1e-15)
    assert dv.FSS_SIGMA_rad == pytest.approx(2.0 / 3.0 * deg, rel=1e-15)
    assert (dv.OEM719_SIGMA_R_m, dv.M315_SIGMA_T) == (pytest.approx(1.5), pytest.approx(5e-9 / 3))
    nav = NavParams()
    assert (nav.sigma_gyro_radps, nav.sigma_bias_drift, nav.tau_bias_s) == (
        GyroEmulator.sigma_rate_radps, GyroEmulator.bias.sigma_drift, GyroEmulator.bias.tau_s)
    st = StarTrackerErrors()
    assert nav.sigma_st_rad == st.sigma_cross_rad == st.sigma_roll_rad
    assert nav.sigma_ss_rad == SunSensorErrors().sigma_rad
    assert nav.sigma_gps_m == GpsEmulator.sigma_r_m
    assert MagnetometerEmulator.sigma_T == dv.M315_SIGMA_T
    # the platform: the simulator's default spacecraft is the FSW's model of it
    p = SpacecraftParams()
    assert tuple(p.inertia.diagonal()) == tuple(INERTIA_kgm2) == nav.inertia_kgm2
    assert p.C_RW_array.tolist() == C_RW.tolist()
    # the pyramid of (43): unit spin axes at 30 deg elevation, 90 deg apart in azimuth
    c = C_RW.T
    assert [float(v @ v) for v in c] == pytest.approx([1.0] * 4, abs=1e-15)
    assert c[:, 2].tolist() == pytest.approx([0.5] * 4)
