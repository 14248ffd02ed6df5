<?xml version="1.0"?>
<mavlink>
  <!-- vleo-hil dialect. GENERATED from icd/teledict.py by
       `python -m icd.dialect`; do not edit by hand. -->
  <!-- message id range 42100 - 42199 (42000-42001 are icarous.xml) -->
  <include>common.xml</include>
  <version>3</version>
  <dialect>42</dialect>
  <enums>
    <enum name="MAV_CMD">
      <entry value="42150" name="VLEO_CMD_THRUSTER_ENABLE" hasLocation="false" isDestination="false">
        <description>Switch the ABEP thruster on (1) or off (0) (hazardous)</description>
        <param index="1" label="enable" minValue="0" maxValue="1">1 on, 0 off</param>
        <param index="2" reserved="true" default="0"/>
        <param index="3" reserved="true" default="0"/>
        <param index="4" reserved="true" default="0"/>
        <param index="5" reserved="true" default="0"/>
        <param index="6" reserved="true" default="0"/>
        <param index="7" reserved="true" default="0"/>
      </entry>
      <entry value="42151" name="VLEO_CMD_SET_VOLTAGE" hasLocation="false" isDestination="false">
        <description>Screen (acceleration) voltage set-point (hazardous)</description>
        <param index="1" label="voltage_V" units="V" minValue="1000" maxValue="3000">ABEP envelope 1000-3000 V</param>
        <param index="2" reserved="true" default="0"/>
        <param index="3" reserved="true" default="0"/>
        <param index="4" reserved="true" default="0"/>
        <param index="5" reserved="true" default="0"/>
        <param index="6" reserved="true" default="0"/>
        <param index="7" reserved="true" default="0"/>
      </entry>
      <entry value="42152" name="VLEO_CMD_SET_ORBIT_TARGET" hasLocation="false" isDestination="false">
        <description>Orbit-maintenance targets for (57)</description>
        <param index="1" label="a_target_km" units="km" minValue="6528" maxValue="6878">150-500 km altitude</param>
        <param index="2" label="e_target" minValue="0" maxValue="0.01">target eccentricity</param>
        <param index="3" reserved="true" default="0"/>
        <param index="4" reserved="true" default="0"/>
        <param index="5" reserved="true" default="0"/>
        <param index="6" reserved="true" default="0"/>
        <param index="7" reserved="true" default="0"/>
      </entry>
      <entry value="42153" name="VLEO_CMD_PING" hasLocation="false" isDestination="false">
        <description>No-op; the FSW acknowledges it</description>
        <param index="1" reserved="true" default="0"/>
        <param index="2" reserved="true" default="0"/>
        <param index="3" reserved="true" default="0"/>
        <param index="4" reserved="true" default="0"/>
        <param index="5" reserved="true" default="0"/>
        <param index="6" reserved="true" default="0"/>
        <param index="7" reserved="true" default="0"/>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="42100" name="VLEO_ABEP">
      <description>Air-breathing electric propulsion: commanded and applied state (PPU).</description>
      <field type="uint64_t" name="t_ns" units="ns">Sample time, simulation ns since the run epoch</field>
      <field type="float" name="voltage_cmd_V" units="V">Commanded screen voltage [abep.voltage_cmd_V]</field>
      <field type="uint8_t" name="enable_cmd">Thruster enable commanded (1/0) [abep.enable_cmd]</field>
      <field type="float" name="voltage_V" units="V">Applied screen voltage [abep.voltage_V]</field>
      <field type="float" name="beam_current_A" units="A">Beam current [abep.beam_current_A]</field>
      <field type="float" name="power_W" units="W">PPU power [abep.power_W]</field>
      <field type="uint8_t" name="enabled">Thruster enabled (1/0) [abep.enabled]</field>
      <field type="uint32_t" name="fault_flags">PPU fault flags [abep.fault_flags]</field>
    </message>
    <message id="42101" name="VLEO_ORBIT">
      <description>FSW orbit estimate in ECI and osculating elements.</description>
      <field type="uint64_t" name="t_ns" units="ns">Sample time, simulation ns since the run epoch</field>
      <field type="double" name="r_ECI_x_m" units="m">Position x ECI [orbit.rx_m]</field>
      <field type="double" name="r_ECI_y_m" units="m">Position y ECI [orbit.ry_m]</field>
      <field type="double" name="r_ECI_z_m" units="m">Position z ECI [orbit.rz_m]</field>
      <field type="double" name="v_ECI_x_mps" units="m/s">Velocity x ECI [orbit.vx_mps]</field>
      <field type="double" name="v_ECI_y_mps" units="m/s">Velocity y ECI [orbit.vy_mps]</field>
      <field type="double" name="v_ECI_z_mps" units="m/s">Velocity z ECI [orbit.vz_mps]</field>
      <field type="double" name="a_km" units="km">Osculating semi-major axis [orbit.a_km]</field>
      <field type="float" name="e">Osculating eccentricity [orbit.e]</field>
    </message>
    <message id="42102" name="VLEO_ACTUATORS">
      <description>Reaction wheel (4, pyramid) and magnetorquer state.</description>
      <field type="uint64_t" name="t_ns" units="ns">Sample time, simulation ns since the run epoch</field>
      <field type="float" name="rw0_speed_rpm" units="rpm">Wheel 0 speed [rw0.speed_rpm]</field>
      <field type="float" name="rw0_torque_Nm" units="N m">Wheel 0 torque [rw0.torque_Nm]</field>
      <field type="float" name="rw0_current_A" units="A">Wheel 0 current [rw0.current_A]</field>
      <field type="float" name="rw0_torque_cmd_Nm" units="N m">Wheel 0 commanded torque [rw0.torque_cmd_Nm]</field>
      <field type="float" name="rw1_speed_rpm" units="rpm">Wheel 1 speed [rw1.speed_rpm]</field>
      <field type="float" name="rw1_torque_Nm" units="N m">Wheel 1 torque [rw1.torque_Nm]</field>
      <field type="float" name="rw1_current_A" units="A">Wheel 1 current [rw1.current_A]</field>
      <field type="float" name="rw1_torque_cmd_Nm" units="N m">Wheel 1 commanded torque [rw1.torque_cmd_Nm]</field>
      <field type="float" name="rw2_speed_rpm" units="rpm">Wheel 2 speed [rw2.speed_rpm]</field>
      <field type="float" name="rw2_torque_Nm" units="N m">Wheel 2 torque [rw2.torque_Nm]</field>
      <field type="float" name="rw2_current_A" units="A">Wheel 2 current [rw2.current_A]</field>
      <field type="float" name="rw2_torque_cmd_Nm" units="N m">Wheel 2 commanded torque [rw2.torque_cmd_Nm]</field>
      <field type="float" name="rw3_speed_rpm" units="rpm">Wheel 3 speed [rw3.speed_rpm]</field>
      <field type="float" name="rw3_torque_Nm" units="N m">Wheel 3 torque [rw3.torque_Nm]</field>
      <field type="float" name="rw3_current_A" units="A">Wheel 3 current [rw3.current_A]</field>
      <field type="float" name="rw3_torque_cmd_Nm" units="N m">Wheel 3 commanded torque [rw3.torque_cmd_Nm]</field>
      <field type="float" name="mtq_x_Am2" units="A m2">Magnetorquer dipole x [mtq.dipole_x_Am2]</field>
      <field type="float" name="mtq_y_Am2" units="A m2">Magnetorquer dipole y [mtq.dipole_y_Am2]</field>
      <field type="float" name="mtq_z_Am2" units="A m2">Magnetorquer dipole z [mtq.dipole_z_Am2]</field>
      <field type="float" name="mtq_meas_x_Am2" units="A m2">Magnetorquer dipole produced x (GST-600) [mtq.meas_x_Am2]</field>
      <field type="float" name="mtq_meas_y_Am2" units="A m2">Magnetorquer dipole produced y (GST-600) [mtq.meas_y_Am2]</field>
      <field type="float" name="mtq_meas_z_Am2" units="A m2">Magnetorquer dipole produced z (GST-600) [mtq.meas_z_Am2]</field>
      <field type="uint32_t" name="mtq_status">Magnetorquer status bits [mtq.status]</field>
    </message>
    <message id="42103" name="VLEO_FSW">
      <description>FSW health: cycle timing, overruns, device health, decoder errors.</description>
      <field type="uint64_t" name="t_ns" units="ns">Sample time, simulation ns since the run epoch</field>
      <field type="uint32_t" name="cycle_count">FSW cycle count [fsw.cycle_count]</field>
      <field type="float" name="cycle_time_ms" units="ms">FSW cycle execution time [fsw.cycle_time_ms]</field>
      <field type="uint32_t" name="overruns">FSW cycle overruns [fsw.overruns]</field>
      <field type="uint8_t" name="devices_failed">Devices reported not OK [fsw.devices_failed]</field>
      <field type="uint32_t" name="device_ok_mask">Device health bits in FswStatus order [fsw.device_ok_mask]</field>
      <field type="uint32_t" name="rejected_frames">Decoder errors (rejected device frames) [fsw.rejected_frames]</field>
    </message>
    <message id="42104" name="VLEO_TM_POINT">
      <description>One value of one dictionary channel (vleo_hil.messages.TelemetryPoint).</description>
      <field type="uint64_t" name="t_ns" units="ns">Sample time, simulation ns since the run epoch</field>
      <field type="uint16_t" name="channel_id">Index of the channel in the dictionary</field>
      <field type="uint32_t" name="seq">Sequence number of the point</field>
      <field type="double" name="value">Value in the unit of the channel</field>
    </message>
    <message id="42105" name="VLEO_LINK">
      <description>Spacecraft side of the link: counters for gap accounting and security.</description>
      <field type="uint64_t" name="t_ns" units="ns">Sample time, simulation ns since the run epoch</field>
      <field type="uint32_t" name="tx_count">Frames sent since start (incl. this one)</field>
      <field type="uint32_t" name="dropped_overflow">Stored frames lost to overflow</field>
      <field type="uint32_t" name="accepted">Commands accepted</field>
      <field type="uint32_t" name="rejected_unsigned">Unsigned commands rejected</field>
      <field type="uint32_t" name="rejected_badsig">Wrong-key commands rejected</field>
      <field type="uint32_t" name="rejected_replay">Replayed commands rejected</field>
      <field type="uint32_t" name="rejected_range">Out-of-range commands rejected</field>
      <field type="uint32_t" name="uplink_dropped">Uplink datagrams dropped by the kernel (receive buffer full)</field>
      <field type="uint32_t" name="uplink_errors">Uplink datagrams without a valid frame</field>
      <field type="uint32_t" name="key_id">First 4 bytes of SHA-256 of the signing key in use (0: unsigned)</field>
      <field type="uint8_t" name="signing">1: uplink signatures checked; 0: running --unsigned</field>
      <field type="uint32_t" name="backlog">Frames stored for the next contact [link.backlog]</field>
      <field type="uint32_t" name="rejected_total">Commands rejected (all reasons) [link.rejected_cmds]</field>
    </message>
    <message id="42106" name="VLEO_ATT_ERR">
      <description>Attitude error w.r.t. the VNB frame.</description>
      <field type="uint64_t" name="t_ns" units="ns">Sample time, simulation ns since the run epoch</field>
      <field type="float" name="q_VNB2B_0">q_VNB2B scalar part [att.err_q0]</field>
      <field type="float" name="q_VNB2B_1">q_VNB2B x [att.err_q1]</field>
      <field type="float" name="q_VNB2B_2">q_VNB2B y [att.err_q2]</field>
      <field type="float" name="q_VNB2B_3">q_VNB2B z [att.err_q3]</field>
      <field type="float" name="pointing_err_deg" units="deg">Pointing error 2 acos|q0| of q_VNB2B [att.pointing_err_deg]</field>
    </message>
    <message id="42107" name="VLEO_SENSORS">
      <description>Attitude sensor health: star trackers and sun sensors (latest of each).</description>
      <field type="uint64_t" name="t_ns" units="ns">Sample time, simulation ns since the run epoch</field>
      <field type="uint8_t" name="st0_valid">Star tracker 0 solution valid (1/0) [st0.valid]</field>
      <field type="uint8_t" name="st0_star_count">Star tracker 0 stars used [st0.star_count]</field>
      <field type="uint8_t" name="fss0_valid">Sun sensor 0 valid (1/0) [fss0.valid]</field>
      <field type="uint8_t" name="st1_valid">Star tracker 1 solution valid (1/0) [st1.valid]</field>
      <field type="uint8_t" name="st1_star_count">Star tracker 1 stars used [st1.star_count]</field>
      <field type="uint8_t" name="fss1_valid">Sun sensor 1 valid (1/0) [fss1.valid]</field>
    </message>
    <message id="42108" name="VLEO_EVENT">
      <description>A typed FSW event (icd/events.py); its text goes down as STATUSTEXT.</description>
      <field type="uint64_t" name="t_ns" units="ns">Sample time, simulation ns since the run epoch</field>
      <field type="uint16_t" name="event_id">Event kind (icd.events.KINDS id)</field>
      <field type="uint8_t" name="severity">MAV_SEVERITY of the event</field>
      <field type="char[230]" name="values">The field values as a compact JSON array, in the kind's field order</field>
    </message>
  </messages>
</mavlink>
