"""The device layer end to end, through real processes: CAN log and its decoder, bus load,
the Zenoh-carried serial link, and (marked ``socketcan``) the same run on a real vcan0."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest
import zenoh

from drivers.csp.busload import bus_load
from vleo_hil.harness import default_harness_path, load_harness
from vleo_hil.messages import decode
from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint, make_config

ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def vleo(*args: str) -> list[str]:
    return [sys.executable, "-m", "testbed.cli", *args]


def summary_of(out: str) -> dict:
    line = next(x for x in out.splitlines() if x.startswith("VLEO-SUMMARY"))
    return json.loads(line.split(" ", 2)[2])


def run_pair(tmp: Path, duration: float, *sim_extra: str, harness: Path | None = None,
             timeout: float = 240, router: str | None = None,
             env: dict[str, str] | None = None) -> tuple[dict, dict]:
    """`vleo-hil sim` (Zenoh router, unless ``router`` is given) + `vleo-hil fsw`,
    lockstep, fast fidelity."""
    ep = router or loopback_endpoint(free_tcp_port())
    h = ("--harness", str(harness)) if harness is not None else ()
    env = env or ENV
    sim = subprocess.Popen(
        vleo("sim", "--zenoh-connect" if router else "--zenoh-listen", ep, "--lockstep",
             "--duration", str(duration),
             "--fidelity", "fast", *h, *sim_extra),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp, env=env)
    fsw = subprocess.Popen(
        vleo("fsw", "--zenoh-connect", ep, "--lockstep", "--no-ground",
             "--zenoh-connect-timeout", str(timeout), *h),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp, env=env)
    try:
        sout, _ = sim.communicate(timeout=timeout)
        fout, _ = fsw.communicate(timeout=timeout / 2)
    finally:
        for p in (sim, fsw):
            if p.poll() is None:
                p.kill()
                p.wait()
    both = f"--- sim:\n{sout[-3000:]}\n--- fsw:\n{fout[-3000:]}"
    assert sim.returncode == 0, both
    assert fsw.returncode == 0, both
    return summary_of(sout), summary_of(fout)


def assert_every_device_answered(s: dict, f: dict) -> None:
    for dev, n in s["served"].items():
        assert n > 0, dev
        assert f["accepted"][dev] == n, (dev, s["served"], f["accepted"])
    assert sum(s["rejected"].values()) == 0, s["rejected"]
    assert sum(f["rejected"].values()) == 0, f["rejected"]


@pytest.mark.timeout(400)
def test_can_log_of_a_run_decodes_back_to_the_device_messages(tmp_path: Path) -> None:
    s, f = run_pair(tmp_path, 5.0, "--can-log", str(tmp_path / "log"))
    assert_every_device_answered(s, f)
    log = tmp_path / "log" / "can0.asc"
    r = subprocess.run(vleo("canlog", "decode", str(log), "--json"), capture_output=True,
                       text=True, timeout=120, env=ENV)
    assert r.returncode == 0, r.stderr
    entries = [json.loads(x) for x in r.stdout.splitlines()]
    assert "rejected: none" in r.stderr
    h = load_harness()
    for dev in h.devices.values():
        if h.buses[dev.bus].type != "can":
            continue
        tm = [e for e in entries if e["device"] == dev.name and e["entry"] == "telemetry"]
        assert len(tm) == s["served"][dev.name], dev.name  # every reply the emulator sent
        # stamped with simulation time: the reply to the request of tick k leaves at k + 1,
        # carrying the truth of that tick
        for e in tm:
            assert e["t_s"] == pytest.approx(e["message"]["t_ns"] / 1e9, abs=1e-6)
            assert round(e["t_s"] * 10) == pytest.approx(e["t_s"] * 10, abs=1e-4)
    wheel_cmds = [e for e in entries if e["entry"] == "command" and e["kind"] == "gsw600"]
    assert len(wheel_cmds) == 4 * 5  # 1 Hz GNC, 4 wheels (the t = 5 s cycle is after the end)
    table = subprocess.run(vleo("canlog", "decode", str(log)), capture_output=True, text=True,
                           timeout=120, env=ENV)
    assert table.returncode == 0 and "WheelSample" in table.stdout
    # the default harness stays under 40 % of a 1 Mbit/s classic CAN bus (bit stuffing in)
    with can.LogReader(str(log)) as reader:
        frames = list(reader)
    assert len(frames) == s["frames_tx"]["can0"] + s["frames_rx"]["can0"]
    load = bus_load(frames, 5.0, 1e6)
    assert 0.01 < load < 0.40, load
    bad = subprocess.run(vleo("canlog", "decode", str(tmp_path / "nope.asc")),
                         capture_output=True, text=True, timeout=60, env=ENV)
    assert bad.returncode == 2 and "no such log file" in bad.stderr


@pytest.mark.timeout(400)
def test_zenoh_carried_serial_links_run_unchanged(tmp_path: Path) -> None:
    """The UARTs moved onto Zenoh (simulator and OBC on different hosts): config only."""
    text = default_harness_path().read_text().replace('interface = "pty"', 'interface = "zenoh"')
    h = tmp_path / "h.toml"
    h.write_text(text)
    assert {b.interface for b in load_harness(h).buses.values() if b.type == "uart"} == {"zenoh"}
    s, f = run_pair(tmp_path, 5.0, harness=h)
    assert_every_device_answered(s, f)
    # the byte counts of the lockstep barrier match on both sides
    for bus in ("uart1", "uart2", "uart3"):
        assert f["frames_rx"][bus] == s["frames_tx"][bus]
        assert s["frames_rx"][bus] == f["frames_tx"][bus]


@pytest.mark.timeout(400)
def test_monitoring_topics_carry_every_sample_and_truth_stays_apart(tmp_path: Path) -> None:
    """A monitor on the run's router sees each emulator's samples on vleo/sim/dev/<device>
    (one per frame served) and the truth on vleo/sim/truth/..., nothing else under vleo/sim
    but the status."""
    ep = loopback_endpoint(free_tcp_port())
    seen: dict[str, list[bytes]] = {}
    lock = threading.Lock()

    def on(sample: zenoh.Sample) -> None:
        with lock:
            seen.setdefault(str(sample.key_expr), []).append(bytes(sample.payload))

    with zenoh.open(make_config(ZenohSettings().with_endpoint(ep, listen=True))) as session:
        sub = session.declare_subscriber("vleo/sim/**", on)
        s, f = run_pair(tmp_path, 3.0, router=ep)
        time.sleep(0.5)
        sub.undeclare()
    assert_every_device_answered(s, f)
    for dev, n in s["served"].items():
        msgs = [decode(p) for p in seen.get(f"vleo/sim/dev/{dev}", [])]
        samples = [m for m in msgs if not type(m).__name__.endswith("Command")]
        assert len(samples) == n, dev
        assert all(m.t_ns % 100_000_000 == 0 for m in samples)
    assert len(seen["vleo/sim/truth/state"]) == 31
    assert {k.split("/")[2] for k in seen} == {"dev", "truth", "status"}


def _have_vcan0() -> bool:
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as sk:
            sk.bind(("vcan0",))
        return True
    except OSError:
        return False


@pytest.mark.socketcan
@pytest.mark.timeout(1200)
@pytest.mark.skipif(not _have_vcan0(), reason="no SocketCAN vcan0 on this kernel (.ci/run "
                    "runs this test in a QEMU guest with one)")
def test_closed_loop_on_socketcan_vcan0(tmp_path: Path) -> None:
    """The default harness with ``interface = "socketcan"``, channel vcan0: 20 s lockstep,
    every device answered, nothing rejected."""
    text = default_harness_path().read_text().replace(
        'interface = "zenoh"      # "socketcan"', 'interface = "socketcan"  # "socketcan"')
    text = text.replace('channel = "can0"', 'channel = "vcan0"')
    h = tmp_path / "h.toml"
    h.write_text(text)
    assert load_harness(h).buses["can0"].interface == "socketcan"
    # The QEMU guest runs code ~30x slower and has no numba cache for its CPU: compiling
    # the truth model's kernels there takes longer than the whole run (measured: > 15
    # min), so the processes run them as plain Python (fast fidelity: 20 s in ~10 s on
    # the host), and the FSW's first cycle gets a guest-sized deadline.
    env = dict(ENV, NUMBA_DISABLE_JIT="1")
    s, f = run_pair(tmp_path, 20.0, "--fsw-timeout", "600", harness=h, timeout=1100, env=env)
    assert_every_device_answered(s, f)
    assert f["cycles"] == 200
