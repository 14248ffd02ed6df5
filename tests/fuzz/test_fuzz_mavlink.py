"""Fuzzing the MAVLink command port: random and mutated UDP datagrams.

In-process (10,000 by default, 100,000 with ``-m slow``): datagrams on a real UDP
socket into :class:`fsw.comms.link.SpacecraftLink` with signing on; nothing
crashes, no forged command is accepted (only the pool's own signed frames, once
each, can pass), and the datagrams show up in the link's counters.

Live: a whole ``vleo-hil up`` run whose flight software receives random datagrams on
its command port for the length of the run; it keeps running to the end (exit 0)
and its summary counts them.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from _mutate import inputs
from pymavlink.dialects.v20 import common as mavcommon

from fsw.comms.link import LinkConfig, SpacecraftLink

KEY = bytes(range(32))
N = [10_000, pytest.param(100_000, marks=pytest.mark.slow, id="100k")]
VLEO = str(Path(sys.executable).with_name("vleo-hil"))


def _pool() -> tuple[list[bytes], int]:
    """Valid frames of several kinds; returns (pool, number of distinct signed commands)."""
    signed = mavcommon.MAVLink(None, srcSystem=255, srcComponent=190)
    signed.signing.secret_key = KEY
    signed.signing.sign_outgoing = True
    signed.signing.timestamp = 1_000_000
    plain = mavcommon.MAVLink(None, srcSystem=255, srcComponent=190)
    wrong = mavcommon.MAVLink(None, srcSystem=250, srcComponent=190)
    wrong.signing.secret_key = bytes(32)
    wrong.signing.sign_outgoing = True
    wrong.signing.timestamp = 1_000_000
    pool: list[bytes] = []
    n_signed = 0
    for i in range(8):
        for mav in (signed, plain, wrong):
            pool.append(bytes(mav.command_long_encode(1, 1, 42153, 0, i, 0, 0, 0, 0, 0, 0)
                              .pack(mav)))
            pool.append(bytes(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav)))
            pool.append(bytes(mav.param_set_encode(1, 1, b"CTRL_KP", 0.5 * i, 9).pack(mav)))
            mav.seq = (mav.seq + 1) & 0xFF
        n_signed += 3
    return pool, n_signed


class Port:
    """A SpacecraftLink with signing on, a sender socket and a sink for its telemetry."""

    def __init__(self, tmp_path: Path) -> None:
        keyfile = tmp_path / "link.key"
        keyfile.write_text(KEY.hex())
        keyfile.chmod(0o600)
        self.sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sink.bind(("127.0.0.1", 0))
        self.sink.setblocking(False)
        self.link = SpacecraftLink(LinkConfig(self.sink.getsockname(), ("127.0.0.1", 0),
                                              keyfile))
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, dgram: bytes) -> None:
        # loopback UDP: the datagram is in the link's receive queue when sendto returns
        self.tx.sendto(dgram, self.link.local_addr)

    def poll(self) -> list[object]:
        got: list[object] = list(self.link.poll_commands())
        while True:
            try:
                self.sink.recv(65535)
            except BlockingIOError:
                return got

    def close(self) -> None:
        self.link.close()
        self.tx.close()
        self.sink.close()


@pytest.mark.parametrize("n", N)
def test_command_port_in_process(tmp_path: Path, n: int) -> None:
    rng = np.random.default_rng(21)
    pool, n_signed = _pool()
    port = Port(tmp_path)
    try:
        for k, dgram in enumerate(inputs(rng, pool, n, max_len=300)):
            port.send(dgram)
            if k % 100 == 99:  # 100 datagrams (< 30 kB) per poll: the socket buffer holds them
                port.poll()
        port.poll()
        st = port.link.stats
    finally:
        port.close()
    assert st["commands_accepted"] <= n_signed, st  # no forged command ever passes
    assert st["rejected_unsigned"] > 0 and st["rejected_badsig"] > 0, st
    assert st["uplink_frames"] + st["uplink_errors"] > n // 2, st
    assert st["security_events"] == (st["rejected_unsigned"] + st["rejected_badsig"]
                                     + st["rejected_replay"]), st


def test_every_datagram_is_counted(tmp_path: Path) -> None:
    rng = np.random.default_rng(23)
    pool, _ = _pool()
    port = Port(tmp_path)
    uncounted = 0
    try:
        def counted() -> int:
            s = port.link.stats
            return int(s["uplink_frames"] + s["uplink_errors"])

        for dgram in inputs(rng, pool, 2000, max_len=300):
            if not dgram:
                continue
            before = counted()
            port.send(dgram)
            port.poll()
            uncounted += counted() == before
    finally:
        port.close()
    assert uncounted == 0


@pytest.mark.timeout(240)
def test_live_fsw_survives_random_datagrams(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(
        [VLEO, "up", "--lockstep", "--duration", "30", "--fidelity", "fast", "--no-console",
         "--run-dir", str(run_dir)], cwd=tmp_path, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        start_new_session=True)
    lines: list[str] = []
    port: list[int] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if mm := re.search(r"commands to 127\.0\.0\.1:(\d+)", line):
                port.append(int(mm.group(1)))

    th = threading.Thread(target=read, daemon=True)
    th.start()
    rng = np.random.default_rng(22)
    pool, _ = _pool()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = 0
    try:
        gen = inputs(rng, pool, 10**9, max_len=300)
        while proc.poll() is None:
            if port:
                for _ in range(50):
                    tx.sendto(next(gen), ("127.0.0.1", port[0]))
                    sent += 1
            time.sleep(0.005)  # ~10,000 datagrams/s offered
        proc.wait(60)
    finally:
        tx.close()
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
        th.join(10)
    out = "".join(lines)
    assert proc.returncode == 0, out[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    link = summary["fsw"]["link"]
    assert summary["fsw"]["cycles"] == 300, summary["fsw"]  # every 0.1 s cycle of 30 s ran
    counted = link["uplink_frames"] + link["uplink_errors"]
    assert sent > 1000 and counted > 0, (sent, link)
    assert link["commands_accepted"] == 0, link  # the pool's key is not the run's key
    print(f"live MAVLink fuzz: {sent} datagrams sent, {counted} counted, {link}")
