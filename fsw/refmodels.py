"""The flight software's own reference models (no simulator import): the Sun direction
(analytic), the geomagnetic main field (IGRF truncated at degree 6, own coefficients)
and two-body + J2 gravity. All in the project's ECI (see :mod:`vleo_hil.gnc.frames`).

Accuracy (tests/fsw/test_refmodels.py, against the simulator's full models):

* Sun: Astronomical Almanac low-precision formulae (Vallado 2013, Algorithm 29), mean
  ecliptic longitude precessed to J2000 by −5029.0966" per century; direction error vs
  DE421 below 0.02 deg over 2012-2015.
* Magnetic field: IGRF-14 Gauss coefficients n ≤ 6 for 2010.0 and 2015.0 (copied from
  ``sim_server/environment/data/IGRF14.shc``, itself from the ppigrf package; see
  fsw/SOURCES.md), linear in time; the omitted degrees 7..13 leave a direction error
  of order 1 deg at 250 km.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
from numpy.typing import NDArray

from vleo_hil.gnc.orbit import J2_EARTH, MU_EARTH_m3ps2, R_EARTH_m

FloatArray = NDArray[np.float64]

AU_m = 149597870700.0
DEG = math.pi / 180.0
#: IGRF reference radius [m].
IGRF_A_m = 6371.2e3
IGRF_NMAX = 6

#: n, m, g(2010), h(2010), g(2015), h(2015) [nT], Schmidt semi-normalised (IGRF-14).
_IGRF_TABLE = """
 1  0  -29496.57       0.00  -29441.46       0.00
 1  1   -1586.42    4944.26   -1501.77    4795.99
 2  0   -2396.06       0.00   -2445.88       0.00
 2  1    3026.34   -2708.54    3012.20   -2845.41
 2  2    1668.17    -575.73    1676.35    -642.17
 3  0    1339.85       0.00    1350.33       0.00
 3  1   -2326.54    -160.40   -2352.26    -115.29
 3  2    1232.10     251.75    1225.85     245.04
 3  3     633.73    -537.03     581.69    -538.70
 4  0     912.66       0.00     907.42       0.00
 4  1     808.97     286.48     813.68     283.54
 4  2     166.58    -211.03     120.49    -188.43
 4  3    -356.83     164.46    -334.85     180.95
 4  4      89.40    -309.72      70.38    -329.23
 5  0    -230.87       0.00    -232.91       0.00
 5  1     357.29      44.58     360.14      46.98
 5  2     200.26     189.01     192.35     196.98
 5  3    -141.05    -118.06    -140.94    -119.14
 5  4    -163.17      -0.01    -157.40      15.98
 5  5      -8.03     101.04       4.30     100.12
 6  0      72.78       0.00      69.55       0.00
 6  1      68.69     -20.90      67.57     -20.61
 6  2      75.92      44.18      72.79      33.30
 6  3    -141.40      61.54    -129.85      58.74
 6  4     -22.83     -66.26     -28.93     -66.64
 6  5      13.10       3.02      13.14       7.35
 6  6     -78.09      55.40     -70.85      62.41
"""


def _parse_table() -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    n1 = IGRF_NMAX + 1
    g0, h0, g1, h1 = (np.zeros((n1, n1)) for _ in range(4))
    for line in _IGRF_TABLE.strip().splitlines():
        p = line.split()
        n, m = int(p[0]), int(p[1])
        g0[n, m], h0[n, m], g1[n, m], h1[n, m] = (float(x) for x in p[2:6])
    return g0, h0, g1, h1


_G2010, _H2010, _G2015, _H2015 = _parse_table()


def decimal_year(utc: datetime) -> float:
    """Decimal year of a UTC instant."""
    t = utc.astimezone(UTC) if utc.tzinfo else utc.replace(tzinfo=UTC)
    y0 = datetime(t.year, 1, 1, tzinfo=UTC)
    y1 = datetime(t.year + 1, 1, 1, tzinfo=UTC)
    return t.year + (t - y0).total_seconds() / (y1 - y0).total_seconds()


def igrf_coefficients(year: float) -> tuple[FloatArray, FloatArray]:
    """Gauss coefficients g, h [nT] (n ≤ 6) at decimal ``year``, linear between 2010 and
    2015 and extrapolated with the same slope in 2005..2020 (outside: ValueError)."""
    if not (math.isfinite(year) and 2005.0 <= year <= 2020.0):
        raise ValueError(f"year {year!r}: the on-board field model covers 2005-2020")
    w = (year - 2010.0) / 5.0
    return _G2010 + w * (_G2015 - _G2010), _H2010 + w * (_H2015 - _H2010)


def _schmidt_to_gauss(nmax: int) -> FloatArray:
    """Factors S[n, m] turning Schmidt semi-normalised coefficients into the Gauss-
    normalised ones of the recursion below (Wertz 1978, appendix H)."""
    S = np.zeros((nmax + 1, nmax + 1))
    S[0, 0] = 1.0
    for n in range(1, nmax + 1):
        S[n, 0] = S[n - 1, 0] * (2 * n - 1) / n
        for m in range(1, n + 1):
            S[n, m] = S[n, m - 1] * math.sqrt((n - m + 1) * (2 if m == 1 else 1) / (n + m))
    return S


_S = _schmidt_to_gauss(IGRF_NMAX)


def field_ECEF_T(r_ECEF_m: FloatArray, g_nT: FloatArray, h_nT: FloatArray) -> FloatArray:
    """Main field B = −∇V [T] in ECEF axes at the geocentric ECEF position [m].

    V = a Σ (a/r)^(n+1) Σ (g cos mφ + h sin mφ) P_n^m(cos θ); Gauss-normalised Legendre
    functions and their θ-derivatives by the Wertz recursion, Schmidt coefficients
    converted with :func:`_schmidt_to_gauss`.
    """
    r_vec = np.asarray(r_ECEF_m, dtype=float)
    if r_vec.shape != (3,) or not np.all(np.isfinite(r_vec)):
        raise ValueError(f"r_ECEF_m: expected 3 finite values, got {r_ECEF_m!r}")
    nmax = g_nT.shape[0] - 1
    S = _S if nmax == IGRF_NMAX else _schmidt_to_gauss(nmax)
    x, y, z = (float(c) for c in r_vec)
    r = math.sqrt(x * x + y * y + z * z)
    if r < 0.5 * IGRF_A_m:
        raise ValueError(f"r_ECEF_m = {r_vec} is deep inside the Earth")
    rho = math.hypot(x, y)
    ct, st = z / r, rho / r
    phi = math.atan2(y, x)
    P = np.zeros((nmax + 1, nmax + 1))
    dP = np.zeros((nmax + 1, nmax + 1))
    P[0, 0] = 1.0
    for n in range(1, nmax + 1):
        for m in range(n + 1):
            if m == n:
                P[n, n] = st * P[n - 1, n - 1]
                dP[n, n] = st * dP[n - 1, n - 1] + ct * P[n - 1, n - 1]
            else:
                K = 0.0 if n == 1 else ((n - 1) ** 2 - m * m) / ((2 * n - 1) * (2 * n - 3))
                Pm2 = P[n - 2, m] if n >= 2 else 0.0
                dPm2 = dP[n - 2, m] if n >= 2 else 0.0
                P[n, m] = ct * P[n - 1, m] - K * Pm2
                dP[n, m] = ct * dP[n - 1, m] - st * P[n - 1, m] - K * dPm2
    Br = Bt = Bp = 0.0
    ar = IGRF_A_m / r
    arn = ar * ar
    for n in range(1, nmax + 1):
        arn *= ar  # (a/r)^(n+2)
        for m in range(n + 1):
            g = S[n, m] * g_nT[n, m]
            h = S[n, m] * h_nT[n, m]
            cm, sm = math.cos(m * phi), math.sin(m * phi)
            gh = g * cm + h * sm
            Br += (n + 1) * arn * gh * P[n, m]
            Bt -= arn * gh * dP[n, m]
            Bp += arn * m * (g * sm - h * cm) * P[n, m]
    Bp /= max(st, 1e-9)
    cp, sp = math.cos(phi), math.sin(phi)
    e_r = np.array([st * cp, st * sp, ct])
    e_t = np.array([ct * cp, ct * sp, -st])
    e_p = np.array([-sp, cp, 0.0])
    return 1e-9 * (Br * e_r + Bt * e_t + Bp * e_p)


def field_ECI_T(r_ECI_m: FloatArray, C_ECI2ECEF: FloatArray, year: float) -> FloatArray:
    """Main field [T] in ECI axes at ``r_ECI_m`` [m] (``C_ECI2ECEF`` from
    :meth:`vleo_hil.gnc.frames.TimeScales.C_ECI2ECEF`)."""
    g, h = igrf_coefficients(year)
    C = np.asarray(C_ECI2ECEF, dtype=float)
    return np.asarray(C.T @ field_ECEF_T(C @ np.asarray(r_ECI_m, dtype=float), g, h))


def sun_ECI_m(t_tt_days_since_j2000: float) -> FloatArray:
    """Earth -> Sun vector [m], J2000 ECI axes (Vallado 2013, Algorithm 29, precessed).

    :param t_tt_days_since_j2000: TT days since J2000.0 (TimeScales.tt_days_since_j2000).
    """
    d = float(t_tt_days_since_j2000)
    if not math.isfinite(d):
        raise ValueError(f"t_tt_days_since_j2000: non-finite {d!r}")
    T = d / 36525.0
    lam_M = 280.460 + 36000.771 * T
    M = (357.5291092 + 35999.05034 * T) * DEG
    lam = lam_M + 1.914666471 * math.sin(M) + 0.019994643 * math.sin(2 * M)
    lam -= 5029.0966 / 3600.0 * T  # precess the longitude of date back to J2000
    lam *= DEG
    r_au = 1.000140612 - 0.016708617 * math.cos(M) - 0.000139589 * math.cos(2 * M)
    eps = 23.4392911 * DEG  # ecliptic of J2000
    return r_au * AU_m * np.array([math.cos(lam), math.cos(eps) * math.sin(lam),
                                   math.sin(eps) * math.sin(lam)])


def sun_direction_ECI(t_tt_days_since_j2000: float, r_ECI_m: FloatArray | None = None
                      ) -> FloatArray:
    """Unit vector from the spacecraft (or the Earth's centre) to the Sun, ECI."""
    s = sun_ECI_m(t_tt_days_since_j2000)
    if r_ECI_m is not None:
        s = s - np.asarray(r_ECI_m, dtype=float)
    return np.asarray(s / np.linalg.norm(s))


def in_earth_shadow(r_ECI_m: FloatArray, s_hat_ECI: FloatArray,
                    R_m: float = R_EARTH_m) -> bool:
    """Cylindrical-shadow test of a spherical Earth (true: eclipse)."""
    r = np.asarray(r_ECI_m, dtype=float)
    along = float(r @ s_hat_ECI)
    if along >= 0.0:
        return False
    return float(np.linalg.norm(r - along * s_hat_ECI)) < R_m


def gravity_J2_mps2(r_ECI_m: FloatArray, mu_m3ps2: float = MU_EARTH_m3ps2,
                    J2: float = J2_EARTH, R_m: float = R_EARTH_m) -> FloatArray:
    """Two-body + J2 acceleration [m/s²] (ECI z as the Earth's axis)."""
    r = np.asarray(r_ECI_m, dtype=float)
    rn = float(np.linalg.norm(r))
    if not (math.isfinite(rn) and rn > 0.5 * R_m):
        raise ValueError(f"r_ECI_m: {r!r} is not a position above the Earth")
    zr2 = (r[2] / rn) ** 2
    c = 1.5 * J2 * mu_m3ps2 * R_m**2 / rn**5
    return np.asarray(-mu_m3ps2 * r / rn**3
                      + c * r * np.array([5 * zr2 - 1, 5 * zr2 - 1, 5 * zr2 - 3]))


__all__ = [
    "IGRF_NMAX",
    "AU_m",
    "IGRF_A_m",
    "decimal_year",
    "field_ECEF_T",
    "field_ECI_T",
    "gravity_J2_mps2",
    "igrf_coefficients",
    "in_earth_shadow",
    "sun_ECI_m",
    "sun_direction_ECI",
]
