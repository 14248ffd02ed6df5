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
from dataclasses import dataclass
from typing import Literal

import zenoh

ZenohMode = Literal["router", "peer", "client"]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass(frozen=True, slots=True)
class ZenohSettings:
    """How a process joins the run's Zenoh network."""

    mode: ZenohMode = "client"
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ()
    user: str | None = None
    password: str | None = None

    def with_endpoint(self, endpoint: str, *, listen: bool) -> ZenohSettings:
        if listen:
            return ZenohSettings("router", (), (endpoint,), self.user, self.password)
        return ZenohSettings("client", (endpoint,), (), self.user, self.password)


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
    if settings.user is not None and settings.password is not None:
        cfg.insert_json5(
            "transport/auth/usrpwd",
            json.dumps({"user": settings.user, "password": settings.password}),
        )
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
