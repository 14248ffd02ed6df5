"""`up --realtime --rt-priority N` puts the run's Zenoh router (in the supervisor) under
SCHED_FIFO with the simulator and the FSW: the router is on every sample's path, and a
CPU-bound job once starved it while both ends kept running. The supervisor's main thread
and the ground stay ordinary."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCHED_OTHER, SCHED_FIFO = 0, 1


def _policies(pid: int) -> dict[int, tuple[str, int]]:
    """Thread id -> (name, scheduling policy) of a process, from /proc (stat field 41)."""
    out: dict[int, tuple[str, int]] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
            name = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
        except OSError:  # the thread ended meanwhile
            continue
        out[int(tid)] = (name, int(stat.rsplit(")", 1)[1].split()[38]))
    return out


def _children(pid: int) -> list[int]:
    text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    return [int(x) for x in text.split()]


def _permitted() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


@pytest.mark.long
@pytest.mark.timeout(300)
@pytest.mark.skipif(not _permitted(), reason="SCHED_FIFO not permitted for this user")
def test_rt_priority_covers_the_router_not_the_supervisor_or_the_ground(
        tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "testbed.cli", "up", "--realtime", "--speed", "1",
         "--duration", "120", "--rt-priority", "10", "--no-console",
         "--run-dir", str(tmp_path)], cwd=ROOT, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines: list[str] = []
    try:
        assert proc.stdout is not None
        for line in proc.stdout:  # the three processes are started after this line
            lines.append(line)
            if "every thread under SCHED_FIFO" in line and line.startswith("[fsw]"):
                break
        else:
            pytest.fail("".join(lines[-40:]))
        sup = _policies(proc.pid)
        assert sup[proc.pid][1] == SCHED_OTHER, sup  # the main thread starts the children
        fifo = [name for name, pol in sup.values() if pol == SCHED_FIFO]
        assert fifo, f"no supervisor thread under SCHED_FIFO: {sup}"
        # the router's network threads (Zenoh's rx/tx runtimes) among them
        assert any(n.startswith("rx-") for n in fifo), sup
        assert any(n.startswith("tx-") for n in fifo), sup
        kids = {k: _policies(k) for k in _children(proc.pid)}
        cmdlines = {k: Path(f"/proc/{k}/cmdline").read_bytes().split(b"\0") for k in kids}
        ground = [k for k, c in cmdlines.items() if b"ground" in c]
        assert len(ground) == 1, cmdlines
        assert all(pol == SCHED_OTHER for _n, pol in kids[ground[0]].values())
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
