"""`vleo-hil up --scenario`: the supervisor resolves the scenario once and hands each
process resolved values (files and arguments), never the scenario file to parse again."""

from __future__ import annotations

import io
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from testbed.scenarios.config import ScenarioError
from testbed.scenarios.setup import (
    FSW_CONFIG_NAME,
    RESOLVED_NAME,
    SIM_SETUP_NAME,
    load_sim_setup,
    resolve_scenario,
)
from testbed.supervisor import Supervisor, UpOptions
from vleo_hil.harness import load_harness

ROOT = Path(__file__).resolve().parents[2]
SETS = ("scenario.seed=5", "orbit.attitude0=vnb", "control.delta_a_target_m=-1500.0")


def test_processes_get_the_resolved_setup_not_the_scenario(tmp_path: Path) -> None:
    sup = Supervisor(load_harness(), UpOptions(scenario="S1", overrides=SETS,
                                               run_dir=tmp_path), io.StringIO())
    assert sup.scenario == resolve_scenario("S1", SETS)
    assert sup.opt.duration_s == sup.scenario.duration_s
    sim, fsw, ground = (sup._cmd(r) for r in ("sim", "fsw", "ground"))
    for cmd in (sim, fsw, ground):
        assert "--scenario" not in cmd and "--set" not in cmd and "S1" not in cmd
        assert cmd[cmd.index("--epoch-utc") + 1] == "2012-04-18T00:00:00Z"
    assert sim[sim.index("--setup") + 1] == str(tmp_path / SIM_SETUP_NAME)
    assert fsw[fsw.index("--config") + 1] == str(tmp_path / FSW_CONFIG_NAME)
    assert ground[ground.index("--seed") + 1] == "5"
    files = sup.scenario.write(tmp_path)
    assert resolve_scenario(files[RESOLVED_NAME]) == sup.scenario
    run = load_sim_setup(files[SIM_SETUP_NAME])
    assert run.params == sup.scenario.params and run.seed == 5
    assert tuple(run.setup.x0) == sup.scenario.x0
    gnc = tomllib.loads(files[FSW_CONFIG_NAME].read_text())["gnc"]
    assert gnc["a_target_m"] == sup.scenario.a_mean0_m - 1500.0


def test_a_bad_override_fails_in_the_supervisor_naming_the_key(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"control\.k_a"):
        Supervisor(load_harness(), UpOptions(scenario="S1", overrides=("control.k_a=-1",),
                                             run_dir=tmp_path), io.StringIO())


def test_sim_refuses_a_bad_setup_file_naming_the_key(tmp_path: Path) -> None:
    bad = tmp_path / SIM_SETUP_NAME
    text = resolve_scenario("S1").sim_setup_toml()
    bad.write_text(text.replace("noise_scale = 1.0", "noise_scale = -2.0"))
    proc = subprocess.run([sys.executable, "-m", "testbed.cli", "sim", "--lockstep",
                           "--setup", str(bad)], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert "noise_scale" in proc.stderr and "Traceback" not in proc.stderr
