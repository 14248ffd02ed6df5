"""Command line: ``vleo-hil fault inject | list | clear | campaign``.

``inject``, ``list`` and ``clear`` talk to a running testbed over Zenoh: they
publish a JSON request on ``vleo/sim/fault/inject`` and wait for the simulator's
answer on ``vleo/sim/fault/ack`` (:class:`icd.fault_injection.FaultClient`; the
simulator's side is :class:`sim_server.faults.FaultInjector`).
The request is resent every ``--resend-s`` until the answer comes (the simulator
applies a request once, whatever the number of copies), so no start-up sleep is
needed. ``fault list --kinds`` prints the vocabulary without a testbed, ``fault
campaign --plan`` the one-fault-per-kind plan of the campaign and ``fault campaign``
runs it against the closed loop (:mod:`testbed.fault_campaign`).

The integrator wires :func:`add_commands` into the ``vleo-hil`` CLI; each
sub-command sets ``func`` on the namespace: ``args.func(args)`` returns an exit code
(0 accepted, 1 refused by the simulator, 2 no answer / bad usage).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from icd.fault_injection import (
    KINDS,
    FaultClient,
    FaultError,
    check_params,
    describe_kinds,
)


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``fault inject|list|clear|campaign`` on a parent CLI's sub-parsers."""
    fault = subparsers.add_parser("fault", help="inject faults into a running testbed")
    sub = fault.add_subparsers(dest="fault_command", required=True)

    def zenoh_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("--zenoh-connect", metavar="ENDPOINT", default=None,
                       help="the testbed's Zenoh endpoint, e.g. tcp/127.0.0.1:7447 "
                            "(`vleo-hil up` prints it)")
        p.add_argument("--timeout", type=float, default=10.0,
                       help="seconds to wait for the simulator's answer (default 10)")
        p.add_argument("--resend-s", type=float, default=0.25, help=argparse.SUPPRESS)
        p.add_argument("--json", action="store_true", help="print the answer as JSON")

    i = sub.add_parser("inject", help="inject one fault, effective at the next tick")
    i.add_argument("kind", choices=sorted(KINDS), metavar="KIND",
                   help="fault kind (`vleo-hil fault list --kinds`)")
    i.add_argument("target", metavar="TARGET",
                   help="device or bus name from the harness, 'spacecraft' or 'atmosphere'")
    i.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated seconds (default: until cleared)")
    i.add_argument("--param", action="append", default=[], metavar="K=V",
                   help="fault parameter, repeatable; V is JSON (1e-3, [0,0,0.01], \"x\") "
                        "or a bare word")
    i.add_argument("--id", dest="fault_id", default="", help="name for `fault clear`")
    zenoh_args(i)
    i.set_defaults(func=cmd_inject)

    ls = sub.add_parser("list", help="faults of the running testbed (or --kinds)")
    ls.add_argument("--kinds", action="store_true",
                    help="print the fault vocabulary instead (no testbed needed)")
    zenoh_args(ls)
    ls.set_defaults(func=cmd_list)

    c = sub.add_parser("clear", help="end one fault (by id) or all, at the next tick")
    c.add_argument("fault_id", nargs="?", default=None, metavar="ID")
    c.add_argument("--all", action="store_true", help="end every fault")
    zenoh_args(c)
    c.set_defaults(func=cmd_clear)

    cp = sub.add_parser(
        "campaign", help="run every fault of the vocabulary once against the closed loop",
        description="One lockstep closed-loop run in which the faults of the vocabulary "
                    "follow each other (each active for --fault-s, then --recover-s of quiet); "
                    "prints one row per fault: detected by which FSW check and when, mode "
                    "reaction, recovered, pointing and orbit excursions. Writes campaign.json "
                    "and campaign.csv to --out. Exit 0 when every fault ran and the table was "
                    "made, 1 if the run failed, 2 on bad usage. See docs/fault_campaign.md.")
    cp.add_argument("--harness", default=None, metavar="FILE", help="harness TOML")
    cp.add_argument("--plan", action="store_true",
                    help="print the plan (one fault per kind, with onsets) and exit")
    cp.add_argument("--kinds", default=None, metavar="A,B,...",
                    help="comma-separated fault kinds, in this order (default: all)")
    cp.add_argument("--out", type=Path, default=Path("runs") / "fault_campaign",
                    metavar="DIR", help="output directory (default runs/fault_campaign)")
    cp.add_argument("--fault-s", type=float, default=30.0,
                    help="simulated seconds each fault is active (default 30)")
    cp.add_argument("--recover-s", type=float, default=90.0,
                    help="simulated seconds of quiet after each fault (default 90)")
    cp.add_argument("--settle-s", type=float, default=240.0,
                    help="simulated seconds before the first fault (default 240: the FSW is "
                         "in NOMINAL and pointing well by then)")
    cp.add_argument("--fidelity", choices=("fast", "full"), default="fast",
                    help="truth environment of the simulator (default fast)")
    cp.add_argument("--via", choices=("auto", "scenario", "inject"), default="auto",
                    help="faults from a scenario file (`up --scenario`) or injected live "
                         "over Zenoh (default auto: the scenario file when `up` takes it)")
    cp.add_argument("--isolate", default=None, metavar="A,B,...",
                    help="kinds that get a run of their own because their damage outlasts "
                         "the fault (default: bus_corrupt; 'none': one run for all)")
    cp.add_argument("--max-run-s", type=float, default=1500.0, metavar="S",
                    help="longest closed-loop run; the faults are spread over as many runs "
                         "as needed (default 1500: the wheels saturate after ~2600 s)")
    cp.add_argument("--timeout", type=float, default=None, metavar="S",
                    help="wall-clock limit of the run (default none)")
    cp.add_argument("--json", action="store_true", help="print the result as JSON")
    cp.add_argument("--verbose", action="store_true", help="echo the testbed's output")
    cp.set_defaults(func=cmd_campaign)


def parse_param(text: str) -> tuple[str, Any]:
    """``k=v`` with ``v`` parsed as JSON, else kept as a string."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise FaultError(f"--param {text!r}: expected KEY=VALUE")
    try:
        value = json.loads(raw)
    except ValueError:
        value = raw
    return key.strip(), value


def _exchange(args: argparse.Namespace, req: dict[str, Any]) -> int:
    if not args.zenoh_connect:
        print("fault: --zenoh-connect ENDPOINT is needed (the testbed's Zenoh endpoint, "
              "printed by `vleo-hil up`)", file=sys.stderr)
        return 2
    from vleo_hil.zenoh_session import ZenohSettings, open_session

    session = open_session(ZenohSettings("client", (args.zenoh_connect,)))
    client = FaultClient(session)
    try:
        ans = client.request(req, args.timeout, args.resend_s)
    except FaultError as exc:
        print(f"fault: {exc}", file=sys.stderr)
        return 2
    finally:
        client.close()
        session.close()
    if ans is None:
        print(f"fault: no answer from a simulator on {args.zenoh_connect} within "
              f"{args.timeout:g} s", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(ans, indent=2))
    if not ans.get("ok"):
        print(f"fault: refused: {ans.get('error')}", file=sys.stderr)
        return 1
    if not args.json:
        _print_answer(ans)
    return 0


def _fmt_fault(f: dict[str, Any]) -> str:
    dur = f.get("duration_ns")
    d = "until cleared" if dur is None else f"{dur / 1e9:g} s"
    ps = ", ".join(f"{k}={v}" for k, v in f.get("params", {}).items())
    return (f"{f['fault_id']:<12} {f['kind']:<22} {f['target']:<16} "
            f"from t={f['start_ns'] / 1e9:.3f} s, {d}{'; ' + ps if ps else ''}")


def _print_answer(ans: dict[str, Any]) -> None:
    op = ans.get("op")
    if op == "inject":
        print(f"fault: injected at tick {ans['tick']} (t = {ans['t_ns'] / 1e9:.3f} s)")
        print("  " + _fmt_fault(ans["fault"]))
    elif op == "clear":
        print(f"fault: cleared {', '.join(ans['cleared']) or 'nothing'} at tick {ans['tick']}")
    else:
        faults = ans.get("faults", [])
        print(f"fault: {len(faults)} fault(s) at t = {ans['t_ns'] / 1e9:.3f} s")
        for f in faults:
            print("  " + _fmt_fault(f))


def cmd_inject(args: argparse.Namespace) -> int:
    try:
        params = dict(parse_param(p) for p in args.param)
        check_params(args.kind, params)
    except FaultError as exc:
        print(f"fault: {exc}", file=sys.stderr)
        return 2
    req: dict[str, Any] = {"op": "inject", "kind": args.kind, "target": args.target,
                           "duration_s": args.duration, "params": params}
    if args.fault_id:
        req["fault_id"] = args.fault_id
    return _exchange(args, req)


def cmd_list(args: argparse.Namespace) -> int:
    if args.kinds:
        rows = describe_kinds()
        print(f"{'kind':<22} {'layer':<9} {'target':<13} parameters")
        for kind, layer, target, ps in rows:
            print(f"{kind:<22} {layer:<9} {target:<13} {ps}")
        return 0
    return _exchange(args, {"op": "list"})


def cmd_clear(args: argparse.Namespace) -> int:
    if (args.fault_id is None) == (not args.all):
        print("fault clear: give a fault ID or --all", file=sys.stderr)
        return 2
    return _exchange(args, {"op": "clear", "fault_id": args.fault_id})


def cmd_campaign(args: argparse.Namespace) -> int:
    from testbed import fault_campaign as fc
    from vleo_hil.harness import HarnessError, load_harness

    kinds = None if args.kinds is None else tuple(
        k.strip() for k in args.kinds.split(",") if k.strip())
    isolate = fc.ISOLATED_KINDS if args.isolate is None else tuple(
        k.strip() for k in args.isolate.split(",") if k.strip() and k.strip() != "none")
    try:
        settings = fc.CampaignSettings(
            out=args.out, kinds=kinds, fault_s=args.fault_s, recover_s=args.recover_s,
            fidelity=args.fidelity, harness=args.harness, via=args.via,
            settle_s=args.settle_s, timeout_s=args.timeout, isolate=isolate,
            max_run_s=args.max_run_s)
        if args.plan:
            runs = fc.campaign_runs(load_harness(args.harness), settings)
            n = sum(len(items) for _, items in runs)
            print(f"fault campaign: {n} faults in {len(runs)} run(s), each fault "
                  f"{args.fault_s:g} s then {args.recover_s:g} s of quiet, after "
                  f"{args.settle_s:g} s of settling")
            for name, items in runs:
                print(f"{name}: {items[-1].window_end_s:g} s")
                print(f"  {'onset':>8}  {'fault':<22} {'target':<30} parameters")
                for it in items:
                    ps = ", ".join(f"{k}={v}" for k, v in it.params.items())
                    print(f"  {it.onset_s:8.0f}  {it.kind:<22} {it.target:<30} {ps or '-'}")
            return 0
        res = fc.run_campaign(settings, on_line=print if args.verbose else None)
    except (HarnessError, FaultError, fc.CampaignError) as exc:
        print(f"fault campaign: {exc}", file=sys.stderr)
        return 2
    fc.write_outputs(res.rows, args.out, res.meta)
    if args.json:
        print(json.dumps({**res.meta, "rows": res.rows}, indent=2, default=str))
    else:
        print(f"fault campaign: {len(res.items)} faults via {res.meta['via']} in "
              f"{len(res.meta['runs'])} run(s), {res.meta['duration_s']:g} s simulated in "
              f"{res.meta['wall_time_s']:.0f} s")
        for r in res.meta["runs"]:
            print(f"  {r['run_dir']}: {', '.join(r['kinds'])}; last NOMINAL entry before "
                  f"the first fault at t = {r['t_nominal_s']} s")
            if r["archive_samples_outside_run"]:
                print(f"  note: {r['archive_samples_outside_run']} archived samples stamped "
                      "outside the run (a garbled time stamp reached the ground) left out")
        print(fc.format_table(res.rows))
        print(f"fault campaign: wrote {args.out / 'campaign.json'} and "
              f"{args.out / 'campaign.csv'}")
    for e in res.errors:
        print(f"fault campaign: {e}", file=sys.stderr)
    return 1 if res.errors else 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry: ``python -m testbed.fault_cli inject ...``."""
    parser = argparse.ArgumentParser(prog="vleo-hil")
    sub = parser.add_subparsers(dest="command", required=True)
    add_commands(sub)
    args = parser.parse_args(["fault", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
