"""Live fault injection: ``vleo-hil fault ...`` -> Zenoh router -> FaultInjector -> FaultState.

A real Zenoh router on a free loopback port, the simulator side (a FaultInjector
polled by a tick loop on its own session) and the CLI side (its own session,
opened by the command) as two clients. No sleeps for synchronisation: the CLI
resends its request until the answer comes, and the injector applies it once.
"""

from __future__ import annotations

import argparse
import json
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from icd.fault_injection import FaultClient
from sim_server.faults import INJECT_KEY, Fault, FaultInjector, FaultState, density_scale
from testbed import fault_cli
from vleo_hil.harness import load_harness
from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint, open_session

STEP_NS = 100_000_000


@dataclass
class Bed:
    endpoint: str
    state: FaultState
    injector: FaultInjector
    ticks: list[int]


def cli(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="vleo-hil")
    fault_cli.add_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["fault", *argv])
    return int(args.func(args))


@pytest.fixture
def testbed() -> Iterator[Bed]:
    ep = loopback_endpoint(free_tcp_port())
    router = open_session(ZenohSettings("router", (), (ep,)))
    sim = open_session(ZenohSettings("client", (ep,)))
    state = FaultState(seed=1)
    inj = FaultInjector(sim, state, load_harness())
    stop = threading.Event()
    ticks: list[int] = []

    def loop() -> None:  # the simulator's tick loop (paced, as in real time)
        tick = 0
        while not stop.wait(0.002):
            inj.poll(tick, tick * STEP_NS)
            ticks.append(tick)
            tick += 1

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    yield Bed(ep, state, inj, ticks)
    stop.set()
    th.join(5)
    inj.close()
    sim.close()
    router.close()


def test_inject_applies_at_a_tick_and_acks(testbed: Bed,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli("inject", "density_scale", "atmosphere", "--duration", "5", "--param", "k=2.5",
             "--id", "storm", "--zenoh-connect", testbed.endpoint)
    out = capsys.readouterr().out
    assert rc == 0, out
    (rec,) = testbed.injector.log
    f = rec.fault
    assert f is not None and f.fault_id == "storm" and dict(f.params) == {"k": 2.5}
    # effective from the tick at which it was applied, recorded with that tick
    assert f.start_ns == rec.tick * STEP_NS == rec.t_ns and f.duration_ns == 5_000_000_000
    assert f"tick {rec.tick}" in out and "storm" in out
    assert density_scale(testbed.state, rec.t_ns) == 2.5
    assert density_scale(testbed.state, rec.t_ns - 1) == 1.0
    assert testbed.injector.to_schedule().faults == (f,)


def test_refused_target_is_answered_with_the_reason(testbed: Bed,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli("inject", "st_blind", "gyro", "--zenoh-connect", testbed.endpoint)
    err = capsys.readouterr().err
    assert rc == 1
    assert "refused: target: st_blind needs a star_tracker device, got 'gyro'" in err
    assert testbed.state.faults == () and testbed.injector.rejected >= 1


def test_list_and_clear(testbed: Bed, capsys: pytest.CaptureFixture[str]) -> None:
    ep = testbed.endpoint
    assert cli("inject", "mtq_axis_off", "magnetorquer", "--param", "axis=z", "--id", "m",
               "--zenoh-connect", ep) == 0
    assert cli("inject", "bus_drop", "can0", "--param", "rate=0.1", "--zenoh-connect", ep) == 0
    capsys.readouterr()
    assert cli("list", "--json", "--zenoh-connect", ep) == 0
    ans = json.loads(capsys.readouterr().out)
    assert [f["kind"] for f in ans["faults"]] == ["mtq_axis_off", "bus_drop"]
    assert ans["faults"][0]["params"] == {"axis": 2}
    assert cli("clear", "m", "--zenoh-connect", ep) == 0
    assert "cleared m" in capsys.readouterr().out
    (m,) = [f for f in testbed.state.faults if f.fault_id == "m"]
    clear_rec = testbed.injector.log[-1]
    assert m.end_ns == clear_rec.t_ns  # ended at the clearing tick, kept for the record
    assert cli("clear", "nope", "--zenoh-connect", ep) == 1
    assert "no fault 'nope'" in capsys.readouterr().err
    assert cli("clear", "--all", "--zenoh-connect", ep) == 0


def test_a_resent_request_is_applied_once(testbed: Bed) -> None:
    s = open_session(ZenohSettings("client", (testbed.endpoint,)))
    try:
        client = FaultClient(s)
        # a very short resend period sends the same request many times before the tick
        ans = client.request({"op": "inject", "kind": "sensor_off", "target": "gyro",
                              "duration_s": 1.0}, timeout_s=10.0, resend_s=0.0005)
        assert ans is not None and ans["ok"]
        # one more copy after the answer: acknowledged again, not applied again
        raw = json.dumps({"request_id": ans["request_id"], "op": "inject", "kind": "sensor_off",
                          "target": "gyro", "duration_s": 1.0}).encode()
        s.put(INJECT_KEY, raw)
        again = client.request({"op": "list"}, timeout_s=10.0)
        assert again is not None and len(again["faults"]) == 1
        client.close()
    finally:
        s.close()
    assert [r.op for r in testbed.injector.log].count("inject") == 1


def test_garbage_on_the_key_is_counted_and_answered(testbed: Bed) -> None:
    s = open_session(ZenohSettings("client", (testbed.endpoint,)))
    try:
        client = FaultClient(s)
        s.put(INJECT_KEY, b"\x00garbage")
        s.put(INJECT_KEY, json.dumps({"request_id": "r1", "kind": "sensor_off"}).encode())
        ans = client._answers  # filled by the ack subscriber
        done = client.request({"op": "list"}, timeout_s=10.0)  # ordered after the two
        assert done is not None
        assert ans.get("r1", {}).get("ok") is False
        assert "target" in ans["r1"]["error"]
        client.close()
    finally:
        s.close()
    assert testbed.injector.rejected >= 2 and testbed.state.faults == ()


def test_no_simulator_no_answer(capsys: pytest.CaptureFixture[str]) -> None:
    ep = loopback_endpoint(free_tcp_port())
    router = open_session(ZenohSettings("router", (), (ep,)))
    try:
        assert cli("inject", "sensor_off", "gyro", "--timeout", "0.3",
                   "--zenoh-connect", ep) == 2
    finally:
        router.close()
    assert "no answer from a simulator" in capsys.readouterr().err


def test_local_refusals_need_no_testbed(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli("inject", "bus_drop", "can0", "--param", "rate=2", "--zenoh-connect",
               "tcp/127.0.0.1:1") == 2
    assert "params.rate: 2.0 outside" in capsys.readouterr().err
    assert cli("inject", "sensor_off", "gyro") == 2
    assert "--zenoh-connect" in capsys.readouterr().err
    assert cli("clear") == 2
    assert cli("list", "--kinds") == 0
    out = capsys.readouterr().out
    assert "bus_babble" in out and "density_scale" in out
    assert cli("campaign", "--plan") == 0
    assert "wheel_stuck" in capsys.readouterr().out


def test_injected_fault_replays_from_the_log() -> None:
    """The record (tick, fault) rebuilds the same state without the transport."""
    state = FaultState(seed=2)
    f = state.add(Fault.make("density_scale", "atmosphere", 1.2, 3.0, "x", k=4.0))
    replay = FaultState(FaultState(faults=[f]).faults, seed=2)
    assert [density_scale(replay, t) for t in (0, 1_200_000_000, 4_199_999_999,
                                               4_200_000_000)] == [1.0, 4.0, 4.0, 1.0]
