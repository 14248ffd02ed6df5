"""Fuzzing the ground: downlink datagrams and console request bodies.

Downlink: random and mutated datagrams (valid vleo-hil frames of the FSW, of another
system, with far-future times and unknown enums, spliced and cut) into
:meth:`ground.station.GroundStation.ingest`. Nothing raises, the newest time never
jumps past the bound, and every datagram is counted: each one adds to the frames
taken, the bad frames, or one of the reject counters.

Console: random and mutated JSON bodies through the schema check
(:func:`ground.console.parse_body` / :func:`check_body`) alone (10,000 by default,
100,000 with ``-m slow``), and a share of them over real HTTP to a running console:
each is answered with a status (never a dropped connection or a 500), and only a
schema-valid command body ever records a command.
"""

from __future__ import annotations

import http.client
import json
from pathlib import Path

import numpy as np
import pytest
from _mutate import inputs

from ground.archive import Archive
from ground.console import BodyError, ConsoleServer, check_body, parse_body
from ground.station import T_AHEAD_MAX_NS, GroundStation
from icd import dialect

N = [10_000, pytest.param(100_000, marks=pytest.mark.slow, id="100k")]


def _downlink_pool() -> list[bytes]:
    ml = dialect.load()
    fsw = ml.MAVLink(None, srcSystem=1, srcComponent=1)
    other = ml.MAVLink(None, srcSystem=9, srcComponent=1)
    pool: list[bytes] = []
    for i in range(6):
        t = i * 10**9
        for mav in (fsw, fsw, other):
            for mm in (mav.heartbeat_encode(0, 0, 0, i % 5, i % 10),
                       mav.vleo_tm_point_encode(t, i * 7, i, 0.5 * i),
                       mav.vleo_tm_point_encode(2**63 + i, 1, i, 1.0),
                       mav.attitude_quaternion_encode(t // 10**6, 1, 0, 0, 0, 0.1, 0, 0),
                       mav.command_ack_encode(42153, i, 100, 0, 255, 190),
                       mav.statustext_encode(i * 2, b"SEC fuzz"),
                       mav.system_time_encode(2**60, 2**31 + i)):
                pool.append(bytes(mm.pack(mav)))
                mav.seq = (mav.seq + 1) & 0xFF
    return pool


def _counted(st: GroundStation) -> int:
    s = st.stats
    return (s.messages_total + s.bad_frames + s.rejected_sender + s.rejected_fields)


@pytest.mark.parametrize("n", N)
def test_downlink_ingest_never_raises_and_counts_every_datagram(tmp_path: Path,
                                                                n: int) -> None:
    rng = np.random.default_rng(31)
    st = GroundStation(Archive(f"sqlite:///{tmp_path / 'g.sqlite'}"), None,
                       ("127.0.0.1", 9), None)
    uncounted = 0
    newest = 0
    try:
        for dgram in inputs(rng, _downlink_pool(), n, max_len=400):
            before = _counted(st)
            st.ingest(dgram)
            uncounted += _counted(st) == before
            assert st.t_ns <= max(newest, 0) + T_AHEAD_MAX_NS or newest == 0
            newest = st.t_ns
            if st.archive is not None and st.stats.messages_total % 5000 == 0:
                st.archive.flush()
    finally:
        st.close()
        st.archive.close()
    assert uncounted == 0
    s = st.stats
    assert s.messages_total > 0 and s.rejected_sender > 0 and s.rejected_fields > 0
    print(f"downlink fuzz {n}: taken {s.messages_total}, bad {s.bad_frames}, "
          f"other sender {s.rejected_sender}, bad fields {s.rejected_fields}")


def _body_pool() -> list[bytes]:
    bodies: list[object] = [
        {"name": "PING", "params": {}},
        {"name": "THRUSTER_ENABLE", "params": {"enable": 1}, "confirmed": True},
        {"name": "SET_VOLTAGE", "params": {"voltage_V": 1500.0}, "confirmed": True},
        {"name": "SET_MODE", "params": [1, 3]},
        {"kind": "bus_off", "target": "can0", "duration_s": 2.0, "params": {}},
        {"fault_id": None}, {"channel": "power.solar_W"}, {"token": "x"},
        {"name": "ATT_KP", "value": 0.003},
    ]
    return [json.dumps(b).encode() for b in bodies] + [b"[" * 50 + b"]" * 50, b"{}"]


PATHS = ("/api/command", "/api/faults/inject", "/api/alarm/ack", "/api/param", "/login")


@pytest.mark.parametrize("n", N)
def test_console_bodies_schema_never_raises_otherwise(n: int) -> None:
    rng = np.random.default_rng(32)
    codes: dict[int, int] = {}
    accepted = 0
    for k, raw in enumerate(inputs(rng, _body_pool(), n, max_len=200)):
        path = PATHS[k % len(PATHS)]
        try:
            obj = check_body(path, parse_body(raw))
        except BodyError as exc:
            codes[exc.code] = codes.get(exc.code, 0) + 1
            continue
        accepted += 1
        if path == "/api/command":  # what passes has exactly the types the ground needs
            assert isinstance(obj["name"], str)
            assert obj.get("confirmed", False) in (True, False)
    assert accepted + sum(codes.values()) == n  # every input has a verdict
    assert set(codes) <= {400, 422} and accepted > 0


def test_console_bodies_over_http_each_answered(tmp_path: Path) -> None:
    """2,000 fuzzed bodies through the real HTTP server (token by header): every one gets
    an answer, no 5xx, and the command history holds only the schema-valid commands."""
    rng = np.random.default_rng(33)
    st = GroundStation(Archive(f"sqlite:///{tmp_path / 'g.sqlite'}"), ("127.0.0.1", 0),
                       ("127.0.0.1", 9), None)
    con = ConsoleServer(st, ("127.0.0.1", 0), token="t", read_timeout_s=2.0)
    con.start()
    want_cmds = 0
    answered = 0
    try:
        c = http.client.HTTPConnection("127.0.0.1", con.port, timeout=10)
        for raw in inputs(rng, _body_pool(), 2000, max_len=200):
            try:
                check_body("/api/command", parse_body(raw))
                valid = True
            except BodyError:
                valid = False
            c.request("POST", "/api/command", raw, {"Content-Type": "application/json",
                                                    "Authorization": "Bearer t"})
            r = c.getresponse()
            r.read()
            answered += 1
            assert r.status < 500, raw
            if r.status == 200:
                assert valid
                want_cmds += 1
            if r.will_close:
                c.close()
                c = http.client.HTTPConnection("127.0.0.1", con.port, timeout=10)
        c.close()
    finally:
        con.shutdown()
        st.close()
    assert answered == 2000
    assert len(st.archive.commands()) == want_cmds
    st.archive.close()
