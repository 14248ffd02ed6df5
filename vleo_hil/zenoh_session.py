"""Zenoh sessions confined to this machine.

Every Zenoh session of vleo-hil is opened here, so the rules hold everywhere:
multicast scouting off, gossip off, and only explicit ``tcp/127.0.0.1:PORT``
endpoints (or another loopback / explicitly configured address).

Topology used by ``vleo-hil up``: the supervisor opens a *router* listening on
a free loopback port picked for the run; the simulator, the flight software and
the ground station connect to it as *clients*. A process started alone
(``vleo-hil sim``) listens itself when told ``--zenoh-listen``.
"""

from __future__ import annotations

import atexit
import json
import socket
import threading
from dataclasses import dataclass, replace
from typing import Literal

import zenoh

ZenohMode = Literal["router", "peer", "client"]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass(frozen=True, slots=True)
class ZenohSettings:
    """How a process joins the run's Zenoh network.

    Defaults: one machine, no authentication (everything on loopback). For a
    multi-host set-up (docs/security.md):

    * ``user`` / ``password``: this session's credentials (Zenoh ``usrpwd``);
    * ``auth_dictionary_file``: on a router, a file of ``user:password`` lines; a
      peer whose credentials are not in it is refused;
    * ``tls_root_ca``: CA certificate (PEM) that signs the router's certificate;
      with it, ``tls/HOST:PORT`` endpoints verify the other side;
    * ``tls_cert`` / ``tls_key``: this side's certificate and key (PEM); a router
      listening on ``tls/...`` needs them, a client needs them only with
      ``tls_mutual`` (the router then also checks the client's certificate).
    """

    mode: ZenohMode = "client"
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ()
    user: str | None = None
    password: str | None = None
    auth_dictionary_file: str | None = None
    tls_root_ca: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None
    tls_mutual: bool = False

    def with_endpoint(self, endpoint: str, *, listen: bool) -> ZenohSettings:
        if listen:
            return replace(self, mode="router", connect=(), listen=(endpoint,))
        return replace(self, mode="client", connect=(endpoint,), listen=())


def free_tcp_port() -> int:
    """A currently free TCP port on 127.0.0.1 (the kernel picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback_endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def make_config(settings: ZenohSettings) -> zenoh.Config:
    """A Zenoh config with scouting off and only the given endpoints."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(settings.mode))
    cfg.insert_json5("connect/endpoints", json.dumps(list(settings.connect)))
    cfg.insert_json5("listen/endpoints", json.dumps(list(settings.listen)))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    # A client keeps retrying its router instead of failing at once: the
    # supervisor may still be binding when a child starts.
    cfg.insert_json5("connect/timeout_ms", "10000")
    cfg.insert_json5("connect/exit_on_failure", "true")
    # No admin space, no REST plugin, no timestamps we do not use.
    cfg.insert_json5("adminspace/enabled", "false")
    usrpwd: dict[str, str] = {}
    if settings.user is not None and settings.password is not None:
        usrpwd.update(user=settings.user, password=settings.password)
    if settings.auth_dictionary_file is not None:
        usrpwd["dictionary_file"] = settings.auth_dictionary_file
    if usrpwd:
        cfg.insert_json5("transport/auth/usrpwd", json.dumps(usrpwd))
    tls: dict[str, object] = {}
    if settings.tls_root_ca is not None:
        tls["root_ca_certificate"] = settings.tls_root_ca
    if settings.tls_cert is not None and settings.tls_key is not None:
        side = "listen" if settings.listen else "connect"
        tls[f"{side}_certificate"] = settings.tls_cert
        tls[f"{side}_private_key"] = settings.tls_key
    if settings.tls_mutual:
        tls["enable_mtls"] = True
    if tls:
        cfg.insert_json5("transport/link/tls", json.dumps(tls))
    return cfg


_LOCK = threading.Lock()
_SHARED: dict[ZenohSettings, zenoh.Session] = {}


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open a new Zenoh session (the caller closes it)."""
    return zenoh.open(make_config(settings))


def shared_session(settings: ZenohSettings) -> zenoh.Session:
    """One session per process and settings, shared by buses, clock and telemetry.

    Sharing matters beyond cost: messages sent through one session to one
    router keep their order across keys (same priority, reliable), which the
    lockstep protocol relies on.
    """
    with _LOCK:
        s = _SHARED.get(settings)
        if s is None or s.is_closed():
            s = open_session(settings)
            _SHARED[settings] = s
        return s


def close_shared() -> None:
    """Close every shared session (at process exit)."""
    with _LOCK:
        for s in _SHARED.values():
            if not s.is_closed():
                s.close()
        _SHARED.clear()


# Zenoh's background threads must be stopped before the interpreter finalises,
# or the process can hang at exit.
atexit.register(close_shared)
