"""NRLMSISE-00 neutral atmosphere through pymsis (``version=0``), docs/model.md section 3.

Species order everywhere: O, N2, O2, He, Ar, H, N, anomalous O (:data:`SPECIES`).
Number densities in m⁻³, mass density in kg/m³ (the model's total, which includes
anomalous O, as NRLMSISE-00 ``gtd7d``), temperature in K.

Indices come from the shipped CelesTrak file via :mod:`.spaceweather`; pymsis is always
given f107, f107a and ap explicitly, so it never looks for (or downloads) its own file.

Fast path: with ``update_interval_s > 0`` MSIS is evaluated once per interval (at the
position of the first call in the interval and at offsets of 0.1 deg in latitude and
longitude and 1 km in height, one vectorised pymsis call) and, in between, each log-density
(and the temperature) is extrapolated linearly in (lat, lon, h):
``ln n_s = ln n_s0 + g_s · (Δlat, Δlon, Δh)``; the time dependence at a fixed point is
held. A move of more than 5 deg in latitude or longitude forces a new evaluation.
The error is measured in
``tests/sim_server/environment/test_atmosphere.py`` and documented in docs/environment.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime

import numpy as np
import pymsis
from numpy.typing import NDArray

from vleo_hil.gnc.frames import OMEGA_EARTH_radps, TimeScales, as_utc, ecef_to_geodetic

from .spaceweather import IndexSource, MsisIndices

FloatArray = NDArray[np.float64]

SPECIES: tuple[str, ...] = ("O", "N2", "O2", "He", "Ar", "H", "N", "O_anomalous")
_AMU_kg = 1.66053906660e-27
#: Species masses [kg] from standard atomic weights (IUPAC 2021), order of :data:`SPECIES`.
SPECIES_MASS_kg: FloatArray = _AMU_kg * np.array(
    [15.999, 28.014, 31.998, 4.002602, 39.948, 1.008, 14.007, 15.999])
SPECIES_MASS_kg.setflags(write=False)
# pymsis output columns for SPECIES (pymsis.Variable: RHO, N2, O2, O, HE, H, AR, N, AO, NO, T)
_PYMSIS_COLS = np.array([3, 1, 2, 4, 6, 5, 7, 8])
_DH_km = 1.0
_DLAT_deg = 0.1
#: Re-evaluate when latitude or longitude moved more than this since the last evaluation.
_MAX_STEP_deg = 5.0


@dataclass(frozen=True, slots=True)
class AtmosphereSample:
    """Atmosphere state at one point: n_m3 (8,) [m⁻³], rho_kgm3 [kg/m³], T_K [K]."""

    n_m3: FloatArray
    rho_kgm3: float
    T_K: float


def msis00_raw(utc: datetime | np.datetime64, lat_deg: FloatArray | float,
               lon_deg: FloatArray | float, alt_km: FloatArray | float,
               ind: MsisIndices) -> FloatArray:
    """pymsis NRLMSISE-00 output rows (n, 11) at points sharing one instant and indices.

    Columns as ``pymsis.Variable``. pymsis uses whole UT seconds of the date.
    """
    d: NDArray[np.datetime64]
    if isinstance(utc, datetime):
        d = np.array([as_utc(utc).replace(tzinfo=None)], dtype="datetime64[ns]")
    else:
        d = np.array([utc]).astype("datetime64[ns]")
    if isinstance(lat_deg, float) and isinstance(lon_deg, float) and isinstance(alt_km, float):
        out = pymsis.calculate(d, lon_deg, lat_deg, alt_km, [ind.f107_sfu], [ind.f107a_sfu],
                               [ind.ap], version=0)
        return np.asarray(out, dtype=float).reshape(1, 11)
    lat = np.atleast_1d(np.asarray(lat_deg, dtype=float))
    lon = np.atleast_1d(np.asarray(lon_deg, dtype=float))
    alt = np.atleast_1d(np.asarray(alt_km, dtype=float))
    n = max(lat.size, lon.size, alt.size)
    lat, lon, alt = (np.broadcast_to(v, (n,)) for v in (lat, lon, alt))
    out = pymsis.calculate(
        np.repeat(d, n), lon, lat, alt,
        np.full(n, ind.f107_sfu), np.full(n, ind.f107a_sfu), np.tile(ind.ap, (n, 1)),
        version=0,
    )
    return np.asarray(out, dtype=float).reshape(n, 11)


def _sample_from_row(row: FloatArray) -> AtmosphereSample:
    n = np.nan_to_num(row[_PYMSIS_COLS], nan=0.0)
    return AtmosphereSample(n, float(row[0]), float(row[10]))


def relative_velocity_ECI(r_ECI_m: FloatArray, v_ECI_mps: FloatArray,
                          wind_ECI_mps: FloatArray, corotating: bool = True) -> FloatArray:
    """Velocity of the spacecraft relative to the air, in ECI [m/s].

    ``corotating=True`` (docs/model.md **[fix]** of eq. (40)): v − ω⊕ × r − u_wind.
    ``corotating=False`` reproduces the printed (40): v − u_wind.
    The incoming flow in the body frame is the negative of this vector.
    """
    r = np.asarray(r_ECI_m, dtype=float)
    v = np.asarray(v_ECI_mps, dtype=float)
    w = np.asarray(wind_ECI_mps, dtype=float)
    for name, a in (("r_ECI_m", r), ("v_ECI_mps", v), ("wind_ECI_mps", w)):
        if a.shape != (3,) or not math.isfinite(float(a[0]) + float(a[1]) + float(a[2])):
            raise ValueError(f"{name} must be a finite (3,) vector, got {a!r}")
    if corotating:
        # ω⊕ × r with ω⊕ = [0, 0, Ω]  (40) [fix]
        v = v - np.array([-OMEGA_EARTH_radps * r[1], OMEGA_EARTH_radps * r[0], 0.0])
    return v - w


class Atmosphere:
    """NRLMSISE-00 at a spacecraft position, optionally cached (see module docstring).

    Parameters
    ----------
    time : TimeScales
        Time scales of the run (UTC epoch).
    space_weather : IndexSource
        Parsed index file (:class:`SpaceWeather`), possibly scaled.
    update_interval_s : float
        0 evaluates MSIS at every call; > 0 uses the cached exponential profile.
    """

    def __init__(self, time: TimeScales, space_weather: IndexSource,
                 update_interval_s: float = 0.0) -> None:
        if not math.isfinite(update_interval_s) or update_interval_s < 0.0:
            raise ValueError(f"update_interval_s must be >= 0, got {update_interval_s}")
        self.time = time
        self.space_weather = space_weather
        self.update_interval_ns = round(update_interval_s * 1e9)
        self._bucket: int | None = None
        self._x0 = np.zeros(3)
        self._ln_n0 = np.zeros(8)
        self._g_n = np.zeros((8, 3))
        self._ln_rho0 = 0.0
        self._g_rho = np.zeros(3)
        self._T0 = 0.0
        self._g_T = np.zeros(3)
        self._n_calls_msis = 0

    @property
    def msis_calls(self) -> int:
        """Number of pymsis evaluations so far (for benchmarks)."""
        return self._n_calls_msis

    def indices(self, t_ns: int) -> MsisIndices:
        """Space-weather indices used at ``t_ns``."""
        return self.space_weather.indices(self.time.utc(t_ns))

    def sample_geodetic(self, t_ns: int, lat_deg: float, lon_deg: float, alt_km: float
                        ) -> AtmosphereSample:
        """Direct (uncached) NRLMSISE-00 at geodetic latitude/longitude [deg], height [km]."""
        utc = self.time.utc(t_ns)
        self._n_calls_msis += 1
        row = msis00_raw(utc, lat_deg, lon_deg, alt_km, self.space_weather.indices(utc))[0]
        return _sample_from_row(row)

    def sample(self, t_ns: int, r_ECEF_m: FloatArray) -> AtmosphereSample:
        """Atmosphere at ECEF position ``r_ECEF_m`` [m] and time ``t_ns``."""
        lat, lon, h_m = ecef_to_geodetic(r_ECEF_m)
        lat_deg, lon_deg, h_km = math.degrees(lat), math.degrees(lon), h_m * 1e-3
        if self.update_interval_ns == 0:
            return self.sample_geodetic(t_ns, lat_deg, lon_deg, h_km)
        bucket = int(t_ns) // self.update_interval_ns
        dlat = lat_deg - self._x0[0]
        dlon = math.remainder(lon_deg - self._x0[1], 360.0)
        if bucket != self._bucket or abs(dlat) > _MAX_STEP_deg or abs(dlon) > _MAX_STEP_deg:
            self._refresh(t_ns, lat_deg, lon_deg, h_km)
            self._bucket = bucket
            dlat = dlon = 0.0
        dx = np.array([dlat, dlon, h_km - self._x0[2]])
        return AtmosphereSample(np.exp(self._ln_n0 + self._g_n @ dx),
                                math.exp(self._ln_rho0 + float(self._g_rho @ dx)),
                                self._T0 + float(self._g_T @ dx))

    def _refresh(self, t_ns: int, lat_deg: float, lon_deg: float, h_km: float) -> None:
        """Evaluate MSIS at the point and at three offsets; store log-linear gradients."""
        utc = self.time.utc(t_ns)
        lat_c = max(min(lat_deg, 89.0), -89.0)  # keep the latitude offset inside ±90
        lats = np.array([lat_deg, lat_c + _DLAT_deg, lat_deg, lat_deg])
        lons = np.array([lon_deg, lon_deg, lon_deg + _DLAT_deg, lon_deg])
        alts = np.array([h_km, h_km, h_km, h_km + _DH_km])
        rows = msis00_raw(utc, lats, lons, alts, self.space_weather.indices(utc))
        self._n_calls_msis += 1
        n = np.nan_to_num(rows[:, _PYMSIS_COLS], nan=0.0)
        with np.errstate(divide="ignore"):
            ln_n = np.log(n)
        steps = np.array([lat_c + _DLAT_deg - lat_deg, _DLAT_deg, _DH_km])
        d_ln = (ln_n[1:] - ln_n[0]) / steps[:, None]  # (3, 8): d ln n / d(lat, lon, h)
        self._g_n = np.where(np.isfinite(d_ln), d_ln, 0.0).T  # (8, 3)
        self._ln_n0 = ln_n[0]
        ln_rho = np.log(rows[:, 0])
        self._ln_rho0 = float(ln_rho[0])
        self._g_rho = (ln_rho[1:] - ln_rho[0]) / steps
        self._T0 = float(rows[0, 10])
        self._g_T = (rows[1:, 10] - rows[0, 10]) / steps
        self._x0 = np.array([lat_deg, lon_deg, h_km])
