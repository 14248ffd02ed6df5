"""Console requests from other origins and malformed bodies (threat classes 7 and 9).

Against the real ground process loop (``run_ground`` in a thread, real HTTP): a signed-in
browser session (cookie) is what a cross-origin page rides on, so the session here is
a cookie got from ``POST /login``, and every refused request must leave no command in
the history or the archive. The browser case runs the real Chromium: a page served from
another 127.0.0.1 port posts to the console through the operator's signed-in browser.
"""

from __future__ import annotations

import http.client
import json
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest

from ground.archive import Archive
from ground.console import READ_TIMEOUT_S, ConsoleServer, check_body, parse_body
from ground.station import GroundStation


class Session:
    """A cookie session on the console, as the operator's browser holds it."""

    def __init__(self, ground: Any) -> None:
        self.host, port = ground.base_url[len("http://"):].split(":")
        self.port = int(port)
        self.origin = ground.base_url
        code, hdrs, _ = self.raw("POST", "/login", json.dumps({"token": ground.token}).encode(),
                                 {"Content-Type": "application/json", "Origin": self.origin})
        assert code == 200
        self.cookie = hdrs["Set-Cookie"].split(";")[0]
        code, _, body = self.raw("GET", "/api/session", None, {"Cookie": self.cookie})
        assert code == 200
        self.csrf = json.loads(body)["csrf"]
        assert self.csrf

    def raw(self, method: str, path: str, body: bytes | None,
            headers: dict[str, str], auto_length: bool = True
            ) -> tuple[int, dict[str, str], bytes]:
        c = http.client.HTTPConnection(self.host, self.port, timeout=5)
        try:
            c.putrequest(method, path, skip_host=True)
            headers = {"Host": f"{self.host}:{self.port}", **headers}
            for k, v in headers.items():
                c.putheader(k, v)
            if body is not None and auto_length and "Content-Length" not in headers:
                c.putheader("Content-Length", str(len(body)))
            c.endheaders(body)
            r = c.getresponse()
            return r.status, dict(r.getheaders()), r.read()
        finally:
            c.close()

    def post(self, path: str, body: bytes, **extra: str) -> int:
        h = {"Content-Type": "application/json", "Cookie": self.cookie,
             "Origin": self.origin, "X-CSRF-Token": self.csrf, "Sec-Fetch-Site": "same-origin"}
        auto = True
        for k, v in extra.items():
            key = k.replace("_", "-")
            if v == "":  # leave the header out
                h.pop(key, None)
                auto = auto and key != "Content-Length"
            else:
                h[key] = v
        return self.raw("POST", path, body, h, auto)[0]

    def commands(self) -> list[dict[str, Any]]:
        _c, _h, body = self.raw("GET", "/api/snapshot", None, {"Cookie": self.cookie})
        return list(json.loads(body)["commands"])


PING = json.dumps({"name": "PING", "params": {}}).encode()
THRUST = json.dumps({"name": "THRUSTER_ENABLE", "params": {"enable": 1},
                     "confirmed": True}).encode()


def test_cross_origin_and_csrf_refused_same_origin_accepted(ground: Any) -> None:
    s = Session(ground)
    other = f"http://127.0.0.1:{s.port + 1}"
    assert s.post("/api/command", THRUST, Origin=other) == 403
    assert s.post("/api/command", THRUST, Origin="null") == 403
    assert s.post("/api/command", THRUST, Sec_Fetch_Site="same-site") == 403
    assert s.post("/api/command", THRUST, Sec_Fetch_Site="cross-site") == 403
    assert s.post("/api/command", THRUST, X_CSRF_Token="") == 403  # none
    assert s.post("/api/command", THRUST, X_CSRF_Token=s.csrf[:-1] + "x") == 403
    assert s.post("/api/command", THRUST, Content_Type="text/plain") == 415
    assert s.post("/api/command", THRUST, Host=f"evil.example:{s.port}") == 403  # rebinding
    fault = json.dumps({"kind": "bus_off", "target": "can0"}).encode()
    assert s.post("/api/faults/inject", fault, Origin=other) == 403
    assert s.post("/login", json.dumps({"token": ground.token}).encode(), Origin=other) == 403
    assert s.commands() == []
    # the console's own page: same origin, token, JSON
    assert s.post("/api/command", PING) == 200
    assert [c["name"] for c in s.commands()] == ["PING"]
    # a script with the token (Authorization header, not ambient) needs no CSRF token
    code, _, _ = s.raw("POST", "/api/command", PING, {
        "Content-Type": "application/json", "Authorization": f"Bearer {ground.token}"})
    assert code == 200


@pytest.mark.parametrize("body, code", [
    (b'{"name": "THRUSTER_ENABLE", "params": {"enable": 1}, "confirmed": 1}', 422),
    (b'{"name": "THRUSTER_ENABLE", "params": {"enable": 1}, "confirmed": "yes"}', 422),
    (b'{"name": "THRUSTER_ENABLE", "params": {"enable": 1}, "confirm": true}', 422),
    (b'{"name": "SET_VOLTAGE", "params": {"voltage_V": "1500"}, "confirmed": true}', 422),
    (b'{"name": "SET_VOLTAGE", "params": {"voltage_V": true}, "confirmed": true}', 422),
    (b'{"name": ["PING"]}', 422),
    (b'{"params": {}}', 422),
    (b'["PING"]', 400),
    (b'{"name": "PING"', 400),
    (b"\xff\xfe", 400),
    (b"[" * 100_000 + b"]" * 100_000, 413),
    (b"[" * 30_000 + b"]" * 30_000, 400),
])
def test_malformed_command_bodies_record_nothing(ground: Any, body: bytes, code: int) -> None:
    s = Session(ground)
    assert s.post("/api/command", body) == code
    assert s.commands() == []
    a = Archive(f"sqlite:///{ground.archive_path}")
    try:
        assert a.commands() == []
    finally:
        a.close()


@pytest.mark.parametrize("length, code", [("abc", 400), ("-1", 400), ("1e3", 400),
                                          (str(10**9), 413), ("", 411)])
def test_bad_content_length_answered_at_once(ground: Any, length: str, code: int) -> None:
    s = Session(ground)
    t0 = time.monotonic()
    assert s.post("/api/command", PING, Content_Length=length) == code
    assert time.monotonic() - t0 < 2.0  # not after a read timeout
    assert s.commands() == []


def test_half_sent_request_holds_no_thread(tmp_path: Path) -> None:
    """Before sign-in: a client that sends part of a request (headers, or a body shorter
    than its Content-Length) is dropped after the read timeout."""
    st = GroundStation(Archive(f"sqlite:///{tmp_path / 'g.sqlite'}"), None,
                       ("127.0.0.1", 9), None)
    con = ConsoleServer(st, ("127.0.0.1", 0), read_timeout_s=0.5)
    con.start()
    port = con.port
    try:
        socks = []
        for partial in (b"POST /login HTTP/1.1\r\nHost: 127.0.0.1",
                        b"POST /login HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nContent-Type: "
                        b"application/json\r\nContent-Length: 100\r\n\r\n{\"to" % port):
            c = socket.create_connection(("127.0.0.1", port), timeout=5)
            c.sendall(partial)
            socks.append(c)
        for c in socks:
            t0 = time.monotonic()
            data = b""
            while True:  # the server answers (408) or closes; either ends the read
                chunk = c.recv(4096)
                if not chunk:
                    break
                data += chunk
            assert time.monotonic() - t0 < 5.0
            assert data == b"" or b" 408 " in data.split(b"\r\n")[0]
            c.close()
        # and the console still serves
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
        c.request("GET", "/api/dict")
        assert c.getresponse().status == 401
        c.close()
    finally:
        con.shutdown()
        st.close()
        st.archive.close()
    assert READ_TIMEOUT_S <= 30.0


def test_body_schema_is_strict() -> None:
    """The schema check alone (also what tests/fuzz feeds): exact types, known keys."""
    ok = {"name": "PING", "params": [], "confirmed": False}
    assert check_body("/api/command", ok) == ok
    for bad in ({"name": "PING", "confirmed": 0}, {"name": "PING", "params": {"a": None}},
                {"name": "PING", "params": [1] * 8}, {"name": 1}, {"name": "PING", "x": 1}):
        with pytest.raises(ValueError):
            check_body("/api/command", bad)
    with pytest.raises(ValueError):
        parse_body(b"1")


class _EvilPage(BaseHTTPRequestHandler):
    """Serves a page that posts to the console (no-cors, text/plain and JSON tries)."""

    target = ""

    def log_message(self, format: str, *args: Any) -> None:
        return

    def do_GET(self) -> None:
        t = self.target
        html = f"""<!doctype html><script>
window.results = [];
const body = JSON.stringify({{name: 'THRUSTER_ENABLE', params: {{enable: 1}}, confirmed: true}});
(async () => {{
  for (const [ct, mode] of [['text/plain', 'no-cors'], ['application/json', 'cors']]) {{
    try {{ const r = await fetch('{t}/api/command', {{method: 'POST', mode, credentials: 'include',
      headers: {{'Content-Type': ct}}, body}}); window.results.push(r.status); }}
    catch (e) {{ window.results.push('error'); }}
  }}
  try {{ await fetch('{t}/api/faults/inject', {{method: 'POST', mode: 'no-cors',
    credentials: 'include', headers: {{'Content-Type': 'text/plain'}},
    body: JSON.stringify({{kind: 'bus_off', target: 'can0'}})}}); }} catch (e) {{}}
  window.done = true;
}})();
</script>""".encode()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(html)))
        self.end_headers()
        self.wfile.write(html)


@pytest.mark.browser
def test_page_from_another_port_cannot_command_through_the_signed_in_browser(
        ground: Any, open_page: Any) -> None:
    _EvilPage.target = ground.base_url
    evil = ThreadingHTTPServer(("127.0.0.1", 0), _EvilPage)
    th = threading.Thread(target=evil.serve_forever, daemon=True)
    th.start()
    try:
        pg = open_page()
        pg.goto(f"{ground.base_url}/?token={ground.token}")  # operator signs in
        pg.wait_for_function("window.__vleo && window.__vleo.dict !== null")
        # the console's own command path works in this browser
        ok = pg.evaluate("api('/api/command', {name: 'PING', params: {}})")
        assert "id" in ok
        pg.goto(f"http://127.0.0.1:{evil.server_address[1]}/")
        pg.wait_for_function("window.done === true")
    finally:
        evil.shutdown()
        evil.server_close()
    s = Session(ground)
    assert [c["name"] for c in s.commands()] == ["PING"]
    _code, _, body = s.raw("GET", "/api/faults", None, {"Cookie": s.cookie})
    assert b"bus_off" not in body
