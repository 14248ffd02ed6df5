"""Flight-software control laws as pure functions: attitude PD (42), wheel allocation
(44), magnetorquer unloading (47)-(49), SAFE rate damping, ABEP voltage law (57)."""

from fsw.control.actuators import (
    Allocation,
    allocate_wheels,
    bdot_dipole,
    gyro_damping_dipole,
    rate_damping_torque,
    unloading_dipole,
)
from fsw.control.attitude import (
    C_RW,
    PAPER,
    PRESETS,
    TUNED,
    AttitudeGains,
    attitude_torque,
    gains_for,
    predicted_damping,
)
from fsw.control.orbit_law import OrbitLawParams, OrbitLawState, VoltageCommand, voltage_step

__all__ = [
    "C_RW",
    "PAPER",
    "PRESETS",
    "TUNED",
    "Allocation",
    "AttitudeGains",
    "OrbitLawParams",
    "OrbitLawState",
    "VoltageCommand",
    "allocate_wheels",
    "attitude_torque",
    "bdot_dipole",
    "gains_for",
    "gyro_damping_dipole",
    "predicted_damping",
    "rate_damping_torque",
    "unloading_dipole",
    "voltage_step",
]
