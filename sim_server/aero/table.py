"""Aerodynamic lookup table over the wind angles, and its fast interpolator.

The table holds C_F_B (3) and C_τ_B (3) on a uniform grid α ∈ [−180°, 180°],
β ∈ [−90°, 90°] (both ends included), evaluated by the Sentman panel method
(:mod:`sim_server.aero.sentman`). :class:`AeroTable` interpolates bicubically (C1,
default) or bilinearly, wraps α periodically, and is exact at the β poles (all α
columns of a pole row are the same flow direction and are stored equal).
:meth:`AeroTable.force_torque` implements docs/model.md (38)-(39) in one compiled call (the
sign of the Δr_CoG term: see :class:`AeroTable`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from sim_server.aero.layouts import DEFAULT_LAYOUT, table_path
from sim_server.aero.panels import Panels
from sim_server.aero.sentman import FlowState, _direct, wind_unit_vector

FloatArray = NDArray[np.float64]

TABLE_FORMAT = "vleo-hil aero table v1"


class TableError(ValueError):
    """A table file or a table query is invalid (the text says why)."""


def default_table_path(layout: str = DEFAULT_LAYOUT) -> Path:
    """Path of a layout's packaged table (default layout: ``aero_table.npz``)."""
    return table_path(layout)


def angle_grid(resolution_deg: float) -> tuple[FloatArray, FloatArray]:
    """(α grid, β grid) [deg] for a resolution that divides 180°."""
    if not (math.isfinite(resolution_deg) and 0.0 < resolution_deg <= 90.0):
        raise TableError(f"resolution_deg must be in (0, 90], got {resolution_deg}")
    n = 180.0 / resolution_deg
    if abs(n - round(n)) > 1e-9:
        raise TableError(f"resolution_deg must divide 180 evenly, got {resolution_deg}")
    nb = round(n)
    return np.linspace(-180.0, 180.0, 2 * nb + 1), np.linspace(-90.0, 90.0, nb + 1)


def build_table(
    panels: Panels,
    flow: FlowState,
    resolution_deg: float = 5.0,
    *,
    shadow: bool = True,
    progress: Callable[[int], None] | None = None,
    inputs: dict[str, Any] | None = None,
) -> AeroTable:
    """Evaluate the panel method on the full (α, β) grid.

    Args:
        panels: the surface (its A_ref_m2 and L_ref_m normalise the coefficients).
        flow: free-stream state.
        resolution_deg: grid step [deg], must divide 180.
        shadow: apply self-shadowing.
        progress: called with the number of grid points done after each α row.
        inputs: extra provenance recorded in the table (e.g. geometry text, CLI args).
    """
    alpha_deg, beta_deg = angle_grid(resolution_deg)
    na, nb = len(alpha_deg), len(beta_deg)
    data = np.zeros((na, nb, 6))
    for i, a in enumerate(alpha_deg[:-1]):  # α = +180° is α = −180°
        for j, b in enumerate(beta_deg):
            if i > 0 and j in (0, nb - 1):
                data[i, j] = data[0, j]  # a β pole is one direction for every α
                continue
            u_hat = wind_unit_vector(math.radians(a), math.radians(b))
            data[i, j], _ = _direct(panels, u_hat, flow, shadow)
        if progress is not None:
            progress(nb)
    data[-1] = data[0]
    if progress is not None:
        progress(nb)
    meta: dict[str, Any] = {
        "format": TABLE_FORMAT,
        "resolution_deg": resolution_deg,
        "shadow": shadow,
        "n_panels": panels.n_panels,
        "n_occluders": int(panels.occluders_B_m.shape[0]),
        "flow": {
            "speed_mps": flow.speed_mps,
            "temperature_K": flow.temperature_K,
            "species": list(flow.species),
            "n_m3": flow.n_m3.tolist(),
            "mass_kg": flow.mass_kg.tolist(),
            "rho_kgm3": flow.rho_kgm3,
            "alpha_W": flow.alpha_W,
            "T_W_K": flow.T_W_K,
            **flow.meta,
        },
        "gsi": "Sentman, diffuse re-emission, energy accommodation alpha_W",
        "wind_angles": "u = body-frame velocity of the spacecraft relative to the air; "
        "alpha = atan2(u_z, u_x), beta = asin(u_y/|u|) (docs/model.md section 4 [fix])",
        "normalisation": "F = 1/2 rho u^2 A_ref C_F_B; tau = 1/2 rho u^2 A_ref L_ref C_tau_B "
        "about the body origin (geometric centre), body axes",
        **(inputs or {}),
    }
    return AeroTable(alpha_deg, beta_deg, data, panels.A_ref_m2, panels.L_ref_m, meta)


# ----------------------------------------------------------------------------- kernels


@numba.njit(cache=True)
def _interp(data: FloatArray, a0: float, inv_da: float, b0: float, inv_db: float,
            alpha: float, beta: float, out: FloatArray) -> None:
    """Bilinear interpolation of all six coefficients; α wrapped, β clamped."""
    two_pi = 2.0 * math.pi
    a = alpha - two_pi * math.floor((alpha + math.pi) / two_pi)  # in [−π, π)
    na, nb = data.shape[0], data.shape[1]
    fa = (a - a0) * inv_da
    i = int(fa)  # fa >= 0 (a >= a0 = -π): truncation is floor
    i = min(max(i, 0), na - 2)
    ta = fa - i
    b = min(max(beta, -0.5 * math.pi), 0.5 * math.pi)
    fb = (b - b0) * inv_db
    j = int(fb)  # fb >= 0 (β clamped)
    j = min(max(j, 0), nb - 2)
    tb = fb - j
    w00 = (1.0 - ta) * (1.0 - tb)
    w10 = ta * (1.0 - tb)
    w01 = (1.0 - ta) * tb
    w11 = ta * tb
    for k in range(6):
        out[k] = (w00 * data[i, j, k] + w10 * data[i + 1, j, k]
                  + w01 * data[i, j + 1, k] + w11 * data[i + 1, j + 1, k])


@numba.njit(cache=True, inline="always")
def _catmull_rom(t: float) -> tuple[float, float, float, float]:
    """Catmull-Rom weights of the nodes −1, 0, 1, 2 at fraction t of the cell."""
    t2 = t * t
    t3 = t2 * t
    return (0.5 * (-t3 + 2.0 * t2 - t), 0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
            0.5 * (-3.0 * t3 + 4.0 * t2 + t), 0.5 * (t3 - t2))


@numba.njit(cache=True)
def _interp_cubic(data: FloatArray, a0: float, inv_da: float, b0: float, inv_db: float,
                  alpha: float, beta: float, out: FloatArray) -> None:
    """Bicubic (Catmull-Rom, C1) interpolation; α periodic, β continued over the poles.

    A β neighbour beyond ±90° is the same flow direction as β' = ±180° − β at α + 180°,
    so the stencil continues across a pole with the α index shifted by half a turn.
    """
    two_pi = 2.0 * math.pi
    a = alpha - two_pi * math.floor((alpha + math.pi) / two_pi)
    na, nb = data.shape[0], data.shape[1]
    period = na - 1
    half = period // 2
    fa = (a - a0) * inv_da
    i = min(max(int(fa), 0), na - 2)
    ta = fa - i
    b = min(max(beta, -0.5 * math.pi), 0.5 * math.pi)
    fb = (b - b0) * inv_db
    j = min(max(int(fb), 0), nb - 2)
    tb = fb - j
    wa = _catmull_rom(ta)
    wb = _catmull_rom(tb)
    for k in range(6):
        out[k] = 0.0
    for m in range(4):
        jj = j + m - 1
        shift = 0
        if jj < 0:
            jj = -jj
            shift = half
        elif jj > nb - 1:
            jj = 2 * (nb - 1) - jj
            shift = half
        for n in range(4):
            ii = (i + n - 1 + shift) % period
            wgt = wa[n] * wb[m]
            for k in range(6):
                out[k] += wgt * data[ii, jj, k]


@numba.njit(cache=True)
def _interp_any(data: FloatArray, a0: float, inv_da: float, b0: float, inv_db: float,
                alpha: float, beta: float, cubic: bool, out: FloatArray) -> None:
    if cubic:
        _interp_cubic(data, a0, inv_da, b0, inv_db, alpha, beta, out)
    else:
        _interp(data, a0, inv_da, b0, inv_db, alpha, beta, out)


@numba.njit(cache=True)
def _interp_batch(data: FloatArray, a0: float, inv_da: float, b0: float, inv_db: float,
                  alpha: FloatArray, beta: FloatArray, cubic: bool) -> FloatArray:
    out = np.empty((alpha.shape[0], 6))
    for n in range(alpha.shape[0]):
        _interp_any(data, a0, inv_da, b0, inv_db, alpha[n], beta[n], cubic, out[n])
    return out


@numba.njit(cache=True)
def _force_torque(data: FloatArray, a0: float, inv_da: float, b0: float, inv_db: float,
                  A_ref: float, L_ref: float, u: FloatArray, rho: float,
                  dr: FloatArray, sign: float, cubic: bool) -> tuple[FloatArray, FloatArray]:
    """(38)-(39): F = ½ρu²A C_F, τ = ½ρu²A L C_τ + sign · Δr_CoG × F (body axes)."""
    F = np.zeros(3)
    tau = np.zeros(3)
    if not (rho >= 0.0 and rho < math.inf):
        raise ValueError("rho_kgm3 must be finite and non-negative")
    uu = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
    if not uu < math.inf:
        raise ValueError("u_rel_B_mps must be finite")
    if not (abs(dr[0]) < math.inf and abs(dr[1]) < math.inf and abs(dr[2]) < math.inf):
        raise ValueError("dr_cog_B_m must be finite")
    if uu == 0.0 or rho == 0.0:
        return F, tau
    norm = math.sqrt(uu)
    alpha = math.atan2(u[2], u[0])
    beta = math.asin(min(1.0, max(-1.0, u[1] / norm)))
    c = np.empty(6)
    _interp_any(data, a0, inv_da, b0, inv_db, alpha, beta, cubic, c)
    q = 0.5 * rho * uu * A_ref
    for k in range(3):
        F[k] = q * c[k]
        tau[k] = q * L_ref * c[3 + k]
    tau[0] += sign * (dr[1] * F[2] - dr[2] * F[1])
    tau[1] += sign * (dr[2] * F[0] - dr[0] * F[2])
    tau[2] += sign * (dr[0] * F[1] - dr[1] * F[0])
    return F, tau


# ----------------------------------------------------------------------------- table


@dataclass(frozen=True, eq=False)
class AeroTable:
    """Coefficient table on a uniform (α, β) grid and its interpolator.

    Attributes:
        alpha_deg: (na,) α grid [deg], −180..180 inclusive.
        beta_deg: (nb,) β grid [deg], −90..90 inclusive.
        data: (na, nb, 6) [C_F_B (3), C_τ_B (3)] at the grid points.
        A_ref_m2: reference area A_f [m²].
        L_ref_m: reference length L [m].
        meta: inputs and provenance (JSON-serialisable).
        printed_eq39_sign: False (default): Δr_CoG is the CoG position relative to the
            geometric centre (docs/model.md section 1) and the torque about the CoG is
            τ = τ_gc − Δr_CoG × F. True: the sign as printed in (39), τ = τ_gc + Δr_CoG × F
            (correct only if Δr_CoG points from the CoG to the geometric centre).
        method: "cubic" (default: bicubic Catmull-Rom, C1, continued periodically in α
            and across the β poles) or "linear" (bilinear, C0).
    """

    alpha_deg: FloatArray
    beta_deg: FloatArray
    data: FloatArray
    A_ref_m2: float
    L_ref_m: float
    meta: dict[str, Any] = field(default_factory=dict, compare=False)
    printed_eq39_sign: bool = False
    method: str = "cubic"
    _grid: tuple[float, float, float, float] = field(init=False, repr=False, compare=False)
    _cubic: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        na, nb = len(self.alpha_deg), len(self.beta_deg)
        if na < 3 or nb < 3 or self.data.shape != (na, nb, 6):
            raise TableError(f"data shape {self.data.shape} does not match grids ({na}, {nb})")
        da = np.diff(self.alpha_deg)
        db = np.diff(self.beta_deg)
        if (abs(self.alpha_deg[0] + 180.0) > 1e-9 or abs(self.alpha_deg[-1] - 180.0) > 1e-9
                or np.ptp(da) > 1e-9):
            raise TableError("alpha_deg must be uniform from -180 to 180 inclusive")
        if (abs(self.beta_deg[0] + 90.0) > 1e-9 or abs(self.beta_deg[-1] - 90.0) > 1e-9
                or np.ptp(db) > 1e-9):
            raise TableError("beta_deg must be uniform from -90 to 90 inclusive")
        if self.method not in ("linear", "cubic"):
            raise TableError(f"method must be 'linear' or 'cubic', got {self.method!r}")
        if (len(self.alpha_deg) - 1) % 2:
            raise TableError("the alpha grid must have an even number of intervals")
        if not np.all(np.isfinite(self.data)):
            raise TableError("table data contains non-finite values")
        object.__setattr__(self, "data", np.ascontiguousarray(self.data, dtype=np.float64))
        grid = (math.radians(self.alpha_deg[0]), 1.0 / math.radians(float(da[0])),
                math.radians(self.beta_deg[0]), 1.0 / math.radians(float(db[0])))
        object.__setattr__(self, "_grid", grid)
        object.__setattr__(self, "_cubic", self.method == "cubic")

    def with_method(self, method: str) -> AeroTable:
        """The same table with another interpolation method ("cubic" or "linear")."""
        return AeroTable(self.alpha_deg, self.beta_deg, self.data, self.A_ref_m2, self.L_ref_m,
                         self.meta, self.printed_eq39_sign, method)

    # -- I/O
    def save(self, path: str | Path) -> Path:
        """Write the table and its inputs (as JSON) to an .npz file; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as fh:
            np.savez_compressed(
                fh,
                alpha_deg=self.alpha_deg,
                beta_deg=self.beta_deg,
                C_F_B=self.data[..., :3],
                C_tau_B=self.data[..., 3:],
                A_ref_m2=np.float64(self.A_ref_m2),
                L_ref_m=np.float64(self.L_ref_m),
                meta_json=np.array(json.dumps(self.meta, sort_keys=True)),
            )
        return path

    @staticmethod
    def load(path: str | Path | None = None, *, printed_eq39_sign: bool = False,
             method: str = "cubic", layout: str = DEFAULT_LAYOUT) -> AeroTable:
        """Read a table file (default: the packaged table of ``layout``).

        ``printed_eq39_sign`` selects the CoG-offset sign of (39) and ``method`` the
        interpolation (see the class doc).
        """
        p = default_table_path(layout) if path is None else Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                missing = {"alpha_deg", "beta_deg", "C_F_B", "C_tau_B", "A_ref_m2",
                           "L_ref_m", "meta_json"} - set(z.files)
                if missing:
                    raise TableError(f"{p}: not an aero table, missing {sorted(missing)}")
                data = np.concatenate([z["C_F_B"], z["C_tau_B"]], axis=-1)
                meta = json.loads(str(z["meta_json"]))
                return AeroTable(z["alpha_deg"], z["beta_deg"], data, float(z["A_ref_m2"]),
                                 float(z["L_ref_m"]), meta, printed_eq39_sign, method)
        except (OSError, ValueError) as exc:
            if isinstance(exc, TableError | FileNotFoundError):
                raise
            raise TableError(f"{p}: cannot read aero table: {exc}") from exc

    # -- queries
    def coefficients(self, alpha_rad: float, beta_rad: float) -> tuple[FloatArray, FloatArray]:
        """Interpolated (C_F_B (3,), C_τ_B (3,)) at wind angles α, β [rad] (see ``method``).

        α is wrapped periodically; β must lie in [−π/2, π/2].
        """
        if not (abs(beta_rad) <= 0.5 * math.pi + 1e-12 and math.isfinite(alpha_rad)):
            raise TableError(f"need finite alpha and |beta| <= pi/2, got {alpha_rad}, {beta_rad}")
        out = np.empty(6)
        _interp_any(self.data, *self._grid, float(alpha_rad), float(beta_rad),
                    self._cubic, out)
        return out[:3], out[3:]

    def coefficients_batch(self, alpha_rad: FloatArray,
                           beta_rad: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Vectorised :meth:`coefficients`: (N,) angles → ((N, 3), (N, 3))."""
        a = np.ascontiguousarray(alpha_rad, dtype=np.float64).reshape(-1)
        b = np.ascontiguousarray(beta_rad, dtype=np.float64).reshape(-1)
        if a.shape != b.shape:
            raise TableError(f"alpha and beta shapes differ: {a.shape} vs {b.shape}")
        if not (np.all(np.isfinite(a)) and np.all(np.abs(b) <= 0.5 * math.pi + 1e-12)):
            raise TableError("need finite alpha and |beta| <= pi/2")
        out = _interp_batch(self.data, *self._grid, a, b, self._cubic)
        return out[:, :3], out[:, 3:]

    def force_torque(self, u_rel_B_mps: FloatArray, rho_kgm3: float,
                     dr_cog_B_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Aerodynamic force and torque about the CoG, docs/model.md (38)-(39).

        Args:
            u_rel_B_mps: (3,) body-frame velocity of the spacecraft relative to the air
                [m/s] (the negative of the incoming flow (40)).
            rho_kgm3: mass density Σ n_s m_s [kg/m³].
            dr_cog_B_m: (3,) CoG offset from the geometric centre Δr_CoG [m] (sign
                convention: see ``printed_eq39_sign``).

        Returns:
            (F_B_N (3,), tau_B_Nm (3,)) in body axes; tau about the CoG.
        """
        u = np.asarray(u_rel_B_mps, dtype=np.float64)
        dr = np.asarray(dr_cog_B_m, dtype=np.float64)
        if u.shape != (3,) or dr.shape != (3,):
            raise TableError(f"u_rel_B_mps and dr_cog_B_m must have shape (3,), got "
                             f"{u.shape} and {dr.shape}")
        return _force_torque(self.data, *self._grid, self.A_ref_m2, self.L_ref_m, u,
                             float(rho_kgm3), dr, 1.0 if self.printed_eq39_sign else -1.0,
                             self._cubic)
