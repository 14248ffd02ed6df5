"""Downlink log of SpacecraftLink: every frame made, and its fate, against what a
pymavlink receiver actually got on the socket."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fsw.comms.downlink_log import DownlinkLog, frame_fields, read_downlink_log
from fsw.comms.link import LinkConfig, LinkEmulation, SpacecraftLink
from icd import dialect
from vleo_hil import messages as m
from vleo_hil.gnc.visibility import Station

NS = 1_000_000_000


class Receiver:
    """Raw UDP receiver; frames parsed with pymavlink (the project's dialect)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = int(self.sock.getsockname()[1])
        self.mav = dialect.load().MAVLink(None)

    def recv_all(self, wait_s: float = 0.3) -> list[tuple[int, int, int]]:
        """(seq, msgid, crc) of every frame received, in arrival order."""
        out: list[tuple[int, int, int]] = []
        end = time.monotonic() + wait_s
        while time.monotonic() < end:
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            for mm in self.mav.parse_buffer(data) or []:
                out.append((mm.get_seq(), mm.get_msgId(), mm.get_crc()))
        return out

    def close(self) -> None:
        self.sock.close()


def _orbit_over(station: Station, link: SpacecraftLink, t_ns: int, visible: bool) -> None:
    """Publish an OrbitEstimate straight above (or opposite) the station at t_ns."""
    import math

    from vleo_hil.gnc import geo

    era = geo.earth_rotation_angle_rad(geo.julian_date(link.cfg.epoch_utc, t_ns))
    lat, lon = math.radians(station.lat_deg), math.radians(station.lon_deg)
    r_ecef = geo.geodetic_to_ecef(lat, lon if visible else lon + math.pi, 250e3)
    c, s = math.cos(era), math.sin(era)
    r_eci = (c * r_ecef[0] - s * r_ecef[1], s * r_ecef[0] + c * r_ecef[1], r_ecef[2])
    link.publish(m.OrbitEstimate(t_ns, r_eci, (0.0, 7.7e3, 0.0), 6621e3, 0.0))


def _lines(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines()]


def test_every_frame_logged_and_matches_what_the_ground_received(tmp_path: Path) -> None:
    rx = Receiver()
    log = tmp_path / "store" / "downlink.jsonl"
    link = SpacecraftLink(LinkConfig(("127.0.0.1", rx.port), ("127.0.0.1", 0), sent_log=log))
    try:
        for i in range(30):
            t = i * NS // 2
            link.heartbeat(t, m.Mode.SAFE)
            link.publish(m.TelemetryPoint(t, "power.solar_W", float(i), i))
        got = rx.recv_all()
    finally:
        link.close()
        rx.close()
    rec = read_downlink_log(log)
    assert len(rec.boots) == 1 and rec.boots[0]["sysid"] == 1 and rec.bad_lines == 0
    assert len(rec.frames) == link.stats["made"] == 90
    assert [f.n for f in rec.frames] == list(range(90))
    assert all(f.fate == "tx" for f in rec.frames)
    assert [(f.seq, f.msgid, f.crc) for f in rec.frames] == got  # seq, id and CRC per frame
    assert rec.frames[-1].t_ns == 29 * NS // 2


def test_log_is_written_once_per_second_of_flight_time(tmp_path: Path) -> None:
    log = tmp_path / "downlink.jsonl"
    link = SpacecraftLink(LinkConfig(("127.0.0.1", Receiver().port), ("127.0.0.1", 0),
                                     sent_log=log))
    try:
        for k in range(9):
            link.heartbeat(k * NS // 10, m.Mode.SAFE)  # 0 .. 0.8 s
        assert len(_lines(log)) == 1  # only the boot line so far
        link.heartbeat(NS, m.Mode.SAFE)  # its first frame crosses 1 s: the buffer is written
        assert len(_lines(log)) == 1 + 18 + 1
    finally:
        link.close()
    assert len(_lines(log)) == 1 + 20 + 1  # + the clean "end"


def test_store_overflow_marked_and_rest_downlinked(tmp_path: Path) -> None:
    st = Station()
    rx = Receiver()
    log = tmp_path / "downlink.jsonl"
    emu = LinkEmulation(station=st, store_capacity=50, backlog_per_call=1000)
    link = SpacecraftLink(LinkConfig(("127.0.0.1", rx.port), ("127.0.0.1", 0), emulation=emu,
                                     sent_log=log))
    try:
        _orbit_over(st, link, 0, visible=False)
        for i in range(100):
            link.publish(m.TelemetryPoint((i + 1) * NS, "power.solar_W", float(i), i))
        _orbit_over(st, link, 102 * NS, visible=True)
        link.heartbeat(103 * NS, m.Mode.NOMINAL)
        got = rx.recv_all()
        dropped = link.stats["dropped_overflow"]
    finally:
        link.close()
        rx.close()
    rec = read_downlink_log(log)
    made = 2 + 100 + 2 + 2
    assert len(rec.frames) == made
    overflow = [f for f in rec.frames if f.fate == "overflow"]
    assert len(overflow) == dropped == 2 + 100 + 2 - 50  # the AOS orbit queues behind
    assert [f.n for f in overflow] == list(range(dropped))  # the oldest go first
    handed = rec.handed()
    assert [(f.seq, f.msgid, f.crc) for f in handed] == got
    assert {f.fate for f in handed} == {"backlog", "tx"}
    assert len(handed) + len(overflow) == made


def test_emulated_loss_and_unsent_at_close_marked(tmp_path: Path) -> None:
    rx = Receiver()
    log = tmp_path / "downlink.jsonl"
    emu = LinkEmulation(station=None, loss_prob=0.3, latency_ns=2 * NS, seed=3)
    link = SpacecraftLink(LinkConfig(("127.0.0.1", rx.port), ("127.0.0.1", 0), emulation=emu,
                                     sent_log=log))
    try:
        for i in range(100):
            link.heartbeat(i * NS // 10, m.Mode.SAFE)
        got = rx.recv_all()
        lost = link.stats["lost_emulated"]
    finally:
        link.close()
        rx.close()
    rec = read_downlink_log(log)
    fates = [f.fate for f in rec.frames]
    assert fates.count("lost_emulated") == lost > 0
    assert fates.count("unsent") == 2 * 20  # the last 2 s of frames were on the latency line
    assert [(f.seq, f.msgid, f.crc) for f in rec.handed()] == got
    assert len(got) + lost + 40 == 200


def test_restart_appends_a_new_boot_and_torn_line_is_ignored(tmp_path: Path) -> None:
    log = tmp_path / "downlink.jsonl"
    port = Receiver().port
    for _ in range(2):
        with SpacecraftLink(LinkConfig(("127.0.0.1", port), ("127.0.0.1", 0),
                                       sent_log=log)) as link:
            link.heartbeat(0, m.Mode.SAFE)
    with log.open("a") as f:
        f.write('{"ev":"tx","n":2,"se')  # a killed FSW's last, torn line
    rec = read_downlink_log(log)
    assert len(rec.boots) == 2 and rec.bad_lines == 1
    assert [(f.boot, f.n) for f in rec.frames] == [(0, 0), (0, 1), (1, 0), (1, 1)]


def test_reader_refuses_foreign_files(tmp_path: Path) -> None:
    p = tmp_path / "x.jsonl"
    p.write_text('{"ev":"tx","n":0,"seq":0,"msgid":0,"crc":0,"t_ns":0}\n')
    with pytest.raises(ValueError, match="no boot line"):
        read_downlink_log(p)
    p.write_text('{"ev":"boot","format":99,"sysid":1,"compid":1,"t_ns":0}\n')
    with pytest.raises(ValueError, match="format 99"):
        read_downlink_log(p)


def test_frame_fields_against_pymavlink() -> None:
    ml = dialect.load()
    mav = ml.MAVLink(None, srcSystem=7, srcComponent=3)
    mav.seq = 200
    mm = mav.heartbeat_encode(18, 8, 0, 2, 4)
    frame = bytes(mm.pack(mav))
    parsed = ml.MAVLink(None).parse_buffer(frame)[0]
    assert frame_fields(frame) == (parsed.get_seq(), parsed.get_msgId(), parsed.get_crc())
    with pytest.raises(ValueError, match="not a MAVLink frame"):
        frame_fields(b"\x00" * 20)


def test_writer_appends(tmp_path: Path) -> None:
    p = tmp_path / "a" / "d.jsonl"
    w = DownlinkLog(p, 1, 1, t_ns=5 * NS)
    w.event("unsent", 0, 5 * NS)
    w.close()
    w.close()
    assert [d["ev"] for d in _lines(p)] == ["boot", "unsent", "end"]  # one end, once


def test_log_cut_by_a_kill_is_a_loss_not_nothing_lost(tmp_path: Path) -> None:
    """A SIGKILLed FSW leaves no "end" line and its last buffered second out of the log:
    the ground archived frames the log never saw. The reconciliation reports the cut
    boot as a loss (log_cut); a clean close stays NOTHING LOST (tests/ground/
    test_ground_noloss.py)."""
    from ground.archive import Archive
    from ground.station import GroundStation
    from testbed import reconcile as rc

    db = tmp_path / "g.sqlite"
    st = GroundStation(Archive(f"sqlite:///{db}"), None, ("127.0.0.1", 9), None)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(5.0)
    log = tmp_path / "downlink.jsonl"
    # a real process makes 2.4 s of flight time's frames (two flushes, 0.4 s still
    # buffered), tells how many, and SIGKILLs itself
    script = (
        "import os, signal, sys\n"
        "from pathlib import Path\n"
        "from fsw.comms.link import LinkConfig, SpacecraftLink\n"
        "from vleo_hil import messages as m\n"
        f"link = SpacecraftLink(LinkConfig(('127.0.0.1', {sink.getsockname()[1]}), "
        f"('127.0.0.1', 0), sent_log=Path({str(log)!r})))\n"
        "for k in range(25):\n"
        "    link.heartbeat(k * 100_000_000, m.Mode.SAFE)\n"
        "print(link.stats['made'], flush=True)\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    made = int(proc.stdout.split()[0])
    for _ in range(made):
        st.ingest(sink.recv(65535))
    st.archive.close()
    sink.close()
    rep = rc.ReconcileReport(str(tmp_path))
    rc.reconcile_downlink(rep, log, db)
    assert rep.downlink["cut_boots"] == 1
    assert not rep.ok and "NOTHING LOST" not in rep.format()
    cut = [g for g in rep.downlink_gaps if g.reason == "log_cut"]
    assert len(cut) == 1 and cut[0].count == rep.downlink["unknown"] > 0
