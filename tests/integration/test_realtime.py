"""Real time through real processes: one time base for simulator and FSW.

The simulator publishes SimTime edges; the FSW's clock is disciplined to them
(vleo_hil.clock.DisciplinedClock). These runs use the fast fidelity and x5 (x1 for the
one-to-one run) so that each takes at most about two minutes of wall time; the long runs
of the issue are benchmarks/bench_realtime.py. The bounds are loose enough for a loaded
2-core host (what the offsets are on an idle host is in the README's real-time section).
"Progress" is reaching ACQUIRE (the mode at the end also depends on the host's load: a
stall of a few hundred ms trips the FSW's wheel tracking check, which is right to trip).
"""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from vleo_hil.clock import NS_PER_S, WallTimer
from vleo_hil.lockstep import SIM_TIME_KEY
from vleo_hil.messages import SimTime, decode
from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint, open_session

ENV = dict(os.environ, PYTHONUNBUFFERED="1")
_SUBSCRIBERS: list[object] = []
SPEED = 5.0


def vleo(*args: str) -> list[str]:
    return [sys.executable, "-m", "testbed.cli", *args]


class Proc:
    """A testbed process whose output lines are collected by a reader thread."""

    def __init__(self, args: list[str], cwd: Path) -> None:
        self.p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, cwd=cwd, env=ENV)
        self.lines: list[str] = []
        self.q: queue.SimpleQueue[str | None] = queue.SimpleQueue()
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.lines.append(line)
            self.q.put(line)
        self.q.put(None)

    def expect(self, pattern: str, timeout_s: float) -> re.Match[str]:
        """The first line from now on matching ``pattern`` (fails after ``timeout_s``)."""
        timer = WallTimer()
        while True:
            left = timeout_s - timer.elapsed_s()
            assert left > 0, f"no {pattern!r} within {timeout_s} s:\n" + "".join(
                self.lines[-40:])
            try:
                line = self.q.get(timeout=left)
            except queue.Empty:
                continue
            assert line is not None, f"exited before {pattern!r}:\n" + "".join(self.lines[-40:])
            m = re.search(pattern, line)
            if m:
                return m

    def expect_where(self, pattern: str, ok: Callable[[re.Match[str]], bool],
                     timeout_s: float) -> re.Match[str]:
        """The first line from now on matching ``pattern`` with ``ok(match)``."""
        timer = WallTimer()
        while True:
            m = self.expect(pattern, max(timeout_s - timer.elapsed_s(), 1e-3))
            if ok(m):
                return m

    def wait(self, timeout_s: float) -> int:
        rc = self.p.wait(timeout=timeout_s)
        self._t.join(timeout=5)
        return rc

    @property
    def out(self) -> str:
        return "".join(self.lines)

    def summary(self, role: str) -> dict:
        for line in self.lines:
            if line.startswith(f"VLEO-SUMMARY {role} "):
                return json.loads(line.split(" ", 2)[2])
        raise AssertionError(f"no {role} summary:\n{self.out[-3000:]}")

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(timeout=10)


@contextmanager
def router() -> Iterator[tuple[object, str]]:
    """The run's Zenoh router on a free loopback port (as `up` hosts it)."""
    ep = loopback_endpoint(free_tcp_port())
    s = open_session(ZenohSettings("router", (), (ep,)))
    try:
        yield s, ep
    finally:
        s.close()


def time_edges(session: object) -> queue.SimpleQueue[int]:
    """The simulator's SimTime edges (t_ns), as the test's router session sees them."""
    edges: queue.SimpleQueue[int] = queue.SimpleQueue()

    def on_time(sample: object) -> None:
        msg = decode(bytes(sample.payload))  # type: ignore[attr-defined]
        if isinstance(msg, SimTime):
            edges.put(msg.t_ns)

    _SUBSCRIBERS.append(session.declare_subscriber(  # type: ignore[attr-defined]
        SIM_TIME_KEY, on_time))  # kept referenced for the test's duration
    return edges


def sim_cmd(ep: str, *extra: str) -> list[str]:
    return vleo("sim", "--realtime", "--speed", str(SPEED), "--fidelity", "fast",
                "--zenoh-connect", ep, *extra)


def fsw_cmd(ep: str, *extra: str) -> list[str]:
    return vleo("fsw", "--realtime", "--speed", str(SPEED), "--no-ground",
                "--zenoh-connect", ep, *extra)


def kept_real_time(sim: dict) -> bool:
    """Whether the simulator kept its deadlines (the supervisor's threshold: <= 5 % of the
    ticks overran). On a host too loaded for the speed, device silences are the host's."""
    ticks = max(sim["sim_time_s"] / 0.1, 1.0)
    return bool(sim["overruns"] / ticks <= 0.05)


def no_silent_device(out: str) -> None:
    silent = [ln for ln in out.splitlines() if "failed (silent)" in ln]
    assert not silent, "\n".join(silent[:10])


def run_up(tmp: Path, speed: float, duration: float) -> tuple[subprocess.CompletedProcess[str],
                                                              dict]:
    r = subprocess.run(
        vleo("up", "--realtime", "--speed", str(speed), "--duration", str(duration),
             "--fidelity", "fast", "--run-dir", str(tmp), "--no-console"),
        capture_output=True, text=True, timeout=240, cwd=tmp, env=ENV)
    assert r.returncode == 0, r.stdout[-4000:]
    return r, json.loads((tmp / "summary.json").read_text())


def check_up_run(r: subprocess.CompletedProcess[str], s: dict, offset_p99_ms: float,
                 exact_p50_ms: float | None = None) -> None:
    """``offset_p99_ms``: bound on the sim-FSW clock offset [ms of flight time]; before
    the disciplined clock it was the start-up gap times the speed (seconds); the bounds
    here allow for wall-time scheduling delays of ~10 ms x speed on a loaded host.
    ``exact_p50_ms``: bound on the median exact offset (same host clock), which the
    two-way exchange takes below the edges' one-way delay (about 1 ms at x1 before it,
    1.2-3 ms under load)."""
    out = r.stdout
    assert "Traceback" not in out and "termios.error" not in out, out[-4000:]
    fsw, sim = s["fsw"], s["sim"]
    v = s["realtime"]
    if not v["real_time"]:
        # honest overload: the run says so in the summary (and early, when the simulator's
        # status shows it); the real-time checks below need a host that keeps the speed
        assert v["reasons"] and "real time kept     NO" in out, out[-4000:]
        pytest.skip(f"host could not keep x{v['speed']:g}: {'; '.join(v['reasons'])} "
                    f"(measured max x{v['measured_max_speed']:.1f})")
    assert "mode BOOT -> ACQUIRE" in out, out[-4000:]
    no_silent_device(out)
    for dev, n in sim["served"].items():  # every device heard, nearly every frame taken
        assert fsw["accepted"][dev] >= 0.97 * n - 2, (dev, n, fsw["accepted"][dev])
    rt = fsw["realtime"]
    assert rt["time_source"] == "sim" and rt["clock_offset_ms"]["edges"] >= 0.8 * (
        sim["sim_time_s"])
    assert rt["clock_offset_ms"]["p99"] < offset_p99_ms, rt
    # the two-way exchange ran through the router: one request a cycle (10 a simulated
    # second), most answered in time
    pd = rt["path_delay_ms"]
    assert pd["answered"] >= 3 * sim["sim_time_s"], pd
    assert pd["two_way_edges"] >= 0.5 * rt["clock_offset_ms"]["edges"], pd
    assert 0.0 < pd["min"] <= pd["p50"] < 20.0, pd
    assert "time path delay    p50" in out
    if exact_p50_ms is not None:
        assert rt["clock_offset_exact_ms"]["p50"] < exact_p50_ms, rt
    assert "run ending" in out  # the FSW stopped on the simulator's last edge
    assert "time base          sim: sim-FSW clock offset" in out


@pytest.mark.timeout(300)
def test_up_realtime_x5_reaches_acquire_with_every_device_heard(tmp_path: Path) -> None:
    r, s = run_up(tmp_path, 5.0, 150.0)
    check_up_run(r, s, offset_p99_ms=250.0)


@pytest.mark.timeout(300)
def test_up_realtime_x1_reaches_acquire_with_every_device_heard(tmp_path: Path) -> None:
    r, s = run_up(tmp_path, 1.0, 45.0)
    check_up_run(r, s, offset_p99_ms=50.0, exact_p50_ms=0.8)


@pytest.mark.timeout(300)
def test_fsw_started_after_the_simulator_locks_on(tmp_path: Path) -> None:
    """The FSW starts once the simulator is past 25 s (5 wall seconds at x5)."""
    with router() as (session, ep):
        edges = time_edges(session)
        sim = Proc(sim_cmd(ep, "--duration", "200"), tmp_path)
        fsw: Proc | None = None
        try:
            while edges.get(timeout=120) < 25 * NS_PER_S:
                pass
            fsw = Proc(fsw_cmd(ep), tmp_path)
            m = fsw.expect(r"time locked: t = ([\d.]+) s", 60)
            assert float(m.group(1)) >= 25.0
            fsw.expect(r"mode BOOT -> ACQUIRE", 60)
            assert sim.wait(120) == 0, sim.out[-3000:]
            assert fsw.wait(30) == 0, fsw.out[-3000:]
        finally:
            sim.kill()
            if fsw is not None:
                fsw.kill()
    assert "run ending" in fsw.out and "Traceback" not in fsw.out, fsw.out[-3000:]
    if kept_real_time(sim.summary("sim")):
        no_silent_device(fsw.out)
    f = fsw.summary("fsw")
    assert f["flight_time_s"] >= 100.0, fsw.out[-4000:]
    if kept_real_time(sim.summary("sim")):
        assert f["realtime"]["clock_offset_ms"]["p99"] < 250.0, f["realtime"]


@pytest.mark.long
@pytest.mark.timeout(300)
def test_time_source_dropped_for_30_s_holdover_keeps_flying_and_resyncs(
        tmp_path: Path) -> None:
    with router() as (_, ep):
        fsw = Proc(fsw_cmd(ep), tmp_path)
        sim = Proc(sim_cmd(ep, "--duration", "100", "--time-gap", "30:30"), tmp_path)
        try:
            fsw.expect(r"time locked", 90)
            # (a loaded host may add short holdovers of its own: the gap's is past 29 s)
            lost = fsw.expect_where(r"t = ([\d.]+) s: time source lost",
                                    lambda m: float(m.group(1)) > 29.5, 120)
            back = fsw.expect(r"t = ([\d.]+) s: time source back after ([\d.]+) s: "
                              r"offset ([-+\d.]+) ms", 60)
            assert sim.wait(120) == 0, sim.out[-3000:]
            assert fsw.wait(30) == 0, fsw.out[-3000:]
        finally:
            sim.kill()
            fsw.kill()
    # 3 s of silence after the last edge (29 s), on the FSW's clock
    assert 30.5 <= float(lost.group(1)) <= 37.0, fsw.out[-3000:]
    if kept_real_time(sim.summary("sim")):
        # the gap on the FSW's oscillator (a simulator that fell behind its clock before
        # the gap catches up in it: 30 simulated seconds in less wall time)
        assert 29.0 <= float(back.group(2)) <= 34.0
        # the oscillator held over 30 s (a simulator falling behind its clock during the
        # gap moves its time away from the FSW's, which has nothing to follow)
        assert abs(float(back.group(3))) < 250.0
        no_silent_device(fsw.out)  # devices kept answering: flying on through the holdover
    f = fsw.summary("fsw")
    rt = f["realtime"]
    assert rt["holdovers"] >= 1, rt  # more on a host that stalls the edges for seconds
    assert f["flight_time_s"] >= 90.0, f
    assert "mode BOOT -> ACQUIRE" in fsw.out
    if kept_real_time(sim.summary("sim")):
        # the executive ran every tick through the gap (no pause, no burst)
        assert f["cycles"] >= 0.95 * f["flight_time_s"] * 10, f


@pytest.mark.long
@pytest.mark.timeout(300)
def test_simulator_restart_steps_time_and_the_fsw_resynchronises(tmp_path: Path) -> None:
    with router() as (session, ep):
        edges = time_edges(session)
        fsw = Proc(fsw_cmd(ep), tmp_path)
        sim1 = Proc(sim_cmd(ep), tmp_path)
        sim2: Proc | None = None
        try:
            fsw.expect(r"mode BOOT -> ACQUIRE", 120)
            while edges.get(timeout=120) < 40 * NS_PER_S:
                pass
            sim1.p.send_signal(signal.SIGKILL)  # the simulator dies mid-run, past 40 s
            sim1.wait(30)
            lost_at = float(fsw.expect_where(r"t = ([\d.]+) s: time source lost",
                                             lambda m: float(m.group(1)) >= 40.0,
                                             30).group(1))
            sim2 = Proc(sim_cmd(ep, "--duration", "60"), tmp_path)
            m = fsw.expect(r"time source restarted: t = ([\d.]+) s", 90)
            # the new simulator's time: from 0 again, far behind the FSW's
            assert lost_at >= 40.0 and float(m.group(1)) < 20.0
            fsw.expect(r"device links opened again", 30)
            fsw.expect(r"mode SAFE -> ACQUIRE", 60)
            assert sim2.wait(120) == 0, sim2.out[-3000:]
            assert fsw.wait(30) == 0, fsw.out[-3000:]
        finally:
            sim1.kill()
            if sim2 is not None:
                sim2.kill()
            fsw.kill()
    assert "Traceback" not in fsw.out and "run ending" in fsw.out, fsw.out[-3000:]
    f = fsw.summary("fsw")
    assert f["new_time_bases"] >= 1, fsw.out[-4000:]


@pytest.mark.timeout(300)
def test_gps_time_as_the_only_source_locks_and_flies(tmp_path: Path) -> None:
    """Harness ``fsw.time_source = "gps"``: the OBC case, no SimTime subscription."""
    from vleo_hil.harness import default_harness_path

    text = default_harness_path().read_text()
    assert 'time_source = "sim"' in text
    h = tmp_path / "gps.toml"
    h.write_text(text.replace('time_source = "sim"', 'time_source = "gps"'))
    with router() as (_, ep):
        fsw = Proc(fsw_cmd(ep, "--harness", str(h)), tmp_path)
        sim = Proc(sim_cmd(ep, "--harness", str(h), "--duration", "80"), tmp_path)
        try:
            fsw.expect(r"time locked", 90)
            fsw.expect(r"mode BOOT -> ACQUIRE", 60)
            assert sim.wait(120) == 0, sim.out[-3000:]
            # no run-ending notice without the simulator's edges: the GPS goes silent,
            # the clock holds over; the test stops the FSW as an operator would
            fsw.expect(r"time source lost", 30)
            fsw.p.send_signal(signal.SIGINT)
            assert fsw.wait(30) == 0, fsw.out[-3000:]
        finally:
            sim.kill()
            fsw.kill()
    assert "Traceback" not in fsw.out, fsw.out[-3000:]
    f = fsw.summary("fsw")
    rt = f["realtime"]
    assert rt["time_source"] == "gps" and rt["clock_offset_ms"]["edges"] >= 20, rt
    # consecutive GPS edges agree to within the read granularity (one FSW tick)
    assert rt["clock_offset_ms"]["p50"] < 100.0, rt
