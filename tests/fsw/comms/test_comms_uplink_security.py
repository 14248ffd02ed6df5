"""Uplink security across boots and under denial (threat classes 1 and 2).

The ground here is pymavlink alone (common dialect, pymavlink's signer): an
independent implementation of MAVLink 2 signing. Every case uses real UDP
sockets on 127.0.0.1 and the real :class:`SpacecraftLink`; a "boot" is a new
SpacecraftLink on the same key file (what a restarted FSW process builds).
"""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavcommon

from fsw.comms.link import LinkConfig, SpacecraftLink
from icd import dialect, signing
from vleo_hil import messages as m

MAV_CMD_PING = 42153
MAV_CMD_DO_SET_MODE = 176
_SIGNING_EPOCH_UNIX_s = 1_420_070_400


def _now_10us() -> int:
    return int((time.time() - _SIGNING_EPOCH_UNIX_s) * 100_000)


class Ground:
    """Signs commands with pymavlink (wall-clock timestamps, as the spec says)."""

    def __init__(self, key: bytes, sysid: int = 255, link_id: int = 0) -> None:
        self.tx = mavcommon.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.tx.signing.secret_key = key
        self.tx.signing.sign_outgoing = True
        self.tx.signing.link_id = link_id
        self.tx.signing.timestamp = _now_10us()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def frame(self, command: int, *params: float) -> bytes:
        p = list(params) + [0.0] * (7 - len(params))
        b = bytes(self.tx.command_long_encode(1, 1, command, 0, *p).pack(self.tx))
        self.tx.seq = (self.tx.seq + 1) & 0xFF
        return b

    def close(self) -> None:
        self.sock.close()


def _keyfile(d: Path, key: bytes) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    p = d / "link.key"
    p.write_text(key.hex() + "\n")
    p.chmod(0o600)
    return p


def _link(keyfile: Path, sink: socket.socket) -> SpacecraftLink:
    return SpacecraftLink(LinkConfig(sink.getsockname(), ("127.0.0.1", 0), keyfile))


def _poll_until(link: SpacecraftLink, n_datagrams: int, timeout_s: float = 5.0) -> list:
    """Poll until the link has seen ``n_datagrams`` (frames + errors + drops) or time out."""
    out: list = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        out += link.poll_commands()
        s = link.stats
        if s["uplink_frames"] + s["uplink_errors"] + s["uplink_dropped"] >= n_datagrams:
            break
    return out


@pytest.fixture
def sink() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    yield s
    s.close()


def test_captured_commands_rejected_after_restart_and_in_a_new_run(
        tmp_path: Path, sink: socket.socket) -> None:
    """Run 1 accepts two signed commands; an attacker keeps the datagrams. After an FSW
    restart (same key, same floor) and in a later run (new link, same key file) the
    captured datagrams are replays, on any stream, while fresh commands pass."""
    key = bytes(range(32))
    kf = _keyfile(tmp_path / "secrets", key)
    g = Ground(key)
    captured = [g.frame(MAV_CMD_DO_SET_MODE, 1, 3), g.frame(MAV_CMD_PING)]
    link = _link(kf, sink)
    try:
        for f in captured:
            g.sock.sendto(f, link.local_addr)
        assert [c.name for c in _poll_until(link, 2)] == ["SET_MODE", "PING"]
    finally:
        link.close()
    floor = signing.floor_path(kf)
    assert floor.stat().st_mode & 0o777 == 0o600
    assert json.loads(floor.read_text()) == {signing.key_id(key):
                                             signing.frame_timestamp(captured[1])[1]}
    for boot in ("restart", "new run"):
        link = _link(kf, sink)
        try:
            for f in captured:
                g.sock.sendto(f, link.local_addr)
            assert _poll_until(link, 2) == []
            assert link.stats["rejected_replay"] == 2, boot
            # a fresh command from a new stream (another sysid) still passes
            fresh = Ground(key, sysid=254, link_id=5)
            fresh.sock.sendto(fresh.frame(MAV_CMD_PING), link.local_addr)
            assert [c.name for c in _poll_until(link, 3)] == ["PING"], boot
            fresh.close()
        finally:
            link.close()
    g.close()


def test_key_rotation_gives_a_new_key_id_and_refuses_the_old_key(
        tmp_path: Path, sink: socket.socket) -> None:
    key = bytes(range(32))
    kf = _keyfile(tmp_path, key)
    old = Ground(key)
    captured = old.frame(MAV_CMD_PING)
    link = _link(kf, sink)
    old_id = link.key_id
    link.close()
    new_id = signing.rotate_key(kf)
    assert new_id != old_id and kf.stat().st_mode & 0o777 == 0o600
    new_key = signing.read_key(kf)
    link = _link(kf, sink)
    try:
        assert link.key_id == new_id == signing.key_id(new_key)
        old.sock.sendto(captured, link.local_addr)
        new = Ground(new_key)
        new.sock.sendto(new.frame(MAV_CMD_PING), link.local_addr)
        assert [c.name for c in _poll_until(link, 2)] == ["PING"]
        assert link.stats["rejected_badsig"] == 1
        new.close()
    finally:
        link.close()
        old.close()
    # the old key's floor is kept (if the old key ever came back, its captures stay replays)
    floors = json.loads(signing.floor_path(kf).read_text())
    assert set(floors) == {new_id}  # the old key never accepted anything in this test
    assert signing.ReplayFloor(signing.floor_path(kf)).get(old_id) == 0


def test_malformed_floor_file_is_refused(tmp_path: Path, sink: socket.socket) -> None:
    kf = _keyfile(tmp_path, bytes(32))
    signing.floor_path(kf).write_text('{"abcd": -1}')
    with pytest.raises(signing.SigningKeyError, match="replay floor"):
        _link(kf, sink)


@pytest.mark.parametrize("junk", [b"\xfd", b"\xfd\x09", b"\xfd\x09\x00",
                                  b"\xfe\x21\x00\x00", b"\x00", b"\xfd" * 3])
def test_short_datagram_does_not_spoil_the_next_command(
        tmp_path: Path, sink: socket.socket, junk: bytes) -> None:
    """A 1-3 byte datagram (a frame start) used to stay in the parser and swallow the
    next signed command. Each datagram is parsed alone now: junk counted, command taken."""
    key = bytes(range(32))
    link = _link(_keyfile(tmp_path, key), sink)
    g = Ground(key)
    try:
        good = g.frame(MAV_CMD_PING)
        g.sock.sendto(junk, link.local_addr)
        g.sock.sendto(good[:len(good) // 2], link.local_addr)  # a truncated frame too
        g.sock.sendto(g.frame(MAV_CMD_DO_SET_MODE, 1, 2), link.local_addr)
        assert [c.name for c in _poll_until(link, 3)] == ["SET_MODE"]
        assert link.stats["uplink_errors"] == 2
    finally:
        link.close()
        g.close()


def test_junk_burst_every_datagram_counted_and_drops_downlinked(
        tmp_path: Path, sink: socket.socket) -> None:
    """A burst of junk bigger than the receive buffer, sent between two polls, then a
    signed command: each datagram is either read (an uplink error) or dropped by the
    kernel and counted (SO_RXQ_OVFL); the counts add up to what was sent, and VLEO_LINK
    carries them to the ground."""
    key = bytes(range(32))
    link = _link(_keyfile(tmp_path, key), sink)
    g = Ground(key)
    n_junk = 30_000
    try:
        assert link.rcvbuf_bytes >= 1 << 20  # sized, not the 208 KiB default
        for i in range(n_junk):
            g.sock.sendto(bytes([i & 0xFF]) * 200, link.local_addr)
        g.sock.sendto(g.frame(MAV_CMD_PING), link.local_addr)
        cmds = _poll_until(link, n_junk + 1, timeout_s=20.0)
        s = link.stats
        # the command either arrived, or the kernel dropped it and said so
        assert s["uplink_errors"] + s["uplink_dropped"] + s["uplink_frames"] == n_junk + 1
        assert len(cmds) == s["uplink_frames"]
        assert s["uplink_dropped"] > 0 or s["uplink_errors"] == n_junk
        if s["uplink_dropped"] == 0:
            assert [c.name for c in cmds] == ["PING"]
        link.heartbeat(1_000_000_000, m.Mode.SAFE)
        ml = dialect.load()
        rx = ml.MAVLink(None)
        sink.settimeout(2.0)
        got = None
        for _ in range(10):
            for mm in rx.parse_buffer(sink.recv(65535)) or []:
                if mm.get_type() == "VLEO_LINK":
                    got = mm
            if got is not None:
                break
        assert got is not None
        assert got.uplink_dropped == s["uplink_dropped"]
        assert got.uplink_errors == s["uplink_errors"]
        assert got.signing == 1 and got.key_id == int(signing.key_id(key), 16)
    finally:
        link.close()
        g.close()
