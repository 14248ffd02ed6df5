"""Real-time HIL: long `up --realtime` runs against the lockstep run of the same
seed, figures for the README (not a test).

    .venv/bin/python benchmarks/bench_realtime.py --speed 1 --duration 7200
    .venv/bin/python benchmarks/bench_realtime.py --speed 10 --duration 36000
    .venv/bin/python benchmarks/bench_realtime.py --speed 1 --duration 600 --no-baseline
    .venv/bin/python benchmarks/bench_realtime.py --speed 1 --duration 7200 --fifo 10 \
        --baseline earlier.json    # the bench's scheduling; lockstep figures of a prior run

For each run it prints and writes (``--out``, JSON):

* whether the FSW reached NOMINAL (first entry time) and stayed there (mode transitions
  out of NOMINAL after it), navigation resets, devices reported silent;
* deadline overruns of simulator and FSW, the real-time verdict of the summary;
* the sim-FSW clock offset p50/p99/max [ms of simulation time] as measured at the edges
  (their delivery delay in it) and exact (same host clock), steps, holdovers, rate;
* per-device frame-period jitter p99 as the FSW saw it; CPU % per process;
* true pointing error rms after acquisition (from the truth topic, every 1 s, from 60 s
  after the first NOMINAL entry) and its ratio to the lockstep baseline of the same
  duration, harness and seed, measured in the same invocation (``--no-baseline`` skips it).

The host load is printed with each run: on a shared machine the figures include it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from testbed.fault_campaign import parse_event_lines  # noqa: E402
from testbed.scenarios.hil import run_hil, truth_rows  # noqa: E402


def load() -> str:
    try:
        return " ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:
        return "?"


def figures(res: Any, settle_s: float) -> dict[str, Any]:
    """Run figures from the run's output, summary and truth."""
    events = parse_event_lines(res.lines_all)
    t_nominal = next((t for t, e in events if "-> NOMINAL" in e), None)
    left = [t for t, e in events if t_nominal is not None and t > t_nominal
            and e.startswith("mode NOMINAL ->")]
    resets = sum(1 for _, e in events if "navigation reset" in e)
    silent = sorted({e.split()[0] for _, e in events if "failed (silent)" in e})
    rows = truth_rows(res.truth)
    t0 = (t_nominal if t_nominal is not None else math.inf) + settle_s
    err = [r["q_err_deg"] for r in rows if r["t_s"] >= t0]
    rms = math.sqrt(sum(e * e for e in err) / len(err)) if err else math.nan
    s = res.summary or {}
    fsw = s.get("fsw") or {}
    sim = s.get("sim") or {}
    rt = fsw.get("realtime") or {}
    return {
        "returncode": res.returncode, "wall_s": res.wall_time_s,
        "t_first_nominal_s": t_nominal, "left_nominal_at_s": left,
        "final_mode": fsw.get("mode"), "nav_resets": resets, "silent_devices": silent,
        "overruns": {"sim": sim.get("overruns"), "fsw": fsw.get("overruns")},
        "verdict": s.get("realtime"),
        "clock_offset_ms": rt.get("clock_offset_ms"),
        "clock_offset_exact_ms": rt.get("clock_offset_exact_ms"),
        "clock_steps": rt.get("clock_steps"), "rate_ppm": rt.get("rate_ppm"),
        "holdovers": rt.get("holdovers"),
        "cycle_start_jitter_us": rt.get("cycle_start_jitter_us"),
        "frame_jitter_p99_ms": {d: v.get("jitter_p99_ms") for d, v in
                                (rt.get("devices") or {}).items()},
        "cpu_percent": (s.get("realtime") or {}).get("cpu_percent"),
        "pointing_rms_deg": rms, "pointing_samples": len(err),
    }


def run(duration_s: float, timing: tuple[str, ...], fidelity: str, settle_s: float,
        run_dir: Path) -> dict[str, Any]:
    lines: list[str] = []
    print(f"run {' '.join(timing)} --duration {duration_s:g} (load {load()}) ...", flush=True)
    res = run_hil(duration_s, run_dir, ("--fidelity", fidelity), sample_dt_s=1.0,
                  on_line=lines.append, timing=timing, raise_on_timeout=False,
                  timeout_s=duration_s / float(timing[-1] if "--speed" in timing else 1)
                  * 1.5 + 600 if "--realtime" in timing else None)
    res.lines_all = lines  # type: ignore[attr-defined]
    out = figures(res, settle_s)
    out["load_after"] = load()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--fidelity", choices=("full", "fast"), default="full")
    ap.add_argument("--settle", type=float, default=60.0,
                    help="seconds after the first NOMINAL entry before pointing counts")
    ap.add_argument("--no-baseline", action="store_true", help="skip the lockstep run")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="take the lockstep figures from this earlier --out file (same "
                         "duration) instead of running them")
    ap.add_argument("--lockstep-only", action="store_true",
                    help="only the lockstep baseline (for a later --baseline)")
    ap.add_argument("--fifo", type=int, default=0, metavar="PRIO",
                    help="run the real-time `up` (all its processes and threads) under "
                         "SCHED_FIFO priority PRIO, as a bench would; the lockstep "
                         "baseline runs at normal priority")
    ap.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    a = ap.parse_args()
    if a.baseline is not None:
        prior = json.loads(a.baseline.read_text())
        if prior.get("duration_s") != a.duration or "lockstep" not in prior:
            ap.error(f"--baseline {a.baseline}: no lockstep run of {a.duration:g} s in it")
    with tempfile.TemporaryDirectory(prefix="bench_rt_") as tmp:
        res: dict[str, Any] = {"speed": a.speed, "duration_s": a.duration,
                               "fidelity": a.fidelity, "load_before": load(),
                               "fifo_priority": a.fifo}
        try:
            if a.fifo:  # inherited by the processes `up` starts
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.fifo))
        except OSError as exc:
            ap.error(f"--fifo {a.fifo}: SCHED_FIFO not permitted here ({exc})")
        if a.lockstep_only:
            res["lockstep"] = run(a.duration, ("--lockstep",), a.fidelity, a.settle,
                                  Path(tmp) / "ls")
            text = json.dumps(res, indent=2, default=str)
            print(text)
            if a.out is not None:
                a.out.write_text(text)
            return 0 if res["lockstep"]["returncode"] == 0 else 1
        res["realtime"] = run(a.duration, ("--realtime", "--speed", f"{a.speed:g}"),
                              a.fidelity, a.settle, Path(tmp) / "rt")
        if a.fifo:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        if a.baseline is not None:
            res["lockstep"] = prior["lockstep"]
            res["lockstep_from"] = str(a.baseline)
        elif not a.no_baseline:
            res["lockstep"] = run(a.duration, ("--lockstep",), a.fidelity, a.settle,
                                  Path(tmp) / "ls")
        if "lockstep" in res:
            b = res["lockstep"]["pointing_rms_deg"]
            res["pointing_ratio_rt_over_lockstep"] = (
                res["realtime"]["pointing_rms_deg"] / b if b and b > 0 else math.nan)
    text = json.dumps(res, indent=2, default=str)
    print(text)
    if a.out is not None:
        a.out.write_text(text)
    rt = res["realtime"]
    print(f"\nx{a.speed:g} {a.duration:g} s: NOMINAL at {rt['t_first_nominal_s']} s, left "
          f"{len(rt['left_nominal_at_s'])}x, nav resets {rt['nav_resets']}, silent "
          f"{rt['silent_devices'] or 'none'}, overruns {rt['overruns']}, offset "
          f"{rt['clock_offset_ms']}, exact {rt['clock_offset_exact_ms']}, pointing rms "
          f"{rt['pointing_rms_deg']:.4f} deg"
          + (f" (x{res['pointing_ratio_rt_over_lockstep']:.2f} of lockstep)"
             if "pointing_ratio_rt_over_lockstep" in res else ""))
    return 0 if rt["returncode"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
