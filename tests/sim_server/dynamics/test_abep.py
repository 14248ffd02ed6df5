"""ABEP (51)-(56) against hand-computed values and closed-form composition cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_server.dynamics import abep
from sim_server.params import SpacecraftParams

AMU = 1.66053906660e-27
E = 1.602176634e-19
M = np.array([16.0, 28.0, 32.0, 4.0, 40.0, 1.0, 14.0, 16.0]) * AMU


def test_pure_oxygen_hand_values() -> None:
    """n_O = 1e15 m⁻³, u = 7700 m/s along x_B, φ = 1500 V, γ = 0.9, η_c = η_T = 0.33.

    ρ = 1e15 · 16 · 1.6605e-27 = 2.6569e-11 kg/m³
    ṁ_itk = 0.01 · 7700 · ρ = 2.0458e-9 kg/s;  ṁ_thr = 0.33 ṁ_itk = 6.7512e-10 kg/s
    √(2 e φ / m_O) = √(4.8065e-16 / 2.6569e-26) = 1.34502e5 m/s;  u_e = 0.9 × that = 1.21052e5
    T = ṁ_thr u_e = 8.1725e-5 N;  P = ṁ_thr u_e² / (2 · 0.33) = 15.0 W
    """
    n = np.zeros(8)
    n[0] = 1e15
    perf = abep.abep_performance(np.array([7700.0, 0, 0]), n, M, 1500.0, SpacecraftParams())
    assert perf.mdot_itk_kgps == pytest.approx(2.0458e-9, rel=1e-4)
    assert perf.mdot_thr_kgps == pytest.approx(6.7512e-10, rel=1e-4)
    assert perf.u_e_mps == pytest.approx(1.21052e5, rel=1e-4)
    assert perf.thrust_B_N[0] == pytest.approx(8.1725e-5, rel=1e-4)
    assert perf.power_W == pytest.approx(14.99, rel=1e-3)
    assert np.all(perf.torque_B_Nm == 0.0)


def test_dissociation_of_pure_nitrogen_raises_ue_by_sqrt2() -> None:
    n = np.zeros(8)
    n[1] = 3e15
    none = abep.thruster_composition(n, M, False)
    full = abep.thruster_composition(n, M, True)
    assert full[0][6] == 6e15 and full[0][1] == 0.0
    assert float(full[0] @ full[1]) == pytest.approx(float(none[0] @ none[1]), rel=1e-12)
    ue0 = abep.exhaust_velocity_mps(*none, 1000.0, 0.9)
    ue1 = abep.exhaust_velocity_mps(*full, 1000.0, 0.9)
    assert ue1 / ue0 == pytest.approx(math.sqrt(2.0), rel=1e-12)
    assert ue0 == pytest.approx(0.9 * math.sqrt(2 * E * 1000.0 / (28 * AMU)), rel=1e-12)


def test_mixture_number_average_and_power_identity() -> None:
    """u_e is the number average (53); P = η_c ṁ_itk u_e² / (2 η_T) (56)."""
    n = np.array([4e15, 1e15, 0.2e15, 0, 0, 0, 0, 0])
    p = SpacecraftParams(eta_c=0.4, eta_T=0.2)
    perf = abep.abep_performance(np.array([7600.0, 300.0, -200.0]), n, M, 2500.0, p)
    v = [math.sqrt(2 * E * 2500 / (k * AMU)) for k in (16, 28, 32)]
    ue = 0.9 * (4 * v[0] + 1 * v[1] + 0.2 * v[2]) / 5.2
    assert perf.u_e_mps == pytest.approx(ue, rel=1e-12)
    rho = float(n @ M)
    # (51) with α, β of the [fix]: cos α cos β |u| = u_x
    assert perf.mdot_itk_kgps == pytest.approx(0.01 * 7600.0 * rho, rel=1e-12)
    assert perf.power_W == pytest.approx(0.4 * perf.mdot_itk_kgps * ue**2 / 0.4, rel=1e-12)


def test_torque_from_cog_offset_and_flow_from_behind() -> None:
    n = np.zeros(8)
    n[0] = 1e15
    p = SpacecraftParams(dr_cog_B_m=(0.0, 0.02, 0.0))
    perf = abep.abep_performance(np.array([7700.0, 0, 0]), n, M, 1500.0, p)
    # lever arm from the CoG to the geometric centre is −Δr_CoG = (0, −0.02, 0)
    assert perf.torque_B_Nm == pytest.approx([0, 0, 0.02 * perf.thrust_B_N[0]], rel=1e-12)
    printed = abep.abep_performance(np.array([7700.0, 0, 0]), n, M, 1500.0,
                                    p.replace(printed_eq55_sign=True))
    assert printed.torque_B_Nm == pytest.approx(-perf.torque_B_Nm, rel=1e-12)
    back = abep.abep_performance(np.array([-7700.0, 10.0, 0]), n, M, 1500.0, p)
    assert back.mdot_itk_kgps == 0.0 and back.thrust_B_N[0] == 0.0
    off = abep.abep_performance(np.array([7700.0, 0, 0]), n, M, 1500.0, p, enabled=False)
    assert off.thrust_B_N[0] == 0.0 and off.power_W == 0.0 and off.mdot_itk_kgps > 0


def test_envelope_and_bad_input_raise() -> None:
    n = np.ones(8) * 1e14
    with pytest.raises(ValueError, match="envelope"):
        abep.abep_performance(np.array([7700.0, 0, 0]), n, M, 900.0, SpacecraftParams())
    with pytest.raises(ValueError, match="u_rel_B_mps"):
        abep.abep_performance(np.array([7700.0, 0]), n, M, 1500.0, SpacecraftParams())
    with pytest.raises(ValueError, match="negative"):
        abep.mass_density_kgm3(-n, M)


def test_wind_angles_fix() -> None:
    a, b = abep.wind_angles_rad(np.array([1.0, 1.0, 1.0]))
    assert a == pytest.approx(math.pi / 4)
    assert b == pytest.approx(math.asin(1 / math.sqrt(3)))
    a, _ = abep.wind_angles_rad(np.array([-1.0, 0.0, 1.0]))  # beyond 45 deg: defined
    assert a == pytest.approx(3 * math.pi / 4)
