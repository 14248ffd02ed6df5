"""Fuzzing the configuration files: random and mutated TOML always gives the loader's own error.

Loaders: the harness (:class:`vleo_hil.harness.HarnessError`), the aerodynamic geometry
(:class:`sim_server.aero.geometry.GeometryError`), the spacecraft parameters
(:class:`sim_server.params.ParamsError`), the scenario configuration
(:class:`testbed.scenarios.config.ScenarioError`, S2 as the seed document) and the
fault schedule of a scenario (:class:`sim_server.faults.FaultError`). Each document
goes through the loader's file entry point (a real file, so reading and decoding are
covered too).

Documents: mutations of the shipped file at the level of lines (value replaced by a
value of another type or an extreme number, line deleted, duplicated, key renamed,
table header broken, truncation), of characters, and of bytes; plus random documents
assembled from random tables, keys and values. A file that is not UTF-8 is tested
on its own (:func:`test_invalid_utf8_gives_the_loader_error`).

Default suite: 500 documents per loader; ``-m slow``: 10,000.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _mutate import mutate

from sim_server.aero.geometry import GeometryError, load_geometry
from sim_server.faults import FaultError, FaultSchedule
from sim_server.params import ParamsError, SpacecraftParams
from testbed.scenarios.config import (
    ScenarioError,
    epoch_of,
    load_scenario,
    scenario_path,
    spacecraft_of,
)
from vleo_hil.harness import HarnessError, default_harness_path, load_harness, parse_harness

N = [500, pytest.param(10_000, marks=pytest.mark.slow, id="10k")]

VALUES = ['"x"', '""', "-1", "0", "1", "1e400", "-1e400", "nan", "inf", "-inf", "1e-300",
          "123456789012345678901234567890", "9223372036854775807", "-9223372036854775808",
          "true", "false", "[]", "[1, 2]", "[1, 2, 3]", "[0.0, 0.0, 0.0, 0.0]", '["a"]',
          "[[1, 2], [3]]", "{a = 1}", "{}", "1979-05-27T07:32:00Z", "1979-05-27",
          "07:32:00", '"2012-04-18T00:00:00"', '"not a date"', "0x10", "1_000", "+1.5",
          "[nan, inf, 1]", '"can0"', '"zenoh"', '"uart"', '"twinkle"', "0.1", "3.0", "31",
          "32", "65536", "1e9", "-0.0"]
KEYS = ["kind", "bus", "type", "rate_Hz", "address", "step_s", "seed", "epoch_utc",
        "size_m", "face", "mass_kg", "q_B2S", "interface", "params", "target", "start_s",
        "duration_s", "bogus", "a.b", '"quoted key"', "name", "panel_size_m"]
_CHARS = "=[]{}\"',.#\n \\x0Z-"
_KV = re.compile(r"^(\s*[A-Za-z0-9_\-\"'.]+\s*=\s*)(.*)$")


def _line_mutation(rng: np.random.Generator, text: str) -> str:
    lines = text.splitlines()
    if not lines:
        return text
    i = int(rng.integers(len(lines)))
    op = int(rng.integers(7))
    m = _KV.match(lines[i])
    if op <= 2 and m:  # replace a value (most useful: types and ranges)
        lines[i] = m.group(1) + VALUES[int(rng.integers(len(VALUES)))]
    elif op == 3:
        del lines[i]
    elif op == 4:
        lines.insert(i, lines[i])  # duplicate key or table
    elif op == 5 and m:
        lines[i] = f"{KEYS[int(rng.integers(len(KEYS)))]} = {m.group(2)}"
    elif op == 6 and lines[i].lstrip().startswith("["):
        lines[i] = lines[i].replace("]", "", 1) if rng.random() < 0.5 else \
            f"[{KEYS[int(rng.integers(len(KEYS)))]}]"
    else:
        del lines[int(rng.integers(len(lines))):]  # truncated file
    return "\n".join(lines) + "\n"


def _random_doc(rng: np.random.Generator) -> str:
    out = []
    for _ in range(int(rng.integers(0, 6))):
        if rng.random() < 0.7:
            hdr = ".".join(KEYS[int(rng.integers(len(KEYS)))].strip('"').replace(" ", "_")
                           for _ in range(int(rng.integers(1, 3))))
            out.append(f"[[{hdr}]]" if rng.random() < 0.2 else f"[{hdr}]")
        for _ in range(int(rng.integers(0, 6))):
            out.append(f"{KEYS[int(rng.integers(len(KEYS)))]} = "
                       f"{VALUES[int(rng.integers(len(VALUES)))]}")
    return "\n".join(out) + "\n"


def documents(rng: np.random.Generator, seed_text: str, n: int) -> list[bytes]:
    """``n`` documents: mutations of ``seed_text`` (lines, characters, bytes) and random ones."""
    seed_b = seed_text.encode()
    out = []
    for _ in range(n):
        r = rng.random()
        if r < 0.55:
            t = seed_text
            for _ in range(int(rng.integers(1, 4))):
                t = _line_mutation(rng, t)
            out.append(t.encode())
        elif r < 0.7:  # character-level, stays valid UTF-8
            chars = list(seed_text)
            for _ in range(int(rng.integers(1, 4))):
                j = int(rng.integers(len(chars)))
                chars[j] = _CHARS[int(rng.integers(len(_CHARS)))]
            out.append("".join(chars).encode())
        elif r < 0.85:  # byte-level (kept valid UTF-8: invalid UTF-8 is its own test)
            raw = mutate(rng, seed_b, [seed_b])
            out.append(raw.decode("utf-8", errors="replace").encode())
        else:
            out.append(_random_doc(rng).encode())
    return out


#: Findings reported to the owners, each reproduced by a strict xfail test below:
#: (exception type, text in its message). Counted, not failed, by the fuzz runs, so
#: that the fuzzer keeps looking for new ones.
KNOWN: dict[str, list[tuple[type[Exception], str]]] = {
}


def _fuzz(tmp_path: Path, seed_text: str, n: int, load: Callable[[Path], Any],
          error: type[Exception], seed: int, name: str = "") -> tuple[int, int]:
    rng = np.random.default_rng(seed)
    p = tmp_path / "doc.toml"
    ok = bad = 0
    for i, doc in enumerate(documents(rng, seed_text, n)):
        p.write_bytes(doc)
        try:
            load(p)
        except error as exc:
            assert str(exc).strip(), f"document {i}: empty error message"
            bad += 1
        except Exception as exc:
            if any(isinstance(exc, t) and text in str(exc) for t, text in KNOWN.get(name, [])):
                bad += 1
                continue
            # a new finding: show the document
            raise AssertionError(
                f"document {i} raised {type(exc).__name__}: {exc}\n{doc!r}") from exc
        else:
            ok += 1
    return ok, bad


@pytest.mark.parametrize("n", N)
def test_harness(tmp_path: Path, n: int) -> None:
    text = default_harness_path().read_text()
    ok, bad = _fuzz(tmp_path, text, n, load_harness, HarnessError, 31, "harness")
    assert bad > n // 2 and ok > 0


@pytest.mark.parametrize("n", N)
def test_geometry(tmp_path: Path, n: int) -> None:
    from importlib import resources

    text = (resources.files("sim_server.aero") / "data" / "platform_6u.toml").read_text()
    ok, bad = _fuzz(tmp_path, text, n, load_geometry, GeometryError, 32)
    assert bad > n // 4 and ok > 0


PARAMS_DOC = """\
[spacecraft]
mass_kg = 14.0
inertia_B_kgm2 = [[0.466, 0.0, 0.0], [0.0, 0.432, 0.0], [0.0, 0.0, 0.139]]
dr_cog_B_m = [0.0, 0.02, 0.0]
n_SA_B = [0.0, -1.0, 0.0]
C_RW = [[-0.866, 0.866, 0.0, 0.0], [0.0, 0.0, -0.866, 0.866], [0.5, 0.5, 0.5, 0.5]]
wheel_torque_max_Nm = 1.5e-3
voltage_min_V = 1000.0
voltage_max_V = 3000.0
eta_c = 0.33
dissociation = true
"""


@pytest.mark.parametrize("n", N)
def test_spacecraft_params(tmp_path: Path, n: int) -> None:
    ok, bad = _fuzz(tmp_path, PARAMS_DOC, n, SpacecraftParams.from_toml, ParamsError, 33)
    assert bad > n // 4 and ok > 0


SCHEDULE_DOC = """\
[scenario]
name = "fuzz"

[[faults]]
kind = "sensor_bias"
target = "gyro"
start_s = 20.0
duration_s = 10.0
params = { bias = [1e-3, 0, 0] }

[[faults]]
id = "storm"
kind = "density_scale"
target = "atmosphere"
start_s = 5
[faults.params]
k = 2.5

[[faults]]
kind = "uart_byte_errors"
target = "uart1"
params = { rate = 0.01, mode = "flip" }
"""


@pytest.mark.parametrize("n", N)
def test_fault_schedule(tmp_path: Path, n: int) -> None:
    def load(p: Path) -> FaultSchedule:
        try:
            text = p.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:  # the scenario loader's job; mirrored here
            raise FaultError(f"{p}: not UTF-8: {exc}") from None
        return FaultSchedule.from_toml(text, str(p))

    ok, bad = _fuzz(tmp_path, SCHEDULE_DOC, n, load, FaultError, 34)
    assert bad > n // 4 and ok > 0


def _load_scenario(p: Path) -> Any:
    cfg = load_scenario(p)
    return epoch_of(cfg), spacecraft_of(cfg)


def _load_params(p: Path) -> Any:
    return SpacecraftParams.from_toml(p)


@pytest.mark.parametrize(("load", "error"), [
    pytest.param(load_harness, HarnessError, id="harness"),
    pytest.param(load_geometry, GeometryError, id="geometry"),
    pytest.param(_load_params, ParamsError, id="params"),
    pytest.param(_load_scenario, ScenarioError, id="scenario"),
])
def test_invalid_utf8_gives_the_loader_error(tmp_path: Path, load: Callable[[Path], Any],
                                             error: type[Exception]) -> None:
    p = tmp_path / "latin1.toml"
    p.write_bytes("name = \"Gr\u00fc\u00dfe\"\n".encode("latin-1"))  # not UTF-8
    with pytest.raises(error, match=r"latin1\.toml"):
        load(p)


def test_harness_tiny_rate_gives_a_harness_error() -> None:
    text = default_harness_path().read_text()
    gyro = "[devices.gyro]\nkind = \"mpu3300\"\nbus = \"can0\"\naddress = 10\nrate_Hz = 10.0"
    assert gyro in text
    text = text.replace(gyro, gyro.replace("rate_Hz = 10.0", "rate_Hz = 1e-300"))
    with pytest.raises(HarnessError, match="rate_Hz"):
        parse_harness(text, "h.toml")


@pytest.mark.parametrize("n", N)
def test_scenario(tmp_path: Path, n: int) -> None:
    text = scenario_path("S2").read_text()
    ok, bad = _fuzz(tmp_path, text, n, _load_scenario, ScenarioError, 35, "scenario")
    assert bad > n // 4 and ok > 0
