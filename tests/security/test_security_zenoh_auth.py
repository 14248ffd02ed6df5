"""Zenoh authentication for multi-host set-ups (docs/security.md).

usrpwd: a router with a ``user:password`` dictionary file admits a client whose
credentials are in it (a message goes through, both ways of the handshake), and
refuses a wrong password, an unknown user and a client without credentials.
TLS: a router with a certificate signed by a test CA admits a client that trusts
the CA and refuses one that trusts another CA. The certificates are made here with
the ``openssl`` command (skipped where it is missing).
"""

from __future__ import annotations

import shutil
import subprocess
import threading
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest
import zenoh

from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, make_config, open_session


def _client(settings: ZenohSettings, timeout_ms: int = 1000) -> zenoh.Session:
    """A client session; a refused one fails after ``timeout_ms`` (the admitted ones get
    a long timeout so a loaded machine does not turn a slow handshake into a refusal)."""
    cfg = make_config(settings)
    cfg.insert_json5("connect/timeout_ms", str(timeout_ms))
    return zenoh.open(cfg)


def _round_trip(router: zenoh.Session, client: zenoh.Session, key: str) -> bytes:
    """The client publishes until the router's subscriber hears it (no sleep)."""
    got: list[bytes] = []
    heard = threading.Event()

    def on(sample: zenoh.Sample) -> None:
        got.append(bytes(sample.payload))
        heard.set()

    sub = router.declare_subscriber(key, on)
    try:
        for _ in range(200):
            client.put(key, b"hello")
            if heard.wait(0.05):
                break
    finally:
        sub.undeclare()
    assert got, "no message through the authenticated session"
    return got[0]


@pytest.fixture
def usrpwd_router(tmp_path: Path) -> Iterator[tuple[zenoh.Session, str]]:
    creds = tmp_path / "zenoh_users.txt"
    creds.write_text("fsw:obc-secret\nground:gs-secret\n")
    creds.chmod(0o600)
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_session(ZenohSettings("router", (), (ep,), auth_dictionary_file=str(creds)))
    yield router, ep
    router.close()


def test_usrpwd_client_with_right_password_is_admitted(
        usrpwd_router: tuple[zenoh.Session, str]) -> None:
    router, ep = usrpwd_router
    client = _client(ZenohSettings("client", (ep,), user="fsw", password="obc-secret"), 20_000)
    try:
        assert _round_trip(router, client, "vleo/test/auth") == b"hello"
    finally:
        client.close()


@pytest.mark.parametrize(("user", "password"), [
    ("fsw", "wrong"), ("mallory", "obc-secret"), ("ground", "obc-secret"), (None, None),
])
def test_usrpwd_refuses_wrong_credentials(usrpwd_router: tuple[zenoh.Session, str],
                                          user: str | None, password: str | None) -> None:
    _, ep = usrpwd_router
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        _client(ZenohSettings("client", (ep,), user=user, password=password))


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def _make_ca(d: Path, name: str) -> None:
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2",
             "-subj", f"/CN={name}", "-keyout", f"{name}.key", "-out", f"{name}.pem", cwd=d)


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if shutil.which("openssl") is None:
        pytest.skip("no openssl command to make test certificates")
    d = tmp_path_factory.mktemp("pki")
    _make_ca(d, "ca")
    _make_ca(d, "other_ca")
    (d / "san.cnf").write_text("subjectAltName = DNS:localhost, IP:127.0.0.1\n")
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=localhost",
             "-keyout", "router.key", "-out", "router.csr", cwd=d)
    _openssl("x509", "-req", "-in", "router.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
             "-CAcreateserial", "-days", "2", "-extfile", "san.cnf", "-out", "router.pem",
             cwd=d)
    return d


def test_tls_router_admits_a_client_trusting_its_ca_only(pki: Path) -> None:
    ep = f"tls/localhost:{free_tcp_port()}"
    router = open_session(ZenohSettings("router", (), (ep,), tls_root_ca=str(pki / "ca.pem"),
                                        tls_cert=str(pki / "router.pem"),
                                        tls_key=str(pki / "router.key")))
    try:
        good = ZenohSettings("client", (ep,), tls_root_ca=str(pki / "ca.pem"))
        client = _client(good, 20_000)
        try:
            assert _round_trip(router, client, "vleo/test/tls") == b"hello"
        finally:
            client.close()
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            _client(replace(good, tls_root_ca=str(pki / "other_ca.pem")))
    finally:
        router.close()
