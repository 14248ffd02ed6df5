"""The telemetry and command dictionary of vleo-hil: one definition per channel.

Every downlinked value is a :class:`Channel` (name, unit, yellow/red limits,
the vleo_hil.messages source it comes from and the MAVLink message/field that
carries it). Every uplink command is a :class:`CommandDef` (MAV_CMD id, its
parameters with units and ranges, whether it is hazardous).

Derived from this one table:

* the custom MAVLink dialect (:mod:`icd.dialect` renders the XML from
  :data:`CUSTOM_MESSAGES` and :data:`CHANNELS`),
* the archive schema (the ``channels`` table of :mod:`ground.archive`),
* the operator console (``/api/dict`` serves :func:`as_json`),
* the on-board range check of commands (:mod:`fsw.comms.commands`).

Channel names are ``group.quantity_unit`` (``abep.voltage_V``). A channel whose
MAVLink message starts with ``VLEO_`` is carried by the custom dialect; the
others use a standard ``common.xml`` message, with ``scale`` converting the
wire integer to the channel unit (``value = wire * scale``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from vleo_hil.devices import GSW600_SPEED_MAX_rpm, GSW600_TORQUE_MAX_Nm

Limits = tuple[float, float]

#: wheel red limits: the GSW-600's datasheet (vleo_hil/devices.py); yellow: operating
#: margins below them
_RPM, _TAU = GSW600_SPEED_MAX_rpm, GSW600_TORQUE_MAX_Nm
_RPM_YELLOW, _TAU_YELLOW = 5000.0, 1.4e-3

#: First and last message id of the vleo-hil dialect. 42000-42001 are taken by
#: icarous.xml in pymavlink's all.xml, so the block starts at 42100.
MSG_ID_FIRST = 42100
MSG_ID_LAST = 42199
#: MAV_CMD ids of the vleo-hil commands (same unallocated block).
CMD_ID_FIRST = 42150


class DictionaryError(ValueError):
    """A dictionary lookup or a value against the dictionary failed."""


@dataclass(frozen=True, slots=True)
class Channel:
    """One telemetry channel.

    ``yellow``/``red`` are (low, high) inclusive bounds in ``unit``; a value
    outside ``yellow`` is a warning, outside ``red`` an alarm. ``None`` = no limit.
    ``mav_type`` is the wire type for custom messages.
    """

    name: str
    unit: str
    description: str
    source: str  # vleo_hil.messages class and field, e.g. "PpuTelemetry.voltage_V"
    mav_msg: str
    mav_field: str
    yellow: Limits | None = None
    red: Limits | None = None
    scale: float = 1.0
    mav_type: str = "float"

    def level(self, value: float) -> int:
        """0 nominal, 1 yellow, 2 red (non-finite values are red)."""
        if not math.isfinite(value):
            return 2
        if self.red is not None and not (self.red[0] <= value <= self.red[1]):
            return 2
        if self.yellow is not None and not (self.yellow[0] <= value <= self.yellow[1]):
            return 1
        return 0


@dataclass(frozen=True, slots=True)
class CustomMessage:
    """A message of the vleo-hil dialect; its fields are the channels naming it."""

    name: str
    msg_id: int
    description: str
    # wire-only fields (no channel): (type, name, units, description)
    extra_fields: tuple[tuple[str, str, str, str], ...] = ()


@dataclass(frozen=True, slots=True)
class Param:
    """One parameter of a command: name, unit, inclusive range, integer-valued or not."""

    name: str
    unit: str
    lo: float
    hi: float
    integer: bool = False
    description: str = ""


@dataclass(frozen=True, slots=True)
class CommandDef:
    """One uplink command, carried in COMMAND_LONG ``param1..`` in order."""

    name: str
    mav_cmd: int
    description: str
    params: tuple[Param, ...] = field(default=())
    hazardous: bool = False
    standard: bool = False  # True: a common.xml MAV_CMD (not declared in our dialect)

    def check(self, values: tuple[float, ...]) -> dict[str, float]:
        """Range-check the parameter values; return them by name.

        Raises :class:`DictionaryError` naming the parameter and its range.
        """
        if len(values) < len(self.params):
            raise DictionaryError(
                f"{self.name}: expected {len(self.params)} parameters, got {len(values)}"
            )
        out: dict[str, float] = {}
        for p, v in zip(self.params, values, strict=False):
            v = float(v)
            if not math.isfinite(v):
                raise DictionaryError(f"{self.name}.{p.name}: non-finite value {v!r}")
            if p.integer and v != round(v):
                raise DictionaryError(f"{self.name}.{p.name}: {v!r} is not an integer")
            if not (p.lo <= v <= p.hi):
                raise DictionaryError(
                    f"{self.name}.{p.name}: {v!r} {p.unit} outside [{p.lo}, {p.hi}]"
                )
            out[p.name] = v
        return out


# ----------------------------------------------------------------- custom messages

CUSTOM_MESSAGES: tuple[CustomMessage, ...] = (
    CustomMessage("VLEO_ABEP", 42100,
                  "Air-breathing electric propulsion: commanded and applied state (PPU)."),
    CustomMessage("VLEO_ORBIT", 42101, "FSW orbit estimate in ECI and osculating elements."),
    CustomMessage("VLEO_ACTUATORS", 42102,
                  "Reaction wheel (4, pyramid) and magnetorquer state."),
    CustomMessage("VLEO_FSW", 42103,
                  "FSW health: cycle timing, overruns, device health, decoder errors."),
    CustomMessage("VLEO_TM_POINT", 42104,
                  "One value of one dictionary channel (vleo_hil.messages.TelemetryPoint).",
                  (("uint16_t", "channel_id", "", "Index of the channel in the dictionary"),
                   ("uint32_t", "seq", "", "Sequence number of the point"),
                   ("double", "value", "", "Value in the unit of the channel"))),
    CustomMessage("VLEO_LINK", 42105,
                  "Spacecraft side of the link: counters for gap accounting and security.",
                  (("uint32_t", "tx_count", "", "Frames sent since start (incl. this one)"),
                   ("uint32_t", "dropped_overflow", "", "Stored frames lost to overflow"),
                   ("uint32_t", "accepted", "", "Commands accepted"),
                   ("uint32_t", "rejected_unsigned", "", "Unsigned commands rejected"),
                   ("uint32_t", "rejected_badsig", "", "Wrong-key commands rejected"),
                   ("uint32_t", "rejected_replay", "", "Replayed commands rejected"),
                   ("uint32_t", "rejected_range", "", "Out-of-range commands rejected"),
                   ("uint32_t", "uplink_dropped", "",
                    "Uplink datagrams dropped by the kernel (receive buffer full)"),
                   ("uint32_t", "uplink_errors", "", "Uplink datagrams without a valid frame"),
                   ("uint32_t", "key_id", "",
                    "First 4 bytes of SHA-256 of the signing key in use (0: unsigned)"),
                   ("uint8_t", "signing", "",
                    "1: uplink signatures checked; 0: running --unsigned"))),
    CustomMessage("VLEO_ATT_ERR", 42106, "Attitude error w.r.t. the VNB frame."),
    CustomMessage("VLEO_SENSORS", 42107,
                  "Attitude sensor health: star trackers and sun sensors (latest of each)."),
    CustomMessage("VLEO_EVENT", 42108,
                  "A typed FSW event (icd/events.py); its text goes down as STATUSTEXT.",
                  (("uint16_t", "event_id", "", "Event kind (icd.events.KINDS id)"),
                   ("uint8_t", "severity", "", "MAV_SEVERITY of the event"),
                   ("char[230]", "values", "",
                    "The field values as a compact JSON array, in the kind's field order"))),
)

_R_E_m = 6378137.0

# ----------------------------------------------------------------- channels

_NAV_UNITS = {"r_m": "m", "v_mps": "m/s", "att_rad": "rad", "omega_radps": "rad/s",
              "bias_radps": "rad/s"}
#: Estimator 1-sigma per error-state block and axis, NIS per sensor, gyro bias estimate.
_NAV_CH: tuple[Channel, ...] = (
    *(Channel(f"nav.sigma_{blk}_{ax}", unit, f"EKF 1-sigma {blk} {ax}", "TelemetryPoint",
              "VLEO_TM_POINT", "value")
      for blk, unit in _NAV_UNITS.items() for ax in "xyz"),
    *(Channel(f"nav.nis_{name}", "-", f"Normalised innovation squared, {name}",
              "TelemetryPoint", "VLEO_TM_POINT", "value", (0.0, 20.0), (0.0, 100.0))
      for name in ("gyro", "star_tracker", "sun", "gps")),
    *(Channel(f"nav.gyro_bias_{ax}_radps", "rad/s", f"Estimated gyro bias {ax}",
              "TelemetryPoint", "VLEO_TM_POINT", "value", (-0.005, 0.005), (-0.02, 0.02))
      for ax in "xyz"),
    # the wing torque in VNB is 1e-5..2.6e-5 N m; the magnetorquers unload at most 1.5e-5
    *(Channel(f"nav.dist_torque_{ax}_Nm", "N m", f"Estimated disturbance torque {ax}",
              "TelemetryPoint", "VLEO_TM_POINT", "value", (-1.5e-5, 1.5e-5), (-5e-5, 5e-5))
      for ax in "xyz"),
    *(Channel(f"nav.sigma_dist_{ax}_Nm", "N m", f"Disturbance torque 1-sigma {ax}",
              "TelemetryPoint", "VLEO_TM_POINT", "value") for ax in "xyz"),
)

# --- real time (fsw.app.FlightSoftware.realtime_points; sent only on the disciplined
# clock, docs/fsw.md "Time base"); milliseconds of flight time. Bands symmetric about 0
# for the quantities that sit at or near 0 (the alarm hysteresis is a fraction of the
# band's width on both sides: a lower bound at 0 would hold a nominal 0.4 ms in the band)
_REALTIME_CH: tuple[Channel, ...] = (
    Channel("fsw.clock_offset_ms", "ms", "Sim-FSW clock offset at the last time edge "
            "(source minus FSW clock; the edge's delivery delay in it)", "TelemetryPoint",
            "VLEO_TM_POINT", "value", (-20.0, 20.0), (-200.0, 200.0)),
    Channel("fsw.cycle_late_ms", "ms", "Largest FSW cycle-start lateness in the last "
            "second", "TelemetryPoint", "VLEO_TM_POINT", "value", (-50.0, 50.0), (-100.0, 100.0)),
    Channel("fsw.overrun_pct", "%", "FSW cycles that missed their deadline since start",
            "TelemetryPoint", "VLEO_TM_POINT", "value", (-1.0, 1.0), (-10.0, 10.0)),
    Channel("fsw.clock_steps", "-", "FSW clock steps since start (the lock is one)",
            "TelemetryPoint", "VLEO_TM_POINT", "value", (-0.5, 1.5), (-0.5, 10.5)),
    Channel("fsw.time_holdover", "-", "1: time source lost, clock in holdover",
            "TelemetryPoint", "VLEO_TM_POINT", "value", (0.0, 0.0)),
)

# --- survival SAFE, wheel-saturation forecast, per-orbit figures of the hold
# (fsw.app.GNC_CHANNELS, fsw.fdir, fsw.safe_mode; docs/fsw.md "Survival")
_SURVIVAL_CH: tuple[Channel, ...] = (
    Channel("fsw.minutes_to_saturation_min", "min",
            "FDIR: minutes until a wheel saturates at its momentum trend (1e4: none grows)",
            "TelemetryPoint", "VLEO_TM_POINT", "value", (30.0, 1e4), (5.0, 1e4)),
    Channel("fsw.safe_phase", "-", "SAFE phase: 0 not SAFE, 1 B-dot rate damping, 2 sun "
            "pointing", "TelemetryPoint", "VLEO_TM_POINT", "value", (0.0, 0.0)),
    Channel("fsw.safe_entries", "-", "SAFE entries from ACQUIRE/NOMINAL since start",
            "TelemetryPoint", "VLEO_TM_POINT", "value", (0.0, 0.0), (0.0, 3.0)),
    Channel("fsw.failed_holds", "-", "Failed holds since the last one-orbit hold (back-off)",
            "TelemetryPoint", "VLEO_TM_POINT", "value", (0.0, 0.0), (0.0, 4.0)),
    Channel("fsw.safe_gave_up", "-", "1: re-acquisition given up, SAFE until commanded",
            "TelemetryPoint", "VLEO_TM_POINT", "value", (0.0, 0.0), (0.0, 0.0)),
    Channel("fsw.nav_resets", "-", "Navigation filter resets since start", "TelemetryPoint",
            "VLEO_TM_POINT", "value", (0.0, 3.0), (0.0, 20.0)),
    *(Channel(f"orbit.tau_res_{ax}_Nm", "N m", f"Orbit-mean residual torque {ax} (sent "
              "once per orbit)", "TelemetryPoint", "VLEO_TM_POINT", "value",
              (-1.5e-5, 1.5e-5), (-5e-5, 5e-5)) for ax in "xyz"),
    Channel("orbit.rpm_max", "rpm", "Peak |wheel speed| over the orbit", "TelemetryPoint",
            "VLEO_TM_POINT", "value", (0.0, 0.5 * _RPM), (0.0, 0.9 * _RPM)),
    Channel("orbit.rpm_mean", "rpm", "Largest orbit-mean |wheel speed|", "TelemetryPoint",
            "VLEO_TM_POINT", "value", (0.0, 0.5 * _RPM), (0.0, 0.9 * _RPM)),
    Channel("orbit.dipole_use_pct", "%", "Orbit-mean magnetorquer use (|m_i| / m_max)",
            "TelemetryPoint", "VLEO_TM_POINT", "value", (0.0, 80.0), (0.0, 100.0)),
)

_WHEEL_CH: list[Channel] = []
for _i in range(4):
    _WHEEL_CH += [
        Channel(f"rw{_i}.speed_rpm", "rpm", f"Wheel {_i} speed", "WheelSample.speed_rpm",
                "VLEO_ACTUATORS", f"rw{_i}_speed_rpm", (-_RPM_YELLOW, _RPM_YELLOW),
                (-_RPM, _RPM)),
        Channel(f"rw{_i}.torque_Nm", "N m", f"Wheel {_i} torque", "WheelSample.torque_Nm",
                "VLEO_ACTUATORS", f"rw{_i}_torque_Nm", (-_TAU_YELLOW, _TAU_YELLOW),
                (-_TAU, _TAU)),
        Channel(f"rw{_i}.current_A", "A", f"Wheel {_i} current", "WheelSample.current_A",
                "VLEO_ACTUATORS", f"rw{_i}_current_A", (-0.5, 0.5), (-1.0, 1.0)),
        Channel(f"rw{_i}.torque_cmd_Nm", "N m", f"Wheel {_i} commanded torque",
                "WheelCommand.torque_Nm", "VLEO_ACTUATORS", f"rw{_i}_torque_cmd_Nm",
                (-_TAU_YELLOW, _TAU_YELLOW), (-_TAU, _TAU)),
    ]
_SENSOR_CH: list[Channel] = []
for _i in range(2):
    _SENSOR_CH += [
        Channel(f"st{_i}.valid", "-", f"Star tracker {_i} solution valid (1/0)",
                "StarTrackerSample.valid", "VLEO_SENSORS", f"st{_i}_valid", (1.0, 1.0),
                mav_type="uint8_t"),
        Channel(f"st{_i}.star_count", "-", f"Star tracker {_i} stars used",
                "StarTrackerSample.star_count", "VLEO_SENSORS", f"st{_i}_star_count",
                (4.0, 1e3), mav_type="uint8_t"),
        Channel(f"fss{_i}.valid", "-", f"Sun sensor {_i} valid (1/0)", "SunSensorSample.valid",
                "VLEO_SENSORS", f"fss{_i}_valid", mav_type="uint8_t"),
    ]

CHANNELS: tuple[Channel, ...] = (
    # --- attitude (standard ATTITUDE_QUATERNION, q_ECI2B scalar first)
    Channel("att.q0", "-", "q_ECI2B scalar part", "AttitudeEstimate.q_ECI2B[0]",
            "ATTITUDE_QUATERNION", "q1"),
    Channel("att.q1", "-", "q_ECI2B x", "AttitudeEstimate.q_ECI2B[1]",
            "ATTITUDE_QUATERNION", "q2"),
    Channel("att.q2", "-", "q_ECI2B y", "AttitudeEstimate.q_ECI2B[2]",
            "ATTITUDE_QUATERNION", "q3"),
    Channel("att.q3", "-", "q_ECI2B z", "AttitudeEstimate.q_ECI2B[3]",
            "ATTITUDE_QUATERNION", "q4"),
    Channel("att.omega_x_radps", "rad/s", "Body rate x (w.r.t. ECI, body axes)",
            "AttitudeEstimate.omega_BN_B_radps[0]", "ATTITUDE_QUATERNION", "rollspeed",
            (-0.02, 0.02), (-0.1, 0.1)),
    Channel("att.omega_y_radps", "rad/s", "Body rate y", "AttitudeEstimate.omega_BN_B_radps[1]",
            "ATTITUDE_QUATERNION", "pitchspeed", (-0.02, 0.02), (-0.1, 0.1)),
    Channel("att.omega_z_radps", "rad/s", "Body rate z", "AttitudeEstimate.omega_BN_B_radps[2]",
            "ATTITUDE_QUATERNION", "yawspeed", (-0.02, 0.02), (-0.1, 0.1)),
    Channel("att.err_q0", "-", "q_VNB2B scalar part", "AttitudeEstimate.q_VNB2B[0]",
            "VLEO_ATT_ERR", "q_VNB2B_0"),
    Channel("att.err_q1", "-", "q_VNB2B x", "AttitudeEstimate.q_VNB2B[1]",
            "VLEO_ATT_ERR", "q_VNB2B_1"),
    Channel("att.err_q2", "-", "q_VNB2B y", "AttitudeEstimate.q_VNB2B[2]",
            "VLEO_ATT_ERR", "q_VNB2B_2"),
    Channel("att.err_q3", "-", "q_VNB2B z", "AttitudeEstimate.q_VNB2B[3]",
            "VLEO_ATT_ERR", "q_VNB2B_3"),
    Channel("att.pointing_err_deg", "deg", "Pointing error 2 acos|q0| of q_VNB2B",
            "AttitudeEstimate.q_VNB2B", "VLEO_ATT_ERR", "pointing_err_deg",
            (0.0, 5.0), (0.0, 20.0)),
    # --- orbit (standard GLOBAL_POSITION_INT for tools, VLEO_ORBIT for the ECI state)
    Channel("pos.lat_deg", "deg", "Geodetic latitude (WGS84)", "OrbitEstimate.r_ECI_m",
            "GLOBAL_POSITION_INT", "lat", scale=1e-7),
    Channel("pos.lon_deg", "deg", "Geodetic longitude (WGS84)", "OrbitEstimate.r_ECI_m",
            "GLOBAL_POSITION_INT", "lon", scale=1e-7),
    Channel("pos.alt_km", "km", "Geodetic altitude (WGS84)", "OrbitEstimate.r_ECI_m",
            "GLOBAL_POSITION_INT", "alt", (180.0, 400.0), (150.0, 500.0), scale=1e-6),
    Channel("orbit.rx_m", "m", "Position x ECI", "OrbitEstimate.r_ECI_m[0]",
            "VLEO_ORBIT", "r_ECI_x_m", mav_type="double"),
    Channel("orbit.ry_m", "m", "Position y ECI", "OrbitEstimate.r_ECI_m[1]",
            "VLEO_ORBIT", "r_ECI_y_m", mav_type="double"),
    Channel("orbit.rz_m", "m", "Position z ECI", "OrbitEstimate.r_ECI_m[2]",
            "VLEO_ORBIT", "r_ECI_z_m", mav_type="double"),
    Channel("orbit.vx_mps", "m/s", "Velocity x ECI", "OrbitEstimate.v_ECI_mps[0]",
            "VLEO_ORBIT", "v_ECI_x_mps", mav_type="double"),
    Channel("orbit.vy_mps", "m/s", "Velocity y ECI", "OrbitEstimate.v_ECI_mps[1]",
            "VLEO_ORBIT", "v_ECI_y_mps", mav_type="double"),
    Channel("orbit.vz_mps", "m/s", "Velocity z ECI", "OrbitEstimate.v_ECI_mps[2]",
            "VLEO_ORBIT", "v_ECI_z_mps", mav_type="double"),
    Channel("orbit.a_km", "km", "Osculating semi-major axis", "OrbitEstimate.a_m",
            "VLEO_ORBIT", "a_km", (_R_E_m / 1e3 + 180, _R_E_m / 1e3 + 400),
            (_R_E_m / 1e3 + 150, _R_E_m / 1e3 + 500), mav_type="double"),
    Channel("orbit.e", "-", "Osculating eccentricity", "OrbitEstimate.e",
            "VLEO_ORBIT", "e", (0.0, 0.005), (0.0, 0.02)),
    # --- ABEP
    Channel("abep.voltage_cmd_V", "V", "Commanded screen voltage",
            "PpuCommand.voltage_setpoint_V", "VLEO_ABEP", "voltage_cmd_V",
            (1000.0, 3000.0), (0.0, 3100.0)),
    Channel("abep.enable_cmd", "-", "Thruster enable commanded (1/0)", "PpuCommand.enable",
            "VLEO_ABEP", "enable_cmd", mav_type="uint8_t"),
    Channel("abep.voltage_V", "V", "Applied screen voltage", "PpuTelemetry.voltage_V",
            "VLEO_ABEP", "voltage_V", (0.0, 3000.0), (0.0, 3100.0)),
    Channel("abep.beam_current_A", "A", "Beam current", "PpuTelemetry.beam_current_A",
            "VLEO_ABEP", "beam_current_A", (0.0, 0.05), (0.0, 0.1)),
    Channel("abep.power_W", "W", "PPU power", "PpuTelemetry.power_W",
            "VLEO_ABEP", "power_W", (0.0, 80.0), (0.0, 100.0)),
    Channel("abep.enabled", "-", "Thruster enabled (1/0)", "PpuTelemetry.enabled",
            "VLEO_ABEP", "enabled", mav_type="uint8_t"),
    Channel("abep.fault_flags", "-", "PPU fault flags", "PpuTelemetry.fault_flags",
            "VLEO_ABEP", "fault_flags", (0.0, 0.0), (0.0, 0.0), mav_type="uint32_t"),
    Channel("abep.mass_flow_kgps", "kg/s", "Thruster mass flow (52)", "TelemetryPoint",
            "VLEO_TM_POINT", "value"),
    Channel("abep.thrust_N", "N", "Thrust (54)", "TelemetryPoint", "VLEO_TM_POINT", "value"),
    Channel("abep.drag_N", "N", "Estimated drag", "TelemetryPoint", "VLEO_TM_POINT", "value"),
    Channel("power.solar_W", "W", "Solar array power (58)", "TelemetryPoint",
            "VLEO_TM_POINT", "value", (5.0, 100.0), (0.0, 105.0)),
    Channel("power.margin_W", "W", "Solar minus ABEP power", "TelemetryPoint",
            "VLEO_TM_POINT", "value", (0.0, 1e3), (-20.0, 1e3)),
    Channel("orbit.a_target_km", "km", "Target semi-major axis", "TelemetryPoint",
            "VLEO_TM_POINT", "value"),
    Channel("orbit.e_target", "-", "Target eccentricity", "TelemetryPoint",
            "VLEO_TM_POINT", "value"),
    Channel("orbit.a_err_km", "km", "Semi-major-axis error to target", "TelemetryPoint",
            "VLEO_TM_POINT", "value", (-2.0, 2.0), (-10.0, 10.0)),
    Channel("sim.real_time_factor", "-", "Simulator real-time factor", "TelemetryPoint",
            "VLEO_TM_POINT", "value"),
    # --- navigation health (fsw.app.GNC_CHANNELS)
    *_NAV_CH,
    Channel("nav.attitude_source", "-", "Attitude source: 0 none, 1 star tracker, 2 sun+mag",
            "TelemetryPoint", "VLEO_TM_POINT", "value", (1.0, 1.0), (1.0, 2.0)),
    Channel("orbit.a_mean_km", "km", "Mean semi-major axis (J2 Brouwer)", "TelemetryPoint",
            "VLEO_TM_POINT", "value", (6520.0, 6700.0), (6500.0, 6800.0)),
    Channel("orbit.e_mean", "-", "Mean eccentricity", "TelemetryPoint", "VLEO_TM_POINT",
            "value", (0.0, 0.005), (0.0, 0.02)),
    Channel("abep.voltage_unclipped_V", "V", "Orbit law (57) voltage before the 1000-3000 V clip",
            "TelemetryPoint", "VLEO_TM_POINT", "value", (1000.0, 3000.0)),
    Channel("fsw.wheels_failed_mask", "-", "Failed wheels, bit i = wheel i+1", "TelemetryPoint",
            "VLEO_TM_POINT", "value", (0.0, 0.0), (0.0, 1.0)),
    # --- actuators
    *_WHEEL_CH,
    Channel("mtq.dipole_x_Am2", "A m2", "Magnetorquer dipole x",
            "MagnetorquerCommand.dipole_B_Am2[0]", "VLEO_ACTUATORS", "mtq_x_Am2",
            (-0.28, 0.28), (-0.3, 0.3)),
    Channel("mtq.dipole_y_Am2", "A m2", "Magnetorquer dipole y",
            "MagnetorquerCommand.dipole_B_Am2[1]", "VLEO_ACTUATORS", "mtq_y_Am2",
            (-0.28, 0.28), (-0.3, 0.3)),
    Channel("mtq.dipole_z_Am2", "A m2", "Magnetorquer dipole z",
            "MagnetorquerCommand.dipole_B_Am2[2]", "VLEO_ACTUATORS", "mtq_z_Am2",
            (-0.28, 0.28), (-0.3, 0.3)),
    Channel("mtq.meas_x_Am2", "A m2", "Magnetorquer dipole produced x (GST-600)",
            "MagnetorquerStatus.dipole_B_Am2[0]", "VLEO_ACTUATORS", "mtq_meas_x_Am2",
            (-0.28, 0.28), (-0.3, 0.3)),
    Channel("mtq.meas_y_Am2", "A m2", "Magnetorquer dipole produced y (GST-600)",
            "MagnetorquerStatus.dipole_B_Am2[1]", "VLEO_ACTUATORS", "mtq_meas_y_Am2",
            (-0.28, 0.28), (-0.3, 0.3)),
    Channel("mtq.meas_z_Am2", "A m2", "Magnetorquer dipole produced z (GST-600)",
            "MagnetorquerStatus.dipole_B_Am2[2]", "VLEO_ACTUATORS", "mtq_meas_z_Am2",
            (-0.28, 0.28), (-0.3, 0.3)),
    Channel("mtq.status", "-", "Magnetorquer status bits", "MagnetorquerStatus.status",
            "VLEO_ACTUATORS", "mtq_status", mav_type="uint32_t"),
    *_SENSOR_CH,
    # --- FSW health
    Channel("fsw.mode", "-", "FSW mode (0 BOOT, 1 SAFE, 2 ACQUIRE, 3 NOMINAL)",
            "FswStatus.mode", "HEARTBEAT", "custom_mode"),
    Channel("fsw.cycle_count", "-", "FSW cycle count", "FswStatus.cycle_count",
            "VLEO_FSW", "cycle_count", mav_type="uint32_t"),
    Channel("fsw.cycle_time_ms", "ms", "FSW cycle execution time", "FswStatus.cycle_time_ns",
            "VLEO_FSW", "cycle_time_ms", (0.0, 500.0), (0.0, 900.0)),
    Channel("fsw.overruns", "-", "FSW cycle overruns", "FswStatus.overruns",
            "VLEO_FSW", "overruns", (0.0, 0.0), (0.0, 10.0), mav_type="uint32_t"),
    Channel("fsw.devices_failed", "-", "Devices reported not OK", "FswStatus.device_ok",
            "VLEO_FSW", "devices_failed", (0.0, 0.0), (0.0, 1.0), mav_type="uint8_t"),
    Channel("fsw.device_ok_mask", "-", "Device health bits in FswStatus order",
            "FswStatus.device_ok", "VLEO_FSW", "device_ok_mask", mav_type="uint32_t"),
    Channel("fsw.rejected_frames", "-", "Decoder errors (rejected device frames)",
            "FswStatus.rejected_frames", "VLEO_FSW", "rejected_frames",
            (0.0, 10.0), (0.0, 1000.0), mav_type="uint32_t"),
    # --- link (spacecraft side)
    Channel("link.backlog", "-", "Frames stored for the next contact", "link",
            "VLEO_LINK", "backlog", mav_type="uint32_t"),
    Channel("link.rejected_cmds", "-", "Commands rejected (all reasons)", "link",
            "VLEO_LINK", "rejected_total", (0.0, 0.0), (0.0, 5.0), mav_type="uint32_t"),
    # appended at the end: channel ids are positions, earlier archives keep theirs
    *_SURVIVAL_CH,
    *_REALTIME_CH,
)

BY_NAME: dict[str, Channel] = {c.name: c for c in CHANNELS}
CHANNEL_ID: dict[str, int] = {c.name: i for i, c in enumerate(CHANNELS)}
CUSTOM_BY_NAME: dict[str, CustomMessage] = {m.name: m for m in CUSTOM_MESSAGES}


def channel(name: str) -> Channel:
    """The channel called ``name``; :class:`DictionaryError` if there is none."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise DictionaryError(f"unknown telemetry channel {name!r}") from None


def channels_of(mav_msg: str) -> tuple[Channel, ...]:
    """Channels carried as fields of MAVLink message ``mav_msg`` (not TM_POINT ones)."""
    return _BY_MSG.get(mav_msg, ())


_BY_MSG: dict[str, tuple[Channel, ...]] = {}
for _c in CHANNELS:
    if _c.mav_msg != "VLEO_TM_POINT":
        _BY_MSG[_c.mav_msg] = (*_BY_MSG.get(_c.mav_msg, ()), _c)


# ----------------------------------------------------------------- commands

MODE_NAMES = {0: "BOOT", 1: "SAFE", 2: "ACQUIRE", 3: "NOMINAL"}

COMMANDS: tuple[CommandDef, ...] = (
    CommandDef("SET_MODE", 176, "Change the FSW mode (MAV_CMD_DO_SET_MODE, custom mode)",
               (Param("base_mode", "-", 1, 1, True, "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED"),
                Param("mode", "-", 1, 3, True, "1 SAFE, 2 ACQUIRE, 3 NOMINAL")),
               hazardous=True, standard=True),
    CommandDef("THRUSTER_ENABLE", CMD_ID_FIRST, "Switch the ABEP thruster on (1) or off (0)",
               (Param("enable", "-", 0, 1, True, "1 on, 0 off"),), hazardous=True),
    CommandDef("SET_VOLTAGE", CMD_ID_FIRST + 1, "Screen (acceleration) voltage set-point",
               (Param("voltage_V", "V", 1000.0, 3000.0, False, "ABEP envelope 1000-3000 V"),),
               hazardous=True),
    CommandDef("SET_ORBIT_TARGET", CMD_ID_FIRST + 2, "Orbit-maintenance targets for (57)",
               (Param("a_target_km", "km", 6528.0, 6878.0, False, "150-500 km altitude"),
                Param("e_target", "-", 0.0, 0.01, False, "target eccentricity")),
               hazardous=False),
    CommandDef("PING", CMD_ID_FIRST + 3, "No-op; the FSW acknowledges it", (), hazardous=False),
)

COMMAND_BY_NAME: dict[str, CommandDef] = {c.name: c for c in COMMANDS}
COMMAND_BY_ID: dict[int, CommandDef] = {c.mav_cmd: c for c in COMMANDS}


def command(name: str) -> CommandDef:
    """The command called ``name``; :class:`DictionaryError` if there is none."""
    try:
        return COMMAND_BY_NAME[name]
    except KeyError:
        raise DictionaryError(f"unknown command {name!r}") from None


def as_json() -> dict[str, Any]:
    """Plain-data dictionary for the console."""
    return {
        "channels": [
            {"id": i, "name": c.name, "unit": c.unit, "description": c.description,
             "yellow": c.yellow, "red": c.red, "source": c.source, "mav_msg": c.mav_msg}
            for i, c in enumerate(CHANNELS)
        ],
        "commands": [
            {"name": c.name, "mav_cmd": c.mav_cmd, "description": c.description,
             "hazardous": c.hazardous,
             "params": [{"name": p.name, "unit": p.unit, "lo": p.lo, "hi": p.hi,
                         "integer": p.integer, "description": p.description}
                        for p in c.params]}
            for c in COMMANDS
        ],
        "modes": MODE_NAMES,
    }
