"""The on-board install: the base distribution alone in a fresh venv runs the FSW.

The wheel built from this checkout is installed without extras into a new virtualenv
(from a wheelhouse of the base dependencies that the first run on a machine downloads
into the cache, so later runs need no index; it skips only when pip cannot reach the
index to fill it); there
``vleo-hil fsw --help`` works, ``vleo-hil up`` says which extra it needs, and the FSW runs
cycles on recorded frames (tests/data/replay_fsw_frames.py on tests/data/
fsw_can0_rx_1s.asc) with the same actuator commands as the full development install.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
#: what the OBC must not carry (the extras' heavy packages) nor import
HEAVY = {"scipy", "numba", "llvmlite", "pyarrow", "dask", "matplotlib", "pymsis", "filterpy"}
NOT_IMPORTED = HEAVY | {"sim_server", "ground"}
#: pip's messages when it cannot reach an index (the only reason to skip)
_OFFLINE = ("NewConnectionError", "Network is unreachable", "Temporary failure in name "
            "resolution", "Could not fetch URL", "ConnectTimeoutError", "ProxyError")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _run(cmd: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=env, check=False)


def _replay(python: str, cwd: Path) -> dict[str, object]:
    r = _run([python, "-I", str(DATA / "replay_fsw_frames.py"),
              str(DATA / "fsw_can0_rx_1s.asc"), str(_free_port())], cwd, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    out: dict[str, object] = json.loads(r.stdout.strip().splitlines()[-1])
    return out


def _wheelhouse(tmp: Path) -> Path:
    """The base dependencies' wheels, downloaded once per machine (and per dependency
    list and interpreter) into the cache, so later runs install without the index."""
    with (ROOT / "pyproject.toml").open("rb") as f:
        deps = tomllib.load(f)["project"]["dependencies"]
    key = hashlib.sha256("\n".join([*deps, sys.version, sys.platform]).encode()).hexdigest()
    cache = Path(os.environ.get("VLEO_HIL_CACHE") or Path.home() / ".cache" / "vleo-hil")
    house = cache / f"wheelhouse-{key[:16]}"
    if (house / ".complete").exists():
        return house
    part = Path(tempfile.mkdtemp(prefix="wheelhouse-", dir=tmp))
    r = _run([sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:",
              "--dest", str(part), *deps], tmp, timeout=900)
    if r.returncode != 0 and any(s in r.stderr for s in _OFFLINE):
        pytest.skip(f"pip cannot reach the package index: {r.stderr.strip()[-300:]}")
    assert r.returncode == 0, r.stderr[-3000:]
    (part / ".complete").touch()
    house.parent.mkdir(parents=True, exist_ok=True)
    with contextlib.suppress(OSError):  # another run made it meanwhile: use theirs
        shutil.move(str(part), str(house))
    return house


@pytest.fixture(scope="module")
def base_venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("base_install")
    r = _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
              "--no-build-isolation", "-w", str(tmp / "dist"), str(ROOT)], tmp)
    assert r.returncode == 0, r.stderr[-3000:]
    (wheel,) = (tmp / "dist").glob("vleo_hil-*.whl")
    venv = tmp / "venv"
    r = _run([sys.executable, "-m", "venv", str(venv)], tmp)
    assert r.returncode == 0, r.stderr
    r = _run([str(venv / "bin" / "pip"), "install", "--quiet", "--no-index", "--find-links",
              str(_wheelhouse(tmp)), str(wheel)], tmp, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return venv


@pytest.mark.timeout(900)  # pip and venv on a loaded 2-core machine: minutes
def test_base_install_has_no_heavy_package(base_venv: Path) -> None:
    r = _run([str(base_venv / "bin" / "pip"), "list", "--format=json"], base_venv)
    names = {p["name"].lower().replace("-", "_") for p in json.loads(r.stdout)}
    assert {"numpy", "python_can", "eclipse_zenoh", "pymavlink", "pyserial"} <= names
    assert names & HEAVY == set()


def test_fsw_help_and_up_names_the_extra(base_venv: Path, tmp_path: Path) -> None:
    exe = str(base_venv / "bin" / "vleo-hil")
    r = _run([exe, "fsw", "--help"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "--zenoh-connect" in r.stdout
    r = _run([exe, "up", "--duration", "1", "--run-dir", str(tmp_path / "run")], tmp_path)
    assert r.returncode == 2
    assert "needs the extra 'sim'" in r.stderr and "pip install 'vleo-hil[sim,ground]'" \
        in r.stderr, r.stderr
    r = _run([exe, "harness", "check"], tmp_path)
    assert r.returncode == 0 and "OK" in r.stdout, r.stderr


def test_fsw_cycles_on_recorded_frames_as_the_full_install_does(base_venv: Path,
                                                                  tmp_path: Path) -> None:
    base = _replay(str(base_venv / "bin" / "python"), tmp_path)
    assert str(base["fsw_file"]).startswith(str(base_venv))  # the installed copy ran
    assert set(base["modules"]) & NOT_IMPORTED == set()  # type: ignore[arg-type]
    accepted = base["accepted"]
    assert isinstance(accepted, dict)
    can_devices = ("gyro", "wheel_1", "wheel_2", "wheel_3", "wheel_4", "magnetorquer",
                   "sun_sensor_1", "sun_sensor_2", "magnetometer", "ppu")
    assert all(accepted[d] > 0 for d in can_devices), accepted
    assert base["rejected"] == {}
    assert base["frames_rx"] == {"can0": base["frames_replayed"], "uart1": 0, "uart2": 0,
                                 "uart3": 0}
    assert base["cycles"] == 11 and int(base["commands_sent"]) > 0  # type: ignore[call-overload]
    # the independent reference: the development install on the same frames
    full = _replay(sys.executable, tmp_path)
    assert str(full["fsw_file"]).startswith(str(ROOT))
    assert base["command_digest"] == full["command_digest"]
    assert base["commands_sent"] == full["commands_sent"]
