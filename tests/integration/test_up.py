"""`vleo-hil up` end to end: real processes, real Zenoh, real python-can, real MAVLink."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

ROOT = Path(__file__).resolve().parents[2]


def vleo(*args: str) -> list[str]:
    return [sys.executable, "-m", "testbed.cli", *args]


def run_up(tmp: Path, duration: float, *extra: str, timeout: float = 300) -> tuple[
        subprocess.CompletedProcess[str], dict]:
    proc = subprocess.run(
        vleo("up", "--lockstep", "--duration", str(duration), "--run-dir", str(tmp),
             "--no-console", "--quiet", *extra),
        capture_output=True, text=True, timeout=timeout, cwd=tmp,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    summary = json.loads((tmp / "summary.json").read_text())
    return proc, summary


def descendants_alive(pids: list[int]) -> list[int]:
    alive = []
    for pid in pids:
        try:
            p = psutil.Process(pid)
            if p.status() != psutil.STATUS_ZOMBIE:
                alive.append(pid)
        except psutil.NoSuchProcess:
            pass
    return alive


@pytest.mark.long
@pytest.mark.timeout(600)
def test_up_lockstep_600_s_finishes_with_a_summary(tmp_path: Path) -> None:
    """The acceptance run: 600 simulated seconds, exit 0, a full summary."""
    proc, s = run_up(tmp_path, 600, "--fidelity", "full")
    out = proc.stdout
    assert proc.returncode == 0, out[-3000:]
    for label in ("simulated time", "wall time", "real-time factor", "deadline overruns",
                  "per device", "frames rejected"):
        assert label in out, label
    assert s["sim"]["sim_time_s"] == pytest.approx(600.0)
    assert s["fsw"]["cycles"] == 6000
    # every frame the emulators sent was accepted by the FSW, none rejected
    for dev, n in s["sim"]["served"].items():
        assert n > 0, dev
        assert s["fsw"]["accepted"][dev] == n, dev
    assert sum(s["sim"]["rejected"].values()) == 0
    assert sum(s["fsw"]["rejected"].values()) == 0
    # the ground heard the spacecraft at 1 Hz
    assert s["ground"]["heartbeats"] >= 550
    assert s["ground"]["attitude_messages"] >= 550
    # the closed loop did close: NOMINAL mode (VNB acquired, fsw/modes.py) with, every
    # control cycle, 4 wheel commands, one dipole and one PPU command (fsw/gnc/)
    assert s["fsw"]["mode"] == "NOMINAL"
    assert s["fsw"]["commands_sent"] == 6 * 600
    # the telemetry downlink is sent after the ack, off the tick's chain (fsw/app.py,
    # docs/tick_budget.md), and the ground archived every frame the FSW made, in order
    steps = s["fsw"]["downlink_steps"]
    assert steps["after_ack"] > 0.5 * (steps["after_ack"] + steps["in_cycle"])
    rec = json.loads((tmp_path / "reconcile.json").read_text())
    assert rec["ok"] and rec["downlink"]["made"] == rec["downlink"]["archived"] > 0
    assert rec["downlink"]["lost"] == rec["downlink"]["reordered"] == 0


@pytest.mark.timeout(600)
def test_lockstep_runs_are_deterministic(tmp_path: Path) -> None:
    """Two lockstep runs with the same seed give byte-identical FSW commands."""
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    pa, sa = run_up(a, 60, "--fidelity", "fast")
    pb, sb = run_up(b, 60, "--fidelity", "fast")
    assert pa.returncode == 0 and pb.returncode == 0, pa.stdout[-2000:] + pb.stdout[-2000:]
    ca = (a / "fsw_commands.jsonl").read_text()
    cb = (b / "fsw_commands.jsonl").read_text()
    lines = [json.loads(line) for line in ca.splitlines()]
    assert sum(1 for c in lines if c["type"] == "WheelCommand") == 4 * 60
    assert len(lines) == 6 * 60
    assert ca == cb
    assert sa["fsw"]["command_digest"] == sb["fsw"]["command_digest"]
    # and the commands are not trivially zero: the controller acted
    torques = [abs(c["torque_Nm"]) for c in lines if c["type"] == "WheelCommand"]
    assert max(torques) > 1e-6


@pytest.mark.timeout(300)
def test_killing_the_fsw_stops_everything_and_says_so(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        vleo("up", "--lockstep", "--run-dir", str(tmp_path), "--no-console",
             "--fidelity", "fast"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert proc.stdout is not None
    lines: list[str] = []
    # wait (on the supervisor's own progress output) until the loop is running
    for line in proc.stdout:
        lines.append(line)
        m = re.search(r"\[up\] t =\s+([\d.]+)", line)
        if m and float(m.group(1)) > 5.0:
            break
    children = psutil.Process(proc.pid).children(recursive=True)
    roles = {}
    for c in children:
        cmd = c.cmdline()
        for role in ("sim", "fsw", "ground"):
            if role in cmd[3:4]:
                roles[role] = c.pid
    assert set(roles) == {"sim", "fsw", "ground"}, [c.cmdline() for c in children]
    os.kill(roles["fsw"], signal.SIGKILL)
    rest, _ = proc.communicate(timeout=120)
    out = "".join(lines) + rest
    assert proc.returncode == 1, out[-3000:]
    assert re.search(rf"FAILED: fsw \(pid {roles['fsw']}\) killed by SIGKILL", out), out[-3000:]
    time.sleep(0)  # processes were waited for by the supervisor; nothing left behind:
    assert descendants_alive([c.pid for c in children]) == []


@pytest.mark.timeout(120)
def test_bad_harness_is_reported_before_anything_starts(tmp_path: Path) -> None:
    bad = tmp_path / "h.toml"
    text = (ROOT / "vleo_hil" / "data" / "harness_default.toml").read_text()
    bad.write_text(text.replace('bus = "can0"\naddress = 22', 'bus = "can9"\naddress = 22'))
    proc = subprocess.run(vleo("up", "--harness", str(bad), "--duration", "1"),
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 2
    assert re.search(r"h\.toml:\d+: devices\.wheel_2\.bus: unknown bus 'can9'", proc.stderr)


def test_fsw_never_imports_the_simulator() -> None:
    """The flight software must run on an OBC without the truth model."""
    offenders = []
    for path in (ROOT / "fsw").rglob("*.py"):
        text = path.read_text()
        if re.search(r"^\s*(from|import)\s+sim_server\b", text, re.M):
            offenders.append(str(path.relative_to(ROOT)))
    for path in (ROOT / "drivers").rglob("*.py"):
        text = path.read_text()
        if re.search(r"^\s*(from|import)\s+sim_server\b", text, re.M):
            offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []
    # and at run time: importing the FSW application pulls in no simulator module
    code = ("import sys, fsw.app; bad = [m for m in sys.modules if m.startswith('sim_server')];"
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
