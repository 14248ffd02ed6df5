"""SpacecraftLink against independent pymavlink clients (common dialect, pymavlink signing)."""

from __future__ import annotations

import itertools
import socket
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavcommon

from fsw.comms.link import LinkConfig, LinkEmulation, SpacecraftLink
from icd import dialect
from vleo_hil import messages as m
from vleo_hil.gnc.visibility import Station

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


@pytest.fixture
def keyfile(tmp_path: Path) -> Path:
    p = tmp_path / "link.key"
    p.write_text(KEY.hex() + "\n")
    p.chmod(0o600)
    return p


class Ground:
    """A minimal ground written with pymavlink only: receives telemetry, sends commands."""

    def __init__(self, key: bytes | None) -> None:
        self.port = _free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", dialect="common",
                                               source_system=255, source_component=190)
        self.tx = mavcommon.MAVLink(None, srcSystem=255, srcComponent=190)
        if key is not None:
            self.tx.signing.secret_key = key
            self.tx.signing.sign_outgoing = True
            self.tx.signing.timestamp = 1_000_000
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def frame(self, command: int, *params: float) -> bytes:
        p = list(params) + [0.0] * (7 - len(params))
        b = self.tx.command_long_encode(1, 1, command, 0, *p).pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) & 0xFF
        return bytes(b)

    def send(self, frame: bytes, addr: tuple[str, int]) -> None:
        self.sock.sendto(frame, addr)

    def recv_all(self, timeout: float = 0.5) -> list:
        """Everything received until ``timeout`` or 0.15 s of silence."""
        out = []
        end = time.monotonic() + timeout
        quiet = time.monotonic() + 0.15
        while time.monotonic() < min(end, quiet):
            x = self.conn.recv_match(blocking=True, timeout=0.02)
            if x is not None:
                out.append(x)
                quiet = time.monotonic() + 0.15
        return out

    def close(self) -> None:
        self.conn.close()
        self.sock.close()


def _poll(link: SpacecraftLink, wait: float = 0.15) -> list:
    end = time.monotonic() + wait
    out = []
    while time.monotonic() < end:
        out += link.poll_commands()
        time.sleep(0.01)
    return out


def test_pymavlink_client_receives_heartbeat_and_attitude_quaternion() -> None:
    g = Ground(None)
    link = SpacecraftLink(LinkConfig(("127.0.0.1", g.port), ("127.0.0.1", 0)))
    try:
        link.heartbeat(5_000_000_000, m.Mode.NOMINAL)
        q = (0.7071067811865476, 0.0, 0.7071067811865476, 0.0)
        link.publish(m.AttitudeEstimate(5_123_000_000, q, (0.001, -0.002, 0.003),
                                        (1.0, 0.0, 0.0, 0.0)))
        msgs = g.recv_all()
        hb = [x for x in msgs if x.get_type() == "HEARTBEAT"]
        aq = [x for x in msgs if x.get_type() == "ATTITUDE_QUATERNION"]
        assert len(hb) == 1 and len(aq) == 1
        assert hb[0].custom_mode == int(m.Mode.NOMINAL)
        assert hb[0].base_mode & mavcommon.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert hb[0].mavlink_version == 3
        assert aq[0].time_boot_ms == 5123  # from t_ns, not the wall clock
        assert aq[0].q1 == pytest.approx(q[0], abs=1e-7)
        assert aq[0].q3 == pytest.approx(q[2], abs=1e-7)
        assert aq[0].yawspeed == pytest.approx(0.003, rel=1e-6)
        # custom messages arrive as unknown-but-valid MAVLink 2 frames for a common client
        assert any(x.get_type() == "UNKNOWN_42106" for x in msgs)
    finally:
        link.close()
        g.close()


def test_signed_command_accepted_and_acked(keyfile: Path) -> None:
    g = Ground(KEY)
    link = SpacecraftLink(LinkConfig(("127.0.0.1", g.port), ("127.0.0.1", 0), keyfile))
    try:
        g.send(g.frame(42151, 1500.0), link.local_addr)
        cmds = _poll(link)
        assert [c.name for c in cmds] == ["SET_VOLTAGE"]
        assert cmds[0].args == {"voltage_V": 1500.0} and cmds[0].hazardous
        link.ack(cmds[0], 0, "voltage 1500 V")
        got = [x for x in g.recv_all() if x.get_type() in ("COMMAND_ACK", "STATUSTEXT")]
        # IN_PROGRESS once verified, then the reason and the outcome after the FSW's step
        assert [x.get_type() for x in got] == ["COMMAND_ACK", "STATUSTEXT", "COMMAND_ACK"]
        acks = [got[0], got[2]]
        assert [a.result for a in acks] == [mavcommon.MAV_RESULT_IN_PROGRESS, 0]
        assert all(a.command == 42151 and a.target_system == 255 for a in acks)
        assert got[1].text == "CMD 42151 voltage 1500 V"
        assert link.stats["commands_accepted"] == 1
    finally:
        link.close()
        g.close()


@pytest.mark.parametrize("case", ["unsigned", "wrong_key", "replay", "corrupt_sig"])
def test_bad_commands_rejected_as_security_events(keyfile: Path, case: str) -> None:
    good = Ground(KEY)
    link = SpacecraftLink(LinkConfig(("127.0.0.1", good.port), ("127.0.0.1", 0), keyfile))
    try:
        if case == "unsigned":
            bad = Ground(None).frame(176, 1, 3)
        elif case == "wrong_key":
            bad = Ground(OTHER_KEY).frame(176, 1, 3)
        elif case == "corrupt_sig":
            f = bytearray(good.frame(176, 1, 3))
            f[-1] ^= 0x01
            bad = bytes(f)
        else:
            first = good.frame(176, 1, 3)
            good.send(first, link.local_addr)
            assert [c.name for c in _poll(link)] == ["SET_MODE"]
            bad = first  # the same frame again: same timestamp
        good.send(bad, link.local_addr)
        assert _poll(link) == []
        key = {"unsigned": "rejected_unsigned", "wrong_key": "rejected_badsig",
               "corrupt_sig": "rejected_badsig", "replay": "rejected_replay"}[case]
        assert link.stats[key] == 1
        assert link.stats["security_events"] == 1
        texts = [x.text for x in good.recv_all() if x.get_type() == "STATUSTEXT"]
        assert any(t.startswith("SEC ") for t in texts), texts
        # a valid command still works after the rejection (the replay window is intact)
        good.send(good.frame(42153), link.local_addr)
        assert [c.name for c in _poll(link)] == ["PING"]
    finally:
        link.close()
        good.close()


def test_old_timestamp_on_new_stream_rejected(keyfile: Path) -> None:
    g = Ground(KEY)
    link = SpacecraftLink(LinkConfig(("127.0.0.1", g.port), ("127.0.0.1", 0), keyfile))
    try:
        g.tx.signing.timestamp = 10_000_000_000
        g.send(g.frame(42153), link.local_addr)
        assert len(_poll(link)) == 1
        g.tx.signing.link_id = 7  # a new stream more than one minute in the past
        g.tx.signing.timestamp = 10_000_000_000 - 7_000_000
        g.send(g.frame(42153), link.local_addr)
        assert _poll(link) == []
        assert link.stats["rejected_replay"] == 1
    finally:
        link.close()
        g.close()


@pytest.mark.parametrize(("cmd", "params"), [(42151, (3500.0,)), (42151, (999.0,)),
                                             (42150, (2.0,)), (176, (1.0, 7.0)),
                                             (176, (1.0, 2.5))])
def test_hazardous_commands_range_checked_on_board(keyfile: Path, cmd: int,
                                                   params: tuple[float, ...]) -> None:
    g = Ground(KEY)
    link = SpacecraftLink(LinkConfig(("127.0.0.1", g.port), ("127.0.0.1", 0), keyfile))
    try:
        g.send(g.frame(cmd, *params), link.local_addr)
        assert _poll(link) == []
        assert link.stats["rejected_range"] == 1
        acks = [x for x in g.recv_all() if x.get_type() == "COMMAND_ACK"]
        assert acks and acks[0].result == mavcommon.MAV_RESULT_DENIED
    finally:
        link.close()
        g.close()


def test_signing_off_accepts_unsigned() -> None:
    g = Ground(None)
    link = SpacecraftLink(LinkConfig(("127.0.0.1", g.port), ("127.0.0.1", 0), None))
    try:
        g.send(g.frame(176, 1, 2), link.local_addr)
        cmds = _poll(link)
        assert len(cmds) == 1 and cmds[0].mode is m.Mode.ACQUIRE and not cmds[0].signed
    finally:
        link.close()
        g.close()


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


def test_store_and_forward_over_los_loses_nothing() -> None:
    st = Station()
    g = Ground(None)
    link = SpacecraftLink(LinkConfig(("127.0.0.1", g.port), ("127.0.0.1", 0),
                                     emulation=LinkEmulation(station=st, backlog_per_call=50)))
    try:
        t = 0
        _orbit_over(st, link, t, visible=False)
        assert not link.in_contact
        for i in range(120):  # LOS: everything is stored
            t = (i + 1) * 1_000_000_000
            link.publish(m.TelemetryPoint(t, "power.solar_W", float(i), i))
        assert link.stats["sent"] == 0 and link.stats["backlog"] == 2 + 120
        n_stored = link.stats["backlog"]
        _orbit_over(st, link, t + 1_000_000_000, visible=True)  # AOS
        assert link.in_contact
        for k in range(10):
            link.heartbeat(t + (k + 2) * 1_000_000_000, m.Mode.NOMINAL)
        got = g.recv_all(1.0)
        assert link.stats["backlog"] == 0
        assert link.stats["backlog_sent"] >= n_stored
        # everything made was sent: the LOS backlog, the AOS orbit and 10 x (HEARTBEAT+LINK)
        assert link.stats["sent"] == link.stats["made"] == n_stored + 2 + 10 * 2
        assert len(got) == link.stats["sent"]  # every frame arrived, none lost
        assert sum(x.get_type() == "UNKNOWN_42104" for x in got) == 120  # the TM points
        seqs = [x.get_msgbuf()[4] for x in got]  # unknown msgs carry no parsed header
        assert all((b - a) & 0xFF == 1 for a, b in itertools.pairwise(seqs)), seqs
    finally:
        link.close()
        g.close()


def test_emulated_loss_and_latency() -> None:
    g = Ground(None)
    emu = LinkEmulation(station=None, loss_prob=0.3, latency_ns=2_000_000_000, seed=1)
    link = SpacecraftLink(LinkConfig(("127.0.0.1", g.port), ("127.0.0.1", 0), emulation=emu))
    try:
        for i in range(200):
            link.heartbeat(i * 100_000_000, m.Mode.SAFE)  # 2 frames each
        st = link.stats
        # latency 2 s of sim time = 20 calls: the last 20 calls (40 frames) are still queued
        assert st["sent"] + st["lost_emulated"] == 400 - 40
        assert 0.2 < st["lost_emulated"] / (400 - 40) < 0.4
        got = g.recv_all(0.5)
        assert len(got) == st["sent"]
        first_hb = next(x for x in got if x.get_type() == "HEARTBEAT")
        assert first_hb is not None
    finally:
        link.close()
        g.close()


def test_publish_rejects_unmapped_and_unknown_channel() -> None:
    link = SpacecraftLink(LinkConfig(("127.0.0.1", _free_udp_port()), ("127.0.0.1", 0)))
    try:
        with pytest.raises(ValueError, match="no downlink mapping for ClockTick"):
            link.publish(m.ClockTick(0, 1))
        with pytest.raises(ValueError, match="not in the telemetry dictionary"):
            link.publish(m.TelemetryPoint(0, "no.such_channel", 1.0, 0))
        with pytest.raises(ValueError, match="MAV_RESULT"):
            link.ack(None, -1)  # type: ignore[arg-type]
    finally:
        link.close()


def test_dialect_module_is_shared() -> None:
    assert dialect.load() is dialect.load()


def _example(cls: type) -> m.Message:
    ex = {
        m.AttitudeEstimate: lambda: m.AttitudeEstimate(1, (1, 0, 0, 0), (0, 0, 0), (1, 0, 0, 0)),
        m.OrbitEstimate: lambda: m.OrbitEstimate(1, (7e6, 0, 0), (0, 7.5e3, 0), 7e6, 0.0),
        m.FswStatus: lambda: m.FswStatus(1, m.Mode.SAFE, 3, 2_000_000, 0,
                                         (("gyro", True), ("gps", False)), 4),
        m.GyroSample: lambda: m.GyroSample(1, (0.1, 0, 0), 20.0, 1),
        m.MagnetometerSample: lambda: m.MagnetometerSample(1, (2e-5, 0, 0), 20.0, 0),
        m.GpsSample: lambda: m.GpsSample(1, (6.6e6, 0, 0), (0, 7.7e3, 0), 1680, 0, True, 1.5),
        m.PpuTelemetry: lambda: m.PpuTelemetry(1, 1500.0, 0.01, 30.0, True, 0),
        m.PpuCommand: lambda: m.PpuCommand(1, 1500.0, True),
        m.WheelSample: lambda: m.WheelSample(1, 2, 1000.0, 1e-4, 0.1, 0),
        m.MagnetorquerCommand: lambda: m.MagnetorquerCommand(1, (0.1, 0, 0)),
        m.TelemetryPoint: lambda: m.TelemetryPoint(1, "abep.thrust_N", 1e-3, 1),
        m.SimStatus: lambda: m.SimStatus(1, 1.0, 1.0, 1.0, 0, (), (), ()),
        m.MagnetorquerStatus: lambda: m.MagnetorquerStatus(1, (0.1, 0, 0), 0),
        m.WheelCommand: lambda: m.WheelCommand(1, 3, m.WheelMode.TORQUE, 1e-4, 0.0),
        m.StarTrackerSample: lambda: m.StarTrackerSample(1, 1, (1, 0, 0, 0), True, 12),
        m.SunSensorSample: lambda: m.SunSensorSample(1, 0, (1, 0, 0), False),
    }
    return ex[cls]()


def test_every_mapped_type_publishes_valid_frames() -> None:
    from fsw.comms.tm_map import MAPPED_TYPES

    g = Ground(None)
    link = SpacecraftLink(LinkConfig(("127.0.0.1", g.port), ("127.0.0.1", 0)))
    try:
        for cls in MAPPED_TYPES:
            link.publish(_example(cls))
        got = g.recv_all()
        assert len(got) == link.stats["sent"] > len(MAPPED_TYPES)
        assert not [x for x in got if x.get_type() == "BAD_DATA"]
        types = {x.get_type() for x in got}
        assert {"HIGHRES_IMU", "GPS_RAW_INT", "SYS_STATUS", "GLOBAL_POSITION_INT"} <= types
    finally:
        link.close()
        g.close()


def test_param_protocol_with_pymavlink_ground(keyfile: Path) -> None:
    g = Ground(KEY)
    link = SpacecraftLink(LinkConfig(("127.0.0.1", g.port), ("127.0.0.1", 0), keyfile))
    try:
        link.define_params({"ATT_KP": (3e-3, 0.0, 0.1), "ATT_KD": (1.8e-3, 0.0, 0.1)})
        with pytest.raises(ValueError, match="outside"):
            link.define_params({"BAD": (2.0, 0.0, 1.0)})

        def send(mm: object) -> None:
            b = mm.pack(g.tx)  # type: ignore[attr-defined]
            g.tx.seq = (g.tx.seq + 1) & 0xFF
            g.send(bytes(b), link.local_addr)

        send(g.tx.param_request_list_encode(1, 1))
        assert _poll(link) == []
        pv = [x for x in g.recv_all() if x.get_type() == "PARAM_VALUE"]
        assert [(x.param_id, x.param_count, x.param_index) for x in pv] == \
            [("ATT_KP", 2, 0), ("ATT_KD", 2, 1)]
        assert pv[0].param_value == pytest.approx(3e-3)
        send(g.tx.param_set_encode(1, 1, b"ATT_KD", 5e-3, 9))
        cmds = _poll(link)
        assert len(cmds) == 1 and cmds[0].name == "PARAM_SET"
        assert cmds[0].args == {"ATT_KD": pytest.approx(5e-3)}
        assert link.params["ATT_KD"] == pytest.approx(5e-3)
        pv = [x for x in g.recv_all() if x.get_type() == "PARAM_VALUE"]
        assert pv[-1].param_id == "ATT_KD" and pv[-1].param_value == pytest.approx(5e-3)
        send(g.tx.param_set_encode(1, 1, b"ATT_KD", 7.0, 9))  # out of range
        assert _poll(link) == []
        assert link.params["ATT_KD"] == pytest.approx(5e-3)
        assert link.stats["rejected_range"] == 1
        # unsigned PARAM_SET is rejected like any unsigned uplink frame
        rogue = mavcommon.MAVLink(None, srcSystem=255, srcComponent=190)
        g.send(bytes(rogue.param_set_encode(1, 1, b"ATT_KD", 0.0, 9).pack(rogue)),
               link.local_addr)
        assert _poll(link) == [] and link.stats["rejected_unsigned"] == 1
    finally:
        link.close()
        g.close()


def test_all_non_truth_non_clock_messages_are_mapped() -> None:
    from fsw.comms.tm_map import MAPPED_TYPES

    known = {"GyroSample", "StarTrackerSample", "SunSensorSample", "MagnetometerSample",
             "GpsSample", "WheelSample", "PpuTelemetry", "WheelCommand", "MagnetorquerCommand",
             "PpuCommand", "MagnetorquerStatus", "AttitudeEstimate", "OrbitEstimate",
             "FswStatus", "TelemetryPoint", "SimStatus"}  # the schema when this was written
    assert known == {c.__name__ for c in MAPPED_TYPES}
