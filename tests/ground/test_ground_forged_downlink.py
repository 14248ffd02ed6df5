"""Forged and malformed downlink (threat class 3).

The ground takes downlink only from the FSW's socket (address and port) and
system/component; every field it stores is checked (times in range, finite values,
known enums); no datagram stops it, and an ack only counts for a command it sent.
The attacker here is another socket on 127.0.0.1 with the vleo-hil dialect.
"""

from __future__ import annotations

import json
import socket
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

from ground.archive import Archive
from ground.station import GroundStation
from icd import dialect
from vleo_hil import messages as m


def _req(rg: Any, path: str, body: Any = None) -> tuple[int, Any]:
    headers = {"Content-Type": "application/json", "Authorization": f"Bearer {rg.token}"}
    data = None if body is None else json.dumps(body).encode()
    try:
        with urllib.request.urlopen(urllib.request.Request(rg.base_url + path, data, headers),
                                    timeout=5) as r:
            return r.status, json.loads(r.read() or b"null")
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")


def _pump(link: Any, seconds: float, t0_ns: int = 0, hz: float = 50.0) -> int:
    """The real FSW link: telemetry in real time, commands polled and acked."""
    t = t0_ns
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.heartbeat(t, m.Mode.SAFE)
        for c in link.poll_commands():
            link.ack(c, 0)
        t += int(1e9 / hz)
        time.sleep(1.0 / hz)
    return t


def _forger(sysid: int = 1, compid: int = 1) -> Any:
    ml = dialect.load()
    return ml, ml.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def _pack(mav: Any, mm: Any) -> bytes:
    b = bytes(mm.pack(mav))
    mav.seq = (mav.seq + 1) & 0xFF
    return b


def _forgeries() -> list[bytes]:
    ml, mav = _forger()
    return [
        _pack(mav, mav.heartbeat_encode(ml.MAV_TYPE_GENERIC, ml.MAV_AUTOPILOT_GENERIC, 0, 3,
                                        ml.MAV_STATE_ACTIVE)),  # NOMINAL, the FSW is SAFE
        _pack(mav, mav.command_ack_encode(42153, 0, 100, 0, 255, 190)),  # ACCEPTED
        _pack(mav, mav.statustext_encode(ml.MAV_SEVERITY_ALERT, b"SEC forged alert")),
        _pack(mav, mav.system_time_encode(2**63, 2**31)),  # far-future time
    ]


def _wait(pred: Any, timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return False


def test_downlink_from_another_socket_is_dropped_and_counted(ground: Any) -> None:
    link = ground.link()
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        _pump(link, 0.3)  # the real FSW: SAFE
        code, cid = _req(ground, "/api/command", {"name": "PING",
                                                  "params": {}})
        assert code == 200
        for _ in range(5):
            for f in _forgeries():
                attacker.sendto(f, ("127.0.0.1", ground.ground_port))
        assert _wait(lambda: _req(ground, "/api/snapshot")[1]["events"] and any(
            "not the FSW" in e["text"] for e in _req(ground, "/api/snapshot")[1]["events"]))
        _code, snap = _req(ground, "/api/snapshot")
        assert snap["link"]["mode"] == int(m.Mode.SAFE)
        assert snap["link"]["security_events"] == 0
        assert snap["t_ns"] < 10 * 10**9
        cmd = next(c for c in snap["commands"] if c["id"] == cid["id"])
        assert cmd["status"] == "sent"  # the forged ACCEPTED did not ack it
        # the real FSW still gets through, and its ack counts
        _pump(link, 0.5, t0_ns=snap["t_ns"] + 10**8)
        _code, snap = _req(ground, "/api/snapshot")
        assert next(c for c in snap["commands"] if c["id"] == cid["id"])["status"] == "executed"
        _code, snap = _req(ground, "/api/snapshot")
        assert snap["link"]["rejected"]["source"] == 20
        # the FSW's own word on signing reaches the console (VLEO_LINK)
        assert snap["link"]["signing"] is True
        assert snap["link"]["key_id"] == snap["link"]["ground_key_id"] == link.key_id
    finally:
        attacker.close()
        link.close()


def _station(tmp_path: Path) -> GroundStation:
    return GroundStation(Archive(f"sqlite:///{tmp_path / 'g.sqlite'}"), None,
                         ("127.0.0.1", 9), None)


def test_every_stored_field_is_checked_and_no_datagram_stops_the_ground(
        tmp_path: Path) -> None:
    st = _station(tmp_path)
    _ml, fsw = _forger()
    ok = _pack(fsw, fsw.vleo_tm_point_encode(5 * 10**9, 0, 1, 0.5))
    assert st.ingest(ok) == 1 and st.t_ns == 5 * 10**9
    bad = [
        _pack(fsw, fsw.att_pos_mocap_encode(2**63, [1, 0, 0, 0], 0, 0, 0)),  # time_usec
        _pack(fsw, fsw.vleo_tm_point_encode(2**63, 0, 2, 1.0)),    # t_ns out of range
        _pack(fsw, fsw.vleo_tm_point_encode(6 * 10**9 + 2 * 86_400 * 10**9, 0, 3, 1.0)),
        _pack(fsw, fsw.vleo_tm_point_encode(6 * 10**9, 0, 4, float("inf"))),
        _pack(fsw, fsw.vleo_tm_point_encode(6 * 10**9, 60_000, 5, 1.0)),  # no such channel
        _pack(fsw, fsw.heartbeat_encode(0, 0, 0, 9, 4)),           # mode 9 unknown
        _pack(fsw, fsw.heartbeat_encode(0, 0, 0, 1, 200)),         # MAV_STATE unknown
        _pack(fsw, fsw.statustext_encode(99, b"SEC x")),           # severity unknown
        _pack(fsw, fsw.command_ack_encode(42151, 77, 0, 0, 255, 190)),  # result unknown
    ]
    for b in bad:
        assert st.ingest(b) == 0
    assert st.stats.rejected_fields == len(bad)
    _ml, other = _forger(sysid=7)
    assert st.ingest(_pack(other, other.heartbeat_encode(0, 0, 0, 3, 4))) == 0
    assert st.stats.rejected_sender == 1
    assert st.mode is None and st.stats.security_events == 0
    assert st.t_ns == 5 * 10**9  # nothing re-stamped the time
    # junk of every length: counted, never raised
    for n in range(0, 300):
        st.ingest(bytes([0xFD]) + bytes(range(n % 256))[: n])
    later = _pack(fsw, fsw.vleo_tm_point_encode(6 * 10**9, 1, 6, 0.25))
    assert st.ingest(later) == 1 and st.t_ns == 6 * 10**9
    st.archive.flush()
    rows = st.archive.samples(0, 2**62, None)
    assert [(r.t_ns, r.value) for r in rows] == [(5 * 10**9, 0.5), (6 * 10**9, 0.25)]
    st.close()
    st.archive.close()


def test_ack_only_for_a_command_sent(tmp_path: Path) -> None:
    st = _station(tmp_path)
    _ml, fsw = _forger()
    st.ingest(_pack(fsw, fsw.command_ack_encode(42151, 0, 100, 0, 255, 190)))
    assert st.stats.commands_acked == 0 and st.stats.rejected_acks == 1
    # an ack addressed to another ground (system 254) is not ours either
    st.ingest(_pack(fsw, fsw.command_ack_encode(42151, 0, 100, 0, 254, 191)))
    assert st.stats.commands_acked == 0
    st.close()
    st.archive.close()
