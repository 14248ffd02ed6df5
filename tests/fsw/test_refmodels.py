"""fsw/refmodels.py against the simulator's full models (tests may import sim_server) and
closed forms."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
import pytest

from fsw import refmodels as rm
from sim_server.environment.magfield import MagneticField
from vleo_hil.gnc import frames

EPOCH = datetime(2012, 4, 18, tzinfo=UTC)


def test_dipole_closed_form() -> None:
    """Only g10: B at the equator is |g10| (a/r)³ northward; at the pole 2 g10 (a/r)³ radial."""
    g = np.zeros((2, 2))
    h = np.zeros((2, 2))
    g[1, 0] = -30000.0
    r = 7000e3
    k = (rm.IGRF_A_m / r) ** 3 * 1e-9
    B_eq = rm.field_ECEF_T(np.array([r, 0.0, 0.0]), g, h)
    np.testing.assert_allclose(B_eq, [0.0, 0.0, 30000.0 * k], atol=1e-15)
    B_pole = rm.field_ECEF_T(np.array([0.0, 0.0, r]), g, h)
    np.testing.assert_allclose(B_pole, [0.0, 0.0, -60000.0 * k], atol=1e-15)


def test_igrf6_against_full_igrf() -> None:
    """Degree-6 truncation vs the simulator's degree-13 IGRF-14 on a 250-km shell."""
    full = MagneticField()
    full.set_epoch(EPOCH)
    year = rm.decimal_year(EPOCH)
    g, h = rm.igrf_coefficients(year)
    rng = np.random.default_rng(1)
    ang, rel = [], []
    for _ in range(300):
        u = rng.normal(size=3)
        r = u / np.linalg.norm(u) * 6628e3
        b_ref = full.B_ECEF_T(r)
        b = rm.field_ECEF_T(r, g, h)
        ang.append(math.degrees(math.acos(np.clip(b @ b_ref / np.linalg.norm(b)
                                                  / np.linalg.norm(b_ref), -1, 1))))
        rel.append(np.linalg.norm(b - b_ref) / np.linalg.norm(b_ref))
    print(f"IGRF n<=6 vs n<=13: direction rms {np.sqrt(np.mean(np.square(ang))):.3f} deg, "
          f"max {max(ang):.3f} deg; relative error max {max(rel):.4f}")
    assert max(ang) < 3.0
    assert float(np.sqrt(np.mean(np.square(ang)))) < 1.0
    assert max(rel) < 0.05


def test_field_eci_rotates_with_the_earth() -> None:
    ts = frames.TimeScales(EPOCH)
    C = ts.C_ECI2ECEF(0)
    r = np.array([6628e3, 1e5, 2e5])
    g, h = rm.igrf_coefficients(2012.3)
    np.testing.assert_allclose(rm.field_ECI_T(r, C, 2012.3), C.T @ rm.field_ECEF_T(C @ r, g, h))


def test_sun_against_de421() -> None:
    from sim_server.environment.sun import Ephemeris421

    eph = Ephemeris421()
    ts = frames.TimeScales(EPOCH)
    worst = 0.0
    for day in np.linspace(0.0, 3 * 365.0, 40):
        t_ns = int(day * 86400e9)
        jd, fr = ts.jd_tt(t_ns)
        ref = eph.sun_ECI_m(jd, fr)
        s = rm.sun_ECI_m(ts.tt_days_since_j2000(t_ns))
        worst = max(worst, math.degrees(math.acos(s @ ref / np.linalg.norm(s)
                                                  / np.linalg.norm(ref))))
        assert np.linalg.norm(s) / np.linalg.norm(ref) == pytest.approx(1.0, abs=2e-4)
    print(f"analytic Sun vs DE421: max direction error {worst:.4f} deg")
    assert worst < 0.02


def test_shadow_and_gravity() -> None:
    s = np.array([1.0, 0.0, 0.0])
    assert rm.in_earth_shadow(np.array([-7000e3, 0.0, 0.0]), s)
    assert not rm.in_earth_shadow(np.array([7000e3, 0.0, 0.0]), s)
    assert not rm.in_earth_shadow(np.array([-7000e3, 0.0, 6500e3]), s)
    # J2 acceleration = −∇ of the J2 potential (central differences)
    r = np.array([4000e3, 3000e3, 4500e3])

    def U(x: np.ndarray) -> float:
        rn = np.linalg.norm(x)
        return float(rm.MU_EARTH_m3ps2 / rn * (1 - rm.J2_EARTH * (rm.R_EARTH_m / rn) ** 2
                                               * (1.5 * (x[2] / rn) ** 2 - 0.5)))

    grad = np.array([(U(r + e) - U(r - e)) / 2.0 for e in np.eye(3)])
    np.testing.assert_allclose(rm.gravity_J2_mps2(r), grad, rtol=1e-7)
    with pytest.raises(ValueError, match="r_ECI_m"):
        rm.gravity_J2_mps2(np.zeros(3))
    with pytest.raises(ValueError, match="2005-2020"):
        rm.igrf_coefficients(2030.0)
