"""Zenoh sessions confined to this machine.

Every Zenoh session of vleo-hil is opened here, so the rules hold everywhere:
multicast scouting off, gossip off, and only explicit ``tcp/127.0.0.1:PORT``
endpoints (or another loopback / explicitly configured address).

Topology used by ``vleo-hil up``: the supervisor opens a *router* listening on
a free loopback port picked for the run; the simulator, the flight software and
the ground station connect to it as *clients*. A process started alone
(``vleo-hil sim``) listens itself when told ``--zenoh-listen``.

Authentication (docs/security.md, "Zenoh"): ``vleo-hil up`` makes per-run
credentials (:func:`make_run_credentials`) in ``RUN_DIR/zenoh/`` (0700, files
0600): one ``user:password`` dictionary for its router and one JSON file per
identity (``sim``, ``fsw``, ``ground``, ``operator``). The router refuses a
session without valid credentials and applies per-key ACLs (:func:`run_acl`).
A child gets its file with ``--zenoh-credentials FILE`` (or the environment
variable ``VLEO_ZENOH_CREDENTIALS``); every session the process opens then
authenticates with it. Another program (an OBC prototype, a script) joins with::

    from vleo_hil.zenoh_session import ZenohSettings, load_credentials, open_session
    creds = load_credentials("runs/latest/zenoh/operator.json")
    session = open_session(ZenohSettings("client", (creds.endpoint,)), credentials=creds)
"""

from __future__ import annotations

import atexit
import json
import math
import os
import secrets
import socket
import stat
import threading
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import zenoh

ZenohMode = Literal["router", "peer", "client"]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
CREDENTIALS_ENV = "VLEO_ZENOH_CREDENTIALS"
#: the identities of one run: its three processes and the operator's own tools
#: (``can.logger``, ``vleo-hil fault``)
RUN_IDENTITIES = ("sim", "fsw", "ground", "operator")
CREDENTIALS_DIR = "zenoh"


class CredentialsError(ValueError):
    """A Zenoh credentials file is missing, unsafe or malformed."""


@dataclass(frozen=True, slots=True)
class ZenohCredentials:
    """One identity's ``usrpwd`` credentials and the router they are for."""

    user: str
    password: str
    endpoint: str | None = None

    def __repr__(self) -> str:  # never print the password
        return f"ZenohCredentials(user={self.user!r}, endpoint={self.endpoint!r})"


def check_private(path: Path) -> os.stat_result:
    """The file is ours and nobody else can read or write it (fail closed)."""
    try:
        st = path.stat()
    except OSError as exc:
        raise CredentialsError(f"{path}: cannot read the credentials: {exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise CredentialsError(f"{path}: not a regular file")
    if st.st_uid != os.getuid():
        raise CredentialsError(f"{path}: owned by uid {st.st_uid}, not by us")
    if st.st_mode & 0o077:
        raise CredentialsError(f"{path}: readable or writable by group/others "
                               f"(mode {stat.S_IMODE(st.st_mode):o}; chmod 600)")
    return st


def load_credentials(path: str | os.PathLike[str]) -> ZenohCredentials:
    """Read a credentials file written by :func:`make_run_credentials` (JSON with
    ``user``, ``password`` and ``endpoint``); it must be ours and mode 0600."""
    p = Path(path)
    check_private(p)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CredentialsError(f"{p}: not a credentials file: {exc}") from None
    if not isinstance(doc, dict):
        raise CredentialsError(f"{p}: not a credentials file (expected a JSON object)")
    user, password, endpoint = doc.get("user"), doc.get("password"), doc.get("endpoint")
    if not isinstance(user, str) or not user or not isinstance(password, str) or not password:
        raise CredentialsError(f"{p}: user and password must be non-empty strings")
    if endpoint is not None and not isinstance(endpoint, str):
        raise CredentialsError(f"{p}: endpoint must be a string")
    return ZenohCredentials(user, password, endpoint)


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)


def make_run_credentials(run_dir: Path, endpoint: str) -> Path:
    """Fresh per-run credentials in ``run_dir/zenoh`` (0700): ``users.txt`` (the
    router's dictionary) and ``<identity>.json`` per :data:`RUN_IDENTITIES`, all
    0600 and created exclusively. A directory left by an earlier run of ours is
    replaced; one that is not ours (or not a directory) stops the run."""
    import shutil

    d = run_dir / CREDENTIALS_DIR
    if d.is_symlink() or (d.exists() and not d.is_dir()):
        raise CredentialsError(f"{d}: exists and is not a directory")
    if d.exists():
        st = d.stat()
        if st.st_uid != os.getuid():
            raise CredentialsError(f"{d}: owned by uid {st.st_uid}, not by us")
        shutil.rmtree(d)
    d.mkdir(mode=0o700)
    os.chmod(d, 0o700)  # mkdir's mode is masked by the umask
    users = []
    for ident in RUN_IDENTITIES:
        pw = secrets.token_urlsafe(24)
        users.append(f"{ident}:{pw}\n")
        _write_private(d / f"{ident}.json",
                       json.dumps({"user": ident, "password": pw, "endpoint": endpoint}))
    _write_private(d / "users.txt", "".join(users))
    return d


_DEFAULT_CREDS: list[ZenohCredentials | None] = [None]


def set_process_credentials(creds: ZenohCredentials | None) -> None:
    """Every session this process opens without credentials of its own uses these
    (a child of ``vleo-hil up`` gets them with ``--zenoh-credentials``)."""
    _DEFAULT_CREDS[0] = creds


def process_credentials() -> ZenohCredentials | None:
    """The process's credentials: :func:`set_process_credentials`, else the file
    named by ``$VLEO_ZENOH_CREDENTIALS``, else none (anonymous)."""
    if _DEFAULT_CREDS[0] is None and os.environ.get(CREDENTIALS_ENV):
        _DEFAULT_CREDS[0] = load_credentials(os.environ[CREDENTIALS_ENV])
    return _DEFAULT_CREDS[0]


#: who may publish what on a run's router (everything else is open to every
#: authenticated identity): truth, status, device monitor, lockstep ticks, real-time
#: time edges and time answers come only from the simulator, lockstep acks and hellos,
#: time requests and the FSW's events (icd.events.EVENT_KEY) only from the FSW, fault
#: requests only from the ground (console) and the operator, CAN and device links
#: only from the simulator and the FSW.
_PUBLISHERS: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = (
    (("vleo/sim/truth/**", "vleo/sim/status", "vleo/sim/dev/**", "vleo/sim/fault/ack",
      "vleo/clock/tick", "vleo/sim/time", "vleo/sim/time/sync"), ("sim",)),
    (("vleo/clock/ack", "vleo/clock/hello", "vleo/clock/sync", "vleo/fsw/event"), ("fsw",)),
    (("vleo/sim/fault/inject",), ("ground", "operator")),
    (("vleo/can/**", "vleo/link/**"), ("sim", "fsw")),
)


def run_acl() -> dict[str, Any]:
    """Zenoh ``access_control`` for a run's router (see :data:`_PUBLISHERS`)."""
    rules, subjects, policies = [], [], []
    for ident in RUN_IDENTITIES:
        subjects.append({"id": ident, "usernames": [ident]})
    for i, (keys, owners) in enumerate(_PUBLISHERS):
        others = [x for x in RUN_IDENTITIES if x not in owners]
        rid = f"only-{'-'.join(owners)}-{i}"
        rules.append({"id": rid, "permission": "deny", "flows": ["ingress"],
                      "messages": ["put", "delete"], "key_exprs": list(keys)})
        policies.append({"rules": [rid], "subjects": others})
    return {"enabled": True, "default_permission": "allow", "rules": rules,
            "subjects": subjects, "policies": policies}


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
    #: ``access_control`` for a router (:func:`run_acl`), as Zenoh's JSON
    acl_json: str | None = None
    #: how long a client keeps trying to reach its router before it gives up
    connect_timeout_s: float = 10.0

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
    # supervisor may still be binding when a child starts, and an OBC may boot
    # long before the simulator does.
    if not (math.isfinite(settings.connect_timeout_s) and settings.connect_timeout_s > 0):
        raise ValueError(f"connect_timeout_s must be a positive number of seconds, "
                         f"not {settings.connect_timeout_s!r}")
    cfg.insert_json5("connect/timeout_ms", str(round(settings.connect_timeout_s * 1000)))
    cfg.insert_json5("connect/exit_on_failure", "true")
    # No admin space, no REST plugin, no timestamps we do not use.
    cfg.insert_json5("adminspace/enabled", "false")
    usrpwd: dict[str, str] = {}
    if settings.user is not None and settings.password is not None:
        usrpwd.update(user=settings.user, password=settings.password)
    elif settings.auth_dictionary_file is None and (pc := process_credentials()) is not None:
        usrpwd.update(user=pc.user, password=pc.password)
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
    if settings.acl_json is not None:
        cfg.insert_json5("access_control", settings.acl_json)
    return cfg


_LOCK = threading.Lock()
_SHARED: dict[ZenohSettings, zenoh.Session] = {}


def with_credentials(settings: ZenohSettings,
                     credentials: ZenohCredentials | None) -> ZenohSettings:
    if credentials is None:
        return settings
    return replace(settings, user=credentials.user, password=credentials.password)


def open_session(settings: ZenohSettings,
                 credentials: ZenohCredentials | None = None) -> zenoh.Session:
    """Open a new Zenoh session (the caller closes it).

    ``credentials`` (:func:`load_credentials`) authenticate it to a run's router;
    without them the process's credentials apply (:func:`process_credentials`),
    and without those the session is anonymous, which a ``vleo-hil up`` router
    refuses (``zenoh.ZError``)."""
    return zenoh.open(make_config(with_credentials(settings, credentials)))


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
