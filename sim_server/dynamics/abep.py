"""Air-breathing electric propulsion (docs/model.md (51)-(56)) as pure functions.

Species order everywhere (as the environment's ``n_m3``): O, N2, O2, He, Ar, H, N,
anomalous O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_server.params import SpacecraftParams

FloatArray = NDArray[np.float64]

E_CHARGE_C = 1.602176634e-19
SPECIES = ("O", "N2", "O2", "He", "Ar", "H", "N", "O_anomalous")
I_O, I_N2, I_O2, I_HE, I_AR, I_H, I_N, I_OA = range(8)


def _vec(name: str, value: FloatArray, n: int) -> FloatArray:
    a = np.asarray(value, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected {n} numbers, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: non-finite value in {value!r}")
    return a


def wind_angles_rad(u_rel_B_mps: FloatArray) -> tuple[float, float]:
    """Wind angles [fix] α = atan2(u_z, u_x), β = asin(u_y/|u|) [rad] (41)."""
    u = _vec("u_rel_B_mps", u_rel_B_mps, 3)
    un = float(np.linalg.norm(u))
    if un == 0.0:
        raise ValueError("u_rel_B_mps: zero relative velocity has no wind angles")
    return math.atan2(u[2], u[0]), math.asin(max(-1.0, min(1.0, u[1] / un)))


def mass_density_kgm3(n_m3: FloatArray, species_mass_kg: FloatArray) -> float:
    """Σ n_s m_s [kg/m³] over the 8 species (NaN number densities count as 0)."""
    n = np.nan_to_num(np.asarray(n_m3, dtype=float), nan=0.0)
    m = _vec("species_mass_kg", species_mass_kg, 8)
    if n.shape != (8,):
        raise ValueError(f"n_m3: expected 8 species, got shape {n.shape}")
    if np.any(n < 0.0):
        raise ValueError(f"n_m3: negative number density in {n_m3!r}")
    return float(n @ m)


def intake_mass_flow_kgps(u_rel_B_mps: FloatArray, rho_kgm3: float, A_itk_m2: float) -> float:
    """Intake mass flow ṁ_itk = A_itk u max(0, cos α cos β) ρ (51) [kg/s]."""
    u = _vec("u_rel_B_mps", u_rel_B_mps, 3)
    if rho_kgm3 < 0.0:
        raise ValueError(f"rho_kgm3: must be >= 0, got {rho_kgm3}")
    un = float(np.linalg.norm(u))
    if un == 0.0:
        return 0.0
    alpha, beta = wind_angles_rad(u)
    return A_itk_m2 * un * max(0.0, math.cos(alpha) * math.cos(beta)) * rho_kgm3


def thruster_composition(
    n_m3: FloatArray, species_mass_kg: FloatArray, dissociation: bool
) -> tuple[FloatArray, FloatArray]:
    """Number densities and masses of the propellant species in the thruster (53).

    *No dissociation*: the free-stream composition. *Full dissociation*: each N2 → 2 N
    and O2 → 2 O (the molecular slots become zero); mass is conserved to the binding
    energy (m_N2 = 2 m_N to 1e-4).
    """
    n = np.nan_to_num(_vec_nan("n_m3", n_m3), nan=0.0).copy()
    m = _vec("species_mass_kg", species_mass_kg, 8).copy()
    if dissociation:
        n[I_N] += 2.0 * n[I_N2]
        n[I_O] += 2.0 * n[I_O2]
        n[I_N2] = 0.0
        n[I_O2] = 0.0
    return n, m


def _vec_nan(name: str, value: FloatArray) -> FloatArray:
    a = np.asarray(value, dtype=float)
    if a.shape != (8,):
        raise ValueError(f"{name}: expected 8 species, got shape {a.shape}")
    if np.any(np.isinf(a)) or np.any(a < 0.0):
        raise ValueError(f"{name}: infinite or negative number density in {value!r}")
    return a


def exhaust_velocity_mps(
    n_thr_m3: FloatArray, m_thr_kg: FloatArray, voltage_V: float, gamma: float
) -> float:
    """Number-averaged exhaust velocity u_e = γ Σ n_s √(2 e φ / m_s) / Σ n_s (53) [m/s]."""
    n = np.asarray(n_thr_m3, dtype=float)
    m = np.asarray(m_thr_kg, dtype=float)
    if voltage_V < 0.0:
        raise ValueError(f"voltage_V: must be >= 0, got {voltage_V}")
    total = float(n.sum())
    if total <= 0.0:
        return 0.0
    sel = n > 0.0
    return float(gamma * np.sum(n[sel] * np.sqrt(2.0 * E_CHARGE_C * voltage_V / m[sel])) / total)


@dataclass(frozen=True, slots=True)
class AbepPerformance:
    """Thruster operating point (SI)."""

    mdot_itk_kgps: float
    mdot_thr_kgps: float
    u_e_mps: float
    thrust_B_N: FloatArray
    torque_B_Nm: FloatArray
    power_W: float


def abep_performance(
    u_rel_B_mps: FloatArray,
    n_m3: FloatArray,
    species_mass_kg: FloatArray,
    voltage_V: float,
    params: SpacecraftParams,
    enabled: bool = True,
) -> AbepPerformance:
    """ABEP thrust, torque and power (51)-(56).

    Args:
        u_rel_B_mps: spacecraft velocity relative to the air, body axes [m/s].
        n_m3: free-stream number densities of the 8 species [1/m³].
        species_mass_kg: particle masses of the 8 species [kg].
        voltage_V: acceleration voltage φ [V], inside the envelope of ``params``.
        params: η_c, η_T, γ, A_itk, Δr_CoG, dissociation case, voltage envelope.
        enabled: thruster on; off gives zero thrust and power (intake flow still reported).
    """
    if not params.voltage_min_V <= voltage_V <= params.voltage_max_V:
        raise ValueError(
            f"voltage_V: {voltage_V} V outside the envelope "
            f"[{params.voltage_min_V}, {params.voltage_max_V}] V"
        )
    rho = mass_density_kgm3(n_m3, species_mass_kg)
    mdot_itk = intake_mass_flow_kgps(u_rel_B_mps, rho, params.A_itk_m2)  # (51)
    mdot_thr = params.eta_c * mdot_itk if enabled else 0.0  # (52)
    n_thr, m_thr = thruster_composition(n_m3, species_mass_kg, params.dissociation)
    u_e = exhaust_velocity_mps(n_thr, m_thr, voltage_V, params.gamma)  # (53)
    T = np.array([mdot_thr * u_e, 0.0, 0.0])  # (54)
    # (55): thrust through the geometric centre, torque about the CoG: −Δr_CoG × T [fix];
    # +Δr_CoG × T with params.printed_eq55_sign
    sign = 1.0 if params.printed_eq55_sign else -1.0
    tau = np.cross(sign * np.asarray(params.dr_cog_B_m), T)
    P = mdot_thr * u_e**2 / (2.0 * params.eta_T)  # (56)
    return AbepPerformance(mdot_itk, mdot_thr, u_e, T, tau, P)
