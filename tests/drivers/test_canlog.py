"""CAN logs: frames recorded with simulation-time stamps, read back and decoded to messages."""

from __future__ import annotations

import os
from pathlib import Path
from typing import cast

import can
import pytest

from drivers.canlog import CanRecorder, decode_log, harness_nodes
from drivers.codecs import gsw600, ppu
from drivers.csp.node import CspNode
from drivers.errors import RejectCounters
from vleo_hil.harness import load_harness
from vleo_hil.messages import PpuCommand, WheelSample


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log"])
def test_recorded_run_decodes_to_the_device_messages_at_their_sim_times(
        tmp_path: Path, suffix: str) -> None:
    h = load_harness()
    nodes = harness_nodes(h)
    wheel2 = next(a for a, (n, _, _) in nodes.items() if n == "wheel_2")
    ppu_addr = next(a for a, (n, _, _) in nodes.items() if n == "ppu")
    ch = f"canlog-{os.getpid()}-{suffix}"
    now = {"t": 0}
    path = tmp_path / f"can0{suffix}"
    with can.Bus(interface="virtual", channel=ch) as raw_dev, \
            can.Bus(interface="virtual", channel=ch) as raw_fsw:
        rec = CanRecorder(raw_dev, path, lambda: now["t"], h.epoch_utc)
        fsw = CspNode(raw_fsw, h.fsw_address, name="fsw")
        bus = cast(can.BusABC, rec)  # the recorder stands in for the bus (duck-typed)
        wheel = CspNode(bus, wheel2, name="wheel")
        p = CspNode(bus, ppu_addr, name="ppu")
        samples = []
        for k in range(5):
            now["t"] = k * 100_000_000
            s = WheelSample(t_ns=now["t"], wheel_id=2, speed_rpm=100.0 * k, torque_Nm=1e-4,
                            current_A=0.01, status=0)
            samples.append(s)
            wheel.send(h.fsw_address, gsw600.PORT, gsw600.encode_sample(s, k), sport=gsw600.PORT)
        fsw.send(ppu_addr, ppu.PORT, ppu.encode_command(PpuCommand(
            t_ns=500_000_000, voltage_setpoint_V=1500.0, enable=True), 0), sport=ppu.PORT)
        now["t"] = 550_000_000
        got = []
        m = rec.recv(timeout=0.5)  # the PPU's node receives the command (logged as Rx)
        while m is not None:
            got.extend(p.feed(m, now["t"]))
            m = rec.recv(timeout=0.05)
        assert len(got) == 1
        rec.shutdown()
    rc = RejectCounters()
    entries = list(decode_log(path, h, counters=rc))
    assert rc.total == 0
    wheel_entries = [e for e in entries if e.device == "wheel_2"]
    assert [e.message["speed_rpm"] for e in wheel_entries] == [s.speed_rpm for s in samples]
    # stamps are simulation seconds: the frame of sample k was sent at k * 0.1 s
    assert [e.t_ns for e in wheel_entries] == pytest.approx([s.t_ns for s in samples], abs=1e3)
    if suffix == ".asc":  # the header is dated at the run epoch (UTC), not 1970 or today
        head = path.read_text().splitlines()[:4]
        want = h.epoch_utc.strftime("%b %d %H:%M:%S")
        assert want in head[0] and want in head[3] and h.epoch_utc.strftime("%Y") in head[3]
    assert all(e.entry == "telemetry" and e.kind == "gsw600" for e in wheel_entries)
    cmd = [e for e in entries if e.device == "ppu"]
    assert len(cmd) == 1 and cmd[0].entry == "command"
    assert cmd[0].message["voltage_setpoint_V"] == pytest.approx(1500.0)
    assert cmd[0].t_ns == pytest.approx(550_000_000, abs=1e3)
    assert '"device":"ppu"' in cmd[0].as_json() and "PpuCommand" in cmd[0].as_row()


def test_log_is_flushed_once_per_simulated_second(tmp_path: Path) -> None:
    """A killed process keeps its CAN log up to its last simulated second."""
    ch = f"canlog-flush-{os.getpid()}"
    now = {"t": 0}
    path = tmp_path / "can0.asc"

    def tx_lines() -> int:
        return sum(" Tx " in line for line in path.read_text().splitlines())

    with can.Bus(interface="virtual", channel=ch) as raw:
        rec = CanRecorder(raw, path, lambda: now["t"])
        for k in range(10):  # 0.0 .. 0.9 s: still buffered
            now["t"] = k * 100_000_000
            rec.send(can.Message(arbitration_id=0x100 + k, data=bytes([k]) * 8))
        assert tx_lines() == 0
        now["t"] = 1_000_000_000  # the first frame of the next second flushes the file
        rec.send(can.Message(arbitration_id=0x200, data=b"\x01"))
        assert tx_lines() == 11
        rec.shutdown()
    assert tx_lines() == 11
