"""The simulator process stops on SIGTERM within a few seconds, even with its Zenoh router
gone (a real router process killed under it; the flight software silent or gone).

Before the fix a stopping simulator waited for the flight software on every UART pty
(10 s per drain, 2 s linger per line at close) and for lost frames at the barrier.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from vleo_hil.zenoh_session import free_tcp_port, loopback_endpoint

ROOT = Path(__file__).resolve().parents[2]
STOP_BOUND_S = 5.0

ROUTER = """
import sys, threading
from vleo_hil.zenoh_session import ZenohSettings, open_session
s = open_session(ZenohSettings('router', (), (sys.argv[1],)))
print('router up', flush=True)
threading.Event().wait()
"""


def _start_router(endpoint: str) -> subprocess.Popen[str]:
    p = subprocess.Popen([sys.executable, "-c", ROUTER, endpoint], cwd=ROOT,
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == "router up"
    return p


def _sim(endpoint: str, *extra: str) -> subprocess.Popen[str]:
    p = subprocess.Popen([sys.executable, "-m", "testbed.cli", "sim", "--zenoh-connect",
                          endpoint, "--fidelity", "fast", "--aero", "flat", *extra],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert p.stdout is not None
    first = p.stdout.readline()
    assert first.startswith("sim: "), first
    return p


def _sigterm_exit_s(sim: subprocess.Popen[str]) -> tuple[float, str]:
    t0 = time.monotonic()
    sim.send_signal(signal.SIGTERM)
    try:
        out, _ = sim.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        sim.kill()
        sim.wait()
        pytest.fail("the simulator ignored SIGTERM for 30 s")
    return time.monotonic() - t0, out


def _kill(*procs: subprocess.Popen[Any] | None) -> None:
    for p in procs:
        if p is not None and p.poll() is None:
            p.kill()
            p.wait()


def test_sigterm_ends_a_real_time_sim_whose_router_died() -> None:
    ep = loopback_endpoint(free_tcp_port())
    router = _start_router(ep)
    sim = None
    try:
        # real time, nobody reading its UART ptys: each tick's drain waits for a reader
        sim = _sim(ep, "--realtime", "--speed", "1")
        time.sleep(2.0)
        router.kill()
        router.wait()
        time.sleep(1.0)
        dt, out = _sigterm_exit_s(sim)
        assert dt < STOP_BOUND_S, out[-2000:]
        assert sim.returncode in (0, 2), out[-2000:]
    finally:
        _kill(sim, router)


@pytest.mark.slow
def test_sigterm_ends_a_lockstep_sim_whose_router_died_under_a_running_fsw() -> None:
    ep = loopback_endpoint(free_tcp_port())
    router = _start_router(ep)
    sim = fsw = None
    try:
        sim = _sim(ep, "--lockstep")
        fsw = subprocess.Popen([sys.executable, "-m", "testbed.cli", "fsw", "--lockstep",
                                "--zenoh-connect", ep, "--no-ground"], cwd=ROOT,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(15.0)  # both running in lockstep
        router.kill()
        router.wait()
        time.sleep(1.0)
        dt, out = _sigterm_exit_s(sim)
        assert dt < STOP_BOUND_S, out[-2000:]
        assert "VLEO-SUMMARY sim" in out
        ticks_s = float(out.split('"sim_time_s": ')[1].split(",")[0])
        assert ticks_s > 0.0, "the lockstep never ran: the test proved nothing"
    finally:
        _kill(sim, fsw, router)
