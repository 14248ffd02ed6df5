"""Spacecraft dynamics of the truth simulator (MODEL.md sections 2, 5, 6, 7).

Modules: :mod:`.rigid_body` (equations of motion, numba core), :mod:`.actuators`
(wheels, magnetorquers), :mod:`.abep` (air-breathing thruster), :mod:`.power` (solar
array), :mod:`.integrators` (RK4, DOP853, orbit propagator), :mod:`.flat_plate` (aero
placeholder) and :mod:`.interfaces` (environment and aero protocols).
"""

from sim_server.dynamics.interfaces import AeroModel, EnvironmentModel, EnvSampleLike

__all__ = ["AeroModel", "EnvSampleLike", "EnvironmentModel"]
