"""Zenoh is authenticated by default in ``vleo-hil up`` (threat class 4).

In process: per-run credentials are private files, the router refuses anonymous and
wrongly authenticated sessions, and its ACLs drop a fake lockstep tick or truth sample
from any identity but the simulator's while the real ones go through.

Through the real processes: a running ``vleo-hil up`` refuses an anonymous Zenoh
client; ``vleo-hil creds RUN_DIR`` prints the bus arguments with which python-can's
``can.logger`` (its real entry point) receives the run's CAN frames; without them
``can.logger`` is refused.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from vleo_hil.clock import WallTimer
from vleo_hil.zenoh_session import (
    RUN_IDENTITIES,
    CredentialsError,
    ZenohSettings,
    free_tcp_port,
    load_credentials,
    loopback_endpoint,
    make_config,
    make_run_credentials,
    open_session,
    run_acl,
)


def _anonymous(ep: str) -> zenoh.Session:
    cfg = make_config(ZenohSettings("client", (ep,)))
    cfg.insert_json5("connect/timeout_ms", "1500")
    return zenoh.open(cfg)


# ---------------------------------------------------------------- credentials files
def test_run_credentials_are_private_and_distinct(tmp_path: Path) -> None:
    d = make_run_credentials(tmp_path, "tcp/127.0.0.1:1")
    assert (d.stat().st_mode & 0o777) == 0o700
    pws = set()
    for ident in RUN_IDENTITIES:
        p = d / f"{ident}.json"
        assert (p.stat().st_mode & 0o777) == 0o600
        c = load_credentials(p)
        assert c.user == ident and c.endpoint == "tcp/127.0.0.1:1"
        assert c.password not in repr(c)
        pws.add(c.password)
    assert len(pws) == len(RUN_IDENTITIES)
    assert (d / "users.txt").stat().st_mode & 0o777 == 0o600
    # a second run makes new passwords
    d2 = make_run_credentials(tmp_path, "tcp/127.0.0.1:1")
    assert load_credentials(d2 / "sim.json").password not in pws


def test_credentials_file_readable_by_others_is_refused(tmp_path: Path) -> None:
    d = make_run_credentials(tmp_path, "tcp/127.0.0.1:1")
    (d / "fsw.json").chmod(0o644)
    with pytest.raises(CredentialsError, match="group/others"):
        load_credentials(d / "fsw.json")
    (tmp_path / "bad.json").write_text("[1]")
    (tmp_path / "bad.json").chmod(0o600)
    with pytest.raises(CredentialsError, match="JSON object"):
        load_credentials(tmp_path / "bad.json")


def test_credentials_dir_that_is_a_symlink_is_refused(tmp_path: Path) -> None:
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "zenoh").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(CredentialsError, match="not a directory"):
        make_run_credentials(tmp_path, "tcp/127.0.0.1:1")


# ---------------------------------------------------------------- router + ACL
@pytest.fixture
def run_router(tmp_path: Path) -> Iterator[tuple[zenoh.Session, str, Path]]:
    ep = loopback_endpoint(free_tcp_port())
    d = make_run_credentials(tmp_path, ep)
    router = open_session(ZenohSettings("router", (), (ep,),
                                        auth_dictionary_file=str(d / "users.txt"),
                                        acl_json=json.dumps(run_acl())))
    yield router, ep, d
    router.close()


def test_router_refuses_anonymous_and_foreign_credentials(
        run_router: tuple[zenoh.Session, str, Path], tmp_path: Path) -> None:
    _, ep, _d = run_router
    with pytest.raises(zenoh.ZError):
        _anonymous(ep)
    (tmp_path / "other").mkdir()
    other = make_run_credentials(tmp_path / "other", ep)
    cfg = make_config(ZenohSettings("client", (ep,)))
    creds = load_credentials(other / "sim.json")  # right user name, another run's password
    cfg.insert_json5("transport/auth/usrpwd", json.dumps({"user": creds.user,
                                                           "password": creds.password}))
    cfg.insert_json5("connect/timeout_ms", "1500")
    with pytest.raises(zenoh.ZError):
        zenoh.open(cfg)


@pytest.mark.parametrize(("key", "owner", "intruders"), [
    ("vleo/clock/tick", "sim", ("fsw", "ground", "operator")),
    ("vleo/sim/truth/state", "sim", ("fsw", "ground", "operator")),
    ("vleo/clock/ack", "fsw", ("sim", "ground", "operator")),
    # real time: a fake time edge or time answer would move the FSW's clock
    ("vleo/sim/time", "sim", ("fsw", "ground", "operator")),
    ("vleo/sim/time/sync", "sim", ("fsw", "ground", "operator")),
    ("vleo/clock/sync", "fsw", ("sim", "ground", "operator")),
    ("vleo/sim/fault/inject", "ground", ("fsw", "sim")),
    ("vleo/can/can0", "fsw", ("ground", "operator")),
])
def test_acl_only_the_owner_publishes(run_router: tuple[zenoh.Session, str, Path], key: str,
                                      owner: str, intruders: tuple[str, ...]) -> None:
    router, ep, d = run_router
    got: list[bytes] = []
    heard = threading.Event()

    def on(sample: zenoh.Sample) -> None:
        got.append(bytes(sample.payload))
        if bytes(sample.payload) == b"real":
            heard.set()

    sub = router.declare_subscriber(key, on)
    sessions = {who: open_session(ZenohSettings("client", (ep,)),
                                  credentials=load_credentials(d / f"{who}.json"))
                for who in (owner, *intruders)}
    try:
        # the intruders publish first, every round: when the owner's sample has
        # arrived (same router, one queue) the intruders' earlier ones would have too
        for _ in range(200):
            for who in intruders:
                sessions[who].put(key, b"fake-" + who.encode())
            sessions[owner].put(key, b"real")
            if heard.wait(0.05):
                break
        for who in intruders:
            sessions[who].put(key, b"fake-" + who.encode())
        sessions[owner].put(key, b"real")
        n_real = got.count(b"real")
        for _ in range(100):
            if got.count(b"real") > n_real:
                break
            heard.clear()
            heard.wait(0.05)
    finally:
        sub.undeclare()
        for s in sessions.values():
            s.close()
    assert b"real" in got
    assert not [g for g in got if g.startswith(b"fake")], got


# ---------------------------------------------------------------- a real `vleo-hil up`
def _vleo(*args: str) -> list[str]:
    return [sys.executable, "-m", "testbed.cli", *args]


def test_up_refuses_anonymous_and_can_logger_attaches_with_creds(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    sup = subprocess.Popen(
        _vleo("up", "--lockstep", "--duration", "3600", "--fidelity", "fast", "--no-console",
              "--run-dir", str(run_dir)),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []
    started = threading.Event()
    endpoint: list[str] = []

    def read() -> None:
        assert sup.stdout is not None
        for line in sup.stdout:
            lines.append(line)
            m = re.search(r"zenoh (tcp/127\.0\.0\.1:\d+)", line)
            if m and not endpoint:
                endpoint.append(m.group(1))
            if line.startswith("[sim] sim:"):  # the simulator is on the bus
                started.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert started.wait(120), "".join(lines[-20:])
        ep = endpoint[0]
        with pytest.raises(zenoh.ZError):
            _anonymous(ep)

        out = subprocess.run(_vleo("creds", str(run_dir)), capture_output=True, text=True,
                             timeout=60)
        assert out.returncode == 0, out.stderr
        args = out.stdout.split()
        assert args[:4] == ["-i", "zenoh", "-c", "can0"]
        assert f"zenoh_endpoint={ep}" in args
        # the password never appears on the command line
        pw = load_credentials(run_dir / "zenoh" / "operator.json").password
        assert pw not in out.stdout

        # without credentials: refused, a clear error, no frames
        anon = subprocess.run([sys.executable, "-m", "can.logger", "-i", "zenoh", "-c", "can0",
                               "--bus-kwargs", f"zenoh_endpoint={ep}"],
                              capture_output=True, text=True, timeout=120,
                              env=dict(os.environ, PYTHONUNBUFFERED="1"))
        assert anon.returncode != 0
        assert "Unable to connect" in anon.stderr + anon.stdout

        # with them: frames (the simulator and FSW talk on can0 every tick)
        log = subprocess.Popen([sys.executable, "-m", "can.logger", *args],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               env=dict(os.environ, PYTHONUNBUFFERED="1"))
        frames = 0
        timer = WallTimer()
        try:
            assert log.stdout is not None
            for line in log.stdout:
                if re.search(r"ID:\s*[0-9a-fA-F]+", line):
                    frames += 1
                if frames >= 50 or timer.elapsed_s() > 120:
                    break
        finally:
            log.terminate()
            log.wait(timeout=30)
        assert frames >= 50
    finally:
        sup.send_signal(signal.SIGINT)
        hung = False
        try:
            sup.wait(timeout=120)
        except subprocess.TimeoutExpired:
            hung = True
        finally:
            if sup.poll() is None:
                os.killpg(sup.pid, signal.SIGKILL)
                sup.wait()
        reader.join(timeout=10)
    # a hang at the stop says where the supervisor was (its last lines)
    assert not hung, "up did not stop within 120 s of SIGINT:\n" + "".join(lines[-40:])
    assert sup.returncode == 130, "".join(lines[-30:])


# ---------------------------------------------------------------- CAN replay
def test_replayed_can_sample_is_not_taken_as_fresh() -> None:
    """A sample captured off ``vleo/can/can0`` and published again (payload and sample
    number as captured) is dropped and counted by the receiving bus; so is one without a
    number; the sender's next real frame still arrives."""
    import can

    from drivers.can.zenoh_bus import ZenohCanBus

    ep = loopback_endpoint(free_tcp_port())
    router = open_session(ZenohSettings("router", (), (ep,)))
    captured: list[tuple[bytes, bytes | None]] = []
    got_one = threading.Event()

    def capture(sample: zenoh.Sample) -> None:
        att = sample.attachment
        captured.append((bytes(sample.payload), bytes(att) if att is not None else None))
        got_one.set()

    cap = router.declare_subscriber("vleo/can/can0", capture)
    tx = ZenohCanBus("can0", zenoh_endpoint=ep)
    rx = ZenohCanBus("can0", zenoh_endpoint=ep)
    attacker = open_session(ZenohSettings("client", (ep,)))
    try:
        msg = can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False)
        for _ in range(100):  # until the subscription is in place
            tx.send(msg)
            if got_one.wait(0.05):
                break
        first = rx.recv(timeout=10.0)
        assert first is not None and bytes(first.data) == b"\x01\x02"
        while rx.recv(timeout=0.2) is not None:  # the warm-up copies
            pass
        payload, att = captured[0]
        assert att is not None and len(att) == 8
        attacker.put("vleo/can/can0", payload, attachment=att)  # replay, number as captured
        attacker.put("vleo/can/can0", payload)  # no number at all
        timer = WallTimer()
        while rx.replayed < 2 and timer.elapsed_s() < 20:
            assert rx.recv(timeout=0.05) is None  # nothing of the attacker's gets through
        assert rx.replayed == 2 and rx.rejected == 2
        tx.send(can.Message(arbitration_id=0x124, data=b"\x09", is_extended_id=False))
        fresh = rx.recv(timeout=10.0)
        assert fresh is not None and fresh.arbitration_id == 0x124
    finally:
        cap.undeclare()
        tx.shutdown()
        rx.shutdown()
        attacker.close()
        from vleo_hil.zenoh_session import close_shared

        close_shared()
        router.close()


def test_creds_command_refuses_a_missing_or_unsafe_file(tmp_path: Path) -> None:
    out = subprocess.run(_vleo("creds", str(tmp_path)), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and "cannot read the credentials" in out.stderr
    d = make_run_credentials(tmp_path, "tcp/127.0.0.1:9")
    (d / "operator.json").chmod(0o640)
    out = subprocess.run(_vleo("creds", str(tmp_path)), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and "group/others" in out.stderr and out.stdout == ""
