"""MatchedPublisher (sim_server/server.py): monitoring samples cost nothing while nobody
listens, and every one is delivered while somebody does (real Zenoh router and sessions)."""

from __future__ import annotations

import queue
import threading

import pytest

from sim_server import server
from sim_server.server import MatchedPublisher
from vleo_hil.messages import TruthState, decode
from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint, open_session


def truth(t_ns: int) -> TruthState:
    return TruthState(t_ns=t_ns, r_ECI_m=(6.6e6, 0.0, 0.0), v_ECI_mps=(0.0, 7.7e3, 0.0),
                      q_ECI2B=(1.0, 0.0, 0.0, 0.0), omega_BN_B_radps=(0.0, 0.0, 0.0),
                      wheel_speed_rpm=(0.0, 0.0, 0.0, 0.0))


def until(cond: object, timeout_s: float = 10.0) -> bool:
    """Wait for an asynchronous notification (Zenoh's matching status), bounded."""
    ev = threading.Event()
    for _ in range(int(timeout_s / 0.01)):
        if cond():  # type: ignore[operator]
            return True
        ev.wait(0.01)
    return bool(cond())  # type: ignore[operator]


def test_publishes_only_while_a_subscriber_matches(monkeypatch: pytest.MonkeyPatch) -> None:
    encoded: list[int] = []
    real_encode = server.encode
    monkeypatch.setattr(server, "encode", lambda m: encoded.append(m.t_ns) or real_encode(m))
    ep = loopback_endpoint(free_tcp_port())
    router = open_session(ZenohSettings("router", (), (ep,)))
    sim = open_session(ZenohSettings("client", (ep,)))
    watcher = open_session(ZenohSettings("client", (ep,)))
    try:
        mp = MatchedPublisher(sim, "vleo/sim/truth/state")
        assert not mp.matching
        mp.put_message(truth(0))  # nobody listens: nothing encoded, nothing sent
        assert encoded == []

        got: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        sub = watcher.declare_subscriber("vleo/sim/truth/**", lambda s: got.put(
            bytes(s.payload)))
        assert until(lambda: mp.matching), "matching status never came"
        for k in range(1, 6):
            mp.put_message(truth(k))
        seen = [decode(got.get(timeout=10.0)) for _ in range(5)]
        assert [m.t_ns for m in seen] == [1, 2, 3, 4, 5]  # every one, in order
        assert seen[0] == truth(1)
        assert got.empty()  # and nothing from before the subscriber

        sub.undeclare()
        assert until(lambda: not mp.matching), "unmatching never came"
        mp.put_message(truth(9))
        assert encoded == [1, 2, 3, 4, 5]
        mp.undeclare()
    finally:
        for s in (watcher, sim, router):
            s.close()
