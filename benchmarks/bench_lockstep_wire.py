"""The lockstep tick and ack codec against the JSON message schema, in the same run.

    .venv/bin/python benchmarks/bench_lockstep_wire.py [--n 20000] [--repeat 5]

Per tick, both ends of the protocol: the simulator encodes a tick and decodes an ack,
the FSW decodes the tick and encodes the ack. Baseline: what the transports did
before the binary layout, ``messages.encode(ClockTick(...))`` / ``messages.decode``
(dataclass validation and JSON); this: :mod:`vleo_hil.lockstep_wire`. The counts are
those of the default harness's links. Both are timed alternately, ``--repeat`` times,
in one process: the ratio is what carries over to a loaded machine, the microseconds
are this machine's at this load.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from vleo_hil import lockstep_wire as w
from vleo_hil.messages import ClockAck, ClockTick, decode, encode

SIM_TX = {"can0": 41_234, "gps_uart": 6_001}
FSW_TX = {"can0": 38_765}


def json_tick(n: int) -> None:
    for seq in range(n):
        t_ns = seq * 100_000_000
        raw = encode(ClockTick(t_ns=t_ns, seq=seq, tx_counts=tuple(sorted(SIM_TX.items())),
                               final=False))
        tick = decode(raw)
        assert isinstance(tick, ClockTick)
        counts = dict(tick.tx_counts)
        raw = encode(ClockAck(t_ns=tick.t_ns, seq=tick.seq, tx_counts=tuple(sorted(
            FSW_TX.items())), cycle_ns=350_000))
        ack = decode(raw)
        assert isinstance(ack, ClockAck)
        counts = dict(ack.tx_counts)
    del counts


def binary_tick(n: int) -> None:
    for seq in range(n):
        t_ns = seq * 100_000_000
        tick = w.decode_tick(w.encode_tick(seq, t_ns, SIM_TX, False))
        ack = w.decode_ack(w.encode_ack(tick.seq, tick.t_ns, FSW_TX, 350_000))
    del ack


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20_000, help="ticks per timing")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    times: dict[str, list[float]] = {"json": [], "binary": []}
    json_tick(100)
    binary_tick(100)
    for _ in range(args.repeat):
        for name, fn in (("json", json_tick), ("binary", binary_tick)):
            t0 = time.perf_counter()
            fn(args.n)
            times[name].append((time.perf_counter() - t0) / args.n * 1e6)
    j, b = statistics.median(times["json"]), statistics.median(times["binary"])
    print(f"tick + ack, both ends (load average {os.getloadavg()[0]:.1f}, median of "
          f"{args.repeat} x {args.n} ticks)")
    print(f"  JSON message schema (baseline)   {j:8.1f} us per tick")
    print(f"  lockstep_wire                    {b:8.1f} us per tick")
    print(f"  baseline / this                  {j / b:8.1f}")
    print(f"  tick {len(w.encode_tick(1, 1, SIM_TX, False))} bytes against "
          f"{len(encode(ClockTick(t_ns=1, seq=1, tx_counts=tuple(SIM_TX.items()))))} "
          f"in JSON")


if __name__ == "__main__":
    main()
