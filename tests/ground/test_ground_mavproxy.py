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
        for _ in range(5):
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
    log = mavutil.mavlink_connection(str(tmp_path / "mav.tlog"), dialect="common")
    n = 0
    while (msg := log.recv_match(type="ATTITUDE_QUATERNION")) is not None:
        assert msg.rollspeed == pytest.approx(0.01, rel=1e-6)
        n += 1
    assert n >= 3
