"""NRLMSISE-00 via pymsis vs the C model (nrlmsise00), index look-up vs file rows by hand,
the cached path's error, and the co-rotating relative velocity."""

from __future__ import annotations

import itertools
import math
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
from nrlmsise00 import msise_model

from sim_server.environment.atmosphere import (
    SPECIES,
    Atmosphere,
    SPECIES_MASS_kg,
    msis00_raw,
    relative_velocity_ECI,
)
from sim_server.environment.spaceweather import SW_FILE, SpaceWeather, SpaceWeatherRangeError
from vleo_hil.gnc.frames import OMEGA_EARTH_radps, TimeScales, geodetic_to_ecef


@pytest.fixture(scope="module")
def sw() -> SpaceWeather:
    return SpaceWeather()


def test_indices_by_hand_2012_04_18(sw: SpaceWeather) -> None:
    # SW-All.csv rows (DATE, AP1..AP8, AP_AVG, F10.7_OBS, F10.7_OBS_CENTER81):
    # 2012-04-15: 4,6,4,4,5,4,7,4 | 5 | 101.7 | 117.1
    # 2012-04-16: 5,5,2,2,5,5,5,6 | 4 | 107.9 | 116.7
    # 2012-04-17: 5,2,9,9,9,9,18,9 | 9 | 113.8 | 116.4
    # 2012-04-18: 18,12,12,5,6,5,4,5 | 8 | 121.5 | 116.0
    ind = sw.indices(datetime(2012, 4, 18, 6, 30))
    assert ind.f107_sfu == 113.8  # previous day
    assert ind.f107a_sfu == 116.0  # centred on the day
    assert ind.ap[0] == 8.0  # daily Ap
    assert ind.ap[1:5] == (12.0, 12.0, 18.0, 9.0)  # 06-09 h, 03-06 h, 00-03 h, 21-24 h (17th)
    assert ind.ap[5] == pytest.approx((18 + 9 + 9 + 9 + 9 + 2 + 5 + 6) / 8)
    assert ind.ap[6] == pytest.approx((5 + 5 + 5 + 2 + 2 + 5 + 5 + 4) / 8)


def test_indices_by_hand_2014_07_01(sw: SpaceWeather) -> None:
    # 2014-06-30: 15,4,3,2,3,5,4,3 | 5 | 140.5 | 128.2
    # 2014-07-01: 3,5,3,2,2,3,2,2 | 3 | 151.8 | 128.2
    ind = sw.indices(datetime(2014, 7, 1, 1, 0, tzinfo=UTC))
    assert (ind.f107_sfu, ind.f107a_sfu) == (140.5, 128.2)
    assert ind.ap[:5] == (3.0, 3.0, 3.0, 4.0, 5.0)


def test_indices_match_pymsis_utils_on_the_same_file(sw: SpaceWeather) -> None:
    import pymsis.utils as pu

    pu.use_space_weather_file(SW_FILE)  # a custom file: pymsis never downloads
    rng = np.random.default_rng(3)
    t0 = datetime(2012, 4, 18)
    for _ in range(40):
        t = t0 + timedelta(seconds=float(rng.uniform(0, 1109 * 86400.0)))
        t = t.replace(microsecond=0)
        f107, f107a, ap = pu.get_f107_ap(np.datetime64(t))
        ind = sw.indices(t)
        assert ind.f107_sfu == pytest.approx(float(f107[0]), abs=1e-9)
        assert ind.f107a_sfu == pytest.approx(float(f107a[0]), abs=1e-9)
        np.testing.assert_allclose(ind.ap, ap[0], rtol=1e-12)


def test_range_errors_name_the_dates(sw: SpaceWeather) -> None:
    with pytest.raises(SpaceWeatherRangeError, match="2025-03-24"):
        sw.indices(datetime(2030, 1, 1))
    with pytest.raises(SpaceWeatherRangeError, match="1957-10-04"):
        sw.indices(datetime(1957, 10, 2))
    sw.check_range(datetime(2012, 4, 18), datetime(2015, 5, 1))


def _c_model(t: datetime, lat: float, lon: float, alt: float, sw: SpaceWeather
             ) -> tuple[np.ndarray, float, float]:
    ind = sw.indices(t)
    flags = [1] * 24  # flags[0] = 1: SI output (m^-3, kg/m^3); all effects on, daily Ap
    d, temps = msise_model(t, alt, lat, lon, ind.f107a_sfu, ind.f107_sfu, ind.ap[0],
                           flags=flags, method="gtd7d")
    # C order: He, O, N2, O2, Ar, rho, H, N, anomalous O
    n = np.array([d[1], d[2], d[3], d[0], d[4], d[6], d[7], d[8]])
    return n, d[5], temps[1]


def test_pymsis_matches_c_model(sw: SpaceWeather) -> None:
    """pymsis' NRLMSISE-00 is the original single-precision Fortran (float32 output, eps
    6e-8); with log-densities of ~30 its relative agreement with the double-precision C
    port is ~1e-7 typically and up to a few 1e-5 at worst on this grid, so a 1e-6
    agreement holds for the median, not for every point (see docs/environment.md).
    Exactly z = 200 km is avoided: there the C port's He differs by 2e-3 (a boundary
    branch of that port; 199.9 and 200.1 km agree to 1e-6)."""
    dates = [datetime(2012, 4, 18, 0, 0), datetime(2013, 1, 7, 13, 47, 11),
             datetime(2014, 2, 19, 6, 5, 3), datetime(2015, 4, 30, 22, 30)]
    lats, lons, alts = (-75.0, -20.0, 0.0, 33.0, 80.0), (-150.0, 0.0, 95.0), \
        (130.0, 180.0, 230.0, 270.0, 320.0, 450.0, 600.0)
    all_rel = []
    for t in dates:
        ind = sw.indices(t)
        pts = list(itertools.product(lats, lons, alts))
        rows = msis00_raw(t, np.array([p[0] for p in pts]), np.array([p[1] for p in pts]),
                          np.array([p[2] for p in pts]), ind)
        for (lat, lon, alt), row in zip(pts, rows, strict=True):
            n_c, rho_c, T_c = _c_model(t, lat, lon, alt, sw)
            n_py = row[[3, 1, 2, 4, 6, 5, 7, 8]]
            rel = np.abs(n_py - n_c) / n_c
            all_rel.append(rel)
            assert np.all(rel < 1e-4), (t, lat, lon, alt, dict(zip(SPECIES, rel, strict=True)))
            assert row[0] == pytest.approx(rho_c, rel=2e-5)
            assert row[10] == pytest.approx(T_c, rel=1e-5)
    rel_all = np.array(all_rel)
    assert float(np.median(rel_all)) < 1e-6
    assert float(np.median(rel_all)) > 0.0  # really two different builds


def test_mass_density_is_sum_of_species(sw: SpaceWeather) -> None:
    atm = Atmosphere(TimeScales(datetime(2013, 5, 1)), sw)
    for alt in (180e3, 250e3, 400e3):
        s = atm.sample(3600 * 10**9, geodetic_to_ecef(0.3, 1.0, alt))
        # MSIS sums with 1.66e-24 g x integer mass numbers; ours uses atomic weights
        assert float(s.n_m3 @ SPECIES_MASS_kg) == pytest.approx(s.rho_kgm3, rel=3e-3)
        assert 500.0 < s.T_K < 2500.0


def _circular_orbit_ecef(t_s: float) -> np.ndarray:
    """250 km circular polar orbit with the Earth turning under it (ECEF)."""
    a = 6378137.0 + 250e3
    n = math.sqrt(3.986004415e14 / a**3)
    u = n * t_s
    r_eci = a * np.array([math.cos(u), 0.0, math.sin(u)])
    th = OMEGA_EARTH_radps * t_s
    c, s = math.cos(th), math.sin(th)
    return np.array([c * r_eci[0] + s * r_eci[1], -s * r_eci[0] + c * r_eci[1], r_eci[2]])


@pytest.mark.parametrize(("interval_s", "tol", "tol_n"), [(10.0, 5e-4, 1e-3),
                                                         (60.0, 5e-3, 2e-2)])
def test_cached_path_error_along_an_orbit(sw: SpaceWeather, interval_s: float,
                                          tol: float, tol_n: float) -> None:
    """Measured on this orbit: rho 2.0e-4 (10 s) and 3.3e-3 (60 s); O, N2, O2, He, Ar
    4.7e-4 and 1.2e-2 (documented in docs/environment.md)."""
    ts = TimeScales(datetime(2012, 4, 18))
    direct = Atmosphere(ts, sw)
    cached = Atmosphere(ts, sw, update_interval_s=interval_s)
    worst = worst_n = 0.0
    for k in range(0, 5400, 7):
        t_ns = k * 10**9
        r = _circular_orbit_ecef(float(k))
        a, b = direct.sample(t_ns, r), cached.sample(t_ns, r)
        worst = max(worst, abs(b.rho_kgm3 / a.rho_kgm3 - 1.0))
        worst_n = max(worst_n, float(np.max(np.abs(b.n_m3[:5] / a.n_m3[:5] - 1.0))))
    assert worst < tol
    assert worst_n < tol_n
    assert cached.msis_calls <= 5400 / interval_s + 2


def test_relative_velocity_corotating_switch() -> None:
    r = np.array([6.6e6, 0.0, 0.0])
    v = np.array([0.0, 7.7e3, 0.0])
    w = np.array([0.0, 0.0, 1.0])
    co = relative_velocity_ECI(r, v, w, corotating=True)
    np.testing.assert_allclose(co, [0.0, 7.7e3 - OMEGA_EARTH_radps * 6.6e6, -1.0], rtol=1e-15)
    np.testing.assert_array_equal(relative_velocity_ECI(r, v, w, corotating=False),
                                  [0.0, 7.7e3, -1.0])
    # general position: the difference is ω × r
    r2 = np.array([1e6, -6e6, 2e6])
    d = relative_velocity_ECI(r2, v, w, False) - relative_velocity_ECI(r2, v, w, True)
    np.testing.assert_allclose(d, np.cross([0, 0, OMEGA_EARTH_radps], r2), rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="v_ECI_mps"):
        relative_velocity_ECI(r, np.array([1.0, math.nan, 0.0]), w)


def test_atmosphere_bad_interval() -> None:
    with pytest.raises(ValueError, match="update_interval_s"):
        Atmosphere(TimeScales(datetime(2013, 1, 1)), SpaceWeather(), update_interval_s=-1.0)
