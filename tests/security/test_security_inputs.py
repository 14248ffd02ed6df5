"""Bad numbers and shapes in input files (threat class 9).

Every value is checked at load and the error names the key: scenario ``--set`` values
(NaN, inf, zero and negative steps, negative degrees and seeds), a negative harness
seed (``vleo-hil harness check`` and ``vleo-hil up --scenario`` through the real
entry point, before any process starts); a deeply nested TOML or JSON document gives
the loader's own error, never ``RecursionError``; the on-board store refuses absurd
values under a valid CRC and keeps a corrupt file instead of overwriting it.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

from fsw.storage import (
    STORE_FILE,
    ConfigError,
    PersistedState,
    Store,
    StoreError,
    decode_state,
    encode_state,
    load_config,
)
from testbed.scenarios.config import ScenarioError, load_scenario, parse_override
from vleo_hil.harness import HarnessError, default_harness_path, load_harness, parse_harness
from vleo_hil.textload import MAX_DEPTH, NestingError, depth, loads_json, loads_toml


def _vleo(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "testbed.cli", *args], capture_output=True,
                          text=True, timeout=120)


# ---------------------------------------------------------------- scenario values
@pytest.mark.parametrize("override", [
    "scenario.duration_s=nan", "scenario.duration_s=inf", "scenario.duration_s=-inf",
    "scenario.duration_s=0", "scenario.output_dt_s=0", "scenario.output_dt_s=-60",
    "sensors.truth_dt_s=0", "sensors.truth_dt_s=-0.1", "campaign.cowell_dt_s=-1",
    "campaign.cowell_dt_s=nan", "orbit.i_deg=-1", "orbit.raan_deg=-10", "orbit.argp_deg=nan",
    "orbit.arglat_deg=inf", "orbit.i_deg=181", "scenario.seed=-1",
    "scenario.settle_threshold_deg=-1", "sensors.noise_scale=nan", "orbit.a_m=nan",
    "spacecraft.eta_c=nan", "spacecraft.mass_kg=inf", "control.k_a=-1",
    "spacecraft.dr_cog_B_m=[0.0, nan, 0.0]", "sweep.alt_km=[200.0, inf]",
    "environment.gravity_degree=-3", "sweep.epochs=0",
])
def test_scenario_override_rejected_naming_the_key(override: str) -> None:
    key = override.split("=", 1)[0]
    with pytest.raises(ScenarioError) as exc:
        load_scenario("S4", dict([parse_override(override)]))
    assert str(exc.value).startswith(key), exc.value


@pytest.mark.parametrize("sid", ["S1", "S2", "S3", "S4", "S5"])
def test_shipped_scenarios_still_load(sid: str) -> None:
    load_scenario(sid)


def test_up_rejects_a_bad_set_before_starting_anything(tmp_path: Path) -> None:
    out = _vleo("up", "--scenario", "S1", "--set", "scenario.seed=-4", "--run-dir",
                str(tmp_path / "run"))
    assert out.returncode == 2
    assert "scenario.seed" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "run").exists()  # no process, no run directory


def test_deeply_nested_override_value_is_a_scenario_error() -> None:
    with pytest.raises(ScenarioError, match=r"spacecraft\.dr_cog_B_m"):
        load_scenario("S4", dict([parse_override("spacecraft.dr_cog_B_m=" + "[" * 5000
                                                 + "]" * 5000)]))


# ---------------------------------------------------------------- harness
def _harness_with(old: str, new: str) -> str:
    text = default_harness_path().read_text()
    assert old in text
    return text.replace(old, new, 1)


def test_harness_check_rejects_a_negative_seed(tmp_path: Path) -> None:
    text = default_harness_path().read_text()
    assert "seed" in text
    import re

    bad = re.sub(r"(?m)^seed\s*=.*$", "seed = -7", text, count=1)
    p = tmp_path / "h.toml"
    p.write_text(bad)
    with pytest.raises(HarnessError, match=r"run\.seed"):
        load_harness(p)
    out = _vleo("harness", "check", str(p))
    assert out.returncode == 2 and "run.seed" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize("doc", [
    "x = " + "[" * 5000 + "]" * 5000,
    "x = " + "{a = " * 3000 + "1" + "}" * 3000,
    "[" + ".".join(["t"] * 200) + "]\nk = 1\n",
])
def test_deep_toml_is_the_loaders_error(tmp_path: Path, doc: str) -> None:
    with pytest.raises(HarnessError, match="nested deeper"):
        parse_harness(doc, "h.toml")
    p = tmp_path / "doc.toml"
    p.write_text(doc)
    with pytest.raises(ScenarioError, match="nested deeper"):
        load_scenario(p)
    with pytest.raises(ConfigError, match="nested deeper"):
        load_config(p)


def test_depth_limit_is_not_hit_by_real_files() -> None:
    assert depth(loads_toml(default_harness_path().read_text())) < MAX_DEPTH
    assert depth([[1], {"a": {"b": []}}]) == 4  # list, table, table, list
    assert loads_json("[[1]]", max_depth=2) == [[1]]
    with pytest.raises(NestingError):
        loads_json("[[[1]]]", max_depth=2)


# ---------------------------------------------------------------- on-board store
def _signed(payload: dict[str, object]) -> bytes:
    body = json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()
    return json.dumps({"format": "vleo-hil fsw store", "version": 1,
                       "crc32": f"{zlib.crc32(body):08x}", "payload": payload}).encode()


GOOD_STATE = PersistedState(orbit_integral_ms=12.5, a_target_m=6.6e6, e_target=0.001,
                            thruster_enabled=True, manual_voltage_V=2000.0, boots=2)


@pytest.mark.parametrize(("field", "value"), [
    ("a_target_m", 1.0), ("a_target_m", 6.0e6), ("a_target_m", 1e30), ("e_target", -0.1),
    ("e_target", 0.9), ("manual_voltage_V", -5.0), ("manual_voltage_V", 1e9),
    ("orbit_integral_ms", 1e300), ("boots", -1),
])
def test_store_with_valid_crc_but_absurd_value_is_refused(field: str, value: float) -> None:
    payload = dataclasses.asdict(GOOD_STATE) | {field: value}
    with pytest.raises(StoreError, match=field):
        decode_state(_signed(payload), voltage_range_V=(1000.0, 3000.0))


def test_store_good_values_load() -> None:
    assert decode_state(encode_state(GOOD_STATE), (1000.0, 3000.0)) == GOOD_STATE


def test_deep_json_store_is_a_store_error() -> None:
    with pytest.raises(StoreError, match="nested deeper"):
        decode_state(b"[" * 100_000 + b"]" * 100_000)


def test_corrupt_store_is_kept_not_overwritten(tmp_path: Path) -> None:
    log: list[str] = []
    store = Store(tmp_path, log.append, voltage_range_V=(1000.0, 3000.0))
    bad = _signed(dataclasses.asdict(GOOD_STATE) | {"a_target_m": 1e30})
    (tmp_path / STORE_FILE).write_bytes(bad)
    assert store.load() is None
    assert "kept as orbit_state.json.corrupt-1" in log[-1]
    store.save(GOOD_STATE)
    assert (tmp_path / "orbit_state.json.corrupt-1").read_bytes() == bad
    assert store.load() == GOOD_STATE
    # a second corrupt file gets the next name; the first backup is untouched
    (tmp_path / STORE_FILE).write_bytes(b"{garbage")
    assert store.load() is None
    assert (tmp_path / "orbit_state.json.corrupt-2").read_bytes() == b"{garbage"
    assert (tmp_path / "orbit_state.json.corrupt-1").read_bytes() == bad
