"""Security defaults of a whole testbed run.

One ``vleo-hil up --lockstep --duration 30 --fidelity fast`` with the default
configuration (console on); while it runs, the test

* lists every socket of the supervisor and all its children (psutil) again and again
  and asserts each one is bound to 127.0.0.1 or ::1 (listening TCP, bound UDP,
  connected clients alike);
* asks the console for data without its token, with a wrong one, and with the right
  one (HTTP 401 / 401 / 200);
* sends the flight software's MAVLink command port unsigned, wrongly signed and
  correctly signed commands; the run's summary shows the unsigned and wrongly
  signed ones rejected (counted) and only the signed ones accepted.
"""

from __future__ import annotations

import ipaddress
import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import psutil
import pytest
from pymavlink.dialects.v20 import common as mavcommon

from icd.signing import read_key

VLEO = str(Path(sys.executable).with_name("vleo-hil"))
MAV_CMD_PING = 42153  # vleo-hil dialect: harmless command, acknowledged when accepted
MAV_CMD_DO_SET_MODE = 176


def _loopback(ip: str) -> bool:
    return ipaddress.ip_address(ip.split("%")[0]).is_loopback


def _sockets(root: psutil.Process) -> list[tuple[str, int, str, str, int]]:
    """(process name, pid, kind, local ip, local port) of every inet socket in the tree."""
    out: list[tuple[str, int, str, str, int]] = []
    try:
        procs = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return out
    for p in procs:
        try:
            conns = p.net_connections(kind="inet")
            name = " ".join(p.cmdline()[1:])[:80]
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
        for c in conns:
            if not c.laddr:
                continue
            kind = "udp" if c.type == socket.SOCK_DGRAM else f"tcp-{c.status.lower()}"
            out.append((name, p.pid, kind, c.laddr.ip, c.laddr.port))
    return out


def _http(url: str, headers: dict[str, str] | None = None,
          data: bytes | None = None) -> int:
    req = urllib.request.Request(url, headers=headers or {}, data=data)
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return int(r.status)
    except urllib.error.HTTPError as exc:
        return int(exc.code)
    except urllib.error.URLError:
        return -1  # console gone (run over): shows in the assertion below


class Sender:
    """pymavlink-built COMMAND_LONG frames, unsigned or signed with a given key."""

    def __init__(self, key: bytes | None) -> None:
        # a stream of its own (not the ground's 255/190), so its signing timestamps
        # never make the ground's commands look like replays
        self.mav = mavcommon.MAVLink(None, srcSystem=254, srcComponent=191)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            # MAVLink signing time: 10 µs units since 2015-01-01 (as the ground stamps)
            self.mav.signing.timestamp = int((time.time() - 1_420_070_400) * 1e5)

    def frame(self, command: int, *params: float) -> bytes:
        p = [*params, *[0.0] * (7 - len(params))]
        raw = bytes(self.mav.command_long_encode(1, 1, command, 0, *p).pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return raw


@pytest.mark.timeout(240)
def test_default_run_binds_loopback_only_console_needs_token_uplink_needs_signature(
        tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [VLEO, "up", "--lockstep", "--duration", "30", "--fidelity", "fast",
         "--run-dir", str(run_dir)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
        start_new_session=True)
    lines: list[str] = []
    got: dict[str, Any] = {}

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if m := re.search(r"ground console: (http://[^/]+)/\?token=(\S+)", line):
                got["base"], got["token"] = m.group(1), m.group(2)
            if m := re.search(r"commands to ([\d.]+):(\d+)", line):
                got["cmd_addr"] = (m.group(1), int(m.group(2)))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    root = psutil.Process(proc.pid)
    seen: set[tuple[str, int, str, str, int]] = set()
    http: dict[str, int] = {}
    n_sent = {"unsigned": 0, "wrong_key": 0, "signed": 0}
    senders: dict[str, Sender] = {}
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        while proc.poll() is None:
            seen.update(_sockets(root))
            if "base" in got and not http:
                base, tok = got["base"], got["token"]
                http["no_token"] = _http(f"{base}/api/snapshot")
                http["wrong_bearer"] = _http(f"{base}/api/snapshot",
                                             {"Authorization": "Bearer not-the-token"})
                http["wrong_query"] = _http(f"{base}/?token=not-the-token")
                http["wrong_login"] = _http(f"{base}/login", data=b'{"token":"nope"}',
                                            headers={"Content-Type": "application/json"})
                http["post_no_token"] = _http(f"{base}/api/alarm/ack", data=b"{}",
                                              headers={"Content-Type": "application/json"})
                http["right_bearer"] = _http(f"{base}/api/snapshot",
                                             {"Authorization": f"Bearer {tok}"})
            # send once the FSW's command socket is bound (seen by the survey)
            if "cmd_addr" in got and any(k == "udp" and port == got["cmd_addr"][1]
                                         for _, _, k, _, port in seen):
                if not senders:
                    key = read_key(tmp_path / "secrets" / "link.key")
                    senders = {"unsigned": Sender(None), "wrong_key": Sender(bytes(32)),
                               "signed": Sender(key)}
                for case, s in senders.items():
                    if n_sent[case] < 20:
                        cmd = MAV_CMD_PING if case == "signed" else MAV_CMD_DO_SET_MODE
                        tx.sendto(s.frame(cmd, 1, 3), got["cmd_addr"])
                        n_sent[case] += 1
            time.sleep(0.02)  # sampling period of the socket survey
        proc.wait(60)
    finally:
        tx.close()
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
        reader.join(10)
    out = "".join(lines)
    assert proc.returncode == 0, out[-3000:]

    # every socket of every process of the run is on loopback
    assert seen, "no socket observed"
    kinds = {k for _, _, k, _, _ in seen}
    assert "tcp-listen" in kinds and "udp" in kinds, sorted(seen)
    outside = sorted(s for s in seen if not _loopback(s[3]))
    assert outside == [], outside
    roles = {name for name, *_ in seen}
    assert any("ground" in r for r in roles) and any("sim" in r for r in roles), roles

    # the console refuses every request without its token
    assert http == {"no_token": 401, "wrong_bearer": 401, "wrong_query": 401,
                    "wrong_login": 401, "post_no_token": 401, "right_bearer": 200}, http

    # the uplink: unsigned and wrongly signed commands rejected, signed ones accepted
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary.get("fsw"), summary
    link = summary["fsw"]["link"]
    assert n_sent["unsigned"] > 0 and n_sent["signed"] > 0, (n_sent, out[-2000:])
    assert link["rejected_unsigned"] >= 1, link
    assert link["rejected_badsig"] >= 1, link
    assert link["commands_accepted"] >= 1, link
    assert link["rejected_unsigned"] <= n_sent["unsigned"], link
    assert link["rejected_replay"] == 0, link  # nothing here replays; the ground is undisturbed
    assert link["security_events"] == link["rejected_unsigned"] + link["rejected_badsig"] \
        + link["rejected_replay"], link
