"""Scenario configuration: packaged files, dotted overrides, errors naming the key."""

from __future__ import annotations

import pytest

from sim_server.params import SpacecraftParams
from sim_server.scenarios.config import (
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
    # MODEL.md section 9 initial orbit
    assert cfg["orbit"]["a_m"] == 6_621_000.0
    assert cfg["orbit"]["i_deg"] == 96.5
    assert cfg["orbit"]["raan_deg"] == 296.4


def test_every_spacecraft_field_is_overridable() -> None:
    names = {f for f in SpacecraftParams.__dataclass_fields__}
    assert names == set(DEFAULTS["spacecraft"])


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
