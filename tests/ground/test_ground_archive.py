"""Archive writes, gap accounting, export (CSV, Parquet, tlog) and replay."""

from __future__ import annotations

import csv
import os
import sqlite3
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from pymavlink import mavutil

from ground.app import GroundConfig, run_ground
from ground.archive import Archive, ArchiveError
from ground.station import GroundStation
from icd import dialect
from icd import teledict as td


def _frames(n: int, start_t_ns: int = 0) -> list[bytes]:
    """n ATTITUDE_QUATERNION + VLEO_TM_POINT pairs with consecutive sequence numbers."""
    ml = dialect.load()
    mav = ml.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for i in range(n):
        t = start_t_ns + i * 1_000_000_000
        for mm in (mav.attitude_quaternion_encode(t // 1_000_000, 1, 0, 0, 0, 0.001 * i, 0, 0),
                   ml.MAVLink_vleo_tm_point_message(t, td.CHANNEL_ID["power.solar_W"], i,
                                                    40.0 + i)):
            out.append(bytes(mm.pack(mav)))
            mav.seq = (mav.seq + 1) & 0xFF
    return out


def _station(url: str) -> GroundStation:
    return GroundStation(Archive(url), None, ("127.0.0.1", 9), None)


def test_every_sample_and_frame_stored(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path}/a.sqlite"
    st = _station(url)
    for f in _frames(30):
        st.ingest(f)
    st.archive.close()
    db = sqlite3.connect(tmp_path / "a.sqlite")
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert db.execute("SELECT COUNT(*) FROM frames").fetchone()[0] == 60
    # 7 channels per ATTITUDE_QUATERNION (4 q + 3 rates) + 1 per TM point
    assert db.execute("SELECT COUNT(*) FROM samples").fetchone()[0] == 30 * 8
    idx = {r[1] for r in db.execute("PRAGMA index_list(samples)")}
    assert {"samples_ch_t", "samples_t"} <= idx
    ch = dict(db.execute("SELECT name, unit FROM channels"))
    assert ch["power.solar_W"] == "W" and len(ch) == len(td.CHANNELS)
    a = Archive(url)
    s = a.samples(channels=["power.solar_W"])
    assert [x.value for x in s] == [40.0 + i for i in range(30)]
    assert [x.t_ns for x in s] == [i * 1_000_000_000 for i in range(30)]
    assert a.samples(5_000_000_000, 6_000_000_000, ["att.omega_x_radps"])[0].value == \
        pytest.approx(0.005)


def test_gap_accounting(tmp_path: Path) -> None:
    st = _station("sqlite://:memory:")
    frames = _frames(200)  # 400 frames: sequence numbers wrap once
    dropped = {10, 11, 12, 300}
    for i, f in enumerate(frames):
        if i not in dropped:
            st.ingest(f)
    assert st.stats.gaps == 2
    assert st.stats.frames_missing == 4
    st.archive.flush()
    gaps = st.archive.gaps()
    assert [(g[4], g[5], g[6]) for g in gaps] == [(10, 13, 3), (300 & 0xFF, 301 & 0xFF, 1)]
    kinds = [e[2] for e in st.archive.events()]
    assert kinds.count("gap") == 2


def test_export_csv_parquet_tlog(tmp_path: Path) -> None:
    st = _station(f"sqlite:///{tmp_path}/a.sqlite")
    for f in _frames(20):
        st.ingest(f)
    a = st.archive
    a.flush()
    t0, t1 = 5_000_000_000, 9_000_000_000
    n_csv = a.export_csv(tmp_path / "x.csv", t0, t1)
    with open(tmp_path / "x.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert n_csv == len(rows) == 5 * 8
    assert all(t0 <= int(r["t_ns"]) <= t1 for r in rows)
    solar = [float(r["value"]) for r in rows if r["channel"] == "power.solar_W"]
    assert solar == [45.0, 46.0, 47.0, 48.0, 49.0]
    n_pq = a.export_parquet(tmp_path / "x.parquet", t0, t1, ["power.solar_W"])
    tab = pq.read_table(tmp_path / "x.parquet").to_pydict()
    assert n_pq == 5 and tab["value"] == solar and set(tab["unit"]) == {"W"}
    # tlog: read back with pymavlink's log reader (what mavlogdump uses)
    n_tl = a.export_tlog(tmp_path / "x.tlog")
    assert n_tl == 40
    log = mavutil.mavlink_connection(str(tmp_path / "x.tlog"), dialect="common")
    got = []
    while (msg := log.recv_match(type="ATTITUDE_QUATERNION")) is not None:
        got.append((msg.time_boot_ms, round(msg.rollspeed, 6)))
    assert got == [(i * 1000, round(0.001 * i, 6)) for i in range(20)]


def test_replay_through_run_ground(tmp_path: Path) -> None:
    src_url = f"sqlite:///{tmp_path}/src.sqlite"
    st = _station(src_url)
    for f in _frames(25):
        st.ingest(f)
    st.archive.close()
    events: list[str] = []
    stop = threading.Event()
    cfg = GroundConfig(archive_url=f"sqlite:///{tmp_path}/dst.sqlite", console=True,
                       http_addr=("127.0.0.1", 0), token="t", replay_url=src_url,
                       replay_speed=1e6, station=None)
    res: dict[str, Any] = {}
    th = threading.Thread(target=lambda: res.setdefault("s", run_ground(cfg, stop,
                                                                        events.append)))
    th.start()
    import json
    import urllib.request

    src_size = (tmp_path / "src.sqlite").stat().st_size
    end = time.monotonic() + 20
    snap: dict[str, Any] = {"events": []}
    while time.monotonic() < end:
        base = next((e for e in events if "console:" in e), None)
        if base is not None:
            base = base.split()[-1].split("/?")[0]
            req = urllib.request.Request(base + "/api/snapshot",
                                         headers={"Authorization": "Bearer t"})
            with urllib.request.urlopen(req, timeout=5) as r:
                snap = json.loads(r.read())
            if any("replay finished" in e["text"] for e in snap["events"]):
                break
        time.sleep(0.05)
    # the replayed run is visible in the console, and nothing was written anywhere:
    # not into the configured (live) archive, not into the source
    assert not (tmp_path / "dst.sqlite").exists()
    assert (tmp_path / "src.sqlite").stat().st_size == src_size
    assert snap["values"][str(td.CHANNEL_ID["power.solar_W"])][0] == 64.0
    assert any("replay finished: 50 frames" in e["text"] for e in snap["events"])
    stop.set()
    th.join(10)
    assert not (tmp_path / "dst.sqlite").exists()
    assert len(Archive(src_url).samples()) == 25 * 8
    assert res["s"].messages_total == 50 and res["s"].gaps == 0 and res["s"].samples == 25 * 8


def test_bad_urls() -> None:
    with pytest.raises(ArchiveError, match="unsupported archive URL"):
        Archive("mysql://x")
    with pytest.raises(ArchiveError, match="bad sqlite URL"):
        Archive("sqlite://relative")


def test_postgresql_optional(tmp_path: Path) -> None:
    """The same writes, gap accounting and export on PostgreSQL, when a server is given."""
    url = os.environ.get("VLEO_HIL_PG_URL")
    try:
        import psycopg
    except ImportError:
        pytest.skip("psycopg is not installed (PostgreSQL archive is optional)")
    if not url:
        pytest.skip("no PostgreSQL server: set VLEO_HIL_PG_URL to test the PostgreSQL archive")
    # A schema of this test's own: the server may keep tables of earlier runs (and of other
    # users of the database), which must neither disturb this test nor be touched by it.
    schema = f"vleo_test_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(url, autocommit=True) as db:
        db.execute(f"CREATE SCHEMA {schema}")
    sep = "&" if "?" in url else "?"
    url = f"{url}{sep}options=-csearch_path%3D{schema}"
    try:
        _postgresql_round_trip(url, tmp_path)
    finally:
        with psycopg.connect(os.environ["VLEO_HIL_PG_URL"], autocommit=True) as db:
            db.execute(f"DROP SCHEMA {schema} CASCADE")


def _postgresql_round_trip(url: str, tmp_path: Path) -> None:
    st = _station(url)
    frames = _frames(20)
    for i, f in enumerate(frames):
        if i != 7:
            st.ingest(f)
    cid = st.archive.add_command(0, "PING", {}, "sent")
    st.archive.update_command(cid, "acked", 0, "ACCEPTED")
    st.archive.flush()
    a = st.archive
    assert [x.value for x in a.samples(channels=["power.solar_W"])] == \
        [40.0 + i for i in range(20) if i != 3]  # frame 7 was the TM point of i = 3
    assert [(g[4], g[5], g[6]) for g in a.gaps()] == [(7, 8, 1)]
    assert [e[2] for e in a.events()] == ["gap"]
    assert a.commands()[0][4] == "acked"
    assert a.export_csv(tmp_path / "p.csv") == a.count("samples") == 20 * 7 + 19
    assert a.export_parquet(tmp_path / "p.parquet") == a.count("samples")
    assert a.export_tlog(tmp_path / "p.tlog") == 39
    a.close()
    # reopening continues the receive index and the command ids
    b = Archive(url)
    assert b.rx_base == 39 and b.add_command(0, "PING", {}, "sent") == cid + 1
    b.close()


def test_mavlogdump_reads_exported_tlog(tmp_path: Path) -> None:
    """The stock pymavlink tool (mavlogdump.py) reads an exported run."""
    import subprocess
    import sys

    tool = Path(sys.executable).parent / "mavlogdump.py"
    if not tool.exists():
        pytest.skip(f"{tool} not installed with pymavlink")
    st = _station(f"sqlite:///{tmp_path}/a.sqlite")
    for f in _frames(5):
        st.ingest(f)
    st.archive.flush()
    st.archive.export_tlog(tmp_path / "run.tlog")
    out = subprocess.run([sys.executable, str(tool), "--types", "ATTITUDE_QUATERNION",
                          str(tmp_path / "run.tlog")], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    lines = [x for x in out.splitlines() if "ATTITUDE_QUATERNION" in x]
    assert len(lines) == 5
    assert "rollspeed : 0.004" in lines[4]
