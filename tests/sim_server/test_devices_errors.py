"""Sensor error models against closed forms (Gauss-Markov moments, Rayleigh angles, geometry)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_server.devices import errors
from vleo_hil.gnc import quat

DEG = math.pi / 180.0


def test_gauss_markov_stationary_variance_and_autocorrelation() -> None:
    """OU bias: var → σ_d² τ / 2, lag-k correlation e^(−k dt/τ) (exact discretisation)."""
    p = errors.GaussMarkovParams(sigma_drift=0.015 / 3 * DEG, tau_s=600.0)
    rng = np.random.default_rng(7)
    dt, n, chains = 10.0, 4000, 64
    b = rng.normal(0.0, p.sigma_stationary, (chains, 3))  # start stationary
    xs = np.empty((n, chains, 3))
    for k in range(n):
        b = errors.gauss_markov_step(b, dt, p, rng)
        xs[k] = b
    var = xs.var()
    expected = p.sigma_drift ** 2 * p.tau_s / 2
    assert var == pytest.approx(expected, rel=0.05)
    lag = 30  # 300 s
    c = np.mean(xs[lag:] * xs[:-lag]) / np.mean(xs * xs)
    assert c == pytest.approx(math.exp(-lag * dt / p.tau_s), abs=0.03)


def test_gauss_markov_short_step_is_the_random_walk_limit() -> None:
    """For dt ≪ τ one step adds variance σ_d² dt (the driving-noise density)."""
    p = errors.GaussMarkovParams(sigma_drift=1e-4, tau_s=600.0)
    rng = np.random.default_rng(1)
    d = errors.gauss_markov_step(np.zeros((200_000,)), 0.1, p, rng)
    assert d.std() == pytest.approx(1e-4 * math.sqrt(0.1), rel=0.01)
    with pytest.raises(ValueError, match="negative step"):
        errors.gauss_markov_step(np.zeros(3), -1.0, p, rng)


def test_noisy_attitude_per_axis_error_statistics() -> None:
    """Error rotation δq = q_true* ∘ q_meas has per-axis angles with the given σ."""
    rng = np.random.default_rng(3)
    q_true = quat.normalize(np.array([0.3, -0.2, 0.9, 0.1]))
    sig = np.array([1e-4, 2e-4, 5e-4])
    errs = []
    for _ in range(20_000):
        q = errors.noisy_attitude(q_true, sig, rng)
        dq = quat.normalize(quat.multiply(quat.conjugate(q_true), q))
        errs.append(2.0 * dq[1:])
    std = np.asarray(errs).std(axis=0)
    np.testing.assert_allclose(std, sig, rtol=0.03)


def boresight_at(angle_deg: float, ref: np.ndarray) -> np.ndarray:
    """A unit vector ``angle_deg`` away from ``ref`` (rotated about a perpendicular axis)."""
    axis = np.cross(ref, [0.0, 0.0, 1.0])
    if np.linalg.norm(axis) < 1e-9:
        axis = np.cross(ref, [0.0, 1.0, 0.0])
    q = quat.from_axis_angle(axis / np.linalg.norm(axis), angle_deg * DEG)
    return quat.rotate(q, ref / np.linalg.norm(ref))


def test_star_tracker_sun_and_earth_exclusion_geometry() -> None:
    e = errors.StarTrackerErrors()  # 45 deg Sun, 10 deg from the Earth's limb
    r = np.array([6_621_000.0, 0.0, 0.0])
    sun = np.array([1.496e11, 0.0, 1e9])  # near the zenith: clear of the Earth up to 94 deg
    to_sun = sun - r
    earth_radius_deg = math.degrees(math.asin(errors.R_EARTH_M / 6_621_000.0))
    assert errors.star_tracker_blinded(boresight_at(44.9, to_sun), r, sun, e) == "sun"
    assert errors.star_tracker_blinded(boresight_at(45.1, to_sun), r, sun, e) is None
    nadir = -r / np.linalg.norm(r)

    def off_nadir(a: float) -> np.ndarray:  # towards +y, 90 deg or more from the Sun
        return np.array([-math.cos(a * DEG), math.sin(a * DEG), 0.0])

    assert errors.star_tracker_blinded(off_nadir(earth_radius_deg + 9.9), r, sun, e) == "earth"
    assert errors.star_tracker_blinded(off_nadir(earth_radius_deg + 10.1), r, sun, e) is None
    assert errors.star_tracker_blinded(nadir, r, sun, e) == "earth"


def test_sun_sensor_field_of_view_eclipse_and_noise() -> None:
    e = errors.SunSensorErrors()
    rng = np.random.default_rng(5)
    z = np.array([0.0, 0.0, 1.0])
    inside = boresight_at(59.9, z)
    outside = boresight_at(60.1, z)
    assert errors.sun_sensor_reading(inside, 1.0, e, rng)[1]
    s, ok = errors.sun_sensor_reading(outside, 1.0, e, rng)
    assert not ok and not np.any(s)
    assert not errors.sun_sensor_reading(z, 0.3, e, rng)[1]  # eclipsed (no albedo)
    # angular error across the line of sight is Rayleigh(σ): mean σ √(π/2)
    true = boresight_at(20.0, z)
    ang = [errors.angle_between_rad(errors.sun_sensor_reading(true, 1.0, e, rng)[0], true)
           for _ in range(20_000)]
    assert np.mean(ang) == pytest.approx(e.sigma_rad * math.sqrt(math.pi / 2), rel=0.02)


def test_magnetometer_noise_and_quantisation() -> None:
    rng = np.random.default_rng(9)
    B = np.array([2e-5, -1e-5, 3e-5])
    x = np.array([errors.magnetometer_reading(B, 5e-9 / 3, rng) for _ in range(20_000)])
    np.testing.assert_allclose(x.mean(axis=0), B, atol=1e-10)
    np.testing.assert_allclose(x.std(axis=0), 5e-9 / 3, rtol=0.03)
    assert errors.quantise(1234.56, 0.1) == pytest.approx(1234.6)
    assert errors.quantise(-0.04, 0.1) == 0.0
    with pytest.raises(ValueError, match="quantum"):
        errors.quantise(1.0, 0.0)
