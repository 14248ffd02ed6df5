"""S5 propulsion requirements: orbit-averaged sweeps over mean altitude (docs/model.md section 9).

For each altitude the circular dawn-dusk orbit is sampled (K points per orbit, attitude
in VNB, full environment as in :mod:`.orbit_avg`) at ``sweep.epochs`` epochs spread over
the mission span (``sweep.impulse_years``, default 5 years from the scenario epoch; the
node kept at the dawn-dusk local time). From the point values:

* drag compensation, T = D: ṁ_thr = η_c A_itk u ρ (51)-(52), the exhaust velocity
  needed u_e = D/ṁ_thr and the power P = ṁ_thr u_e²/(2η_T) = D²/(2 η_c η_T A_itk u ρ)
  (56), so P depends on the product η_c·η_T only;
* voltage needed: φ = (u_e/(γ S))²/(2e) with S = Σ n_s m_s^(−1/2)/Σ n_s of the
  thruster composition (53) (no / full dissociation);
* neutral density in the thruster n_n = r_itk Σ n_s,∞;
* total impulse of the mission at constant altitude: I = ∫ D dt over the span.

Each quantity is averaged over the points (orbit) and the epochs (solar cycle).
"""

from __future__ import annotations

import math
from datetime import datetime
from typing import Any

import numpy as np

from sim_server.aero import AeroTable
from sim_server.dynamics import abep
from sim_server.environment.atmosphere import SPECIES_MASS_kg
from sim_server.params import SpacecraftParams

from .orbit_avg import OrbitSampler, states_on_orbit, vnb_forces

_YEAR_s = 365.25 * 86400.0
_SUN_RATE_radps = 2.0 * math.pi / (365.2422 * 86400.0)


def _orbit(sampler: OrbitSampler, params: SpacecraftParams, aero: AeroTable, a_m: float,
           i_rad: float, raan0_rad: float, t0_s: float, K: int) -> dict[str, Any]:
    mu = params.mu_m3ps2
    n = math.sqrt(mu / a_m**3)
    T = 2.0 * math.pi / n
    frac = (np.arange(K) + 0.5) / K
    t = t0_s + frac * T
    raan = raan0_rad + _SUN_RATE_radps * t  # dawn-dusk node kept (sun-synchronous)
    r, v = states_on_orbit(a_m, 0.0, 0.0, i_rad, raan, 2.0 * math.pi * frac, mu,
                           params.J2, params.R_earth_m)
    s = sampler.sample(t, r, v)
    pf = vnb_forces(s, params, aero, np.full(K, params.voltage_nominal_V), False,
                    sampler.corotating)
    w = np.array([0.0, 0.0, 7.292115e-5])
    u = np.array([np.linalg.norm(v[k] - np.cross(w, r[k])) for k in range(K)])
    return {"s": s, "pf": pf, "u": u}


def composition_factor(n_m3: np.ndarray, dissociation: bool) -> float:
    """S = Σ n_s m_s^(−1/2) / Σ n_s of the thruster composition (53) [kg^(−1/2)]."""
    n_thr, m_thr = abep.thruster_composition(n_m3, SPECIES_MASS_kg, dissociation)
    tot = float(n_thr.sum())
    sel = n_thr > 0
    return float(np.sum(n_thr[sel] / np.sqrt(m_thr[sel])) / tot)


def requirements_at_altitude(cfg: dict[str, Any], alt_km: float, params: SpacecraftParams,
                             epoch_utc: datetime, aero: AeroTable | None = None
                             ) -> dict[str, Any]:
    """All S5 results at one mean altitude [km] (see the module docstring)."""
    from .config import layout_of

    aero = aero if aero is not None else AeroTable.load(layout=layout_of(cfg))
    env = cfg["environment"]
    sampler = OrbitSampler(epoch_utc, env["f107_scale"], env["ap_scale"], env["sun_model"],
                           env["corotating"])
    sw = cfg["sweep"]
    span_s = float(sw["impulse_years"]) * _YEAR_s
    sampler.check(span_s)
    K = int(cfg["campaign"]["samples_per_orbit"])
    i_rad = math.radians(cfg["orbit"]["i_deg"])
    raan0 = math.radians(cfg["orbit"]["raan_deg"])
    a = 6_371_000.0 + alt_km * 1e3
    o = _orbit(sampler, params, aero, a, i_rad, raan0, 0.0, K)
    a += (alt_km - float(o["s"].alt_km.mean())) * 1e3  # orbit-mean geodetic altitude
    n_ep = int(sw["epochs"])
    D, rho, u, P1, ue, nsum, Sn, Sd, t_ep = [], [], [], [], [], [], [], [], []
    A = params.A_itk_m2
    for j in range(n_ep):
        t0 = span_s * j / n_ep
        o = _orbit(sampler, params, aero, a, i_rad, raan0, t0, K)
        s, pf = o["s"], o["pf"]
        D.append(pf.drag_N)
        rho.append(s.rho_kgm3)
        u.append(o["u"])
        # per unit η_c (η_c η_T): ṁ = η_c A u ρ; P = D²/(2 η_c η_T A u ρ)
        P1.append(pf.drag_N**2 / (2.0 * A * o["u"] * s.rho_kgm3))
        ue.append(pf.drag_N / (A * o["u"] * s.rho_kgm3))
        nsum.append(s.n_m3.sum(axis=1))
        Sn.append([composition_factor(s.n_m3[k], False) for k in range(K)])
        Sd.append([composition_factor(s.n_m3[k], True) for k in range(K)])
        t_ep.append(t0)
    Dm = np.array(D)
    rhom = np.array(rho)
    um = np.array(u)
    ue1 = np.array(ue)  # exhaust velocity at η_c = 1 [m/s]
    Sn_a, Sd_a = np.array(Sn), np.array(Sd)
    gam, e = params.gamma, abep.E_CHARGE_C
    out: dict[str, Any] = {
        "alt_km": float(alt_km),
        "a_km": a * 1e-3,
        "drag_N": float(Dm.mean()),
        "rho_kgm3": float(rhom.mean()),
        "u_mps": float(um.mean()),
        "n_sum_m3": float(np.array(nsum).mean()),
        "power_per_inv_etaprod_W": float(np.array(P1).mean()),  # P · (η_c η_T)
        "mdot_per_etac_ugs": float((A * um * rhom).mean() * 1e9),  # ṁ / η_c
        "impulse_Ns": float(Dm.mean() * span_s),
        "years": float(sw["impulse_years"]),
    }
    # φ(η_c) = (u_e1/(η_c γ S))² / (2e) per point, averaged
    out["_voltage_nodiss_etac1_V"] = float(np.mean((ue1 / (gam * Sn_a)) ** 2 / (2 * e)))
    out["_voltage_diss_etac1_V"] = float(np.mean((ue1 / (gam * Sd_a)) ** 2 / (2 * e)))
    return out


def grid_rows(results: list[dict[str, Any]], cfg: dict[str, Any]) -> list[dict[str, float]]:
    """One row per (alt, η_c·η_T, η_c, r_itk) grid point with all S5 results."""
    sw = cfg["sweep"]
    rows: list[dict[str, float]] = []
    for res in sorted(results, key=lambda r: r["alt_km"]):
        for ep in sw["eta_prod"]:
            for ec in sw["eta_c"]:
                for ri in sw["r_itk"]:
                    rows.append({
                        "alt_km": res["alt_km"], "eta_prod": float(ep), "eta_c": float(ec),
                        "r_itk": float(ri), "drag_N": res["drag_N"],
                        "rho_kgm3": res["rho_kgm3"],
                        "power_abep_W": res["power_per_inv_etaprod_W"] / float(ep),
                        "mdot_ugs": res["mdot_per_etac_ugs"] * float(ec),
                        "voltage_nodiss_V": res["_voltage_nodiss_etac1_V"] / float(ec) ** 2,
                        "voltage_diss_V": res["_voltage_diss_etac1_V"] / float(ec) ** 2,
                        "n_thr_m3": res["n_sum_m3"] * float(ri),
                        "impulse_Ns": res["impulse_Ns"],
                    })
    return rows
