"""Sun position (DE421 or the analytic low-precision Sun) and the eclipse factor.

Frames and time: positions are geocentric, ICRF axes (= ECI of this project, see
:mod:`vleo_hil.gnc.frames`), geometric (no light time, no aberration), in metres. The
ephemeris argument is the TDB Julian date, taken equal to TT (|TDB − TT| < 2 ms).

* ``"de421"`` – JPL DE421 through ``jplephem`` from the ``de421`` package (Chebyshev
  series shipped as numpy arrays): Sun − (EMB − Moon_geocentric / (1 + EMRAT)).
* ``"analytic"`` – the Astronomical Almanac low-precision formulae (Vallado 2013,
  Algorithm 29), which give the apparent Sun referred to the mean equinox of date; here
  the aberration (+20.496"/R in longitude) is removed and the longitude is precessed back
  to J2000 (−5029.0966" T − 1.11113" T², ecliptic of J2000, ε_J2000 = 23.4392911°), and
  the 6.40" sin D monthly term of the Earth about the Earth-Moon barycentre is added, so
  both options give the same quantity. Max direction error vs DE421 over 2012-2015:
  0.0081 deg (0.0099 deg without the lunar term); distance error < 1e-4 relative.

Eclipse: cylindrical shadow of an oblate Earth (WGS-84). Scaling ECI z by a/b maps the
ellipsoid onto the sphere of radius a and the shadow cylinder along ŝ onto the cylinder
along S ŝ (an affine map keeps lines and tangency), so the test is done on the sphere in
scaled space. ECI z is the Earth's axis under this project's frame approximation.
c_ecl = 1 in sunlight, 0 in the shadow (no penumbra).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from vleo_hil.gnc.frames import JD_J2000, WGS84_F, WGS84_A_m

FloatArray = NDArray[np.float64]

AU_m = 149597870700.0
_KINDS = ("de421", "analytic")


class Ephemeris421:
    """DE421 geocentric Sun (and Moon) in ICRF [m] via jplephem's package ephemeris."""

    def __init__(self) -> None:
        import warnings

        import de421
        from jplephem.ephem import Ephemeris

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._eph = Ephemeris(de421)
        self._earth_share = float(self._eph.earth_share)
        self.AU_km = float(self._eph.AU)

    def sun_ECI_m(self, jd_tdb: float, jd_tdb_frac: float = 0.0) -> FloatArray:
        """Earth -> Sun vector [m], ICRF axes, at TDB Julian date (two parts)."""
        e = self._eph
        sun = e.position("sun", jd_tdb, jd_tdb_frac)
        emb = e.position("earthmoon", jd_tdb, jd_tdb_frac)
        moon = e.position("moon", jd_tdb, jd_tdb_frac)
        earth = emb - moon * self._earth_share
        return np.asarray(sun - earth, dtype=float).reshape(3) * 1e3

    def moon_ECI_m(self, jd_tdb: float, jd_tdb_frac: float = 0.0) -> FloatArray:
        """Earth -> Moon vector [m], ICRF axes."""
        return np.asarray(self._eph.position("moon", jd_tdb, jd_tdb_frac),
                          dtype=float).reshape(3) * 1e3


def sun_analytic_ECI_m(jd_tt: float, jd_tt_frac: float = 0.0) -> FloatArray:
    """Low-precision Earth -> Sun vector [m], geometric, J2000/ICRF axes."""
    n = (jd_tt - JD_J2000) + jd_tt_frac
    T = n / 36525.0
    L = 280.460 + 0.9856474 * n  # mean longitude of date, includes aberration [deg]
    g = math.radians(357.528 + 0.9856003 * n)  # mean anomaly
    R_au = 1.00014 - 0.01671 * math.cos(g) - 0.00014 * math.cos(2 * g)
    lam = L + 1.915 * math.sin(g) + 0.020 * math.sin(2 * g)  # apparent, of date [deg]
    lam += 20.496 / 3600.0 / R_au  # remove annual aberration -> geometric
    # Earth's monthly motion about the Earth-Moon barycentre (Montenbruck & Pfleger,
    # "Astronomy on the Personal Computer", sun perturbation 6.40" sin D)
    D = math.radians(297.8501921 + 445267.1114034 * T)
    lam += 6.40 / 3600.0 * math.sin(D)
    lam -= (5029.0966 * T + 1.11113 * T * T) / 3600.0  # precess to the J2000 equinox
    lam_r = math.radians(lam % 360.0)
    eps = math.radians(23.4392911)
    r = R_au * AU_m
    return np.array([r * math.cos(lam_r), r * math.cos(eps) * math.sin(lam_r),
                     r * math.sin(eps) * math.sin(lam_r)])


class SunModel:
    """Earth -> Sun vector in ECI from a chosen model, with optional interpolation.

    Parameters
    ----------
    kind : str
        ``"de421"`` or ``"analytic"``.
    interp_interval_s : float
        > 0: evaluate on a grid of this spacing (TT) and interpolate linearly (the
        chord error over 60 s is ~3 m at 1 AU); 0: evaluate at every call.
    """

    def __init__(self, kind: str = "de421", interp_interval_s: float = 0.0) -> None:
        if kind not in _KINDS:
            raise ValueError(f"sun model {kind!r} unknown; choose one of {_KINDS}")
        if not math.isfinite(interp_interval_s) or interp_interval_s < 0.0:
            raise ValueError(f"interp_interval_s must be >= 0, got {interp_interval_s}")
        self.kind = kind
        self._eph = Ephemeris421() if kind == "de421" else None
        self._dt_day = interp_interval_s / 86400.0
        self._nodes: dict[tuple[float, int], FloatArray] = {}

    def _raw(self, jd_tt: float, jd_tt_frac: float) -> FloatArray:
        if self._eph is not None:
            return self._eph.sun_ECI_m(jd_tt, jd_tt_frac)
        return sun_analytic_ECI_m(jd_tt, jd_tt_frac)

    def sun_ECI_m(self, jd_tt: float, jd_tt_frac: float = 0.0) -> FloatArray:
        """Earth -> Sun vector [m] in ECI at TT Julian date ``jd_tt (+ jd_tt_frac)``."""
        if self._dt_day == 0.0:
            return self._raw(jd_tt, jd_tt_frac)
        k = math.floor(jd_tt_frac / self._dt_day)
        w = jd_tt_frac / self._dt_day - k
        ends = []
        for kk in (k, k + 1):
            key = (jd_tt, kk)
            v = self._nodes.get(key)
            if v is None:
                if len(self._nodes) > 8:
                    self._nodes.clear()
                v = self._raw(jd_tt, kk * self._dt_day)
                self._nodes[key] = v
            ends.append(v)
        return (1.0 - w) * ends[0] + w * ends[1]


def eclipse_factor(r_ECI_m: FloatArray, r_sun_ECI_m: FloatArray,
                   R_eq_m: float = WGS84_A_m, flattening: float = WGS84_F) -> float:
    """Illumination factor c_ecl: 1 sunlit, 0 in the cylindrical shadow of the Earth.

    Oblate Earth (equatorial radius ``R_eq_m``, ``flattening``; 0 gives a sphere): z is
    scaled by 1/(1 − f) so the ellipsoid becomes a sphere of radius ``R_eq_m``.
    """
    k = 1.0 / (1.0 - flattening)
    px, py, pz = float(r_ECI_m[0]), float(r_ECI_m[1]), float(r_ECI_m[2]) * k
    sx, sy, sz = float(r_sun_ECI_m[0]), float(r_sun_ECI_m[1]), float(r_sun_ECI_m[2]) * k
    sn = math.sqrt(sx * sx + sy * sy + sz * sz)
    if sn == 0.0 or not math.isfinite(sn):
        raise ValueError(f"r_sun_ECI_m must be a finite non-zero vector, got {r_sun_ECI_m}")
    sx, sy, sz = sx / sn, sy / sn, sz / sn
    along = px * sx + py * sy + pz * sz
    if along >= 0.0:
        return 1.0
    dx, dy, dz = px - along * sx, py - along * sy, pz - along * sz
    return 0.0 if dx * dx + dy * dy + dz * dz < R_eq_m * R_eq_m else 1.0
