"""``vleo-hil up``: start simulator, flight software and ground as separate processes.

The supervisor

* picks free loopback ports for the run (Zenoh, MAVLink, commands) so parallel
  runs never collide, and hosts the run's Zenoh router;
* starts the three processes in their own sessions (a terminal Ctrl-C reaches
  only the supervisor, which then stops them in order: simulator, flight
  software, ground);
* forwards their output with a ``[sim]``/``[fsw]``/``[ground]`` prefix and
  shows progress from the simulator's status topic;
* stops everything when ``--duration`` is reached, on Ctrl-C, or as soon as one
  process dies, saying which one and why, with a non-zero exit code;
* prints the run summary collected from the processes' ``VLEO-SUMMARY`` lines.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import secrets
import signal
import subprocess
import sys
import threading
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from vleo_hil.clock import WallTimer
from vleo_hil.harness import Harness
from vleo_hil.messages import MessageError, SimStatus, decode
from vleo_hil.zenoh_session import (
    ZenohSettings,
    free_tcp_port,
    loopback_endpoint,
    make_run_credentials,
    open_session,
    run_acl,
)

if TYPE_CHECKING:
    from testbed.scenarios.setup import ScenarioSetup

ROLES = ("sim", "fsw", "ground")
SUMMARY_PREFIX = "VLEO-SUMMARY "


def free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class UpOptions:
    harness_path: str | None = None
    lockstep: bool = True
    speed: float = 1.0
    duration_s: float | None = None
    fidelity: str = "full"
    run_dir: Path = Path("runs") / "latest"
    console: bool = True
    http_port: int | None = None
    quiet: bool = False
    key_file: Path = Path("secrets") / "link.key"
    aero: str = "table"
    can_log: bool = False
    #: a scenario (S1..S5 or a TOML path) and its ``section.key=value`` overrides
    scenario: str | None = None
    overrides: tuple[str, ...] = ()
    #: roles restarted when they die (``sim``, ``fsw``, ``ground``), at most
    #: ``max_restarts`` times each
    restart: tuple[str, ...] = ()
    max_restarts: int = 3
    #: a child seen stopped (SIGSTOP) this long, or in lockstep a tick unanswered (or an
    #: answered tick not followed) this long, is hung: ended, and named (watchdog.py)
    stop_timeout_s: float = 5.0
    hang_timeout_s: float = 45.0
    #: ground's port for stock tools (pymavlink URL); None = off
    mavlink_out: str | None = None
    #: simulator and FSW (every thread) under SCHED_FIFO at this priority; None = off
    rt_priority: int | None = None


@dataclass
class Child:
    role: str
    proc: subprocess.Popen[str]
    tail: deque[str] = field(default_factory=lambda: deque(maxlen=20))
    summary: dict[str, Any] | None = None
    reader: threading.Thread | None = None
    #: device frames accepted by each earlier (dead) boot of this role, oldest first
    earlier_boots: list[dict[str, int]] = field(default_factory=list)


def _die_with_parent() -> None:
    """In the child, before exec: get SIGKILL if the supervisor dies (Linux), so that a
    killed supervisor never leaves a simulator or flight software behind."""
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)


def _describe_exit(rc: int) -> str:
    if rc < 0:
        try:
            name = signal.Signals(-rc).name
        except ValueError:
            name = f"signal {-rc}"
        return f"killed by {name}"
    return f"exited with code {rc}"


def redact(line: str) -> str:
    """A child's output line without secrets (the console token of its sign-in URL):
    the supervisor keeps the last lines for failure reports and summary.json."""
    import re

    return re.sub(r"token=[^\s&\"']+", "token=<redacted>", line)


def dead_boot_counts(c: Child, run_dir: Path) -> dict[str, int]:
    """A dead FSW boot's accepted device frames, before the next boot rewrites them:
    from its summary if it wrote one, else from its last per-second counts file."""
    acc = (c.summary or {}).get("accepted")
    if acc is None:
        try:
            acc = json.loads((run_dir / "fsw_store" / "boot_counts.json").read_text()
                             )["accepted"]
        except (OSError, ValueError, KeyError, TypeError):
            acc = None
    return {k: v for k, v in acc.items() if isinstance(v, int)} if isinstance(
        acc, dict) else {}


def accepted_all_boots(earlier: list[dict[str, int]], last: dict[str, int]) -> dict[str, int]:
    """Per-device accepted frames summed over the FSW's boots."""
    out: dict[str, int] = {}
    for counts in [*earlier, last]:
        for dev, n in counts.items():
            out[dev] = out.get(dev, 0) + n
    return out


class Supervisor:
    """Runs one testbed (see module docstring)."""

    def __init__(self, harness: Harness, options: UpOptions, out: TextIO = sys.stdout) -> None:
        self.harness = harness
        self.opt = options
        self.out = out
        self.children: dict[str, Child] = {}
        self.events: queue.SimpleQueue[tuple[str, str]] = queue.SimpleQueue()
        self.status: SimStatus | None = None
        self._status_lock = threading.Lock()
        self.zenoh_endpoint = loopback_endpoint(free_tcp_port())
        self.mavlink_port = free_udp_port()
        self.command_port = free_udp_port()
        self.http_port = options.http_port if options.http_port is not None else 0
        self.failure: str | None = None
        self.run_id = secrets.token_hex(6)  # the archive's run table (ground --run-id)
        self.interrupted = False
        self.restarts: dict[str, int] = {}
        #: children ended by the watch, and why (named in the summary)
        self.hung: dict[str, str] = {}
        self._ended_by_watch: set[str] = set()
        from testbed.watchdog import ChildWatch

        self.watch = ChildWatch(options.lockstep, options.stop_timeout_s,
                                options.hang_timeout_s)
        self.scenario: ScenarioSetup | None = None
        if options.scenario is not None:
            self._load_scenario()

    def _load_scenario(self) -> None:
        """Resolve the scenario now, once, so that a bad file fails before any process
        starts (:class:`testbed.scenarios.config.ScenarioError` names the key); the
        processes get the resolved files :meth:`run` writes."""
        from sim_server.faults import FaultError
        from testbed.scenarios.config import ScenarioError
        from testbed.scenarios.setup import resolve_scenario

        assert self.opt.scenario is not None
        self.scenario = resolve_scenario(self.opt.scenario, self.opt.overrides)
        try:
            self.scenario.faults.check_targets(self.harness)
        except FaultError as exc:
            raise ScenarioError(f"{self.opt.scenario}: {exc}") from None
        if self.opt.duration_s is None:
            self.opt.duration_s = self.scenario.duration_s

    @property
    def fsw_config_path(self) -> Path:
        from testbed.scenarios.setup import FSW_CONFIG_NAME

        return self.opt.run_dir / FSW_CONFIG_NAME

    @property
    def sim_setup_path(self) -> Path:
        from testbed.scenarios.setup import SIM_SETUP_NAME

        return self.opt.run_dir / SIM_SETUP_NAME

    # ------------------------------------------------------------------ processes
    def _cmd(self, role: str) -> list[str]:
        base = [sys.executable, "-m", "testbed.cli", role, "--zenoh-connect",
                self.zenoh_endpoint, "--zenoh-credentials",
                str(self.opt.run_dir / "zenoh" / f"{role}.json")]
        if self.opt.harness_path:
            base += ["--harness", self.opt.harness_path]
        if self.scenario is not None:
            base += ["--epoch-utc", self.scenario.epoch_text]
        timing = ["--lockstep"] if self.opt.lockstep else ["--realtime", "--speed",
                                                           str(self.opt.speed)]
        ports = ["--mavlink-port", str(self.mavlink_port), "--command-port",
                 str(self.command_port)]
        key = ["--key-file", str(self.opt.key_file)]
        if self.opt.rt_priority is not None and role in ("sim", "fsw"):
            timing += ["--rt-priority", str(self.opt.rt_priority)]
        if role == "sim":
            cmd = base + timing + ["--fidelity", self.opt.fidelity, "--aero", self.opt.aero]
            if self.opt.can_log:
                cmd += ["--can-log", str(self.opt.run_dir)]
            if self.opt.duration_s is not None:
                cmd += ["--duration", str(self.opt.duration_s)]
            if self.scenario is not None:
                cmd += ["--setup", str(self.sim_setup_path)]
            if "fsw" in self.opt.restart:
                cmd.append("--fsw-rejoin")
            return cmd
        if role == "fsw":
            cmd = base + timing + ports + key + [
                "--record", str(self.opt.run_dir / "fsw_commands.jsonl"),
                "--store", str(self.opt.run_dir / "fsw_store")]
            if self.opt.can_log:
                cmd += ["--can-log", str(self.opt.run_dir / "fsw_can")]
            if self.scenario is not None:
                cmd += ["--config", str(self.fsw_config_path)]
            return cmd
        cmd = base + ports + key + ["--http-port", str(self.http_port), "--archive",
                                    f"sqlite:///{self.opt.run_dir / 'ground.sqlite'}",
                                    "--run-id", self.run_id, "--seed", str(self._seed())]
        if self.opt.mavlink_out:
            cmd += ["--mavlink-out", self.opt.mavlink_out]
        if not self.opt.console:
            cmd.append("--no-console")
        return cmd

    def _seed(self) -> int:
        if self.scenario is not None:
            return self.scenario.seed
        return self.harness.seed

    def _start(self, role: str) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(
            self._cmd(role), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            bufsize=1, start_new_session=True, env=env, preexec_fn=_die_with_parent)
        child = Child(role, proc)
        child.reader = threading.Thread(target=self._read, args=(child,), daemon=True,
                                        name=f"read-{role}")
        child.reader.start()
        if role in self.children:  # a restart: the lockstep protocol starts over
            self.watch.reset()
        self.children[role] = child

    def _read(self, child: Child) -> None:
        assert child.proc.stdout is not None
        for line in child.proc.stdout:
            line = line.rstrip("\n")
            if line.startswith(SUMMARY_PREFIX):
                _, _role, payload = line.split(" ", 2)
                try:
                    child.summary = json.loads(payload)
                except ValueError:
                    child.tail.append(redact(line))
                continue
            child.tail.append(redact(line))
            self.events.put((child.role, line))

    def _on_status(self, sample: Any) -> None:
        try:
            msg = decode(bytes(sample.payload))
        except MessageError:
            return
        if isinstance(msg, SimStatus):
            with self._status_lock:
                self.status = msg

    def stop_order(self) -> tuple[str, ...]:
        """Lockstep: sim, fsw, ground (the simulator's final tick ends the FSW's run).
        Real time: fsw, sim, ground: the FSW stops while its devices still answer, so its
        summary says the mode it flew in, not a "devices failed" of a vanished simulator."""
        return ROLES if self.opt.lockstep else ("fsw", "sim", "ground")

    def stop_all(self, grace_s: float = 10.0) -> None:
        """Stop in :meth:`stop_order`: SIGINT, then SIGKILL after the grace time."""
        for role in self.stop_order():
            c = self.children.get(role)
            if c is None or c.proc.poll() is not None:
                continue
            try:
                c.proc.send_signal(signal.SIGINT)
            except ProcessLookupError:
                continue
            try:
                c.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                self._say(f"{role} did not stop within {grace_s:.0f} s: killing it")
                c.proc.kill()
                c.proc.wait()
        for c in self.children.values():
            if c.reader is not None:
                c.reader.join(timeout=5.0)

    # ------------------------------------------------------------------ output
    def _say(self, text: str) -> None:
        self.out.write(text + "\n")
        self.out.flush()

    def _progress(self) -> None:
        with self._status_lock:
            st = self.status
        if st is None or self.opt.quiet:
            return
        dur = f"/{self.opt.duration_s:g}" if self.opt.duration_s is not None else ""
        frames = sum(n for _, n in st.frames_tx) + sum(n for _, n in st.frames_rx)
        rej = sum(n for _, n in st.rejected)
        self._say(f"[up] t = {st.sim_time_s:8.1f}{dur} s sim  {st.wall_time_s:6.1f} s wall  "
                  f"RTF {st.real_time_factor:6.1f}x  frames {frames}  rejected {rej}  "
                  f"overruns {st.overruns}")

    # ------------------------------------------------------------------ real time
    #: a run is not real time when the simulator misses more than this fraction of its
    #: tick deadlines or runs slower than this fraction of the asked speed
    OVERLOAD_OVERRUN_FRACTION = 0.05
    OVERLOAD_SPEED_FRACTION = 0.95

    def _check_overload(self) -> None:
        """Real time: say early (once) when the machine cannot keep the speed."""
        if self.opt.lockstep or getattr(self, "_overload_said", False):
            return
        with self._status_lock:
            st = self.status
        if st is None or st.wall_time_s < 4.0:
            return
        ticks = max(st.sim_time_s / (self.harness.step_ns / 1e9), 1.0)
        frac = st.overruns / ticks
        if (frac > self.OVERLOAD_OVERRUN_FRACTION
                or st.real_time_factor < self.OVERLOAD_SPEED_FRACTION * self.opt.speed):
            self._overload_said = True
            self._say(f"[up] cannot keep x{self.opt.speed:g} real time: sim overran "
                      f"{100 * frac:.0f} % of ticks, running at x{st.real_time_factor:.1f} "
                      "(the summary flags the run as not real time)")

    def _sample_cpu(self) -> None:
        """CPU seconds of each child so far (Linux /proc; elsewhere nothing), kept with
        the supervisor's wall time, for the CPU % of the summary."""
        if not hasattr(self, "_cpu"):
            self._cpu: dict[str, tuple[float, float]] = {}
            self._cpu_wall = WallTimer()
        tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
        for role, c in self.children.items():
            try:
                fields = Path(f"/proc/{c.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            cpu_s = (int(fields[11]) + int(fields[12])) / tick  # utime + stime
            self._cpu[role] = (cpu_s, self._cpu_wall.elapsed_s())

    def cpu_percent(self) -> dict[str, float]:
        """CPU % per process over the run (last sample; the first seconds of start-up
        included)."""
        return {r: 100.0 * cpu / wall for r, (cpu, wall) in getattr(self, "_cpu", {}).items()
                if wall > 0}

    def realtime_verdict(self, s: dict[str, Any] | None,
                         f: dict[str, Any] | None) -> dict[str, Any]:
        """Real time: whether the run kept its speed, with the figures it is judged on."""
        if self.opt.lockstep or not s:
            return {}
        ticks = max(int(s.get("ticks") or 0), round(s["sim_time_s"] / (
            self.harness.step_ns / 1e9)), 1)
        sim_frac = s.get("overruns", 0) / ticks
        rtf = s["sim_time_s"] / s["wall_time_s"] if s.get("wall_time_s") else 0.0
        rt = (f or {}).get("realtime") or {}
        fsw_frac = rt.get("overruns", 0) / max((f or {}).get("cycles", 0), 1)
        reasons = []
        if sim_frac > self.OVERLOAD_OVERRUN_FRACTION:
            reasons.append(f"sim overran {100 * sim_frac:.1f} % of ticks")
        if fsw_frac > self.OVERLOAD_OVERRUN_FRACTION:
            reasons.append(f"fsw overran {100 * fsw_frac:.1f} % of cycles")
        if rtf < self.OVERLOAD_SPEED_FRACTION * self.opt.speed:
            reasons.append(f"ran at x{rtf:.2f}")
        return {"speed": self.opt.speed, "real_time": not reasons, "reasons": reasons,
                "cpu_percent": self.cpu_percent(),
                "sim_overrun_fraction": sim_frac, "fsw_overrun_fraction": fsw_frac,
                "measured_max_speed": s.get("max_speed", 0.0), "real_time_factor": rtf}

    def _realtime_lines(self, s: dict[str, Any], f: dict[str, Any] | None,
                        v: dict[str, Any]) -> list[str]:
        rt = (f or {}).get("realtime") or {}
        lines = []
        flag = "yes" if v.get("real_time") else "NO (" + "; ".join(v.get("reasons", [])) + ")"
        lines.append(f"  real time kept     {flag}; machine could keep about "
                     f"x{v.get('measured_max_speed', 0.0):.1f} (sim tick busy p99 "
                     f"{s.get('tick_busy_p99_us', 0.0) / 1e3:.1f} ms)")
        if rt:
            o = rt["clock_offset_ms"]
            lines.append(f"  time base          {rt['time_source']}: sim-FSW clock offset "
                         f"p50 {o['p50']:.3f} p99 {o['p99']:.3f} max {o['max']:.3f} ms "
                         f"({o['edges']} edges), steps {rt['clock_steps']}, outliers "
                         f"{rt['clock_outliers']}, holdovers {rt['holdovers']}, rate "
                         f"{rt['rate_ppm']:+.1f} ppm")
            x = rt.get("clock_offset_exact_ms")
            if x:  # same host clock: the clock's own offset, without the edges' delays
                lines.append(f"  clock offset exact p50 {x['p50']:.3f} p99 {x['p99']:.3f} max "
                             f"{x['max']:.3f} ms (same host clock, {x['edges']} edges; the "
                             f"offset above is measured at the edges, their delay in it)")
            pd = rt.get("path_delay_ms")
            if pd and "p50" in pd:  # the two-way exchange with the simulator
                lines.append(f"  time path delay    p50 {pd['p50']:.3f} p99 {pd['p99']:.3f} min "
                             f"{pd['min']:.3f} ms (one way, half the round trip; "
                             f"{pd['answered']} exchanges, {pd['rejected']} rejected; "
                             f"{pd['two_way_edges']} edges measured two-way)")
            elif pd:
                lines.append(f"  time path delay    no exchange answered ({pd['rejected']} "
                             f"rejected): the edges one way")
            j = rt["cycle_start_jitter_us"]
            lines.append(f"  fsw cycle start    late p50 {j['p50_us'] / 1e3:.2f} p99 "
                         f"{j['p99_us'] / 1e3:.2f} max {j['max_us'] / 1e3:.2f} ms, "
                         f"overruns {rt['overruns']}")
            lines.append("  frame period (FSW) nominal / jitter p50 p99 max [ms] / late")
            for dev, d in rt["devices"].items():
                if "jitter_p99_ms" in d:
                    lines.append(f"    {dev:<16} {d['nominal_ms']:>6.0f} / "
                                 f"{d['jitter_p50_ms']:.1f} {d['jitter_p99_ms']:.1f} "
                                 f"{d['jitter_max_ms']:.1f} / {d['late']}")
        cpu = self.cpu_percent()
        if cpu:
            lines.append("  CPU                " + ", ".join(
                f"{r} {cpu[r]:.0f} %" for r in ROLES if r in cpu))
        return lines

    # ------------------------------------------------------------------ main loop
    #: what one run writes into its run directory (cleared before a fresh run, so that
    #: neither a stale on-board store nor an old archive leaks into it)
    RUN_FILES = ("summary.json", "reconcile.json", "fsw_config.toml", "sim_setup.toml",
                 "scenario_resolved.toml", "fsw_commands.jsonl", "ground.sqlite",
                 "ground.sqlite-wal", "ground.sqlite-shm", "*.asc")
    RUN_DIRS = ("fsw_store", "fsw_can")

    def _fresh_run_dir(self) -> None:
        import shutil

        d = self.opt.run_dir
        old = [p for pat in self.RUN_FILES for p in d.glob(pat)] + [
            d / n for n in self.RUN_DIRS if (d / n).exists()]
        if not old:
            return
        for p in old:
            if p.is_dir():
                shutil.rmtree(p)
            else:
                p.unlink()
        self._say(f"[up] run dir {d} held a previous run: its files were replaced "
                  "(use --run-dir to keep runs apart)")

    def run(self) -> int:
        self.opt.run_dir.mkdir(parents=True, exist_ok=True)
        self._fresh_run_dir()
        from icd.signing import ensure_key

        ensure_key(self.opt.key_file)
        self._reserve_summary()
        if self.scenario is not None:
            self.scenario.write(self.opt.run_dir)
        if self.opt.rt_priority is not None and not self.opt.lockstep:
            router = self._open_router_under_fifo(self.opt.rt_priority)
        else:
            router = self._open_router()
        sub = router.declare_subscriber("vleo/sim/status", self._on_status)
        watch_subs = self._watch_protocol(router)
        wall = WallTimer()
        prev = signal.signal(signal.SIGINT, self._sigint)
        prev_term = signal.signal(signal.SIGTERM, self._sigint)
        try:
            mode = "lockstep" if self.opt.lockstep else f"real time x{self.opt.speed:g}"
            scen = f", scenario {self.opt.scenario}" if self.opt.scenario else ""
            self._say(f"[up] vleo-hil testbed: {mode}, harness {self.harness.path}{scen}, "
                      f"zenoh {self.zenoh_endpoint}, run dir {self.opt.run_dir}")
            for role in ("ground", "fsw", "sim"):
                self._start(role)
            progress = WallTimer()
            while True:
                try:
                    role, line = self.events.get(timeout=0.2)
                    if not self.opt.quiet:
                        self._say(f"[{role}] {line}")
                except queue.Empty:
                    pass
                if progress.elapsed_s() >= 2.0:
                    progress.restart()
                    self._progress()
                    self._check_overload()
                    self._sample_cpu()
                if self.interrupted:
                    self._say("[up] interrupted: stopping simulator, flight software, ground")
                    break
                dead = self._check_hung() or self._check_children()
                if dead:
                    break
            self.stop_all()
            self._drain()
        finally:
            signal.signal(signal.SIGINT, prev)
            signal.signal(signal.SIGTERM, prev_term)
            sub.undeclare()
            for s in watch_subs:
                s.undeclare()
            router.close()
        try:
            self._print_summary(wall.elapsed_s())
            self._reconcile()
        finally:  # whatever happened to the files, the verdict is said
            if self.failure:
                self._say(f"[up] FAILED: {self.failure}")
        if self.failure:
            return 1
        return 130 if self.interrupted else 0

    # ------------------------------------------------------------------ hangs (watchdog.py)
    def _watch_protocol(self, router: Any) -> list[Any]:
        from vleo_hil.lockstep import ACK_KEY, TICK_KEY

        if not self.opt.lockstep:
            return []
        return [router.declare_subscriber(TICK_KEY, self.watch.on_tick),
                router.declare_subscriber(ACK_KEY, self.watch.on_ack)]

    def _live_pids(self) -> dict[str, int]:
        return {r: c.proc.pid for r, c in self.children.items() if c.proc.poll() is None}

    def _check_hung(self) -> bool:
        """End a hung child (SIGKILL: a stopped one takes no other signal); the next
        :meth:`_check_children` restarts it or fails the run naming it. Never True
        itself: the run's end is decided there."""
        v = self.watch.verdict(self._live_pids())
        if v is None:
            return False
        role, why = v
        c = self.children[role]
        self.hung[role] = why
        self._ended_by_watch.add(role)
        self._say(f"[up] {role} (pid {c.proc.pid}) {why}: ending it")
        with contextlib.suppress(ProcessLookupError):
            c.proc.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):  # SIGKILL is not refused
            c.proc.wait(timeout=10.0)
        return False

    def _exit_reason(self, role: str, rc: int) -> str:
        """Why a child ended: the watch's verdict if it ended it, else its exit; when
        another child is stopped or owes the lockstep an answer right now, that one is
        named first (the failure of this one follows from it)."""
        if role in self._ended_by_watch:
            self._ended_by_watch.discard(role)
            return self.hung[role]
        others = {r: p for r, p in self._live_pids().items() if r != role}
        b = self.watch.blame(others)
        if b is not None:
            self.hung[b[0]] = b[1]
            return (f"{_describe_exit(rc)}, after {b[0]} (pid {others[b[0]]}) {b[1]}")
        return _describe_exit(rc)

    def _open_router(self) -> Any:
        """The run's Zenoh router: per-run credentials (``RUN_DIR/zenoh``), anonymous
        sessions refused, per-key ACLs (:func:`vleo_hil.zenoh_session.run_acl`)."""
        cdir = make_run_credentials(self.opt.run_dir, self.zenoh_endpoint)
        return open_session(ZenohSettings(
            "router", (), (self.zenoh_endpoint,), auth_dictionary_file=str(cdir / "users.txt"),
            acl_json=json.dumps(run_acl())))

    def _open_router_under_fifo(self, priority: int) -> Any:
        """The router opened from a thread under SCHED_FIFO ``priority``: the threads
        Zenoh starts for it inherit the policy, so the sample path (simulator, router,
        FSW) is under the bench's scheduling as a whole; this process's main thread, and
        the ground it starts, stay ordinary."""
        got: list[Any] = []

        def open_it() -> None:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
                got.append(self._open_router())
            except BaseException as exc:  # handed to the caller's thread
                got.append(exc)

        th = threading.Thread(target=open_it, name="router-open")
        th.start()
        th.join()
        if isinstance(got[0], BaseException):
            raise got[0]
        return got[0]

    def _reconcile(self) -> None:
        """No loss: the FSW's downlink log against the ground archive and, with
        ``--can-log``, the simulator's CAN logs against the FSW's (docs/no_loss.md).
        Written to ``reconcile.json``; a loss is reported, the exit code is the run's."""
        from testbed.reconcile import ReconcileError, reconcile_run

        try:
            rep = reconcile_run(self.opt.run_dir, harness_path=self.harness.path)
        except (ReconcileError, OSError) as exc:
            self._say(f"[up] reconcile: could not check the run: {exc}")
            return
        try:
            (self.opt.run_dir / "reconcile.json").write_text(json.dumps(rep.to_dict(), indent=2,
                                                                       default=str))
        except OSError as exc:
            self._say(f"[up] reconcile: cannot write reconcile.json: {exc.strerror or exc}")
        summary_path = self.opt.run_dir / "summary.json"
        try:
            summary = json.loads(summary_path.read_text())
            summary["reconcile"] = {"ok": rep.ok, "checked": rep.checked, "lost": rep.lost}
            self._write_summary(summary)
        except (OSError, ValueError):
            pass
        text = rep.format()
        if self.opt.quiet and rep.ok:
            text = text.splitlines()[-1].strip()
        self._say("[up] " + text.replace("\n", "\n[up] "))

    def _sigint(self, signum: int, frame: object) -> None:
        self.interrupted = True

    def _check_children(self) -> bool:
        """True when the run is over (finished or a process died)."""
        for role in ROLES:
            c = self.children[role]
            rc = c.proc.poll()
            if rc is None:
                continue
            finished_ok = rc == 0 and role in ("sim", "fsw") and self.opt.duration_s is not None
            if finished_ok:
                continue
            last = "; ".join(list(c.tail)[-3:]) or "no output"
            n = self.restarts.get(role, 0)
            if role in self.opt.restart and n < self.opt.max_restarts:
                self.restarts[role] = n + 1
                why = self._exit_reason(role, rc)
                self._say(f"[up] {role} (pid {c.proc.pid}) {why}: restarting "
                          f"it ({n + 1}/{self.opt.max_restarts}) - last output: {last}")
                if c.reader is not None:
                    c.reader.join(timeout=5.0)
                earlier = [*c.earlier_boots, dead_boot_counts(c, self.opt.run_dir)] \
                    if role == "fsw" else []
                self._start(role)
                self.children[role].earlier_boots = earlier
                continue
            why = self._exit_reason(role, rc)
            culprit = next((r for r in self.hung if r != role), None)
            if culprit is not None:  # name who hung first
                self.failure = (f"{culprit} {self.hung[culprit]}; then {role} (pid "
                                f"{c.proc.pid}) {why} - last output: {last}")
            else:
                self.failure = (f"{role} (pid {c.proc.pid}) {why} - last output: {last}")
            return True
        # Normal end: the simulator reached --duration. In lockstep the FSW follows on
        # the final tick; in real time it has no end of its own and is stopped.
        sim, fsw = self.children["sim"], self.children["fsw"]
        if sim.proc.poll() == 0:
            try:  # real time: the FSW ends on the simulator's run-ending time edge
                fsw.proc.wait(timeout=30.0 if self.opt.lockstep else 10.0)
            except subprocess.TimeoutExpired:
                if self.opt.lockstep:  # it must follow the final tick: it hangs
                    self._end_hung_after_final(fsw)
                else:  # real time: it has no end of its own and is stopped in order
                    self._say("[up] the flight software did not end on the run-ending "
                              "time edge; stopping it")
            return fsw.proc.poll() is not None or not self.opt.lockstep
        return False

    # ------------------------------------------------------------------ summary.json
    #: bytes kept for summary.json from the start of a run, so that it can be written
    #: on a full disk (it is overwritten in place; JSON allows the trailing blanks)
    SUMMARY_RESERVE = 256 * 1024

    def _reserve_summary(self) -> None:
        path = self.opt.run_dir / "summary.json"
        placeholder = json.dumps({"failure": "the supervisor did not finish the run"})
        try:
            with open(path, "w") as f:
                f.write(placeholder + " " * (self.SUMMARY_RESERVE - len(placeholder) - 1)
                        + "\n")
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            self._say(f"[up] cannot reserve {path}: {exc.strerror or exc}")

    def _write_summary(self, summary: dict[str, Any]) -> None:
        """summary.json, always valid JSON: written into the space reserved at the start
        (no new blocks needed on a full disk), else as a new file; a failure is said."""
        path = self.opt.run_dir / "summary.json"
        text = json.dumps(summary, indent=2, default=str)
        data = text.encode()
        try:
            if path.exists() and path.stat().st_size >= len(data) + 1:
                size = path.stat().st_size
                with open(path, "r+b") as f:
                    f.write(data + b" " * (size - len(data) - 1) + b"\n")
                    f.flush()
                    os.fsync(f.fileno())
            else:
                tmp = path.with_name(path.name + ".tmp")
                tmp.write_bytes(data + b"\n")
                os.replace(tmp, path)
        except OSError as exc:
            self._say(f"[up] cannot write {path}: {exc.strerror or exc}")
            if self.failure is None:
                self.failure = f"supervisor: cannot write {path}: {exc.strerror or exc}"

    def _end_hung_after_final(self, fsw: Child) -> None:
        """The FSW did not exit within 30 s of the final tick: it hangs (at exit, in a
        loop); ended, and the run fails naming it instead of waiting forever."""
        why = "hung: did not exit within 30 s of the final tick"
        self._say(f"[up] fsw (pid {fsw.proc.pid}) {why}: ending it")
        self.hung["fsw"] = why
        fsw.proc.kill()
        fsw.proc.wait()
        last = "; ".join(list(fsw.tail)[-3:]) or "no output"
        self.failure = f"fsw (pid {fsw.proc.pid}) {why} - last output: {last}"

    def _drain(self) -> None:
        while True:
            try:
                role, line = self.events.get_nowait()
            except queue.Empty:
                return
            if not self.opt.quiet:
                self._say(f"[{role}] {line}")

    def _print_summary(self, wall_s: float) -> None:
        sim = self.children.get("sim")
        fsw = self.children.get("fsw")
        gnd = self.children.get("ground")
        s = sim.summary if sim else None
        f = fsw.summary if fsw else None
        g = gnd.summary if gnd else None
        lines = ["", "[up] ==================== run summary ===================="]
        if s:
            rtf = s["sim_time_s"] / s["wall_time_s"] if s.get("wall_time_s") else 0.0
            lines.append(f"  simulated time     {s['sim_time_s']:.1f} s")
            lines.append(f"  wall time          {s['wall_time_s']:.2f} s (supervisor "
                         f"{wall_s:.1f} s)")
            lines.append(f"  real-time factor   {rtf:.1f}x")
            lines.append(f"  deadline overruns  sim {s.get('overruns', 0)}, "
                         f"fsw {f.get('overruns', 0) if f else '?'}")
            lines.append("  frames per bus     " + ", ".join(
                f"{b}: tx {s['frames_tx'].get(b, 0)} / rx {s['frames_rx'].get(b, 0)}"
                for b in sorted(s["frames_tx"])) + " (simulator side; frames on CAN and "
                "Zenoh links, bytes on UARTs)")
            earlier = fsw.earlier_boots if fsw else []
            acc = accepted_all_boots(earlier, f["accepted"] if f else {})
            if f is not None:  # a restart must not hide the earlier boots
                f["accepted_all_boots"], f["earlier_boots"] = acc, earlier
            lines.append("  per device         sent by emulator / accepted by FSW"
                         + (f" (sum of {len(earlier) + 1} boots)" if earlier else ""))
            for dev in s["served"]:
                lines.append(f"    {dev:<16} {s['served'][dev]:>8} / {acc.get(dev, 0):<8}")
            rej_sim = sum(s["rejected"].values())
            rej_fsw = sum(f["rejected"].values()) if f else 0
            lines.append(f"  frames rejected    sim {rej_sim}, fsw {rej_fsw}")
            for k, v in sorted({**s["rejected"], **(f["rejected"] if f else {})}.items()):
                lines.append(f"    {k}: {v}")
        else:
            lines.append("  (no summary from the simulator)")
        if f:
            lines.append(f"  fsw                {f['cycles']} cycles, mode {f['mode']}, "
                         f"cycle p50 {f['cycle_p50_us']:.0f} us p99 {f['cycle_p99_us']:.0f} us, "
                         f"{f['commands_sent']} commands, digest {f['command_digest'][:16]}")
        if f:
            lines.extend(_hold_lines(f))
        if g:
            lines.append(f"  ground             {g.get('heartbeats', 0)} heartbeats, "
                         f"{g.get('attitude_messages', 0)} attitude, "
                         f"{g.get('messages_total', 0)} messages, gaps {g.get('gaps', 0)}")
        verdict = self.realtime_verdict(s, f)
        if verdict and s:
            lines.extend(self._realtime_lines(s, f, verdict))
        if self.restarts:
            lines.append("  restarts           " + ", ".join(
                f"{r} {n}" for r, n in sorted(self.restarts.items())))
        lines.append("[up] =======================================================")
        self._say("\n".join(lines))
        summary = {"sim": s, "fsw": f, "ground": g, "failure": self.failure,
                   "interrupted": self.interrupted, "restarts": self.restarts,
                   "hung": self.hung,
                   "scenario": self.opt.scenario, "overrides": list(self.opt.overrides),
                   "realtime": verdict}
        self._write_summary(summary)


def _hold_lines(f: dict[str, Any]) -> list[str]:
    """The FSW's survival counts and per-orbit figures of the hold."""
    out = [f"  survival           SAFE entries {f.get('safe_entries', 0)}, filter resets "
           f"{f.get('nav_resets', 0)}" + (", re-acquisition given up (SAFE until commanded)"
                                          if f.get("safe_gave_up") else "")]
    fc = f.get("saturation_forecast") or []
    if fc:
        out.append(f"  saturation forecast at {fc[0]:.0f} s: {fc[1]:.1f} min ahead")
    orbits = f.get("orbits") or []
    if orbits:
        out.append("  per orbit          n  end [s]   residual torque x/y/z [N m]        "
                   "max |rpm|  dipole use")
    for o in orbits:
        tau = "/".join(f"{v:+.1e}" for v in o["tau_res_B_Nm"])
        out.append(f"                     {o['number']:<2} {o['t1_s']:>8.0f}  {tau:<33} "
                   f"{max(o['rpm_max']):>7.0f}   {100 * o['dipole_use']:5.1f} %")
    return out
