"""Table builder and interpolator: grid nodes, random angles, wrap-around, poles, (38)-(39)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sim_server.aero import (
    AeroTable,
    FlowState,
    Panels,
    TableError,
    angle_grid,
    build_table,
    direct_coefficients,
    load_geometry,
    mesh_geometry,
)
from sim_server.aero.layouts import LAYOUTS
from sim_server.aero.sentman import wind_unit_vector
from sim_server.aero.table import default_table_path


@pytest.fixture(scope="module")
def flow() -> FlowState:
    return FlowState.from_msis()


@pytest.fixture(scope="module")
def panels() -> Panels:
    return mesh_geometry(load_geometry(), 0.04)


@pytest.fixture(scope="module")
def tables(panels: Panels, flow: FlowState) -> dict[float, AeroTable]:
    return {r: build_table(panels, flow, r) for r in (10.0, 5.0)}


def test_grid_and_resolution_checks() -> None:
    a, b = angle_grid(5.0)
    assert a[0] == -180 and a[-1] == 180 and len(a) == 73
    assert b[0] == -90 and b[-1] == 90 and len(b) == 37
    with pytest.raises(TableError, match="divide 180"):
        angle_grid(7.0)
    with pytest.raises(TableError, match="resolution_deg"):
        angle_grid(-1.0)


def test_nodes_equal_direct_evaluation(
    tables: dict[float, AeroTable], panels: Panels, flow: FlowState
) -> None:
    t = tables[10.0]
    for i, j in ((0, 4), (5, 9), (20, 13), (36, 1), (17, 17)):
        a, b = math.radians(t.alpha_deg[i]), math.radians(t.beta_deg[j])
        C_F, C_tau = t.coefficients(a, b)
        d_F, d_tau = direct_coefficients(panels, a, b, flow)
        np.testing.assert_allclose(C_F, d_F, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(C_tau, d_tau, rtol=1e-12, atol=1e-14)


def test_random_angles_error_bounded_by_grid(
    tables: dict[float, AeroTable], panels: Panels, flow: FlowState
) -> None:
    """Bilinear error bound from the table's second differences Δ², and convergence.

    Smooth f: |e| ≤ h²/8 (|f_αα| + |f_ββ|) ≈ (Δ²_α + Δ²_β)/8. Shadow edges make f
    piecewise smooth; a slope jump Δs inside a cell gives |e| ≤ h Δs/4 while the
    adjacent second difference is ≥ h Δs/2, so (Δ²_α + Δ²_β)/2 bounds both cases.
    """
    rng = np.random.default_rng(11)
    alpha = rng.uniform(-math.pi, math.pi, 60)
    beta = np.arcsin(rng.uniform(-1, 1, 60))
    direct = np.array([np.concatenate(direct_coefficients(panels, a, b, flow))
                       for a, b in zip(alpha, beta, strict=True)])
    rms = {}
    for res, t_cubic in tables.items():
        d2a = np.abs(np.diff(t_cubic.data, 2, axis=0)).max(axis=(0, 1))
        d2b = np.abs(np.diff(t_cubic.data, 2, axis=1)).max(axis=(0, 1))
        bound = (d2a + d2b) / 2.0
        for method in ("linear", "cubic"):
            t = t_cubic.with_method(method)
            F, tau = t.coefficients_batch(alpha, beta)
            err = np.abs(np.hstack([F, tau]) - direct)
            assert np.all(err <= bound), (method, res, err.max(axis=0), bound)
            rms[method, res] = float(np.sqrt(np.mean(err ** 2)))
    # Shadow edges make the maps piecewise smooth (with small steps where a panel row
    # enters the shadow): bilinear converges at first order (ratio 0.5), the steps add a
    # part that does not converge (measured 0.58 with wings_up, 0.65 with the symmetric
    # default, where the nadir wing adds shadow edges on the body's -z face).
    assert rms["linear", 5.0] < 0.7 * rms["linear", 10.0], rms
    assert rms["cubic", 5.0] < rms["cubic", 10.0], rms


def test_unshadowed_tables_converge_at_second_order(panels: Panels, flow: FlowState) -> None:
    """Without shadowing the coefficients are smooth: halving h cuts the error ~4x."""
    rng = np.random.default_rng(5)
    alpha = rng.uniform(-math.pi, math.pi, 40)
    beta = np.arcsin(rng.uniform(-0.95, 0.95, 40))
    direct = np.array([np.concatenate(direct_coefficients(panels, a, b, flow, shadow=False))
                       for a, b in zip(alpha, beta, strict=True)])
    rms = []
    for res in (10.0, 5.0):
        t = build_table(panels, flow, res, shadow=False).with_method("linear")
        F, tau = t.coefficients_batch(alpha, beta)
        rms.append(float(np.sqrt(np.mean((np.hstack([F, tau]) - direct) ** 2))))
    assert rms[1] < 0.35 * rms[0], rms


def test_wrap_around_and_poles(tables: dict[float, AeroTable]) -> None:
    t = tables[10.0]
    for a in (-3.0, 0.4, 3.1):
        c0 = np.concatenate(t.coefficients(a, 0.3))
        for k in (-2, -1, 1, 3):
            np.testing.assert_allclose(np.concatenate(t.coefficients(a + 2 * math.pi * k, 0.3)),
                                       c0, rtol=1e-12, atol=1e-12)
    # continuous across α = ±180°
    c_p = np.concatenate(t.coefficients(math.pi - 1e-9, 0.2))
    c_m = np.concatenate(t.coefficients(-math.pi + 1e-9, 0.2))
    np.testing.assert_allclose(c_p, c_m, atol=1e-6 * np.abs(c_p).max())
    # at a pole every α is the same flow direction
    for pole in (math.pi / 2, -math.pi / 2):
        ref = np.concatenate(t.coefficients(0.0, pole))
        for a in np.linspace(-math.pi, math.pi, 13):
            np.testing.assert_allclose(np.concatenate(t.coefficients(a, pole)), ref,
                                       rtol=1e-12, atol=1e-14)
        near = np.concatenate(t.coefficients(1.234, pole - math.copysign(1e-7, pole)))
        np.testing.assert_allclose(near, ref, atol=1e-5 * np.abs(ref).max())
    with pytest.raises(TableError, match="beta"):
        t.coefficients(0.0, 2.0)


def test_force_torque_implements_38_39(tables: dict[float, AeroTable]) -> None:
    t = tables[10.0]
    rng = np.random.default_rng(3)
    for _ in range(20):
        u = rng.normal(size=3) * 4000.0
        rho = 10 ** rng.uniform(-12, -10)
        dr = rng.normal(size=3) * 0.02
        F, tau = t.force_torque(u, rho, dr)
        speed = float(np.linalg.norm(u))
        a, b = math.atan2(u[2], u[0]), math.asin(u[1] / speed)
        C_F, C_tau = t.coefficients(a, b)
        q = 0.5 * rho * speed ** 2 * t.A_ref_m2
        np.testing.assert_allclose(F, q * C_F, rtol=1e-12)
        # torque about the CoG at Δr_CoG from the geometric centre
        np.testing.assert_allclose(tau, q * t.L_ref_m * C_tau - np.cross(dr, F), rtol=1e-10,
                                   atol=1e-25)
        paper = AeroTable(t.alpha_deg, t.beta_deg, t.data, t.A_ref_m2, t.L_ref_m,
                          printed_eq39_sign=True)
        _, tau_p = paper.force_torque(u, rho, dr)
        np.testing.assert_allclose(tau_p, q * t.L_ref_m * C_tau + np.cross(dr, F),
                                   rtol=1e-10, atol=1e-25)
    # drag opposes the motion at α = β = 0
    F, _ = t.force_torque(np.array([7750.0, 0, 0]), 5e-11, np.zeros(3))
    assert F[0] < 0
    z = t.force_torque(np.zeros(3), 5e-11, np.zeros(3))
    assert not np.any(z[0]) and not np.any(z[1])
    with pytest.raises(ValueError, match="rho_kgm3"):
        t.force_torque(np.array([7750.0, 0, 0]), -1.0, np.zeros(3))
    with pytest.raises(ValueError, match="u_rel_B_mps"):
        t.force_torque(np.array([np.nan, 0, 0]), 1e-11, np.zeros(3))
    with pytest.raises(TableError, match="shape"):
        t.force_torque(np.zeros(2), 1e-11, np.zeros(3))


def test_save_load_round_trip(tmp_path: Path, tables: dict[float, AeroTable]) -> None:
    t = tables[10.0]
    path = t.save(tmp_path / "t.npz")
    back = AeroTable.load(path)
    assert np.array_equal(back.data, t.data)
    assert back.meta["flow"]["species"][0] == "O"
    assert back.meta["resolution_deg"] == 10.0
    assert back.meta["flow"]["epoch_utc"].startswith("2015-01-19T00:00")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(TableError, match="cannot read"):
        AeroTable.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(TableError, match="missing"):
        AeroTable.load(tmp_path / "other.npz")


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_packaged_table_matches_its_recorded_inputs(layout: str) -> None:
    """Each shipped table was built from its layout's packaged geometry and the reference
    state (rebuild with ``vleo-hil aero build --layout NAME`` after editing the file)."""
    assert default_table_path(layout).exists()
    t = AeroTable.load(layout=layout)
    m = t.meta
    assert m["resolution_deg"] == 5.0 and m["shadow"] is True
    assert m["flow"]["alpha_W"] == 0.9 and m["flow"]["T_W_K"] == 300.0
    assert float(m["flow"]["altitude_km"]) == 250.0 and m["flow"]["speed_mps"] == 7750.0
    flow = FlowState.from_msis()
    assert m["flow"]["temperature_K"] == pytest.approx(flow.temperature_K, rel=1e-12)
    g = load_geometry(layout=layout)
    assert m["geometry"]["toml"] == g.source_text
    panels = mesh_geometry(g, m["geometry"]["panel_size_m"])
    assert panels.n_panels == m["n_panels"]
    for a_deg, b_deg in ((0.0, 0.0), (35.0, 20.0), (-120.0, -45.0)):
        a, b = math.radians(a_deg), math.radians(b_deg)
        np.testing.assert_allclose(np.concatenate(t.coefficients(a, b)),
                                   np.concatenate(direct_coefficients(panels, a, b, flow)),
                                   rtol=1e-10, atol=1e-12)


def test_wind_vector_of_grid_matches_table_axes(tables: dict[float, AeroTable]) -> None:
    """Drag is along −û: C_F · û < 0 everywhere on the grid."""
    t = tables[10.0]
    for i in range(0, len(t.alpha_deg), 3):
        for j in range(1, len(t.beta_deg) - 1, 3):
            u = wind_unit_vector(math.radians(t.alpha_deg[i]), math.radians(t.beta_deg[j]))
            assert float(t.data[i, j, :3] @ u) < 0.0


def test_cubic_interpolation_exact_at_nodes_smooth_and_more_accurate(
    panels: Panels, flow: FlowState
) -> None:
    """Catmull-Rom: nodes exact, C1 across cell edges and poles, 3rd-order on smooth data."""
    rng = np.random.default_rng(9)
    alpha = rng.uniform(-math.pi, math.pi, 40)
    beta = np.arcsin(rng.uniform(-0.98, 0.98, 40))
    direct = np.array([np.concatenate(direct_coefficients(panels, a, b, flow, shadow=False))
                       for a, b in zip(alpha, beta, strict=True)])
    rms: dict[tuple[str, float], float] = {}
    for res in (10.0, 5.0):
        cub = build_table(panels, flow, res, shadow=False)
        assert cub.method == "cubic"  # the default
        lin = cub.with_method("linear")
        for name, t in (("linear", lin), ("cubic", cub)):
            F, tau = t.coefficients_batch(alpha, beta)
            rms[name, res] = float(np.sqrt(np.mean((np.hstack([F, tau]) - direct) ** 2)))
    assert rms["cubic", 5.0] < 0.2 * rms["cubic", 10.0], rms
    assert rms["cubic", 5.0] < 0.3 * rms["linear", 5.0], rms

    # nodes exact; slopes continuous across a cell edge (bilinear has a kink there)
    i, j = 7, 5
    a_n, b_n = math.radians(cub.alpha_deg[i]), math.radians(cub.beta_deg[j])
    np.testing.assert_allclose(np.concatenate(cub.coefficients(a_n, b_n)), cub.data[i, j],
                               rtol=1e-13, atol=1e-14)
    eps = 1e-6

    def slopes(t: AeroTable) -> tuple[np.ndarray, np.ndarray]:
        f0 = np.concatenate(t.coefficients(a_n, b_n + 0.3 * math.radians(5.0)))
        fl = np.concatenate(t.coefficients(a_n - eps, b_n + 0.3 * math.radians(5.0)))
        fr = np.concatenate(t.coefficients(a_n + eps, b_n + 0.3 * math.radians(5.0)))
        return (f0 - fl) / eps, (fr - f0) / eps

    left, right = slopes(cub)
    scale = np.abs(left).max()
    assert np.abs(left - right).max() < 1e-4 * scale
    left, right = slopes(lin)
    assert np.abs(left - right).max() > 1e-3 * scale

    # across the pole: the stencil continues to α + 180°, so the value is continuous
    for pole in (math.pi / 2, -math.pi / 2):
        at = np.concatenate(cub.coefficients(0.8, pole))
        for a in (-2.0, 0.8, 2.9):
            near = np.concatenate(cub.coefficients(a, pole - math.copysign(1e-6, pole)))
            np.testing.assert_allclose(near, at, atol=1e-4 * np.abs(at).max())
    with pytest.raises(TableError, match="method"):
        AeroTable(lin.alpha_deg, lin.beta_deg, lin.data, 0.03, 0.2, method="spline")
