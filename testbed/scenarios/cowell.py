"""Finer campaign reference, attitude held ideal in VNB: orbit-only Cowell propagation.

Fixed-step RK4 (step ``dt_s``, default 10 s) of (1)-(2) with the full EGM2008 field at
every stage, plus the aerodynamic force (38) and the thrust (51)-(56) at the VNB
attitude from the full environment (:class:`sim_server.environment.Environment`:
NRLMSISE-00 at every step, co-rotating flow (40)), held over the step. The orbit law
(57) is called at every step with the mean elements of the true state (first-order J2
osculating-to-mean corrections, :mod:`vleo_hil.gnc.orbit`), or with its osculating
elements (``OrbitLawParams.elements``), as the FSW would with ideal navigation. Used to
measure the error of :mod:`.orbit_avg` (docs/scenarios.md) and as
``campaign.method = "cowell"``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from datetime import datetime

import numpy as np
from numpy.typing import NDArray

from fsw.control.orbit_law import OrbitLawParams, OrbitLawState, voltage_step
from sim_server.aero import AeroTable
from sim_server.dynamics import abep
from sim_server.environment import Environment, EnvironmentConfig
from sim_server.environment.spaceweather import ScaledSpaceWeather
from sim_server.params import SpacecraftParams
from vleo_hil.gnc import orbit
from vleo_hil.gnc.frames import OMEGA_EARTH_radps, ecef_to_geodetic

from .orbit_avg import vnb_dcm

FloatArray = NDArray[np.float64]


def osculating_from_mean(a_mean_m: float, ex: float, ey: float, i_rad: float,
                         raan_rad: float, u_rad: float, mu: float
                         ) -> tuple[FloatArray, FloatArray]:
    """ECI state whose first-order J2 mean a and e-vector equal the given ones.

    Fixed-point iteration on the osculating (a, e_x, e_y) at fixed i, Ω, u.
    """
    a, cx, cy = a_mean_m, ex, ey
    r = v = np.zeros(3)
    for _ in range(6):
        e = math.hypot(cx, cy)
        w = math.atan2(cy, cx) if e > 0 else 0.0
        el = orbit.OrbitalElements(a_m=a, e=e, i_rad=i_rad, raan_rad=raan_rad, argp_rad=w,
                                   nu_rad=(u_rad - w) % (2 * math.pi), arglat_rad=u_rad)
        r, v = orbit.state_from_elements(el, mu)
        am = orbit.mean_semi_major_axis(r, v, mu)
        mx, my = orbit.mean_eccentricity_vector(r, v, mu)
        a += a_mean_m - am
        cx += ex - mx
        cy += ey - my
        if cx * cx + cy * cy < 0:  # pragma: no cover
            break
    return r, v


def mean_elements(r: FloatArray, v: FloatArray, mu: float) -> tuple[float, float, float,
                                                                     float]:
    """(a_mean, e_mean, argp_mean, nu_mean) of the state (first-order J2)."""
    el = orbit.elements_from_state(r, v, mu)
    a = orbit.mean_semi_major_axis(r, v, mu, elements=el)
    ex, ey = orbit.mean_eccentricity_vector(r, v, mu, elements=el)
    w = math.atan2(ey, ex) % (2 * math.pi)
    return a, math.hypot(ex, ey), w, (el.arglat_rad - w) % (2 * math.pi)


def propagate_cowell(
    r0: FloatArray, v0: FloatArray, epoch_utc: datetime, duration_s: float,
    params: SpacecraftParams, aero: AeroTable, law: OrbitLawParams | None,
    a_target_m: float, e_target: float, thruster_on: bool, dt_s: float = 10.0,
    output_dt_s: float = 60.0, gravity_kind: str = "egm2008", gravity_degree: int = 120,
    f107_scale: float = 1.0, ap_scale: float = 1.0, corotating: bool = True,
    sun_model: str = "de421", stop_alt_km: float = 0.0,
    progress: Callable[[float], None] | None = None,
    law_state0: OrbitLawState | None = None,
    t0_s: float = 0.0,
) -> list[dict[str, float]]:
    """Rows every ``output_dt_s`` (see the module docstring for the model).

    ``law_state0``: the law's integral at the start (a window handed over by a campaign);
    ``t0_s``: added to the rows' ``t_s`` (``epoch_utc`` is the window's own start).

    ``alt_mean_km`` is the mean geodetic altitude of the output samples of the last
    revolution (a running orbit mean); the run stops when it falls below
    ``stop_alt_km`` (> 0)."""
    env = Environment(EnvironmentConfig(epoch_utc=epoch_utc, duration_s=duration_s,
                                        gravity_kind=gravity_kind,
                                        gravity_degree=gravity_degree,
                                        gravity_order=gravity_degree, corotating=corotating,
                                        sun_model=sun_model))
    if env.atmosphere is not None:
        env.atmosphere.space_weather = ScaledSpaceWeather(
            env.atmosphere.space_weather, f107_scale, ap_scale)
    mu = params.mu_m3ps2
    r, v = np.array(r0, dtype=float), np.array(v0, dtype=float)
    n = round(duration_s / dt_s)
    every = max(1, round(output_dt_s / dt_s))
    w_E = np.array([0.0, 0.0, OMEGA_EARTH_radps])
    st = law_state0 if law_state0 is not None else OrbitLawState()
    dr = np.asarray(params.dr_cog_B_m)
    n_sa = np.asarray(params.n_SA_B)
    rows: list[dict[str, float]] = []
    window: deque[tuple[float, float]] = deque()
    for j in range(n + 1):
        t_ns = round(j * dt_s * 1e9)
        s = env.evaluate(t_ns, r, v)
        a_m, e, w, nu = mean_elements(r, v, mu)
        phi = params.voltage_nominal_V
        if law is not None:
            if law.elements == "osculating":
                el = orbit.elements_from_state(r, v, mu)
                x_law = (el.a_m, el.e, el.argp_rad, el.nu_rad)
            else:
                x_law = (a_m, e, w, nu)
            st, cmd = voltage_step(st, *x_law, a_target_m, e_target, dt_s, law)  # (57)
            phi = cmd.voltage_V
        C = vnb_dcm(r, v)
        v_rel = v - np.cross(w_E, r) if corotating else v
        u_B = C @ v_rel
        F_B, _ = aero.force_torque(u_B, float(s.rho_kgm3), dr)
        perf = abep.abep_performance(u_B, s.n_m3, s.species_mass_kg, phi, params,
                                     enabled=thruster_on)
        f = C.T @ (F_B + perf.thrust_B_N) / params.mass_kg
        if j % every == 0:
            _, _, h = ecef_to_geodetic(s.C_ECI2ECEF @ r)
            d = s.r_sun_ECI_m - r
            n_sun_B = C @ (d / np.linalg.norm(d))
            rows.append({
                "t_s": t0_s + j * dt_s, "a_km": a_m * 1e-3, "alt_km": h * 1e-3, "e": e,
                "e_err": e - e_target, "rho_kgm3": float(s.rho_kgm3),
                "n_O_m3": float(s.n_m3[0]), "n_N2_m3": float(s.n_m3[1]),
                "n_O2_m3": float(s.n_m3[2]), "drag_N": float(-F_B[0]),
                "voltage_V": phi, "mdot_ugs": perf.mdot_thr_kgps * 1e9,
                "thrust_N": float(perf.thrust_B_N[0]), "power_abep_W": perf.power_W,
                "power_sa_W": float(s.eclipse_factor * params.P_max_W
                                    * max(0.0, float(n_sa @ n_sun_B))),
            })
            # orbit-mean geodetic altitude over the last revolution of output samples
            T_orb = 2.0 * math.pi * math.sqrt(a_m**3 / mu)
            window.append((j * dt_s, h * 1e-3))
            while window[0][0] < j * dt_s - T_orb:
                window.popleft()
            rows[-1]["alt_mean_km"] = sum(x for _, x in window) / len(window)
            if progress is not None:
                progress(j * dt_s)
            if (stop_alt_km > 0 and j * dt_s >= T_orb
                    and rows[-1]["alt_mean_km"] < stop_alt_km):
                break
        if j == n:
            break

        def acc(t_ns_: int, rr: FloatArray, f_: FloatArray = f) -> FloatArray:
            return np.asarray(env.gravity_only(t_ns_, rr)) + f_

        h_ns = round(dt_s * 1e9)
        k1r, k1v = v, acc(t_ns, r)
        k2r, k2v = v + 0.5 * dt_s * k1v, acc(t_ns + h_ns // 2, r + 0.5 * dt_s * k1r)
        k3r, k3v = v + 0.5 * dt_s * k2v, acc(t_ns + h_ns // 2, r + 0.5 * dt_s * k2r)
        k4r, k4v = v + dt_s * k3v, acc(t_ns + h_ns, r + dt_s * k3r)
        r = r + dt_s / 6.0 * (k1r + 2 * k2r + 2 * k3r + k4r)
        v = v + dt_s / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return rows
