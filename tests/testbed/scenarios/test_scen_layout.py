"""Scenario keys ``spacecraft.layout`` (the named wing layout, campaign and HIL
levels) and ``control.law_elements`` (the orbit law's element source, scenario and FSW
configuration)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from fsw.storage import parse_config
from sim_server.aero import AeroTable
from sim_server.aero.layouts import LAYOUTS
from testbed.scenarios import load_scenario, run_scenario
from testbed.scenarios.config import ScenarioError, layout_of, parse_override
from testbed.scenarios.runner import _attitude_settings
from testbed.scenarios.setup import ScenarioSetup, resolve_scenario
from vleo_hil.harness import DEFAULT_WING_LAYOUT, WING_LAYOUTS, load_harness


def test_layout_key_default_choices_and_errors() -> None:
    cfg = load_scenario("S1")
    assert cfg["spacecraft"]["layout"] == "" and layout_of(cfg) == DEFAULT_WING_LAYOUT
    key, value = parse_override("spacecraft.layout=wings_up")  # as --set passes it
    cfg = load_scenario("S2", {key: value})
    assert layout_of(cfg) == "wings_up"
    assert _attitude_settings(ScenarioSetup.from_config(cfg), True, 6.6e6).layout == "wings_up"
    assert set(WING_LAYOUTS) == set(LAYOUTS)
    with pytest.raises(ScenarioError, match=r"spacecraft\.layout"):
        load_scenario("S1", {"spacecraft.layout": "wings_down"})


def test_law_elements_key_default_and_errors() -> None:
    assert load_scenario("S4")["control"]["law_elements"] == "mean"
    with pytest.raises(ScenarioError, match=r"control\.law_elements"):
        load_scenario("S4", {"control.law_elements": "keplerian"})


@pytest.mark.parametrize("source", ["mean", "osculating"])
def test_law_elements_reach_the_fsw_configuration(source: str) -> None:
    text = resolve_scenario("S4", {"control.law_elements": source}).fsw_config_toml()
    parsed = parse_config(tomllib.loads(text))
    assert parsed.gnc_overrides["orbit_law"].elements == source  # type: ignore[attr-defined]


def test_hil_simulator_harness_takes_the_scenario_layout() -> None:
    harness = load_harness().with_overrides(layout="wings_up")
    # unset: the harness's own layout; set: the scenario's
    assert resolve_scenario("S1").harness_for(harness).layout == "wings_up"
    h = resolve_scenario("S1", ["spacecraft.layout=symmetric", "scenario.seed=7"]
                         ).harness_for(harness)
    assert (h.layout, h.seed) == ("symmetric", 7)


def test_campaign_attitude_flies_the_layout_table(tmp_path: Path) -> None:
    """S1 from VNB for 2 s: the truth's pitch torque is the one of the layout's table
    (independent reference: the table's C_tau at the flown wind angles, scaled by the
    dynamic pressure the run sees, which both layouts share)."""
    tau_y, ratio = {}, {}
    for lay in WING_LAYOUTS:
        cfg = load_scenario("S1", {"scenario.duration_s": 2.0, "orbit.attitude0": "vnb",
                                   "spacecraft.layout": lay})
        run_scenario(cfg, tmp_path / lay, progress=False)
        import csv

        with (tmp_path / lay / "timeseries.csv").open() as fh:
            rows = list(csv.DictReader(fh))
        r0 = rows[0]
        tau_y[lay] = float(r0["tau_aero_B_Nm_y"])
        table = AeroTable.load(layout=lay)
        a, b = np.radians(float(r0["alpha_deg"])), np.radians(float(r0["beta_deg"]))
        c_tau = table.coefficients(a, b)[1]
        ratio[lay] = tau_y[lay] / (c_tau[1] * table.A_ref_m2 * table.L_ref_m)
    # the same dynamic pressure q = tau_y / (C_tau_y A L) on both layouts
    assert ratio["wings_up"] == pytest.approx(ratio["symmetric"], rel=0.05)
    assert abs(tau_y["wings_up"]) > 10 * abs(tau_y["symmetric"])
