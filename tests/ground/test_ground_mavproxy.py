"""MAVProxy (a stock MAVLink ground station) connects to a SpacecraftLink.

Skipped when MAVProxy is not installed (``pip install .[mavproxy]``).
"""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from fsw.comms.link import LinkConfig, SpacecraftLink
from vleo_hil import messages as m

MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed (extra 'mavproxy')")
def test_mavproxy_detects_the_spacecraft_and_logs_its_telemetry(tmp_path: Path) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    proc = subprocess.Popen(
        [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}", "--daemon",
         "--non-interactive", "--default-modules=", f"--state-basedir={tmp_path}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    lines: list[str] = []
    stdout = proc.stdout
    assert stdout is not None
    reader = threading.Thread(target=lambda: lines.extend(iter(stdout.readline, "")),
                              daemon=True)
    reader.start()
    link = SpacecraftLink(LinkConfig(("127.0.0.1", port), ("127.0.0.1", 0)))
    try:
        t = 0
        end = time.monotonic() + 30
        def seen() -> bool:
            out = "".join(lines)
            return "Detected vehicle 1:1" in out and "Mode(3)" in out

        while time.monotonic() < end and not seen():
            link.heartbeat(t, m.Mode.NOMINAL)
            link.publish(m.AttitudeEstimate(t, (1.0, 0, 0, 0), (0.01, 0, 0), (1.0, 0, 0, 0)))
            t += 100_000_000
            time.sleep(0.1)
        # until MAVProxy's own telemetry log holds at least three of them (it writes the
        # log from a thread of its own: on a loaded machine, later than it prints)
        end = time.monotonic() + 30
        while time.monotonic() < end and len(_attitudes_in(tmp_path / "mav.tlog")) < 3:
            link.heartbeat(t, m.Mode.NOMINAL)
            link.publish(m.AttitudeEstimate(t, (1.0, 0, 0, 0), (0.01, 0, 0), (1.0, 0, 0, 0)))
            t += 100_000_000
            time.sleep(0.1)
    finally:
        link.close()
        proc.terminate()
        proc.wait(10)
        reader.join(5)
    out = "".join(lines)
    assert "Detected vehicle 1:1" in out, out
    assert "Mode(3)" in out  # custom_mode = Mode.NOMINAL, shown by MAVProxy
    # MAVProxy's own telemetry log holds our standard messages
    rates = _attitudes_in(tmp_path / "mav.tlog")
    assert len(rates) >= 3
    assert rates == pytest.approx([0.01] * len(rates), rel=1e-6)


def _attitudes_in(tlog: Path) -> list[float]:
    """The roll rates of the ATTITUDE_QUATERNION messages in a tlog (so far)."""
    if not tlog.exists():
        return []
    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    rates = []
    try:
        while (msg := log.recv_match(type="ATTITUDE_QUATERNION")) is not None:
            rates.append(float(msg.rollspeed))
    finally:
        log.close()
    return rates


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


@pytest.mark.timeout(240)
@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed (extra 'mavproxy')")
def test_mavproxy_on_mavlink_out_gets_telemetry_and_commands_the_fsw(tmp_path: Path) -> None:
    """A stock MAVProxy on `up --mavlink-out`: telemetry in, and with `signing key
    PASSPHRASE` (the key file holds `passphrase:...`) a signed THRUSTER_ENABLE that the
    FSW verifies and executes."""
    import os
    import signal

    (tmp_path / "secrets").mkdir(mode=0o700)
    key = tmp_path / "secrets" / "link.key"
    key.write_text("passphrase:vleotest\n")
    key.chmod(0o600)
    port = _free_udp_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1", MAVLINK20="1")
    mp = subprocess.Popen(
        [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}",
         "--default-modules=signing,cmdlong", f"--state-basedir={tmp_path / 'mp'}"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=tmp_path, env=env)
    up = subprocess.Popen(
        [sys.executable, "-m", "testbed.cli", "up", "--lockstep", "--fidelity", "fast",
         "--duration", "3000", "--run-dir", str(tmp_path / "run"), "--no-console",
         "--mavlink-out", f"udpout:127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path, env=env)
    mp_lines: list[str] = []
    up_lines: list[str] = []
    readers = [threading.Thread(target=lambda f=f, out=out: out.extend(iter(f.readline, "")),
                                daemon=True)
               for f, out in ((mp.stdout, mp_lines), (up.stdout, up_lines))]
    for r in readers:
        r.start()
    assert mp.stdin is not None

    def wait_for(lines: list[str], text: str, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if any(text in ln for ln in list(lines)):
                return True
            time.sleep(0.2)
        return False

    try:
        assert wait_for(mp_lines, "Detected vehicle 1:1", 120), "".join(mp_lines)[-3000:]
        mp.stdin.write("signing key vleotest\n")
        mp.stdin.flush()
        assert wait_for(mp_lines, "Setup signing key", 30), "".join(mp_lines)[-3000:]
        mp.stdin.write("long 42150 1\n")  # VLEO_CMD_THRUSTER_ENABLE, enable = 1
        mp.stdin.flush()
        assert wait_for(up_lines, "thruster enabled by ground", 60), "".join(up_lines)[-3000:]
    finally:
        up.send_signal(signal.SIGINT)
        up.wait(120)
        mp.stdin.write("exit\n")
        mp.stdin.flush()
        try:
            mp.wait(15)
        except subprocess.TimeoutExpired:
            mp.kill()
            mp.wait(5)
        for r in readers:
            r.join(5)
    # MAVProxy logged our telemetry, the named channels and the FSW's acks
    log = mavutil.mavlink_connection(str(tmp_path / "mp" / "mav.tlog"), dialect="common")
    types: dict[str, int] = {}
    acks = []
    while (msg := log.recv_match()) is not None:
        types[msg.get_type()] = types.get(msg.get_type(), 0) + 1
        if msg.get_type() == "COMMAND_ACK" and msg.command == 42150:
            acks.append(msg.result)
    assert types.get("ATTITUDE_QUATERNION", 0) > 0 and types.get("NAMED_VALUE_FLOAT", 0) > 0
    assert acks[:2] == [mavutil.mavlink.MAV_RESULT_IN_PROGRESS,
                        mavutil.mavlink.MAV_RESULT_ACCEPTED], acks
    # the ground's command history has it, with the FSW's outcome
    from ground.archive import Archive

    rows = [r for r in Archive(f"sqlite:///{tmp_path / 'run' / 'ground.sqlite'}").commands()
            if r[2] == "THRUSTER_ENABLE"]
    assert rows and rows[0][4] == "executed" and rows[0][6].startswith("ACCEPTED")
