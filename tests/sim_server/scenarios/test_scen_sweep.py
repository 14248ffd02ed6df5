"""Dask sweeps and Monte Carlo on one LocalCluster (127.0.0.1, 2 worker processes),
passed by address as ``--scheduler`` would be."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path

import pytest

from sim_server.scenarios import load_scenario, run_scenario
from sim_server.scenarios.sweep import dask_client, run_grid, run_montecarlo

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
