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
    """One environment evaluation (read-only fields of ``sim_server.environment.EnvSample``)."""

    @property
    def a_grav_ECI_mps2(self) -> FloatArray:
        """Total gravity incl. the central term [m/s²], ECI."""
        ...

    @property
    def n_m3(self) -> FloatArray:
        """(8,) number densities O, N2, O2, He, Ar, H, N, anomalous O [1/m³]."""
        ...

    @property
    def species_mass_kg(self) -> FloatArray:
        """(8,) particle masses [kg]."""
        ...

    @property
    def wind_ECI_mps(self) -> FloatArray:
        """Wind [m/s], ECI."""
        ...

    @property
    def B_ECI_T(self) -> FloatArray:
        """Magnetic field [T], ECI."""
        ...

    @property
    def r_sun_ECI_m(self) -> FloatArray:
        """Earth -> Sun [m], ECI."""
        ...

    @property
    def eclipse_factor(self) -> float:
        """1 sunlit, 0 in shadow."""
        ...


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
