"""`vleo-hil up --scenario`: a scenario's set-up reaches the real processes.

The simulator flies the scenario's initial state, spacecraft and fault schedule; the
flight software gets its on-board configuration (targets, law, epoch) from the file the
supervisor writes, never from the truth.
"""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from testbed.scenarios.cowell import mean_elements
from testbed.scenarios.hil import run_hil
from testbed.scenarios.setup import (
    RESOLVED_NAME,
    SIM_SETUP_NAME,
    load_sim_setup,
    resolve_scenario,
)

ROOT = Path(__file__).resolve().parents[2]


def _channel(db: Path, name: str) -> list[tuple[int, float]]:
    with sqlite3.connect(db) as con:
        return list(con.execute(
            "SELECT s.t_ns, s.value FROM samples s JOIN channels c ON c.id = s.channel_id "
            "WHERE c.name = ? ORDER BY s.t_ns", (name,)))


@pytest.mark.timeout(300)
def test_up_flies_the_scenario_initial_state_and_fsw_targets(tmp_path: Path) -> None:
    sets = ("orbit.attitude0=vnb", "orbit.a_m=6671000.0", "control.delta_a_target_m=-2000.0")
    res = run_hil(8.0, tmp_path, extra_args=("--fidelity", "fast", "--scenario", "S1",
                                             *(a for s in sets for a in ("--set", s))),
                  timeout_s=240)
    assert res.returncode == 0, "\n".join(res.output_tail)
    setup = resolve_scenario("S1", sets)
    x0 = setup.x0
    first = res.truth[0]
    assert first["t_s"] == 0.0
    np.testing.assert_allclose(first["r_ECI_m"], x0[0:3], rtol=0, atol=1e-6)
    np.testing.assert_allclose(first["v_ECI_mps"], x0[3:6], rtol=0, atol=1e-9)
    np.testing.assert_allclose(first["q_ECI2B"], x0[6:10], rtol=0, atol=1e-12)
    # 300 km (mean a of the scenario), not the spine's 250 km
    a_mean = mean_elements(np.asarray(first["r_ECI_m"]), np.asarray(first["v_ECI_mps"]),
                           setup.params.mu_m3ps2)[0]
    assert a_mean == pytest.approx(6_671_000.0, abs=1.0)
    # the FSW flies the configured target: a_mean(x0) - 2 km, downlinked as telemetry
    tgt = _channel(tmp_path / "ground.sqlite", "orbit.a_target_km")
    assert tgt, "no orbit.a_target_km telemetry"
    want_km = setup.gnc_overrides["a_target_m"] / 1e3
    assert tgt[-1][1] == pytest.approx(want_km, abs=1e-6)
    assert res.summary["scenario"] == "S1"
    # resolved once, by the supervisor: the processes read its files, which give back
    # the same set-up (sim --setup, fsw --config)
    assert resolve_scenario(tmp_path / RESOLVED_NAME) == setup
    assert tuple(load_sim_setup(tmp_path / SIM_SETUP_NAME).setup.x0) == setup.x0
    # nominal run: every downlink frame the FSW made is in the archive (docs/no_loss.md)
    assert res.summary["reconcile"] == {"ok": True, "checked": True, "lost": 0}


def test_up_refuses_a_bad_scenario_before_starting_anything(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[[faults]]\nkind = "st_blind"\ntarget = "gyro"\n')
    proc = subprocess.run(
        [sys.executable, "-m", "testbed.cli", "up", "--scenario", str(bad), "--run-dir",
         str(tmp_path / "run"), "--no-console"], capture_output=True, text=True,
        timeout=60, cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert proc.returncode == 2
    assert "faults0: target" in proc.stderr and "star_tracker_1" in proc.stderr
    assert "vleo-hil testbed" not in proc.stdout  # no process was started
    proc = subprocess.run(
        [sys.executable, "-m", "testbed.cli", "up", "--scenario", "S1", "--set",
         "orbit.a_mx=1", "--run-dir", str(tmp_path / "run"), "--no-console"],
        capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2 and "orbit.a_mx" in proc.stderr
