"""Ground process entry point: :func:`run_ground` (and ``python -m ground``).

Wires the archive, the :class:`ground.station.GroundStation` (MAVLink UDP) and
the :class:`ground.console.ConsoleServer`, and runs the ingest loop until
``stop`` is set. With ``replay_url`` set, archived frames of that archive are
fed through the same ingest path (paced by their sim time / ``replay_speed``)
instead of listening on UDP.
"""

from __future__ import annotations

import secrets
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from ground import wallclock
from ground.archive import Archive, RunInfo
from ground.console import ConsoleServer
from ground.engineering import FaultDesk
from ground.mavlink_out import MavlinkOut
from ground.station import GroundStation, GroundStats
from icd.signing import ensure_key
from vleo_hil.gnc.visibility import DEFAULT_EPOCH, Station

DEFAULT_KEY_FILE = Path("secrets") / "link.key"


@dataclass(frozen=True)
class GroundConfig:
    """Configuration of the ground process."""

    mavlink_listen: tuple[str, int] = ("127.0.0.1", 14550)
    fsw_addr: tuple[str, int] = ("127.0.0.1", 14551)
    http_addr: tuple[str, int] = ("127.0.0.1", 8080)  # port 0 = pick a free one
    #: None: one archive per run, ``runs/ground/<run_id>.sqlite``
    archive_url: str | None = None
    key_file: Path | None = None  # created (random, 0600) if missing; None = signing off
    console: bool = True
    station: Station | None = field(default_factory=Station)  # pass prediction; None = off
    epoch_utc: datetime = DEFAULT_EPOCH
    fsw_system_id: int = 1
    token: str | None = None  # console token; None = random
    stream_rate_hz: float = 12.5  # console page update rate (>= 10 Hz required)
    replay_url: str | None = None
    replay_speed: float = 10.0
    command_timeout_s: float = 10.0
    #: the testbed's Zenoh endpoint for the console's engineering page (fault injection,
    #: ground/engineering.py); None: the page says injection is off
    zenoh_endpoint: str | None = None
    #: run metadata for the archive's run table (ground.archive.RunInfo); run_id None =
    #: a random one
    run_id: str | None = None
    harness: str = ""
    harness_sha256: str = ""
    seed: int = 0
    #: stock tools' port (pymavlink URL, e.g. udpout:127.0.0.1:14550): downlink mirrored,
    #: their signed uplink forwarded to the FSW (ground/mavlink_out.py); None = off
    mavlink_out: str | None = None


def software_version() -> str:
    """Installed vleo-hil version (package metadata)."""
    from importlib import metadata

    try:
        return metadata.version("vleo-hil")
    except metadata.PackageNotFoundError:
        return "unknown"


def run_ground(cfg: GroundConfig, stop: threading.Event,
               on_event: Callable[[str], None] | None = None) -> GroundStats:
    """Run the ground station until ``stop`` is set; return its counters.

    Prints (through ``on_event``, else ``print``) the console URL with its
    token at start-up, then security, gap and link events.
    """
    say = on_event or print
    key = ensure_key(cfg.key_file) if cfg.key_file is not None else None
    if key is None:
        say("ground: signing OFF (no key file): commands are sent unsigned")
    replay = cfg.replay_url is not None
    run_id = cfg.run_id or secrets.token_hex(6)
    # a replay reads its source and archives nothing: the live archive stays as it was
    url = ("sqlite://:memory:" if replay else
           cfg.archive_url or f"sqlite:///{Path('runs') / 'ground' / (run_id + '.sqlite')}")
    archive = Archive(url)
    archive.begin_run(RunInfo(run_id, cfg.epoch_utc, cfg.harness, cfg.harness_sha256,
                              software_version(), cfg.seed, cfg.replay_url),
                      wallclock.utc_now())
    station = GroundStation(archive, None if replay else cfg.mavlink_listen, cfg.fsw_addr,
                            key, say, cfg.fsw_system_id, cfg.station, cfg.epoch_utc,
                            cfg.command_timeout_s)
    console: ConsoleServer | None = None
    replay_thread: threading.Thread | None = None
    out: MavlinkOut | None = None
    try:
        if cfg.mavlink_out and not replay:
            out = MavlinkOut(cfg.mavlink_out, station)
            station.mirror = out.mirror
            say(f"ground: stock-tool MAVLink port {cfg.mavlink_out} (downlink mirrored, "
                "signed uplink forwarded to the FSW)")
        if cfg.console:
            console = ConsoleServer(station, cfg.http_addr, cfg.token, cfg.stream_rate_hz,
                                    stop=threading.Event(),
                                    faults=FaultDesk(cfg.zenoh_endpoint, station))
            console.start()
            say(f"ground console: {console.url}")
        if replay:
            assert cfg.replay_url is not None
            replay_thread = threading.Thread(target=_replay, name="replay", daemon=True,
                                             args=(station, cfg.replay_url,
                                                   cfg.replay_speed, stop, say))
            replay_thread.start()
        else:
            station.start_receiver()
            say(f"ground: archive {url} (run {run_id})")
            say(f"ground: MAVLink on udp {cfg.mavlink_listen[0]}:{cfg.mavlink_listen[1]}, "
                f"commands to {cfg.fsw_addr[0]}:{cfg.fsw_addr[1]}")
        next_flush = next_hb = wallclock.monotonic_s()
        while not stop.is_set():
            if replay:
                stop.wait(0.05)
            else:
                station.poll()
            now = wallclock.monotonic_s()
            if now >= next_flush:
                with station.lock:
                    archive.flush()
                station.update_passes()
                next_flush = now + 0.1
            if not replay and now >= next_hb:
                station.send_heartbeat()
                next_hb = now + 1.0
        if not replay:
            station.drain()  # what is still in the socket buffer goes to the archive
    finally:
        if out is not None:
            station.mirror = None
            out.close()
        if console is not None:
            console.shutdown()
        if replay_thread is not None:
            replay_thread.join(timeout=2.0)
        with station.lock:
            archive.end_run(wallclock.utc_now())
            archive.close()
        station.close()
    return station.stats


def _replay(station: GroundStation, url: str, speed: float, stop: threading.Event,
            say: Callable[[str], None]) -> None:
    src = Archive(url, read_only=url.startswith("sqlite://"))
    say(f"ground: replaying {url} at {speed:g}x")
    t_first: int | None = None
    w0 = wallclock.monotonic_s()
    n = 0
    for t, data in src.frames():
        if stop.is_set():
            break
        if t_first is None:
            t_first = t
        due = w0 + (t - t_first) * 1e-9 / speed
        wallclock.sleep_s(min(1.0, due - wallclock.monotonic_s()))
        station.ingest(data)
        n += 1
    src.close()
    station.event("link", 6, f"replay finished: {n} frames")
