"""The tick budget: where the CPU time of a lockstep tick goes, per process (docs/tick_budget.md).

    .venv/bin/pip install py-spy     # the sampling profiler (not a dependency of the project)
    .venv/bin/python benchmarks/profile_up.py --duration 200 [--raw prof.txt]

Runs ``vleo-hil up --lockstep`` under ``py-spy record --subprocesses --gil`` (samples of
the thread that holds the GIL: Python work, not waits) and, at the same time, reads the
CPU time of every thread of every process from ``/proc`` (user + system, native Zenoh
threads and the router inside the supervisor included). Both are taken over the steady
state only: progress samples from ``--warm-s`` simulated seconds on, and py-spy samples
inside the simulator's and the FSW's loops (start-up, table loading and JIT are left out).

Each process's Python CPU per tick is split by the share of its loop samples in each
category (first matching rule below, innermost frame first); the native threads are their
own rows. CPU time, not wall time: on a shared machine wall time measures the neighbours.
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_up import _PROGRESS, ROLES, STEP_S, _role_processes, cli_module

_HZ = os.sysconf("SC_CLK_TCK")

#: (category, pattern on one frame "function (file:line)"), innermost frame first
LAYERS: list[tuple[str, str]] = [
    ("python-can Message objects", r"\(can/"),
    ("CAN-over-Zenoh bus (encode/decode, put)", r"drivers/can/zenoh_bus\.py"),
    ("CSP (fragment, reassemble, CRC)", r"drivers/csp/"),
    ("codecs", r"drivers/codecs/"),
    ("message schema (validate, JSON)", r"vleo_hil/messages\.py|\(json/"),
    ("fault hooks", r"sim_server/faults\.py"),
    ("links (ports, pump, pacing, pty)",
     r"drivers/links\.py|drivers/can/link\.py|drivers/zenoh_link\.py|drivers/uart/"),
    ("lockstep protocol (tick/ack)",
     r"vleo_hil/lockstep\.py|vleo_hil/lockstep_wire\.py|vleo_hil/clock\.py"),
]
#: outer-frame phases that take precedence (what the work is for, not where it runs)
PHASES: dict[str, list[tuple[str, str]]] = {
    "sim": [
        ("telemetry: truth + device monitor publish",
         r"_publish_truth|Simulator\.__init__\.<locals>\.<lambda>|MatchedPublisher|"
         r"Simulator\.status"),
        ("truth model (output, step, commands in)",
         r"TruthModel\.|_apply_commands|_apply_truth_faults"),
        ("lockstep: tick, ack, frame barrier",
         r"LockstepLeader\.tick|RejoiningLeader\.tick|_tx_counts"),
        ("emulators: serve (sample + reply)", r"DeviceEmulator\.serve|Emulator\.serve"),
        ("emulators: handle (requests, commands)", r"DeviceEmulator\.handle|Emulator\.handle"),
        ("links: advance (UART pacing, pty)", r"\.advance "),
    ],
    "fsw": [
        ("GNC (gnc_step)", r"gnc_step"),
        # the downlink's queued steps, sent after the ack while the simulator steps
        ("telemetry after the ack (off the chain)", r"_downlink_in_slack"),
        ("telemetry (MAVLink downlink)", r"telemetry_group|_drain_downlink"),
        ("FSW drivers: receive + decode", r"DeviceIO\.receive"),
        ("FSW drivers: requests + commands", r"DeviceIO\.(poll_due|command)|gnc_group"),
        ("lockstep: tick, ack, frame barrier", r"sleep_until"),
        ("FSW drivers: flush", r"DeviceIO\.flush"),
    ],
    "ground": [],
    "supervisor": [],
}
ANCHORS = {"sim": "Simulator.run ", "fsw": "FlightSoftware.run_lockstep ",
           "ground": "", "supervisor": ""}


def _threads(sup: psutil.Process) -> dict[tuple[str, str], tuple[str, float]]:
    out = {}
    for role, p in _role_processes(sup).items():
        try:
            tids = os.listdir(f"/proc/{p.pid}/task")
        except OSError:
            continue
        for t in tids:
            try:
                s = Path(f"/proc/{p.pid}/task/{t}/stat").read_text()
            except OSError:
                continue
            comm = s[s.index("(") + 1:s.rindex(")")]
            f = s[s.rindex(")") + 2:].split()
            out[(role, t)] = (comm, (int(f[11]) + int(f[12])) / _HZ)
    return out


def classify(role: str, frames: list[str]) -> str:
    for name, pat in PHASES.get(role, []):
        if name.startswith("telemetry") and any(re.search(pat, f) for f in frames):
            return name
    for f in reversed(frames):
        for name, pat in LAYERS:
            if re.search(pat, f):
                return name
    for name, pat in PHASES.get(role, []):
        if any(re.search(pat, f) for f in frames):
            return name
    if not PHASES.get(role):
        for f in reversed(frames):  # ground, supervisor: by module
            m = re.search(r"\((ground|vleo_hil|icd|pymavlink|sqlite3|sqlalchemy)/([\w/]+)\.py", f)
            if m:
                return f"{m.group(1)}/{m.group(2)}.py"
    return "other"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=200.0)
    ap.add_argument("--fidelity", choices=("full", "fast"), default="full")
    ap.add_argument("--warm-s", type=float, default=10.0)
    ap.add_argument("--rate", type=int, default=250)
    ap.add_argument("--raw", type=Path, default=None, help="keep py-spy's collapsed stacks here")
    ap.add_argument("--checkout", type=Path, default=None,
                    help="profile another checkout (e.g. main's, for the table before)")
    args = ap.parse_args()
    spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    if not Path(spy).exists():
        raise SystemExit("py-spy not found: .venv/bin/pip install py-spy")
    d = tempfile.mkdtemp(prefix="vleo-prof-")
    raw = args.raw or Path(d) / "prof.txt"
    cmd = [spy, "record", "--subprocesses", "--gil", "--nonblocking", "--rate",
           str(args.rate), "--format", "raw", "-o", str(raw), "--",
           sys.executable, "-m", cli_module(args.checkout), "up", "--lockstep", "--duration",
           str(args.duration), "--fidelity", args.fidelity, "--run-dir", d + "/run",
           "--no-console"]
    env = dict(os.environ)
    if args.checkout is not None:  # its packages shadow this checkout's editable install
        env["PYTHONPATH"] = str(args.checkout)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=d, env=env)
    spy_proc = psutil.Process(proc.pid)
    snaps: list[tuple[float, dict]] = []
    tail: list[str] = []
    assert proc.stdout is not None
    for line in proc.stdout:
        m = _PROGRESS.match(line)
        if m is None:
            tail.append(line)
            continue
        kids = spy_proc.children()
        if kids:
            snaps.append((float(m.group(1)), _threads(kids[0])))
    if proc.wait() != 0 or not snaps:
        raise SystemExit("profiled run failed:\n" + "".join(tail[-40:]))
    first = next((s for s in snaps if s[0] >= args.warm_s), None)
    if first is None or snaps[-1][0] <= first[0]:
        raise SystemExit("too few progress samples: run longer")
    last: dict = {}
    for _, th in snaps:
        last.update(th)
    ticks = (snaps[-1][0] - first[0]) / STEP_S
    native: dict[str, collections.Counter[str]] = {r: collections.Counter() for r in ROLES}
    python_us: dict[str, float] = dict.fromkeys(ROLES, 0.0)
    for key, (comm, cpu) in last.items():
        role = key[0]
        us = (cpu - first[1].get(key, (comm, 0.0))[1]) / ticks * 1e6
        if comm.startswith("python"):
            python_us[role] += us
        else:
            native[role]["Zenoh native threads (" + re.sub(r"[-_]?\d+$", "", comm) + ")"] += us

    # py-spy: per pid, the role from what its stacks run; per role, loop samples by category
    rows = []
    pid_role: dict[str, str] = {}
    for line in raw.read_text().splitlines():
        st, _, n = line.rpartition(" ")
        fr = st.split(";")
        pid = None
        cmdline = ""
        while fr and fr[0].startswith("process "):
            pid, _, cmdline = fr[0][len("process "):].partition(":")
            fr = fr[1:]
        if fr and fr[0].startswith("thread "):
            fr = fr[1:]
        rows.append((pid, fr, int(n)))
        m = re.search(r"\.cli (sim|fsw|ground) ", cmdline)
        s = " ".join(fr)
        if m:
            pid_role[str(pid)] = m.group(1)
        elif str(pid) not in pid_role:
            # a child sampled before its exec shows its parent's cmdline: by what it runs
            for role, mark in (("sim", "sim_server/server.py"), ("fsw", "fsw/app.py"),
                               ("ground", "run_ground")):
                if mark in s:
                    pid_role[str(pid)] = role
    cats: dict[str, collections.Counter[str]] = {r: collections.Counter() for r in ROLES}
    for pid, fr, n in rows:
        role = pid_role.get(str(pid), "supervisor")
        anchor = ANCHORS[role]
        if anchor:
            idx = next((j for j, f in enumerate(fr) if f.startswith(anchor)), None)
            if idx is None:
                continue  # start-up, shutdown, or a helper thread outside the loop
            fr = fr[idx + 1:]
        cats[role][classify(role, fr)] += n
    print(f"tick budget: up --lockstep --duration {args.duration:g} --fidelity {args.fidelity}, "
          f"steady state {ticks:.0f} ticks, load average {os.getloadavg()[0]:.1f}")
    print("CPU us per 0.1 s tick (Python split by py-spy --gil shares of the loop samples)")
    total = 0.0
    for role in ROLES:
        c = cats[role]
        s = sum(c.values())
        role_total = python_us[role] + sum(native[role].values())
        total += role_total
        print(f"\n{role}: {role_total:.0f} us (Python threads {python_us[role]:.0f})")
        for name, v in c.most_common():
            print(f"  {python_us[role] * v / s:7.0f}  {name}")
        if not s:
            print(f"  {python_us[role]:7.0f}  Python (ingest, console, supervision)")
        for name, v in native[role].most_common():
            print(f"  {v:7.0f}  {name}")
    print(f"\nall processes: {total:.0f} us CPU per tick")


if __name__ == "__main__":
    main()
