"""Independent reference formulas for the aero tests (not imported by the package).

Classical free-molecular results for a flat surface element in a drifting Maxwellian
(Schaaf & Chambre 1958; Sentman 1961), written as incident pressure, incident shear and
mass flux, with Sentman's diffuse re-emission pressure p_r = Ṁ (√π/2) v_r. All in units
of ½ρV² per unit surface area. The package uses a compact vector form instead.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import integrate

K_B = 1.380649e-23
AMU = 1.66053906660e-27


def speed_ratio(V: float, T: float, m: float) -> float:
    """s = V / sqrt(2kT/m)."""
    return V / math.sqrt(2.0 * K_B * T / m)


def vr_over_V(V: float, m: float, alpha_W: float, T_W: float) -> float:
    """Re-emission speed ratio from the energy accommodation (hyperthermal incident energy).

    Incident energy per molecule ½mV², re-emitted 2kT_r (flux-weighted Maxwellian),
    wall 2kT_W: 2kT_r = (1−α)½mV² + α 2kT_W, v_r = sqrt(2kT_r/m).
    """
    two_kTr = (1.0 - alpha_W) * 0.5 * m * V * V + alpha_W * 2.0 * K_B * T_W
    return math.sqrt(two_kTr / m) / V


def incident_pressure(g: float, s: float) -> float:
    """p_i/(½ρV²) = (1/s²)[(γs/√π) e^{−γ²s²} + (½ + γ²s²)(1 + erf γs)]."""
    gs = g * s
    return ((gs / math.sqrt(math.pi)) * math.exp(-gs * gs)
            + (0.5 + gs * gs) * math.erfc(-gs)) / (s * s)


def incident_shear(g: float, s: float) -> float:
    """τ_i/(½ρV²) per unit tangential flow component: (1/(s√π))[e^{−γ²s²} + √πγs(1+erf γs)]."""
    gs = g * s
    return (math.exp(-gs * gs) + math.sqrt(math.pi) * gs * math.erfc(-gs)) / (
        s * math.sqrt(math.pi))


def reemitted_pressure(g: float, s: float, vr: float) -> float:
    """p_r/(½ρV²) = Ṁ (√π/2) v_r / (½ρV²), Ṁ = ρ c_m/(2√π) [e^{−γ²s²} + √πγs(1+erf γs)]."""
    gs = g * s
    flux = (math.exp(-gs * gs) + math.sqrt(math.pi) * gs * math.erfc(-gs))
    # Ṁ/(ρV) = flux/(2√π s); times (√π/2) v_r; divided by ½V → flux·v_r/(2 s V)
    return flux * vr / (2.0 * s)


def plate_drag(delta_rad: float, s: float, vr: float) -> float:
    """Drag coefficient (per unit plate area) of a two-sided flat plate at incidence δ.

    δ is the angle between the flow and the plate surface; each side contributes its
    pressure along the flow (× γ_side) and its shear along the flow (× cos δ).
    """
    cd = 0.0
    for g in (math.sin(delta_rad), -math.sin(delta_rad)):
        p = incident_pressure(g, s) + reemitted_pressure(g, s, vr)
        cd += p * g + incident_shear(g, s) * math.cos(delta_rad) ** 2
    return cd


def face_force(n: np.ndarray, area_ratio: float, e_V: np.ndarray, s: float,
               vr: float) -> np.ndarray:
    """Force coefficient vector of one flat face (outward normal n) from p and τ."""
    g = -float(e_V @ n)
    tang = e_V + g * n  # tangential part of the flow direction, |tang| = sin
    p = incident_pressure(g, s) + reemitted_pressure(g, s, vr)
    return area_ratio * (-p * n + incident_shear(g, s) * tang)


def sphere_drag(s: float, vr: float) -> float:
    """Classical Sentman sphere drag (reference area πR²)."""
    return ((2 * s * s + 1) / (math.sqrt(math.pi) * s ** 3) * math.exp(-s * s)
            + (4 * s ** 4 + 4 * s * s - 1) / (2 * s ** 4) * math.erf(s)
            + 2.0 * math.sqrt(math.pi) / 3.0 * vr)


def plate_side_by_quadrature(g: float, s: float, vr: float) -> tuple[float, float]:
    """(normal pressure, shear per unit tangential flow) of one side by direct integration.

    Integrates the normal-velocity distribution of the drifting Maxwellian (velocities in
    units of the most probable speed c_m, so the bulk normal speed is γs):
    w ~ exp(−(w − γs)²)/√π over w > 0 (molecules moving into the wall).
    """
    def pdf(w: float) -> float:
        return math.exp(-(w - g * s) ** 2) / math.sqrt(math.pi)

    lo, hi = 0.0, max(g * s, 0.0) + 12.0
    opts = {"epsabs": 0.0, "epsrel": 1e-13, "limit": 200}
    n1 = integrate.quad(lambda w: w * pdf(w), lo, hi, **opts)[0]   # number flux / (n c_m)
    n2 = integrate.quad(lambda w: w * w * pdf(w), lo, hi, **opts)[0]  # momentum / (ρ c_m²)
    # in units of ½ρV² = ½ρ s² c_m²
    p_inc = 2.0 * n2 / (s * s)
    shear = 2.0 * n1 / s          # ρ (c_m n1) × V t / (½ρV²) = 2 n1 / s per unit t
    mdot_over_rhoV = n1 / s       # Ṁ/(ρV)
    p_re = mdot_over_rhoV * (math.sqrt(math.pi) / 2.0) * vr * 2.0  # / (½V) after × V·vr
    return p_inc + p_re, shear


def icosphere(radius: float, level: int) -> np.ndarray:
    """Triangles (M, 3, 3) of a geodesic sphere, counter-clockwise seen from outside."""
    t = (1.0 + 5 ** 0.5) / 2.0
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
         (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = np.array(v, dtype=float)
    verts /= np.linalg.norm(verts, axis=1, keepdims=True)
    tris = verts[np.array(f)]
    for _ in range(level):
        a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
        ab, bc, ca = [(p + q) / np.linalg.norm(p + q, axis=1, keepdims=True)
                      for p, q in ((a, b), (b, c), (c, a))]
        tris = np.concatenate([np.stack(x, axis=1) for x in
                               ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return tris * radius


def rect_triangles(p0: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Two triangles of the rectangle p0 + s a + t b (normal along a × b)."""
    p1, p2, p3 = p0 + a, p0 + a + b, p0 + b
    return np.array([[p0, p1, p2], [p0, p2, p3]], dtype=float)


def box_triangles(lo: np.ndarray, size: np.ndarray) -> np.ndarray:
    """12 outward triangles of the axis-aligned box [lo, lo + size]."""
    x, y, z = (np.array([size[0], 0, 0.0]), np.array([0, size[1], 0.0]),
               np.array([0, 0, size[2]]))
    lo = np.asarray(lo, dtype=float)
    faces = [rect_triangles(lo + x, y, z), rect_triangles(lo, z, y),
             rect_triangles(lo + y, z, x), rect_triangles(lo, x, z),
             rect_triangles(lo + z, x, y), rect_triangles(lo, y, x)]
    return np.concatenate(faces)
