"""Earth geometry for the link: ECI -> ECEF, station elevation (WGS84 geodetic from
vleo_hil.gnc.frames).

Earth rotation is a rotation about z by the Earth rotation angle (IERS 2010,
eq. 5.15) with UT1 = UTC: the minimum docs/model.md §2 allows (no precession,
nutation or polar motion; well below 0.1 deg for visibility and ground tracks).
Pure functions, no clock: times are simulation ``t_ns`` since a UTC run epoch.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
from numpy.typing import NDArray

from vleo_hil.gnc.frames import (
    WGS84_E2,
    WGS84_F,
    WGS84_A_m,
    ecef_to_geodetic,
    geodetic_to_ecef,
)
from vleo_hil.gnc.orbit import J2_EARTH, MU_EARTH_m3ps2

FloatArray = NDArray[np.float64]

# the one WGS-84 geodetic conversion is the core's (re-exported here for the link's users)
__all__ = [
    "WGS84_E2",
    "WGS84_F",
    "MU_EARTH_m3ps2",
    "WGS84_A_m",
    "earth_rotation_angle_rad",
    "ecef_to_geodetic",
    "eci_to_ecef",
    "elevation_rad",
    "geodetic_to_ecef",
    "julian_date",
    "propagate_two_body",
]

_J2000_JD = 2451545.0
_UNIX_JD = 2440587.5


def julian_date(epoch_utc: datetime, t_ns: int) -> float:
    """Julian date (UTC) of ``epoch_utc + t_ns`` (``epoch_utc`` timezone-aware)."""
    if epoch_utc.tzinfo is None:
        raise ValueError("epoch_utc must be timezone-aware (UTC)")
    s = epoch_utc.astimezone(UTC).timestamp() + t_ns * 1e-9
    return _UNIX_JD + s / 86400.0


def earth_rotation_angle_rad(jd_ut1: float) -> float:
    """ERA = 2π (0.7790572732640 + 1.00273781191135448 (JD − 2451545.0)), in [0, 2π)."""
    du = jd_ut1 - _J2000_JD
    frac = (0.7790572732640 + 0.00273781191135448 * du + (du % 1.0)) % 1.0
    return 2.0 * math.pi * frac


def eci_to_ecef(r_ECI_m: FloatArray, era_rad: float) -> FloatArray:
    """Rotate an ECI vector into ECEF by the Earth rotation angle (z rotation)."""
    c, s = math.cos(era_rad), math.sin(era_rad)
    x, y, z = (float(v) for v in r_ECI_m)
    return np.array([c * x + s * y, -s * x + c * y, z])


def elevation_rad(r_sat_ECEF_m: FloatArray, lat_rad: float, lon_rad: float,
                  h_m: float) -> float:
    """Elevation of the satellite above the station's local (geodetic) horizon [rad]."""
    r_st = geodetic_to_ecef(lat_rad, lon_rad, h_m)
    d = np.asarray(r_sat_ECEF_m, dtype=float) - r_st
    up = np.array([math.cos(lat_rad) * math.cos(lon_rad),
                   math.cos(lat_rad) * math.sin(lon_rad), math.sin(lat_rad)])
    n = float(np.linalg.norm(d))
    if n == 0.0:
        return math.pi / 2
    return math.asin(max(-1.0, min(1.0, float(d @ up) / n)))


def propagate_two_body(r_ECI_m: FloatArray, v_ECI_mps: FloatArray, dt_s: float,
                       n_steps: int) -> FloatArray:
    """RK4 two-body + J2 propagation; returns (n_steps + 1, 3) positions [m]."""
    J2 = J2_EARTH

    def acc(r: FloatArray) -> FloatArray:
        x, y, z = r
        rn2 = float(r @ r)
        rn = math.sqrt(rn2)
        a = -MU_EARTH_m3ps2 * r / (rn2 * rn)
        k = 1.5 * J2 * MU_EARTH_m3ps2 * WGS84_A_m**2 / rn**5
        zz = 5.0 * z * z / rn2
        return a + k * np.array([x * (zz - 1.0), y * (zz - 1.0), z * (zz - 3.0)])

    r = np.asarray(r_ECI_m, dtype=float).copy()
    v = np.asarray(v_ECI_mps, dtype=float).copy()
    out = np.empty((n_steps + 1, 3))
    out[0] = r
    h = dt_s
    for i in range(n_steps):
        k1v = acc(r)
        k1r = v
        k2v = acc(r + 0.5 * h * k1r)
        k2r = v + 0.5 * h * k1v
        k3v = acc(r + 0.5 * h * k2r)
        k3r = v + 0.5 * h * k2v
        k4v = acc(r + h * k3r)
        k4r = v + h * k3v
        r = r + h / 6.0 * (k1r + 2 * k2r + 2 * k3r + k4r)
        v = v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        out[i + 1] = r
    return out
