"""Soak test: `vleo-hil up --lockstep` at maximum speed for N simulated days, memory and loss.

Usage::

    .venv/bin/python benchmarks/soak.py [--hours 168] [--sample-s 3600] [--run-dir DIR]
        [--fidelity full|fast] [--can-log] [--json FILE]
    .venv/bin/python benchmarks/soak.py --bench-sent-log [--seconds 2000]

The first form runs the whole testbed (all devices of the packaged harness, all
frames) in lockstep with no pacing, and samples the resident set size (psutil) of
the supervisor and of every child (sim, fsw, ground) each ``--sample-s``
simulated seconds (default: every simulated hour), read from the supervisor's
progress lines. At the end it reconciles the run (:func:`testbed.reconcile.
reconcile_run`: FSW downlink log against the ground archive, and with
``--can-log`` the simulator's CAN log against the FSW's) and prints, per
process, the RSS and the peak RSS (VmHWM) at the first and at the last sample,
and the RSS slope [MB per simulated day] fitted over the samples after the first
(warm-up), with the extrapolation to 7 days. Exit code 1 when anything was lost
or the run failed.

``--bench-sent-log`` measures the cost of the FSW downlink log: the same
telemetry (one second of what the FSW publishes: HEARTBEAT, attitude, orbit,
status, actuators, TM points) through a SpacecraftLink with and without
``LinkConfig.sent_log``, in the same run; reported per frame and as a ratio.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import psutil

MB = 1024 * 1024
_PROGRESS = re.compile(r"^\[up\] t =\s+([0-9.]+)")
ROLES = ("supervisor", "sim", "fsw", "ground")


@dataclass
class Sample:
    sim_time_s: float
    wall_s: float
    rss_MB: dict[str, float]
    hwm_MB: dict[str, float]


@dataclass
class SoakResult:
    hours: float
    samples: list[Sample] = field(default_factory=list)
    exit_code: int | None = None
    wall_s: float = 0.0
    reconcile: dict[str, Any] = field(default_factory=dict)
    tail: list[str] = field(default_factory=list)

    def slope_MB_per_day(self, role: str, from_s: float = 0.0) -> float | None:
        """Least-squares RSS slope over the samples after the first (and at or after
        ``from_s`` of simulated time) [MB / simulated day]."""
        pts = [(s.sim_time_s / 86400.0, s.rss_MB[role]) for s in self.samples[1:]
               if role in s.rss_MB and s.sim_time_s >= from_s]
        if len(pts) < 2:
            return None
        n = len(pts)
        mx = sum(p[0] for p in pts) / n
        my = sum(p[1] for p in pts) / n
        sxx = sum((p[0] - mx) ** 2 for p in pts)
        if sxx == 0:
            return None
        return sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx


def _hwm_MB(proc: psutil.Process) -> float:
    """Peak resident set size (VmHWM) [MB]; 0 where /proc does not give it."""
    try:
        with open(f"/proc/{proc.pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def _processes(sup: psutil.Process) -> dict[str, psutil.Process]:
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
        if "testbed.cli" in cmd:
            i = cmd.index("testbed.cli")
            if i + 1 < len(cmd) and cmd[i + 1] in ROLES:
                out[cmd[i + 1]] = k
    return out


def sample(sup: psutil.Process, sim_time_s: float, wall_s: float) -> Sample:
    rss: dict[str, float] = {}
    hwm: dict[str, float] = {}
    for role, p in _processes(sup).items():
        try:
            rss[role] = p.memory_info().rss / MB
            hwm[role] = _hwm_MB(p)
        except psutil.Error:
            continue
    return Sample(sim_time_s, wall_s, rss, hwm)


def run_soak(hours: float, run_dir: Path, sample_s: float = 3600.0, fidelity: str = "full",
             can_log: bool = False, say: Any = print) -> SoakResult:
    """Run the soak (see the module docstring) and reconcile it."""
    from testbed.reconcile import reconcile_run

    run_dir.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "testbed.cli", "up", "--lockstep", "--duration",
           str(hours * 3600.0), "--fidelity", fidelity, "--run-dir", str(run_dir),
           "--no-console"]
    if can_log:
        cmd.append("--can-log")
    res = SoakResult(hours)
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            bufsize=1)
    sup = psutil.Process(proc.pid)
    next_sample = [sample_s]
    tail: list[str] = []
    first = threading.Event()

    def reader() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            line = line.rstrip("\n")
            m = _PROGRESS.match(line)
            if m is None:
                if not line.startswith("[sim]") and not line.startswith("[fsw] fsw: t ="):
                    tail.append(line)
                    del tail[:-200]
                continue
            t_s = float(m.group(1))
            if not first.is_set():
                first.set()
                res.samples.append(sample(sup, t_s, time.monotonic() - t0))
            if t_s >= next_sample[0]:
                while next_sample[0] <= t_s:
                    next_sample[0] += sample_s
                s = sample(sup, t_s, time.monotonic() - t0)
                res.samples.append(s)
                say(f"soak: t = {t_s / 3600:7.2f} h sim, {s.wall_s:7.0f} s wall, RSS MB "
                    + ", ".join(f"{r} {s.rss_MB.get(r, 0):.1f}" for r in ROLES))

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    res.exit_code = proc.wait()
    th.join(timeout=10)
    res.wall_s = time.monotonic() - t0
    res.tail = tail[-40:]
    rep = reconcile_run(run_dir)
    res.reconcile = rep.to_dict()
    say(rep.format())
    return res


def report(res: SoakResult) -> str:
    lines = [f"soak: {res.hours:g} h simulated in {res.wall_s:.0f} s wall "
             f"({res.hours * 3600 / max(res.wall_s, 1e-9):.1f}x real time), exit code "
             f"{res.exit_code}, {len(res.samples)} samples"]
    if res.samples:
        a, b = res.samples[0], res.samples[-1]
        half = b.sim_time_s / 2
        lines.append(f"  {'process':<11} {'RSS start':>10} {'RSS end':>9} {'peak start':>11} "
                     f"{'peak end':>9} {'slope MB/day':>13} {'2nd half':>9} "
                     f"{'7-day extrap.':>14}")
        for r in ROLES:
            if r not in b.rss_MB:
                continue
            sl = res.slope_MB_per_day(r)
            sl2 = res.slope_MB_per_day(r, half)
            use = sl2 if sl2 is not None else sl
            ext = "" if use is None else f"{b.rss_MB[r] + use * (7 - b.sim_time_s / 86400):.0f}"
            lines.append(f"  {r:<11} {a.rss_MB.get(r, 0):10.1f} {b.rss_MB[r]:9.1f} "
                         f"{a.hwm_MB.get(r, 0):11.1f} {b.hwm_MB.get(r, 0):9.1f} "
                         f"{'n/a' if sl is None else f'{sl:+.2f}':>13} "
                         f"{'n/a' if sl2 is None else f'{sl2:+.2f}':>9} {ext:>14}")
        lines.append(f"  (start = first progress line at t = {a.sim_time_s:.0f} s, end = "
                     f"t = {b.sim_time_s:.0f} s; slope fitted after the first sample, and "
                     f"over the second half, t >= {half:.0f} s, which the extrapolation uses)")
    rc = res.reconcile
    lines.append(f"  reconcile: ok {rc.get('ok')}, lost {rc.get('lost')}, downlink "
                 f"{rc.get('downlink')}")
    return "\n".join(lines)


# ---------------------------------------------------------------------- sent-log cost
def bench_sent_log(seconds: int, rounds: int = 5) -> dict[str, float]:
    """Cost of LinkConfig.sent_log: one FSW telemetry second, repeated, with and without."""
    import socket

    from fsw.comms.link import LinkConfig, SpacecraftLink
    from vleo_hil import messages as m

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    addr = ("127.0.0.1", int(sink.getsockname()[1]))

    def second(link: SpacecraftLink, k: int) -> None:
        t = k * 1_000_000_000
        link.heartbeat(t, m.Mode.NOMINAL)
        link.publish(m.AttitudeEstimate(t, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                        (1.0, 0.0, 0.0, 0.0)))
        link.publish(m.OrbitEstimate(t, (6.6e6, 0.0, 0.0), (0.0, 7.7e3, 0.0), 6.6e6, 0.001))
        link.publish(m.PpuCommand(t, 2000.0, True))
        for i in range(12):
            link.publish(m.TelemetryPoint(t, "power.solar_W", float(i), k))

    times: dict[str, list[float]] = {"without": [], "with": []}
    frames = 0
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):  # alternating passes; the minimum of each is reported
            for name in ("without", "with"):
                log = Path(tmp) / f"downlink{r}.jsonl" if name == "with" else None
                link = SpacecraftLink(LinkConfig(addr, ("127.0.0.1", 0), sent_log=log))
                t0 = time.perf_counter()
                for k in range(seconds):
                    second(link, k)
                dt = time.perf_counter() - t0
                frames = link.stats["made"]
                link.close()
                times[name].append(dt / frames * 1e6)
    sink.close()
    base, cost = min(times["without"]), min(times["with"])
    out = {"frames": float(frames), "without_us_per_frame": base, "with_us_per_frame": cost,
           "ratio_with_over_without": cost / base, "log_cost_us_per_frame": cost - base,
           "rounds": float(rounds)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=168.0, help="simulated hours (default 7 d)")
    ap.add_argument("--sample-s", type=float, default=3600.0,
                    help="simulated seconds between RSS samples (default 3600)")
    ap.add_argument("--run-dir", type=Path, default=Path("runs") / "soak")
    ap.add_argument("--fidelity", choices=("full", "fast"), default="full")
    ap.add_argument("--can-log", action="store_true",
                    help="also log and reconcile every CAN frame (about 0.1 GB per sim hour)")
    ap.add_argument("--json", type=Path, help="write samples and results here")
    ap.add_argument("--bench-sent-log", action="store_true",
                    help="measure the downlink log's cost instead of soaking")
    ap.add_argument("--seconds", type=int, default=2000,
                    help="telemetry seconds for --bench-sent-log")
    ap.add_argument("--report", type=Path, metavar="JSON",
                    help="print the report of a finished soak from its --json file")
    args = ap.parse_args(argv)
    if args.bench_sent_log:
        r = bench_sent_log(args.seconds)
        print(f"downlink log cost: {r['frames']:.0f} frames per pass, best of "
              f"{r['rounds']:.0f} alternating passes: without {r['without_us_per_frame']:.2f} "
              f"us per frame, with {r['with_us_per_frame']:.2f} us per frame; ratio "
              f"{r['ratio_with_over_without']:.3f} ({r['log_cost_us_per_frame']:+.2f} us per "
              "frame)")
        return 0
    if args.report is not None:
        d = json.loads(args.report.read_text())
        res = SoakResult(d["hours"], [Sample(**x) for x in d["samples"]], d["exit_code"],
                         d["wall_s"], d["reconcile"], d["tail"])
        print(report(res))
        return 0 if res.exit_code == 0 and res.reconcile.get("ok") else 1
    res = run_soak(args.hours, args.run_dir, args.sample_s, args.fidelity, args.can_log)
    print(report(res))
    if res.exit_code != 0:
        print("soak: the run failed; last output:\n" + "\n".join(res.tail[-20:]))
    if args.json is not None:
        from dataclasses import asdict

        args.json.write_text(json.dumps(asdict(res), indent=1, default=str))
    return 0 if res.exit_code == 0 and res.reconcile.get("ok") else 1


if __name__ == "__main__":
    sys.exit(main())
