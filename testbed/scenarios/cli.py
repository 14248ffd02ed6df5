"""Command line: ``scenario run|list|sweep|montecarlo``.

The integrator wires :func:`add_commands` into the ``vleo-hil`` CLI; stand-alone:
``python -m testbed.scenarios run S4 --out runs/s4 --duration 172800``. Each
sub-command sets ``func`` on the namespace; ``args.func(args)`` returns an exit code.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .setup import ScenarioSetup


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="ID", help="S1..S5 or a scenario TOML file")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE",
                   help="override a parameter, e.g. spacecraft.dr_cog_B_m=[0,0.02,0]")
    p.add_argument("--duration", type=float, metavar="S",
                   help="simulated duration [s] (scenario.duration_s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``scenario run|list|sweep|montecarlo`` on a parent CLI's sub-parsers."""
    sc = subparsers.add_parser("scenario", help="reference scenarios S1-S5, sweeps")
    sub = sc.add_subparsers(dest="scenario_command", required=True)

    r = sub.add_parser("run", help="run one scenario")
    _common(r)
    r.add_argument("--fidelity", choices=("hil", "campaign"), help="scenario.fidelity")
    r.add_argument("--seed", type=int, help="scenario.seed (re-run one Monte-Carlo case)")
    r.add_argument("--detail", metavar="DAY:ORBITS",
                   help="after the campaign, fly ORBITS revolutions from its state at DAY "
                        "at full fidelity (Cowell, full environment) into DIR/detail")
    r.set_defaults(func=_cmd_run)

    ls = sub.add_parser("list", help="list the packaged scenarios")
    ls.set_defaults(func=_cmd_list)

    sw = sub.add_parser("sweep", help="grid of S2 or S5 on Dask (one task per grid point)")
    _common(sw)
    _dask_args(sw)
    sw.set_defaults(func=_cmd_sweep)

    mc = sub.add_parser("montecarlo", help="Monte-Carlo dispersions of a scenario on Dask")
    _common(mc)
    _dask_args(mc)
    mc.add_argument("--runs", type=int, default=8, help="number of cases (default 8)")
    mc.add_argument("--seed", type=int, default=1, help="master seed (case seeds follow)")
    mc.add_argument("--disperse", default="seed,noise,cog,eta,sw",
                    help="comma list of: seed, noise, cog, eta, sw (default all)")
    mc.set_defaults(func=_cmd_montecarlo)


def _dask_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheduler", metavar="ADDR",
                   help="Dask scheduler, e.g. tcp://host:8786 (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=2, help="LocalCluster workers (default 2)")


def _resolve(args: argparse.Namespace) -> ScenarioSetup:
    """The scenario of the command line resolved once (file, --set, and the options
    that are keys: --duration, --fidelity, --seed)."""
    from .config import parse_override
    from .setup import resolve_scenario

    ov: dict[str, Any] = {}
    for text in args.overrides:
        k, v = parse_override(text)
        ov[k] = v
    if args.duration is not None:
        ov["scenario.duration_s"] = float(args.duration)
    if getattr(args, "fidelity", None):
        ov["scenario.fidelity"] = args.fidelity
    if getattr(args, "seed", None) is not None and args.scenario_command == "run":
        ov["scenario.seed"] = args.seed
    return resolve_scenario(args.scenario, ov)



def _cmd_run(args: argparse.Namespace) -> int:
    import json

    from .config import ScenarioError
    from .runner import run_scenario

    try:
        setup = _resolve(args)
        window = None
        if args.detail is not None:
            from .detail import check_window, parse_window

            window = parse_window(args.detail)
            check_window(setup, *window)
        summary = run_scenario(setup, args.out, progress=not args.quiet, detail=window)
    except ScenarioError as exc:
        print(f"scenario: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({"out": str(args.out), "wall_time_s": round(summary["wall_time_s"], 2),
                      "results": summary.get("results")}, default=str))
    return 0


def _cmd_list(args: argparse.Namespace) -> int:
    from .config import SCENARIO_IDS, load_scenario, scenario_path

    for sid in SCENARIO_IDS:
        cfg = load_scenario(sid)
        s = cfg["scenario"]
        print(f"{sid}  {s['kind']:<14} {s['fidelity']:<9} {s['duration_s']:>12.0f} s  "
              f"{s['description']}  ({scenario_path(sid)})")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .config import ScenarioError
    from .sweep import run_grid

    try:
        setup = _resolve(args)
    except ScenarioError as exc:
        print(f"scenario: {exc}", file=sys.stderr)
        return 2
    table = run_grid(setup, args.out, scheduler=args.scheduler, n_workers=args.workers,
                     progress=not args.quiet)
    failed = [r for r in table if r.get("status") != "ok"]
    print(f"sweep: {len(table)} points, {len(failed)} failed -> {args.out}")
    return 1 if failed else 0


def _cmd_montecarlo(args: argparse.Namespace) -> int:
    from .config import ScenarioError
    from .sweep import run_montecarlo

    try:
        setup = _resolve(args)
    except ScenarioError as exc:
        print(f"scenario: {exc}", file=sys.stderr)
        return 2
    table = run_montecarlo(setup, args.out, runs=args.runs, master_seed=args.seed,
                           disperse=tuple(x.strip() for x in args.disperse.split(",") if x),
                           scheduler=args.scheduler, n_workers=args.workers)
    failed = [r for r in table if r.get("status") != "ok"]
    for r in failed:
        print(f"montecarlo: case {r['case']} failed (seed {r['seed']}): {r['error']}\n"
              f"  re-run alone: {r['rerun']}", file=sys.stderr)
    print(f"montecarlo: {len(table)} cases, {len(failed)} failed -> {args.out}")
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (``python -m testbed.scenarios``)."""
    parser = argparse.ArgumentParser(prog="python -m testbed.scenarios")
    sub = parser.add_subparsers(dest="command", required=True)
    add_commands(sub)
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(["scenario", *argv] if argv[:1] != ["scenario"] else argv)
    return int(args.func(args))
