"""Sensor error models of the emulated devices (docs/model.md section 1 table), pure and seeded.

Every function takes its random generator explicitly; each emulator owns one,
spawned from the harness seed, so a run is reproducible and one device's draws
never shift another's. Figures in docs/model.md are 3σ; a Gaussian σ is one third.
Derivations and the figures not in docs/model.md (exclusion angles, fields of view,
quantisation) are in docs/devices.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vleo_hil.devices import FSS_SIGMA_rad, TWINKLE_SIGMA_rad
from vleo_hil.gnc import quat

DEG = math.pi / 180.0
R_EARTH_M = 6_378_137.0

FloatArray = np.ndarray


def _unit(v: FloatArray) -> FloatArray:
    n = float(np.linalg.norm(v))
    if not n > 0.0 or not math.isfinite(n):
        raise ValueError(f"cannot normalise the vector {v!r}")
    return np.asarray(v, dtype=float) / n


def angle_between_rad(a: FloatArray, b: FloatArray) -> float:
    """Angle between two non-zero vectors [rad] (atan2 form, accurate near 0 and π)."""
    return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b)))


# --------------------------------------------------------------------------- gyro


@dataclass(frozen=True, slots=True)
class GaussMarkovParams:
    """First-order Gauss-Markov (Ornstein-Uhlenbeck) bias: ḃ = −b/τ + σ_d w(t).

    :param sigma_drift: driving noise density σ_d [rad/s/√s] (docs/model.md: bias-drift
        noise 3σ 0.015 deg/s², read as the density of the white driving noise).
    :param tau_s: correlation time τ_b [s].
    """

    sigma_drift: float
    tau_s: float

    @property
    def sigma_stationary(self) -> float:
        """Stationary standard deviation σ_d √(τ/2) of the bias [rad/s]."""
        return self.sigma_drift * math.sqrt(self.tau_s / 2.0)


def gauss_markov_step(b: FloatArray, dt_s: float, p: GaussMarkovParams,
                      rng: np.random.Generator) -> FloatArray:
    """Exact discretisation over ``dt_s``: b⁺ = φ b + √(σ_d² τ/2 (1 − φ²)) n, φ = e^(−dt/τ)."""
    if dt_s < 0:
        raise ValueError(f"gauss_markov_step: negative step {dt_s}")
    phi = math.exp(-dt_s / p.tau_s)
    q = p.sigma_stationary * math.sqrt(max(0.0, 1.0 - phi * phi))
    return phi * np.asarray(b, dtype=float) + rng.normal(0.0, q, np.shape(b))


# --------------------------------------------------------------------------- attitude noise


def small_rotation(sigma_rad: float | FloatArray, rng: np.random.Generator) -> FloatArray:
    """A random rotation quaternion with per-axis angle errors ~ N(0, σ²) [rad]."""
    e = rng.normal(0.0, 1.0, 3) * np.asarray(sigma_rad, dtype=float)
    return quat.from_axis_angle(e / np.linalg.norm(e), float(np.linalg.norm(e))) if np.any(
        e) else np.array([1.0, 0.0, 0.0, 0.0])


def noisy_attitude(q_ECI2S: FloatArray, sigma_rad: FloatArray | float,
                   rng: np.random.Generator) -> FloatArray:
    """Measured attitude q_ECI2S' = q_ECI2S ∘ δq: a small error rotation of the sensor frame."""
    return quat.normalize(quat.multiply(q_ECI2S, small_rotation(sigma_rad, rng)))


# --------------------------------------------------------------------------- star tracker


@dataclass(frozen=True, slots=True)
class StarTrackerErrors:
    """arcsec Twinkle error model.

    :param sigma_cross_rad: 1σ error about the two axes across the boresight
        (docs/model.md: 0.03 deg 3σ).
    :param sigma_roll_rad: 1σ error about the boresight (same figure by default).
    :param sun_exclusion_rad: no solution with the Sun closer than this to the boresight.
    :param earth_exclusion_rad: no solution with the boresight closer than this to
        the Earth's limb (or inside the disc).
    :param p_invalid: probability of a spurious invalid frame (lost lock).
    """

    sigma_cross_rad: float = TWINKLE_SIGMA_rad
    sigma_roll_rad: float = TWINKLE_SIGMA_rad
    sun_exclusion_rad: float = 45.0 * DEG
    earth_exclusion_rad: float = 10.0 * DEG
    p_invalid: float = 0.002


def star_tracker_blinded(boresight_ECI: FloatArray, r_ECI_m: FloatArray,
                         r_sun_ECI_m: FloatArray, e: StarTrackerErrors) -> str | None:
    """Why the tracker has no solution (``"sun"``, ``"earth"``) or None if it can see stars.

    The Sun direction is taken from the spacecraft (r_sun − r); the Earth's
    disc has the angular radius asin(R_E/|r|) about −r.
    """
    b = _unit(boresight_ECI)
    if angle_between_rad(b, np.asarray(r_sun_ECI_m) - np.asarray(r_ECI_m)) < e.sun_exclusion_rad:
        return "sun"
    rn = float(np.linalg.norm(r_ECI_m))
    earth_radius = math.asin(min(1.0, R_EARTH_M / rn))
    if angle_between_rad(b, -np.asarray(r_ECI_m)) < earth_radius + e.earth_exclusion_rad:
        return "earth"
    return None


# --------------------------------------------------------------------------- sun sensor


@dataclass(frozen=True, slots=True)
class SunSensorErrors:
    """NanoSense FSS error model.

    :param sigma_rad: 1σ angular error per axis across the line of sight
        (docs/model.md: 2 deg 3σ).
    :param fov_half_angle_rad: half cone angle of the field of view about +z_S.
    :param min_eclipse_factor: valid only with at least this fraction of the Sun
        visible (1 = full Sun). No albedo is modelled.
    """

    sigma_rad: float = FSS_SIGMA_rad
    fov_half_angle_rad: float = 60.0 * DEG
    min_eclipse_factor: float = 0.5


def sun_sensor_reading(sun_S: FloatArray, eclipse_factor: float, e: SunSensorErrors,
                       rng: np.random.Generator) -> tuple[FloatArray, bool]:
    """(measured unit Sun vector in S, valid) for the true unit Sun vector ``sun_S``.

    Invalid when the Sun is outside the field of view or eclipsed; an invalid
    reading reports the zero vector (the device has no solution).
    """
    s = _unit(sun_S)
    if eclipse_factor < e.min_eclipse_factor:
        return np.zeros(3), False
    if angle_between_rad(s, np.array([0.0, 0.0, 1.0])) > e.fov_half_angle_rad:
        return np.zeros(3), False
    noisy = quat.rotate(small_rotation(e.sigma_rad, rng), s)
    return _unit(noisy), True


# ------------------------------------------------------------- magnetometer, wheel


def magnetometer_reading(B_S_T: FloatArray, sigma_T: float,
                         rng: np.random.Generator) -> FloatArray:
    """Field + white noise per axis [T] (docs/model.md: 5e-9 T 3σ)."""
    return np.asarray(B_S_T, dtype=float) + rng.normal(0.0, sigma_T, 3)


def quantise(x: float, quantum: float) -> float:
    """Round ``x`` to a multiple of ``quantum`` (an encoder's resolution)."""
    if not quantum > 0:
        raise ValueError(f"quantise: quantum must be positive, got {quantum}")
    return round(x / quantum) * quantum
