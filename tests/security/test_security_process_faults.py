"""Process faults (threat class 8), through the real ``vleo-hil up``.

* The FSW stopped with ``SIGSTOP`` for 10 s: the supervisor names the FSW as hung
  (not the simulator, whose lockstep wait merely notices), ends it and fails the run;
  with ``--restart fsw`` it restarts the FSW and the run ends normally (no deadlock).
* A full disk under the run directory (a 1 MiB tmpfs, root only): the child that
  fails to write exits (no hang), the run ends with a FAILED line naming it, and
  ``summary.json`` is valid JSON (written into the space reserved at the start).
* Unit level: the watch's verdicts (stopped process, unanswered tick, missing tick).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from testbed.watchdog import ChildWatch, process_state
from vleo_hil.clock import WallTimer
from vleo_hil.lockstep_wire import encode_ack, encode_tick


class _Up:
    """A running ``vleo-hil up``: its output lines, read on a thread."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "testbed.cli", "up", *args], stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, start_new_session=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.lines: list[str] = []
        self._seen = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._seen:
                self.lines.append(line)
                self._seen.notify_all()

    def wait_for(self, pattern: str, timeout_s: float) -> str:
        rx = re.compile(pattern)
        timer = WallTimer()
        with self._seen:
            while True:
                for line in self.lines:
                    if rx.search(line):
                        return line
                left = timeout_s - timer.elapsed_s()
                if left <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    raise AssertionError(f"no {pattern!r} in:\n" + "".join(self.lines[-40:]))
                self._seen.wait(min(left, 1.0))

    def child_pid(self, role: str) -> int:
        for c in psutil.Process(self.proc.pid).children():
            cmd = c.cmdline()
            if len(cmd) > 3 and cmd[1:4] == ["-m", "testbed.cli", role]:
                return int(c.pid)
        raise AssertionError(f"no {role} child")

    def finish(self, timeout_s: float) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        finally:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
            self._reader.join(timeout=10)

    @property
    def text(self) -> str:
        return "".join(self.lines)


def _stop_fsw_for(up: _Up, seconds: float) -> threading.Timer:
    up.wait_for(r"\[up\] t = ", 180)  # the lockstep runs (progress from the simulator)
    pid = up.child_pid("fsw")
    os.kill(pid, signal.SIGSTOP)

    def cont() -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)

    t = threading.Timer(seconds, cont)
    t.start()
    return t


@pytest.mark.timeout(400)
def test_sigstop_of_the_fsw_is_reported_as_the_fsw_hanging(tmp_path: Path) -> None:
    up = _Up("--lockstep", "--duration", "3600", "--fidelity", "fast", "--no-console",
             "--run-dir", str(tmp_path))
    cont = None
    try:
        cont = _stop_fsw_for(up, 10.0)
        rc = up.finish(240)
    finally:
        if cont is not None:
            cont.cancel()
        up.finish(30)
    assert rc == 1, up.text[-3000:]
    failed = up.wait_for(r"\[up\] FAILED:", 1)
    assert re.search(r"FAILED: fsw hung: stopped|FAILED: fsw \(pid \d+\) hung: stopped", failed), \
        failed
    s = json.loads((tmp_path / "summary.json").read_text())
    assert "stopped" in s["hung"]["fsw"] and "sim" not in s["hung"]
    assert s["failure"].startswith("fsw")


@pytest.mark.long
@pytest.mark.timeout(400)
def test_sigstop_of_the_fsw_with_restart_fsw_ends_normally(tmp_path: Path) -> None:
    # long enough that the stop lands well before the final tick on a fast machine
    up = _Up("--lockstep", "--duration", "90", "--fidelity", "fast", "--no-console",
             "--restart", "fsw", "--run-dir", str(tmp_path))
    cont = None
    try:
        cont = _stop_fsw_for(up, 10.0)
        rc = up.finish(300)
    finally:
        if cont is not None:
            cont.cancel()
        up.finish(30)
    assert rc == 0, up.text[-3000:]
    assert re.search(r"\[up\] fsw \(pid \d+\) hung: stopped .*: restarting it", up.text)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["restarts"] == {"fsw": 1} and s["failure"] is None
    assert s["sim"]["sim_time_s"] == pytest.approx(90.0)


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if os.getuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


@pytest.mark.timeout(400)
def test_full_disk_fails_the_run_clearly_with_a_valid_summary(small_disk: Path) -> None:
    run = small_disk / "run"
    up = _Up("--lockstep", "--duration", "600", "--fidelity", "fast", "--no-console",
             "--run-dir", str(run))
    rc = up.finish(300)
    assert rc == 1, up.text[-3000:]
    failed = up.wait_for(r"\[up\] FAILED:", 1)
    assert re.search(r"FAILED: (fsw|ground|sim)", failed), failed
    assert "No space left" in up.text or "Errno 28" in up.text
    s = json.loads((run / "summary.json").read_text())
    assert s["failure"] and s["failure"].split()[0] in ("fsw", "ground", "sim")
    assert "Traceback" not in "".join(ln for ln in up.lines if ln.startswith("[up]"))


# ---------------------------------------------------------------- the watch itself
class _Sample:
    def __init__(self, payload: bytes) -> None:
        self.payload = payload


def _tick(seq: int, final: bool = False) -> _Sample:
    return _Sample(encode_tick(seq, seq * 100_000_000, {}, final))


def _ack(seq: int) -> _Sample:
    return _Sample(encode_ack(seq, seq * 100_000_000, {}, 1000))


def test_watch_names_the_fsw_for_an_unanswered_tick_and_the_sim_for_a_missing_one() -> None:
    w = ChildWatch(lockstep=True, stop_timeout_s=5.0, hang_timeout_s=0.0)
    pids = {"sim": os.getpid(), "fsw": os.getpid()}
    assert w.verdict(pids) is None  # no tick yet: nothing to judge
    w.on_tick(_tick(1))
    assert w.verdict(pids) is None  # no ack yet: a booting FSW is not judged
    w.on_ack(_ack(1))
    v = w.verdict(pids)
    assert v is not None and v[0] == "sim" and "no tick" in v[1]
    w.on_tick(_tick(2))
    v = w.verdict(pids)
    assert v is not None and v[0] == "fsw" and "tick 2 not acknowledged" in v[1]
    w.on_ack(_ack(2))
    w.on_tick(_tick(3, final=True))
    assert w.verdict(pids) is None  # the final tick: the run is ending
    w.reset()
    assert w.verdict(pids) is None
    w.on_tick(_Sample(b"garbage"))
    assert w.verdict(pids) is None


def test_watch_sees_a_stopped_process() -> None:
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        w = ChildWatch(lockstep=False, stop_timeout_s=0.0)
        assert w.verdict({"fsw": child.pid}) is None
        os.kill(child.pid, signal.SIGSTOP)
        timer = WallTimer()
        while process_state(child.pid) != "T" and timer.elapsed_s() < 10:
            threading.Event().wait(0.01)
        v = w.verdict({"fsw": child.pid})
        assert v is not None and v[0] == "fsw" and "stopped" in v[1]
        assert w.blame({"fsw": child.pid}) is not None
    finally:
        child.kill()
        child.wait()
    assert process_state(child.pid) is None


@pytest.mark.timeout(300)
def test_a_child_raising_after_zenoh_is_open_exits_and_the_run_fails_naming_it(
        tmp_path: Path) -> None:
    """The simulator's Zenoh session is open when its UART link refuses the harness
    ``device`` path (a file is already there): the simulator exits (code 70, no hang),
    ``up --duration 5`` ends with FAILED naming the simulator, and summary.json says so."""
    from vleo_hil.harness import default_harness_path

    taken = tmp_path / "ttyST"
    taken.write_text("someone's file")
    text = default_harness_path().read_text()
    old = '[buses.uart1]\ntype = "uart"\ninterface = "pty"\n'
    assert old in text
    h = tmp_path / "harness.toml"
    h.write_text(text.replace(old, old + f'device = "{taken}"\n', 1))
    up = _Up("--lockstep", "--duration", "5", "--fidelity", "fast", "--no-console",
             "--harness", str(h), "--run-dir", str(tmp_path / "run"))
    rc = up.finish(240)
    assert rc == 1, up.text[-3000:]
    failed = up.wait_for(r"\[up\] FAILED:", 1)
    assert re.search(r"FAILED: sim \(pid \d+\) exited with code 70", failed), failed
    assert "already exists" in up.text
    assert taken.read_text() == "someone's file"
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["failure"].startswith("sim")
