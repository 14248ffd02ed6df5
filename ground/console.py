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

Engineering page (testbed only, :mod:`ground.engineering`): ``/engineering``,
``/api/faults/kinds``, ``/api/faults`` (active faults), ``POST /api/faults/inject``
``{kind, target, duration_s, params, fault_id}`` and ``POST /api/faults/clear``
``{fault_id}`` (null: all).
"""

from __future__ import annotations

import hmac
import json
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

from ground import teledict as td
from ground import wallclock
from ground.engineering import FaultDesk, FaultDeskError
from ground.station import CommandRejectedError, GroundStation

STATIC_DIR = Path(__file__).with_name("static")
_COOKIE = "vleo_session"


class ConsoleServer:
    """The console HTTP server bound to ``addr`` (port 0 = a free port)."""

    def __init__(self, station: GroundStation, addr: tuple[str, int],
                 token: str | None = None, rate_hz: float = 10.0,
                 session_s: float = 12 * 3600.0,
                 stop: threading.Event | None = None,
                 faults: FaultDesk | None = None) -> None:
        self.station = station
        self.faults = faults or FaultDesk(None)
        self.token = token or secrets.token_urlsafe(24)
        self.rate_hz = rate_hz
        self.session_s = session_s
        self.stop = stop or threading.Event()
        self._sessions: dict[str, float] = {}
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
            self._sessions[sid] = wallclock.monotonic_s() + self.session_s
        return sid

    def valid_session(self, sid: str | None) -> bool:
        if not sid:
            return False
        with self._lock:
            exp = self._sessions.get(sid)
            if exp is None:
                return False
            if wallclock.monotonic_s() > exp:
                del self._sessions[sid]
                return False
            return True

    def check_token(self, tok: str | None) -> bool:
        return bool(tok) and hmac.compare_digest(str(tok).encode(), self.token.encode())


def _make_handler(srv: ConsoleServer) -> type[BaseHTTPRequestHandler]:
    st = srv.station

    class Handler(BaseHTTPRequestHandler):
        server_version = "vleo-hil-ground/0.1"
        protocol_version = "HTTP/1.1"

        def log_message(self, format: str, *args: Any) -> None:
            return  # quiet; the archive holds operator actions

        # -- helpers
        def _session(self) -> str | None:
            c = SimpleCookie(self.headers.get("Cookie", ""))
            return c[_COOKIE].value if _COOKIE in c else None

        def _authed(self) -> bool:
            auth = self.headers.get("Authorization", "")
            if auth.startswith("Bearer ") and srv.check_token(auth[7:]):
                return True
            return srv.valid_session(self._session())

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

        def _body(self) -> dict[str, Any]:
            n = int(self.headers.get("Content-Length", "0") or 0)
            if n > 65536:
                raise ValueError("request body too large")
            raw = self.rfile.read(n) if n else b"{}"
            obj = json.loads(raw or b"{}")
            if not isinstance(obj, dict):
                raise ValueError("expected a JSON object")
            return obj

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
            if u.path == "/login":
                try:
                    tok = self._body().get("token")
                except ValueError:
                    tok = None
                if srv.check_token(tok):
                    sid = srv.new_session()
                    return self._send(200, b'{"ok":true}', "application/json", {
                        "Set-Cookie": f"{_COOKIE}={sid}; HttpOnly; SameSite=Strict; Path=/"})
                return self._json(HTTPStatus.UNAUTHORIZED, {"error": "wrong token"})
            if not self._authed():
                return self._json(HTTPStatus.UNAUTHORIZED, {"error": "sign in with the token"})
            try:
                body = self._body()
            except ValueError as exc:
                return self._json(HTTPStatus.BAD_REQUEST, {"error": str(exc)})
            if u.path == "/api/alarm/ack":
                ok = st.ack_alarm(str(body.get("channel", "")))
                return self._json(200 if ok else 404, {"ok": ok})
            if u.path == "/api/param/refresh":
                if st.sock is None:
                    return self._json(HTTPStatus.CONFLICT, {"error": "no link (replay)"})
                st.request_params()
                return self._json(200, {"ok": True})
            if u.path == "/api/param":
                try:
                    cid = st.set_param(str(body.get("name", "")), float(body.get("value", "x")))
                except (CommandRejectedError, ValueError, TypeError) as exc:
                    return self._json(HTTPStatus.UNPROCESSABLE_ENTITY, {"error": str(exc)})
                return self._json(200, {"id": cid})
            if u.path == "/api/command":
                try:
                    params = body.get("params", {})
                    if not isinstance(params, (dict, list)):
                        raise CommandRejectedError("params must be an object or a list")
                    cid = st.send_command(str(body.get("name", "")), params,
                                          bool(body.get("confirmed", False)))
                except CommandRejectedError as exc:
                    return self._json(HTTPStatus.UNPROCESSABLE_ENTITY, {"error": str(exc)})
                return self._json(200, {"id": cid})
            if u.path == "/api/faults/inject":
                params = body.get("params") or {}
                dur = body.get("duration_s")
                if not isinstance(params, dict) or not (
                        dur is None or (isinstance(dur, (int, float))
                                        and not isinstance(dur, bool))):
                    return self._json(HTTPStatus.UNPROCESSABLE_ENTITY, {
                        "ok": False, "error": "params must be an object and duration_s a "
                                              "number or null"})
                req: dict[str, Any] = {"op": "inject", "kind": str(body.get("kind", "")),
                                       "target": str(body.get("target", "")),
                                       "duration_s": dur, "params": params}
                if body.get("fault_id"):
                    req["fault_id"] = str(body["fault_id"])
                return self._fault_request(req)
            if u.path == "/api/faults/clear":
                fid = body.get("fault_id")
                return self._fault_request({"op": "clear",
                                            "fault_id": None if fid in (None, "") else str(fid)})
            return self._json(HTTPStatus.NOT_FOUND, {"error": "not found"})

    return Handler

