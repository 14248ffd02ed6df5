"""Real-time factor of ``vleo-hil up --lockstep`` against baselines measured in the same run.

    .venv/bin/python benchmarks/bench_up.py [--duration 600] [--fidelity full|fast]

Prints:

* the real-time factor (RTF) of the whole testbed in lockstep (three processes,
  Zenoh router, CSP over the Zenoh-carried CAN bus, MAVLink to the ground),
* baseline A: the truth model alone, stepped in-process at the same 0.1 s step
  and fidelity (what the testbed would reach with free I/O),
* baseline B: the Zenoh round-trip floor through a router on this machine (a
  lockstep tick costs at least one round trip),
* the ratios, which are what to compare across machines and runs.
"""

from __future__ import annotations

import argparse
import json
import queue
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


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


def testbed(duration_s: float, fidelity: str) -> dict:
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "testbed.cli", "up", "--lockstep", "--duration",
               str(duration_s), "--fidelity", fidelity, "--run-dir", d, "--no-console",
               "--quiet"]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=d)
        if r.returncode != 0:
            raise SystemExit(f"up failed ({r.returncode}):\n{r.stdout[-3000:]}")
        return json.loads((Path(d) / "summary.json").read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--fidelity", choices=("full", "fast"), default="full")
    args = ap.parse_args()
    s = testbed(args.duration, args.fidelity)
    sim = s["sim"]
    rtf = sim["sim_time_s"] / sim["wall_time_s"]
    ticks = round(sim["sim_time_s"] / 0.1)
    per_tick_us = sim["wall_time_s"] / ticks * 1e6
    base_truth = truth_alone(min(args.duration, 600.0), args.fidelity)
    rt_us = zenoh_round_trip_us()
    print(f"vleo-hil up --lockstep --duration {args.duration:g} --fidelity {args.fidelity}")
    print(f"  testbed real-time factor           {rtf:10.1f} x  "
          f"({per_tick_us:.0f} us per 0.1 s tick)")
    print(f"  A: truth model alone, in process   {base_truth:10.1f} x")
    print(f"  B: Zenoh round trip via router     {rt_us:10.0f} us")
    print(f"  testbed / truth alone              {rtf / base_truth:10.4f}")
    print(f"  tick cost / Zenoh round trip       {per_tick_us / rt_us:10.1f}")
    f = s["fsw"]
    print(f"  FSW cycle p50 / p99                {f['cycle_p50_us']:.0f} / "
          f"{f['cycle_p99_us']:.0f} us")
    frames = sum(sim["frames_tx"].values()) + sum(sim["frames_rx"].values())
    print(f"  frames on all links                {frames} ({frames / sim['sim_time_s']:.0f} "
          "per simulated second)")


if __name__ == "__main__":
    main()
