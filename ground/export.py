"""Export of a finished run's archive: ``vleo-hil export RUN_DIR --format csv|parquet|tlog``.

Reads the archive (``RUN_DIR/ground.sqlite``, or an archive file/URL given as RUN_DIR)
read-only and writes into ``--out DIR``:

* ``csv``: one file per channel group (``att.csv``, ``pos.csv``, ``rw0.csv``...: the part
  of the channel name before the first dot). Long format ``utc, t_ns, channel, value,
  unit``; with ``--wide`` one row per sample time and one column per channel
  (``name [unit]``), empty where a channel has no sample at that time.
* ``parquet``: the same tables as Parquet (``utc`` a UTC timestamp[ns] column).
* ``tlog``: ``telemetry.tlog``, every archived frame with its time at the run epoch
  (µs since 1970 UTC), as MAVProxy and mavlogdump read it.

UTC = run epoch (the archive's ``runs`` table) + ``t_ns``, in integer nanoseconds.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ground.archive import Archive, ArchiveError, Sample
from icd import teledict as td

FORMATS = ("csv", "parquet", "tlog")


class ExportError(RuntimeError):
    """The run cannot be exported (no archive, no run epoch, bad format)."""


def archive_url(run: Path | str) -> str:
    """Archive URL of a run directory, an archive file or a URL."""
    s = str(run)
    if "://" in s:
        return s
    p = Path(run)
    if p.is_dir():
        p = p / "ground.sqlite"
    if not p.is_file():
        raise ExportError(f"{run}: no ground archive (expected RUN_DIR/ground.sqlite)")
    return f"sqlite:///{p.resolve()}"


def run_epoch(archive: Archive) -> datetime:
    """The run epoch from the archive's run table (the latest run)."""
    runs = archive.runs()
    if not runs:
        raise ExportError("the archive has no run table row: the run epoch is unknown "
                          "(pass --epoch-utc)")
    return datetime.fromisoformat(runs[-1]["epoch_utc"]).astimezone(UTC)


def utc_strings(epoch: datetime, t_ns: np.ndarray) -> list[str]:
    """ISO 8601 UTC (ns resolution, ``Z``) of sim times ``t_ns`` after ``epoch``."""
    base = np.datetime64(epoch.astimezone(UTC).replace(tzinfo=None), "ns")
    ts = base + t_ns.astype("timedelta64[ns]")
    return [s + "Z" for s in np.datetime_as_string(ts, unit="ns")]


def group_of(channel: str) -> str:
    """Channel group: the name before the first dot (``att.omega_x_radps`` -> ``att``)."""
    return channel.split(".", 1)[0]


def _by_group(samples: list[Sample]) -> dict[str, list[Sample]]:
    out: dict[str, list[Sample]] = defaultdict(list)
    for s in samples:
        out[group_of(s.channel)].append(s)
    return dict(out)


def _wide(rows: list[Sample]) -> tuple[list[str], list[int], dict[str, dict[int, float]]]:
    names = sorted({s.channel for s in rows}, key=lambda n: td.CHANNEL_ID[n])
    vals: dict[str, dict[int, float]] = {n: {} for n in names}
    for s in rows:
        vals[s.channel][s.t_ns] = s.value  # the last sample of a time wins
    times = sorted({s.t_ns for s in rows})
    return names, times, vals


def export_run(run: Path | str, fmt: str, out: Path, wide: bool = False,
               epoch_utc: datetime | None = None) -> list[Path]:
    """Export ``run`` (see the module docstring); returns the files written."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r} ({', '.join(FORMATS)})")
    try:
        archive = Archive(archive_url(run), read_only=True)
    except ArchiveError as exc:
        raise ExportError(str(exc)) from None
    try:
        epoch = epoch_utc if epoch_utc is not None else run_epoch(archive)
        out.mkdir(parents=True, exist_ok=True)
        if fmt == "tlog":
            path = out / "telemetry.tlog"
            archive.export_tlog(path, epoch_utc=epoch)
            return [path]
        files = []
        for group, rows in sorted(_by_group(archive.samples()).items()):
            path = out / f"{group}.{fmt}"
            if fmt == "csv":
                _write_csv(path, rows, epoch, wide)
            else:
                _write_parquet(path, rows, epoch, wide)
            files.append(path)
        return files
    finally:
        archive.close()


def _write_csv(path: Path, rows: list[Sample], epoch: datetime, wide: bool) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        if not wide:
            utc = utc_strings(epoch, np.array([s.t_ns for s in rows], dtype=np.int64))
            w.writerow(["utc", "t_ns", "channel", "value", "unit"])
            for u, s in zip(utc, rows, strict=True):
                w.writerow([u, s.t_ns, s.channel, repr(s.value), td.BY_NAME[s.channel].unit])
            return
        names, times, vals = _wide(rows)
        utc = utc_strings(epoch, np.array(times, dtype=np.int64))
        w.writerow(["utc", "t_ns"] + [f"{n} [{td.BY_NAME[n].unit}]" for n in names])
        for u, t in zip(utc, times, strict=True):
            w.writerow([u, t] + [repr(vals[n][t]) if t in vals[n] else "" for n in names])


def _write_parquet(path: Path, rows: list[Sample], epoch: datetime, wide: bool) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    base = np.datetime64(epoch.astimezone(UTC).replace(tzinfo=None), "ns")
    cols: dict[str, Any]
    if not wide:
        t = np.array([s.t_ns for s in rows], dtype=np.int64)
        cols = {"utc": pa.array(base + t.astype("timedelta64[ns]"), pa.timestamp("ns", "UTC")),
                "t_ns": pa.array(t, pa.int64()),
                "channel": pa.array([s.channel for s in rows], pa.string()),
                "value": pa.array([s.value for s in rows], pa.float64()),
                "unit": pa.array([td.BY_NAME[s.channel].unit for s in rows], pa.string())}
    else:
        names, times, vals = _wide(rows)
        t = np.array(times, dtype=np.int64)
        cols = {"utc": pa.array(base + t.astype("timedelta64[ns]"), pa.timestamp("ns", "UTC")),
                "t_ns": pa.array(t, pa.int64())}
        for n in names:
            cols[f"{n} [{td.BY_NAME[n].unit}]"] = pa.array(
                [vals[n].get(x) for x in times], pa.float64())
    pq.write_table(pa.table(cols), path)


def add_commands(subparsers: Any) -> None:
    """Register ``vleo-hil export RUN_DIR --format csv|parquet|tlog [--wide] --out DIR``."""
    p = subparsers.add_parser(
        "export", help="export a finished run's ground archive (CSV per channel group with "
                       "UTC times, Parquet, or a .tlog at the run epoch)")
    p.add_argument("run_dir", metavar="RUN_DIR",
                   help="run directory (with ground.sqlite), an archive file or URL")
    p.add_argument("--format", choices=FORMATS, default="csv")
    p.add_argument("--wide", action="store_true",
                   help="one column per channel instead of (channel, value) rows")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--epoch-utc", metavar="ISO",
                   help="run epoch for an archive without a run table")
    p.set_defaults(func=_cmd_export)


def _cmd_export(args: argparse.Namespace) -> int:
    from vleo_hil.clock import parse_utc

    try:
        epoch = parse_utc(args.epoch_utc, naive_is_utc=True) if args.epoch_utc else None
        files = export_run(args.run_dir, args.format, args.out, args.wide, epoch)
    except (ExportError, ValueError) as exc:
        print(f"export: {exc}", file=sys.stderr)
        return 2
    for f in files:
        print(f)
    return 0


__all__ = ["FORMATS", "ExportError", "add_commands", "archive_url", "export_run", "group_of",
           "run_epoch", "utc_strings"]
