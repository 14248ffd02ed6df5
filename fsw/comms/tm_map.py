"""Telemetry mapping: vleo_hil.messages -> MAVLink 2 messages (standard where one fits).

==========================  ===============================================
vleo_hil message            MAVLink messages
==========================  ===============================================
AttitudeEstimate            ATTITUDE_QUATERNION (q_ECI2B, body rates) + VLEO_ATT_ERR
OrbitEstimate               GLOBAL_POSITION_INT (WGS84) + VLEO_ORBIT (ECI, a, e)
FswStatus                   HEARTBEAT + SYS_STATUS + VLEO_FSW
GyroSample                  HIGHRES_IMU (gyro fields)
MagnetometerSample          HIGHRES_IMU (mag fields, gauss)
GpsSample                   GPS_RAW_INT
PpuTelemetry / PpuCommand   VLEO_ABEP (latest command and telemetry together)
WheelSample / WheelCommand  VLEO_ACTUATORS (latest state of all 4 wheels + MTQ)
Magnetorquer Command/Status VLEO_ACTUATORS
StarTracker/SunSensorSample VLEO_SENSORS (validity, star count)
TelemetryPoint              VLEO_TM_POINT (channel id from the dictionary)
SimStatus                   VLEO_TM_POINT ``sim.real_time_factor``
==========================  ===============================================

Any other type (truth, clock, raw commands to devices) raises ValueError:
:data:`MAPPED_TYPES` lists what :meth:`TelemetryMapper.map` accepts.

Every time field comes from the message's ``t_ns`` (simulation time):
``time_boot_ms = t_ns // 10**6`` (mod 2**32), ``time_usec = t_ns // 1000``; custom
messages carry ``t_ns`` itself. Nothing here reads a clock.

ATTITUDE_QUATERNION carries q_ECI2B (scalar first, Hamilton) rather than the
NED-to-body attitude of aircraft; this is stated in docs/ground.md.
"""

from __future__ import annotations

import math
from datetime import datetime
from types import ModuleType
from typing import Any

import numpy as np

from icd import teledict as td
from vleo_hil import messages as m
from vleo_hil.devices import wheel_column
from vleo_hil.gnc import geo

_UINT32 = 0xFFFFFFFF

#: Message types with a downlink mapping.
MAPPED_TYPES: frozenset[type[m.Message]] = frozenset({
    m.AttitudeEstimate, m.OrbitEstimate, m.FswStatus, m.GyroSample, m.MagnetometerSample,
    m.GpsSample, m.PpuTelemetry, m.PpuCommand, m.WheelSample, m.MagnetorquerCommand,
    m.TelemetryPoint, m.SimStatus, m.MagnetorquerStatus, m.WheelCommand, m.StarTrackerSample,
    m.SunSensorSample})


def time_boot_ms(t_ns: int) -> int:
    """MAVLink ``time_boot_ms`` of a sample time (wraps after 2**32 ms)."""
    return (t_ns // 1_000_000) & _UINT32


def _sat(v: float, lo: int, hi: int) -> int:
    return int(max(lo, min(hi, round(v))))


def _u32(v: int) -> int:
    return max(0, min(_UINT32, int(v)))


class TelemetryMapper:
    """Turns messages into MAVLink message objects; keeps the latest per-group state."""

    def __init__(self, mavlink: ModuleType, mav: Any, epoch_utc: datetime) -> None:
        self._ml = mavlink
        self._mav = mav
        self._epoch = epoch_utc
        self._groups: dict[str, dict[str, float]] = {}
        for cm in td.CUSTOM_MESSAGES:
            cls = self._class_of(cm.name)
            self._groups[cm.name] = {
                f: (math.nan if t in ("float", "double") else 0)
                for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)
            }

    def _class_of(self, name: str) -> Any:
        return self._ml.mavlink_map[getattr(self._ml, f"MAVLINK_MSG_ID_{name}")]

    def custom(self, name: str, t_ns: int, **fields: float) -> Any:
        """Update group ``name`` with ``fields`` and build its message (stamped ``t_ns``)."""
        g = self._groups[name]
        for k, v in fields.items():
            if k not in g:
                raise KeyError(f"{name} has no field {k!r}")
            g[k] = v
        g["t_ns"] = t_ns
        return self._class_of(name)(**g)

    def heartbeat(self, mode: m.Mode) -> Any:
        """HEARTBEAT with the FSW mode as custom_mode."""
        ml = self._ml
        status = {m.Mode.BOOT: ml.MAV_STATE_BOOT, m.Mode.SAFE: ml.MAV_STATE_CRITICAL,
                  m.Mode.ACQUIRE: ml.MAV_STATE_ACTIVE,
                  m.Mode.NOMINAL: ml.MAV_STATE_ACTIVE}[m.Mode(mode)]
        return self._mav.heartbeat_encode(ml.MAV_TYPE_GENERIC, ml.MAV_AUTOPILOT_GENERIC,
                                          ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode),
                                          status)

    def statustext(self, severity: int, text: str) -> Any:
        """STATUSTEXT, text cut to the 50 characters of the field."""
        return self._mav.statustext_encode(severity, text.encode("ascii", "replace")[:50])

    def map(self, msg: m.Message) -> list[Any]:
        """MAVLink messages for ``msg``; ValueError for a type with no downlink mapping."""
        t = msg.t_ns
        mav = self._mav
        ml = self._ml
        if isinstance(msg, m.AttitudeEstimate):
            q = msg.q_ECI2B
            w = msg.omega_BN_B_radps
            qe = msg.q_VNB2B
            err_deg = math.degrees(2.0 * math.acos(min(1.0, abs(qe[0]))))
            return [
                mav.attitude_quaternion_encode(time_boot_ms(t), q[0], q[1], q[2], q[3],
                                               w[0], w[1], w[2]),
                self.custom("VLEO_ATT_ERR", t, q_VNB2B_0=qe[0], q_VNB2B_1=qe[1],
                            q_VNB2B_2=qe[2], q_VNB2B_3=qe[3], pointing_err_deg=err_deg),
            ]
        if isinstance(msg, m.OrbitEstimate):
            era = geo.earth_rotation_angle_rad(geo.julian_date(self._epoch, t))
            r_ECEF = geo.eci_to_ecef(np.asarray(msg.r_ECI_m), era)
            lat, lon, h = geo.ecef_to_geodetic(r_ECEF)
            r, v = msg.r_ECI_m, msg.v_ECI_mps
            return [
                mav.global_position_int_encode(
                    time_boot_ms(t), _sat(math.degrees(lat) * 1e7, -900000000, 900000000),
                    _sat(math.degrees(lon) * 1e7, -1800000000, 1800000000),
                    _sat(h * 1e3, -(2**31), 2**31 - 1), _sat(h * 1e3, -(2**31), 2**31 - 1),
                    0, 0, 0, 65535),
                self.custom("VLEO_ORBIT", t, r_ECI_x_m=r[0], r_ECI_y_m=r[1], r_ECI_z_m=r[2],
                            v_ECI_x_mps=v[0], v_ECI_y_mps=v[1], v_ECI_z_mps=v[2],
                            a_km=msg.a_m / 1e3, e=msg.e),
            ]
        if isinstance(msg, m.FswStatus):
            n_fail = sum(1 for _, ok in msg.device_ok if not ok)
            mask = 0
            for i, (_, ok) in enumerate(msg.device_ok[:32]):
                mask |= int(ok) << i
            cycle_ms = msg.cycle_time_ns / 1e6
            return [
                self.heartbeat(msg.mode),
                mav.sys_status_encode(0, 0, 0, _sat(cycle_ms, 0, 1000), 65535, -1, -1, 0,
                                      _sat(msg.rejected_frames, 0, 65535),
                                      _sat(msg.overruns, 0, 65535), n_fail, 0, 0),
                self.custom("VLEO_FSW", t, cycle_count=_u32(msg.cycle_count),
                            cycle_time_ms=cycle_ms, overruns=_u32(msg.overruns),
                            devices_failed=min(255, n_fail), device_ok_mask=mask,
                            rejected_frames=_u32(msg.rejected_frames)),
            ]
        if isinstance(msg, m.GyroSample):
            w = msg.omega_B_radps
            return [mav.highres_imu_encode(t // 1000, 0, 0, 0, w[0], w[1], w[2], 0, 0, 0,
                                           0, 0, 0, msg.temperature_C, 0x38 | 0x1000)]
        if isinstance(msg, m.MagnetometerSample):
            b = [x * 1e4 for x in msg.B_S_T]  # T -> gauss
            return [mav.highres_imu_encode(t // 1000, 0, 0, 0, 0, 0, 0, b[0], b[1], b[2],
                                           0, 0, 0, msg.temperature_C, 0x1C0 | 0x1000)]
        if isinstance(msg, m.GpsSample):
            lat, lon, h = geo.ecef_to_geodetic(np.asarray(msg.r_ECEF_m))
            speed = math.sqrt(sum(x * x for x in msg.v_ECEF_mps))
            return [mav.gps_raw_int_encode(
                t // 1000, ml.GPS_FIX_TYPE_3D_FIX if msg.valid else ml.GPS_FIX_TYPE_NO_FIX,
                _sat(math.degrees(lat) * 1e7, -900000000, 900000000),
                _sat(math.degrees(lon) * 1e7, -1800000000, 1800000000),
                _sat(h * 1e3, -(2**31), 2**31 - 1), _sat(msg.sigma_r_m * 100, 0, 65534),
                65535, _sat(speed * 100, 0, 65534), 65535, 255)]
        if isinstance(msg, m.PpuTelemetry):
            return [self.custom("VLEO_ABEP", t, voltage_V=msg.voltage_V,
                                beam_current_A=msg.beam_current_A, power_W=msg.power_W,
                                enabled=int(msg.enabled), fault_flags=_u32(msg.fault_flags))]
        if isinstance(msg, m.PpuCommand):
            return [self.custom("VLEO_ABEP", t, voltage_cmd_V=msg.voltage_setpoint_V,
                                enable_cmd=int(msg.enable))]
        if isinstance(msg, m.WheelSample):
            i = wheel_column(msg.wheel_id)  # channels rw0..rw3 by column
            return [self.custom("VLEO_ACTUATORS", t, **{f"rw{i}_speed_rpm": msg.speed_rpm,
                                                        f"rw{i}_torque_Nm": msg.torque_Nm,
                                                        f"rw{i}_current_A": msg.current_A})]
        if isinstance(msg, m.MagnetorquerCommand):
            d = msg.dipole_B_Am2
            return [self.custom("VLEO_ACTUATORS", t, mtq_x_Am2=d[0], mtq_y_Am2=d[1],
                                mtq_z_Am2=d[2])]
        if isinstance(msg, m.MagnetorquerStatus):
            d = msg.dipole_B_Am2
            return [self.custom("VLEO_ACTUATORS", t, mtq_meas_x_Am2=d[0], mtq_meas_y_Am2=d[1],
                                mtq_meas_z_Am2=d[2], mtq_status=_u32(msg.status))]
        if isinstance(msg, m.WheelCommand):
            i = wheel_column(msg.wheel_id)
            return [self.custom("VLEO_ACTUATORS", t, **{f"rw{i}_torque_cmd_Nm": msg.torque_Nm})]
        if isinstance(msg, m.StarTrackerSample):
            i = msg.tracker_id
            if not 0 <= i < 2:
                raise ValueError(f"StarTrackerSample.tracker_id {i} outside 0..1")
            return [self.custom("VLEO_SENSORS", t, **{f"st{i}_valid": int(msg.valid),
                                                      f"st{i}_star_count":
                                                          max(0, min(255, msg.star_count))})]
        if isinstance(msg, m.SunSensorSample):
            i = msg.sensor_id
            if not 0 <= i < 2:
                raise ValueError(f"SunSensorSample.sensor_id {i} outside 0..1")
            return [self.custom("VLEO_SENSORS", t, **{f"fss{i}_valid": int(msg.valid)})]
        if isinstance(msg, m.TelemetryPoint):
            ch = td.CHANNEL_ID.get(msg.channel)
            if ch is None:
                raise ValueError(f"TelemetryPoint channel {msg.channel!r} is not in the "
                                 "telemetry dictionary (icd/teledict.py)")
            return [self._class_of("VLEO_TM_POINT")(t_ns=t, channel_id=ch,
                                                    seq=msg.seq & _UINT32, value=msg.value)]
        if isinstance(msg, m.SimStatus):
            return [self._class_of("VLEO_TM_POINT")(
                t_ns=t, channel_id=td.CHANNEL_ID["sim.real_time_factor"], seq=0,
                value=msg.real_time_factor)]
        raise ValueError(f"no downlink mapping for {type(msg).__name__} "
                         "(see fsw.comms.tm_map.MAPPED_TYPES)")
