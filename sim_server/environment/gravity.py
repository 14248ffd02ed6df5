"""Earth gravity: EGM2008 spherical harmonics to degree/order N <= 120 (docs/model.md eq. (1)-(2)).

The returned acceleration and potential are the *total* field (central term C00 = 1
included), so ``r̈ = a_grav + D/M + T/M`` in the dynamics; ``point`` gives −μ r/|r|³ exactly.

Formulation (see docs/environment.md, "Gravity recursion"): the potential

    V = GM/r Σ_n (R/r)^n Σ_m P̄_nm(sinφ) [C̄_nm cos mλ + S̄_nm sin mλ]

is written with the *scaled* fully normalised functions P̃_nm = P̄_nm / cos^m φ (polynomials
of u = z/r) and with cos^m φ (cos mλ, sin mλ) = Re, Im (s + i t)^m, s = x/r, t = y/r. The
P̃_nm follow the standard forward-column recursion, which never contains the cos^m φ factor
and therefore neither underflows near the poles nor overflows at degree 120 (Holmes &
Featherstone 2002, J. Geodesy 76, the "modified forward column" idea). The gradient is
taken in Cartesian form (Pines 1973 projection), non-singular everywhere including the
poles:

    a = (F_s, F_t, F_u)/r + ê (F_r − (s F_s + t F_t + u F_u)/r),

with dP̃_nm/du = √((2−δ_m0)/2 · (n−m)(n+m+1)) P̃_n,m+1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

DATA_DIR = Path(__file__).resolve().parent / "data"
EGM2008_FILE = DATA_DIR / "EGM2008_to120_TideFree.gfc"
#: Maximum degree shipped in the coefficient file.
MAX_DEGREE = 120


@dataclass(frozen=True)
class GfcModel:
    """Fully normalised Stokes coefficients of an ICGEM ``gfc`` file.

    ``C[n, m]``, ``S[n, m]`` dimensionless; ``GM_m3ps2`` [m³/s²]; ``R_m`` reference radius [m].
    """

    GM_m3ps2: float
    R_m: float
    C: FloatArray
    S: FloatArray

    @property
    def max_degree(self) -> int:
        """Highest degree held."""
        return int(self.C.shape[0] - 1)


def load_gfc(path: Path = EGM2008_FILE, max_degree: int = MAX_DEGREE) -> GfcModel:
    """Read an ICGEM ``gfc`` file (fully normalised coefficients) up to ``max_degree``."""
    GM = R = None
    C = np.zeros((max_degree + 1, max_degree + 1))
    S = np.zeros((max_degree + 1, max_degree + 1))
    seen = np.zeros((max_degree + 1, max_degree + 1), dtype=bool)
    in_head = True
    with open(path, encoding="ascii") as fh:
        for line in fh:
            parts = line.split()
            if not parts:
                continue
            if in_head:
                if parts[0] == "earth_gravity_constant":
                    GM = float(parts[1])
                elif parts[0] == "radius":
                    R = float(parts[1])
                elif parts[0] == "norm" and parts[1] != "fully_normalized":
                    raise ValueError(f"{path}: norm {parts[1]!r}, expected fully_normalized")
                elif parts[0] == "end_of_head":
                    in_head = False
                continue
            if parts[0] != "gfc":
                continue
            n, m = int(parts[1]), int(parts[2])
            if n <= max_degree:
                C[n, m] = float(parts[3].replace("D", "E"))
                S[n, m] = float(parts[4].replace("D", "E"))
                seen[n, m] = True
    if GM is None or R is None:
        raise ValueError(f"{path}: header lacks earth_gravity_constant or radius")
    need = np.tril(np.ones_like(seen))
    if not np.all(seen[need]):
        n_miss, m_miss = np.argwhere(need & ~seen)[0]
        raise ValueError(f"{path}: coefficient n={n_miss}, m={m_miss} missing "
                         f"(file degree below requested {max_degree}?)")
    return GfcModel(GM, R, C, S)


def recursion_coefficients(N: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Coefficients of the scaled Legendre recursion up to degree ``N``.

    Returns ``(a, b, seed, d)`` with P̃_nm = a_nm u P̃_(n−1)m − b_nm P̃_(n−2)m, the sectoral
    seeds P̃_mm and the derivative factors d_nm (dP̃_nm/du = d_nm P̃_n,m+1).
    """
    a = np.zeros((N + 2, N + 2))
    b = np.zeros((N + 2, N + 2))
    d = np.zeros((N + 2, N + 2))
    seed = np.zeros(N + 2)
    seed[0] = 1.0
    if N + 1 >= 1:
        seed[1] = math.sqrt(3.0)
    for m in range(2, N + 2):
        seed[m] = seed[m - 1] * math.sqrt((2 * m + 1) / (2 * m))
    for n in range(1, N + 2):
        for m in range(0, n):
            a[n, m] = math.sqrt((2 * n - 1) * (2 * n + 1) / ((n - m) * (n + m)))
            if n - m >= 2:
                b[n, m] = math.sqrt((2 * n + 1) * (n + m - 1) * (n - m - 1)
                                    / ((n - m) * (n + m) * (2 * n - 3)))
    for n in range(0, N + 2):
        for m in range(0, n + 1):
            fac = 0.5 if m == 0 else 1.0
            d[n, m] = math.sqrt(fac * (n - m) * (n + m + 1))
    return a, b, seed, d


# fastmath reassoc/contract lets LLVM vectorise the m-sums (~1.5x faster; results change
# at the 1e-16 level only); nnan/ninf are NOT enabled, so bad input still propagates NaN.
@numba.njit(cache=True, fastmath={"reassoc", "contract", "nsz"}, error_model="numpy")
def _sh_kernel(x: float, y: float, z: float, GM: float, R: float, C: FloatArray,
               S: FloatArray, N: int, M: int, a: FloatArray, b: FloatArray,
               seed: FloatArray, d: FloatArray, P: FloatArray, A: FloatArray,
               B: FloatArray, out: FloatArray) -> float:
    """Potential [m²/s²] returned, acceleration [m/s²] written to ``out`` (ECEF)."""
    r = math.sqrt(x * x + y * y + z * z)
    s = x / r
    t = y / r
    u = z / r
    Mp = min(M + 1, N)
    # scaled Legendre functions P̃_nm(u), columns m = 0..M+1
    for m in range(0, Mp + 1):
        P[m, m] = seed[m]
        if m + 1 <= N:
            P[m + 1, m] = a[m + 1, m] * u * P[m, m]
        for n in range(m + 2, N + 1):
            P[n, m] = a[n, m] * u * P[n - 1, m] - b[n, m] * P[n - 2, m]
    # Re, Im of (s + i t)^m
    A[0] = 1.0
    B[0] = 0.0
    for m in range(1, M + 1):
        A[m] = s * A[m - 1] - t * B[m - 1]
        B[m] = s * B[m - 1] + t * A[m - 1]
    rho = R / r
    rho_n = 1.0
    V = 0.0
    Fr = 0.0
    Fs = 0.0
    Ft = 0.0
    Fu = 0.0
    for n in range(0, N + 1):
        # m = 0 (no λ-derivative term)
        q = C[n, 0]
        vn = P[n, 0] * q
        un = d[n, 0] * P[n, 1] * q if n > 0 else 0.0
        sn = 0.0
        tn = 0.0
        for m in range(1, min(n, M) + 1):
            cnm = C[n, m]
            snm = S[n, m]
            pnm = P[n, m]
            q = cnm * A[m] + snm * B[m]
            vn += pnm * q
            # P̃_n,n+1 = 0: P[n, n+1] is never written and stays 0 (zero-initialised)
            un += d[n, m] * P[n, m + 1] * q
            mp = m * pnm
            sn += mp * (cnm * A[m - 1] + snm * B[m - 1])
            tn += mp * (snm * A[m - 1] - cnm * B[m - 1])
        V += rho_n * vn
        Fr -= (n + 1) * rho_n * vn
        Fs += rho_n * sn
        Ft += rho_n * tn
        Fu += rho_n * un
        rho_n *= rho
    k = GM / r
    V *= k
    Fr *= k / r
    Fs *= k
    Ft *= k
    Fu *= k
    radial = Fr - (s * Fs + t * Ft + u * Fu) / r
    out[0] = Fs / r + s * radial
    out[1] = Ft / r + t * radial
    out[2] = Fu / r + u * radial
    return V


_KINDS = ("egm2008", "j2", "point")


class GravityModel:
    """Spherical-harmonic gravity field evaluated in ECEF.

    Build with :meth:`from_settings`. Thread-unsafe (scratch arrays are reused).
    """

    def __init__(self, model: GfcModel, degree: int, order: int, kind: str) -> None:
        if not 0 <= order <= degree <= model.max_degree:
            raise ValueError(f"need 0 <= order <= degree <= {model.max_degree}, "
                             f"got degree={degree}, order={order}")
        self.kind = kind
        self.degree = int(degree)
        self.order = int(order)
        self.GM_m3ps2 = float(model.GM_m3ps2)
        self.R_m = float(model.R_m)
        N = self.degree
        self._C = np.ascontiguousarray(model.C[: N + 1, : N + 1])
        self._S = np.ascontiguousarray(model.S[: N + 1, : N + 1])
        self._a, self._b, self._seed, self._d = recursion_coefficients(N)
        self._P = np.zeros((N + 2, N + 2))
        self._A = np.zeros(N + 2)
        self._B = np.zeros(N + 2)
        self._out = np.zeros(3)

    @classmethod
    def from_settings(cls, kind: str = "egm2008", degree: int = 120, order: int = 120,
                      path: Path = EGM2008_FILE) -> GravityModel:
        """Gravity model from a setting.

        ``kind``: ``"egm2008"`` (degree/order as given, <= 120), ``"j2"`` (C00 and C̄20 of
        EGM2008 only; degree/order ignored) or ``"point"`` (μ/r only).
        """
        if kind not in _KINDS:
            raise ValueError(f"gravity kind {kind!r} unknown; choose one of {_KINDS}")
        if kind == "egm2008":
            if not (isinstance(degree, int) and isinstance(order, int)):
                raise TypeError("degree and order must be int")
            if not 0 <= order <= degree <= MAX_DEGREE:
                raise ValueError(f"need 0 <= order <= degree <= {MAX_DEGREE}, "
                                 f"got degree={degree}, order={order}")
            return cls(load_gfc(path, max(degree, 2)), degree, order, kind)
        full = load_gfc(path, 2)
        C = np.zeros((3, 3))
        C[0, 0] = 1.0
        if kind == "j2":
            C[2, 0] = full.C[2, 0]
            return cls(GfcModel(full.GM_m3ps2, full.R_m, C, np.zeros((3, 3))), 2, 0, kind)
        return cls(GfcModel(full.GM_m3ps2, full.R_m, C[:1, :1], np.zeros((1, 1))), 0, 0, kind)

    @property
    def J2(self) -> float:
        """Unnormalised J2 = −√5 C̄20 of this model (0 for point mass)."""
        return -math.sqrt(5.0) * float(self._C[2, 0]) if self.degree >= 2 else 0.0

    def _eval(self, r_ECEF_m: FloatArray) -> float:
        r = np.asarray(r_ECEF_m, dtype=float)
        if r.shape != (3,):
            raise ValueError(f"r_ECEF_m must have shape (3,), got {r.shape}")
        x, y, z = float(r[0]), float(r[1]), float(r[2])
        rr = math.sqrt(x * x + y * y + z * z)
        if not math.isfinite(rr) or rr < 0.5 * self.R_m:
            raise ValueError(f"r_ECEF_m = {r} is non-finite or inside the Earth "
                             f"(|r| = {rr:.1f} m < R/2)")
        return float(_sh_kernel(x, y, z, self.GM_m3ps2, self.R_m, self._C, self._S,
                                self.degree, self.order, self._a, self._b, self._seed,
                                self._d, self._P, self._A, self._B, self._out))

    def acceleration_ECEF(self, r_ECEF_m: FloatArray) -> FloatArray:
        """Total gravitational acceleration [m/s²] in ECEF at ``r_ECEF_m`` [m]."""
        self._eval(r_ECEF_m)
        return self._out.copy()

    def potential(self, r_ECEF_m: FloatArray) -> float:
        """Gravitational potential V [m²/s²] (positive, a = ∇V) at ``r_ECEF_m`` [m]."""
        return self._eval(r_ECEF_m)

    def potential_and_acceleration_ECEF(self, r_ECEF_m: FloatArray) -> tuple[float, FloatArray]:
        """Both at once: (V [m²/s²], a_ECEF [m/s²])."""
        V = self._eval(r_ECEF_m)
        return V, self._out.copy()

    def acceleration_ECI(self, r_ECI_m: FloatArray, C_ECI2ECEF: FloatArray) -> FloatArray:
        """Total gravitational acceleration [m/s²] in ECI at ``r_ECI_m`` [m].

        ``C_ECI2ECEF`` is the rotation ECI -> ECEF (:func:`vleo_hil.gnc.frames.C_ECI2ECEF`).
        """
        C = np.asarray(C_ECI2ECEF, dtype=float)
        r = np.asarray(r_ECI_m, dtype=float)
        if r.shape != (3,):
            raise ValueError(f"r_ECI_m must have shape (3,), got {r.shape}")
        self._eval(C @ r)
        return C.T @ self._out
