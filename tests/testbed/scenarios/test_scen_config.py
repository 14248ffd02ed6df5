"""Scenario configuration: packaged files, dotted overrides, errors naming the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from fsw.control import PRESETS
from sim_server.params import SpacecraftParams
from testbed.scenarios.config import (
    DEFAULTS,
    SCENARIO_IDS,
    ScenarioError,
    load_scenario,
    parse_override,
    spacecraft_of,
)


@pytest.mark.parametrize("sid", SCENARIO_IDS)
def test_packaged_scenarios_load(sid: str) -> None:
    cfg = load_scenario(sid)
    assert cfg["scenario"]["id"] == sid
    # docs/model.md section 9 initial orbit
    assert cfg["orbit"]["a_m"] == 6_621_000.0
    assert cfg["orbit"]["i_deg"] == 96.5
    assert cfg["orbit"]["raan_deg"] == 296.4


def test_every_spacecraft_field_is_overridable() -> None:
    names = {f for f in SpacecraftParams.__dataclass_fields__}
    # plus the wing layout by name (not a SpacecraftParams field: it selects the aero model)
    assert names | {"layout"} == set(DEFAULTS["spacecraft"])


def test_dotted_override_vector_and_scalar() -> None:
    k, v = parse_override("spacecraft.dr_cog_B_m=[0,0.02,0]")
    k2, v2 = parse_override("campaign.method=cowell")
    cfg = load_scenario("S4", {k: v, "spacecraft.eta_c": 0.25, k2: v2})
    p = spacecraft_of(cfg)
    assert p.dr_cog_B_m == (0.0, 0.02, 0.0)
    assert p.eta_c == 0.25
    assert cfg["campaign"]["method"] == "cowell"


@pytest.mark.parametrize(("key", "value", "needle"), [
    ("spacecraft.no_such", 1.0, "no_such"),
    ("nosection.x", 1.0, "nosection"),
    ("scenario.duration_s", "long", "scenario.duration_s"),
    ("campaign.method", "rk45", "campaign.method"),
    ("spacecraft.eta_c", 1.5, "eta_c"),
    ("spacecraft.dr_cog_B_m", [0.0, 1.0], "dr_cog_B_m"),
    ("orbit.a_m", 6_400_000.0, "orbit.a_m"),
    ("justakey", 1, "section.key"),
])
def test_bad_override_names_the_key(key: str, value: object, needle: str) -> None:
    with pytest.raises(ScenarioError, match=needle):
        load_scenario("S3", {key: value})


def test_override_needs_equals_sign() -> None:
    with pytest.raises(ScenarioError, match="key=value"):
        parse_override("spacecraft.eta_c")


def test_file_with_unknown_key(tmp_path) -> None:
    f = tmp_path / "x.toml"
    f.write_text('[scenario]\nkind = "decay"\n[orbit]\nalt = 3\n')
    with pytest.raises(ScenarioError, match=r"orbit\.alt"):
        load_scenario(f)


def test_scenario_faults_array_is_validated_and_kept(tmp_path) -> None:
    from testbed.scenarios.config import fault_schedule

    p = tmp_path / "f.toml"
    p.write_text('[scenario]\nid = "S1"\n\n[[faults]]\nkind = "sensor_bias"\ntarget = "gyro"\n'
                 'start_s = 20.0\nduration_s = 10.0\nparams = { bias = [1e-3, 0, 0] }\n')
    cfg = load_scenario(p)
    (f,) = fault_schedule(cfg).faults
    assert (f.kind, f.target, f.start_ns, f.duration_ns) == ("sensor_bias", "gyro",
                                                              20_000_000_000, 10_000_000_000)
    assert load_scenario("S1")["faults"] == []


def test_scenario_bad_fault_names_the_file_and_key(tmp_path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('[[faults]]\nkind = "bus_drop"\ntarget = "can0"\nparams = { rate = 1.5 }\n')
    with pytest.raises(ScenarioError, match=r"bad\.toml: faults\[0\]\.params\.rate"):
        load_scenario(p)


def test_resolved_scenario_file_round_trips(tmp_path) -> None:
    from testbed.scenarios.setup import ScenarioSetup

    cfg = load_scenario("S4", {"spacecraft.eta_c": 0.25, "orbit.attitude0": "vnb"})
    cfg["faults"] = [{"kind": "density_scale", "target": "atmosphere", "start_s": 5.0,
                      "params": {"k": 2.5}, "id": "storm"}]
    p = tmp_path / "r.toml"
    p.write_text(ScenarioSetup.from_config(cfg).to_toml())
    assert load_scenario(p) == cfg


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), Path("x"), None])
def test_a_value_toml_cannot_say_or_a_non_finite_number_is_refused_by_name(bad) -> None:
    from testbed.scenarios.setup import dumps_toml

    with pytest.raises(ScenarioError, match=r"toml\.gnc\.gains\[1\]"):
        dumps_toml({"gnc": {"gains": [1.0, bad]}})


def test_fsw_configuration_of_a_scenario_carries_no_truth() -> None:
    import tomllib

    from testbed.scenarios.cowell import mean_elements
    from testbed.scenarios.derive import initial_rv
    from testbed.scenarios.setup import resolve_scenario

    cfg = load_scenario("S4")
    doc = tomllib.loads(resolve_scenario("S4").fsw_config_toml())
    assert set(doc) == {"epoch_utc", "gnc"}
    g = doc["gnc"]
    r, v = initial_rv(cfg)
    a_mean = mean_elements(r, v, spacecraft_of(cfg).mu_m3ps2)[0]
    assert g["a_target_m"] == pytest.approx(a_mean + cfg["control"]["delta_a_target_m"])
    assert g["thruster_enabled"] is True and g["gains"] == cfg["control"]["attitude_preset"]
    assert g["orbit_law"]["k_a"] == cfg["control"]["k_a"]
    assert (g["reference"], g["k_MT_per_s"]) == ("vnb", 8.7e-4)  # docs/model.md defaults
    # the FSW loads what the supervisor writes (fsw --config), errors would name the key
    import tempfile

    from fsw.storage import gnc_config, load_config
    from vleo_hil.harness import load_harness

    over = {"control.reference": "wind", "control.k_MT_per_s": 8.7e-3}
    cfg = load_scenario("S1", over)
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(resolve_scenario("S1", over).fsw_config_toml())
    gc = gnc_config(load_harness(), load_config(Path(fh.name)))
    assert (gc.reference, gc.k_MT_per_s, gc.gains.kp_Nm) == ("wind", 8.7e-3,
                                                             PRESETS["tuned"].kp_Nm)
    assert doc["epoch_utc"] == cfg["orbit"]["epoch_utc"]
