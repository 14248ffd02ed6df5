"""The ``vleo-hil`` command line.

    vleo-hil up [--lockstep | --realtime [--speed X]] [--duration S] [--harness FILE]
    vleo-hil sim | fsw | ground [...]      each process alone (the FSW on an OBC)
    vleo-hil harness check FILE             validate a harness file
    vleo-hil canlog decode FILE [--harness H] [--json]   CAN log to device messages
    vleo-hil aero build | plot              aerodynamic tables
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any, Protocol

from testbed import extras
from vleo_hil.harness import Harness, HarnessError, load_harness
from vleo_hil.zenoh_session import ZenohSettings


def _timing(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lockstep", dest="lockstep", action="store_true", default=True,
                   help="simulator waits for the flight software every tick (default)")
    g.add_argument("--realtime", dest="lockstep", action="store_false",
                   help="pace to the wall clock (see --speed)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="real-time factor with --realtime (default 1.0)")


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds: {text!r}")
    return value


def _common(p: argparse.ArgumentParser, zenoh_listen: bool = False) -> None:
    p.add_argument("--harness", metavar="FILE", help="harness TOML (default: the packaged one)")
    p.add_argument("--zenoh-connect", metavar="ENDPOINT",
                   help="Zenoh router to join (default: the harness's zenoh.endpoint)")
    p.add_argument("--epoch-utc", metavar="ISO",
                   help="run epoch (UTC, ISO 8601) instead of the harness's run.epoch_utc")
    p.add_argument("--zenoh-connect-timeout", metavar="S", type=_positive_seconds, default=10.0,
                   help="seconds to keep trying to reach the Zenoh router before giving "
                        "up (default 10; an OBC that boots before the simulator: more)")
    p.add_argument("--zenoh-credentials", metavar="FILE",
                   help="Zenoh credentials (JSON, mode 0600) for a router that "
                        "authenticates; `vleo-hil up` passes each process its own")
    if zenoh_listen:
        p.add_argument("--zenoh-listen", metavar="ENDPOINT",
                       help="listen as the run's Zenoh router (to run alone)")
        p.add_argument("--zenoh-users", metavar="FILE",
                       help="with --zenoh-listen: the router's user:password dictionary "
                            "(mode 0600, e.g. RUN_DIR/zenoh/users.txt); sessions whose "
                            "credentials are not in it are refused (hosts beyond loopback)")


def _ports(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mavlink-port", type=int, help="ground MAVLink UDP port on 127.0.0.1")
    p.add_argument("--command-port", type=int, help="FSW command UDP port on 127.0.0.1")
    p.add_argument("--key-file", type=Path, default=Path("secrets") / "link.key",
                   help="MAVLink signing key (created by the ground if missing)")


def _scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", metavar="ID|FILE",
                   help="fly a scenario: S1..S5 or a scenario TOML (initial state, "
                        "spacecraft, environment, noise, [[faults]]; see scenario list)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE",
                   help="override a scenario parameter, e.g. orbit.attitude0=vnb")


PLUGIN_COMMANDS = ("sim_server.aero.cli", "testbed.scenarios.cli", "testbed.fault_cli",
                   "testbed.reconcile", "ground.export")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="vleo-hil", description=(
        "Hardware-in-the-loop testbed of a 6U air-breathing VLEO CubeSat."))
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    up = sub.add_parser("up", help="start simulator + flight software + ground")
    _timing(up)
    up.add_argument("--harness", metavar="FILE", help="harness TOML (default: packaged)")
    up.add_argument("--duration", type=float, metavar="S",
                    help="simulated seconds to run (default: until Ctrl-C)")
    up.add_argument("--fidelity", choices=("full", "fast"), default="full",
                    help="truth environment: full (EGM2008 120x120, MSIS, IGRF, DE421) "
                         "or fast (J2, analytic Sun)")
    up.add_argument("--run-dir", type=Path, default=Path("runs") / "latest",
                    help="where the run's archive, command log and summary go")
    up.add_argument("--no-console", action="store_true", help="no web console")
    up.add_argument("--http-port", type=int, default=None,
                    help="console port on 127.0.0.1 (default: a free one)")
    up.add_argument("--quiet", action="store_true", help="only the summary")
    up.add_argument("--aero", choices=("table", "flat"), default="table",
                    help="aerodynamics: panel-method table (default) or flat plate")
    up.add_argument("--can-log", action="store_true",
                    help="log every CAN frame to <run dir>/<bus>.asc (see canlog decode)")
    _scenario_args(up)
    up.add_argument("--restart", default="", metavar="ROLES",
                    help="comma list of processes (sim, fsw, ground) to restart when they "
                         "die, e.g. --restart fsw")
    up.add_argument("--max-restarts", type=int, default=3, metavar="N",
                    help="restarts per process with --restart (default 3)")
    up.add_argument("--mavlink-out", metavar="URL",
                    help="MAVLink port for stock tools (pymavlink URL, e.g. "
                         "udpout:127.0.0.1:14550): the downlink mirrored to MAVProxy, QGC or a "
                         "script, their signed uplink to the FSW through the same checks")

    sim = sub.add_parser("sim", help="run the simulator alone")
    _timing(sim)
    _common(sim, zenoh_listen=True)
    sim.add_argument("--duration", type=float, metavar="S")
    sim.add_argument("--fidelity", choices=("full", "fast"), default="full")
    sim.add_argument("--aero", choices=("table", "flat"), default="table",
                     help="aerodynamics: panel-method table (default) or flat plate")
    sim.add_argument("--fsw-timeout", type=float, default=30.0,
                     help="seconds to wait for the FSW's cycle before giving up")
    sim.add_argument("--can-log", type=Path, metavar="DIR",
                     help="write every CAN frame sent and received to DIR/<bus>.asc "
                          "(simulation-time stamps)")
    _scenario_args(sim)
    sim.add_argument("--setup", type=Path, metavar="FILE",
                     help="fly a resolved scenario set-up (the sim_setup.toml `up` writes "
                          "once for its processes)")
    sim.add_argument("--fsw-rejoin", action="store_true",
                     help="lockstep: a flight software that goes silent may come back "
                          "(wait for its hello instead of stopping)")
    sim.add_argument("--time-gap", action="append", default=[], metavar="START:DURATION",
                     help="real time: publish no time edge for DURATION simulated seconds "
                          "from START (the bench test of a time source that drops out)")

    fsw = sub.add_parser("fsw", help="run the flight software alone (as on an OBC)")
    _timing(fsw)
    _common(fsw)
    _ports(fsw)
    fsw.add_argument("--duration", type=float, metavar="S")
    fsw.add_argument("--unsigned", action="store_true",
                     help="accept unsigned MAVLink commands (no key file); without it the "
                          "FSW refuses to start when --key-file is missing")
    fsw.add_argument("--record", type=Path, help="write every actuator command to FILE")
    fsw.add_argument("--no-ground", action="store_true", help="no MAVLink link")
    fsw.add_argument("--config", type=Path, metavar="FILE",
                     help="on-board configuration (TOML: [gnc] GncConfig fields, epoch_utc, "
                          "[store] period_s; see docs/fsw.md)")
    fsw.add_argument("--store", type=Path, metavar="DIR",
                     help="on-board store: orbit-control state restored at start (boot in "
                          "SAFE) and saved periodically; the downlink log goes here too")
    fsw.add_argument("--can-log", type=Path, metavar="DIR",
                     help="write every CAN frame of the FSW side to DIR/<bus>.asc")
    fsw.add_argument("--tick-timeout", type=float, default=30.0, metavar="S",
                     help="lockstep: seconds without a tick before the simulator counts as "
                          "lost (default 30)")
    fsw.add_argument("--time-lock-timeout", type=float, default=30.0, metavar="S",
                     help="real time: seconds to wait for the time source before the first "
                          "cycle (default 30; then the FSW flies on its own clock)")
    fsw.add_argument("--exit-on-leader-loss", action="store_true",
                     help="lockstep: stop when the simulator is lost (default: hold safe on "
                          "the FSW's own clock and resume when ticks return)")

    gnd = sub.add_parser("ground", help="run the ground station alone")
    _common(gnd)
    _ports(gnd)
    gnd.add_argument("--http-port", type=int, help="console port on 127.0.0.1 (0 = free)")
    gnd.add_argument("--archive", default=None,
                     help="archive URL: sqlite:///PATH or postgresql://... (default: one "
                          "per run, runs/ground/<run id>.sqlite)")
    gnd.add_argument("--run-id", help="run id for the archive's run table (default: random)")
    gnd.add_argument("--seed", type=int, help="the run's seed (default: the harness's)")
    gnd.add_argument("--mavlink-out", metavar="URL",
                     help="port for stock tools (pymavlink URL, e.g. udpout:127.0.0.1:14550): "
                          "downlink mirrored, their signed uplink forwarded to the FSW")
    gnd.add_argument("--no-console", action="store_true")
    gnd.add_argument("--replay", metavar="URL", help="replay an archived run")

    har = sub.add_parser("harness", help="harness files")
    hsub = har.add_subparsers(dest="harness_command", required=True)
    chk = hsub.add_parser("check", help="validate a harness file")
    chk.add_argument("file", nargs="?", help="harness TOML (default: the packaged one)")

    crd = sub.add_parser("creds", help="print the Zenoh bus arguments of a running testbed "
                                       "(for can.logger / can.viewer)")
    crd.add_argument("run_dir", type=Path, metavar="RUN_DIR",
                     help="the run directory of `vleo-hil up` (default runs/latest)")
    crd.add_argument("--identity", default="operator",
                     help="whose credentials (default operator: reads every topic, "
                          "may request faults, may not publish CAN frames)")

    clog = sub.add_parser("canlog", help="CAN logs of a run")
    csub = clog.add_subparsers(dest="canlog_command", required=True)
    dec = csub.add_parser("decode", help="turn a CAN log (ASC, BLF, candump) into device "
                                         "messages, one line each")
    dec.add_argument("file", type=Path, help="log file (format by suffix)")
    dec.add_argument("--harness", metavar="FILE", help="harness TOML (default: packaged)")
    dec.add_argument("--bus", help="only the devices of this CAN bus of the harness")
    dec.add_argument("--json", action="store_true", help="JSON lines instead of a table")
    dec.add_argument("--csp-version", type=int, choices=(1, 2), default=1)

    # Sub-command families that live with their subsystem; each registers its own
    # parser and sets ``func`` on the namespace.
    import importlib

    for module in PLUGIN_COMMANDS:
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:  # a subsystem that is not installed yet, or its extra
            if exc.name is None or not (module.startswith(exc.name)
                                        or extras.is_extra_module(exc.name)):
                raise
            continue
        mod.add_commands(sub)
    return ap


def _settings(args: argparse.Namespace, harness: Harness) -> ZenohSettings:
    listen = getattr(args, "zenoh_listen", None)
    if listen:
        users = getattr(args, "zenoh_users", None)
        return ZenohSettings(auth_dictionary_file=str(users) if users else None
                             ).with_endpoint(listen, listen=True)
    timeout_s = getattr(args, "zenoh_connect_timeout", 10.0)
    return ZenohSettings(connect_timeout_s=timeout_s).with_endpoint(
        args.zenoh_connect or harness.zenoh_endpoint, listen=False)


def cmd_creds(args: argparse.Namespace) -> int:
    """``vleo-hil creds RUN_DIR``: the ``--bus-kwargs`` python-can's tools need."""
    import shlex

    from vleo_hil.zenoh_session import CREDENTIALS_DIR, CredentialsError, load_credentials

    path = args.run_dir / CREDENTIALS_DIR / f"{args.identity}.json"
    try:
        creds = load_credentials(path)
    except CredentialsError as exc:
        print(f"vleo-hil: {exc}", file=sys.stderr)
        return 2
    # the password stays in the file (0600): a command line is visible to every user
    print(f"-i zenoh -c can0 --bus-kwargs zenoh_endpoint={creds.endpoint} "
          f"zenoh_credentials={shlex.quote(str(path.resolve()))}")
    return 0


def _use_credentials(args: argparse.Namespace) -> None:
    from vleo_hil.zenoh_session import (
        CredentialsError,
        check_private,
        load_credentials,
        set_process_credentials,
    )

    path = getattr(args, "zenoh_credentials", None)
    if path:
        set_process_credentials(load_credentials(path))
    users = getattr(args, "zenoh_users", None)
    if users:
        if not getattr(args, "zenoh_listen", None):
            raise CredentialsError("--zenoh-users goes with --zenoh-listen")
        check_private(Path(users))


def _parse_epoch(text: str) -> datetime:
    from vleo_hil.clock import parse_utc

    try:
        return parse_utc(text)
    except ValueError as exc:
        raise HarnessError(f"--epoch-utc: {exc}") from None


def _install_stop() -> threading.Event:
    """SIGINT/SIGTERM set the returned event: every loop ends cleanly."""
    stop = threading.Event()

    def handler(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def cmd_up(args: argparse.Namespace, harness: Harness) -> int:
    if (msg := extras.check("up", "sim", "ground")) is not None:
        print(msg, file=sys.stderr)
        return 2
    from testbed.scenarios.config import ScenarioError
    from testbed.supervisor import ROLES, Supervisor, UpOptions

    restart = tuple(r.strip() for r in args.restart.split(",") if r.strip())
    bad = [r for r in restart if r not in ROLES]
    if bad:
        print(f"vleo-hil: --restart: unknown process {bad[0]!r} (sim, fsw, ground)",
              file=sys.stderr)
        return 2
    if args.overrides and args.scenario is None:
        print("vleo-hil: --set needs --scenario", file=sys.stderr)
        return 2
    opts = UpOptions(harness_path=args.harness, lockstep=args.lockstep, speed=args.speed,
                     duration_s=args.duration, fidelity=args.fidelity, run_dir=args.run_dir,
                     console=not args.no_console, http_port=args.http_port,
                     quiet=args.quiet, aero=args.aero, can_log=args.can_log,
                     scenario=args.scenario, overrides=tuple(args.overrides),
                     restart=restart, max_restarts=args.max_restarts,
                     mavlink_out=args.mavlink_out)
    try:
        sup = Supervisor(harness, opts)
    except ScenarioError as exc:
        print(f"vleo-hil: {exc}", file=sys.stderr)
        return 2
    # the run's files (summary.json, archive, logs, stores) are the operator's alone:
    # the supervisor and every child it starts create them 0600 / 0700
    os.umask(0o077)
    return sup.run()


def cmd_sim(args: argparse.Namespace, harness: Harness) -> int:
    if (msg := extras.check("sim", "sim")) is not None:
        print(msg, file=sys.stderr)
        return 2
    from sim_server.server import SimOptions, Simulator

    params = setup = None
    duration = args.duration
    if args.scenario is not None or args.setup is not None:
        from sim_server.faults import FaultError
        from testbed.scenarios.config import ScenarioError
        from testbed.scenarios.setup import load_sim_setup, resolve_scenario

        if args.scenario is not None and args.setup is not None:
            print("sim: --scenario or --setup, not both", file=sys.stderr, flush=True)
            return 2
        try:
            if args.setup is not None:  # resolved by `up` (its run dir's sim_setup.toml)
                run = load_sim_setup(args.setup)
            else:
                run = resolve_scenario(args.scenario, args.overrides).sim_scenario()
            if run.setup.faults is not None:
                run.setup.faults.check_targets(harness)
        except (ScenarioError, FaultError) as exc:
            print(f"sim: {exc}", file=sys.stderr, flush=True)
            return 2
        params, setup = run.params, run.setup
        # the scenario's epoch, seed and wing layout are the run's (the FSW and ground
        # get the epoch with --epoch-utc from the supervisor)
        harness = run.harness_for(harness)
        duration = duration if duration is not None else run.duration_s
    if args.overrides and args.scenario is None:
        print("sim: --set needs --scenario", file=sys.stderr)
        return 2
    stop = _install_stop()
    try:
        gaps = tuple(_time_gap(g) for g in args.time_gap)
    except ValueError as exc:
        print(f"sim: --time-gap: {exc}", file=sys.stderr, flush=True)
        return 2
    opts = SimOptions(lockstep=args.lockstep, speed=args.speed, duration_s=duration,
                      fidelity=args.fidelity, fsw_timeout_s=args.fsw_timeout,
                      can_log_dir=args.can_log, aero=args.aero,
                      fsw_rejoin=bool(args.fsw_rejoin), time_gaps=gaps)
    sim = Simulator(harness, _settings(args, harness), opts, params=params, stop=stop,
                    **({"setup": setup} if setup is not None else {}))
    print(f"sim: {len(sim.emulators)} devices on {', '.join(sim.links)}; "
          f"{'lockstep, waiting for the flight software' if opts.lockstep else 'real time'}",
          flush=True)
    return _run_program("sim", sim)


class _Program(Protocol):
    def run(self) -> Any: ...
    def close(self) -> None: ...


def _run_program(role: str, program: _Program) -> int:
    """Run the simulator or the FSW to its end: its summary line, or the reason it stopped
    (a lockstep or link error: exit 2)."""
    from drivers.links import LinkError
    from vleo_hil.clock import LockstepError

    try:
        summary = program.run()
    except (LockstepError, LinkError) as exc:
        print(f"{role}: stopped: {exc}", file=sys.stderr, flush=True)
        return 2
    finally:
        program.close()
    _print_summary(role, summary)
    return 0


def _time_gap(text: str) -> tuple[float, float]:
    """``START:DURATION`` in simulated seconds (both finite, START >= 0, DURATION > 0)."""
    import math

    try:
        a, d = (float(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"expected START:DURATION in seconds, got {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(d) and a >= 0 and d > 0):
        raise ValueError(f"START >= 0 and DURATION > 0 (finite), got {text!r}")
    return a, d


def _print_summary(role: str, summary: object) -> None:
    import json

    payload = dict(summary) if isinstance(summary, dict) else dict(summary.__dict__)
    rtf = getattr(summary, "real_time_factor", None)
    if rtf is not None:
        payload["real_time_factor"] = rtf
    sys.stdout.write(f"VLEO-SUMMARY {role} {json.dumps(payload, default=float)}\n")
    sys.stdout.flush()


def cmd_fsw_main(args: argparse.Namespace, harness: Harness) -> int:
    from fsw.app import FlightSoftware, FswOptions

    if args.mavlink_port is not None or args.command_port is not None:
        harness = harness.with_overrides(
            mavlink_port=args.mavlink_port or harness.mavlink_port,
            fsw_command_port=args.command_port or harness.fsw_command_port)
    from fsw.storage import ConfigError, FswConfigFile, load_config

    try:
        conf = load_config(args.config) if args.config is not None else FswConfigFile()
    except ConfigError as exc:
        print(f"fsw: {exc}", file=sys.stderr, flush=True)
        return 2
    stop = _install_stop()
    key = None
    if not args.no_ground and not args.unsigned:
        if not (args.key_file and args.key_file.exists()):
            print(f"fsw: signing key {args.key_file} not found: refusing to accept "
                  "commands unsigned (create it with the ground or `vleo-hil up`, or "
                  "give --unsigned explicitly)", file=sys.stderr, flush=True)
            return 2
        key = args.key_file
    # --epoch-utc on the command line wins over the file's epoch_utc
    epoch = None if getattr(args, "epoch_utc", None) else conf.epoch_utc
    try:
        opts = FswOptions(lockstep=args.lockstep, speed=args.speed, duration_s=args.duration,
                          ground=not args.no_ground, key_file=key,
                          unsigned=bool(args.unsigned and not args.no_ground),
                          record=args.record,
                          gnc_overrides=conf.gnc_overrides, epoch_utc=epoch,
                          config_name=str(args.config or "fsw.toml"), store_dir=args.store,
                          store_period_s=conf.store_period_s or 60.0,
                          can_log_dir=args.can_log, tick_timeout_s=args.tick_timeout,
                          hold_on_leader_loss=not args.exit_on_leader_loss,
                          time_lock_timeout_s=args.time_lock_timeout)
    except ValueError as exc:
        print(f"fsw: {exc}", file=sys.stderr, flush=True)
        return 2
    for d in (args.record.parent if args.record else None, args.store, args.can_log):
        if d is not None:
            d.mkdir(parents=True, exist_ok=True)
    try:
        fsw = FlightSoftware(harness, _settings(args, harness), opts, stop=stop)
    except ConfigError as exc:
        print(f"fsw: {exc}", file=sys.stderr, flush=True)
        return 2
    link = fsw.link
    sign = ("no ground link" if link is None else
            f"signing on (key id {link.key_id})" if link.signing else
            "signing OFF (--unsigned): unsigned commands are accepted")
    print(f"fsw: {len(fsw.io.drivers)} device drivers on {', '.join(fsw.io.links)}; {sign}",
          flush=True)
    return _run_program("fsw", fsw)


def cmd_ground(args: argparse.Namespace, harness: Harness) -> int:
    import dataclasses

    from ground.app import GroundConfig, run_ground

    stop = _install_stop()
    mav = args.mavlink_port or harness.mavlink_port
    cmdp = args.command_port or harness.fsw_command_port
    http = args.http_port if args.http_port is not None else harness.http_port
    archive = args.archive
    if archive is not None and archive.startswith("sqlite:///"):
        Path(archive[len("sqlite:///"):]).parent.mkdir(parents=True, exist_ok=True)
    import hashlib

    try:
        h_sha = hashlib.sha256(Path(harness.path).read_bytes()).hexdigest()
    except OSError:
        h_sha = ""
    cfg = GroundConfig(mavlink_listen=(harness.ground_host, mav),
                       fsw_addr=(harness.fsw_host, cmdp),
                       http_addr=("127.0.0.1", http), archive_url=archive,
                       key_file=args.key_file, console=not args.no_console,
                       epoch_utc=harness.epoch_utc, replay_url=args.replay,
                       zenoh_endpoint=None if args.replay else (
                           args.zenoh_connect or harness.zenoh_endpoint),
                       run_id=args.run_id, harness=str(harness.path), harness_sha256=h_sha,
                       seed=harness.seed if args.seed is None else args.seed,
                       mavlink_out=args.mavlink_out)

    def say(text: str) -> None:
        print(text, flush=True)

    stats = run_ground(cfg, stop, say)
    _print_summary("ground", dataclasses.asdict(stats) if dataclasses.is_dataclass(stats)
                   else stats)
    return 0


def cmd_canlog_decode(args: argparse.Namespace, harness: Harness) -> int:
    from drivers.canlog import decode_log
    from drivers.errors import RejectCounters

    if not args.file.is_file():
        print(f"vleo-hil: {args.file}: no such log file", file=sys.stderr)
        return 2
    rc = RejectCounters()
    n = 0
    try:
        for entry in decode_log(args.file, harness, bus=args.bus, csp_version=args.csp_version,
                                counters=rc):
            print(entry.as_json() if args.json else entry.as_row())
            n += 1
    except (ValueError, OSError) as exc:
        print(f"vleo-hil: {args.file}: cannot read the log: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # pragma: no cover - `| head`
        return 0
    rej = ", ".join(f"{k} {v}" for k, v in rc.as_pairs()) or "none"
    print(f"{n} device messages; rejected: {rej}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; output piped into a reader that quits (``| head``) ends quietly."""
    try:
        rc = _main(argv)
        sys.stdout.flush()  # a broken pipe shows here, not at interpreter exit
        return rc
    except BrokenPipeError:
        import os

        # stdout is gone: point it at /dev/null so the final flush cannot fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def _main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from vleo_hil.zenoh_session import CredentialsError

    if args.command == "creds":
        return cmd_creds(args)
    try:
        _use_credentials(args)
    except CredentialsError as exc:
        print(f"vleo-hil: --zenoh-credentials: {exc}", file=sys.stderr)
        return 2
    try:
        if args.command == "harness":
            h = load_harness(args.file)
            print(f"{h.path}: OK - {len(h.devices)} devices on {len(h.buses)} buses, "
                  f"step {h.step_ns / 1e9:g} s")
            for d in h.devices.values():
                where = f"{d.bus}@{d.address}" if d.address is not None else d.bus
                print(f"  {d.name:<16} {d.kind:<8} {where:<10} {d.rate_Hz:g} Hz")
            return 0
        if hasattr(args, "func"):  # aero, scenario, fault: the subsystem's own commands
            return int(args.func(args) or 0)
        harness = load_harness(getattr(args, "harness", None))
        if getattr(args, "epoch_utc", None):
            harness = harness.with_overrides(epoch_utc=_parse_epoch(args.epoch_utc))
    except HarnessError as exc:
        print(f"vleo-hil: {exc}", file=sys.stderr)
        return 2
    if args.command == "up":
        return cmd_up(args, harness)
    if args.command == "sim":
        return _run_role("sim", cmd_sim, args, harness)
    if args.command == "fsw":
        return _run_role("fsw", cmd_fsw_main, args, harness)
    if args.command == "canlog":
        return cmd_canlog_decode(args, harness)
    if args.command == "ground":
        return _run_role("ground", cmd_ground, args, harness)
    raise AssertionError(args.command)  # pragma: no cover


#: exit code of a role process that failed on an unexpected exception
EXIT_INTERNAL_ERROR = 70
#: seconds a failing role process gives its Zenoh sessions to close before it leaves anyway
EXIT_GRACE_S = 5.0


def _run_role(role: str, fn: object, args: argparse.Namespace, harness: Harness) -> int:
    """Run a role; an unexpected exception (after Zenoh is open, Zenoh's threads would
    keep the process alive) ends the process within :data:`EXIT_GRACE_S` with
    :data:`EXIT_INTERNAL_ERROR` and the traceback on stderr, so the supervisor sees it die."""
    import os
    import traceback
    from collections.abc import Callable

    assert callable(fn)
    run: Callable[[argparse.Namespace, Harness], int] = fn
    try:
        return run(args, harness)
    except Exception as exc:
        traceback.print_exc()
        print(f"{role}: internal error ({type(exc).__name__}: {exc}): exiting", file=sys.stderr,
              flush=True)
        # leave even if closing the sessions hangs
        killer = threading.Timer(EXIT_GRACE_S, os._exit, args=(EXIT_INTERNAL_ERROR,))
        killer.daemon = True
        killer.start()
        from vleo_hil.zenoh_session import close_shared

        try:
            close_shared()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(EXIT_INTERNAL_ERROR)


if __name__ == "__main__":
    sys.exit(main())
