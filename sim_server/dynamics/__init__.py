"""Spacecraft dynamics of the truth simulator (docs/model.md sections 2, 5, 6, 7).

Modules: :mod:`.rigid_body` (equations of motion, numba core), :mod:`.actuators`
(wheels, magnetorquers), :mod:`.abep` (air-breathing thruster), :mod:`.power` (solar
array), :mod:`.integrators` (RK4, DOP853, orbit propagator), :mod:`.flat_plate` (aero
placeholder) and :mod:`.interfaces` (environment and aero protocols).
See docs/dynamics.md.
"""

from sim_server.dynamics.abep import AbepPerformance, abep_performance
from sim_server.dynamics.actuators import (
    clip_dipole,
    magnetorquer_torque,
    wheel_motor_torques,
    wheel_rates_from_body_torque,
)
from sim_server.dynamics.flat_plate import FlatPlateAero
from sim_server.dynamics.integrators import dop853, propagate_orbit, rk4_step
from sim_server.dynamics.interfaces import AeroModel, EnvironmentModel, EnvSampleLike
from sim_server.dynamics.power import solar_array_power_W
from sim_server.dynamics.rigid_body import (
    DynamicsInputs,
    angular_momentum_ECI,
    derivatives,
    make_state,
)

__all__ = [
    "AbepPerformance",
    "AeroModel",
    "DynamicsInputs",
    "EnvSampleLike",
    "EnvironmentModel",
    "FlatPlateAero",
    "abep_performance",
    "angular_momentum_ECI",
    "clip_dipole",
    "derivatives",
    "dop853",
    "magnetorquer_torque",
    "make_state",
    "propagate_orbit",
    "rk4_step",
    "solar_array_power_W",
    "wheel_motor_torques",
    "wheel_rates_from_body_torque",
]
