"""``python -m ground``: run the ground station until Ctrl-C."""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path

from ground.app import DEFAULT_KEY_FILE, GroundConfig, run_ground


def _addr(s: str) -> tuple[str, int]:
    host, _, port = s.rpartition(":")
    return host or "127.0.0.1", int(port)


def main(argv: list[str] | None = None) -> int:
    """CLI of the ground process."""
    ap = argparse.ArgumentParser(prog="python -m ground", description=__doc__)
    ap.add_argument("--listen", type=_addr, default=("127.0.0.1", 14550))
    ap.add_argument("--fsw", type=_addr, default=("127.0.0.1", 14551))
    ap.add_argument("--http", type=_addr, default=("127.0.0.1", 8080))
    ap.add_argument("--archive", default=None,
                    help="archive URL (default: one per run, runs/ground/<run id>.sqlite)")
    ap.add_argument("--key", type=Path, default=DEFAULT_KEY_FILE)
    ap.add_argument("--no-signing", action="store_true")
    ap.add_argument("--no-console", action="store_true")
    ap.add_argument("--replay", default=None, help="archive URL to replay into the console")
    ap.add_argument("--replay-speed", type=float, default=10.0)
    a = ap.parse_args(argv)
    cfg = GroundConfig(a.listen, a.fsw, a.http, a.archive,
                       None if a.no_signing else a.key, not a.no_console,
                       replay_url=a.replay, replay_speed=a.replay_speed)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    stats = run_ground(cfg, stop)
    print(f"ground: {stats}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
