"""Orbit-averaged campaign engine against closed forms and the finer Cowell reference."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
import pytest

from fsw.control.orbit_law import OrbitLawParams
from sim_server.aero import AeroTable
from sim_server.params import SpacecraftParams
from testbed.scenarios.cowell import mean_elements, osculating_from_mean, propagate_cowell
from testbed.scenarios.orbit_avg import (
    MeanState,
    OrbitSampler,
    gauss_rates,
    j2_secular_rates,
    propagate_averaged,
    states_on_orbit,
)
from vleo_hil.gnc import orbit

EPOCH = datetime(2012, 4, 18, tzinfo=UTC)
I_RAD = math.radians(96.5)
RAAN = math.radians(296.4)
P = SpacecraftParams()


def test_sun_synchronous_node_rate() -> None:
    # docs/model.md section 9: i = 96.5 deg makes the ~250 km orbit sun-synchronous: the node
    # must turn 360 deg per tropical year (1.991e-7 rad/s) to within 1 %
    Od, _, _ = j2_secular_rates(6_621_000.0, 0.0, I_RAD, P.mu_m3ps2, P.J2, P.R_earth_m)
    assert Od == pytest.approx(2 * math.pi / (365.2422 * 86400), rel=0.01)


def test_states_on_orbit_match_keplerian_elements() -> None:
    u = np.array([0.0, 1.0, 2.5, 4.0])
    raan = np.full(4, RAAN)
    ex, ey = 1e-3, -5e-4
    r, v = states_on_orbit(6.7e6, ex, ey, I_RAD, raan, u, P.mu_m3ps2)
    e, w = math.hypot(ex, ey), math.atan2(ey, ex)
    for k in range(4):
        el = orbit.OrbitalElements(6.7e6, e, I_RAD, RAAN, w % (2 * math.pi),
                                   (u[k] - w) % (2 * math.pi), u[k])
        r_ref, v_ref = orbit.state_from_elements(el, P.mu_m3ps2)
        np.testing.assert_allclose(r[k], r_ref, atol=1e-6)
        np.testing.assert_allclose(v[k], v_ref, atol=1e-9)


def test_short_period_terms_invert_the_mean_element_formulas() -> None:
    u = np.linspace(0.0, 2 * math.pi, 7)[:-1]
    r, v = states_on_orbit(6_621_000.0, 0.0, 0.0, I_RAD, np.full(6, RAAN), u, P.mu_m3ps2,
                           P.J2, P.R_earth_m)
    for k in range(6):
        a, e, _, _ = mean_elements(r[k], v[k], P.mu_m3ps2)
        assert abs(a - 6_621_000.0) < 30.0  # first-order: J2² a ~ 10 m
        assert e < 5e-5


def test_gauss_rate_of_constant_tangential_acceleration() -> None:
    # circular orbit, constant along-track f: da/dt = 2 f / n, de/dt averages to 0
    a = 6.7e6
    K = 36
    u = (np.arange(K) + 0.5) / K * 2 * math.pi
    r, v = states_on_orbit(a, 0.0, 0.0, I_RAD, np.full(K, RAAN), u, P.mu_m3ps2)
    f0 = 1e-5
    f = f0 * v / np.linalg.norm(v, axis=1)[:, None]
    st = MeanState(0.0, a, 0.0, 0.0, I_RAD, RAAN, 0.0)

    class S:
        r_ECI_m = r
        v_ECI_mps = v

    adot, exd, eyd, idot, _ = gauss_rates(st, S, f, P.mu_m3ps2)  # type: ignore[arg-type]
    n = math.sqrt(P.mu_m3ps2 / a**3)
    assert adot == pytest.approx(2 * f0 / n, rel=1e-12)
    assert abs(exd) < 1e-15 and abs(eyd) < 1e-15 and abs(idot) < 1e-15


@pytest.fixture(scope="module")
def aero() -> AeroTable:
    return AeroTable.load()


@pytest.mark.parametrize("controlled", [False, True])
def test_averaged_matches_cowell_over_6h(aero: AeroTable, controlled: bool) -> None:
    """Mean-a change over 6 h agrees with the Cowell reference (full EGM2008, MSIS at
    every 10 s step) within 5 % of the change and 30 m (docs/scenarios.md)."""
    dur = 6 * 3600.0
    law = OrbitLawParams() if controlled else None
    tgt = 6_631_000.0
    st = MeanState(0.0, 6_621_000.0, 0.0, 0.0, I_RAD, RAAN, 0.0)
    res = propagate_averaged(st, dur, P, OrbitSampler(EPOCH), aero, law, tgt, 0.0,
                             controlled)
    r0, v0 = osculating_from_mean(6_621_000.0, 0.0, 0.0, I_RAD, RAAN, 0.0, P.mu_m3ps2)
    rows = propagate_cowell(r0, v0, EPOCH, dur, P, aero, law, tgt, 0.0, controlled,
                            dt_s=10.0, output_dt_s=10.0)
    t = np.array([r["t_s"] for r in rows])
    a = np.array([r["a_km"] for r in rows]) * 1e3
    T = res.rows[1]["t_s"]
    first = a[t < T].mean()  # orbit average removes the residual periodic terms
    last = a[t >= t[-1] - T].mean()
    da_ref = last - first
    ta = np.array([r["t_s"] for r in res.rows])
    aa = np.array([r["a_km"] for r in res.rows]) * 1e3
    # averaged a at the mid-times of the two reference windows
    da_avg = np.interp(t[-1] - T / 2, ta + 0, aa) - np.interp(T / 2, ta, aa)
    assert da_ref < 0
    assert abs(da_avg - da_ref) < max(0.05 * abs(da_ref), 30.0), (da_avg, da_ref)


def test_decay_is_monotonic_and_faster_lower(aero: AeroTable) -> None:
    st = MeanState(0.0, 6_571_000.0, 0.0, 0.0, I_RAD, RAAN, 0.0)
    res = propagate_averaged(st, 4 * 86400.0, P, OrbitSampler(EPOCH), aero, None, 0.0, 0.0,
                             False)
    alt = np.array([r["alt_mean_km"] for r in res.rows])
    rate = np.array([r["adot_mps"] for r in res.rows])
    assert np.all(np.diff(alt) < 0)
    # decay rate grows as the orbit drops: compare the first and last days
    n = len(rate) // 4
    assert rate[-n:].mean() < 1.2 * rate[:n].mean() < 0


def test_vacuum_keeps_the_mean_elements(aero: AeroTable) -> None:
    sampler = OrbitSampler(EPOCH)
    sampler.sample = _vacuum(sampler.sample)  # type: ignore[method-assign]
    st = MeanState(0.0, 6_621_000.0, 0.0, 0.0, I_RAD, RAAN, 0.0)
    res = propagate_averaged(st, 86400.0, P, sampler, aero, None, 0.0, 0.0, False)
    assert res.final.a_m == pytest.approx(6_621_000.0, abs=1e-6)
    Od, _, _ = j2_secular_rates(6_621_000.0, 0.0, I_RAD, P.mu_m3ps2, P.J2, P.R_earth_m)
    assert (res.final.raan_rad - RAAN) == pytest.approx(Od * res.final.t_s, rel=1e-9)


def _vacuum(fn):
    import dataclasses

    def wrapped(t, r, v):
        s = fn(t, r, v)
        return dataclasses.replace(s, n_m3=s.n_m3 * 0.0, rho_kgm3=s.rho_kgm3 * 0.0)

    return wrapped


@pytest.mark.parametrize("dissociation", [False, True])
def test_vectorised_forces_match_abep_and_aero_per_point(aero: AeroTable,
                                                         dissociation: bool) -> None:
    from sim_server.dynamics import abep
    from sim_server.environment.atmosphere import SPECIES_MASS_kg
    from testbed.scenarios.orbit_avg import vnb_dcm, vnb_forces
    from vleo_hil.gnc.frames import OMEGA_EARTH_radps

    p = P.replace(dissociation=dissociation, dr_cog_B_m=(0.0, 0.02, 0.0))
    K = 8
    u = (np.arange(K) + 0.5) / K * 2 * math.pi
    r, v = states_on_orbit(6_621_000.0, 0.0, 0.0, I_RAD, np.full(K, RAAN), u, P.mu_m3ps2)
    s = OrbitSampler(EPOCH).sample(np.linspace(0, 5000, K), r, v)
    volts = np.linspace(1000.0, 3000.0, K)
    pf = vnb_forces(s, p, aero, volts, True)
    w = np.array([0.0, 0.0, OMEGA_EARTH_radps])
    for k in range(K):
        C = vnb_dcm(r[k], v[k])
        u_B = C @ (v[k] - np.cross(w, r[k]))
        ref = abep.abep_performance(u_B, s.n_m3[k], SPECIES_MASS_kg, volts[k], p)
        F, _ = aero.force_torque(u_B, float(s.rho_kgm3[k]), np.asarray(p.dr_cog_B_m))
        assert pf.thrust_N[k] == pytest.approx(ref.thrust_B_N[0], rel=1e-12)
        assert pf.power_abep_W[k] == pytest.approx(ref.power_W, rel=1e-12)
        assert pf.mdot_thr_kgps[k] == pytest.approx(ref.mdot_thr_kgps, rel=1e-12)
        f_ref = C.T @ (F + ref.thrust_B_N) / p.mass_kg
        np.testing.assert_allclose(pf.f_ECI_mps2[k], f_ref, rtol=1e-12, atol=1e-20)
