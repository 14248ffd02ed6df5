"""Telemetry archive: SQLite by default (WAL), PostgreSQL optional.

Tables (schema derived from :mod:`icd.teledict`; ``channels`` holds the
dictionary itself):

* ``channels(id, name, unit, description, yellow_lo, yellow_hi, red_lo, red_hi, source,
  mav_msg)``
* ``samples(t_ns, channel_id, value, rx_index)`` indexed by (channel_id, t_ns) and t_ns
* ``frames(rx_index, t_ns, sysid, compid, seq, msgid, data)``: every received MAVLink
  frame as bytes (for replay and .tlog export), indexed by t_ns
* ``events(t_ns, rx_index, kind, severity, text)``
* ``commands(id, t_ns, name, params, status, result, text)``
* ``gaps(t_ns, rx_index, sysid, compid, expected, got, missing)``

Every row carries ``t_ns`` (simulation time of the sample or of the newest
telemetry at the time of the event) and, for received data, ``rx_index`` (the
ground's receive order): no wall-clock stamps.

URLs: ``sqlite:///relative/path.sqlite``, ``sqlite:////abs/path.sqlite``,
``sqlite://:memory:``, ``postgresql://user@host/db`` (needs ``psycopg``).
"""

from __future__ import annotations

import calendar
import csv
import json
import sqlite3
import struct
import threading
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from icd import teledict as td

_SCHEMA = [
    """CREATE TABLE IF NOT EXISTS channels (id INTEGER PRIMARY KEY, name TEXT UNIQUE NOT NULL,
       unit TEXT, description TEXT, yellow_lo REAL, yellow_hi REAL, red_lo REAL, red_hi REAL,
       source TEXT, mav_msg TEXT)""",
    """CREATE TABLE IF NOT EXISTS samples (t_ns BIGINT NOT NULL, channel_id INTEGER NOT NULL,
       value DOUBLE PRECISION, rx_index BIGINT NOT NULL)""",
    "CREATE INDEX IF NOT EXISTS samples_ch_t ON samples (channel_id, t_ns)",
    "CREATE INDEX IF NOT EXISTS samples_t ON samples (t_ns)",
    """CREATE TABLE IF NOT EXISTS frames (rx_index BIGINT PRIMARY KEY, t_ns BIGINT NOT NULL,
       sysid INTEGER, compid INTEGER, seq INTEGER, msgid INTEGER, data {blob})""",
    "CREATE INDEX IF NOT EXISTS frames_t ON frames (t_ns)",
    """CREATE TABLE IF NOT EXISTS events (t_ns BIGINT, rx_index BIGINT, kind TEXT,
       severity INTEGER, text TEXT)""",
    "CREATE INDEX IF NOT EXISTS events_t ON events (t_ns)",
    """CREATE TABLE IF NOT EXISTS commands (id INTEGER PRIMARY KEY, t_ns BIGINT, name TEXT,
       params TEXT, status TEXT, result INTEGER, text TEXT)""",
    """CREATE TABLE IF NOT EXISTS gaps (t_ns BIGINT, rx_index BIGINT, sysid INTEGER,
       compid INTEGER, expected INTEGER, got INTEGER, missing INTEGER)""",
    # one row per run (ground start): ties t_ns to UTC; rx_index range separates runs
    """CREATE TABLE IF NOT EXISTS runs (run_id TEXT PRIMARY KEY, epoch_utc TEXT NOT NULL,
       harness TEXT, harness_sha256 TEXT, software_version TEXT, seed BIGINT,
       start_t_ns BIGINT, end_t_ns BIGINT, start_wall_utc TEXT, end_wall_utc TEXT,
       first_rx_index BIGINT, last_rx_index BIGINT, replay_of TEXT)""",
    """CREATE TABLE IF NOT EXISTS severities (severity INTEGER PRIMARY KEY, name TEXT,
       meaning TEXT)""",
    """CREATE VIEW IF NOT EXISTS samples_named AS SELECT s.t_ns, c.name AS channel,
       s.value, c.unit, s.rx_index, c.mav_msg FROM samples s JOIN channels c
       ON c.id = s.channel_id""",
]

#: Event severities: MAVLink MAV_SEVERITY numbering (0 most severe); what the ground
#: logs at each level. Stored in the ``severities`` table of every archive.
SEVERITIES: tuple[tuple[int, str, str], ...] = (
    (0, "EMERGENCY", "spacecraft unusable"),
    (1, "ALERT", "security event (SEC ... STATUSTEXT: rejected uplink frame)"),
    (2, "CRITICAL", "red limit alarm"),
    (3, "ERROR", "FSW error report"),
    (4, "WARNING", "yellow limit alarm, sequence gap or lost frames, command failed or "
                   "not acknowledged"),
    (5, "NOTICE", "link state changes"),
    (6, "INFO", "command sent/acked/executed, operator action (alarm ack), replay"),
    (7, "DEBUG", "diagnostics"),
)


@dataclass(frozen=True)
class RunInfo:
    """Run metadata for the ``runs`` table (``epoch_utc`` makes t_ns absolute)."""

    run_id: str
    epoch_utc: datetime
    harness: str = ""
    harness_sha256: str = ""
    software_version: str = ""
    seed: int = 0
    replay_of: str | None = None


class ArchiveError(RuntimeError):
    """The archive URL is invalid or the database is unavailable."""


@dataclass(frozen=True, slots=True)
class Sample:
    """One archived telemetry value."""

    t_ns: int
    channel: str
    value: float
    rx_index: int


def _parse_url(url: str) -> tuple[str, str]:
    if url.startswith("sqlite://"):
        rest = url[len("sqlite://"):]
        if rest in (":memory:", "/:memory:"):
            return "sqlite", ":memory:"
        if not rest.startswith("/"):
            raise ArchiveError(f"bad sqlite URL {url!r} (want sqlite:///path)")
        return "sqlite", rest[1:]
    if url.startswith(("postgresql://", "postgres://")):
        return "postgresql", url
    raise ArchiveError(f"unsupported archive URL {url!r} (sqlite:/// or postgresql://)")


class Archive:
    """Buffered writer and reader of the archive (one writer thread, many readers)."""

    def __init__(self, url: str, read_only: bool = False) -> None:
        """Open (and create) the archive; ``read_only`` opens an existing SQLite file
        without writing anything (export, replay source)."""
        self.url = url
        self.read_only = read_only
        self.kind, target = _parse_url(url)
        self._lock = threading.RLock()
        self._samples: list[tuple[int, int, float, int]] = []
        self._frames: list[tuple[int, int, int, int, int, int, bytes]] = []
        if self.kind == "sqlite":
            if read_only:
                if not Path(target).is_file():
                    raise ArchiveError(f"no archive at {target}")
                self._db: Any = sqlite3.connect(f"file:{Path(target).resolve()}?mode=ro",
                                                uri=True, check_same_thread=False)
            else:
                if target != ":memory:":
                    Path(target).parent.mkdir(parents=True, exist_ok=True)
                self._db = sqlite3.connect(target, check_same_thread=False)
                self._db.execute("PRAGMA journal_mode=WAL")
                self._db.execute("PRAGMA synchronous=NORMAL")
            self._ph = "?"
            blob = "BLOB"
        else:
            try:
                import psycopg
            except ImportError:
                raise ArchiveError("PostgreSQL archive needs the 'psycopg' package") from None
            try:
                self._db = psycopg.connect(target)
            except Exception as exc:
                raise ArchiveError(f"cannot connect to {url}: {exc}") from None
            self._ph = "%s"
            blob = "BYTEA"
        if read_only:
            self._cmd_id = self._rx_base = 0
            return
        with self._lock:
            cur = self._db.cursor()
            for stmt in _SCHEMA:
                if self.kind == "postgresql":
                    stmt = stmt.replace("CREATE VIEW IF NOT EXISTS", "CREATE OR REPLACE VIEW")
                cur.execute(stmt.format(blob=blob))
            cur.execute("DELETE FROM severities")
            cur.executemany(self._q("INSERT INTO severities VALUES (?,?,?)"), SEVERITIES)
            self._sync_channels(cur)
            self._db.commit()
        self._cmd_id = self._scalar("SELECT COALESCE(MAX(id), 0) FROM commands")
        self._rx_base = self._scalar("SELECT COALESCE(MAX(rx_index), -1) FROM frames") + 1

    @property
    def rx_base(self) -> int:
        """First free receive index (continues an existing archive)."""
        return self._rx_base

    def _q(self, sql: str) -> str:
        return sql.replace("?", self._ph)

    def _scalar(self, sql: str, args: Sequence[Any] = ()) -> int:
        with self._lock:
            cur = self._db.cursor()
            cur.execute(self._q(sql), tuple(args))
            row = cur.fetchone()
            return int(row[0]) if row and row[0] is not None else 0

    def _sync_channels(self, cur: Any) -> None:
        for i, c in enumerate(td.CHANNELS):
            y = c.yellow or (None, None)
            r = c.red or (None, None)
            cur.execute(self._q("DELETE FROM channels WHERE id = ?"), (i,))
            cur.execute(self._q(
                "INSERT INTO channels (id, name, unit, description, yellow_lo, yellow_hi, "
                "red_lo, red_hi, source, mav_msg) VALUES (?,?,?,?,?,?,?,?,?,?)"),
                (i, c.name, c.unit, c.description, y[0], y[1], r[0], r[1], c.source,
                 c.mav_msg))

    # ------------------------------------------------------------------ runs
    def begin_run(self, info: RunInfo, start_wall_utc: datetime | None = None) -> None:
        """Add the run's row (at ground start); :meth:`end_run` completes it."""
        self._run_id = info.run_id
        self._exec("INSERT INTO runs (run_id, epoch_utc, harness, harness_sha256, "
                   "software_version, seed, start_wall_utc, first_rx_index, replay_of) "
                   "VALUES (?,?,?,?,?,?,?,?,?)",
                   (info.run_id, info.epoch_utc.isoformat(), info.harness,
                    info.harness_sha256, info.software_version, int(info.seed),
                    None if start_wall_utc is None else start_wall_utc.isoformat(),
                    self._rx_base, info.replay_of))
        with self._lock:
            self._db.commit()

    def end_run(self, end_wall_utc: datetime | None = None) -> None:
        """Record the run's sim-time span and receive-index range (at ground stop)."""
        rid = getattr(self, "_run_id", None)
        if rid is None:
            return
        self.flush()
        lo = self._rx_base
        rows = self._rows("SELECT MIN(t_ns), MAX(t_ns), MAX(rx_index) FROM frames "
                          "WHERE rx_index >= ?", (lo,))
        t0, t1, rx1 = rows[0] if rows else (None, None, None)
        self._exec("UPDATE runs SET start_t_ns = ?, end_t_ns = ?, last_rx_index = ?, "
                   "end_wall_utc = ? WHERE run_id = ?",
                   (t0, t1, rx1, None if end_wall_utc is None else end_wall_utc.isoformat(),
                    rid))
        with self._lock:
            self._db.commit()

    def runs(self) -> list[dict[str, Any]]:
        """Rows of the run table, oldest first (none for an archive made before it)."""
        if not self._rows("SELECT name FROM sqlite_master WHERE name = 'runs'"
                          if self.kind == "sqlite" else
                          "SELECT table_name FROM information_schema.tables "
                          "WHERE table_name = 'runs'"):
            return []
        cols = ("run_id", "epoch_utc", "harness", "harness_sha256", "software_version",
                "seed", "start_t_ns", "end_t_ns", "start_wall_utc", "end_wall_utc",
                "first_rx_index", "last_rx_index", "replay_of")
        rows = self._rows(f"SELECT {', '.join(cols)} FROM runs ORDER BY first_rx_index")
        return [dict(zip(cols, r, strict=True)) for r in rows]

    # ------------------------------------------------------------------ writes
    def add_sample(self, t_ns: int, channel_id: int, value: float, rx_index: int) -> None:
        """Buffer one sample (written at the next :meth:`flush`)."""
        self._samples.append((t_ns, channel_id, value, rx_index))

    def add_frame(self, rx_index: int, t_ns: int, sysid: int, compid: int, seq: int,
                  msgid: int, data: bytes) -> None:
        """Buffer one received frame."""
        self._frames.append((rx_index, t_ns, sysid, compid, seq, msgid, data))

    def add_event(self, t_ns: int, rx_index: int, kind: str, severity: int, text: str) -> None:
        """Store an event (security, gap, alarm, operator action...)."""
        self._exec("INSERT INTO events VALUES (?,?,?,?,?)", (t_ns, rx_index, kind, severity,
                                                            text))

    def add_gap(self, t_ns: int, rx_index: int, sysid: int, compid: int, expected: int,
                got: int, missing: int) -> None:
        """Store a sequence-number gap."""
        self._exec("INSERT INTO gaps VALUES (?,?,?,?,?,?,?)",
                   (t_ns, rx_index, sysid, compid, expected, got, missing))

    def add_command(self, t_ns: int, name: str, params: dict[str, float], status: str,
                    text: str = "") -> int:
        """Store an uplinked command; returns its id."""
        with self._lock:
            self._cmd_id += 1
            cid = self._cmd_id
            self._exec("INSERT INTO commands VALUES (?,?,?,?,?,?,?)",
                       (cid, t_ns, name, json.dumps(params), status, None, text))
        return cid

    def update_command(self, cid: int, status: str, result: int | None, text: str = "") -> None:
        """Record the outcome of command ``cid``."""
        self._exec("UPDATE commands SET status = ?, result = ?, text = ? WHERE id = ?",
                   (status, result, text, cid))

    def _exec(self, sql: str, args: Sequence[Any]) -> None:
        with self._lock:
            self._db.cursor().execute(self._q(sql), tuple(args))

    def flush(self) -> None:
        """Write buffered samples and frames and commit."""
        with self._lock:
            cur = self._db.cursor()
            # swap first: other threads may append while the batch is written
            samples, self._samples = self._samples, []
            frames, self._frames = self._frames, []
            if samples:
                cur.executemany(self._q("INSERT INTO samples VALUES (?,?,?,?)"), samples)
            if frames:
                cur.executemany(self._q("INSERT INTO frames VALUES (?,?,?,?,?,?,?)"), frames)
            self._db.commit()

    def close(self) -> None:
        """Flush and close."""
        with self._lock:
            if not self.read_only:
                self.flush()
            self._db.close()

    # ------------------------------------------------------------------ reads
    def _rows(self, sql: str, args: Sequence[Any] = ()) -> list[tuple[Any, ...]]:
        with self._lock:
            cur = self._db.cursor()
            cur.execute(self._q(sql), tuple(args))
            return list(cur.fetchall())

    def samples(self, t0_ns: int = 0, t1_ns: int = 2**63 - 1,
                channels: Iterable[str] | None = None) -> list[Sample]:
        """Samples with ``t0_ns <= t_ns <= t1_ns`` (all channels, or the named ones)."""
        sql = ("SELECT s.t_ns, c.name, s.value, s.rx_index FROM samples s JOIN channels c "
               "ON c.id = s.channel_id WHERE s.t_ns >= ? AND s.t_ns <= ?")
        args: list[Any] = [t0_ns, t1_ns]
        if channels is not None:
            ids = [td.CHANNEL_ID[td.channel(n).name] for n in channels]
            sql += f" AND s.channel_id IN ({','.join('?' * len(ids))})"
            args += ids
        sql += " ORDER BY s.t_ns, s.rx_index, s.channel_id"
        return [Sample(int(t), str(n), float(v), int(rx)) for t, n, v, rx in
                self._rows(sql, args)]

    def frames(self, t0_ns: int = 0, t1_ns: int = 2**63 - 1) -> Iterator[tuple[int, bytes]]:
        """Archived frames (t_ns, bytes) in receive order within the time range."""
        for t, data in self._rows("SELECT t_ns, data FROM frames WHERE t_ns >= ? AND "
                                  "t_ns <= ? ORDER BY rx_index", (t0_ns, t1_ns)):
            yield int(t), bytes(data)

    def events(self, kind: str | Iterable[str] | None = None,
               max_severity: int | None = None) -> list[tuple[int, int, str, int, str]]:
        """Events in time order: of one kind (source) or several, and/or at least as
        severe as ``max_severity`` (MAV_SEVERITY: 0 most severe, :data:`SEVERITIES`)."""
        sql, args = "SELECT * FROM events WHERE 1 = 1", list[Any]()
        if kind is not None:
            kinds = [kind] if isinstance(kind, str) else list(kind)
            sql += f" AND kind IN ({','.join('?' * len(kinds))})"
            args += kinds
        if max_severity is not None:
            sql += " AND severity <= ?"
            args.append(int(max_severity))
        rows = self._rows(sql + " ORDER BY t_ns, rx_index", args)
        return [(int(a), int(b), str(c), int(d), str(e)) for a, b, c, d, e in rows]

    def gaps(self) -> list[tuple[int, int, int, int, int, int, int]]:
        """All recorded sequence gaps."""
        return [tuple(int(x) for x in r) for r in  # type: ignore[misc]
                self._rows("SELECT * FROM gaps ORDER BY rx_index")]

    def commands(self) -> list[tuple[Any, ...]]:
        """All commands (id, t_ns, name, params JSON, status, result, text)."""
        return self._rows("SELECT * FROM commands ORDER BY id")

    def count(self, table: str) -> int:
        """Row count of one table."""
        if table not in ("samples", "frames", "events", "commands", "gaps", "channels", "runs"):
            raise ArchiveError(f"no table {table!r}")
        return self._scalar(f"SELECT COUNT(*) FROM {table}")

    # ------------------------------------------------------------------ export
    def export_csv(self, path: Path, t0_ns: int = 0, t1_ns: int = 2**63 - 1,
                   channels: Iterable[str] | None = None) -> int:
        """Write samples in the range to CSV (t_ns, channel, value, unit); returns rows."""
        rows = self.samples(t0_ns, t1_ns, channels)
        with open(path, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(["t_ns", "channel", "value", "unit", "rx_index"])
            for s in rows:
                w.writerow([s.t_ns, s.channel, repr(s.value), td.BY_NAME[s.channel].unit,
                            s.rx_index])
        return len(rows)

    def export_parquet(self, path: Path, t0_ns: int = 0, t1_ns: int = 2**63 - 1,
                       channels: Iterable[str] | None = None) -> int:
        """Write samples in the range to Parquet (same columns as CSV); returns rows."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        rows = self.samples(t0_ns, t1_ns, channels)
        table = pa.table({
            "t_ns": pa.array([s.t_ns for s in rows], pa.int64()),
            "channel": pa.array([s.channel for s in rows], pa.string()),
            "value": pa.array([s.value for s in rows], pa.float64()),
            "unit": pa.array([td.BY_NAME[s.channel].unit for s in rows], pa.string()),
            "rx_index": pa.array([s.rx_index for s in rows], pa.int64()),
        })
        pq.write_table(table, path)
        return len(rows)

    def export_tlog(self, path: Path, t0_ns: int = 0, t1_ns: int = 2**63 - 1,
                    epoch_utc: datetime | None = None) -> int:
        """Write frames as a MAVLink .tlog: 8-byte big-endian stamp [µs since 1970 UTC] =
        run epoch (``epoch_utc``, else the run table's) + sim time, then the frame.

        Readable by ``mavlogdump.py`` and MAVProxy.
        """
        if epoch_utc is None:
            runs = self.runs()
            epoch_utc = (datetime.fromisoformat(runs[-1]["epoch_utc"]) if runs
                         else datetime(1970, 1, 1, tzinfo=UTC))
        e = epoch_utc.astimezone(UTC)
        epoch_us = (calendar.timegm(e.timetuple()) * 1_000_000 + e.microsecond)
        n = 0
        with open(path, "wb") as f:
            for t, data in self.frames(t0_ns, t1_ns):
                f.write(struct.pack(">Q", epoch_us + t // 1000))
                f.write(data)
                n += 1
        return n
