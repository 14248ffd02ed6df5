"""Real-time factor of ``vleo-hil up --lockstep`` against baselines measured in the same run.

    .venv/bin/python benchmarks/bench_up.py [--duration 600] [--fidelity full|fast]
    .venv/bin/python benchmarks/bench_up.py --duration 300 --against /tmp/main --repeat 2

Prints:

* the real-time factor (RTF) of the whole testbed in lockstep (three processes,
  Zenoh router, CSP over the Zenoh-carried CAN bus, MAVLink to the ground), over the
  whole run and over its steady state (from ``--warm-s`` simulated seconds on: start-up,
  table loading and JIT compilation are not the loop),
* the CPU time per 0.1 s tick of each process (user + system, every thread: Zenoh's
  native threads and the router inside the supervisor included) over that steady state,
  which the load of a shared machine changes far less than wall time,
* baseline A: the truth model alone, stepped in-process at the same 0.1 s step
  and fidelity (what the testbed would reach with free I/O),
* baseline B: the Zenoh round-trip floor through a router on this machine (a
  lockstep tick costs at least one round trip),
* with ``--against DIR`` (another checkout, e.g. ``git worktree add /tmp/main main``):
  the same testbed run from that checkout, alternated with this one ``--repeat`` times,
  and the ratios this / that, which are what to compare on a loaded machine.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil

ROLES = ("supervisor", "sim", "fsw", "ground")
_PROGRESS = re.compile(r"^\[up\] t =\s+([0-9.]+)")
STEP_S = 0.1


def truth_alone(duration_s: float, fidelity: str) -> float:
    """Simulated seconds per wall second of the truth model alone."""
    from sim_server.params import SpacecraftParams
    from sim_server.server import make_environment, reference_initial_state
    from sim_server.truth import TruthModel
    from vleo_hil.harness import load_harness

    h = load_harness()
    params = SpacecraftParams()
    truth = TruthModel(params, make_environment(h, fidelity, duration_s),
                       x0=reference_initial_state(params))
    truth.step(0.1)  # JIT warm-up outside the timing
    n = round(duration_s / 0.1)
    t0 = time.perf_counter()
    for _ in range(n):
        truth.step(0.1)
        truth.output()
    return duration_s / (time.perf_counter() - t0)


def zenoh_round_trip_us(n: int = 2000) -> float:
    """Median wall time of one publish/subscribe round trip through a local router."""
    import zenoh

    from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint, open_session

    ep = loopback_endpoint(free_tcp_port())
    router = open_session(ZenohSettings("router", (), (ep,)))
    a = open_session(ZenohSettings("client", (ep,)))
    b = open_session(ZenohSettings("client", (ep,)))
    qa: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    qb: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    sb = b.declare_subscriber("bench/ping", lambda s: qb.put(bytes(s.payload)))
    sa = a.declare_subscriber("bench/pong", lambda s: qa.put(bytes(s.payload)))
    rel = {"reliability": zenoh.Reliability.RELIABLE,
           "congestion_control": zenoh.CongestionControl.BLOCK}
    ping = a.declare_publisher("bench/ping", **rel)
    pong = b.declare_publisher("bench/pong", **rel)
    while True:  # handshake
        ping.put(b"x")
        try:
            qb.get(timeout=0.05)
            break
        except queue.Empty:
            continue
    while not qb.empty():
        qb.get()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        ping.put(b"p")
        qb.get()
        pong.put(b"q")
        qa.get()
        times.append(time.perf_counter() - t0)
    for x in (sa, sb, ping, pong):
        x.undeclare()
    for s in (a, b, router):
        s.close()
    return float(np.median(times) * 1e6)


@dataclass
class Point:
    sim_s: float
    wall_s: float
    cpu_s: dict[str, float]


@dataclass
class Run:
    summary: dict
    points: list[Point] = field(default_factory=list)
    warm_s: float = 10.0

    def window(self) -> tuple[Point, Point]:
        pts = [p for p in self.points if p.sim_s >= self.warm_s and len(p.cpu_s) == 4]
        if len(pts) < 2:
            raise SystemExit(f"too few progress samples after {self.warm_s:g} s "
                             f"({len(self.points)} in all): run longer")
        return pts[0], pts[-1]

    @property
    def rtf_steady(self) -> float:
        a, b = self.window()
        return (b.sim_s - a.sim_s) / (b.wall_s - a.wall_s)

    def cpu_per_tick_us(self) -> dict[str, float]:
        a, b = self.window()
        ticks = (b.sim_s - a.sim_s) / STEP_S
        return {r: (b.cpu_s[r] - a.cpu_s[r]) / ticks * 1e6 for r in ROLES}


def cli_module(checkout: Path | None = None) -> str:
    """The ``-m`` module of the ``vleo-hil`` command in ``checkout`` (default: this one):
    the CLI has moved between packages, and a baseline checkout may predate the move."""
    root = checkout if checkout is not None else Path(__file__).resolve().parents[1]
    return "testbed.cli" if (root / "testbed" / "cli.py").exists() else "vleo_hil.cli"


def _role_processes(sup: psutil.Process) -> dict[str, psutil.Process]:
    out = {"supervisor": sup}
    try:
        kids = sup.children(recursive=True)
    except psutil.NoSuchProcess:
        return out
    for k in kids:
        try:
            cmd = k.cmdline()
        except psutil.Error:
            continue
        i = next((j for j, a in enumerate(cmd) if a.endswith(".cli")), None)
        if i is not None and i + 1 < len(cmd) and cmd[i + 1] in ROLES:
            out[cmd[i + 1]] = k
    return out


def _cpu(sup: psutil.Process) -> dict[str, float]:
    out = {}
    for role, p in _role_processes(sup).items():
        try:
            t = p.cpu_times()
        except psutil.Error:
            continue
        out[role] = t.user + t.system
    return out


def testbed(duration_s: float, fidelity: str, checkout: Path | None = None,
            warm_s: float = 10.0) -> Run:
    """One ``up --lockstep`` run (from ``checkout`` if given), with its progress samples."""
    env = dict(os.environ)
    if checkout is not None:  # its packages shadow this checkout's editable install
        env["PYTHONPATH"] = str(checkout)
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", cli_module(checkout), "up", "--lockstep", "--duration",
               str(duration_s), "--fidelity", fidelity, "--run-dir", d, "--no-console"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, bufsize=1, cwd=d, env=env)
        sup = psutil.Process(proc.pid)
        points: list[Point] = []
        tail: list[str] = []
        t0 = time.monotonic()

        def reader() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                m = _PROGRESS.match(line)
                if m is not None:
                    points.append(Point(float(m.group(1)), time.monotonic() - t0, _cpu(sup)))
                else:
                    tail.append(line)
                    del tail[:-100]

        th = threading.Thread(target=reader, daemon=True)
        th.start()
        rc = proc.wait()
        th.join(timeout=10)
        if rc != 0:
            raise SystemExit(f"up failed ({rc}):\n{''.join(tail)[-3000:]}")
        return Run(json.loads((Path(d) / "summary.json").read_text()), points, warm_s)


def describe(label: str, run: Run, rt_us: float) -> None:
    s = run.summary
    sim = s["sim"]
    rtf = sim["sim_time_s"] / sim["wall_time_s"]
    per_tick_us = sim["wall_time_s"] / round(sim["sim_time_s"] / STEP_S) * 1e6
    steady = run.rtf_steady
    cpu = run.cpu_per_tick_us()
    print(f"  [{label}]")
    print(f"    real-time factor, whole run         {rtf:10.1f} x  "
          f"({per_tick_us:.0f} us per 0.1 s tick)")
    print(f"    real-time factor, steady state      {steady:10.1f} x  "
          f"({STEP_S / steady * 1e6:.0f} us per tick = "
          f"{STEP_S / steady * 1e6 / rt_us:.1f} Zenoh round trips)")
    print("    CPU per tick (steady state)         " + ", ".join(
        f"{r} {cpu[r]:.0f}" for r in ROLES) + f" us; sum {sum(cpu.values()):.0f} us")
    f = s["fsw"]
    print(f"    FSW cycle p50 / p99                 {f['cycle_p50_us']:.0f} / "
          f"{f['cycle_p99_us']:.0f} us; command digest {f['command_digest']}")
    frames = sum(sim["frames_tx"].values()) + sum(sim["frames_rx"].values())
    print(f"    frames on all links                 {frames} "
          f"({frames / sim['sim_time_s']:.0f} per simulated second)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--fidelity", choices=("full", "fast"), default="full")
    ap.add_argument("--warm-s", type=float, default=10.0,
                    help="simulated seconds left out of the steady-state figures")
    ap.add_argument("--against", type=Path, default=None,
                    help="another checkout to run as the baseline, alternated with this one")
    ap.add_argument("--repeat", type=int, default=1, help="runs per checkout (alternated)")
    args = ap.parse_args()
    runs: dict[str, list[Run]] = {"this": [], "baseline": []}
    for _ in range(max(1, args.repeat)):
        if args.against is not None:
            runs["baseline"].append(testbed(args.duration, args.fidelity, args.against,
                                            args.warm_s))
        runs["this"].append(testbed(args.duration, args.fidelity, None, args.warm_s))
    base_truth = truth_alone(min(args.duration, 600.0), args.fidelity)
    rt_us = zenoh_round_trip_us()
    print(f"vleo-hil up --lockstep --duration {args.duration:g} --fidelity {args.fidelity}"
          f" (load average {os.getloadavg()[0]:.1f})")
    for label, rs in runs.items():
        for i, r in enumerate(rs):
            describe(f"{label} {i + 1}" + (f": {args.against}" if label == "baseline" else ""),
                     r, rt_us)
    this = runs["this"]
    rtf = statistics.median(r.rtf_steady for r in this)
    print(f"  A: truth model alone, in process      {base_truth:10.1f} x")
    print(f"  B: Zenoh round trip via router        {rt_us:10.0f} us")
    print(f"  testbed (steady) / truth alone        {rtf / base_truth:10.4f}")
    print(f"  tick cost / Zenoh round trip          {STEP_S / rtf * 1e6 / rt_us:10.1f}")
    if runs["baseline"]:
        base = runs["baseline"]
        b_rtf = statistics.median(r.rtf_steady for r in base)
        cpu_this = statistics.median(sum(r.cpu_per_tick_us().values()) for r in this)
        cpu_base = statistics.median(sum(r.cpu_per_tick_us().values()) for r in base)
        print(f"  this / baseline, steady real-time factor   {rtf / b_rtf:8.2f}"
              f"  ({rtf:.1f} x against {b_rtf:.1f} x, medians of {len(this)})")
        print(f"  baseline / this, CPU per tick (all)        {cpu_base / cpu_this:8.2f}"
              f"  ({cpu_this:.0f} us against {cpu_base:.0f} us)")
        for r in ROLES:
            a = statistics.median(x.cpu_per_tick_us()[r] for x in this)
            b = statistics.median(x.cpu_per_tick_us()[r] for x in base)
            print(f"    {r:<10} CPU per tick {a:7.0f} us against {b:7.0f} us "
                  f"(baseline / this {b / max(a, 1e-9):.2f})")
        same = {r.summary["fsw"]["command_digest"] for r in this + base}
        print(f"  command digests: {'all identical' if len(same) == 1 else sorted(same)}")


if __name__ == "__main__":
    main()
