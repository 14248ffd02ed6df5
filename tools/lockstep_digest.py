"""The lockstep command digest of a fixed-seed run: behaviour before and after a refactor.

Runs ``vleo-hil up --lockstep`` on the packaged default harness (its seed) for a fixed
duration and prints the FSW's ``command_digest`` (summary.json, ``fsw.command_digest``)
and the SHA-256 of the command log ``fsw_commands.jsonl``, the two things the
determinism test in tests/integration/test_up.py compares between runs. The same
digests before and after a change that should not alter behaviour (a package move, a
split of a module) say it did not:

    .venv/bin/python tools/lockstep_digest.py --duration 600
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="simulated s (default 600)")
    ap.add_argument("--fidelity", choices=("full", "fast"), default="full")
    ap.add_argument("--timeout", type=float, default=1800.0, help="wall s before giving up")
    ap.add_argument("--keep", type=Path, metavar="DIR", help="run directory to keep")
    args = ap.parse_args(argv)
    # the console script of this interpreter's environment: the same command before and
    # after the CLI module moves
    exe = Path(sys.executable).with_name("vleo-hil")
    with tempfile.TemporaryDirectory(prefix="vleo-digest-") as tmp:
        run_dir = args.keep or Path(tmp)
        run_dir.mkdir(parents=True, exist_ok=True)
        proc = subprocess.run(
            [str(exe), "up", "--lockstep", "--duration", str(args.duration),
             "--fidelity", args.fidelity, "--run-dir", str(run_dir), "--no-console",
             "--quiet"],
            capture_output=True, text=True, timeout=args.timeout, cwd=run_dir,
            env=dict(os.environ, PYTHONUNBUFFERED="1"), check=False)
        if proc.returncode != 0:
            print(proc.stdout[-3000:], proc.stderr[-3000:], sep="\n", file=sys.stderr)
            print(f"vleo-hil up exited {proc.returncode}", file=sys.stderr)
            return 1
        summary = json.loads((run_dir / "summary.json").read_text())
        log = (run_dir / "fsw_commands.jsonl").read_bytes()
        print(json.dumps({
            "duration_s": args.duration, "fidelity": args.fidelity,
            "command_digest": summary["fsw"]["command_digest"],
            "commands": len(log.splitlines()),
            "fsw_commands_sha256": hashlib.sha256(log).hexdigest(),
            "mode": summary["fsw"].get("mode")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
