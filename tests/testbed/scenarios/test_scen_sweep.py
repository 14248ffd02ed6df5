"""Dask sweeps and Monte Carlo on one LocalCluster (127.0.0.1, 2 worker processes),
passed by address as ``--scheduler`` would be."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path

import pytest

from testbed.scenarios import load_scenario, run_scenario
from testbed.scenarios.sweep import dask_client, run_grid, run_montecarlo

# Dask LocalCluster worker processes: minutes of start-up on a loaded 2-core machine, and a
# worker lost there stalls Client.gather (seen once in the default suite). Run with -m slow.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    with dask_client(None, n_workers=2) as client:
        yield client.scheduler.address


def test_s5_grid_on_dask_matches_serial(scheduler: str, tmp_path: Path) -> None:
    ov = {"sweep.alt_km": [200.0, 300.0], "sweep.impulse_alt_km": [200.0],
          "sweep.epochs": 2, "sweep.eta_prod": [0.1], "sweep.eta_c": [0.3],
          "sweep.r_itk": [100.0]}
    cfg = load_scenario("S5", ov)
    table = run_grid(cfg, tmp_path / "dask", scheduler=scheduler)
    assert [r["status"] for r in table] == ["ok", "ok"]
    run_scenario(cfg, tmp_path / "serial", progress=False)
    with (tmp_path / "serial" / "grid.csv").open() as fh:
        serial = list(csv.DictReader(fh))
    for d, s in zip(table, serial, strict=True):
        assert d["power_abep_W"] == pytest.approx(float(s["power_abep_W"]), rel=1e-12)
    assert (tmp_path / "dask" / "grid.parquet").exists()


def test_montecarlo_rerun_alone_and_failure_report(scheduler: str, tmp_path: Path) -> None:
    cfg = load_scenario("S3", {"scenario.duration_s": 3 * 3600.0})
    table = run_montecarlo(cfg, tmp_path / "mc", runs=3, master_seed=11,
                           disperse=("seed", "eta", "sw"), scheduler=scheduler)
    assert [r["seed"] for r in table] == [11, 12, 13]
    assert all(r["status"] == "ok" for r in table)
    f107 = {r["disp.environment.f107_scale"] for r in table}
    assert len(f107) == 3  # each case has its own draw
    # one case re-run alone from its seed reproduces the table row
    one = load_scenario("S3", {"scenario.duration_s": 3 * 3600.0, "scenario.seed": 12,
                               "scenario.disperse": "seed,eta,sw"})
    s = run_scenario(one, tmp_path / "alone", progress=False)
    assert s["results"]["alt_mean_end_km"] == table[1]["res.alt_mean_end_km"]
    # a failing case (epoch outside the space-weather file) is reported with its seed
    bad = load_scenario("S3", {"scenario.duration_s": 3600.0,
                               "orbit.epoch_utc": "1950-01-01T00:00:00Z"})
    t2 = run_montecarlo(bad, tmp_path / "bad", runs=1, master_seed=4, disperse=("seed",),
                        scheduler=scheduler)
    assert t2[0]["status"] == "failed" and t2[0]["seed"] == 4
    assert "1950" in t2[0]["error"]  # the error names the offending epoch
    assert "--seed 4" in t2[0]["rerun"]


def test_s2_grid_on_dask_matches_serial_and_writes_the_figure(scheduler: str,
                                                              tmp_path: Path) -> None:
    ov = {"scenario.duration_s": 30.0, "sweep.alt_km": [250.0], "sweep.cog_y_m": [0.0, 0.03],
          "spacecraft.layout": "wings_up"}
    cfg = load_scenario("S2", ov)
    table = run_grid(cfg, tmp_path / "dask", scheduler=scheduler)
    assert [r["status"] for r in table] == ["ok", "ok"]
    run_scenario(cfg, tmp_path / "serial", progress=False)
    with (tmp_path / "serial" / "grid.csv").open() as fh:
        serial = list(csv.DictReader(fh))
    for d, s in zip(table, serial, strict=True):
        assert d["mean_disturbance_torque_Nm"] == pytest.approx(
            float(s["mean_disturbance_torque_Nm"]), rel=1e-12)
    assert (tmp_path / "dask" / "cog_sweep.png").stat().st_size > 10_000
    with (tmp_path / "dask" / "grid_partial.jsonl").open() as fh:
        assert sum(1 for _ in fh) == 2  # every finished point, as it finished


@pytest.mark.parametrize("layout", ["symmetric", "wings_up"])
def test_s2_full_grid_from_the_cli(layout: str, tmp_path: Path) -> None:
    """The paper's Fig. 6 grid (3 altitudes × 4 CoG offsets, 4.5 h each; hours of CPU).
    The premises of the symmetric default: at 250 km without CoG offset the symmetric
    platform holds and wings_up saturates its wheels."""
    from testbed.scenarios.cli import main

    out = tmp_path / layout
    assert main(["sweep", "S2", "--out", str(out), "--set", f"spacecraft.layout={layout}",
                 "--quiet"]) in (0, 1)
    with (out / "grid.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 12 and all(r["status"] == "ok" for r in rows)
    at = {(float(r["alt_km"]), float(r["cog_y_m"])): r for r in rows}
    assert at[(250.0, 0.0)]["wheel_saturation"] == ("1" if layout == "wings_up" else "0")
    assert (out / "cog_sweep.png").stat().st_size > 10_000
