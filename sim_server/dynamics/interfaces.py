"""Interfaces the truth model needs from the environment and aerodynamics packages.

They mirror ``sim_server.environment`` (``Environment``/``EnvSample``) and
``sim_server.aero`` (``AeroTable``); any object with these members works, so tests can
supply a point-mass/J2 environment and the flat-plate placeholder.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class EnvSampleLike(Protocol):
    """One environment evaluation (fields of ``sim_server.environment.EnvSample``)."""

    a_grav_ECI_mps2: FloatArray  # total gravity incl. the central term [m/s²]
    rho_kgm3: float
    n_m3: FloatArray  # (8,) O, N2, O2, He, Ar, H, N, anomalous O [1/m³]
    species_mass_kg: FloatArray  # (8,) [kg]
    wind_ECI_mps: FloatArray
    v_rel_ECI_mps: FloatArray
    B_ECI_T: FloatArray
    r_sun_ECI_m: FloatArray  # Earth -> Sun [m]
    eclipse_factor: float


class EnvironmentModel(Protocol):
    """What :class:`sim_server.truth.TruthModel` calls on the environment."""

    def evaluate(self, t_ns: int, r_ECI_m: FloatArray, v_ECI_mps: FloatArray) -> EnvSampleLike:
        """Full environment at a time and state."""
        ...

    def gravity_only(self, t_ns: int, r_ECI_m: FloatArray) -> FloatArray:
        """Total gravity acceleration in ECI [m/s²] (central term included)."""
        ...


class AeroModel(Protocol):
    """Aerodynamic force and torque (38)-(39)."""

    def force_torque(
        self, u_rel_B_mps: FloatArray, rho_kgm3: float, dr_cog_B_m: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Force [N] and torque about the CoG [N m], body axes, for a relative velocity."""
        ...
