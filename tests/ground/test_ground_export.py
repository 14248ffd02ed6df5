"""Run table, named-sample view and `vleo-hil export` of a finished run."""

from __future__ import annotations

import csv
import sqlite3
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

import pyarrow.parquet as pq
from pymavlink import mavutil
from test_ground_archive import _frames

from ground.archive import Archive, RunInfo
from ground.station import GroundStation
from icd import teledict as td

EPOCH = datetime(2026, 3, 20, 12, 0, 0, tzinfo=UTC)


def _finished_run(run_dir: Path) -> None:
    run_dir.mkdir()
    a = Archive(f"sqlite:///{run_dir / 'ground.sqlite'}")
    a.begin_run(RunInfo("r1", EPOCH, "harness.toml", "ab" * 32, "0.1.0", 7),
                datetime(2026, 12, 18, 8, 0, tzinfo=UTC))
    st = GroundStation(a, None, ("127.0.0.1", 9), None)
    for f in _frames(5, start_t_ns=1_500_000_000):
        st.ingest(f)
    a.end_run(datetime(2026, 12, 18, 8, 1, tzinfo=UTC))
    a.close()


def test_run_table_severities_and_view_in_sqlite3(tmp_path: Path) -> None:
    _finished_run(tmp_path / "run")
    db = sqlite3.connect(tmp_path / "run" / "ground.sqlite")
    row = db.execute("SELECT run_id, epoch_utc, harness, harness_sha256, software_version, "
                     "seed, start_t_ns, end_t_ns, first_rx_index, last_rx_index "
                     "FROM runs").fetchall()
    assert row == [("r1", "2026-03-20T12:00:00+00:00", "harness.toml", "ab" * 32, "0.1.0", 7,
                    1_500_000_000, 5_500_000_000, 0, 9)]
    sev = dict(db.execute("SELECT severity, name FROM severities"))
    assert sev[1] == "ALERT" and sev[2] == "CRITICAL" and sev[4] == "WARNING" and len(sev) == 8
    named = db.execute("SELECT channel, unit, value FROM samples_named WHERE channel = "
                       "'power.solar_W' ORDER BY t_ns").fetchall()
    assert named == [("power.solar_W", "W", 40.0 + i) for i in range(5)]


def test_export_csv_per_group_with_utc(tmp_path: Path) -> None:
    _finished_run(tmp_path / "run")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "testbed.cli", "export", str(tmp_path / "run"),
                        "--format", "csv", "--out", str(out)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["att.csv", "power.csv"]
    rows = list(csv.DictReader((out / "power.csv").read_text("utf-8").splitlines()))
    assert [x["utc"] for x in rows][:2] == ["2026-03-20T12:00:01.500000000Z",
                                            "2026-03-20T12:00:02.500000000Z"]
    assert rows[0]["channel"] == "power.solar_W" and rows[0]["unit"] == "W"
    # wide: one column per channel, one row per time
    r = subprocess.run([sys.executable, "-m", "testbed.cli", "export", str(tmp_path / "run"),
                        "--format", "csv", "--wide", "--out", str(tmp_path / "wide")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    wide = list(csv.reader((tmp_path / "wide" / "att.csv").read_text("utf-8").splitlines()))
    names = [c.name for c in td.CHANNELS if c.mav_msg == "ATTITUDE_QUATERNION"]
    assert wide[0] == ["utc", "t_ns"] + [f"{n} [{td.BY_NAME[n].unit}]" for n in names]
    assert len(wide) == 1 + 5 and wide[1][1] == "1500000000"


def test_export_parquet_and_tlog_at_the_run_epoch(tmp_path: Path) -> None:
    from ground.export import export_run

    _finished_run(tmp_path / "run")
    files = export_run(tmp_path / "run", "parquet", tmp_path / "pq")
    t = pq.read_table(tmp_path / "pq" / "power.parquet").to_pylist()
    assert len(files) == 2 and t[0]["utc"] == datetime(2026, 3, 20, 12, 0, 1, 500000,
                                                       tzinfo=UTC)
    (tlog,) = export_run(tmp_path / "run", "tlog", tmp_path / "tl")
    m = mavutil.mavlink_connection(str(tlog))
    msg = m.recv_match(type="ATTITUDE_QUATERNION")
    assert abs(msg._timestamp - (EPOCH.timestamp() + 1.5)) < 1e-6
    m.close()


def test_export_errors_are_clear(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "testbed.cli", "export", str(tmp_path),
                        "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "no ground archive" in r.stderr
    # an archive from before the run table: the epoch must be given
    a = Archive(f"sqlite:///{tmp_path / 'ground.sqlite'}")
    a.close()
    r = subprocess.run([sys.executable, "-m", "testbed.cli", "export", str(tmp_path),
                        "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "--epoch-utc" in r.stderr
