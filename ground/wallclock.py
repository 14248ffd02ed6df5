"""The one place in ground/ that reads the wall clock.

Used only for: HTTP session expiry, pacing the console stream (10 Hz) and the
ground HEARTBEAT (1 Hz), link staleness shown to the operator, replay pacing,
and the MAVLink 2 signing timestamp (the signing spec defines it as wall time:
10 µs units since 2015-01-01 00:00 UTC). Telemetry data are never stamped
with it: the archive stores the message's simulation time and a receive index.
"""

from __future__ import annotations

import time

_SIGNING_EPOCH_UNIX_s = 1420070400  # 2015-01-01T00:00:00Z


def monotonic_s() -> float:
    """Monotonic seconds (arbitrary origin) for expiry, pacing and staleness."""
    return time.monotonic()


def signing_timestamp_10us() -> int:
    """MAVLink 2 signing timestamp now: 10 µs units since 2015-01-01 UTC."""
    return int((time.time() - _SIGNING_EPOCH_UNIX_s) * 100_000)


def sleep_s(dt: float) -> None:
    """Sleep ``dt`` seconds (replay pacing)."""
    if dt > 0:
        time.sleep(dt)
