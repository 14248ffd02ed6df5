"""Each scenario end to end in a shortened form: documented columns, finite values,
summary figures, and the physical sanity checks."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from testbed.scenarios import load_scenario, run_scenario
from testbed.scenarios.cli import main
from testbed.scenarios.results import COLUMNS


def _read(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open() as fh:
        r = csv.DictReader(fh)
        rows = list(r)
        return list(r.fieldnames or []), rows


def _check_outputs(out: Path, sid: str, name: str) -> list[dict[str, str]]:
    cols, rows = _read(out / name)
    assert cols[: len(COLUMNS[sid])] == list(COLUMNS[sid])
    assert rows
    for c in COLUMNS[sid]:
        vals = [r[c] for r in rows]
        if c in ("settling_time_s", "pointing_rms_deg"):
            continue
        assert all(math.isfinite(float(v)) for v in vals), c
    s = json.loads((out / "summary.json").read_text())
    for key in ("inputs", "software_version", "seed", "wall_time_s", "results"):
        assert key in s
    assert s["figures"] and all((out / f).stat().st_size > 1000 for f in s["figures"])
    return rows


def test_s1_short(tmp_path: Path) -> None:
    cfg = load_scenario("S1", {"scenario.duration_s": 240.0})
    s = run_scenario(cfg, tmp_path, progress=False)
    rows = _check_outputs(tmp_path, "S1", "timeseries.csv")
    assert float(rows[0]["q_err_deg"]) > 90.0  # starts ECI-aligned, far from VNB
    # acquisition: below 5 deg after 4 min with the tuned preset (ζ = 0.7)
    assert float(rows[-1]["q_err_deg"]) < 5.0
    assert "settling_time_s" in s["results"] and "pointing_rms_deg" in s["results"]


def test_s2_one_point_short(tmp_path: Path) -> None:
    cfg = load_scenario("S2", {"scenario.duration_s": 60.0, "sweep.alt_km": [250.0],
                               "sweep.cog_y_m": [0.0, 0.03]})
    run_scenario(cfg, tmp_path, progress=False)
    rows = _check_outputs(tmp_path, "S2", "grid.csv")
    assert len(rows) == 2
    # the CoG offset adds the aero and thrust moment arms: larger disturbance torque
    d = [float(r["mean_disturbance_torque_Nm"]) for r in rows]
    assert d[1] > d[0]


def test_s3_two_days_via_cli(tmp_path: Path) -> None:
    assert main(["run", "S3", "--out", str(tmp_path), "--duration", "172800",
                 "--quiet"]) == 0
    rows = _check_outputs(tmp_path, "S3", "timeseries.csv")
    alt = np.array([float(r["alt_mean_km"]) for r in rows])
    assert np.all(np.diff(alt) < 0)


def test_cli_bad_override_exit_code(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                    ) -> None:
    assert main(["run", "S3", "--out", str(tmp_path), "--set", "spacecraft.eta=1"]) == 2
    assert "spacecraft.eta" in capsys.readouterr().err


def test_s4_two_days_holds_and_balances_impulse(tmp_path: Path) -> None:
    cfg = load_scenario("S4", {"scenario.duration_s": 2 * 86400.0,
                               "control.delta_a_target_m": 0.0})
    s = run_scenario(cfg, tmp_path, progress=False)
    rows = _check_outputs(tmp_path, "S4", "timeseries.csv")
    for diss in ("0", "1"):
        sub = [r for r in rows if r["dissociation"] == diss]
        a = np.array([float(r["a_km"]) for r in sub]) * 1e3
        # target a0 reached at t = 0: held within 1 km
        assert np.max(np.abs(a - 6_621_000.0)) < 1000.0
        # momentum balance on a circular orbit: ∫(T − D) dt = M n Δa / 2
        t = np.array([float(r["t_s"]) for r in sub])
        net = np.array([float(r["thrust_N"]) - float(r["drag_N"]) for r in sub])
        lhs = float(np.sum(net[:-1] * np.diff(t)))
        n = math.sqrt(3.986004415e14 / 6_621_000.0**3)
        rhs = 14.0 * n * (a[-1] - a[0]) / 2.0
        assert lhs == pytest.approx(rhs, rel=0.03)
    r = s["results"]
    # full dissociation: lighter exhaust, higher u_e at the same voltage -> more thrust
    assert r["dissociation"]["thrust_N"]["mean"] > r["no_dissociation"]["thrust_N"]["mean"]


def test_s5_small_grid(tmp_path: Path) -> None:
    cfg = load_scenario("S5", {"sweep.alt_km": [200.0, 250.0, 300.0], "sweep.epochs": 3,
                               "sweep.eta_prod": [0.05, 0.1], "sweep.eta_c": [0.3],
                               "sweep.r_itk": [100.0]})
    s = run_scenario(cfg, tmp_path, progress=False)
    rows = _check_outputs(tmp_path, "S5", "grid.csv")
    sel = [r for r in rows if r["eta_prod"] == "0.1"]
    P = [float(r["power_abep_W"]) for r in sel]
    V = [float(r["voltage_nodiss_V"]) for r in sel]
    D = [float(r["drag_N"]) for r in sel]
    assert P[0] > P[1] > P[2]  # power decreases with altitude
    assert V[0] > V[1] > V[2]  # so does the voltage (lighter, slower flow higher up)
    imp = s["results"]["total_impulse_Ns"]
    # total impulse scales with the drag (5 years at constant altitude)
    ratio = np.array([imp["200km"], imp["250km"], imp["300km"]]) / np.array(D)
    np.testing.assert_allclose(ratio, 5 * 365.25 * 86400.0, rtol=1e-9)
    # P ∝ 1/(η_c η_T)
    p05 = [float(r["power_abep_W"]) for r in rows if r["eta_prod"] == "0.05"]
    np.testing.assert_allclose(np.array(p05) / np.array(P), 2.0, rtol=1e-12)


@pytest.mark.slow
def test_s4_full_three_years_holds_target(tmp_path: Path) -> None:
    """Full-length S4 (one case, ~1 min): with k_a = 1e-4 V/(m s) (ζ ≈ 0.8 of the
    averaged loop, docs/scenarios.md) the mean a stays within 1 km once reached; with
    the paper's k_a = 1e-5 the loop is lightly damped (ζ ≈ 0.08) and overshoots."""
    cfg = load_scenario("S4", {"scenario.dissociation_cases": [False],
                               "control.k_a": 1e-4})
    s = run_scenario(cfg, tmp_path, progress=False)
    r = s["results"]["no_dissociation"]
    assert r["time_to_target_days"] is not None
    assert r["max_abs_a_err_after_target_m"] < 1000.0


def test_s3_cowell_method_short(tmp_path: Path) -> None:
    cfg = load_scenario("S3", {"scenario.duration_s": 3 * 3600.0,
                               "campaign.method": "cowell", "scenario.output_dt_s": 60.0})
    s = run_scenario(cfg, tmp_path, progress=False)
    rows = _check_outputs(tmp_path, "S3", "timeseries.csv")
    assert len(rows) == 181
    # the running orbit mean of the geodetic altitude is near the averaged engine's 258 km
    assert 250.0 < float(rows[-1]["alt_mean_km"]) < 262.0
    assert s["results"]["alt_mean_end_km"] < s["results"]["alt_mean_start_km"] + 10.0


def test_attitude_scenarios_refuse_ideal_attitude(tmp_path: Path) -> None:
    from testbed.scenarios import ScenarioError

    cfg = load_scenario("S1", {"campaign.attitude": "ideal_vnb"})
    with pytest.raises(ScenarioError, match=r"campaign\.attitude"):
        run_scenario(cfg, tmp_path, progress=False)
