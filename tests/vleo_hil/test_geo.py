"""Geometry against published values and closed forms."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
import pytest

from vleo_hil.gnc import geo
from vleo_hil.gnc.visibility import Station, predict_passes


def test_era_at_j2000_and_one_sidereal_day() -> None:
    # IERS Conventions 2010 (5.15): ERA(J2000.0) = 2π·0.7790572732640 rad = 280.46061837504°
    jd = geo.julian_date(datetime(2000, 1, 1, 12, tzinfo=UTC), 0)
    assert jd == pytest.approx(2451545.0, abs=1e-9)
    assert math.degrees(geo.earth_rotation_angle_rad(jd)) == pytest.approx(280.46061837504,
                                                                            abs=1e-8)
    # one sidereal rotation later the angle is the same: 1 / 1.00273781191135448 days
    jd2 = jd + 1.0 / 1.00273781191135448
    # (a double JD resolves ~5e-10 day, i.e. ~3e-9 rad of ERA)
    assert geo.earth_rotation_angle_rad(jd2) == pytest.approx(geo.earth_rotation_angle_rad(jd),
                                                              abs=1e-8)


def test_naive_epoch_rejected() -> None:
    with pytest.raises(ValueError, match="timezone-aware"):
        geo.julian_date(datetime(2012, 4, 18), 0)


@pytest.mark.parametrize(("lat", "lon", "h"), [(0, 0, 0), (41.978, 13.604, 680),
                                               (-89.9, 170, 250e3), (60, -120, 400e3),
                                               (-33.3, 300, 1e3)])
def test_geodetic_round_trip(lat: float, lon: float, h: float) -> None:
    r = geo.geodetic_to_ecef(math.radians(lat), math.radians(lon), h)
    la, lo, hh = geo.ecef_to_geodetic(r)
    assert math.degrees(la) == pytest.approx(lat, abs=1e-9)
    assert math.cos(lo - math.radians(lon)) == pytest.approx(1.0, abs=1e-12)
    assert hh == pytest.approx(h, abs=1e-6)


def test_wgs84_axes() -> None:
    assert np.allclose(geo.geodetic_to_ecef(0, 0, 0), [6378137.0, 0, 0])
    # polar radius b = a (1 - f) = 6356752.314245 m (WGS84)
    assert geo.geodetic_to_ecef(math.pi / 2, 0, 0)[2] == pytest.approx(6356752.314245, abs=1e-5)


def test_elevation_overhead_and_horizon() -> None:
    lat, lon = math.radians(41.978), math.radians(13.604)
    up = geo.geodetic_to_ecef(lat, lon, 500e3)
    assert math.degrees(geo.elevation_rad(up, lat, lon, 0.0)) == pytest.approx(90.0, abs=1e-6)
    anti = geo.geodetic_to_ecef(-lat, lon + math.pi, 500e3)
    assert geo.elevation_rad(anti, lat, lon, 0.0) < 0


def test_j2_equatorial_circular_orbit_rate() -> None:
    """Closed form: on an equatorial circle the J2 radial pull is μ/r² (1 + 1.5 J2 (R/r)²)."""
    J2 = 1.08262668e-3
    r0 = 6621e3
    v0 = math.sqrt(geo.MU_EARTH_m3ps2 / r0 * (1 + 1.5 * J2 * (geo.WGS84_A_m / r0) ** 2))
    period = 2 * math.pi * r0 / v0
    n = 400
    rs = geo.propagate_two_body(np.array([r0, 0, 0]), np.array([0, v0, 0]), period / n, n)
    # RK4 error at 400 steps per orbit is cm-level; ignoring J2 would miss by ~20 km
    assert np.abs(np.linalg.norm(rs, axis=1) - r0).max() < 0.1
    assert rs[-1] == pytest.approx([r0, 0, 0], abs=0.5)


def test_predicted_passes_match_brute_force_elevation() -> None:
    st = Station(lat_deg=78.23, lon_deg=15.39, alt_m=500, mask_deg=5)  # Svalbard: polar passes
    epoch = datetime(2012, 4, 18, tzinfo=UTC)
    inc = math.radians(96.5)
    r0 = 6621e3
    v = math.sqrt(geo.MU_EARTH_m3ps2 / r0)
    r = np.array([r0, 0.0, 0.0])
    vv = np.array([0.0, v * math.cos(inc), v * math.sin(inc)])
    passes = predict_passes(st, r, vv, 0, epoch, horizon_s=6 * 3600, step_s=20)
    assert len(passes) >= 3
    # independent check: 2-s sampling of the same trajectory
    rs = geo.propagate_two_body(r, vv, 2.0, 3 * 3600)
    vis = [st.visible(rs[i], int(i * 2e9), epoch) for i in range(len(rs))]
    for p in passes:
        i0 = round(p.aos_t_ns / 2e9)
        i1 = round(p.los_t_ns / 2e9)
        if i1 >= len(vis) - 3:
            continue
        assert vis[i0 + 3] and vis[i1 - 3]
        assert not vis[i0 - 3] and not vis[i1 + 3]
        assert 5.0 <= p.max_elevation_deg <= 90.0


def test_station_validates() -> None:
    with pytest.raises(ValueError, match="lat_deg"):
        Station(lat_deg=91)
