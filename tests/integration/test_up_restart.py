"""`vleo-hil up --restart fsw`: the supervisor restarts a flight software that died.

The FSW is SIGKILLed in NOMINAL during a lockstep run; the supervisor says so, starts
it again with the same on-board store, the simulator (``--fsw-rejoin``) waits for its
hello, and the new FSW boots SAFE -> ACQUIRE -> NOMINAL; the run then ends normally
at ``--duration`` with exit 0 and the restart in the summary. Synchronisation on the
supervisor's output lines only.
"""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import psutil
import pytest

from fsw.storage import STORE_FILE, decode_state
from vleo_hil.clock import WallTimer

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.long
@pytest.mark.timeout(400)
def test_up_restarts_a_killed_fsw_which_comes_back_to_nominal(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "testbed.cli", "up", "--lockstep", "--duration", "400",
         "--fidelity", "fast", "--no-console", "--run-dir", str(tmp_path), "--restart", "fsw",
         "--scenario", "S1", "--set", "orbit.attitude0=vnb"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines: queue.SimpleQueue[str | None] = queue.SimpleQueue()
    seen: list[str] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.put(line.rstrip("\n"))
        lines.put(None)

    threading.Thread(target=read, daemon=True).start()

    def wait_for(pattern: str, timeout_s: float = 240.0) -> re.Match[str]:
        rx = re.compile(pattern)
        timer = WallTimer()
        while timer.elapsed_s() < timeout_s:
            try:
                line = lines.get(timeout=1.0)
            except queue.Empty:
                continue
            if line is None:
                break
            seen.append(line)
            m = rx.search(line)
            if m:
                return m
        raise AssertionError(f"no line matching {pattern!r}; last: {seen[-15:]}")

    try:
        wait_for(r"^\[fsw\] .*mode ACQUIRE -> NOMINAL")
        # the on-board store is output: polled (with a deadline) until it holds a NOMINAL
        # save, written every 60 s of flight time
        store, saved, timer = tmp_path / "fsw_store" / STORE_FILE, None, WallTimer()
        while saved is None or saved.mode != "NOMINAL":
            assert timer.elapsed_s() < 180 and proc.poll() is None, seen[-20:]
            threading.Event().wait(0.1)
            try:
                saved = decode_state(store.read_bytes())
            except (OSError, ValueError):
                saved = None
        fsw = [c for c in psutil.Process(proc.pid).children()
               if "fsw" in c.cmdline()[3:5]]
        assert len(fsw) == 1, [c.cmdline() for c in psutil.Process(proc.pid).children()]
        fsw[0].send_signal(signal.SIGKILL)
        m = wait_for(r"^\[up\] fsw \(pid (\d+)\) killed by SIGKILL: restarting it \(1/3\)")
        assert int(m.group(1)) == fsw[0].pid
        m = wait_for(r"^\[fsw\] fsw: store .*: restored orbit-control state saved at "
                     r"t = ([\d.]+) s in (\w+) \(boot (\d+)\)")
        assert m.group(2) == "NOMINAL" and m.group(3) == "2"
        wait_for(r"^\[fsw\] .*mode SAFE -> ACQUIRE")
        wait_for(r"^\[fsw\] .*mode ACQUIRE -> NOMINAL")
        rc = proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=60)
    while (line := lines.get(timeout=10)) is not None:
        seen.append(line)
    assert rc == 0, seen[-30:]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["restarts"] == {"fsw": 1} and s["failure"] is None
    assert s["sim"]["sim_time_s"] == pytest.approx(400.0)
    assert s["fsw"]["mode"] == "NOMINAL"
    assert any("restarts           fsw 1" in x for x in seen)
