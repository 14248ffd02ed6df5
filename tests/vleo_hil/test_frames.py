"""Tests of vleo_hil.gnc.frames against published values (SOFA, Vallado) and identities."""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from vleo_hil.gnc import frames


def test_era_matches_sofa_reference_value() -> None:
    # SOFA t_sofa_c.c, t_era00: iauEra00(2400000.5, 54388.0) = 0.4022837240028158102 rad
    assert frames.era_rad(2400000.5, 54388.0) == pytest.approx(0.4022837240028158102, abs=1e-12)
    # the split of the date does not matter
    assert frames.era_rad(2400000.5 + 54388.0) == pytest.approx(0.4022837240028158102, abs=1e-9)


def test_gmst82_matches_sofa_and_vallado() -> None:
    # SOFA t_gmst82: iauGmst82(2400000.5, 53736.0) = 1.754174981860675096 rad
    assert frames.gmst82_rad(2400000.5, 53736.0) == pytest.approx(1.754174981860675096, abs=1e-12)
    # Vallado (2013) Example 3-5: JD_UT1 = 2453101.827406783 -> GMST = 312.8098943 deg
    assert math.degrees(frames.gmst82_rad(2453101.827406783)) == pytest.approx(
        312.8098943, abs=2e-7)


def test_era_rate_is_omega_earth() -> None:
    d0 = frames.era_rad(2456036.5, 0.1)
    d1 = frames.era_rad(2456036.5, 0.1 + 1.0 / 86400.0)
    assert (d1 - d0) % (2 * math.pi) == pytest.approx(frames.OMEGA_EARTH_radps, rel=1e-9)


def test_leap_seconds_and_julian_dates() -> None:
    assert frames.delta_at_s(datetime(2012, 6, 30, 23, 59, 59)) == 34
    assert frames.delta_at_s(datetime(2012, 7, 1)) == 35
    assert frames.delta_at_s(datetime(2015, 6, 30, 12)) == 35
    assert frames.delta_at_s(datetime(2015, 7, 1)) == 36
    assert frames.delta_at_s(datetime(2017, 1, 1)) == 37
    with pytest.raises(ValueError, match="before 1972"):
        frames.delta_at_s(datetime(1960, 1, 1))
    # J2000.0 = 2000-01-01 12:00 -> JD 2451545.0; 2012-04-18 00:00 -> MJD 56035
    w, f = frames.jd_parts(datetime(2000, 1, 1, 12))
    assert w + f == 2451545.0
    w, f = frames.jd_parts(datetime(2012, 4, 18))
    assert w - frames.MJD_OFFSET == 56035.0 and f == 0.0


def test_time_scales_tt_and_leap_second_inside_run() -> None:
    ts = frames.TimeScales(datetime(2012, 6, 30, 23, 0, 0, tzinfo=UTC))
    # TT - UTC = 34 + 32.184 s at the epoch
    w, f = ts.jd_tt(0)
    expected = 2456108.5 + (23 * 3600 + 34 + 32.184) / 86400.0
    assert w + f == pytest.approx(expected, abs=1e-10)
    # two hours of SI time later UTC has absorbed the 2012-06-30 leap second
    assert ts.utc(7200 * 10**9) == datetime(2012, 7, 1, 0, 59, 59, tzinfo=UTC)
    # UT1 (hence the ERA) is continuous across the leap second: rate stays ω⊕
    e0, e1 = ts.era_rad(3599 * 10**9), ts.era_rad(3603 * 10**9)
    assert (e1 - e0) % (2 * math.pi) == pytest.approx(4 * frames.OMEGA_EARTH_radps, rel=1e-6)
    with pytest.raises(ValueError, match="dut1_s"):
        frames.TimeScales(datetime(2012, 1, 1), dut1_s=3.0)


def test_time_scales_era_matches_direct_julian_date() -> None:
    ts = frames.TimeScales(datetime(2013, 11, 3, 7, 21, 5, 250000))
    for t_s in (0, 1, 12345, 86400 * 17 + 3):
        w, f = frames.jd_parts(datetime(2013, 11, 3, 7, 21, 5, 250000) + timedelta(seconds=t_s))
        assert ts.era_rad(t_s * 10**9) == pytest.approx(frames.era_rad(w, f), abs=1e-11)
        assert ts.jd_ut1(t_s * 10**9) == pytest.approx(w + f, abs=1e-9)


def test_ut1_day_fraction_keeps_nanoseconds() -> None:
    ts = frames.TimeScales(datetime(2013, 3, 1))
    a = ts.era_rad(10**9)
    b = ts.era_rad(10**9 + 1_000)  # +1 µs
    assert (b - a) == pytest.approx(frames.OMEGA_EARTH_radps * 1e-6, rel=1e-3)
    ts2 = frames.TimeScales(datetime(2013, 3, 1), dut1_s=0.5)
    assert ts2.era_rad(0) - ts.era_rad(0) == pytest.approx(frames.OMEGA_EARTH_radps * 0.5,
                                                           rel=1e-6)


def test_eci_ecef_round_trip_and_transport_term() -> None:
    rng = np.random.default_rng(1)
    C = frames.C_ECI2ECEF(2456036.5, 0.3)
    np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-15)
    for _ in range(20):
        r = rng.normal(size=3) * 7e6
        v = rng.normal(size=3) * 7e3
        r_e = frames.r_ECI_to_ECEF(r, C)
        v_e = frames.v_ECI_to_ECEF(r, v, C)
        np.testing.assert_allclose(frames.r_ECEF_to_ECI(r_e, C), r, rtol=0, atol=1e-8)
        np.testing.assert_allclose(frames.v_ECEF_to_ECI(r_e, v_e, C), v, rtol=0, atol=1e-11)
    # a point fixed in ECEF has ECI velocity ω × r: finite difference of the rotation
    r_fix_e = np.array([6.6e6, 1.0e6, 2.0e5])
    dt = 1e-3
    C0 = frames.C_ECI2ECEF(2456036.5, 0.3)
    C1 = frames.C_ECI2ECEF(2456036.5, 0.3 + dt / 86400.0)
    v_num = (C1.T @ r_fix_e - C0.T @ r_fix_e) / dt
    v_ana = frames.v_ECEF_to_ECI(r_fix_e, np.zeros(3), C0)
    np.testing.assert_allclose(v_num, v_ana, rtol=1e-5)
    with pytest.raises(ValueError, match="r_ECI_m"):
        frames.r_ECI_to_ECEF(np.array([1.0, 2.0]), C)


def test_geodetic_vallado_example_3_3() -> None:
    # Vallado (2013) Example 3-3: r = [6524.834, 6862.875, 6448.296] km
    # -> φ_gd = 34.352496 deg, λ = 46.4464 deg, h_ellp = 5085.22 km
    lat, lon, h = frames.ecef_to_geodetic(np.array([6524834.0, 6862875.0, 6448296.0]))
    assert math.degrees(lat) == pytest.approx(34.352496, abs=1e-6)
    assert math.degrees(lon) == pytest.approx(46.4464, abs=1e-4)
    assert h == pytest.approx(5085.22e3, abs=10.0)


def test_geodetic_round_trip_and_special_points() -> None:
    rng = np.random.default_rng(2)
    for _ in range(200):
        lat = rng.uniform(-math.pi / 2, math.pi / 2)
        lon = rng.uniform(-math.pi, math.pi)
        h = rng.uniform(-1e4, 4e7)
        r = frames.geodetic_to_ecef(lat, lon, h)
        lat2, lon2, h2 = frames.ecef_to_geodetic(r)
        assert lat2 == pytest.approx(lat, abs=1e-12)
        if abs(lat) < math.pi / 2 - 1e-6:
            assert math.remainder(lon2 - lon, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        assert h2 == pytest.approx(h, abs=1e-6)
    # equator and pole: closed-form heights
    assert frames.ecef_to_geodetic(np.array([frames.WGS84_A_m + 250e3, 0, 0]))[2] == \
        pytest.approx(250e3, abs=1e-8)
    lat, _, h = frames.ecef_to_geodetic(np.array([0, 0, -(frames.WGS84_B_m + 100.0)]))
    assert lat == -math.pi / 2 and h == pytest.approx(100.0, abs=1e-8)
    with pytest.raises(ValueError, match="lat_rad"):
        frames.geodetic_to_ecef(2.0, 0.0, 0.0)
