"""fsw.storage: the on-board configuration file and the persisted orbit-control state."""

from __future__ import annotations

import dataclasses
import json
import os
from datetime import UTC, datetime
from pathlib import Path

import pytest

from fsw.control import PRESETS
from fsw.control.orbit_law import OrbitLawState
from fsw.gnc import GncConfig, GncState
from fsw.modes import ModeState
from fsw.storage import (
    STORE_FILE,
    ConfigError,
    PersistedState,
    Store,
    StoreError,
    decode_state,
    encode_state,
    gnc_config,
    load_config,
    parse_config,
)
from vleo_hil.harness import load_harness
from vleo_hil.messages import Mode

GOOD = """\
epoch_utc = "2026-03-21T06:00:00Z"

[gnc]
a_target_m = 6_600_000.0
e_target = 0.001
thruster_enabled = true
gains = "paper"
filter_kind = "ekf"
ki_Nms = 2e-5

[gnc.orbit_law]
k_i = 2e-8
antiwindup = "backcalc"

[gnc.limits]
nominal_enter_cycles = 5

[gnc.nav]
sigma_gps_m = 2.0

[store]
period_s = 5
"""


def _write(tmp_path: Path, text: str, name: str = "fsw.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_config_file_applies_over_the_harness_defaults(tmp_path: Path) -> None:
    conf = load_config(_write(tmp_path, GOOD))
    harness = load_harness()
    cfg = gnc_config(harness, conf)
    base = GncConfig.from_harness(harness)
    assert conf.epoch_utc == datetime(2026, 3, 21, 6, tzinfo=UTC)
    assert conf.store_period_s == 5.0
    assert cfg.a_target_m == 6.6e6 and cfg.e_target == 0.001 and cfg.thruster_enabled
    assert cfg.gains is PRESETS["paper"] and cfg.filter_kind == "ekf" and cfg.ki_Nms == 2e-5
    assert cfg.orbit_law.k_i == 2e-8 and cfg.orbit_law.antiwindup == "backcalc"
    assert cfg.orbit_law.k_a == base.orbit_law.k_a  # untouched fields keep their defaults
    assert cfg.limits.nominal_enter_cycles == 5
    assert cfg.limits.nominal_exit_deg == base.limits.nominal_exit_deg
    # nav: the file's field over the FSW's default; mountings and step from the harness
    assert cfg.nav.sigma_gps_m == 2.0
    assert cfg.nav.sigma_alpha_radps2 == base.nav.sigma_alpha_radps2
    assert cfg.nav.sigma_accel_mps2 == base.nav.sigma_accel_mps2 == 1.2e-3
    assert cfg.nav.q_B2S_st == base.nav.q_B2S_st and cfg.nav.dt_s == base.nav.dt_s
    # harness-derived fields are the harness's
    assert cfg.timeouts_ns == base.timeouts_ns and cfg.star_ids == base.star_ids


def test_nav_table_starts_from_the_fsw_defaults_of_its_reference(tmp_path: Path) -> None:
    # a [gnc.nav] table changes only its keys: the FSW's filter tuning for the
    # configured reference (σ_a, disturbance state and budget) stays
    harness = load_harness()
    text = '[gnc]\nreference = "wind"\n\n[gnc.nav]\nsigma_gps_m = 2.0\n'
    cfg = gnc_config(harness, load_config(_write(tmp_path, text)))
    base = GncConfig.from_harness(harness, reference="wind")
    assert cfg.nav == dataclasses.replace(base.nav, sigma_gps_m=2.0)
    assert cfg.nav.disturbance_tau_s is not None


def test_empty_config_is_the_harness_default(tmp_path: Path) -> None:
    harness = load_harness()
    assert gnc_config(harness, load_config(_write(tmp_path, ""))) == \
        GncConfig.from_harness(harness)


@pytest.mark.parametrize("text,message", [
    ('[gnc]\na_target_m = "x"\n', "fsw.toml: gnc.a_target_m: expected a number, got 'x'"),
    ("[gnc]\na_target_m = true\n", "gnc.a_target_m: expected a number, got True"),
    ("[gnc]\nthruster_enabled = 1\n", "gnc.thruster_enabled: expected true or false"),
    ("[gnc]\nmax_rejected_cycles = 2.5\n", "gnc.max_rejected_cycles: expected an integer"),
    ("[gnc]\nfilter_kind = 3\n", "gnc.filter_kind: expected a string"),
    ('[gnc]\nfilter_kind = "ukf"\n', "gnc: GncConfig.filter_kind"),
    ("[gnc]\nfoo = 1\n", "gnc.foo: unknown key"),
    ("[gnc]\nstar_ids = [1]\n", "gnc.star_ids: set by the harness"),
    ("[gnc]\ntimeouts_ns = []\n", "gnc.timeouts_ns: set by the harness"),
    ('[gnc]\nepoch_utc = "2026-01-01T00:00:00Z"\n', "gnc.epoch_utc: set by the harness"),
    ('[gnc]\ngains = "fast"\n', "gnc.gains: unknown gain preset 'fast'"),
    ("[gnc]\ngains = 3\n", "gnc.gains: expected a preset name"),
    ("[gnc]\ngains = {kp_Nm = [1, 2], kd_Nms = [1, 1, 1]}\n", "gnc.gains.kp_Nm: expected a list"),
    ("[gnc]\ne_target = 0.5\n", "gnc: GncConfig: a_target_m above the Earth"),
    ("[gnc]\nsigma0_star = [1, 2]\n", "GncConfig.sigma0_star: 15 values"),
    ("[gnc]\nsigma0_star = [1, 'a']\n", "gnc.sigma0_star[1]: expected a number"),
    ("[gnc.orbit_law]\nk_q = 1\n", "gnc.orbit_law.k_q: unknown key"),
    ('[gnc.orbit_law]\nantiwindup = "none"\n', "gnc.orbit_law: OrbitLawParams.antiwindup"),
    ("[gnc.limits]\nnominal_exit_deg = 0.5\n", "gnc.limits: ModeLimits: nominal_exit_deg"),
    ("[gnc.nav]\nq_B2S_st = []\n", "gnc.nav.q_B2S_st: set by the harness"),
    ("[gnc.nav]\nsigma_gps_m = nan\n", "gnc.nav.sigma_gps_m: expected a finite number"),
    ("gnc = 3\n", "fsw.toml: gnc: expected a table"),
    ('epoch_utc = "2026-01-01T00:00:00"\n', "epoch_utc: needs a time zone"),
    ('epoch_utc = "yesterday"\n', "epoch_utc: not an ISO 8601 date-time"),
    ("epoch_utc = 5\n", "epoch_utc: expected an ISO 8601 date-time"),
    ("[store]\nperiod_s = 0\n", "store.period_s: must be positive"),
    ("[store]\nevery = 1\n", "store.every: unknown key"),
    ("[fsw]\nx = 1\n", "fsw.toml: fsw: unknown key"),
])
def test_config_errors_name_the_key(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(_write(tmp_path, text))
    assert message in str(exc.value)
    assert str(exc.value).startswith(str(tmp_path / "fsw.toml"))


def test_config_file_errors_unreadable_bad_toml_not_utf8(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(_write(tmp_path, "[gnc\n"))
    p = tmp_path / "bin.toml"
    p.write_bytes(b"a = '\xff'\n")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config(p)


def test_toml_datetime_epoch_is_accepted() -> None:
    conf = parse_config({"epoch_utc": datetime(2026, 1, 1, 1, tzinfo=UTC)})
    assert conf.epoch_utc == datetime(2026, 1, 1, 1, tzinfo=UTC)


# --------------------------------------------------------------------------- the store

def _state() -> PersistedState:
    return PersistedState(orbit_integral_ms=-12345.678901234567, a_target_m=6_605_000.5,
                          e_target=0.00123, thruster_enabled=True, manual_voltage_V=None,
                          t_ns=3_600_000_000_000, mode="NOMINAL", boots=2, transitions=7,
                          nav_resets=1, leader_losses=1, saves=60,
                          epoch_utc="2026-03-21T06:00:00Z")


def test_store_round_trip_is_exact_and_atomic(tmp_path: Path) -> None:
    store = Store(tmp_path / "obc")
    st = _state()
    store.save(st)
    assert store.load() == st  # floats exactly (JSON repr round trip)
    assert sorted(os.listdir(tmp_path / "obc")) == [STORE_FILE]  # no temporary left
    st2 = dataclasses.replace(st, orbit_integral_ms=1.0, saves=61)
    store.save(st2)
    assert store.load() == st2 and store.saves == 2
    doc = json.loads((tmp_path / "obc" / STORE_FILE).read_text())
    assert doc["version"] == 1 and len(doc["crc32"]) == 8


def test_missing_store_gives_defaults_and_a_message(tmp_path: Path) -> None:
    log: list[str] = []
    assert Store(tmp_path, log.append).load() is None
    assert "no saved state" in log[0]


def test_truncated_store_files_never_crash(tmp_path: Path) -> None:
    raw = encode_state(_state())
    store_log: list[str] = []
    store = Store(tmp_path, store_log.append)
    for n in range(len(raw) - 1):  # every truncation (the last byte is the newline)
        (tmp_path / STORE_FILE).write_bytes(raw[:n])
        assert store.load() is None, n
    assert len(store_log) == len(raw) - 1
    assert all("starting from the configuration's defaults" in m for m in store_log)


def test_every_single_bit_flip_is_detected_or_harmless(tmp_path: Path) -> None:
    """Flip each bit of a store file: the load gives either exactly the saved state (a
    flip JSON does not see, none exist in the compact form but the final newline) or
    None with a message; never an exception, never a different state."""
    st = _state()
    raw = encode_state(st)
    store = Store(tmp_path, lambda m: None)
    detected = 0
    for i in range(len(raw)):
        for b in range(8):
            bad = bytearray(raw)
            bad[i] ^= 1 << b
            (tmp_path / STORE_FILE).write_bytes(bytes(bad))
            got = store.load()
            assert got is None or got == st, (i, b)
            detected += got is None
    assert detected >= 8 * (len(raw) - 1)


@pytest.mark.parametrize("edit,message", [
    (lambda d: d.update(version=2), "format version 2"),
    (lambda d: d.update(format="x"), "not a store file"),
    (lambda d: d["payload"].update(orbit_integral_ms=1.0), "CRC mismatch"),
    (lambda d: d.update(crc32="zz"), "CRC mismatch"),
    (lambda d: d.pop("payload"), "no payload"),
])
def test_damaged_documents_are_refused_with_a_reason(edit: object, message: str) -> None:
    doc = json.loads(encode_state(_state()))
    edit(doc)  # type: ignore[operator]
    with pytest.raises(StoreError, match=message):
        decode_state(json.dumps(doc).encode())


def test_valid_crc_over_bad_values_is_refused() -> None:
    import zlib

    payload = dataclasses.asdict(_state()) | {"mode": "WARP", "extra": 1}
    for p in (payload, {k: v for k, v in payload.items() if k != "extra"}):
        body = json.dumps(p, sort_keys=True, separators=(",", ":")).encode()
        doc = {"format": "vleo-hil fsw store", "version": 1,
               "crc32": f"{zlib.crc32(body):08x}", "payload": p}
        with pytest.raises(StoreError):
            decode_state(json.dumps(doc).encode())


def test_persisted_state_from_and_to_gnc_state() -> None:
    g = GncState(mode=ModeState(Mode.NOMINAL), orbit=OrbitLawState(42.5), a_target_m=6.6e6,
                 e_target=None, thruster_enabled=False, manual_voltage_V=2000.0,
                 transitions=3, resets=1)
    prev = PersistedState(boots=4, transitions=10, nav_resets=2, leader_losses=1, saves=9)
    ps = PersistedState.from_gnc(g, 5_000, prev, leader_losses=2, saves=3,
                                 epoch_utc=datetime(2026, 3, 21, 6, tzinfo=UTC))
    assert ps.epoch_utc == "2026-03-21T06:00:00Z"
    assert PersistedState.from_gnc(g, 0, ps).epoch_utc == ps.epoch_utc
    assert ps.control_part() == (42.5, 6.6e6, None, False, 2000.0)
    assert (ps.boots, ps.transitions, ps.nav_resets, ps.leader_losses, ps.saves) == \
        (4, 13, 3, 3, 12)
    assert ps.mode == "NOMINAL" and ps.t_ns == 5_000
    boot = ps.boot_state()
    assert boot.mode.mode == Mode.SAFE and boot.ever_navigated and boot.nav is None
    assert boot.orbit.integral_ms == 42.5 and boot.a_target_m == 6.6e6
    assert boot.e_target is None and boot.thruster_enabled is False
    assert boot.manual_voltage_V == 2000.0 and boot.t_last_ns is None


def test_persisted_state_checks_its_values() -> None:
    with pytest.raises(ValueError, match="orbit_integral_ms"):
        PersistedState(orbit_integral_ms=float("nan"))
    with pytest.raises(ValueError, match="boots"):
        PersistedState(boots=-1)
    with pytest.raises(ValueError, match="mode"):
        PersistedState(mode="WARP")
    with pytest.raises(ValueError, match="thruster_enabled"):
        PersistedState(thruster_enabled=1)  # type: ignore[arg-type]


_VALUES = ['"x"', '""', "-1", "0", "1", "1e400", "-1e400", "nan", "inf", "1e-300",
           "123456789012345678901234567890", "true", "false", "[]", "[1, 2]", "[1, 2, 3]",
           '["a"]', "[[1, 2], [3]]", "{a = 1}", "{}", "1979-05-27T07:32:00Z", "1979-05-27",
           "07:32:00", '"2012-04-18T00:00:00"', '"paper"', '"tuned"', '"ekf"', '"backcalc"',
           "0.5", "6e6", "1e-9", "{kp_Nm = [1, 1, 1], kd_Nms = [1, 1, 1]}"]


def _mutations(text: str, n: int, seed: int = 9) -> list[str]:
    import numpy as np

    rng = np.random.default_rng(seed)
    lines = text.splitlines()
    keys = [f.name for f in dataclasses.fields(GncConfig)] + ["period_s", "epoch_utc", "k_i"]
    out = []
    for _ in range(n):
        doc = list(lines)
        for _ in range(int(rng.integers(1, 4))):
            i = int(rng.integers(len(doc)))
            op = int(rng.integers(6))
            if op == 0 and "=" in doc[i]:
                doc[i] = doc[i].split("=")[0] + "= " + _VALUES[int(rng.integers(len(_VALUES)))]
            elif op == 1:
                del doc[i]
                if not doc:
                    doc = [""]
            elif op == 2:
                doc.insert(i, doc[i])
            elif op == 3:
                doc.insert(i, f"{keys[int(rng.integers(len(keys)))]} = "
                              f"{_VALUES[int(rng.integers(len(_VALUES)))]}")
            elif op == 4 and doc[i]:
                j = int(rng.integers(len(doc[i])))
                doc[i] = doc[i][:j] + chr(int(rng.integers(32, 127))) + doc[i][j + 1:]
            else:
                doc = doc[:i] or [""]
        out.append("\n".join(doc) + "\n")
    return out


def test_mutated_config_files_give_the_loaders_error_or_a_valid_config(tmp_path: Path) -> None:
    """500 mutated documents (values of other types, extreme numbers, lines deleted,
    duplicated, inserted with random keys, characters changed, truncation): each loads
    into a GncConfig or raises ConfigError, never anything else."""
    harness = load_harness()
    p = tmp_path / "fsw.toml"
    outcomes = {"ok": 0, "error": 0}
    for doc in _mutations(GOOD, 500):
        p.write_text(doc)
        try:
            gnc_config(harness, load_config(p), str(p))
            outcomes["ok"] += 1
        except ConfigError as exc:
            assert str(exc).startswith(str(p)), exc
            outcomes["error"] += 1
    assert outcomes["ok"] > 20 and outcomes["error"] > 100, outcomes
