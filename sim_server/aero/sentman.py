"""Sentman free-molecular gas-surface model per panel, multi-species, with shadowing.

For a flat panel of area A and outward unit normal n in a drifting Maxwellian gas of
bulk velocity V e_V (e_V the flow direction, = −û with û the direction of the
spacecraft velocity relative to the air), temperature T and molecular mass m, with
diffuse re-emission at the temperature set by the energy accommodation α_W
(Sentman 1961; the vector form of Sutton 2009 / Doornbos 2012; derivation in
docs/aero.md):

    C_panel = (A / A_ref) [ e_V (P/√π + γ Z) − n (G Z + (v_r / 2V)(P + √π γ Z)) ]

with γ = −e_V·n (cosine of incidence), s = V / √(2kT/m) the speed ratio,
P = exp(−γ²s²)/s, Z = 1 + erf(γ s), G = 1/(2s²) and
v_r / V = √(½ [1 + α_W (4 k T_W / (m V²) − 1)]).

Species are combined by mass density, C = Σ ρ_s C_s / Σ ρ_s, so the force is
F = ½ ρ V² A_ref C with ρ = Σ n_s m_s (docs/model.md (38)). Torque coefficients are
C_τ = Σ (r_c / L) × C_panel about the body origin (the geometric centre).

Self-shadowing: a windward panel (γ > 0) whose centroid sees an occluder triangle
when looking upstream (along û) contributes nothing (hyperthermal shadow). For each
flow direction the occluders are binned by their projection on the plane ⊥ û, so a
ray is tested only against the triangles of its bin (exact, and fast for CAD meshes). Panels
are small (the mesher's ``panel_size_m``), so partial shadowing of a large face is
resolved panel by panel. Leeward panels keep their (tiny) thermal contribution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import UTC, datetime

import numba
import numpy as np
from numpy.typing import NDArray

from sim_server.aero.panels import Panels

FloatArray = NDArray[np.float64]

K_BOLTZMANN_JpK = 1.380649e-23
AMU_kg = 1.66053906660e-27

#: Species of NRLMSISE-00 and their molecular masses [amu] (IUPAC standard atomic weights).
SPECIES_MASS_AMU: dict[str, float] = {
    "O": 15.9994,
    "N2": 28.0134,
    "O2": 31.9988,
    "He": 4.002602,
    "Ar": 39.948,
    "H": 1.00794,
    "N": 14.0067,
    "anomalous_O": 15.9994,
}

#: ADBSat reference flow state of docs/model.md section 4.
REFERENCE_EPOCH = datetime(2015, 1, 19, 0, 0, tzinfo=UTC)
REFERENCE_F107 = 121.7
REFERENCE_F107A = 138.1
#: NRLMSISE-00 Ap array at 2015-01-19 00:00 UTC from CelesTrak SW-All.csv (daily Ap, the
#: 3-hourly ap now, −3 h, −6 h, −9 h, mean of −12..−33 h, mean of −36..−57 h). With the
#: default MSIS switches only the daily value (4) is used.
REFERENCE_APS = (4.0, 9.0, 9.0, 4.0, 4.0, 2.5, 6.875)


class FlowError(ValueError):
    """A flow state is invalid (the text names the quantity)."""


@dataclass(frozen=True, eq=False)
class FlowState:
    """Free-stream state for the panel method.

    Attributes:
        speed_mps: speed of the spacecraft relative to the air |u| [m/s].
        temperature_K: free-stream kinetic temperature T [K].
        species: species names.
        n_m3: number densities per species [1/m³].
        mass_kg: molecular masses per species [kg].
        alpha_W: energy accommodation coefficient α_W [-] (docs/model.md: 0.9).
        T_W_K: wall temperature T_W [K] (docs/model.md: 300 K).
        meta: provenance (recorded in tables).
    """

    speed_mps: float
    temperature_K: float
    species: tuple[str, ...]
    n_m3: FloatArray
    mass_kg: FloatArray
    alpha_W: float = 0.9
    T_W_K: float = 300.0
    meta: dict[str, str] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0.0):
            raise FlowError(f"speed_mps must be positive and finite, got {self.speed_mps}")
        if not (math.isfinite(self.temperature_K) and self.temperature_K > 0.0):
            raise FlowError(f"temperature_K must be positive, got {self.temperature_K}")
        if not 0.0 <= self.alpha_W <= 1.0:
            raise FlowError(f"alpha_W must be in [0, 1], got {self.alpha_W}")
        if not (math.isfinite(self.T_W_K) and self.T_W_K > 0.0):
            raise FlowError(f"T_W_K must be positive, got {self.T_W_K}")
        k = len(self.species)
        if k == 0 or self.n_m3.shape != (k,) or self.mass_kg.shape != (k,):
            raise FlowError(
                f"species ({k}), n_m3 {self.n_m3.shape} and mass_kg {self.mass_kg.shape} "
                "must have the same non-zero length"
            )
        if not np.all(np.isfinite(self.n_m3)) or np.any(self.n_m3 < 0.0):
            raise FlowError(f"n_m3 must be finite and non-negative, got {self.n_m3}")
        if not np.all(self.mass_kg > 0.0):
            raise FlowError(f"mass_kg must be positive, got {self.mass_kg}")
        if not float(self.n_m3 @ self.mass_kg) > 0.0:
            raise FlowError("total mass density Σ n_s m_s is zero")

    @property
    def rho_kgm3(self) -> float:
        """Mass density Σ n_s m_s [kg/m³] (docs/model.md (38))."""
        return float(self.n_m3 @ self.mass_kg)

    def mixture_arrays(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(mass-density weights w_s, speed ratios s_s, re-emission ratios v_r,s / V)."""
        rho_s = self.n_m3 * self.mass_kg
        w = rho_s / rho_s.sum()
        V = self.speed_mps
        s = V / np.sqrt(2.0 * K_BOLTZMANN_JpK * self.temperature_K / self.mass_kg)
        vr = np.sqrt(
            0.5 * (1.0 + self.alpha_W * (4.0 * K_BOLTZMANN_JpK * self.T_W_K
                                         / (self.mass_kg * V * V) - 1.0))
        )
        keep = w > 0.0
        return w[keep], s[keep], vr[keep]

    @staticmethod
    def single_species(
        mass_kg: float, temperature_K: float, speed_mps: float,
        alpha_W: float = 0.9, T_W_K: float = 300.0, n_m3: float = 1e15,
    ) -> FlowState:
        """A one-species gas (for tests and closed-form checks)."""
        return FlowState(speed_mps, temperature_K, ("gas",), np.array([float(n_m3)]),
                         np.array([float(mass_kg)]), alpha_W, T_W_K)

    @staticmethod
    def from_msis(
        altitude_km: float = 250.0,
        speed_mps: float = 7750.0,
        epoch: datetime = REFERENCE_EPOCH,
        lat_deg: float = 0.0,
        lon_deg: float = 0.0,
        f107: float = REFERENCE_F107,
        f107a: float = REFERENCE_F107A,
        aps: tuple[float, ...] = REFERENCE_APS,
        alpha_W: float = 0.9,
        T_W_K: float = 300.0,
    ) -> FlowState:
        """Species and temperature from NRLMSISE-00 (pymsis, version 0).

        F10.7, F10.7a and the Ap array are passed explicitly, so no space-weather file
        is read. Defaults are the ADBSat reference state of docs/model.md section 4. A naive
        ``epoch`` is taken as UTC.
        """
        import pymsis

        if not 80.0 <= altitude_km <= 1000.0:
            raise FlowError(f"altitude_km must be in [80, 1000], got {altitude_km}")
        if len(aps) != 7:
            raise FlowError(f"aps must have 7 values (NRLMSISE-00 Ap array), got {len(aps)}")
        if epoch.tzinfo is None:
            epoch = epoch.replace(tzinfo=UTC)  # a naive epoch is taken as UTC
        when = np.datetime64(epoch.astimezone(UTC).replace(tzinfo=None), "ns")
        out = pymsis.calculate(when, lon_deg, lat_deg, altitude_km, f107s=[f107],
                               f107as=[f107a], aps=[list(aps)], version=0)
        out = np.asarray(out).reshape(-1)
        V = pymsis.Variable
        order = [("O", V.O), ("N2", V.N2), ("O2", V.O2), ("He", V.HE), ("Ar", V.AR),
                 ("H", V.H), ("N", V.N), ("anomalous_O", V.ANOMALOUS_O)]
        n = np.array([out[int(v)] for _, v in order], dtype=float)
        n = np.where(np.isfinite(n), n, 0.0)
        names = tuple(s for s, _ in order)
        mass = np.array([SPECIES_MASS_AMU[s] * AMU_kg for s in names])
        meta = {
            "model": f"NRLMSISE-00 via pymsis {pymsis.__version__} (version=0)",
            "epoch_utc": epoch.astimezone(UTC).isoformat(),
            "lat_deg": repr(lat_deg), "lon_deg": repr(lon_deg),
            "altitude_km": repr(altitude_km), "f107": repr(f107), "f107a": repr(f107a),
            "aps": repr(list(aps)),
        }
        return FlowState(float(speed_mps), float(out[int(V.TEMPERATURE)]), names, n, mass,
                         alpha_W, T_W_K, meta)


def wind_unit_vector(alpha_rad: float, beta_rad: float) -> FloatArray:
    """Body-frame unit vector û of the spacecraft velocity relative to the air.

    Inverse of the docs/model.md [fix] wind angles α = atan2(u_z, u_x), β = asin(u_y/|u|):
    û = [cos β cos α, sin β, cos β sin α].
    """
    cb = math.cos(beta_rad)
    return np.array([cb * math.cos(alpha_rad), math.sin(beta_rad), cb * math.sin(alpha_rad)])


def wind_angles(u_B: FloatArray) -> tuple[float, float]:
    """(α, β) [rad] of a body-frame relative velocity u_B (docs/model.md [fix] of (41))."""
    u = np.asarray(u_B, dtype=float)
    norm = float(np.linalg.norm(u))
    if not (math.isfinite(norm) and norm > 0.0):
        raise FlowError(f"relative velocity must be finite and non-zero, got {u_B!r}")
    return math.atan2(u[2], u[0]), math.asin(max(-1.0, min(1.0, u[1] / norm)))


# ----------------------------------------------------------------------------- kernels


@numba.njit(cache=True)
def _hits(o: FloatArray, d: FloatArray, occ: FloatArray, k: int, eps_t: float) -> bool:
    """True if the ray o + t d, t > eps_t, hits occluder triangle k (Möller–Trumbore)."""
    v0x, v0y, v0z = occ[k, 0, 0], occ[k, 0, 1], occ[k, 0, 2]
    e1x, e1y, e1z = occ[k, 1, 0] - v0x, occ[k, 1, 1] - v0y, occ[k, 1, 2] - v0z
    e2x, e2y, e2z = occ[k, 2, 0] - v0x, occ[k, 2, 1] - v0y, occ[k, 2, 2] - v0z
    px = d[1] * e2z - d[2] * e2y
    py = d[2] * e2x - d[0] * e2z
    pz = d[0] * e2y - d[1] * e2x
    det = e1x * px + e1y * py + e1z * pz
    scale = math.sqrt((e1x * e1x + e1y * e1y + e1z * e1z)
                      * (e2x * e2x + e2y * e2y + e2z * e2z))
    if abs(det) <= 1e-12 * scale:
        return False  # ray parallel to the triangle plane
    inv = 1.0 / det
    tx, ty, tz = o[0] - v0x, o[1] - v0y, o[2] - v0z
    u = (tx * px + ty * py + tz * pz) * inv
    if u < 0.0 or u > 1.0:
        return False
    qx = ty * e1z - tz * e1y
    qy = tz * e1x - tx * e1z
    qz = tx * e1y - ty * e1x
    v = (d[0] * qx + d[1] * qy + d[2] * qz) * inv
    if v < 0.0 or u + v > 1.0:
        return False
    t = (e2x * qx + e2y * qy + e2z * qz) * inv
    return t > eps_t


@numba.njit(cache=True)
def _bin_occluders(occ: FloatArray, d: FloatArray, G: int) -> tuple[
        FloatArray, FloatArray, FloatArray, NDArray[np.int64], NDArray[np.int64]]:
    """Bin the occluders' projections on the plane ⊥ d into a G × G grid.

    A ray along d projects to one point, so it can only hit triangles whose projected
    bounding box contains that point: the triangles listed in the point's cell.
    Returns (e1, e2, [lo1, lo2, 1/w1, 1/w2], cell start offsets (G²+1,), items).
    """
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = a - (a[0] * d[0] + a[1] * d[1] + a[2] * d[2]) * d
    e1 /= math.sqrt(e1[0] ** 2 + e1[1] ** 2 + e1[2] ** 2)
    e2 = np.array([d[1] * e1[2] - d[2] * e1[1], d[2] * e1[0] - d[0] * e1[2],
                   d[0] * e1[1] - d[1] * e1[0]])
    M = occ.shape[0]
    bb = np.empty((M, 4))
    for k in range(M):
        bb[k, 0] = bb[k, 2] = math.inf
        bb[k, 1] = bb[k, 3] = -math.inf
        for v in range(3):
            p = occ[k, v, 0] * e1[0] + occ[k, v, 1] * e1[1] + occ[k, v, 2] * e1[2]
            q = occ[k, v, 0] * e2[0] + occ[k, v, 1] * e2[1] + occ[k, v, 2] * e2[2]
            bb[k, 0] = min(bb[k, 0], p)
            bb[k, 1] = max(bb[k, 1], p)
            bb[k, 2] = min(bb[k, 2], q)
            bb[k, 3] = max(bb[k, 3], q)
    lo1, hi1 = bb[:, 0].min(), bb[:, 1].max()
    lo2, hi2 = bb[:, 2].min(), bb[:, 3].max()
    pad = 1e-9 * max(hi1 - lo1, hi2 - lo2, 1e-9)
    lo1 -= pad
    lo2 -= pad
    inv1 = G / (hi1 - lo1 + 2 * pad)
    inv2 = G / (hi2 - lo2 + 2 * pad)
    counts = np.zeros(G * G + 1, dtype=np.int64)
    rng = np.empty((M, 4), dtype=np.int64)
    for k in range(M):
        i0 = min(max(int((bb[k, 0] - pad - lo1) * inv1), 0), G - 1)
        i1 = min(max(int((bb[k, 1] + pad - lo1) * inv1), 0), G - 1)
        j0 = min(max(int((bb[k, 2] - pad - lo2) * inv2), 0), G - 1)
        j1 = min(max(int((bb[k, 3] + pad - lo2) * inv2), 0), G - 1)
        rng[k, 0], rng[k, 1], rng[k, 2], rng[k, 3] = i0, i1, j0, j1
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                counts[i * G + j + 1] += 1
    start = np.cumsum(counts)
    fill = start[:-1].copy()
    items = np.empty(start[-1], dtype=np.int64)
    for k in range(M):
        for i in range(rng[k, 0], rng[k, 1] + 1):
            for j in range(rng[k, 2], rng[k, 3] + 1):
                items[fill[i * G + j]] = k
                fill[i * G + j] += 1
    return e1, e2, np.array([lo1, lo2, inv1, inv2]), start, items


@numba.njit(cache=True)
def _coeff_kernel(
    u_hat: FloatArray,
    centroid: FloatArray,
    normal: FloatArray,
    area: FloatArray,
    occ: FloatArray,
    w: FloatArray,
    s: FloatArray,
    vr: FloatArray,
    A_ref: float,
    L_ref: float,
    shadow: bool,
    eps_t: float,
    grid_cells: int,
    out: FloatArray,
    vis_out: FloatArray,
) -> None:
    """Sum the Sentman panel coefficients for one flow direction into out[0:6].

    out[0:3] = C_F_B, out[3:6] = C_τ_B about the origin; vis_out[i] = 1 if panel i is
    in the flow (not shadowed), else 0. Occluders are binned on a grid_cells² grid.
    """
    sqrt_pi = math.sqrt(math.pi)
    for j in range(6):
        out[j] = 0.0
    G = max(grid_cells, 1)
    e1, e2, box, start, items = _bin_occluders(occ, u_hat, G)
    eVx, eVy, eVz = -u_hat[0], -u_hat[1], -u_hat[2]
    for i in range(area.shape[0]):
        nx, ny, nz = normal[i, 0], normal[i, 1], normal[i, 2]
        g = -(eVx * nx + eVy * ny + eVz * nz)  # γ = −e_V·n
        vis_out[i] = 1.0
        # Grazing panels (γ ≤ 1e-9, edge-on to rounding) are not shadow-tested: a ray
        # in the panel's own plane would clip the edges of the adjacent faces.
        if shadow and g > 1e-9:
            c = centroid[i]
            x1 = (c[0] * e1[0] + c[1] * e1[1] + c[2] * e1[2] - box[0]) * box[2]
            x2 = (c[0] * e2[0] + c[1] * e2[1] + c[2] * e2[2] - box[1]) * box[3]
            if 0.0 <= x1 < G and 0.0 <= x2 < G:  # else no occluder is in line
                cell = int(x1) * G + int(x2)
                hidden = False
                for m in range(start[cell], start[cell + 1]):
                    if _hits(c, u_hat, occ, items[m], eps_t):
                        hidden = True
                        break
                if hidden:
                    vis_out[i] = 0.0
                    continue
        f_v = 0.0  # coefficient along e_V
        f_n = 0.0  # coefficient along −n
        for k in range(w.shape[0]):
            sk = s[k]
            gs = g * sk
            P = math.exp(-gs * gs) / sk
            Z = math.erfc(-gs)  # = 1 + erf(γs), accurate on the leeward side
            G2 = 0.5 / (sk * sk)
            f_v += w[k] * (P / sqrt_pi + g * Z)
            f_n += w[k] * (G2 * Z + 0.5 * vr[k] * (P + sqrt_pi * g * Z))
        a = area[i] / A_ref
        Fx = a * (f_v * eVx - f_n * nx)
        Fy = a * (f_v * eVy - f_n * ny)
        Fz = a * (f_v * eVz - f_n * nz)
        rx, ry, rz = centroid[i, 0] / L_ref, centroid[i, 1] / L_ref, centroid[i, 2] / L_ref
        out[0] += Fx
        out[1] += Fy
        out[2] += Fz
        out[3] += ry * Fz - rz * Fy
        out[4] += rz * Fx - rx * Fz
        out[5] += rx * Fy - ry * Fx


def default_grid_cells(n_occluders: int) -> int:
    """Bin grid size for the shadow rays: about 4 occluders per cell, at most 128²."""
    return int(min(128, max(1, round(math.sqrt(n_occluders / 4.0)))))


def _eps_t(panels: Panels) -> float:
    """Ray start tolerance [m]: 1e-9 of the geometry size."""
    span = float(np.ptp(panels.occluders_B_m.reshape(-1, 3), axis=0).max())
    return 1e-9 * max(span, 1e-3)


def direct_coefficients(
    panels: Panels,
    alpha_rad: float,
    beta_rad: float,
    flow: FlowState,
    *,
    shadow: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """Force and torque coefficients by direct panel summation.

    Args:
        panels: the surface.
        alpha_rad, beta_rad: wind angles [rad] (docs/model.md [fix]; see wind_unit_vector).
        flow: free-stream state.
        shadow: apply self-shadowing.

    Returns:
        (C_F_B (3,), C_τ_B (3,)): force coefficients normalised by ½ρu²A_ref, body axes,
        and torque coefficients normalised by ½ρu²A_ref L about the body origin.
    """
    out, _ = _direct(panels, wind_unit_vector(alpha_rad, beta_rad), flow, shadow)
    return out[:3].copy(), out[3:].copy()


def visible_mask(panels: Panels, alpha_rad: float, beta_rad: float) -> NDArray[np.bool_]:
    """Boolean mask of the panels that are not shadowed (leeward panels count as visible)."""
    flow = FlowState.single_species(16 * AMU_kg, 1000.0, 7750.0)
    _, vis = _direct(panels, wind_unit_vector(alpha_rad, beta_rad), flow, True)
    return vis > 0.5


def _direct(panels: Panels, u_hat: FloatArray, flow: FlowState, shadow: bool,
            grid_cells: int | None = None) -> tuple[FloatArray, FloatArray]:
    if not (math.isfinite(float(u_hat.sum()))):
        raise FlowError("wind angles must be finite")
    w, s, vr = flow.mixture_arrays()
    out = np.zeros(6)
    vis = np.zeros(panels.n_panels)
    _coeff_kernel(
        np.ascontiguousarray(u_hat, dtype=np.float64),
        np.ascontiguousarray(panels.centroid_B_m),
        np.ascontiguousarray(panels.normal_B),
        np.ascontiguousarray(panels.area_m2),
        np.ascontiguousarray(panels.occluders_B_m),
        w, s, vr, panels.A_ref_m2, panels.L_ref_m, shadow, _eps_t(panels),
        default_grid_cells(panels.occluders_B_m.shape[0]) if grid_cells is None else grid_cells,
        out, vis,
    )
    return out, vis
