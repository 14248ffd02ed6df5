"""Operator console: an HTTP server (standard library) with server-sent events.

Sign-in: the ground prints ``http://host:port/?token=...``; opening it (or
posting the token to ``/login``) sets an HttpOnly session cookie. Every
``/api`` call needs the cookie or ``Authorization: Bearer <token>``.
Sessions expire after ``session_s`` of wall time (ground.wallclock).

Endpoints: ``/`` console page, ``/static/*`` assets shipped in ground/static,
``/api/dict`` the telemetry dictionary, ``/api/stream`` SSE at 10 Hz (or
``rate_hz``), ``POST /api/alarm/ack``, ``POST /api/command``, ``POST /api/param`` (PARAM_SET),
``POST /api/param/refresh`` (PARAM_REQUEST_LIST),
``/api/export?fmt=csv|parquet|tlog&t0_ns=&t1_ns=``, ``/api/history?channel=``.

Cross-origin defence: every POST must carry ``Content-Type:
application/json``, a ``Content-Length`` of at most :data:`MAX_BODY` (else 400 /
411 / 413 at once), no foreign ``Origin`` or ``Sec-Fetch-Site``, a ``Host`` that
names the console, and, when signed in by cookie, the session's CSRF token in
``X-CSRF-Token`` (``GET /api/session`` gives it to the page). Bodies are checked
against a strict schema (:func:`check_body`: known keys, exact types; a
``"confirmed": 1`` is refused) before anything is recorded. Sockets time out
after :data:`READ_TIMEOUT_S`, so a half-sent request holds no thread.

Engineering page (testbed only, :mod:`ground.engineering`): ``/engineering``,
``/api/faults/kinds``, ``/api/faults`` (active faults), ``POST /api/faults/inject``
``{kind, target, duration_s, params, fault_id}`` and ``POST /api/faults/clear``
``{fault_id}`` (null: all).
"""

from __future__ import annotations

import hmac
import json
import math
import mimetypes
import secrets
import tempfile
import threading
from http import HTTPStatus
from http.cookies import SimpleCookie
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlparse

from ground import wallclock
from ground.engineering import FaultDesk, FaultDeskError
from ground.station import CommandRejectedError, GroundStation
from icd import teledict as td

STATIC_DIR = Path(__file__).with_name("static")
_COOKIE = "vleo_session"
CSRF_HEADER = "X-CSRF-Token"
MAX_BODY = 65536  # bytes of a request body
READ_TIMEOUT_S = 10.0  # a client that sends nothing for this long is dropped


class BodyError(ValueError):
    """A request body that is refused; ``code`` is the HTTP status to answer."""

    def __init__(self, code: int, text: str) -> None:
        super().__init__(text)
        self.code = code


_NUM = "number"  # int or float, never bool
_STR = "string"
_BOOL = "boolean"
_OBJ = "object"
_NUMS = "numbers"  # object of name -> number, or list of numbers
_STR_OR_NULL = "string or null"
_NUM_OR_NULL = "number or null"

#: POST bodies: path -> {key: (kind, required)}. Unknown keys are refused too: a typo
#: (``"confirm": true``) must not pass as a command without its field.
SCHEMAS: dict[str, dict[str, tuple[str, bool]]] = {
    "/login": {"token": (_STR, True)},
    "/api/alarm/ack": {"channel": (_STR, True)},
    "/api/param/refresh": {},
    "/api/param": {"name": (_STR, True), "value": (_NUM, True)},
    "/api/command": {"name": (_STR, True), "params": (_NUMS, False),
                     "confirmed": (_BOOL, False)},
    "/api/faults/inject": {"kind": (_STR, True), "target": (_STR, True),
                           "duration_s": (_NUM_OR_NULL, False), "params": (_OBJ, False),
                           "fault_id": (_STR_OR_NULL, False)},
    "/api/faults/clear": {"fault_id": (_STR_OR_NULL, False)},
}


def _is_num(v: Any) -> bool:
    """A finite JSON number that fits a double (json also reads NaN, Infinity, 1e999
    and integers of any length)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _kind_ok(kind: str, v: Any) -> bool:
    if kind == _NUM:
        return _is_num(v)
    if kind == _STR:
        return isinstance(v, str)
    if kind == _BOOL:
        return isinstance(v, bool)
    if kind == _OBJ:
        return isinstance(v, dict)
    if kind == _STR_OR_NULL:
        return v is None or isinstance(v, str)
    if kind == _NUM_OR_NULL:
        return v is None or _is_num(v)
    if kind == _NUMS:
        vals = list(v.values()) if isinstance(v, dict) else v if isinstance(v, list) else None
        return vals is not None and len(vals) <= 7 and all(_is_num(x) for x in vals) and (
            not isinstance(v, dict) or all(isinstance(k, str) for k in v))
    raise AssertionError(kind)


def parse_body(raw: bytes) -> dict[str, Any]:
    """The JSON object of a request body (BodyError 400 otherwise)."""
    try:
        obj = json.loads(raw)
    except (ValueError, RecursionError) as exc:  # UnicodeDecodeError is a ValueError
        raise BodyError(HTTPStatus.BAD_REQUEST, f"body is not JSON: {exc}"[:200]) from None
    if not isinstance(obj, dict):
        raise BodyError(HTTPStatus.BAD_REQUEST, "body must be a JSON object")
    return obj


def check_body(path: str, obj: dict[str, Any]) -> dict[str, Any]:
    """Check a parsed body against :data:`SCHEMAS` (BodyError 422 naming the key)."""
    schema = SCHEMAS.get(path)
    if schema is None:
        raise BodyError(HTTPStatus.NOT_FOUND, "not found")
    unknown = sorted(set(obj) - set(schema))
    if unknown:
        raise BodyError(HTTPStatus.UNPROCESSABLE_ENTITY, f"unknown key(s) {unknown}")
    for key, (kind, required) in schema.items():
        if key not in obj:
            if required:
                raise BodyError(HTTPStatus.UNPROCESSABLE_ENTITY, f"{key}: missing")
            continue
        if not _kind_ok(kind, obj[key]):
            raise BodyError(HTTPStatus.UNPROCESSABLE_ENTITY,
                            f"{key}: must be a {kind}, got {type(obj[key]).__name__}")
    return obj


class ConsoleServer:
    """The console HTTP server bound to ``addr`` (port 0 = a free port)."""

    def __init__(self, station: GroundStation, addr: tuple[str, int],
                 token: str | None = None, rate_hz: float = 10.0,
                 session_s: float = 12 * 3600.0,
                 stop: threading.Event | None = None,
                 faults: FaultDesk | None = None,
                 read_timeout_s: float = READ_TIMEOUT_S) -> None:
        self.station = station
        self.read_timeout_s = read_timeout_s
        self.faults = faults or FaultDesk(None)
        self.token = token or secrets.token_urlsafe(24)
        self.rate_hz = rate_hz
        self.session_s = session_s
        self.stop = stop or threading.Event()
        self._sessions: dict[str, tuple[float, str]] = {}  # sid -> (expiry, CSRF token)
        self._lock = threading.Lock()
        handler = _make_handler(self)
        self.httpd = ThreadingHTTPServer(addr, handler)
        self.httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """Sign-in URL with the token."""
        host, port = self.httpd.server_address[:2]
        h = host.decode() if isinstance(host, bytes) else str(host)
        return f"http://{h}:{port}/?token={self.token}"

    def start(self) -> None:
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="console",
                                        kwargs={"poll_interval": 0.1}, daemon=True)
        self._thread.start()

    def shutdown(self) -> None:
        """Stop serving and close the socket."""
        self.stop.set()
        self.httpd.shutdown()
        self.httpd.server_close()
        self.faults.close()

    # -- sessions
    def new_session(self) -> str:
        sid = secrets.token_urlsafe(24)
        with self._lock:
            self._sessions[sid] = (wallclock.monotonic_s() + self.session_s,
                                   secrets.token_urlsafe(24))
        return sid

    def valid_session(self, sid: str | None) -> bool:
        return self.csrf_of(sid) is not None

    def csrf_of(self, sid: str | None) -> str | None:
        """The CSRF token of a live session (None: no such session)."""
        if not sid:
            return None
        with self._lock:
            ent = self._sessions.get(sid)
            if ent is None:
                return None
            if wallclock.monotonic_s() > ent[0]:
                del self._sessions[sid]
                return None
            return ent[1]

    @property
    def port(self) -> int:
        return int(self.httpd.server_address[1])

    def own_origins(self) -> set[str]:
        """The origins the console is served from (what a same-origin page sends)."""
        return {f"http://127.0.0.1:{self.port}", f"http://localhost:{self.port}",
                f"http://[::1]:{self.port}"}

    def check_token(self, tok: str | None) -> bool:
        return bool(tok) and hmac.compare_digest(str(tok).encode(), self.token.encode())


def _make_handler(srv: ConsoleServer) -> type[BaseHTTPRequestHandler]:
    st = srv.station

    class Handler(BaseHTTPRequestHandler):
        server_version = "vleo-hil-ground/0.1"
        protocol_version = "HTTP/1.1"
        timeout = srv.read_timeout_s  # socket timeout: no thread held by a silent client

        def log_message(self, format: str, *args: Any) -> None:
            return  # quiet; the archive holds operator actions

        # -- helpers
        def _session(self) -> str | None:
            c = SimpleCookie(self.headers.get("Cookie", ""))
            return c[_COOKIE].value if _COOKIE in c else None

        def _bearer(self) -> bool:
            auth = self.headers.get("Authorization", "")
            return auth.startswith("Bearer ") and srv.check_token(auth[7:])

        def _authed(self) -> bool:
            return self._bearer() or srv.valid_session(self._session())

        def _cross_origin(self) -> str | None:
            """Why a state-changing request looks cross-origin (None: it does not)."""
            hosts = self.headers.get_all("Host") or []
            host = hosts[0] if len(hosts) == 1 else ""
            if f"http://{host}" not in srv.own_origins():
                return f"Host {host!r} is not this console"  # DNS rebinding
            origin = self.headers.get("Origin")
            if origin is not None and origin not in srv.own_origins():
                return f"Origin {origin!r} is not this console"
            site = self.headers.get("Sec-Fetch-Site")
            if site is not None and site not in ("same-origin", "none"):
                return f"Sec-Fetch-Site {site!r}"
            return None

        def _csrf_ok(self) -> bool:
            if self._bearer():
                return True  # a script's header, not an ambient browser credential
            want = srv.csrf_of(self._session())
            got = self.headers.get(CSRF_HEADER, "")
            return want is not None and hmac.compare_digest(got.encode(), want.encode())

        def _refuse(self, code: int, text: str) -> None:
            self.close_connection = True  # the body (if any) was not read
            self._send(code, json.dumps({"error": text}).encode(), "application/json",
                       {"Connection": "close"})

        def _send(self, code: int, body: bytes, ctype: str,
                  headers: dict[str, str] | None = None) -> None:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(body)

        def _json(self, code: int, obj: Any) -> None:
            self._send(code, json.dumps(obj).encode(), "application/json")

        def _body(self, path: str) -> dict[str, Any]:
            """The checked JSON body of a POST (BodyError: answer with its code)."""
            ctype = self.headers.get("Content-Type", "").split(";")[0].strip().lower()
            if ctype != "application/json":
                raise BodyError(HTTPStatus.UNSUPPORTED_MEDIA_TYPE,
                                "Content-Type must be application/json")
            if self.headers.get("Transfer-Encoding"):
                raise BodyError(HTTPStatus.BAD_REQUEST, "Transfer-Encoding not supported")
            cl = self.headers.get_all("Content-Length") or []
            if len(cl) != 1:
                raise BodyError(HTTPStatus.LENGTH_REQUIRED,
                                "exactly one Content-Length is required")
            text = cl[0].strip()
            if not text.isdigit() or not text.isascii() or len(text) > 12:
                raise BodyError(HTTPStatus.BAD_REQUEST, f"bad Content-Length {text[:20]!r}")
            n = int(text)
            if n > MAX_BODY:
                raise BodyError(HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                                f"body of {n} bytes (at most {MAX_BODY})")
            try:
                raw = self.rfile.read(n) if n else b""
            except TimeoutError:
                raise BodyError(HTTPStatus.REQUEST_TIMEOUT, "body not sent in time") from None
            if len(raw) != n:
                raise BodyError(HTTPStatus.BAD_REQUEST, "body shorter than Content-Length")
            return check_body(path, parse_body(raw or b"{}"))

        def _login_redirect(self, location: str = "/") -> None:
            sid = srv.new_session()
            self._send(HTTPStatus.SEE_OTHER, b"", "text/plain", {
                "Location": location,
                "Set-Cookie": f"{_COOKIE}={sid}; HttpOnly; SameSite=Strict; Path=/"})

        # -- GET
        def do_GET(self) -> None:
            u = urlparse(self.path)
            q = parse_qs(u.query)
            if u.path == "/":
                if "token" in q:
                    if srv.check_token(q["token"][0]):
                        return self._login_redirect()
                    return self._page("login.html", HTTPStatus.UNAUTHORIZED)
                return self._page("index.html" if self._authed() else "login.html")
            if u.path == "/engineering":
                if "token" in q:  # the same sign-in as "/", back to this page
                    if srv.check_token(q["token"][0]):
                        return self._login_redirect("/engineering")
                    return self._page("login.html", HTTPStatus.UNAUTHORIZED)
                return self._page("engineering.html" if self._authed() else "login.html")
            if u.path.startswith("/static/"):
                return self._static(u.path[len("/static/"):])
            if not u.path.startswith("/api/"):
                return self._json(HTTPStatus.NOT_FOUND, {"error": "not found"})
            if not self._authed():
                return self._json(HTTPStatus.UNAUTHORIZED, {"error": "sign in with the token"})
            if u.path == "/api/session":
                # read by the console's own pages (a cross-origin page cannot read it)
                return self._json(200, {"csrf": srv.csrf_of(self._session()),
                                        "header": CSRF_HEADER})
            if u.path == "/api/dict":
                return self._json(200, td.as_json())
            if u.path == "/api/stream":
                return self._stream()
            if u.path == "/api/snapshot":
                return self._json(200, st.snapshot(0, 0, 0))
            if u.path == "/api/export":
                return self._export(q)
            if u.path == "/api/history":
                return self._history(q)
            if u.path == "/api/faults/kinds":
                return self._json(200, {"enabled": srv.faults.enabled,
                                        "kinds": srv.faults.kinds()})
            if u.path == "/api/faults":
                return self._fault_request({"op": "list"})
            return self._json(HTTPStatus.NOT_FOUND, {"error": "not found"})

        def _fault_request(self, req: dict[str, Any]) -> None:
            try:
                ans = srv.faults.request(req)
            except FaultDeskError as exc:
                return self._json(HTTPStatus.CONFLICT, {"ok": False, "error": str(exc)})
            self._json(200 if ans.get("ok") else HTTPStatus.UNPROCESSABLE_ENTITY, ans)

        def _page(self, name: str, code: int = 200) -> None:
            self._send(code, (STATIC_DIR / name).read_bytes(), "text/html; charset=utf-8")

        def _static(self, rel: str) -> None:
            p = (STATIC_DIR / rel).resolve()
            if STATIC_DIR.resolve() not in p.parents or not p.is_file():
                return self._json(HTTPStatus.NOT_FOUND, {"error": "not found"})
            ctype = mimetypes.guess_type(p.name)[0] or "application/octet-stream"
            self._send(200, p.read_bytes(), ctype)

        def _stream(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.send_header("Connection", "close")
            self.end_headers()
            sc = ec = tc = 0
            period = 1.0 / srv.rate_hz
            nxt = wallclock.monotonic_s()
            try:
                while not srv.stop.is_set():
                    snap = st.snapshot(sc, ec, tc)
                    sc = snap["sample_cursor"]
                    if snap["events"]:
                        ec = snap["events"][-1]["i"]
                    if snap["track"]:
                        tc = snap["track"][-1][0]
                    data = json.dumps(snap, separators=(",", ":"))
                    self.wfile.write(f"data: {data}\n\n".encode())
                    self.wfile.flush()
                    nxt += period
                    delay = nxt - wallclock.monotonic_s()
                    if delay < -1.0:
                        nxt = wallclock.monotonic_s()
                    srv.stop.wait(max(0.0, delay))
            except (BrokenPipeError, ConnectionResetError, OSError):
                return
            self.close_connection = True

        def _range(self, q: dict[str, list[str]]) -> tuple[int, int]:
            t0 = int(q.get("t0_ns", ["0"])[0])
            t1 = int(q.get("t1_ns", [str(2**63 - 1)])[0])
            if t1 < t0:
                raise ValueError(f"t1_ns {t1} before t0_ns {t0}")
            return t0, t1

        def _export(self, q: dict[str, list[str]]) -> None:
            try:
                fmt = q.get("fmt", ["csv"])[0]
                t0, t1 = self._range(q)
                if fmt not in ("csv", "parquet", "tlog"):
                    raise ValueError(f"unknown export format {fmt!r}")
            except ValueError as exc:
                return self._json(HTTPStatus.BAD_REQUEST, {"error": str(exc)})
            st.archive.flush()
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / f"telemetry.{fmt}"
                getattr(st.archive, f"export_{fmt}")(path, t0, t1)
                body = path.read_bytes()
            ctype = {"csv": "text/csv", "parquet": "application/vnd.apache.parquet",
                     "tlog": "application/octet-stream"}[fmt]
            self._send(200, body, ctype, {
                "Content-Disposition": f'attachment; filename="telemetry_{t0}_{t1}.{fmt}"'})

        def _history(self, q: dict[str, list[str]]) -> None:
            try:
                name = q["channel"][0]
                td.channel(name)
                t0, t1 = self._range(q)
            except (KeyError, ValueError) as exc:
                return self._json(HTTPStatus.BAD_REQUEST, {"error": str(exc)})
            st.archive.flush()
            rows = st.archive.samples(t0, t1, [name])
            step = max(1, len(rows) // 5000)
            self._json(200, {"channel": name,
                             "points": [[s.t_ns, s.value] for s in rows[::step]]})

        # -- POST
        def do_POST(self) -> None:
            u = urlparse(self.path)
            why = self._cross_origin()
            if why is not None:
                return self._refuse(HTTPStatus.FORBIDDEN, f"cross-origin request: {why}")
            if u.path != "/login" and not self._authed():
                return self._refuse(HTTPStatus.UNAUTHORIZED, "sign in with the token")
            if u.path != "/login" and not self._csrf_ok():
                return self._refuse(HTTPStatus.FORBIDDEN,
                                    f"missing or wrong {CSRF_HEADER} (GET /api/session)")
            if u.path not in SCHEMAS:
                return self._refuse(HTTPStatus.NOT_FOUND, "not found")
            try:
                body = self._body(u.path)
            except BodyError as exc:
                if u.path == "/login" and exc.code == HTTPStatus.UNPROCESSABLE_ENTITY:
                    return self._json(HTTPStatus.UNAUTHORIZED, {"error": "wrong token"})
                return self._refuse(exc.code, str(exc))
            if u.path == "/login":
                if srv.check_token(body["token"]):
                    sid = srv.new_session()
                    return self._send(200, b'{"ok":true}', "application/json", {
                        "Set-Cookie": f"{_COOKIE}={sid}; HttpOnly; SameSite=Strict; Path=/"})
                return self._json(HTTPStatus.UNAUTHORIZED, {"error": "wrong token"})
            if u.path == "/api/alarm/ack":
                ok = st.ack_alarm(body["channel"])
                return self._json(200 if ok else 404, {"ok": ok})
            if u.path == "/api/param/refresh":
                if st.sock is None:
                    return self._json(HTTPStatus.CONFLICT, {"error": "no link (replay)"})
                st.request_params()
                return self._json(200, {"ok": True})
            if u.path == "/api/param":
                try:
                    cid = st.set_param(body["name"], float(body["value"]))
                except (CommandRejectedError, ValueError, TypeError) as exc:
                    return self._json(HTTPStatus.UNPROCESSABLE_ENTITY, {"error": str(exc)})
                return self._json(200, {"id": cid})
            if u.path == "/api/command":
                try:
                    cid = st.send_command(body["name"], body.get("params", {}),
                                          body.get("confirmed", False) is True)
                except CommandRejectedError as exc:
                    return self._json(HTTPStatus.UNPROCESSABLE_ENTITY, {"error": str(exc)})
                return self._json(200, {"id": cid})
            if u.path == "/api/faults/inject":
                req: dict[str, Any] = {"op": "inject", "kind": body["kind"],
                                       "target": body["target"],
                                       "duration_s": body.get("duration_s"),
                                       "params": body.get("params") or {}}
                if body.get("fault_id"):
                    req["fault_id"] = body["fault_id"]
                return self._fault_request(req)
            if u.path == "/api/faults/clear":
                fid = body.get("fault_id")
                return self._fault_request({"op": "clear",
                                            "fault_id": None if fid in (None, "") else fid})
            return self._json(HTTPStatus.NOT_FOUND, {"error": "not found"})

    return Handler

