"""Fuzzing the input files of threat class 9: harness, scenario overrides and
documents, on-board store. Every input is counted: accepted, or refused with the
loader's own error (``HarnessError``, ``ScenarioError``, ``StoreError``); anything else
(``RecursionError``, ``OverflowError``, ``KeyError``...) fails the test and shows the
input. What is accepted is checked too: finite numbers, in the documented ranges.

Inputs: line and character mutations of the shipped files with extreme values and
deep nesting mixed in; random ``--set section.key=value`` overrides; store files
bit-flipped, truncated, and re-signed with a valid CRC over random values.

Default suite: 500 per loader; ``-m slow``: 100,000.
"""

from __future__ import annotations

import dataclasses
import json
import math
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _mutate import mutate

from fsw.gnc import A_TARGET_MAX_M, A_TARGET_MIN_M, E_TARGET_MAX
from fsw.storage import PersistedState, StoreError, decode_state, encode_state
from testbed.scenarios.config import (
    DEFAULTS,
    ScenarioError,
    load_scenario,
    parse_override,
    scenario_path,
)
from vleo_hil.harness import HarnessError, default_harness_path, parse_harness

N = [500, pytest.param(100_000, marks=pytest.mark.slow, id="100k")]

VALUES = ["nan", "inf", "-inf", "-1", "0", "-0.0", "1e-300", "1e300", "1e400",
          "9223372036854775807", "-9223372036854775808", "123456789012345678901234567890",
          "true", '"x"', '""', "[]", "[nan]", "[1, 2, 3]", "[[1, 2], [3]]", "{a = 1}",
          "1979-05-27T07:32:00Z", "0.1", "3", "360", "361", "-360", "0x10",
          "[" * 40 + "]" * 40, "[" * 3000 + "]" * 3000, "{a = " * 50 + "1" + "}" * 50]


def _deep(rng: np.random.Generator) -> str:
    n = int(rng.choice([33, 100, 1000, 5000]))
    kind = int(rng.integers(3))
    if kind == 0:
        return "x = " + "[" * n + "]" * n + "\n"
    if kind == 1:
        return "x = " + "{a = " * n + "1" + "}" * n + "\n"
    return "[" + ".".join(["t"] * n) + "]\nk = 1\n"


def _toml_docs(rng: np.random.Generator, seed_text: str, n: int) -> list[str]:
    lines = seed_text.splitlines()
    out = []
    for _ in range(n):
        r = rng.random()
        if r < 0.5:  # a value replaced
            ls = list(lines)
            i = int(rng.integers(len(ls)))
            if "=" in ls[i]:
                k = ls[i].split("=", 1)[0]
                ls[i] = f"{k}= {VALUES[int(rng.integers(len(VALUES)))]}"
            out.append("\n".join(ls))
        elif r < 0.65:  # a deep document, alone or appended
            out.append(_deep(rng) if rng.random() < 0.5 else seed_text + "\n" + _deep(rng))
        elif r < 0.85:  # line deleted / duplicated
            ls = list(lines)
            i = int(rng.integers(len(ls)))
            if rng.random() < 0.5:
                del ls[i]
            else:
                ls.insert(i, ls[i])
            out.append("\n".join(ls))
        else:  # byte mutations, kept UTF-8
            raw = mutate(rng, seed_text.encode(), [seed_text.encode()])
            out.append(raw.decode("utf-8", errors="replace"))
    return out


@pytest.mark.timeout(7200)  # the 100k runs
@pytest.mark.parametrize("n", N)
def test_harness_loader(n: int) -> None:
    rng = np.random.default_rng(2001)
    text = default_harness_path().read_text()
    ok = bad = 0
    for i, doc in enumerate(_toml_docs(rng, text, n)):
        try:
            h = parse_harness(doc, "fuzz.toml")
        except HarnessError as exc:
            assert str(exc).strip(), i
            bad += 1
        except Exception as exc:
            raise AssertionError(f"input {i}: {type(exc).__name__}: {exc}\n{doc[:2000]!r}") \
                from exc
        else:
            assert h.seed >= 0 and h.step_ns > 0, i
            ok += 1
    assert ok + bad == n and ok > 0 and bad > n // 4


def _check_accepted(cfg: dict[str, Any]) -> None:
    """Every accepted number is finite (lists too)."""
    stack: list[Any] = [cfg]
    while stack:
        o = stack.pop()
        if isinstance(o, dict):
            stack.extend(o.values())
        elif isinstance(o, list):
            stack.extend(o)
        elif isinstance(o, float):
            assert math.isfinite(o)
    assert cfg["scenario"]["seed"] >= 0 and cfg["scenario"]["duration_s"] > 0
    assert 0.0 <= cfg["orbit"]["i_deg"] <= 180.0


@pytest.mark.timeout(7200)  # the 100k runs
@pytest.mark.parametrize("n", N)
def test_scenario_overrides(n: int) -> None:
    rng = np.random.default_rng(2002)
    keys = [f"{s}.{k}" for s, t in DEFAULTS.items() for k in t] + ["bogus.key", "scenario",
                                                                   "a.b.c", "orbit.nope"]
    ok = bad = 0
    for i in range(n):
        text = (f"{keys[int(rng.integers(len(keys)))]}="
                f"{VALUES[int(rng.integers(len(VALUES)))]}")
        try:
            k, v = parse_override(text)
            cfg = load_scenario("S4", {k: v})
        except ScenarioError as exc:
            assert str(exc).strip(), i
            bad += 1
        except Exception as exc:
            raise AssertionError(f"input {i}: {type(exc).__name__}: {exc}\n{text[:300]!r}") \
                from exc
        else:
            _check_accepted(cfg)
            ok += 1
    assert ok + bad == n and ok > 0 and bad > 0


@pytest.mark.timeout(7200)  # the 100k runs
@pytest.mark.parametrize("n", N)
def test_scenario_documents(tmp_path: Path, n: int) -> None:
    rng = np.random.default_rng(2003)
    text = scenario_path("S4").read_text()
    p = tmp_path / "s.toml"
    ok = bad = 0
    for i, doc in enumerate(_toml_docs(rng, text, n)):
        p.write_text(doc)
        try:
            cfg = load_scenario(p)
        except ScenarioError as exc:
            assert str(exc).strip(), i
            bad += 1
        except Exception as exc:
            raise AssertionError(f"input {i}: {type(exc).__name__}: {exc}\n{doc[:2000]!r}") \
                from exc
        else:
            _check_accepted(cfg)
            ok += 1
    assert ok + bad == n and ok > 0 and bad > 0


_FIELD_VALUES: list[Any] = [None, True, False, 0, -1, 1, 2**70, 0.5, -0.5, 1e300, -1e300,
                            6.6e6, 6.4e6, 9e6, 1e-3, 0.2, 2000.0, -5.0, 1e9, "x", "", [], {},
                            "NOMINAL", "WARP", "2012-04-18T00:00:00Z"]


def _resigned(rng: np.random.Generator) -> bytes:
    payload: dict[str, Any] = dataclasses.asdict(PersistedState())
    for name in list(payload):
        if rng.random() < 0.3:
            payload[name] = _FIELD_VALUES[int(rng.integers(len(_FIELD_VALUES)))]
    if rng.random() < 0.05:
        payload["x"] = [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]
    body = json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()
    return json.dumps({"format": "vleo-hil fsw store", "version": 1,
                       "crc32": f"{zlib.crc32(body):08x}", "payload": payload}).encode()


@pytest.mark.timeout(7200)  # the 100k runs
@pytest.mark.parametrize("n", N)
def test_store_decoder(n: int) -> None:
    rng = np.random.default_rng(2004)
    good = encode_state(PersistedState(orbit_integral_ms=3.5, a_target_m=6.6e6, e_target=1e-3,
                                       thruster_enabled=True, manual_voltage_V=2000.0,
                                       boots=3))
    ok = bad = 0
    for i in range(n):
        r = rng.random()
        if r < 0.5:
            raw = _resigned(rng)
        elif r < 0.9:
            raw = mutate(rng, good, [good])
        else:
            k = int(rng.choice([40, 1000, 100_000]))
            raw = b"[" * k + b"]" * k if rng.random() < 0.5 else b'{"a":' * k + b"1" + b"}" * k
        try:
            st = decode_state(raw, voltage_range_V=(1000.0, 3000.0))
        except StoreError as exc:
            assert str(exc).strip(), i
            bad += 1
        except Exception as exc:
            raise AssertionError(f"input {i}: {type(exc).__name__}: {exc}\n{raw[:500]!r}") \
                from exc
        else:
            assert st.a_target_m is None or A_TARGET_MIN_M < st.a_target_m <= A_TARGET_MAX_M
            assert st.e_target is None or 0.0 <= st.e_target < E_TARGET_MAX
            assert st.manual_voltage_V is None or 1000.0 <= st.manual_voltage_V <= 3000.0
            ok += 1
    assert ok + bad == n and ok > 0 and bad > n // 2
