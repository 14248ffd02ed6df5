"""Speed of the scenario campaign level and of the Dask sweeps.

    .venv/bin/python benchmarks/bench_scenarios.py            # S3 30 d, S4 3 yr, Dask
    .venv/bin/python benchmarks/bench_scenarios.py --s4-days 30 --skip-dask

Reports wall and CPU time (the machine is shared: CPU time is the steadier figure),
the simulated-to-wall speed, and as the baseline of the same run the speed of the finer
Cowell reference (orbit-only RK4 at 10 s, full EGM2008 and NRLMSISE-00 every step) over
``--cowell-hours``. Dask: ``--cases`` S4 cases of ``--case-days`` on a LocalCluster
with 1 and with 2 workers (after a warm-up task per worker, cluster start excluded).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from typing import Any


def _timed(fn: Any) -> tuple[Any, float, float]:
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t, time.process_time() - c


def _s4_case(days: float, seed: int) -> float:
    """One S4 case (no dissociation) of ``days``, F10.7 scaled by the seed."""
    from testbed.scenarios import load_scenario
    from testbed.scenarios.runner import run_orbit_case

    cfg = load_scenario("S4", {"scenario.duration_s": days * 86400.0, "scenario.seed": seed,
                               "environment.f107_scale": 1.0 + 0.001 * seed,
                               "spacecraft.dissociation": False})
    return float(run_orbit_case(cfg, True, True)["rows"][-1]["a_km"])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--s4-days", type=float, default=3 * 365.25)
    ap.add_argument("--cowell-hours", type=float, default=6.0)
    ap.add_argument("--skip-dask", action="store_true")
    ap.add_argument("--cases", type=int, default=8)
    ap.add_argument("--case-days", type=float, default=60.0)
    ap.add_argument("--only-dask", action="store_true")
    a = ap.parse_args()
    from testbed.scenarios import load_scenario
    from testbed.scenarios.runner import run_orbit_case

    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}")
    run_orbit_case(load_scenario("S3", {"scenario.duration_s": 86400.0}), False, False)
    if a.only_dask:
        _dask(a)
        return

    cfg = load_scenario("S3", {"campaign.method": "cowell",
                               "scenario.duration_s": a.cowell_hours * 3600.0})
    _, w, c = _timed(lambda: run_orbit_case(cfg, False, False))
    base = a.cowell_hours * 3600.0 / c
    print(f"baseline Cowell 10 s RK4 {a.cowell_hours:g} h: wall {w:.1f} s, CPU {c:.1f} s, "
          f"{base:,.0f} sim-s per CPU-s")

    cfg = load_scenario("S3")
    res, w, c = _timed(lambda: run_orbit_case(cfg, False, False))
    days = res["rows"][-1]["t_s"] / 86400.0
    print(f"S3 (averaged, stops at 150 km after {days:.1f} d of 30): wall {w:.1f} s, "
          f"CPU {c:.1f} s, {days * 86400 / c / base:,.0f}x the baseline speed")

    cfg = load_scenario("S4", {"scenario.duration_s": a.s4_days * 86400.0,
                               "spacecraft.dissociation": False})
    res, w, c = _timed(lambda: run_orbit_case(cfg, True, True))
    print(f"S4 one case (no dissociation) {a.s4_days:g} d: wall {w:.1f} s, CPU {c:.1f} s, "
          f"{len(res['rows'])} orbit steps, {a.s4_days * 86400 / c / base:,.0f}x baseline")

    if not a.skip_dask:
        _dask(a)


def _dask(a: argparse.Namespace) -> None:
    from testbed.scenarios.sweep import dask_client

    rates = {}
    for nw in (1, 2):
        with dask_client(None, n_workers=nw) as client:
            client.gather([client.submit(_s4_case, 0.1, -1 - i, pure=False)
                           for i in range(nw)])  # warm-up: imports, JIT, data files
            t = time.perf_counter()
            client.gather([client.submit(_s4_case, a.case_days, i, pure=False)
                           for i in range(a.cases)])
            dt = time.perf_counter() - t
        rates[nw] = a.cases / dt
        print(f"Dask LocalCluster {nw} worker(s): {a.cases} S4 cases of {a.case_days:g} d "
              f"in {dt:.1f} s = {rates[nw] * 60:.1f} cases/min (load {os.getloadavg()[0]:.1f})")
    print(f"throughput 2 vs 1 worker: {rates[2] / rates[1]:.2f}x")


if __name__ == "__main__":
    main()
