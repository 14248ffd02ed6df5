"""Neutral wind models behind one interface (docs/model.md section 3, u_HW).

HWM14 is the target model; no HWM14 build installs for this Python, so :class:`ZeroWind`
is the implementation shipped now (see docs/environment.md for what HWM14 would take).
A wind is the horizontal velocity of the air relative to the rotating Earth, given in the
local East-North-Up frame; :meth:`WindModel.wind_ECI_mps` rotates it into ECI axes (no
transport term: the co-rotation is added in
:func:`sim_server.environment.atmosphere.relative_velocity_ECI`).
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from vleo_hil.gnc.frames import ecef_to_geodetic

FloatArray = NDArray[np.float64]


def C_ENU2ECEF(lat_rad: float, lon_rad: float) -> FloatArray:
    """Matrix whose columns are the East, North, Up unit vectors in ECEF (geodetic)."""
    sl, cl = math.sin(lat_rad), math.cos(lat_rad)
    so, co = math.sin(lon_rad), math.cos(lon_rad)
    return np.array([[-so, -sl * co, cl * co],
                     [co, -sl * so, cl * so],
                     [0.0, cl, sl]])


@runtime_checkable
class WindModel(Protocol):
    """Neutral wind interface."""

    def wind_ENU_mps(self, t_ns: int, lat_rad: float, lon_rad: float, alt_m: float
                     ) -> FloatArray:
        """Wind [m/s] in local East-North-Up axes at geodetic lat/lon [rad], height [m]."""
        ...

    def wind_ECI_mps(self, t_ns: int, r_ECI_m: FloatArray, C_ECI2ECEF: FloatArray
                     ) -> FloatArray:
        """Wind [m/s] relative to the rotating Earth, components in ECI axes."""
        ...


class WindModelBase:
    """Implements :meth:`wind_ECI_mps` from :meth:`wind_ENU_mps`; subclass and override."""

    def wind_ENU_mps(self, t_ns: int, lat_rad: float, lon_rad: float, alt_m: float
                     ) -> FloatArray:
        """Wind [m/s] in ENU axes."""
        raise NotImplementedError

    def wind_ECI_mps(self, t_ns: int, r_ECI_m: FloatArray, C_ECI2ECEF: FloatArray
                     ) -> FloatArray:
        """Wind [m/s] in ECI axes: Cᵀ C_ENU2ECEF u_ENU."""
        C = np.asarray(C_ECI2ECEF, dtype=float)
        r_ECEF = C @ np.asarray(r_ECI_m, dtype=float)
        lat, lon, h = ecef_to_geodetic(r_ECEF)
        return C.T @ (C_ENU2ECEF(lat, lon) @ self.wind_ENU_mps(t_ns, lat, lon, h))


class ZeroWind(WindModelBase):
    """No wind (the documented substitute for HWM14)."""

    def wind_ENU_mps(self, t_ns: int, lat_rad: float, lon_rad: float, alt_m: float
                     ) -> FloatArray:
        """Always [0, 0, 0] m/s."""
        return np.zeros(3)

    def wind_ECI_mps(self, t_ns: int, r_ECI_m: FloatArray, C_ECI2ECEF: FloatArray
                     ) -> FloatArray:
        """Always [0, 0, 0] m/s (shortcut, no geodetic conversion)."""
        return np.zeros(3)


class UniformWind(WindModelBase):
    """A constant ENU wind everywhere (for tests and sensitivity runs).

    Parameters
    ----------
    wind_ENU_mps_const : array (3,)
        East, North, Up wind [m/s].
    """

    def __init__(self, wind_ENU_mps_const: FloatArray) -> None:
        w = np.asarray(wind_ENU_mps_const, dtype=float)
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            raise ValueError(f"wind_ENU_mps_const must be a finite (3,) vector, got {w!r}")
        self._w = w.copy()

    def wind_ENU_mps(self, t_ns: int, lat_rad: float, lon_rad: float, alt_m: float
                     ) -> FloatArray:
        """The constant wind [m/s]."""
        return self._w.copy()
