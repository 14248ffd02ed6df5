"""Sun: analytic vs DE421, DE421 sanity (distance extrema), eclipse entry/exit against
an independent ellipsoid-projection computation, and the dawn-dusk orbit of docs/model.md."""

from __future__ import annotations

import math
from datetime import datetime

import numpy as np
import pytest
from scipy.optimize import brentq

from sim_server.environment.sun import (
    AU_m,
    Ephemeris421,
    SunModel,
    eclipse_factor,
    sun_analytic_ECI_m,
)
from vleo_hil.gnc.frames import TimeScales, WGS84_A_m, WGS84_B_m

MU = 3.986004415e14


@pytest.fixture(scope="module")
def eph() -> Ephemeris421:
    return Ephemeris421()


def test_analytic_sun_vs_de421_2012_2015(eph: Ephemeris421) -> None:
    worst_deg = worst_r = 0.0
    for jd in np.arange(2455945.5, 2457388.5, 0.731):  # 2012-01-01 .. 2015-12-31
        a = eph.sun_ECI_m(float(jd))
        b = sun_analytic_ECI_m(float(jd))
        c = float(a @ b / np.linalg.norm(a) / np.linalg.norm(b))
        worst_deg = max(worst_deg, math.degrees(math.acos(min(1.0, c))))
        worst_r = max(worst_r, abs(float(np.linalg.norm(b) / np.linalg.norm(a)) - 1.0))
    assert worst_deg < 0.01
    assert worst_r < 1e-4


def test_de421_distance_extrema_2013(eph: Ephemeris421) -> None:
    # Published (USNO, Earth's perihelion and aphelion 2013): perihelion 2013-01-02 05 UT
    # at 0.983290 AU, aphelion 2013-07-05 15 UT
    jds = np.concatenate([np.arange(2456284.5, 2456304.5, 0.05),
                          np.arange(2456468.5, 2456488.5, 0.05)])
    d = np.array([np.linalg.norm(eph.sun_ECI_m(float(j))) for j in jds]) / AU_m
    i, k = int(np.argmin(d)), int(np.argmax(d))
    assert d[i] == pytest.approx(0.983290, abs=2e-6)
    assert jds[i] == pytest.approx(2456294.5 + 5 / 24, abs=0.5)
    assert jds[k] == pytest.approx(2456478.5 + 15 / 24, abs=0.5)
    # the Sun's declination at the 2013 June solstice (2013-06-21 05:04 UT) is +23.44 deg
    s = eph.sun_ECI_m(2456464.5 + 5.07 / 24)
    assert math.degrees(math.asin(s[2] / np.linalg.norm(s))) == pytest.approx(23.437, abs=0.01)


def test_interpolated_sun_model_matches_direct() -> None:
    direct, interp = SunModel("de421"), SunModel("de421", interp_interval_s=60.0)
    for frac in np.linspace(0.0, 0.02, 37):
        a = direct.sun_ECI_m(2456035.5, float(frac))
        b = interp.sun_ECI_m(2456035.5, float(frac))
        assert np.linalg.norm(a - b) < 10.0  # m
    with pytest.raises(ValueError, match="sun model"):
        SunModel("vsop87")


def _in_shadow_reference(x: np.ndarray, s_hat: np.ndarray) -> float:
    """Independent shadow function: > 0 lit, < 0 shadow (ellipsoid x^T A x <= 1).

    The line x + λ ŝ meets the ellipsoid iff min_λ q = xᵀAx − (ŝᵀAx)²/(ŝᵀAŝ) <= 1; the point
    is shadowed when that minimum lies sunward (λ* = −ŝᵀAx / ŝᵀAŝ > 0).
    """
    A = np.diag([1 / WGS84_A_m**2, 1 / WGS84_A_m**2, 1 / WGS84_B_m**2])
    sAx = float(s_hat @ A @ x)
    sAs = float(s_hat @ A @ s_hat)
    q = float(x @ A @ x) - sAx * sAx / sAs
    if -sAx / sAs <= 0.0:
        return 1.0
    return q - 1.0


def _circular(a: float, P: np.ndarray, Q: np.ndarray, t: float) -> np.ndarray:
    n = math.sqrt(MU / a**3)
    return a * (math.cos(n * t) * P + math.sin(n * t) * Q)


def _events_module(a: float, P: np.ndarray, Q: np.ndarray, r_sun: np.ndarray
                   ) -> list[float]:
    period = 2 * math.pi * math.sqrt(a**3 / MU)
    ts = np.linspace(0.0, period, 2001)
    f = [eclipse_factor(_circular(a, P, Q, float(t)), r_sun) for t in ts]
    out = []
    for i in range(len(ts) - 1):
        if f[i] != f[i + 1]:
            lo, hi = float(ts[i]), float(ts[i + 1])
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if eclipse_factor(_circular(a, P, Q, mid), r_sun) == f[i]:
                    lo = mid
                else:
                    hi = mid
            out.append(0.5 * (lo + hi))
    return out


def _events_reference(a: float, P: np.ndarray, Q: np.ndarray, r_sun: np.ndarray
                      ) -> list[float]:
    s_hat = r_sun / np.linalg.norm(r_sun)
    period = 2 * math.pi * math.sqrt(a**3 / MU)
    ts = np.linspace(0.0, period, 2001)

    def g(t: float) -> float:
        return _in_shadow_reference(_circular(a, P, Q, t), s_hat)

    vals = [g(float(t)) for t in ts]
    return [brentq(g, float(ts[i]), float(ts[i + 1]), xtol=1e-9)
            for i in range(len(ts) - 1) if (vals[i] > 0) != (vals[i + 1] > 0)]


def _orbit_plane(raan_deg: float, inc_deg: float) -> tuple[np.ndarray, np.ndarray]:
    O, i = math.radians(raan_deg), math.radians(inc_deg)
    P = np.array([math.cos(O), math.sin(O), 0.0])
    Q = np.array([-math.sin(O) * math.cos(i), math.cos(O) * math.cos(i), math.sin(i)])
    return P, Q


@pytest.mark.parametrize(("label", "raan_offset_deg", "date"), [
    ("noon-midnight", 0.0, datetime(2012, 4, 18)),
    ("dawn-dusk, June solstice", -90.0, datetime(2012, 6, 21)),
    ("dawn-dusk, December solstice", -90.0, datetime(2012, 12, 21)),
])
def test_eclipse_entry_exit_against_reference(eph: Ephemeris421, label: str,
                                              raan_offset_deg: float, date: datetime) -> None:
    ts = TimeScales(date)
    r_sun = eph.sun_ECI_m(*ts.jd_tt(0))
    ra_sun = math.degrees(math.atan2(r_sun[1], r_sun[0]))
    a = 6621e3
    P, Q = _orbit_plane(ra_sun + raan_offset_deg, 96.5)
    ev_mod = _events_module(a, P, Q, r_sun)
    ev_ref = _events_reference(a, P, Q, r_sun)
    assert len(ev_ref) == 2, label  # one entry, one exit
    assert len(ev_mod) == len(ev_ref)
    np.testing.assert_allclose(ev_mod, ev_ref, rtol=0, atol=1e-5)  # s
    # the oblate shadow is shorter than a spherical one of equatorial radius
    sph = [eclipse_factor(_circular(a, P, Q, t), r_sun, flattening=0.0)
           for t in np.linspace(ev_ref[0] - 20, ev_ref[1] + 20, 400)]
    obl = [eclipse_factor(_circular(a, P, Q, t), r_sun)
           for t in np.linspace(ev_ref[0] - 20, ev_ref[1] + 20, 400)]
    assert sum(sph) < sum(obl)


def test_model_dawn_dusk_orbit_has_no_eclipse_in_april(eph: Ephemeris421) -> None:
    # docs/model.md section 9: i = 96.5 deg, a = 6621 km, RAAN 296.4 deg, 2012-04-18: beta ~ 86 deg
    ts = TimeScales(datetime(2012, 4, 18))
    r_sun = eph.sun_ECI_m(*ts.jd_tt(0))
    P, Q = _orbit_plane(296.4, 96.5)
    s_hat = r_sun / np.linalg.norm(r_sun)
    beta = math.degrees(math.asin(float(np.cross(P, Q) @ s_hat)))
    assert abs(beta) > math.degrees(math.asin(WGS84_A_m / 6621e3))
    assert _events_module(6621e3, P, Q, r_sun) == []
    assert _events_reference(6621e3, P, Q, r_sun) == []


def test_eclipse_factor_simple_cases() -> None:
    s = np.array([AU_m, 0.0, 0.0])
    assert eclipse_factor(np.array([-7e6, 0.0, 0.0]), s) == 0.0
    assert eclipse_factor(np.array([7e6, 0.0, 0.0]), s) == 1.0
    # above the pole, behind the Earth: z = 6.36e6 is outside b·(1) only if > b; between
    # b and a: lit for the oblate Earth, shadowed for a sphere of radius a
    p = np.array([-7e6, 0.0, 0.5 * (WGS84_A_m + WGS84_B_m)])
    assert eclipse_factor(p, s) == 1.0
    assert eclipse_factor(p, s, flattening=0.0) == 0.0
    with pytest.raises(ValueError, match="r_sun_ECI_m"):
        eclipse_factor(p, np.zeros(3))
