"""The stock-tool MAVLink port (`--mavlink-out`, ground/mavlink_out.py) with pymavlink."""

from __future__ import annotations

import hashlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from fsw.comms.link import LinkConfig, SpacecraftLink
from ground.app import GroundConfig, run_ground
from ground.mavlink_out import NAMED, short_name
from icd import teledict as td
from icd.signing import SigningKeyError, key_from_passphrase, read_key
from vleo_hil import messages as m


def _port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = int(s.getsockname()[1])
    s.close()
    return p


def test_named_channel_names_fit_and_are_unique() -> None:
    assert len(NAMED) == sum(1 for c in td.CHANNELS if c.mav_msg.startswith("VLEO_"))
    assert len(set(NAMED.values())) == len(NAMED)
    assert all(1 <= len(n) <= 10 and n.isascii() for n in NAMED.values())
    assert short_name("power.solar_W") == "pw.sol"
    assert short_name("nav.sigma_omega_radps_x") == "nv.sigomex"
    assert short_name("rw2.speed_rpm") == "rw2.spe"


def test_passphrase_key_is_mavproxys_sha256(tmp_path: Path) -> None:
    # MAVProxy's signing module: sha256 of the ASCII passphrase
    assert key_from_passphrase("vleotest") == hashlib.sha256(b"vleotest").digest()
    f = tmp_path / "k"
    f.write_bytes(b"passphrase:vleotest\n")
    assert read_key(f) == hashlib.sha256(b"vleotest").digest()
    for bad in ("two words", "", "caf\u00e9"):
        with pytest.raises(SigningKeyError):
            key_from_passphrase(bad)


def test_pymavlink_script_reads_and_commands_through_the_port(tmp_path: Path) -> None:
    """In process: a SpacecraftLink, run_ground with --mavlink-out, a pymavlink script."""
    key_file = tmp_path / "secrets" / "link.key"
    key_file.parent.mkdir(mode=0o700)
    key_file.write_text("passphrase:vleotest\n")
    key_file.chmod(0o600)
    gp, fp, tool = _port(), _port(), _port()
    script = mavutil.mavlink_connection(f"udpin:127.0.0.1:{tool}", dialect="common",
                                        source_system=250, source_component=1)
    cfg = GroundConfig(mavlink_listen=("127.0.0.1", gp), fsw_addr=("127.0.0.1", fp),
                       http_addr=("127.0.0.1", 0), archive_url=f"sqlite:///{tmp_path}/g.sqlite",
                       key_file=key_file, console=False, station=None,
                       mavlink_out=f"udpout:127.0.0.1:{tool}")
    stop = threading.Event()
    th = threading.Thread(target=run_ground, args=(cfg, stop, lambda s: None), daemon=True)
    th.start()
    link = SpacecraftLink(LinkConfig(("127.0.0.1", gp), ("127.0.0.1", fp), key_file))
    got: dict[str, object] = {}
    cmds: list[object] = []
    try:
        t = 0
        end = time.monotonic() + 30
        sent = False
        while time.monotonic() < end and not (cmds and "ack" in got):
            link.heartbeat(t, m.Mode.SAFE)
            link.publish(m.AttitudeEstimate(t, (1.0, 0, 0, 0), (0.002, 0, 0), (1.0, 0, 0, 0)))
            link.publish(m.TelemetryPoint(t, "power.solar_W", 61.5, 0))
            for c in link.poll_commands():
                cmds.append(c)
                link.ack(c, 0, "ok")
            t += 100_000_000
            while (msg := script.recv_match(blocking=False)) is not None:
                k = msg.get_type()
                if k == "NAMED_VALUE_FLOAT":
                    got[f"nvf:{msg.name}"] = msg.value
                elif k == "COMMAND_ACK" and msg.command == 42153 and msg.result == 0:
                    got["ack"] = msg
                else:
                    got[k] = msg
            if not sent and "HEARTBEAT" in got:
                # unsigned first: the FSW rejects it; then signed with the passphrase key
                script.mav.command_long_send(1, 1, 42153, 0, 0, 0, 0, 0, 0, 0, 0)
                # the downlink is not signed: accepted, as MAVProxy's allow_unsigned default
                script.setup_signing(key_from_passphrase("vleotest"), sign_outgoing=True,
                                     allow_unsigned_callback=lambda *_: True)
                script.mav.command_long_send(1, 1, 42153, 0, 0, 0, 0, 0, 0, 0, 0)
                sent = True
            time.sleep(0.02)
    finally:
        stats = link.stats
        link.close()
        stop.set()
        th.join(10)
        script.close()
    assert "HEARTBEAT" in got and "ATTITUDE_QUATERNION" in got
    assert got["nvf:pw.sol"] == pytest.approx(61.5)
    assert [c.name for c in cmds] == ["PING"]  # type: ignore[attr-defined]
    assert stats["rejected_unsigned"] >= 1 and "ack" in got


@pytest.mark.timeout(180)
def test_up_mavlink_out_serves_a_pymavlink_client_within_30_s(tmp_path: Path) -> None:
    """`vleo-hil up --mavlink-out udpout:...`: a pymavlink client listening there gets
    HEARTBEAT, ATTITUDE_QUATERNION and a named channel within 30 s of the start."""
    port = _port()
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    start = time.monotonic()
    up = subprocess.Popen(
        [sys.executable, "-m", "testbed.cli", "up", "--lockstep", "--fidelity", "fast",
         "--duration", "3000", "--run-dir", str(tmp_path / "run"), "--no-console", "--quiet",
         "--mavlink-out", f"udpout:127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    seen: dict[str, float] = {}
    want = ("HEARTBEAT", "ATTITUDE_QUATERNION", "NAMED_VALUE_FLOAT", "HIGHRES_IMU",
            "GPS_RAW_INT")
    try:
        while time.monotonic() - start < 30 and not all(k in seen for k in want):
            msg = client.recv_match(blocking=True, timeout=1.0)
            if msg is None:
                continue
            k = msg.get_type()
            seen.setdefault(k, time.monotonic() - start)
    finally:
        up.send_signal(signal.SIGINT)
        up.wait(120)
        client.close()
    for k in want:
        assert k in seen and seen[k] < 30.0, seen
