"""Process faults through real processes: the simulator killed and replaced
while the FSW runs (the FSW holds SAFE on its own clock and resumes on the new
simulator's time), and the FSW killed (SIGKILL) and restarted with its on-board store
while the simulator runs (``sim --fsw-rejoin``): SAFE -> ACQUIRE -> NOMINAL with the
persisted orbit-control integral and targets. A Zenoh router in the test process (it
outlives the simulator); synchronisation on output lines only."""

from __future__ import annotations

import dataclasses
import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh

from fsw.storage import STORE_FILE, decode_state
from vleo_hil.clock import WallTimer
from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint, make_config

ENV = dict(os.environ, PYTHONUNBUFFERED="1")
CONFIG = """\
[gnc]
thruster_enabled = true
a_target_m = 6_621_500.0

[store]
period_s = 5
"""


class Proc:
    """A child process whose output lines are read as they come."""

    def __init__(self, name: str, args: list[str], cwd: Path,
                 prog: tuple[str, ...] = ("-m", "testbed.cli")) -> None:
        self.name = name
        self.p = subprocess.Popen([sys.executable, *prog, *args],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  cwd=cwd, env=ENV)
        self.lines: list[str] = []
        self._q: queue.SimpleQueue[str | None] = queue.SimpleQueue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self._q.put(line.rstrip("\n"))
        self._q.put(None)

    def wait_for(self, pattern: str, timeout_s: float = 120.0) -> re.Match[str]:
        """The first line (from now on) matching ``pattern``."""
        rx = re.compile(pattern)
        timer = WallTimer()
        while True:
            left = timeout_s - timer.elapsed_s()
            if left <= 0:
                raise AssertionError(f"{self.name}: no line matching {pattern!r} within "
                                     f"{timeout_s:.0f} s; output:\n" + "\n".join(self.lines[-40:]))
            try:
                line = self._q.get(timeout=left)
            except queue.Empty:
                continue
            if line is None:
                raise AssertionError(f"{self.name}: exited ({self.p.wait()}) before "
                                     f"{pattern!r}; output:\n" + "\n".join(self.lines[-40:]))
            self.lines.append(line)
            if m := rx.search(line):
                return m

    def finish(self, timeout_s: float = 120.0) -> int:
        rc = self.p.wait(timeout=timeout_s)
        while True:  # the rest of the output
            try:
                line = self._q.get(timeout=5.0)
            except queue.Empty:
                break
            if line is None:
                break
            self.lines.append(line)
        return rc

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGKILL)
            self.p.wait()

    def summary(self) -> dict[str, object]:
        line = next(x for x in self.lines if x.startswith("VLEO-SUMMARY"))
        return dict(json.loads(line.split(" ", 2)[2]))


@pytest.fixture
def router() -> object:
    ep = loopback_endpoint(free_tcp_port())
    with zenoh.open(make_config(ZenohSettings().with_endpoint(ep, listen=True))):
        yield ep


#: ``vleo-hil sim`` with a rejoining leader, for as long as SimOptions has no fsw_rejoin
#: (the simulator's own ``--fsw-rejoin`` is used once it exists).
_SIM_REJOIN = """
import sys
import sim_server.server as srv
from vleo_hil import lockstep

def make_leader(session, rx_barrier, timeout_s=30.0, stop=None, **kw):
    links = rx_barrier.__self__.links
    return lockstep.make_leader(session, rx_barrier, timeout_s, stop, rejoin=True,
                                rx_counts=lambda: {n: k.rx_count for n, k in links.items()})

srv.make_leader = make_leader
from testbed.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _sim(ep: str, tmp: Path, duration: float, *extra: str, rejoin: bool = False) -> Proc:
    args = ["sim", "--zenoh-connect", ep, "--lockstep", "--fidelity", "fast", "--aero", "flat",
            "--duration", str(duration), *extra]
    if not rejoin:
        return Proc("sim", args, tmp)
    if _has_rejoin():
        return Proc("sim", [*args, "--fsw-rejoin"], tmp)
    return Proc("sim", args, tmp, prog=("-c", _SIM_REJOIN))


def _fsw(ep: str, tmp: Path, *extra: str) -> Proc:
    (tmp / "fsw.toml").write_text(CONFIG)
    return Proc("fsw", ["fsw", "--zenoh-connect", ep, "--lockstep", "--no-ground",
                        "--config", str(tmp / "fsw.toml"), "--store", str(tmp / "store"),
                        *extra], tmp)


@pytest.mark.long
@pytest.mark.timeout(300)
def test_simulator_killed_fsw_holds_safe_and_resumes_on_a_new_simulator(
        tmp_path: Path, router: str) -> None:
    sim1 = _sim(router, tmp_path, 100_000)
    fsw = _fsw(router, tmp_path, "--tick-timeout", "3")
    procs = [sim1, fsw]
    try:
        fsw.wait_for(r"mode BOOT -> ACQUIRE")
        m = fsw.wait_for(r"t = ([\d.]+) s: mode ACQUIRE -> NOMINAL")
        t_nominal = float(m.group(1))
        sim1.kill()
        m = fsw.wait_for(r"t = ([\d.]+) s: simulator lost: holding SAFE", 60)
        t_lost = float(m.group(1))
        assert t_lost >= t_nominal
        # holding: every device failed by its watchdog, SAFE; the FSW's clock runs on
        fsw.wait_for(r"gyro failed \(silent\)", 30)
        sim2 = _sim(router, tmp_path, 60)
        procs.append(sim2)
        fsw.wait_for(r"ticks back \(time base 1\): restarting GNC in SAFE", 120)
        fsw.wait_for(r"mode SAFE -> ACQUIRE", 120)
        assert sim2.finish(180) == 0, "\n".join(sim2.lines[-30:])
        assert fsw.finish(60) == 0, "\n".join(fsw.lines[-30:])  # the final tick ends it
    finally:
        for p in procs:
            p.kill()
    text = "\n".join(fsw.lines)
    assert text.index("leader lost") < text.index("simulator lost") < text.index("ticks back")
    assert "new time base 1" in text
    fs = fsw.summary()
    assert fs["leader_losses"] == 1 and fs["new_time_bases"] == 1 and fs["boots"] == 1
    served = sim2.summary()["served"]
    assert isinstance(served, dict) and all(n > 0 for n in served.values()), served
    ps = decode_state((tmp_path / "store" / STORE_FILE).read_bytes())
    assert ps.leader_losses == 1 and ps.boots == 1
    assert ps.a_target_m == 6_621_500.0 and ps.thruster_enabled is True


def _has_rejoin() -> bool:
    from sim_server.server import SimOptions

    return "fsw_rejoin" in {f.name for f in dataclasses.fields(SimOptions)}


@pytest.mark.timeout(300)
def test_fsw_killed_restarts_from_its_store_safe_acquire_nominal(
        tmp_path: Path, router: str) -> None:
    sim = _sim(router, tmp_path, 900, "--fsw-timeout", "5", rejoin=True)
    fsw1 = _fsw(router, tmp_path)
    procs = [sim, fsw1]
    store = tmp_path / "store" / STORE_FILE
    try:
        fsw1.wait_for(r"mode ACQUIRE -> NOMINAL")
        # wait for a save made in NOMINAL with the law integrating (every 5 s of flight)
        # (the store is output: it is polled until it holds that, with a deadline)
        saved = None
        timer = WallTimer()
        while saved is None or saved.mode != "NOMINAL" or saved.orbit_integral_ms == 0.0:
            assert timer.elapsed_s() < 120, f"no NOMINAL save with an integral: {saved}"
            assert fsw1.p.poll() is None, "\n".join(fsw1.lines[-30:])
            threading.Event().wait(0.1)
            try:
                saved = decode_state(store.read_bytes())
            except (OSError, ValueError):
                saved = None
        fsw1.p.send_signal(signal.SIGKILL)
        fsw1.p.wait()
        persisted = decode_state(store.read_bytes())
        fsw2 = _fsw(router, tmp_path)
        procs.append(fsw2)
        m = fsw2.wait_for(r"restored orbit-control state saved at t = [\d.]+ s in (\w+) "
                          r"\(boot (\d+)\): integral (\S+) m s, a_target (\S+) m, "
                          r"e_target (\S+), thruster (\w+); booting in SAFE")
        assert m.group(1) == "NOMINAL" and m.group(2) == "2"
        assert float(m.group(3)) == persisted.orbit_integral_ms != 0.0
        assert float(m.group(4)) == persisted.a_target_m == 6_621_500.0
        assert float(m.group(5)) == persisted.e_target and m.group(6) == "True"
        fsw2.wait_for(r"joined a running leader")
        fsw2.wait_for(r"mode SAFE -> ACQUIRE")
        fsw2.wait_for(r"mode ACQUIRE -> NOMINAL")
        sim.p.send_signal(signal.SIGTERM)  # the simulator ends the run with a final tick
        assert sim.finish(120) == 0, "\n".join(sim.lines[-30:])
        assert fsw2.finish(60) == 0, "\n".join(fsw2.lines[-30:])
    finally:
        for p in procs:
            p.kill()
    assert any("joined" in line for line in sim.lines), sim.lines[-20:]
    final = decode_state(store.read_bytes())
    assert final.boots == 2 and final.a_target_m == 6_621_500.0
    fs = fsw2.summary()
    assert fs["boots"] == 2 and fs["leader_losses"] == 0 and fs["mode"] == "NOMINAL"


@pytest.mark.timeout(240)
def test_a_store_of_another_run_or_a_damaged_one_is_not_restored(
        tmp_path: Path, router: str) -> None:
    """A store saved for another run epoch is reported and not restored; a damaged one
    gives the defaults; neither is a crash, and the FSW then writes its own."""
    from fsw.storage import PersistedState, encode_state

    (tmp_path / "store").mkdir()
    store = tmp_path / "store" / STORE_FILE
    other = encode_state(PersistedState(orbit_integral_ms=5.0, mode="NOMINAL", boots=1,
                                        epoch_utc="2000-01-01T00:00:00Z"))
    for content, pattern in (
            (other, r"saved for run epoch 2000-01-01T00:00:00Z, this run's is \S+: not "
                    r"restored"),
            (other[:-20], r"not a store file \(truncated or damaged")):
        store.write_bytes(content)
        sim = _sim(router, tmp_path, 3)
        fsw = _fsw(router, tmp_path)
        try:
            fsw.wait_for(pattern, 60)
            assert sim.finish(120) == 0, "\n".join(sim.lines[-20:])
            assert fsw.finish(60) == 0, "\n".join(fsw.lines[-20:])
        finally:
            fsw.kill()
            sim.kill()
        assert fsw.summary()["boots"] == 1
        ps = decode_state(store.read_bytes())  # its own, from the defaults
        assert ps.boots == 1 and ps.orbit_integral_ms == 0.0
        assert ps.epoch_utc not in ("", "2000-01-01T00:00:00Z")
        assert ps.a_target_m == 6_621_500.0
