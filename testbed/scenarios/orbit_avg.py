"""Campaign level, attitude held ideal in VNB: orbit-averaged mean-element propagation.

Used by S3 (decay), S4 (orbit maintenance) and S5 (requirements). Derivation and the
error against the finer Cowell reference (:mod:`.cowell`): docs/scenarios.md.

State: mean elements (a, e_x = e cos ω, e_y = e sin ω, i, Ω, u = ω + M) of a
near-circular orbit, the integral of the orbit law (57) and the time. One step spans
one revolution (shorter near re-entry): K sample points are placed uniformly in time
over the step on the mean orbit (J2 secular rates of Ω, ω, M); at each point

* the environment is evaluated in full: NRLMSISE-00 (one vectorised pymsis call per
  step, space-weather indices of each point's instant, optionally scaled), Earth
  rotation for the geodetic position and the co-rotating flow (40), Sun (DE421 or
  analytic, once per step) and the cylindrical-shadow eclipse factor;
* the body is the VNB frame (x along the inertial velocity, docs/model.md (5)-(7)); the aero
  table gives the force (38) at the wind angles of the co-rotating flow; the thruster
  (51)-(56) runs at the voltage of the orbit law (57), called at each point with the
  mean elements (ideal navigation) and the point's share of the step as Δt;
* the Gauss variational equations of a near-circular orbit give the element rates:
  ȧ = 2a²(v·f)/μ (energy rate, exact), ė_x = (sin u f_R + 2 cos u f_T)/(na),
  ė_y = (−cos u f_R + 2 sin u f_T)/(na), i̇ = r cos u f_N/h, Ω̇ = r sin u f_N/(h sin i).

The rates are averaged over the K points and applied over the step (Euler in the slow
variables); the J2 secular drifts (Ω̇, ω̇, Ṁ of Brouwer's first order) are applied
exactly. Gravity beyond J2 is not in the mean-element model: its effect on the mean
semi-major axis is periodic (no secular term outside resonances), see docs.
"""

from __future__ import annotations

import copy
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any

import numpy as np
import pymsis
from numpy.typing import NDArray

from fsw.control.orbit_law import OrbitLawParams, OrbitLawState, voltage_step
from sim_server.aero import AeroTable
from sim_server.dynamics import abep
from sim_server.environment.atmosphere import _PYMSIS_COLS, SPECIES_MASS_kg
from sim_server.environment.spaceweather import ScaledSpaceWeather, SpaceWeather
from sim_server.environment.sun import SunModel, eclipse_factor
from sim_server.params import SpacecraftParams
from vleo_hil.gnc import orbit
from vleo_hil.gnc.frames import OMEGA_EARTH_radps, TimeScales, ecef_to_geodetic

FloatArray = NDArray[np.float64]

R_EQ_m = 6_378_136.3


@functools.lru_cache(maxsize=1)
def shared_space_weather() -> SpaceWeather:
    """The packaged space-weather table, parsed once per process."""
    return SpaceWeather()


def j2_secular_rates(a_m: float, e: float, i_rad: float, mu: float, J2: float,
                     R_m: float) -> tuple[float, float, float]:
    """Brouwer first-order secular rates (Ω̇, ω̇, Ṁ) [rad/s] of the mean elements."""
    n = math.sqrt(mu / a_m**3)
    p = a_m * (1.0 - e * e)
    k = 0.75 * n * J2 * (R_m / p) ** 2
    c2 = math.cos(i_rad) ** 2
    return (-2.0 * k * math.cos(i_rad), k * (5.0 * c2 - 1.0),
            n + k * math.sqrt(1.0 - e * e) * (3.0 * c2 - 1.0))


def states_on_orbit(a_m: float, ex: float, ey: float, i_rad: float, raan_rad: FloatArray,
                    u_rad: FloatArray, mu: float, J2: float = 0.0, R_m: float = R_EQ_m
                    ) -> tuple[FloatArray, FloatArray]:
    """ECI positions and velocities (K, 3) at arguments of latitude ``u_rad`` and nodes
    ``raan_rad`` (arrays, K) of the orbit with mean elements (a, e_x, e_y, i).

    ``J2`` > 0 adds the first-order J2 short-period terms of a and of the eccentricity
    vector (the inverse of :func:`vleo_hil.gnc.orbit.mean_semi_major_axis` and
    :func:`~vleo_hil.gnc.orbit.mean_eccentricity_vector` at e → 0), so the radius, and
    with it the density, follows the osculating orbit; i, Ω, u are taken as osculating.
    """
    cu, su = np.cos(u_rad), np.sin(u_rad)
    a = np.full_like(cu, a_m)
    exo = np.full_like(cu, ex)
    eyo = np.full_like(cu, ey)
    if J2 > 0.0:
        s2 = math.sin(i_rad) ** 2
        a = a + (J2 * R_m * R_m / (2.0 * a_m)) * 3.0 * s2 * np.cos(2.0 * u_rad)
        k = 1.5 * J2 * (R_m / a_m) ** 2
        exo = exo + k * ((1.0 - 1.25 * s2) * cu + 7.0 / 12.0 * s2 * np.cos(3.0 * u_rad))
        eyo = eyo + k * ((1.0 - 1.75 * s2) * su + 7.0 / 12.0 * s2 * np.sin(3.0 * u_rad))
    p = a * (1.0 - exo * exo - eyo * eyo)
    cO, sO = np.cos(raan_rad), np.sin(raan_rad)
    ci, si = math.cos(i_rad), math.sin(i_rad)
    n_hat = np.stack((cO, sO, np.zeros_like(cO)), axis=1)
    h_hat = np.stack((sO * si, -cO * si, np.full_like(cO, ci)), axis=1)
    m_hat = np.cross(h_hat, n_hat)
    rn = p / (1.0 + exo * cu + eyo * su)
    r = rn[:, None] * (cu[:, None] * n_hat + su[:, None] * m_hat)
    k_v = np.sqrt(mu / p)
    v = k_v[:, None] * (-(su + eyo)[:, None] * n_hat + (cu + exo)[:, None] * m_hat)
    return r, v


@dataclass
class MeanState:
    """Mean elements, control integral and time of the averaged propagation."""

    t_s: float
    a_m: float
    ex: float
    ey: float
    i_rad: float
    raan_rad: float
    u_rad: float
    law: OrbitLawState = field(default_factory=OrbitLawState)


@dataclass(frozen=True, slots=True)
class OrbitSamples:
    """Environment and forces at the K sample points of one step (arrays over points)."""

    t_s: FloatArray
    r_ECI_m: FloatArray
    v_ECI_mps: FloatArray
    alt_km: FloatArray
    lat_deg: FloatArray
    n_m3: FloatArray  # (K, 8)
    rho_kgm3: FloatArray
    eclipse: FloatArray
    r_sun_ECI_m: FloatArray


class OrbitSampler:
    """Evaluates the full environment on a set of points (one pymsis call)."""

    def __init__(self, epoch_utc: datetime, f107_scale: float = 1.0, ap_scale: float = 1.0,
                 sun_model: str = "de421", corotating: bool = True) -> None:
        self.time = TimeScales(epoch_utc, 0.0)
        self.sw = ScaledSpaceWeather(shared_space_weather(), f107_scale, ap_scale)
        self.sun = SunModel(sun_model, 0.0)
        self.corotating = corotating
        self.epoch_naive = self.time.utc(0).replace(tzinfo=None)

    def check(self, duration_s: float) -> None:
        """Space-weather coverage of [epoch, epoch + duration]."""
        self.sw.check_range(self.time.utc(0), self.time.utc(round(duration_s * 1e9)))

    def sample(self, t_s: FloatArray, r_ECI_m: FloatArray, v_ECI_mps: FloatArray
               ) -> OrbitSamples:
        """Environment at the points (times [s since epoch], ECI states)."""
        K = len(t_s)
        lat = np.empty(K)
        lon = np.empty(K)
        alt = np.empty(K)
        f107 = np.empty(K)
        f107a = np.empty(K)
        ap = np.empty((K, 7))
        dates = np.empty(K, dtype="datetime64[ns]")
        for k in range(K):
            t_ns = round(float(t_s[k]) * 1e9)
            C = self.time.C_ECI2ECEF(t_ns)
            la, lo, h = ecef_to_geodetic(C @ r_ECI_m[k])
            lat[k], lon[k], alt[k] = math.degrees(la), math.degrees(lo), h * 1e-3
            utc = self.time.utc(t_ns)
            ind = self.sw.indices(utc)
            f107[k], f107a[k], ap[k] = ind.f107_sfu, ind.f107a_sfu, ind.ap
            dates[k] = np.datetime64(utc.replace(tzinfo=None), "ns")
        out = np.asarray(pymsis.calculate(dates, lon, lat, alt, f107, f107a, ap, version=0),
                         dtype=float).reshape(K, 11)
        n = np.nan_to_num(out[:, _PYMSIS_COLS], nan=0.0)
        rho = n @ SPECIES_MASS_kg  # Σ n_s m_s (38)
        t_mid_ns = round(float(np.mean(t_s)) * 1e9)
        r_sun = self.sun.sun_ECI_m(*self.time.jd_tt(t_mid_ns))
        ecl = np.array([eclipse_factor(r_ECI_m[k], r_sun) for k in range(K)])
        return OrbitSamples(np.asarray(t_s, dtype=float), r_ECI_m, v_ECI_mps, alt, lat, n,
                            rho, ecl, r_sun)


def vnb_dcm(r: FloatArray, v: FloatArray) -> FloatArray:
    """C_ECI2VNB (rows x = v̂, y = ĥ, z = x × y), docs/model.md (5)-(7)."""
    x = v / math.sqrt(float(v @ v))
    h = np.cross(r, v)
    y = h / math.sqrt(float(h @ h))
    return np.vstack((x, y, np.cross(x, y)))


@dataclass(frozen=True, slots=True)
class PointForces:
    """Per-point forces at the VNB attitude (arrays over points)."""

    f_ECI_mps2: FloatArray  # (K, 3) non-gravitational acceleration
    drag_N: FloatArray  # along-track drag magnitude (−F_x in VNB)
    thrust_N: FloatArray
    mdot_thr_kgps: FloatArray
    power_abep_W: FloatArray
    power_sa_W: FloatArray
    voltage_V: FloatArray
    alpha_deg: FloatArray
    beta_deg: FloatArray


def vnb_forces(s: OrbitSamples, params: SpacecraftParams, aero: AeroTable,
               voltage_V: FloatArray, thruster_on: bool, corotating: bool = True
               ) -> PointForces:
    """Aero (38) and thrust (51)-(56) at the VNB attitude, vectorised over the points
    (the same formulas as :func:`sim_server.dynamics.abep.abep_performance`, which a
    test compares point by point); ``voltage_V`` per point."""
    K = len(s.t_s)
    r, v = s.r_ECI_m, s.v_ECI_mps
    x = v / np.linalg.norm(v, axis=1)[:, None]  # (5)
    h = np.cross(r, v)
    y = h / np.linalg.norm(h, axis=1)[:, None]  # (6)
    z = np.cross(x, y)  # (7)
    C = np.stack((x, y, z), axis=1)  # (K, 3, 3) ECI -> VNB = body
    if corotating:  # (40) [fix]: v − ω⊕ × r
        v_rel = v - OMEGA_EARTH_radps * np.stack((-r[:, 1], r[:, 0], np.zeros(K)), axis=1)
    else:
        v_rel = v
    u_B = np.einsum("kij,kj->ki", C, v_rel)
    un = np.linalg.norm(u_B, axis=1)
    alpha = np.arctan2(u_B[:, 2], u_B[:, 0])  # (41) [fix]
    beta = np.arcsin(np.clip(u_B[:, 1] / un, -1.0, 1.0))
    dr = np.asarray(params.dr_cog_B_m)
    F_B = np.empty((K, 3))
    for k in range(K):
        F_B[k], _ = aero.force_torque(u_B[k], float(s.rho_kgm3[k]), dr)  # (38)
    # ABEP (51)-(56)
    mdot_itk = params.A_itk_m2 * un * np.maximum(0.0, np.cos(alpha) * np.cos(beta)) \
        * s.rho_kgm3  # (51)
    mdot = params.eta_c * mdot_itk if thruster_on else np.zeros(K)  # (52)
    n_thr = s.n_m3.copy()
    if params.dissociation:
        n_thr[:, abep.I_N] += 2.0 * n_thr[:, abep.I_N2]
        n_thr[:, abep.I_O] += 2.0 * n_thr[:, abep.I_O2]
        n_thr[:, abep.I_N2] = 0.0
        n_thr[:, abep.I_O2] = 0.0
    tot = n_thr.sum(axis=1)
    S = (n_thr / np.sqrt(SPECIES_MASS_kg)).sum(axis=1) / np.where(tot > 0, tot, 1.0)
    V = np.asarray(voltage_V, dtype=float)
    u_e = np.where(tot > 0, params.gamma * S * np.sqrt(2.0 * abep.E_CHARGE_C * V), 0.0)  # (53)
    T = mdot * u_e  # (54)
    P = mdot * u_e**2 / (2.0 * params.eta_T)  # (56)
    F_tot = F_B.copy()
    F_tot[:, 0] += T
    f = np.einsum("kji,kj->ki", C, F_tot) / params.mass_kg  # body (= VNB) -> ECI
    d = s.r_sun_ECI_m[None, :] - r
    d /= np.linalg.norm(d, axis=1)[:, None]
    n_sun_B = np.einsum("kij,kj->ki", C, d)
    Psa = s.eclipse * params.P_max_W * np.maximum(0.0, n_sun_B @ np.asarray(params.n_SA_B))
    return PointForces(f, -F_B[:, 0], T, mdot, P, Psa, V, np.degrees(alpha),
                       np.degrees(beta))


def gauss_rates(st: MeanState, s: OrbitSamples, f_ECI: FloatArray, mu: float
                ) -> tuple[float, float, float, float, float]:
    """Orbit-averaged (ȧ, ė_x, ė_y, i̇, Ω̇) from the non-gravitational accelerations."""
    a = st.a_m
    n = math.sqrt(mu / a**3)
    r, v = s.r_ECI_m, s.v_ECI_mps
    rn = np.linalg.norm(r, axis=1)
    h = np.cross(r, v)
    hn = np.linalg.norm(h, axis=1)
    R_hat = r / rn[:, None]
    N_hat = h / hn[:, None]
    T_hat = np.cross(N_hat, R_hat)
    fR = np.einsum("ij,ij->i", f_ECI, R_hat)
    fT = np.einsum("ij,ij->i", f_ECI, T_hat)
    fN = np.einsum("ij,ij->i", f_ECI, N_hat)
    # argument of latitude of each point from its position
    node = np.array([math.cos(st.raan_rad), math.sin(st.raan_rad), 0.0])
    m_dir = np.cross(N_hat, node)
    u = np.arctan2(np.einsum("ij,ij->i", R_hat, m_dir), R_hat @ node)
    adot = 2.0 * a * a * np.einsum("ij,ij->i", v, f_ECI) / mu
    exd = (np.sin(u) * fR + 2.0 * np.cos(u) * fT) / (n * a)
    eyd = (-np.cos(u) * fR + 2.0 * np.sin(u) * fT) / (n * a)
    idot = rn * np.cos(u) * fN / hn
    Odot = rn * np.sin(u) * fN / (hn * max(math.sin(st.i_rad), 1e-6))
    return (float(adot.mean()), float(exd.mean()), float(eyd.mean()), float(idot.mean()),
            float(Odot.mean()))


@dataclass
class AveragedResult:
    """Rows (one per step) and end state of :func:`propagate_averaged`."""

    rows: list[dict[str, float]]
    final: MeanState
    stopped_reason: str
    n_steps: int
    impulse_Ns: float = 0.0
    #: copy of the state at the start of the first step at or after ``snapshot_s`` (the
    #: hand-over point of a detail window), None if not asked or not reached
    snapshot: MeanState | None = None


def propagate_averaged(
    st0: MeanState,
    duration_s: float,
    params: SpacecraftParams,
    sampler: OrbitSampler,
    aero: AeroTable,
    law: OrbitLawParams | None,
    a_target_m: float,
    e_target: float,
    thruster_on: bool,
    samples_per_orbit: int = 24,
    stop_alt_km: float = 0.0,
    max_da_per_step_m: float = 2000.0,
    progress: Callable[[float], None] | None = None,
    J2: float = 1.0826358191967e-3,
    short_period: bool = True,
    snapshot_s: float | None = None,
) -> AveragedResult:
    """Propagate the mean elements over ``duration_s`` (see the module docstring).

    ``law`` None: the thruster runs at the nominal voltage if ``thruster_on``.
    Stops early when the orbit-mean geodetic altitude falls below ``stop_alt_km``.
    """
    mu = params.mu_m3ps2
    st = MeanState(**{k: getattr(st0, k) for k in st0.__dataclass_fields__})
    rows: list[dict[str, float]] = []
    K = int(samples_per_orbit)
    reason = "duration"
    nstep = 0
    impulse = 0.0
    adot_prev = 0.0
    frac = (np.arange(K) + 0.5) / K
    snapshot: MeanState | None = None
    while st.t_s < duration_s - 1e-6:
        if snapshot is None and snapshot_s is not None and st.t_s >= snapshot_s:
            snapshot = copy.deepcopy(st)
        e = math.hypot(st.ex, st.ey)
        Od, wd, Md = j2_secular_rates(st.a_m, e, st.i_rad, mu, J2, params.R_earth_m)
        ud = wd + Md
        T_orb = 2.0 * math.pi / ud
        dt = min(T_orb, duration_s - st.t_s)
        tk = st.t_s + frac * T_orb
        r, v = states_on_orbit(st.a_m, st.ex, st.ey, st.i_rad, st.raan_rad + Od * frac * T_orb,
                               st.u_rad + ud * frac * T_orb, mu,
                               J2 if short_period else 0.0, params.R_earth_m)
        s = sampler.sample(tk, r, v)
        law_state = st.law
        argp = math.atan2(st.ey, st.ex) % (2.0 * math.pi)
        volts = np.full(K, params.voltage_nominal_V)
        if law is not None:
            for k in range(K):
                drift = adot_prev * (tk[k] - st.t_s)
                if law.elements == "osculating":
                    # the law sees the osculating orbit at the point (J2 short-period
                    # terms of states_on_orbit), as the FSW would from r̂, v̂
                    el = orbit.elements_from_state(r[k], v[k], mu)
                    a_k, e_k, w_k, nu_k = el.a_m + drift, el.e, el.argp_rad, el.nu_rad
                else:
                    u_k = (st.u_rad + ud * frac[k] * T_orb) % (2.0 * math.pi)
                    a_k, e_k, w_k, nu_k = st.a_m + drift, e, argp, u_k - argp
                law_state, cmd = voltage_step(law_state, a_k, e_k, w_k, nu_k,
                                              a_target_m, e_target, dt / K, law)  # (57)
                volts[k] = cmd.voltage_V
        pf = vnb_forces(s, params, aero, volts, thruster_on, sampler.corotating)
        adot, exd, eyd, idot, Odot = gauss_rates(st, s, pf.f_ECI_mps2, mu)
        dt0 = dt
        if abs(adot) * dt > max_da_per_step_m:
            dt = max_da_per_step_m / abs(adot)
        row = {
            "t_s": st.t_s,
            "a_km": st.a_m * 1e-3,
            "alt_mean_km": float(s.alt_km.mean()),
            "alt_km": float(s.alt_km[0]),
            "e": e,
            "e_err": e - e_target,
            "i_deg": math.degrees(st.i_rad),
            "raan_deg": math.degrees(st.raan_rad) % 360.0,
            "rho_kgm3": float(s.rho_kgm3.mean()),
            "n_O_m3": float(s.n_m3[:, 0].mean()),
            "n_N2_m3": float(s.n_m3[:, 1].mean()),
            "n_O2_m3": float(s.n_m3[:, 2].mean()),
            "drag_N": float(pf.drag_N.mean()),
            "voltage_V": float(pf.voltage_V.mean()),
            "mdot_ugs": float(pf.mdot_thr_kgps.mean()) * 1e9,
            "thrust_N": float(pf.thrust_N.mean()),
            "power_abep_W": float(pf.power_abep_W.mean()),
            "power_sa_W": float(pf.power_sa_W.mean()),
            "adot_mps": adot,
        }
        rows.append(row)
        if stop_alt_km > 0 and row["alt_mean_km"] < stop_alt_km:
            reason = "reentry"
            break
        impulse += row["thrust_N"] * dt
        # slow variables: Euler over the step; J2 drifts exact
        cw, sw_ = math.cos(wd * dt), math.sin(wd * dt)
        ex = cw * st.ex - sw_ * st.ey + exd * dt
        ey = sw_ * st.ex + cw * st.ey + eyd * dt
        st.a_m += adot * dt
        st.ex, st.ey = ex, ey
        st.i_rad += idot * dt
        st.raan_rad = (st.raan_rad + (Od + Odot) * dt) % (2.0 * math.pi)
        st.u_rad = (st.u_rad + ud * dt) % (2.0 * math.pi)
        if law is not None:
            # the point calls advanced the integral over dt0; rescale if the step shrank
            di = law_state.integral_ms - st.law.integral_ms
            st.law = OrbitLawState(st.law.integral_ms + di * dt / dt0)
        st.t_s += dt
        adot_prev = adot
        nstep += 1
        if progress is not None:
            progress(st.t_s)
        if st.a_m < params.R_earth_m + 80e3:
            reason = "reentry"
            break
    return AveragedResult(rows, st, reason, nstep, impulse, snapshot)


def utc_at(epoch_utc: datetime, t_s: float) -> datetime:
    """UTC calendar time ``t_s`` after the epoch (no leap-second handling; for labels)."""
    return epoch_utc + timedelta(seconds=t_s)


def result_summary_s4(rows: list[dict[str, Any]], a_target_m: float, tol_m: float = 1000.0
                      ) -> dict[str, Any]:
    """S4 figures of one case: min/max/mean of voltage, mass flow, power; time to target."""
    out: dict[str, Any] = {}
    for key in ("voltage_V", "mdot_ugs", "power_abep_W", "power_sa_W", "thrust_N", "drag_N"):
        vals = np.array([r[key] for r in rows])
        out[key] = {"min": float(vals.min()), "max": float(vals.max()),
                    "mean": float(vals.mean())}
    a = np.array([r["a_km"] for r in rows]) * 1e3
    t = np.array([r["t_s"] for r in rows])
    hit = np.nonzero(np.abs(a - a_target_m) <= tol_m)[0]
    out["time_to_target_days"] = float(t[hit[0]] / 86400.0) if hit.size else None
    if hit.size:
        after = a[hit[0]:] - a_target_m
        out["max_abs_a_err_after_target_m"] = float(np.max(np.abs(after)))
    out["final_a_km"] = float(a[-1] * 1e-3)
    return out
