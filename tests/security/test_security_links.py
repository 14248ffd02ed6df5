"""Security through the real processes: replay across boots and runs, fail-closed
signing, and what a killed run leaves behind.

``test_replay_across_fsw_restart_and_runs``: run 1 is ``vleo-hil up --restart fsw``
with the console on. Signed commands (the test's own stream, signed with the run's
key, as an attacker who captured them on the loopback would have them) are accepted;
the FSW is SIGKILLed and restarted by the supervisor; the same datagrams are sent
again and rejected as replays while a fresh signed command passes (counters read from
the console, i.e. what the FSW reports in VLEO_LINK). The run's summary.json is 0600
and holds no console token, and the reconciliation does not say NOTHING LOST (the
killed boot's downlink log was cut). Run 2 (a new run dir, the same key) gets the same
captured datagrams and rejects them too.

``test_fsw_without_key_refuses_to_start``: ``vleo-hil fsw`` without a key file exits
with an error naming ``--unsigned``.
"""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

import psutil
import pytest
from pymavlink.dialects.v20 import common as mavcommon

from icd.signing import read_key

VLEO = str(Path(sys.executable).with_name("vleo-hil"))
MAV_CMD_PING = 42153


class Sender:
    """Signed COMMAND_LONG frames on a stream of the test's own (system ``sysid``)."""

    def __init__(self, key: bytes, sysid: int) -> None:
        self.mav = mavcommon.MAVLink(None, srcSystem=sysid, srcComponent=191)
        self.mav.signing.secret_key = key
        self.mav.signing.sign_outgoing = True
        self.mav.signing.timestamp = int((time.time() - 1_420_070_400) * 1e5)

    def frame(self) -> bytes:
        raw = bytes(self.mav.command_long_encode(1, 1, MAV_CMD_PING, 0, 0, 0, 0, 0, 0, 0, 0)
                    .pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return raw


class Run:
    """One ``vleo-hil up`` with its output lines and the addresses it prints."""

    def __init__(self, cwd: Path, run_dir: Path, *args: str) -> None:
        self.proc = subprocess.Popen(
            [VLEO, "up", "--lockstep", "--fidelity", "fast", "--aero", "flat",
             "--run-dir", str(run_dir), *args],
            cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True)
        self.lines: list[str] = []
        self.q: queue.Queue[str | None] = queue.Queue()
        self.got: dict[str, Any] = {}
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            if m := re.search(r"ground console: (http://[^/]+)/\?token=(\S+)", line):
                self.got["base"], self.got["token"] = m.group(1), m.group(2)
            if m := re.search(r"commands to ([\d.]+):(\d+)", line):
                self.got["cmd_addr"] = (m.group(1), int(m.group(2)))
            self.q.put(line)
        self.q.put(None)

    def wait_for(self, pattern: str, timeout_s: float = 120.0) -> re.Match[str]:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                line = self.q.get(timeout=1.0)
            except queue.Empty:
                continue
            if line is None:
                break
            if m := re.search(pattern, line):
                return m
        raise AssertionError(f"{pattern!r} not seen: {''.join(self.lines[-30:])}")

    def wait_got(self, key: str, timeout_s: float = 120.0) -> Any:
        end = time.monotonic() + timeout_s
        while key not in self.got and time.monotonic() < end and self.proc.poll() is None:
            time.sleep(0.05)  # polling period of the output reader
        assert key in self.got, "".join(self.lines[-30:])
        return self.got[key]

    def sc(self) -> dict[str, Any]:
        """The FSW's VLEO_LINK counters as the console shows them."""
        req = urllib.request.Request(self.got["base"] + "/api/snapshot",
                                     headers={"Authorization": f"Bearer {self.got['token']}"})
        with urllib.request.urlopen(req, timeout=10) as r:
            snap = json.loads(r.read())
        link = snap["link"]
        return {**link["sc"], "signing": link["signing"], "key_id": link["key_id"],
                "t_ns": snap["t_ns"]}

    def until(self, pred: Any, timeout_s: float = 60.0) -> dict[str, Any]:
        end = time.monotonic() + timeout_s
        sc: dict[str, Any] = {}
        while time.monotonic() < end:
            sc = self.sc()
            if pred(sc):
                return sc
            time.sleep(0.2)  # polling period of the console
        raise AssertionError(f"condition not met, last VLEO_LINK {sc}")

    def finish(self, timeout_s: float = 240.0) -> int:
        try:
            return self.proc.wait(timeout_s)
        finally:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.reader.join(10)


def _fsw_pid(root: int) -> int:
    procs = [c for c in psutil.Process(root).children(recursive=True)
             if "fsw" in c.cmdline()[2:4]]
    assert len(procs) == 1, [c.cmdline() for c in procs]
    return int(procs[0].pid)


@pytest.mark.long
@pytest.mark.timeout(420)
def test_replay_across_fsw_restart_and_runs(tmp_path: Path) -> None:
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    run1 = Run(tmp_path, tmp_path / "run1", "--duration", "150", "--restart", "fsw")
    try:
        run1.wait_for(r"\[fsw\] fsw: .*signing on \(key id ([0-9a-f]{8})\)")
        run1.wait_got("cmd_addr")
        run1.wait_got("base")
        key = read_key(tmp_path / "secrets" / "link.key")
        attacker_copy = Sender(key, sysid=254)
        captured = [attacker_copy.frame(), attacker_copy.frame()]
        for f in captured:
            tx.sendto(f, run1.got["cmd_addr"])
        sc = run1.until(lambda s: s.get("accepted", 0) >= 2)
        assert sc["signing"] is True and sc["rejected_replay"] == 0
        # the first boot has run a while (its device counts are more than one second's)
        run1.until(lambda s: s["t_ns"] >= 20 * 10**9)
        os.kill(_fsw_pid(run1.proc.pid), signal.SIGKILL)
        run1.wait_for(r"\[up\] fsw \(pid \d+\) killed by SIGKILL: restarting it")
        run1.wait_for(r"\[fsw\] fsw: .*signing on \(key id")
        # the new boot's counters start again: wait for its first VLEO_LINK
        run1.until(lambda s: s.get("accepted", 1) == 0 and s.get("tx_count", 10**9) < 10**6)
        for f in captured:
            tx.sendto(f, run1.got["cmd_addr"])
        fresh = Sender(key, sysid=253)
        tx.sendto(fresh.frame(), run1.got["cmd_addr"])
        sc = run1.until(lambda s: s["rejected_replay"] >= 2 and s["accepted"] >= 1)
        assert sc["rejected_replay"] == 2 and sc["accepted"] == 1, sc
        token = run1.got["token"]
        rc = run1.finish()
    finally:
        if run1.proc.poll() is None:
            os.killpg(run1.proc.pid, signal.SIGKILL)
    out1 = "".join(run1.lines)
    assert rc == 0, out1[-3000:]
    summary = tmp_path / "run1" / "summary.json"
    assert summary.stat().st_mode & 0o777 == 0o600
    assert (tmp_path / "run1" / "ground.sqlite").stat().st_mode & 0o077 == 0
    assert token not in summary.read_text()
    assert "NOTHING LOST" not in out1.split("reconcile")[-1], out1[-2000:]
    assert "log_cut" in out1 or "log cut" in out1, out1[-2000:]
    # per-device accepted counts are summed over the two boots (the killed one's from
    # its last per-second counts file): close to what the simulator served, never above
    s1 = json.loads(summary.read_text())
    served, last = s1["sim"]["served"], s1["fsw"]["accepted"]
    every = s1["fsw"]["accepted_all_boots"]
    assert len(s1["fsw"]["earlier_boots"]) == 1 and s1["fsw"]["earlier_boots"][0]["gyro"] > 0
    for dev, n in served.items():
        assert last[dev] < every[dev] <= n, (dev, last[dev], every[dev], n)
    assert every["gyro"] >= 0.95 * served["gyro"], (every, served)

    run2 = Run(tmp_path, tmp_path / "run2", "--duration", "15")
    try:
        run2.wait_for(r"\[fsw\] fsw: .*signing on")
        run2.wait_got("cmd_addr")
        run2.wait_got("base")
        for f in captured:
            tx.sendto(f, run2.got["cmd_addr"])
        sc = run2.until(lambda s: s.get("rejected_replay", 0) >= 2)
        assert sc["accepted"] == 0, sc
        rc = run2.finish()
    finally:
        tx.close()
        if run2.proc.poll() is None:
            os.killpg(run2.proc.pid, signal.SIGKILL)
    assert rc == 0, "".join(run2.lines)[-3000:]
    s2 = json.loads((tmp_path / "run2" / "summary.json").read_text())
    assert s2["fsw"]["link"]["rejected_replay"] == 2
    assert s2["fsw"]["link"]["commands_accepted"] == 0


def test_fsw_without_key_refuses_to_start(tmp_path: Path) -> None:
    proc = subprocess.run([VLEO, "fsw", "--realtime", "--duration", "1"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "--unsigned" in proc.stderr and "refusing" in proc.stderr
