"""A scenario resolved once (testbed/scenarios/setup.py): the file plus its ``--set``
overrides become one frozen ScenarioSetup; its files round-trip; bad values name the key."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from testbed.scenarios.config import ScenarioError, load_scenario
from testbed.scenarios.setup import (
    FSW_CONFIG_NAME,
    RESOLVED_NAME,
    SIM_SETUP_NAME,
    ScenarioSetup,
    as_setup,
    load_sim_setup,
    resolve_scenario,
)

SETS = ("orbit.attitude0=vnb", "orbit.a_m=6671000.0", "control.delta_a_target_m=-2000.0",
        "sensors.noise_scale=0.5", "environment.f107_scale=1.2", "scenario.seed=11")


def test_overrides_as_set_strings_or_a_mapping_give_the_same_setup() -> None:
    a = resolve_scenario("S1", SETS)
    b = resolve_scenario("S1", {"orbit.attitude0": "vnb", "orbit.a_m": 6_671_000.0,
                                "control.delta_a_target_m": -2000.0,
                                "sensors.noise_scale": 0.5, "environment.f107_scale": 1.2,
                                "scenario.seed": 11})
    assert a == b
    # the same values as the configuration dict the campaign level reads
    assert a.config() == load_scenario("S1", dict(kv.split("=") for kv in SETS) | {
        "orbit.a_m": 6_671_000.0, "control.delta_a_target_m": -2000.0,
        "sensors.noise_scale": 0.5, "environment.f107_scale": 1.2, "scenario.seed": 11})
    assert (a.seed, a.noise_scale, a.space_weather_scale) == (11, 0.5, (1.2, 1.0))
    assert a.get("orbit.a_m") == 6_671_000.0 and a.source == "S1"


def test_setup_is_frozen_and_its_config_is_a_copy() -> None:
    s = resolve_scenario("S4")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.resolved_json = "{}"  # type: ignore[misc]
    cfg = s.config()
    cfg["orbit"]["a_m"] = 1.0
    assert s.get("orbit.a_m") == 6_621_000.0 and s.config()["orbit"]["a_m"] == 6_621_000.0
    t = s.with_overrides(["spacecraft.eta_c=0.25"])
    assert t.params.eta_c == 0.25 and s.params.eta_c == 0.33 and t != s
    assert as_setup(s) is s and as_setup(s.config()) == s


def test_resolved_file_round_trips_to_the_same_setup(tmp_path: Path) -> None:
    cfg = load_scenario("S1", {"orbit.attitude0": "vnb"})
    cfg["faults"] = [{"kind": "sensor_off", "target": "gyro", "start_s": 2.0,
                      "duration_s": 3.0, "id": "g"}]
    s = ScenarioSetup.from_config(cfg)
    paths = s.write(tmp_path)
    assert set(paths) == {RESOLVED_NAME, SIM_SETUP_NAME, FSW_CONFIG_NAME}
    again = resolve_scenario(paths[RESOLVED_NAME])
    assert again == s and again.x0 == s.x0 and again.faults_table == cfg["faults"]


def test_sim_setup_file_gives_the_simulator_exactly_the_resolved_values(tmp_path: Path
                                                                        ) -> None:
    from sim_server.server import SimSetup

    s = resolve_scenario("S1", (*SETS, "spacecraft.eta_c=0.3", "spacecraft.layout=wings_up"))
    path = tmp_path / SIM_SETUP_NAME
    path.write_text(s.sim_setup_toml())
    got = load_sim_setup(path)
    want = s.sim_scenario()
    assert got.params == want.params == s.params
    assert (got.epoch_utc, got.seed, got.layout, got.duration_s) == (
        s.epoch_utc, 11, "wings_up", s.duration_s)
    assert isinstance(got.setup, SimSetup)
    np.testing.assert_array_equal(got.setup.x0, np.array(s.x0))  # bit for bit
    for f in ("epoch_utc", "env_settings", "corotating", "space_weather_scale",
              "noise_scale"):
        assert getattr(got.setup, f) == getattr(want.setup, f), f
    assert got.setup.faults == want.setup.faults


def test_initial_state_and_fsw_targets_from_an_independent_computation() -> None:
    from testbed.scenarios.cowell import mean_elements, osculating_from_mean
    from vleo_hil.gnc import orbit

    s = resolve_scenario("S1", SETS)
    # the scenario's mean elements (e = 0, u = 0) through the J2 mean-to-osculating map
    r, v = osculating_from_mean(6_671_000.0, 0.0, 0.0, math.radians(96.5),
                                math.radians(296.4), 0.0, s.params.mu_m3ps2)
    np.testing.assert_allclose(s.x0[0:3], r, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s.x0[3:6], v, rtol=0, atol=1e-12)
    # attitude0 = vnb: the body starts in the VNB frame of that state
    np.testing.assert_allclose(s.x0[6:10], orbit.q_ECI2VNB(np.array(r), np.array(v)),
                               atol=1e-15)
    assert s.a_mean0_m == pytest.approx(mean_elements(np.array(r), np.array(v),
                                                      s.params.mu_m3ps2)[0], abs=1e-6)
    assert s.a_mean0_m == pytest.approx(6_671_000.0, abs=1.0)
    doc = tomllib.loads(s.fsw_config_toml())
    assert doc["gnc"]["a_target_m"] == pytest.approx(s.a_mean0_m - 2000.0, abs=1e-9)
    assert doc["epoch_utc"] == "2012-04-18T00:00:00Z"


@pytest.mark.parametrize(("sets", "key"), [
    (["orbit.a_mx=1"], "orbit.a_mx"),
    (["orbit.i_deg=200"], "orbit.i_deg"),
    (["sensors.noise_scale=nan"], "sensors.noise_scale"),
    (["control.reference=sideways"], "control.reference"),
    (["scenario.seed=true"], "scenario.seed"),
    (["spacecraft.eta_c=1.5"], "eta_c"),
    (["no_equals_sign"], "no_equals_sign"),
])
def test_bad_values_name_the_key(sets: list[str], key: str) -> None:
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        resolve_scenario("S1", sets)
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        resolve_scenario("S1").with_overrides(sets)


def test_a_single_string_is_not_taken_for_a_list_of_overrides() -> None:
    with pytest.raises(ScenarioError, match="list of key=value"):
        resolve_scenario("S1", "orbit.a_m=6.7e6")


@pytest.mark.parametrize(("edit", "match"), [
    (lambda t: t.replace('seed = 11', 'seed = -1'), "seed"),
    (lambda t: t.replace('layout = "wings_up"', 'layout = "flat"'), "layout"),
    (lambda t: "extra = 1\n" + t, "extra: unknown key"),
    (lambda t: t + "\nextra = 1\n", r"spacecraft\.extra: unknown"),
    (lambda t: t.replace("noise_scale = 0.5", 'noise_scale = "x"'), "noise_scale"),
    (lambda t: t.replace("eta_c = 0.3", "eta_c = 3.0"), r"spacecraft\.eta_c"),
    (lambda t: "[[", "not a set-up file"),
])
def test_bad_sim_setup_file_names_the_key(tmp_path: Path, edit, match: str) -> None:
    s = resolve_scenario("S1", (*SETS, "spacecraft.eta_c=0.3", "spacecraft.layout=wings_up"))
    text = s.sim_setup_toml()
    path = tmp_path / SIM_SETUP_NAME
    path.write_text(edit(text))
    with pytest.raises(ScenarioError, match=match):
        load_sim_setup(path)


def test_missing_sim_setup_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read"):
        load_sim_setup(tmp_path / "none.toml")
