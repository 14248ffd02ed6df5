"""Solar-array power (58)-(59) against hand geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_server.dynamics.power import solar_array_power_W, sun_direction_B
from sim_server.params import SpacecraftParams
from vleo_hil.gnc import quat

AU = 1.495978707e11


@pytest.mark.parametrize("angle_deg,expected_W", [(0.0, 100.0), (60.0, 50.0), (90.0, 0.0),
                                                  (135.0, 0.0)])
def test_power_vs_sun_angle(angle_deg: float, expected_W: float) -> None:
    """Sun in the x-y plane at angle from −y_B: P = P_max max(0, cos angle)."""
    params = SpacecraftParams()
    a = math.radians(angle_deg)
    r_sun = AU * np.array([math.sin(a), -math.cos(a), 0.0])
    power_W = solar_array_power_W(quat.IDENTITY, np.zeros(3), r_sun, 1.0, params)
    assert power_W == pytest.approx(expected_W, abs=1e-9)


def test_power_with_attitude_and_eclipse() -> None:
    """Body rotated +90 deg about z: ECI +x appears as body −y, the array normal."""
    params = SpacecraftParams()
    q = quat.from_axis_angle(np.array([0, 0, 1.0]), math.pi / 2)
    r_sun = np.array([AU, 0, 0])
    assert np.allclose(sun_direction_B(q, np.zeros(3), r_sun), [0, -1, 0], atol=1e-12)
    assert solar_array_power_W(q, np.zeros(3), r_sun, 0.4, params) == pytest.approx(40.0)
    # parallax of the spacecraft position is included (59)
    r = np.array([0, 7e6, 0])
    d = r_sun - r
    expect = 100.0 * (d / np.linalg.norm(d)) @ np.array([1.0, 0, 0])
    assert solar_array_power_W(q, r, r_sun, 1.0, params) == pytest.approx(expect, rel=1e-12)


def test_bad_eclipse_factor_raises() -> None:
    with pytest.raises(ValueError, match="eclipse_factor"):
        solar_array_power_W(quat.IDENTITY, np.zeros(3), np.array([AU, 0, 0]), 1.5,
                            SpacecraftParams())
