"""Environment aggregator: wiring against the individual models, physical ranges, the
range check of the space-weather file, and the co-rotation switch."""

from __future__ import annotations

import dataclasses
import math
from datetime import datetime

import numpy as np
import pytest

from sim_server.environment import (
    SPECIES,
    Environment,
    EnvironmentConfig,
    SpaceWeatherRangeError,
)
from sim_server.environment.sun import AU_m, eclipse_factor
from vleo_hil.gnc.frames import OMEGA_EARTH_radps, ecef_to_geodetic

EPOCH = datetime(2012, 4, 18)


@pytest.fixture(scope="module")
def env() -> Environment:
    return Environment(EnvironmentConfig(epoch_utc=EPOCH, duration_s=86400.0))


def _state() -> tuple[np.ndarray, np.ndarray]:
    a = 6621e3
    inc, raan = math.radians(96.5), math.radians(296.4)
    P = np.array([math.cos(raan), math.sin(raan), 0.0])
    Q = np.array([-math.sin(raan) * math.cos(inc), math.cos(raan) * math.cos(inc),
                  math.sin(inc)])
    return a * P, math.sqrt(3.986004415e14 / a) * Q


def test_evaluate_wiring_and_physical_ranges(env: Environment) -> None:
    r, v = _state()
    t_ns = 1234 * 10**9
    s = env.evaluate(t_ns, r, v)
    C = env.time.C_ECI2ECEF(t_ns)
    np.testing.assert_allclose(s.C_ECI2ECEF, C, atol=0)
    np.testing.assert_allclose(s.a_grav_ECI_mps2, env.gravity_only(t_ns, r), rtol=1e-15)
    assert float(np.linalg.norm(s.a_grav_ECI_mps2)) == pytest.approx(
        3.986004415e14 / 6621e3**2, rel=3e-3)
    # NRLMSISE-00 at ~250 km: O dominant, rho of order 1e-11 .. 1e-10 kg/m^3
    assert s.n_m3.shape == (8,) and len(SPECIES) == 8
    assert 1e-12 < s.rho_kgm3 < 1e-9
    assert int(np.argmax(s.n_m3)) == SPECIES.index("O")
    assert s.species_mass_kg[SPECIES.index("N2")] == pytest.approx(28.014 * 1.6605e-27,
                                                                    rel=1e-4)
    lat, lon, h = ecef_to_geodetic(C @ r)
    direct = env.atmosphere.sample_geodetic(t_ns, math.degrees(lat), math.degrees(lon),
                                            h / 1e3) if env.atmosphere else None
    assert direct is not None and direct.rho_kgm3 == pytest.approx(s.rho_kgm3, rel=1e-12)
    # IGRF at 250 km: 20 .. 65 µT
    assert 2e-5 < float(np.linalg.norm(s.B_ECI_T)) < 6.5e-5
    # Sun about 1 AU, the dawn-dusk orbit is lit in April
    assert float(np.linalg.norm(s.r_sun_ECI_m)) == pytest.approx(AU_m, rel=0.02)
    assert s.eclipse_factor == 1.0 == eclipse_factor(r, s.r_sun_ECI_m)
    # co-rotating relative velocity with zero wind
    np.testing.assert_allclose(s.v_rel_ECI_mps, v - np.cross([0, 0, OMEGA_EARTH_radps], r),
                               rtol=1e-14)
    np.testing.assert_array_equal(s.wind_ECI_mps, np.zeros(3))
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.rho_kgm3 = 0.0  # type: ignore[misc]


def test_non_corotating_switch_and_vacuum() -> None:
    cfg = EnvironmentConfig(epoch_utc=EPOCH, corotating=False, atmosphere=False,
                            gravity_kind="point", sun_model="analytic")
    env = Environment(cfg)
    r, v = _state()
    s = env.evaluate(0, r, v)
    np.testing.assert_array_equal(s.v_rel_ECI_mps, v)
    assert s.rho_kgm3 == 0.0 and not np.any(s.n_m3)
    np.testing.assert_allclose(s.a_grav_ECI_mps2, -3.986004415e14 * r / 6621e3**3, rtol=1e-14)


def test_space_weather_range_is_checked_at_construction() -> None:
    with pytest.raises(SpaceWeatherRangeError, match="2025-03-24"):
        Environment(EnvironmentConfig(epoch_utc=datetime(2025, 3, 1), duration_s=40 * 86400.0))
    # without the atmosphere the same span is fine (IGRF and DE421 cover it)
    Environment(EnvironmentConfig(epoch_utc=datetime(2025, 3, 1), duration_s=40 * 86400.0,
                                  atmosphere=False))
    with pytest.raises(ValueError, match="wind"):
        EnvironmentConfig(epoch_utc=EPOCH, wind="hwm14")
    with pytest.raises(ValueError, match="duration_s"):
        EnvironmentConfig(epoch_utc=EPOCH, duration_s=-1.0)
    r, _ = _state()
    with pytest.raises(ValueError, match="v_ECI_mps"):
        Environment(EnvironmentConfig(epoch_utc=EPOCH, atmosphere=False)).evaluate(
            0, r, np.array([1.0, 2.0]))
