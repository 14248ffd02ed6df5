"""IGRF-14 main field at the spacecraft, in ECI [T] (docs/model.md section 3).

The coefficient file ``data/IGRF14.shc`` (from the ppigrf package) is parsed once. The
Gauss coefficients g_nm, h_nm [nT] (Schmidt semi-normalised) are interpolated linearly in
time between the 5-year epochs (the last column, 2030, is the 2025 model plus five years
of its predictive secular variation, as distributed). The potential

    V = a Σ_n (a/r)^(n+1) Σ_m P_nm^S(cosθ) (g_nm cos mφ + h_nm sin mφ),  B = −∇V,

with a = 6371.2 km is evaluated by the same numba spherical-harmonic kernel as the
gravity field (:mod:`.gravity`): Schmidt P_nm^S = P̄_nm / √(2n+1), so the kernel runs with
C_nm = g_nm/√(2n+1), S_nm = h_nm/√(2n+1), "GM" = a², "R" = a. Geocentric ECEF in, B in ECEF
out, then rotated to ECI with the same ECI->ECEF matrix as everything else.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vleo_hil.gnc.frames import as_utc

from .gravity import _sh_kernel, recursion_coefficients

FloatArray = NDArray[np.float64]

IGRF_FILE = Path(__file__).resolve().parent / "data" / "IGRF14.shc"
#: IGRF reference radius [m].
IGRF_A_m = 6371.2e3


def read_shc(path: Path = IGRF_FILE) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Parse a ``.shc`` file: (epochs [decimal year] (K,), g (K, N+1, N+1), h) in nT."""
    header_done = False
    epochs: list[float] = []
    rows: list[tuple[int, int, list[float]]] = []
    nmax = 0
    with open(path, encoding="ascii") as fh:
        for line in fh:
            if line.startswith("#") or not line.strip():
                continue
            parts = line.split()
            if not header_done:
                nmax = int(parts[1])
                header_done = True
                continue
            if not epochs:
                epochs = [float(p) for p in parts]
                continue
            rows.append((int(parts[0]), int(parts[1]), [float(p) for p in parts[2:]]))
    K = len(epochs)
    g = np.zeros((K, nmax + 1, nmax + 1))
    h = np.zeros((K, nmax + 1, nmax + 1))
    for n, m, vals in rows:
        if len(vals) != K:
            raise ValueError(f"{path}: row n={n}, m={m} has {len(vals)} values, expected {K}")
        if m >= 0:
            g[:, n, m] = vals
        else:
            h[:, n, -m] = vals
    return np.array(epochs), g, h


def decimal_year(utc: datetime) -> float:
    """Decimal year of a UTC instant (fraction of the actual year length)."""
    t = as_utc(utc)
    y0 = datetime(t.year, 1, 1, tzinfo=UTC)
    y1 = datetime(t.year + 1, 1, 1, tzinfo=UTC)
    return t.year + (t - y0).total_seconds() / (y1 - y0).total_seconds()


class MagneticField:
    """IGRF main field evaluated with a fixed coefficient set per epoch.

    Coefficients are re-interpolated only when :meth:`set_epoch` is called with a date
    differing by more than ``refresh_days`` from the last one (default 1 day: the secular
    variation over one day changes B by < 0.1 nT).
    """

    def __init__(self, path: Path = IGRF_FILE, refresh_days: float = 1.0) -> None:
        self.epochs, self._g, self._h = read_shc(path)
        self.N = self._g.shape[1] - 1
        self.refresh_days = float(refresh_days)
        self._a, self._b, self._seed, self._d = recursion_coefficients(self.N)
        self._P = np.zeros((self.N + 2, self.N + 2))
        self._A = np.zeros(self.N + 2)
        self._B = np.zeros(self.N + 2)
        self._out = np.zeros(3)
        self._scale = 1.0 / np.sqrt(2.0 * np.arange(self.N + 1) + 1.0)[:, None]
        self._C = np.zeros((self.N + 1, self.N + 1))
        self._S = np.zeros((self.N + 1, self.N + 1))
        self._year: float | None = None

    def coefficients(self, year: float) -> tuple[FloatArray, FloatArray]:
        """Gauss coefficients g, h [nT] at decimal ``year`` (linear in time)."""
        e = self.epochs
        if not e[0] <= year <= e[-1]:
            raise ValueError(f"IGRF date {year:.3f} outside the model span "
                             f"{e[0]:.1f} .. {e[-1]:.1f}")
        k = min(int(np.searchsorted(e, year, side="right")) - 1, len(e) - 2)
        w = (year - e[k]) / (e[k + 1] - e[k])
        g = (1 - w) * self._g[k] + w * self._g[k + 1]
        h = (1 - w) * self._h[k] + w * self._h[k + 1]
        return g, h

    def set_epoch(self, utc: datetime) -> None:
        """Select the coefficients for the UTC instant ``utc``."""
        year = decimal_year(utc)
        if self._year is not None and abs(year - self._year) * 365.25 < self.refresh_days:
            return
        g, h = self.coefficients(year)
        self._C = np.ascontiguousarray(g * self._scale)
        self._S = np.ascontiguousarray(h * self._scale)
        self._year = year

    def B_ECEF_T(self, r_ECEF_m: FloatArray) -> FloatArray:
        """Field [T] in ECEF axes at geocentric ECEF position ``r_ECEF_m`` [m]."""
        if self._year is None:
            raise RuntimeError("MagneticField.set_epoch() must be called first")
        r = np.asarray(r_ECEF_m, dtype=float)
        if r.shape != (3,) or not math.isfinite(float(r[0]) + float(r[1]) + float(r[2])):
            raise ValueError(f"r_ECEF_m must be a finite (3,) vector, got {r!r}")
        if math.sqrt(float(r @ r)) < 0.5 * IGRF_A_m:
            raise ValueError(f"r_ECEF_m = {r} is deep inside the Earth")
        _sh_kernel(float(r[0]), float(r[1]), float(r[2]), IGRF_A_m * IGRF_A_m, IGRF_A_m,
                   self._C, self._S, self.N, self.N, self._a, self._b, self._seed, self._d,
                   self._P, self._A, self._B, self._out)
        return -1e-9 * self._out  # B = −∇V, nT -> T

    def B_ECI_T(self, r_ECI_m: FloatArray, C_ECI2ECEF: FloatArray) -> FloatArray:
        """Field [T] in ECI axes at ``r_ECI_m`` [m] (``C_ECI2ECEF``: ECI -> ECEF)."""
        C = np.asarray(C_ECI2ECEF, dtype=float)
        return C.T @ self.B_ECEF_T(C @ np.asarray(r_ECI_m, dtype=float))
