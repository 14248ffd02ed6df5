"""IGRF-14 evaluation vs ppigrf (its own pandas/Legendre implementation) at random
points and dates, in geocentric and geodetic form."""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta

import numpy as np
import ppigrf
import pytest

from sim_server.environment.magfield import MagneticField, decimal_year, read_shc
from vleo_hil.gnc.frames import C_ECI2ECEF, ecef_to_geodetic, r_ECEF_to_ECI


def _spherical_components(r: np.ndarray, B: np.ndarray) -> tuple[float, float, float]:
    x, y, z = r
    th = math.acos(z / np.linalg.norm(r))
    ph = math.atan2(y, x)
    e_r = np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
    e_th = np.array([math.cos(th) * math.cos(ph), math.cos(th) * math.sin(ph), -math.sin(th)])
    e_ph = np.array([-math.sin(ph), math.cos(ph), 0.0])
    return float(B @ e_r), float(B @ e_th), float(B @ e_ph)


def test_against_ppigrf_geocentric() -> None:
    rng = np.random.default_rng(11)
    mf = MagneticField()
    t0 = datetime(2012, 1, 1, tzinfo=UTC)
    for _ in range(25):
        t = t0 + timedelta(days=float(rng.uniform(0, 4 * 365)))
        t = t.replace(hour=0, minute=0, second=0, microsecond=0)  # ppigrf: naive dates
        r_km = 6371.2 + rng.uniform(150, 800)
        th = rng.uniform(1.0, 179.0)
        ph = rng.uniform(-180, 180)
        Br, Bt, Bp = (float(np.ravel(c)[0]) for c in
                      ppigrf.igrf_gc(r_km, th, ph, t.replace(tzinfo=None)))
        mf.set_epoch(t)
        r = r_km * 1e3 * np.array([math.sin(math.radians(th)) * math.cos(math.radians(ph)),
                                   math.sin(math.radians(th)) * math.sin(math.radians(ph)),
                                   math.cos(math.radians(th))])
        B_nT = mf.B_ECEF_T(r) * 1e9
        br, bt, bp = _spherical_components(r, B_nT)
        # ppigrf interpolates linearly in datetime, we in decimal year (the IGRF
        # convention); the two differ by < 1 day of secular variation (< 0.25 nT)
        assert abs(br - Br) < 0.25 and abs(bt - Bt) < 0.25 and abs(bp - Bp) < 0.25


def test_against_ppigrf_geodetic_and_eci() -> None:
    mf = MagneticField()
    t = datetime(2014, 8, 9, tzinfo=UTC)
    mf.set_epoch(t)
    C = C_ECI2ECEF(2456878.5, 0.37)
    rng = np.random.default_rng(12)
    for _ in range(10):
        r_ECEF = rng.normal(size=3)
        r_ECEF *= (6378e3 + rng.uniform(200e3, 400e3)) / np.linalg.norm(r_ECEF)
        lat, lon, h = ecef_to_geodetic(r_ECEF)
        Be, Bn, Bu = (float(np.ravel(c)[0]) for c in
                      ppigrf.igrf(math.degrees(lon), math.degrees(lat), h / 1e3,
                                  t.replace(tzinfo=None)))
        B_ECI = mf.B_ECI_T(r_ECEF_to_ECI(r_ECEF, C), C)
        B_ECEF = C @ B_ECI * 1e9
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        e = np.array([-so, co, 0.0])
        n = np.array([-sl * co, -sl * so, cl])
        u = np.array([cl * co, cl * so, sl])
        # ppigrf's geodetic conversion is approximate; agreement < 1 nT is the requirement
        assert abs(B_ECEF @ e - Be) < 1.0
        assert abs(B_ECEF @ n - Bn) < 1.0
        assert abs(B_ECEF @ u - Bu) < 1.0


def test_dipole_term_closed_form() -> None:
    # only g10: V = a³ g10 cosθ / r², so at the north pole B_r = −∂V/∂r = 2 g10 (a/r)³ < 0
    epochs, g, _ = read_shc()
    assert epochs[0] == 1900.0 and epochs[-1] == 2030.0
    k = int(np.where(epochs == 2015.0)[0][0])
    g10 = g[k, 1, 0]
    assert g10 == -29441.46
    mf = MagneticField()
    mf._g[:] = 0.0
    mf._h[:] = 0.0
    mf._g[:, 1, 0] = g10
    mf.set_epoch(datetime(2015, 1, 1))
    r = 7000e3
    B = mf.B_ECEF_T(np.array([0.0, 0.0, r])) * 1e9
    np.testing.assert_allclose(B, [0, 0, 2 * g10 * (6371.2e3 / r) ** 3], rtol=1e-13,
                               atol=1e-9)


def test_decimal_year_and_errors() -> None:
    assert decimal_year(datetime(2012, 7, 2, 0, tzinfo=UTC)) == pytest.approx(2012 + 183 / 366)
    mf = MagneticField()
    with pytest.raises(RuntimeError, match="set_epoch"):
        mf.B_ECEF_T(np.array([7e6, 0, 0]))
    with pytest.raises(ValueError, match="outside the model span"):
        mf.set_epoch(datetime(2031, 1, 1))
