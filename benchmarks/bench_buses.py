"""Bus benchmark of the device layer, per harness (a script, not a timed test).

    .venv/bin/python benchmarks/bench_buses.py [--duration S] [HARNESS.toml ...]

For each harness (default: the packaged one) it runs the simulator and the flight
software in lockstep (fast fidelity, two threads of this process, real links: the
Zenoh-carried or SocketCAN bus, real ptys) and prints:

* CAN frames per simulated second and the bus load as a percentage of the bus's
  bit rate (classic CAN, bit stuffing included: ``drivers.csp.busload`` on the
  frames of the run's CAN log); the default harness must stay under 40 %;
* end-to-end latency emulator -> driver (wall time from the emulator's send to
  the driver's accepted message, through the real bus), p50 / p99 per link type;
* UART byte rate against the configured baud (as a share of the line's
  10-bit-per-byte capacity).

Wall time is read only through :class:`vleo_hil.clock.WallTimer`.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
from collections import defaultdict, deque
from pathlib import Path

import can
import numpy as np

from drivers.csp.busload import bus_load
from fsw.app import FlightSoftware, FswOptions
from sim_server.server import SimOptions, Simulator
from vleo_hil.clock import WallTimer
from vleo_hil.harness import Harness, default_harness_path, load_harness
from vleo_hil.zenoh_session import (
    ZenohSettings,
    close_shared,
    free_tcp_port,
    loopback_endpoint,
)


def run(harness: Harness, duration_s: float, log_dir: Path) -> dict[str, object]:
    settings = ZenohSettings().with_endpoint(loopback_endpoint(free_tcp_port()), listen=True)
    sim = Simulator(harness, settings, SimOptions(lockstep=True, duration_s=duration_s,
                                                  fidelity="fast", can_log_dir=log_dir,
                                                  publish_devices=True))
    clock = WallTimer()
    sent: dict[str, deque[int]] = defaultdict(deque)
    lat: dict[str, list[float]] = defaultdict(list)
    for em in sim.emulators:
        orig = em.port._send

        def tap(payload: bytes, port: int, name: str = em.name, orig=orig) -> int:
            sent[name].append(clock.elapsed_ns())
            return orig(payload, port)

        em.port._send = tap
    fsw = FlightSoftware(harness, settings, FswOptions(lockstep=True, ground=False))
    for d in fsw.io.drivers:
        orig_poll = d.poll

        def poll(d=d, orig_poll=orig_poll):
            out = orig_poll()
            now = clock.elapsed_ns()
            for _ in out:
                if sent[d.name]:
                    lat[harness.buses[d.port.device.bus].type].append(
                        (now - sent[d.name].popleft()) / 1e3)
            return out

        d.poll = poll  # type: ignore[method-assign]
    th = threading.Thread(target=fsw.run)
    th.start()
    wall = WallTimer()
    summary = sim.run()
    th.join()
    wall_s = wall.elapsed_s()
    sim.close()
    fsw.close()
    close_shared()
    res: dict[str, object] = {"wall_s": wall_s, "rtf": duration_s / wall_s}
    for name, spec in harness.buses.items():
        if not harness.devices_on(name):
            continue
        if spec.type == "can":
            with can.LogReader(str(log_dir / f"{name}.asc")) as reader:
                frames = list(reader)
            res[f"{name} frames/s"] = len(frames) / duration_s
            res[f"{name} load %"] = 100 * bus_load(frames, duration_s, spec.bitrate_bps)
        elif spec.type == "uart":
            tx = summary.frames_tx[name]
            rx = summary.frames_rx[name]
            cap = spec.baud / 10
            res[f"{name} bytes/s"] = (tx + rx) / duration_s
            res[f"{name} line use % (dev->fsw)"] = 100 * tx / duration_s / cap
    for kind, xs in lat.items():
        a = np.asarray(xs)
        res[f"latency {kind} p50/p99 us"] = (float(np.percentile(a, 50)),
                                             float(np.percentile(a, 99)))
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("harness", nargs="*", type=Path)
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run")
    args = ap.parse_args(argv)
    paths = args.harness or [default_harness_path()]
    worst = 0.0
    for p in paths:
        h = load_harness(p)
        with tempfile.TemporaryDirectory() as tmp:
            res = run(h, args.duration, Path(tmp))
        print(f"== {p} ({args.duration:g} s simulated, lockstep, fast fidelity)")
        for k, v in res.items():
            if isinstance(v, tuple):
                print(f"  {k:<32} {v[0]:10.0f} / {v[1]:.0f}")
            else:
                print(f"  {k:<32} {float(v):10.2f}")  # type: ignore[arg-type]
            if k.endswith("load %"):
                worst = max(worst, float(v))  # type: ignore[arg-type]
    if paths == [default_harness_path()] and worst >= 40.0:
        print(f"FAIL: default harness bus load {worst:.1f} % >= 40 %")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
