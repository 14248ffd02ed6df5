"""Wind interface: zero wind, and the ENU -> ECEF -> ECI rotation checked against the
geodetic mapping's own derivatives."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_server.environment.winds import C_ENU2ECEF, UniformWind, WindModel, ZeroWind
from vleo_hil.gnc.frames import C_ECI2ECEF, geodetic_to_ecef, r_ECEF_to_ECI


def test_zero_wind_satisfies_protocol() -> None:
    w = ZeroWind()
    assert isinstance(w, WindModel)
    np.testing.assert_array_equal(w.wind_ENU_mps(0, 0.1, 0.2, 250e3), np.zeros(3))
    np.testing.assert_array_equal(w.wind_ECI_mps(0, np.array([7e6, 0, 0]), np.eye(3)),
                                  np.zeros(3))


def test_enu_axes_are_derivatives_of_geodetic_mapping() -> None:
    lat, lon, h = 0.7, -2.1, 250e3
    C = C_ENU2ECEF(lat, lon)
    np.testing.assert_allclose(C.T @ C, np.eye(3), atol=1e-15)
    d = 1e-7
    east = geodetic_to_ecef(lat, lon + d, h) - geodetic_to_ecef(lat, lon - d, h)
    north = geodetic_to_ecef(lat + d, lon, h) - geodetic_to_ecef(lat - d, lon, h)
    up = geodetic_to_ecef(lat, lon, h + 1.0) - geodetic_to_ecef(lat, lon, h - 1.0)
    for col, v in zip(C.T, (east, north, up), strict=True):
        np.testing.assert_allclose(col, v / np.linalg.norm(v), atol=1e-7)


def test_uniform_wind_in_eci() -> None:
    # 100 m/s eastward at (0, 0): ECEF +y; ECI = Cᵀ of that
    C = C_ECI2ECEF(2456036.5, 0.25)
    r_ECI = r_ECEF_to_ECI(geodetic_to_ecef(0.0, 0.0, 250e3), C)
    w = UniformWind(np.array([100.0, 0.0, 0.0]))
    np.testing.assert_allclose(w.wind_ECI_mps(0, r_ECI, C), C.T @ [0.0, 100.0, 0.0],
                               atol=1e-9)
    # northward at the equator is +z in both frames
    wn = UniformWind(np.array([0.0, 30.0, 0.0]))
    np.testing.assert_allclose(wn.wind_ECI_mps(0, r_ECI, C), [0.0, 0.0, 30.0], atol=1e-9)
    assert math.isclose(float(np.linalg.norm(w.wind_ECI_mps(0, r_ECI, C))), 100.0)
    with pytest.raises(ValueError, match="wind_ENU_mps_const"):
        UniformWind(np.array([1.0, 2.0]))
