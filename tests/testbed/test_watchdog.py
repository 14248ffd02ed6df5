"""testbed.watchdog: the lockstep watch reads the fixed header of each tick and ack only
(kind, seq, final); junk and the wrong kind on a key are ignored, never raised. The
verdicts themselves are tested in tests/security/test_security_process_faults.py."""

from __future__ import annotations

import os
import random

from testbed.watchdog import ChildWatch
from vleo_hil import lockstep_wire as w


class _Sample:
    def __init__(self, payload: bytes) -> None:
        self.payload = payload


def _owing(watch: ChildWatch) -> tuple[str, str] | None:
    return watch.verdict({"sim": os.getpid(), "fsw": os.getpid()})


def test_the_watch_reads_seq_and_final_from_the_header_alone() -> None:
    watch = ChildWatch(lockstep=True, hang_timeout_s=0.0)
    watch.on_ack(_Sample(w.encode_ack(0, 0, {"can0": 1}, 5)))
    # a tick whose frame counts are cut off: the header is whole, and that is all it reads
    tick = w.encode_tick(1, 100_000_000, {"can0": 4, "gps": 2}, False)
    watch.on_tick(_Sample(tick[:w.HEADER_BYTES]))
    v = _owing(watch)
    assert v is not None and v[0] == "fsw" and "tick 1 not acknowledged" in v[1]
    watch.on_ack(_Sample(w.encode_ack(1, 100_000_000, {"can0": 9}, 5)[:w.HEADER_BYTES + 1]))
    v = _owing(watch)
    assert v is not None and v[0] == "sim" and "after tick 1 was acknowledged" in v[1]
    watch.on_tick(_Sample(w.encode_tick(2, 200_000_000, {}, True)))
    assert _owing(watch) is None  # the final tick: nobody owes anything


def test_junk_and_the_wrong_kind_change_nothing() -> None:
    watch = ChildWatch(lockstep=True, hang_timeout_s=0.0)
    watch.on_ack(_Sample(w.encode_ack(0, 0, {}, 5)))
    watch.on_tick(_Sample(w.encode_tick(1, 1, {}, False)))
    before = _owing(watch)
    assert before is not None and before[0] == "fsw"
    rng = random.Random(5)
    junk = [b"", b"{\"type\": \"ClockAck\", \"seq\": 9}", w.encode_tick(9, 9, {}, False)[:29],
            bytes([2]) + w.encode_ack(9, 9, {}, 0)[1:]]  # another version
    junk += [bytes(rng.randrange(256) for _ in range(rng.randrange(60))) for _ in range(2000)]
    for raw in junk:
        watch.on_ack(_Sample(raw))
        watch.on_tick(_Sample(raw))
    watch.on_ack(_Sample(w.encode_tick(1, 1, {}, False)))  # a tick on the ack key
    watch.on_tick(_Sample(w.encode_ack(7, 1, {}, 0)))  # an ack on the tick key
    v = _owing(watch)
    assert v is not None and v[0] == "fsw" and "tick 1 not acknowledged" in v[1]
