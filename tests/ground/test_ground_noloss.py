"""No loss at the ground's end: frames still in the socket at shutdown reach the archive,
and the archive reconciles frame by frame with the FSW's downlink log."""

from __future__ import annotations

import socket
import sqlite3
import threading
import time
from pathlib import Path

from fsw.comms.link import LinkConfig, SpacecraftLink
from ground.app import GroundConfig, run_ground
from testbed import reconcile as rc
from vleo_hil import messages as m

NS = 1_000_000_000


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


def _burst(link: SpacecraftLink, seconds: int, first: int = 0) -> None:
    for k in range(first, first + seconds):
        t = k * NS
        link.heartbeat(t, m.Mode.NOMINAL)
        for i in range(20):
            link.publish(m.TelemetryPoint(t, "power.solar_W", float(i), k))


def test_frames_in_flight_at_stop_are_archived_and_reconcile(tmp_path: Path) -> None:
    gp, fp = _free_udp_port(), _free_udp_port()
    db = tmp_path / "g.sqlite"
    cfg = GroundConfig(mavlink_listen=("127.0.0.1", gp), fsw_addr=("127.0.0.1", fp),
                       archive_url=f"sqlite:///{db}", key_file=None, console=False,
                       station=None)
    stop = threading.Event()
    events: list[str] = []
    th = threading.Thread(target=run_ground, args=(cfg, stop, events.append), daemon=True)
    th.start()
    end = time.monotonic() + 20
    while time.monotonic() < end and not any("MAVLink on udp" in e for e in events):
        time.sleep(0.02)
    log = tmp_path / "fsw_store" / "downlink.jsonl"
    # The link's frames are caught by a relay socket, then fired at the ground in one
    # burst and the ground is stopped at once: most are still in its socket buffer or
    # receive queue when the stop comes.
    relay = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:  # a large buffer as the ground has (SO_RCVBUFFORCE needs CAP_NET_ADMIN)
        relay.setsockopt(socket.SOL_SOCKET, 33, 1 << 24)
    except OSError:
        relay.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 24)
    relay.bind(("127.0.0.1", 0))
    relay.settimeout(1.0)
    frames: list[bytes] = []

    def collect() -> None:
        try:
            while True:
                frames.append(relay.recv(65535))
        except TimeoutError:
            return

    catcher = threading.Thread(target=collect)
    catcher.start()
    link = SpacecraftLink(LinkConfig(relay.getsockname(), ("127.0.0.1", 0), sent_log=log))
    for k in range(0, 1400, 10):  # 30,800 frames: more than one poll() ingests (20,000)
        _burst(link, 10, k)
        time.sleep(0.001)  # let the catcher keep up
    made = link.stats["made"]
    link.close()
    catcher.join()
    relay.close()
    assert len(frames) == made
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", fp))  # the ground takes downlink from the FSW's port only
    for f in frames:
        tx.sendto(f, ("127.0.0.1", gp))
    stop.set()
    tx.close()
    th.join(timeout=60)
    assert not th.is_alive()
    con = sqlite3.connect(db)
    archived = con.execute("SELECT COUNT(*) FROM frames").fetchone()[0]
    con.close()
    assert archived == made == 1400 * 22
    rep = rc.ReconcileReport(str(tmp_path))
    rc.reconcile_downlink(rep, log, db)
    assert rep.downlink_gaps == [] and rep.downlink["matched"] == made


def test_fsw_restart_is_not_a_loss_but_frames_lost_after_it_are(tmp_path: Path) -> None:
    """Two boots of the FSW into one archive: the ground's 8-bit accounting sees a gap at
    the restart (seq starts again at 0); the reconciliation, which knows the boots, finds
    none, and still finds a frame removed from the second boot."""
    from ground.archive import Archive
    from ground.station import GroundStation

    gp = _free_udp_port()
    db = tmp_path / "g.sqlite"
    archive = Archive(f"sqlite:///{db}")
    # each boot's link sends from a new port: this test is about the counters, not the
    # source check (tests/ground/test_ground_forged_downlink.py)
    st = GroundStation(archive, ("127.0.0.1", gp), ("127.0.0.1", _free_udp_port()), None,
                       accept_any_source=True)
    st.start_receiver()
    log = tmp_path / "downlink.jsonl"
    made = 0
    try:
        for boot in range(2):
            link = SpacecraftLink(LinkConfig(("127.0.0.1", gp), ("127.0.0.1", 0),
                                             sent_log=log))
            _burst(link, 7 + boot)  # boot 0 ends at seq 153, not 255: the restart shows
            made += link.stats["made"]
            link.close()
            st.drain()
        archive.flush()
        assert len(archive.gaps()) == 1  # the restart, seen by the ground's accounting
        rep = rc.ReconcileReport(str(tmp_path))
        rc.reconcile_downlink(rep, log, db)
        assert rep.downlink["boots"] == 2 and rep.downlink["matched"] == made
        assert rep.downlink_gaps == []
        con = sqlite3.connect(db)
        rx = con.execute("SELECT rx_index FROM frames ORDER BY rx_index").fetchall()[7 * 22 + 30]
        con.execute("DELETE FROM frames WHERE rx_index = ?", rx)
        con.commit()
        con.close()
        rep = rc.ReconcileReport(str(tmp_path))
        rc.reconcile_downlink(rep, log, db)
        assert [(g.reason, g.boot, g.n_first, g.count) for g in rep.downlink_gaps] == [
            ("link", 1, 30, 1)]
    finally:
        st.close()
        archive.close()
