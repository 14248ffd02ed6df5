"""run_ground end to end with a SpacecraftLink: auth, stream rate, commands, security, gaps."""

from __future__ import annotations

import json
import time
import urllib.error
import urllib.request
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavcommon

from fsw.comms.link import LinkEmulation
from vleo_hil import messages as m


def _req(rg: Any, path: str, body: Any = None, auth: bool = True) -> tuple[int, Any]:
    headers = {"Content-Type": "application/json"}
    if auth:
        headers["Authorization"] = f"Bearer {rg.token}"
    data = None if body is None else json.dumps(body).encode()
    try:
        with urllib.request.urlopen(urllib.request.Request(rg.base_url + path, data, headers),
                                    timeout=5) as r:
            return r.status, json.loads(r.read() or b"null")
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")


def _pump(link: Any, seconds: float, t0_ns: int = 0, hz: float = 50.0) -> int:
    """Send telemetry in real time for ``seconds``; poll and ack commands. Returns t_ns."""
    t = t0_ns
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.heartbeat(t, m.Mode.SAFE)
        link.publish(m.AttitudeEstimate(t, (1.0, 0, 0, 0), (0.001, 0, 0), (1.0, 0, 0, 0)))
        link.publish(m.TelemetryPoint(t, "power.solar_W", 60.0, t // 10**7))
        for c in link.poll_commands():
            link.ack(c, 0, f"done {c.name}")
        t += int(1e9 / hz)
        time.sleep(1.0 / hz)
    return t


def test_console_needs_token(ground: Any) -> None:
    assert _req(ground, "/api/dict", auth=False)[0] == 401
    code, d = _req(ground, "/api/dict")
    assert code == 200 and len(d["channels"]) > 30
    with urllib.request.urlopen(ground.base_url + "/", timeout=5) as r:
        assert b"Sign in" in r.read()  # the login page without a session
    with pytest.raises(urllib.error.HTTPError):
        urllib.request.urlopen(ground.base_url + "/?token=wrong", timeout=5)


def test_token_printed_and_key_created(ground: Any) -> None:
    assert ground.events[0].startswith("ground console: http://127.0.0.1:")
    assert (ground.key_file.stat().st_mode & 0o777) == 0o600


def test_live_values_commands_and_acks(ground: Any) -> None:
    link = ground.link()
    try:
        t = _pump(link, 0.5)
        code, snap = _req(ground, "/api/snapshot")
        assert snap["link"]["heartbeats"] > 5 and snap["link"]["mode"] == 1
        vals = {int(k): v for k, v in snap["values"].items()}
        from icd import teledict as td

        assert vals[td.CHANNEL_ID["power.solar_W"]][0] == 60.0
        # hazardous without confirmation: refused on the ground
        code, r = _req(ground, "/api/command", {"name": "SET_VOLTAGE",
                                                "params": {"voltage_V": 1800}})
        assert code == 422 and "confirmation" in r["error"]
        code, r = _req(ground, "/api/command", {"name": "SET_VOLTAGE",
                                                "params": {"voltage_V": 5000},
                                                "confirmed": True})
        assert code == 422 and "outside" in r["error"]
        code, r = _req(ground, "/api/command", {"name": "SET_VOLTAGE",
                                                "params": {"voltage_V": 1800},
                                                "confirmed": True})
        assert code == 200
        cid = r["id"]
        _pump(link, 0.5, t)
        assert link.stats["commands_accepted"] == 1  # signed by the ground, verified on board
        code, snap = _req(ground, "/api/snapshot")
        c = next(x for x in snap["commands"] if x["id"] == cid)
        # IN_PROGRESS (verified on board), then the outcome with the FSW's reason
        assert c["status"] == "executed" and c["result"] == "ACCEPTED"
        assert c["reason"] == "done SET_VOLTAGE"
        # the archive holds the command with its outcome and the command events
        from ground.archive import Archive

        a = Archive(f"sqlite:///{ground.archive_path}")
        row = next(r for r in a.commands() if r[0] == cid)
        assert row[2] == "SET_VOLTAGE" and row[4] == "executed" and row[5] == 0
        assert row[6] == "ACCEPTED: done SET_VOLTAGE"
        assert json.loads(row[3]) == {"voltage_V": 1800.0}
        assert any(e[2] == "command" and "executed" in e[4] for e in a.events())
    finally:
        link.close()


def test_forged_command_is_a_security_event_on_the_ground(ground: Any) -> None:
    import socket

    link = ground.link()
    rogue = mavcommon.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = rogue.command_long_encode(1, 1, 42150, 0, 1, 0, 0, 0, 0, 0, 0).pack(rogue)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.sendto(frame, ("127.0.0.1", ground.fsw_port))
        _pump(link, 0.5)
        assert link.stats["rejected_unsigned"] == 1 and link.stats["commands_accepted"] == 0
        _code, snap = _req(ground, "/api/snapshot")
        sec = [e for e in snap["events"] if e["kind"] == "security"]
        assert sec and "unsigned COMMAND_LONG" in sec[0]["text"]
        assert snap["link"]["sc"]["rejected_unsigned"] == 1
        assert any("ground security" in e for e in ground.events)
    finally:
        s.close()
        link.close()


def test_downlink_loss_reported_as_gaps(ground: Any) -> None:
    link = ground.link(LinkEmulation(station=None, loss_prob=0.05, seed=3))
    try:
        _pump(link, 1.0)
        lost = link.stats["lost_emulated"]
        assert lost > 0
        _code, snap = _req(ground, "/api/snapshot")
        # the ground sees every emulated loss, through seq gaps and the VLEO_LINK tx counter
        assert snap["link"]["frames_missing"] == lost
        assert snap["link"]["gaps"] >= 1
    finally:
        link.close()


def test_stream_rate_at_least_10_hz(ground: Any) -> None:
    link = ground.link()
    try:
        _pump(link, 0.2)
        req = urllib.request.Request(ground.base_url + "/api/stream",
                                     headers={"Authorization": f"Bearer {ground.token}"})
        n = 0
        with urllib.request.urlopen(req, timeout=5) as r:
            t0 = time.monotonic()
            while time.monotonic() - t0 < 1.5:
                line = r.readline()
                if line.startswith(b"data: "):
                    json.loads(line[6:])
                    n += 1
        assert n / 1.5 >= 10.0  # 12.5 Hz nominal, >= 10 Hz required
    finally:
        link.close()


def test_export_endpoint(ground: Any) -> None:
    link = ground.link()
    try:
        _pump(link, 0.3)
        req = urllib.request.Request(ground.base_url + "/api/export?fmt=csv",
                                     headers={"Authorization": f"Bearer {ground.token}"})
        with urllib.request.urlopen(req, timeout=5) as r:
            text = r.read().decode()
        assert text.startswith("t_ns,channel,value,unit,rx_index")
        assert "power.solar_W" in text
        assert _req(ground, "/api/export?fmt=xls")[0] == 400
    finally:
        link.close()


def test_param_read_and_set_through_the_console(ground: Any) -> None:
    link = ground.link()
    try:
        link.define_params({"ATT_KP": (3e-3, 0.0, 0.1)})
        _pump(link, 0.2)
        assert _req(ground, "/api/param/refresh", {})[0] == 200
        _pump(link, 0.4)
        _, snap = _req(ground, "/api/snapshot")
        assert snap["params"]["ATT_KP"]["value"] == pytest.approx(3e-3)
        code, r = _req(ground, "/api/param", {"name": "ATT_KP", "value": 0.004})
        assert code == 200
        ok_id = r["id"]
        _, r = _req(ground, "/api/param", {"name": "ATT_KP", "value": 5.0})  # out of range
        bad_id = r["id"]
        _pump(link, 0.4)
        assert link.params["ATT_KP"] == pytest.approx(0.004)
        _, snap = _req(ground, "/api/snapshot")
        status = {c["id"]: c["status"] for c in snap["commands"]}
        assert status[ok_id] == "acked" and status[bad_id] == "failed"
    finally:
        link.close()


def test_los_backlog_reaches_the_ground_complete(ground: Any) -> None:
    import math

    from vleo_hil.gnc import geo
    from vleo_hil.gnc.visibility import Station

    st = Station()
    link = ground.link(LinkEmulation(station=st, backlog_per_call=100))

    def orbit(t_ns: int, visible: bool) -> None:
        era = geo.earth_rotation_angle_rad(geo.julian_date(link.cfg.epoch_utc, t_ns))
        lat, lon = math.radians(st.lat_deg), math.radians(st.lon_deg)
        r = geo.geodetic_to_ecef(lat, lon if visible else lon + math.pi, 250e3)
        c, s = math.cos(era), math.sin(era)
        link.publish(m.OrbitEstimate(t_ns, (c * r[0] - s * r[1], s * r[0] + c * r[1], r[2]),
                                     (0.0, 7.7e3, 0.0), 6621e3, 0.0))

    try:
        t = 0
        for i in range(300):  # LOS
            t = i * 100_000_000
            orbit(t, visible=False)
            link.heartbeat(t, m.Mode.SAFE)
        assert link.stats["sent"] == 0
        _, snap = _req(ground, "/api/snapshot")
        assert snap["link"]["messages_total"] == 0
        for _ in range(40):  # AOS: backlog first, then live
            t += 100_000_000
            orbit(t, visible=True)
            link.heartbeat(t, m.Mode.SAFE)
            time.sleep(0.01)
        assert link.stats["backlog"] == 0
        time.sleep(0.5)
        _, snap = _req(ground, "/api/snapshot")
        assert snap["link"]["messages_total"] == link.stats["made"] == link.stats["sent"]
        assert snap["link"]["gaps"] == 0 and snap["link"]["lost_total"] == 0
        # the stored samples carry their own (LOS) sample times
        from ground.archive import Archive

        a = Archive(f"sqlite:///{ground.archive_path}")
        time.sleep(0.2)
        alts = a.samples(channels=["pos.alt_km"])
        assert alts[0].t_ns == 0 and len(alts) == 340
    finally:
        link.close()


def test_typed_fsw_event_reaches_the_console_and_the_archive(ground: Any) -> None:
    """A typed event goes down as STATUSTEXT text and VLEO_EVENT (id, fields): the console
    lists it with its fields, the archive keeps its wire form."""
    from icd.events import event

    link = ground.link()
    try:
        t = _pump(link, 0.3)
        link.fsw_event(event("wheel_off_track", device="wheel2", dh_Nms=-5.17e-4,
                             expected_Nms=4.89e-7, dt_s=1.0))
        _pump(link, 0.5, t)
        _code, snap = _req(ground, "/api/snapshot")
        typed = [e for e in snap["events"] if e["kind"] == "fsw_event"]
        assert len(typed) == 1 and typed[0]["name"] == "wheel_off_track"
        assert typed[0]["id"] == 3 and typed[0]["severity"] == 4
        assert typed[0]["fields"]["device"] == "wheel2"
        assert typed[0]["fields"]["dh_Nms"] == pytest.approx(-5.17e-4, rel=1e-8)
        assert typed[0]["text"].startswith("wheel2 failed (not following its torque command")
        text = [e for e in snap["events"] if e["kind"] == "statustext"
                and e["text"].startswith("wheel2 failed")]
        assert text, snap["events"]
    finally:
        link.close()
    from ground.archive import Archive
    from icd.events import from_dict

    arch = Archive(f"sqlite:///{ground.archive_path}")
    try:
        rows = arch.events(kind="fsw_event")
    finally:
        arch.close()
    assert len(rows) == 1 and rows[0][3] == 4
    t_ns, back = from_dict(json.loads(rows[0][4]))
    assert back.name == "wheel_off_track" and back.get("device") == "wheel2"
    assert t_ns == rows[0][0]
