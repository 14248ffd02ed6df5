"""The one place in ground/ that reads the wall clock.

Used only for: the wall-clock start and end of a run in the archive's run table,
HTTP session expiry, pacing the console stream (10 Hz) and the
ground HEARTBEAT (1 Hz), link staleness shown to the operator, replay pacing,
and the MAVLink 2 signing timestamp (the signing spec defines it as wall time:
10 µs units since 2015-01-01 00:00 UTC). Telemetry data are never stamped
with it: the archive stores the message's simulation time and a receive index.
"""

from __future__ import annotations

from datetime import datetime

from vleo_hil.clock import host_monotonic_s, host_sleep_s, host_unix_time_s, host_utc_now

_SIGNING_EPOCH_UNIX_s = 1420070400  # 2015-01-01T00:00:00Z


def monotonic_s() -> float:
    """Monotonic seconds (arbitrary origin) for expiry, pacing and staleness."""
    return host_monotonic_s()


def signing_timestamp_10us() -> int:
    """MAVLink 2 signing timestamp now: 10 µs units since 2015-01-01 UTC."""
    return int((host_unix_time_s() - _SIGNING_EPOCH_UNIX_s) * 100_000)


def sleep_s(dt: float) -> None:
    """Sleep ``dt`` seconds (replay pacing)."""
    host_sleep_s(dt)


def utc_now() -> datetime:
    """Wall-clock UTC now (the run table's wall start and end only)."""
    return host_utc_now()
