"""The other ways to run the testbed: real time, Ctrl-C, and each process alone."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest

from vleo_hil.zenoh_session import free_tcp_port, loopback_endpoint


def vleo(*args: str) -> list[str]:
    return [sys.executable, "-m", "testbed.cli", *args]


ENV = dict(os.environ, PYTHONUNBUFFERED="1")


@pytest.mark.timeout(300)
def test_realtime_run_is_paced_and_reports_overruns(tmp_path: Path) -> None:
    """10 simulated seconds at 5x real time take at least 2 wall seconds of simulation."""
    r = subprocess.run(
        vleo("up", "--realtime", "--speed", "5", "--duration", "10", "--fidelity", "fast",
             "--run-dir", str(tmp_path), "--no-console", "--quiet"),
        capture_output=True, text=True, timeout=240, cwd=tmp_path, env=ENV)
    assert r.returncode == 0, r.stdout[-3000:]
    s = json.loads((tmp_path / "summary.json").read_text())["sim"]
    assert s["sim_time_s"] == pytest.approx(10.0, abs=0.11)
    assert s["wall_time_s"] >= 10.0 / 5 * 0.95  # paced, never faster than asked
    assert "overruns" in s and s["jitter"]["wakeups"] >= 99
    assert "deadline overruns" in r.stdout


@pytest.mark.timeout(300)
def test_ctrl_c_stops_all_three_cleanly(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        vleo("up", "--lockstep", "--fidelity", "fast", "--run-dir", str(tmp_path),
             "--no-console"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path, env=ENV)
    assert proc.stdout is not None
    lines = []
    for line in proc.stdout:
        lines.append(line)
        m = re.search(r"\[up\] t =\s+([\d.]+)", line)
        if m and float(m.group(1)) > 2.0:
            break
    children = psutil.Process(proc.pid).children(recursive=True)
    assert len(children) >= 3
    proc.send_signal(signal.SIGINT)  # what a terminal Ctrl-C sends to the supervisor
    rest, _ = proc.communicate(timeout=120)
    out = "".join(lines) + rest
    assert proc.returncode == 130, out[-3000:]
    assert "interrupted: stopping simulator, flight software, ground" in out
    assert "run summary" in out and "FAILED" not in out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["interrupted"] is True
    # every process wrote its own summary on the way out: they stopped cleanly
    assert s["sim"] and s["fsw"] and s["ground"]
    for c in children:
        assert not c.is_running() or c.status() == psutil.STATUS_ZOMBIE


@pytest.mark.timeout(300)
def test_each_process_runs_alone(tmp_path: Path) -> None:
    """`vleo-hil sim` as router + `vleo-hil fsw` joining it: a lockstep run of 5 s."""
    ep = loopback_endpoint(free_tcp_port())
    sim = subprocess.Popen(
        vleo("sim", "--zenoh-listen", ep, "--lockstep", "--duration", "5", "--fidelity",
             "fast"), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=tmp_path, env=ENV)
    fsw = subprocess.Popen(
        vleo("fsw", "--zenoh-connect", ep, "--lockstep", "--no-ground"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path, env=ENV)
    sout, _ = sim.communicate(timeout=240)
    fout, _ = fsw.communicate(timeout=60)
    assert sim.returncode == 0, sout[-2000:]
    assert fsw.returncode == 0, fout[-2000:]
    ssum = json.loads(next(x for x in sout.splitlines() if x.startswith("VLEO-SUMMARY"))
                      .split(" ", 2)[2])
    fsum = json.loads(next(x for x in fout.splitlines() if x.startswith("VLEO-SUMMARY"))
                      .split(" ", 2)[2])
    assert ssum["sim_time_s"] == pytest.approx(5.0)
    assert fsum["cycles"] == 50
    assert sum(fsum["accepted"].values()) == sum(ssum["served"].values())


@pytest.mark.timeout(300)
def test_a_killed_supervisor_leaves_no_process_behind(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        vleo("up", "--lockstep", "--fidelity", "fast", "--run-dir", str(tmp_path),
             "--no-console"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path, env=ENV)
    assert proc.stdout is not None
    for line in proc.stdout:
        m = re.search(r"\[up\] t =\s+([\d.]+)", line)
        if m and float(m.group(1)) > 1.0:
            break
    children = psutil.Process(proc.pid).children(recursive=True)
    assert len(children) >= 3
    proc.kill()  # SIGKILL: no handler runs in the supervisor
    proc.wait(timeout=30)
    _gone, alive = psutil.wait_procs(children, timeout=60)
    assert alive == [], [c.cmdline() for c in alive]
