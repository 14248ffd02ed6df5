"""Space environment of the truth simulator (docs/model.md sections 2-3).

One entry point, :class:`Environment`, built from a frozen :class:`EnvironmentConfig`:

    env = Environment(EnvironmentConfig(epoch_utc=datetime(2012, 4, 18), duration_s=86400))
    s = env.evaluate(t_ns, r_ECI_m, v_ECI_mps)      # EnvSample
    a = env.gravity_only(t_ns, r_ECI_m)             # for the orbit integrator

Frames and time scales: :mod:`vleo_hil.gnc.frames` (ECI = GCRF, ECEF by the Earth rotation
angle only). Parts: :mod:`.gravity` (EGM2008), :mod:`.atmosphere` (NRLMSISE-00),
:mod:`.spaceweather`, :mod:`.winds`, :mod:`.magfield` (IGRF-14), :mod:`.sun` (DE421 or
analytic, eclipse). Details and accuracies: docs/environment.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime

import numpy as np
from numpy.typing import NDArray

from vleo_hil.gnc.frames import TimeScales, as_utc

from .atmosphere import SPECIES, Atmosphere, SPECIES_MASS_kg, relative_velocity_ECI
from .gravity import GravityModel
from .magfield import MagneticField, decimal_year
from .spaceweather import SpaceWeather, SpaceWeatherRangeError
from .sun import SunModel, eclipse_factor
from .winds import WindModel, ZeroWind

FloatArray = NDArray[np.float64]

#: IGRF coefficients are re-interpolated when time moved by more than this (< 0.1 nT).
_IGRF_REFRESH_NS = 86_400 * 10**9

__all__ = [
    "SPECIES",
    "EnvSample",
    "Environment",
    "EnvironmentConfig",
    "GravityModel",
    "SPECIES_MASS_kg",
    "SpaceWeatherRangeError",
    "WindModel",
    "ZeroWind",
    "relative_velocity_ECI",
]


@dataclass(frozen=True, slots=True)
class EnvironmentConfig:
    """Settings of the environment models.

    Attributes
    ----------
    epoch_utc : datetime
        Run epoch (UTC); ``t_ns`` counts SI nanoseconds from it.
    duration_s : float
        Planned run length [s]; the space-weather and IGRF coverage of
        [epoch, epoch + duration] is checked at construction.
    gravity_kind, gravity_degree, gravity_order :
        ``"egm2008"`` (degree/order <= 120), ``"j2"`` or ``"point"``.
    sun_model : str
        ``"de421"`` or ``"analytic"``.
    sun_interp_interval_s : float
        Sun on a grid of this spacing, linearly interpolated (0: every call).
    atmosphere : bool
        False: densities zero, temperature 0 (vacuum).
    corotating : bool
        True: relative velocity v − ω⊕×r − u_wind (docs/model.md [fix] of (40));
        False: printed (40).
    msis_update_interval_s : float
        0: NRLMSISE-00 at every call; > 0: cached log-linear path (docs/environment.md).
    wind : str
        ``"zero"`` (HWM14 not available, see docs).
    dut1_s : float
        UT1 − UTC at the epoch [s].
    """

    epoch_utc: datetime
    duration_s: float = 0.0
    gravity_kind: str = "egm2008"
    gravity_degree: int = 120
    gravity_order: int = 120
    sun_model: str = "de421"
    sun_interp_interval_s: float = 60.0
    atmosphere: bool = True
    corotating: bool = True
    msis_update_interval_s: float = 0.0
    wind: str = "zero"
    dut1_s: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "epoch_utc", as_utc(self.epoch_utc))
        if not math.isfinite(self.duration_s) or self.duration_s < 0.0:
            raise ValueError(f"duration_s must be finite and >= 0, got {self.duration_s}")
        if self.wind != "zero":
            raise ValueError(f"wind model {self.wind!r} unknown; only 'zero' is available "
                             "(HWM14 is not installable, see docs/environment.md)")


@dataclass(frozen=True, slots=True)
class EnvSample:
    """Environment at one instant and spacecraft state (all SI, ECI axes unless named).

    ``n_m3`` order: O, N2, O2, He, Ar, H, N, anomalous O (:data:`SPECIES`);
    ``species_mass_kg`` the matching masses; ``v_rel_ECI_mps`` the spacecraft velocity
    relative to the air (the incoming flow is its negative); ``eclipse_factor`` 1 sunlit,
    0 in shadow; ``r_sun_ECI_m`` Earth -> Sun.
    """

    t_ns: int
    a_grav_ECI_mps2: FloatArray
    C_ECI2ECEF: FloatArray
    rho_kgm3: float
    n_m3: FloatArray
    species_mass_kg: FloatArray
    T_K: float
    wind_ECI_mps: FloatArray
    v_rel_ECI_mps: FloatArray
    B_ECI_T: FloatArray
    r_sun_ECI_m: FloatArray
    eclipse_factor: float


def _vec3(x: FloatArray, name: str) -> FloatArray:
    a = np.asarray(x, dtype=float)
    if a.shape != (3,) or not math.isfinite(float(a[0]) + float(a[1]) + float(a[2])):
        raise ValueError(f"{name} must be a finite (3,) vector, got {x!r}")
    return a


class Environment:
    """All environment models of one run (not thread-safe: models keep scratch/caches)."""

    def __init__(self, config: EnvironmentConfig, wind_model: WindModel | None = None) -> None:
        self.config = config
        self.time = TimeScales(config.epoch_utc, config.dut1_s)
        self.gravity = GravityModel.from_settings(config.gravity_kind, config.gravity_degree,
                                                  config.gravity_order)
        end_ns = round(config.duration_s * 1e9)
        self.time.check_leap_table(end_ns)
        self.atmosphere: Atmosphere | None = None
        if config.atmosphere:
            sw = SpaceWeather()
            sw.check_range(self.time.utc(0), self.time.utc(end_ns))
            self.atmosphere = Atmosphere(self.time, sw, config.msis_update_interval_s)
        self.magfield = MagneticField()
        self.magfield.coefficients(decimal_year(self.time.utc(end_ns)))
        self.sun = SunModel(config.sun_model, config.sun_interp_interval_s)
        self.wind: WindModel = wind_model if wind_model is not None else ZeroWind()
        self._zero8 = np.zeros(8)
        self._mf_t_ns: int | None = None

    def gravity_only(self, t_ns: int, r_ECI_m: FloatArray) -> FloatArray:
        """Total gravitational acceleration [m/s²] in ECI at ``r_ECI_m`` [m], time ``t_ns``."""
        return self.gravity.acceleration_ECI(r_ECI_m, self.time.C_ECI2ECEF(t_ns))

    def evaluate(self, t_ns: int, r_ECI_m: FloatArray, v_ECI_mps: FloatArray) -> EnvSample:
        """Every environment quantity at time ``t_ns`` [ns since epoch] and state r, v (ECI)."""
        r = _vec3(r_ECI_m, "r_ECI_m")
        v = _vec3(v_ECI_mps, "v_ECI_mps")
        C = self.time.C_ECI2ECEF(t_ns)
        r_ECEF = C @ r
        a_grav = C.T @ self.gravity.acceleration_ECEF(r_ECEF)
        if self.atmosphere is not None:
            atm = self.atmosphere.sample(t_ns, r_ECEF)
            n, rho, T = atm.n_m3, atm.rho_kgm3, atm.T_K
        else:
            n, rho, T = self._zero8.copy(), 0.0, 0.0
        wind = np.asarray(self.wind.wind_ECI_mps(t_ns, r, C), dtype=float)
        v_rel = relative_velocity_ECI(r, v, wind, self.config.corotating)
        if self._mf_t_ns is None or abs(t_ns - self._mf_t_ns) > _IGRF_REFRESH_NS:
            self.magfield.set_epoch(self.time.utc(t_ns))
            self._mf_t_ns = int(t_ns)
        B = C.T @ self.magfield.B_ECEF_T(r_ECEF)
        r_sun = self.sun.sun_ECI_m(*self.time.jd_tt(t_ns))
        return EnvSample(
            t_ns=int(t_ns), a_grav_ECI_mps2=a_grav, C_ECI2ECEF=C, rho_kgm3=rho, n_m3=n,
            species_mass_kg=SPECIES_MASS_kg, T_K=T, wind_ECI_mps=wind, v_rel_ECI_mps=v_rel,
            B_ECI_T=B, r_sun_ECI_m=r_sun, eclipse_factor=eclipse_factor(r, r_sun),
        )

