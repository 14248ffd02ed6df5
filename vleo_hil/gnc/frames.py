"""Time scales and the ECI <-> ECEF rotation shared by the truth simulator and the FSW.

Frames (stated once, see docs/environment.md):

* ECI is the GCRF (= ICRF axes, geocentric). ECEF is the ITRF-like Earth-fixed frame.
* **Approximation**: ECEF is obtained from ECI by a single rotation about z by the
  Earth rotation angle θ_ERA (IERS Conventions 2003/2010, eq. 5.15). Precession,
  nutation and polar motion are *neglected*, i.e. the GCRF is taken as the TIRS rotated
  about its z axis. Between 2012 and 2015 this misplaces the pole by ~0.17 deg
  (precession since J2000) plus up to ~20" of nutation; the choice is the minimum allowed
  by docs/model.md section 2 and is used identically by truth and FSW.
* UT1 = UTC(epoch) + DUT1 + elapsed SI time, DUT1 given by the caller (default 0;
  |DUT1| < 0.9 s); UT1 is continuous across leap seconds and the length-of-day excess
  (~1 ms/day, i.e. ~0.4 s/yr of UT1 drift, ~30 m at the equator per 0.4 s) is neglected.

Time scales: the run has a UTC calendar epoch and an integer ``t_ns`` of elapsed SI
time. TAI = UTC + ΔAT (leap-second table below), TT = TAI + 32.184 s, TDB ≈ TT
(difference < 2 ms, neglected). UTC at ``t_ns`` follows TAI back through the table, so a
leap second inside a run is handled.

Geodetic coordinates use the WGS-84 ellipsoid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Julian date of J2000.0 (2000-01-01 12:00 TT, used here in the UT1 and TT scales).
JD_J2000 = 2451545.0
#: Modified Julian date offset.
MJD_OFFSET = 2400000.5
#: TT - TAI [s].
TT_MINUS_TAI_S = 32.184
#: Earth rotation rate implied by the ERA rate, 2π·1.00273781191135448/86400 [rad/s].
OMEGA_EARTH_radps = 2.0 * math.pi * 1.00273781191135448 / 86400.0
#: WGS-84 semi-major axis [m] and flattening [-].
WGS84_A_m = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_B_m = WGS84_A_m * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

# TAI - UTC [s] from the given UTC date on (IERS Bulletin C); integer era since 1972.
_LEAP_TABLE: tuple[tuple[int, int, int, int], ...] = (
    (1972, 1, 1, 10), (1972, 7, 1, 11), (1973, 1, 1, 12), (1974, 1, 1, 13),
    (1975, 1, 1, 14), (1976, 1, 1, 15), (1977, 1, 1, 16), (1978, 1, 1, 17),
    (1979, 1, 1, 18), (1980, 1, 1, 19), (1981, 7, 1, 20), (1982, 7, 1, 21),
    (1983, 7, 1, 22), (1985, 7, 1, 23), (1988, 1, 1, 24), (1990, 1, 1, 25),
    (1991, 1, 1, 26), (1992, 7, 1, 27), (1993, 7, 1, 28), (1994, 7, 1, 29),
    (1996, 1, 1, 30), (1997, 7, 1, 31), (1999, 1, 1, 32), (2006, 1, 1, 33),
    (2009, 1, 1, 34), (2012, 7, 1, 35), (2015, 7, 1, 36), (2017, 1, 1, 37),
)
_LEAP_UTC = tuple(datetime(y, m, d, tzinfo=UTC) for y, m, d, _ in _LEAP_TABLE)
#: Leap seconds known up to this date (no leap second announced after 2017-01-01 as of
#: IERS Bulletin C 70, 2025); later dates keep 37 s.
_LEAP_VALID_UNTIL = datetime(2026, 6, 30, tzinfo=UTC)


def as_utc(dt: datetime) -> datetime:
    """Return ``dt`` as an aware UTC datetime (a naive datetime is taken as UTC)."""
    if not isinstance(dt, datetime):
        raise TypeError(f"expected a datetime, got {type(dt).__name__}")
    if dt.tzinfo is None:
        return dt.replace(tzinfo=UTC)
    return dt.astimezone(UTC)


def delta_at_s(utc: datetime) -> int:
    """TAI − UTC [s] at the UTC instant ``utc`` (leap-second table, 1972 onwards)."""
    utc = as_utc(utc)
    if utc < _LEAP_UTC[0]:
        raise ValueError(f"UTC {utc.isoformat()} is before 1972-01-01; no leap-second model")
    out = _LEAP_TABLE[0][3]
    for t0, row in zip(_LEAP_UTC, _LEAP_TABLE, strict=True):
        if utc >= t0:
            out = row[3]
        else:
            break
    return out


def jd_parts(dt: datetime) -> tuple[float, float]:
    """Two-part Julian date ``(jd_whole, jd_frac)`` of a calendar instant in its own scale.

    ``jd_whole`` ends in .5 (midnight), ``jd_frac`` is the day fraction in [0, 1).
    Fliegel & Van Flandern day number (valid for Gregorian dates).
    """
    y, m, d = dt.year, dt.month, dt.day
    a = (14 - m) // 12
    yy = y + 4800 - a
    mm = m + 12 * a - 3
    jdn = d + (153 * mm + 2) // 5 + 365 * yy + yy // 4 - yy // 100 + yy // 400 - 32045
    sec = dt.hour * 3600.0 + dt.minute * 60.0 + dt.second + dt.microsecond * 1e-6
    return float(jdn) - 0.5, sec / 86400.0


@dataclass(frozen=True, slots=True)
class TimeScales:
    """Time scales of one run: a UTC calendar epoch plus elapsed SI time ``t_ns``.

    Parameters
    ----------
    epoch_utc : datetime
        Run epoch (UTC; naive is taken as UTC).
    dut1_s : float
        UT1 − UTC [s], constant over the run (default 0).
    """

    epoch_utc: datetime
    dut1_s: float = 0.0
    _w0: float = field(init=False, repr=False, default=0.0)
    _f0: float = field(init=False, repr=False, default=0.0)
    _dat0: int = field(init=False, repr=False, default=0)
    _leaps: tuple[tuple[int, int], ...] = field(init=False, repr=False, default=())

    def __post_init__(self) -> None:
        epoch = as_utc(self.epoch_utc)
        object.__setattr__(self, "epoch_utc", epoch)
        if not math.isfinite(self.dut1_s) or abs(self.dut1_s) > 1.0:
            raise ValueError(f"dut1_s must be finite and |dut1_s| <= 1 s, got {self.dut1_s}")
        w, f = jd_parts(epoch)
        dat0 = delta_at_s(epoch)
        # elapsed SI time [ns] at which each later leap second has been absorbed, and the
        # cumulative UTC offset [s] from then on
        leaps = []
        for t0, row in zip(_LEAP_UTC, _LEAP_TABLE, strict=True):
            if t0 > epoch:
                extra = row[3] - dat0
                t_ns = round((t0 - epoch).total_seconds()) * 10**9 + extra * 10**9
                leaps.append((t_ns, extra))
        object.__setattr__(self, "_w0", w)
        object.__setattr__(self, "_f0", f)
        object.__setattr__(self, "_dat0", dat0)
        object.__setattr__(self, "_leaps", tuple(leaps))

    def _leap_offset_s(self, t_ns: int) -> int:
        """Leap seconds inserted between the epoch and ``t_ns`` (UTC lags SI time)."""
        out = 0
        for t_l, extra in self._leaps:
            if t_ns >= t_l:
                out = extra
            else:
                break
        return out

    def tt_days_since_j2000_parts(self, t_ns: int) -> tuple[float, float]:
        """(whole, fraction) of TT days since J2000.0 at ``t_ns``."""
        q, r = divmod(int(t_ns), 86_400_000_000_000)
        frac = self._f0 + (self._dat0 + TT_MINUS_TAI_S) / 86400.0 + r / 86400e9
        return self._w0 - JD_J2000 + q, frac

    def tt_days_since_j2000(self, t_ns: int) -> float:
        """TT days since J2000.0 at ``t_ns`` [day] (≈ TDB)."""
        w, f = self.tt_days_since_j2000_parts(t_ns)
        return w + f

    def jd_tt(self, t_ns: int) -> tuple[float, float]:
        """Two-part TT Julian date at ``t_ns`` [day]; sum the parts for a single float."""
        w, f = self.tt_days_since_j2000_parts(t_ns)
        return JD_J2000 + w, f

    def utc(self, t_ns: int) -> datetime:
        """UTC calendar instant at ``t_ns`` (follows leap seconds inside the run;
        microsecond resolution)."""
        t_utc_ns = int(t_ns) - self._leap_offset_s(t_ns) * 10**9
        return self.epoch_utc + timedelta(microseconds=t_utc_ns // 1000)

    def ut1_days_since_j2000(self, t_ns: int) -> tuple[float, float]:
        """(whole, fraction) of UT1 days since JD 2451545.0 at ``t_ns``.

        UT1 runs at the SI rate from UTC(epoch) + DUT1 (it does not jump with UTC at a
        leap second; the length-of-day excess, ~1 ms/day, is neglected). Kept in two parts
        so that the Earth rotation angle keeps ~1e-11 rad precision.
        """
        q, r = divmod(int(t_ns), 86_400_000_000_000)
        return self._w0 - JD_J2000 + q, self._f0 + (r * 1e-9 + self.dut1_s) / 86400.0

    def jd_ut1(self, t_ns: int) -> float:
        """UT1 Julian date at ``t_ns`` [day] (single float, ~40 µs resolution)."""
        w, f = self.ut1_days_since_j2000(t_ns)
        return JD_J2000 + w + f

    def era_rad(self, t_ns: int) -> float:
        """Earth rotation angle at ``t_ns`` [rad], full precision."""
        w, f = self.ut1_days_since_j2000(t_ns)
        return era_rad(JD_J2000 + w, f)

    def C_ECI2ECEF(self, t_ns: int) -> FloatArray:
        """Rotation matrix ECI -> ECEF at ``t_ns`` (``r_ECEF = C @ r_ECI``)."""
        return rot_z(self.era_rad(t_ns))

    def check_leap_table(self, t_ns: int) -> None:
        """Raise if ``t_ns`` lies beyond the date up to which the leap table is known."""
        if self.utc(t_ns) > _LEAP_VALID_UNTIL:
            raise ValueError(
                f"UTC {self.utc(t_ns).isoformat()} is after {_LEAP_VALID_UNTIL.date()}, "
                "the end of the leap-second table"
            )


def era_rad(jd_ut1: float, jd_ut1_frac: float = 0.0) -> float:
    """Earth rotation angle θ [rad] in [0, 2π), IERS 2003 (Conventions eq. 5.15).

    θ = 2π (0.7790572732640 + 1.00273781191135448 · D_U), D_U = JD_UT1 − 2451545.0.
    The date may be split over two arguments (any split) to keep precision.
    """
    # Split as in SOFA iauEra00 so the large integer part is removed first.
    if jd_ut1 < jd_ut1_frac:
        d1, d2 = jd_ut1, jd_ut1_frac
    else:
        d1, d2 = jd_ut1_frac, jd_ut1
    t = d1 + (d2 - JD_J2000)
    f = math.fmod(d1, 1.0) + math.fmod(d2, 1.0)
    theta = 2.0 * math.pi * (f + 0.7790572732640 + 0.00273781191135448 * t)
    return theta % (2.0 * math.pi)


def gmst82_rad(jd_ut1: float, jd_ut1_frac: float = 0.0) -> float:
    """Greenwich mean sidereal time, IAU 1982 model [rad] in [0, 2π).

    Given for comparison with published GMST values (Vallado 2013 eq. 3-47); the frame
    rotation uses :func:`era_rad`.
    """
    t_ut1 = ((jd_ut1 - JD_J2000) + jd_ut1_frac) / 36525.0
    day_frac = math.fmod(jd_ut1, 1.0) + math.fmod(jd_ut1_frac, 1.0)
    # GMST [s] = 24110.54841 + 8640184.812866 T + 0.093104 T² − 6.2e-6 T³ (+ UT1 of day)
    gmst_s = (
        24110.54841 - 43200.0
        + (8640184.812866 + (0.093104 - 6.2e-6 * t_ut1) * t_ut1) * t_ut1
        + 86400.0 * day_frac
    )
    return (gmst_s % 86400.0) / 86400.0 * 2.0 * math.pi


def rot_z(angle_rad: float) -> FloatArray:
    """Passive rotation about z by ``angle_rad``: components in the rotated frame."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def C_ECI2ECEF(jd_ut1: float, jd_ut1_frac: float = 0.0) -> FloatArray:
    """Rotation matrix ECI -> ECEF at UT1 Julian date ``jd_ut1 (+ jd_ut1_frac)``.

    ``r_ECEF = C @ r_ECI``. Rotation about z by the ERA only (see module docstring).
    """
    return rot_z(era_rad(jd_ut1, jd_ut1_frac))


def _as_vec3(x: FloatArray, name: str) -> FloatArray:
    a = np.asarray(x, dtype=float)
    if a.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {a.shape}")
    # a sum is non-finite iff a component is (inf - inf = nan); cheaper than np.all
    if not math.isfinite(float(a[0]) + float(a[1]) + float(a[2])):
        raise ValueError(f"{name} has non-finite components: {a}")
    return a


def _as_dcm(C: FloatArray) -> FloatArray:
    a = np.asarray(C, dtype=float)
    if a.shape != (3, 3):
        raise ValueError(f"C_ECI2ECEF must have shape (3, 3), got {a.shape}")
    return a


_OMEGA_VEC = np.array([0.0, 0.0, OMEGA_EARTH_radps])


def r_ECI_to_ECEF(r_ECI_m: FloatArray, C_ECI2ECEF: FloatArray) -> FloatArray:
    """Position ECI -> ECEF [m]."""
    return _as_dcm(C_ECI2ECEF) @ _as_vec3(r_ECI_m, "r_ECI_m")


def r_ECEF_to_ECI(r_ECEF_m: FloatArray, C_ECI2ECEF: FloatArray) -> FloatArray:
    """Position ECEF -> ECI [m]."""
    return _as_dcm(C_ECI2ECEF).T @ _as_vec3(r_ECEF_m, "r_ECEF_m")


def v_ECI_to_ECEF(r_ECI_m: FloatArray, v_ECI_mps: FloatArray, C_ECI2ECEF: FloatArray
                  ) -> FloatArray:
    """Velocity ECI -> ECEF [m/s]: v_ECEF = C (v_ECI − ω⊕ × r_ECI)."""
    r = _as_vec3(r_ECI_m, "r_ECI_m")
    v = _as_vec3(v_ECI_mps, "v_ECI_mps")
    return _as_dcm(C_ECI2ECEF) @ (v - np.cross(_OMEGA_VEC, r))


def v_ECEF_to_ECI(r_ECEF_m: FloatArray, v_ECEF_mps: FloatArray, C_ECI2ECEF: FloatArray
                  ) -> FloatArray:
    """Velocity ECEF -> ECI [m/s]: v_ECI = Cᵀ v_ECEF + ω⊕ × r_ECI."""
    C = _as_dcm(C_ECI2ECEF)
    r_ECI = C.T @ _as_vec3(r_ECEF_m, "r_ECEF_m")
    return C.T @ _as_vec3(v_ECEF_mps, "v_ECEF_mps") + np.cross(_OMEGA_VEC, r_ECI)


def ecef_to_geodetic(r_ECEF_m: FloatArray) -> tuple[float, float, float]:
    """WGS-84 geodetic latitude [rad], longitude [rad] and ellipsoidal height [m].

    Bowring's parametric-latitude iteration (Bowring 1976), three passes give < 1e-12 rad
    for heights from −10 km to 10⁵ km. Longitude in (−π, π].
    """
    x, y, z = _as_vec3(r_ECEF_m, "r_ECEF_m")
    a, b, e2 = WGS84_A_m, WGS84_B_m, WGS84_E2
    ep2 = e2 / (1.0 - e2)
    p = math.hypot(x, y)
    lon = math.atan2(y, x)
    if p < 1e-9 * a:  # on the polar axis
        lat = math.copysign(math.pi / 2, z) if z != 0.0 else 0.0
        return lat, lon, abs(z) - b
    beta = math.atan2(z, (1.0 - WGS84_F) * p)
    lat = 2.0 * math.pi
    for _ in range(5):
        sb, cb = math.sin(beta), math.cos(beta)
        lat_new = math.atan2(z + ep2 * b * sb**3, p - e2 * a * cb**3)
        done = abs(lat_new - lat) < 1e-14
        lat = lat_new
        if done:
            break
        beta = math.atan2((1.0 - WGS84_F) * math.sin(lat), math.cos(lat))
    sl, cl = math.sin(lat), math.cos(lat)
    n = a / math.sqrt(1.0 - e2 * sl * sl)
    # height formula stable at all latitudes
    h = p * cl + z * sl - a * a / n
    return lat, lon, h


def geodetic_to_ecef(lat_rad: float, lon_rad: float, h_m: float) -> FloatArray:
    """ECEF position [m] of WGS-84 geodetic latitude/longitude [rad] and height [m]."""
    for name, v in (("lat_rad", lat_rad), ("lon_rad", lon_rad), ("h_m", h_m)):
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v}")
    if abs(lat_rad) > math.pi / 2 + 1e-12:
        raise ValueError(f"lat_rad must lie in [-π/2, π/2], got {lat_rad}")
    sl, cl = math.sin(lat_rad), math.cos(lat_rad)
    n = WGS84_A_m / math.sqrt(1.0 - WGS84_E2 * sl * sl)
    return np.array(
        [(n + h_m) * cl * math.cos(lon_rad), (n + h_m) * cl * math.sin(lon_rad),
         (n * (1.0 - WGS84_E2) + h_m) * sl]
    )
