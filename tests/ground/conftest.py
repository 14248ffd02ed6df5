"""Fixtures: a running ground process (run_ground in a thread), a SpacecraftLink, and
headless Chromium pages for the tests marked ``browser`` (skipped with a reason where
/usr/bin/chromium is absent)."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from fsw.comms.link import LinkConfig, LinkEmulation, SpacecraftLink
from ground.app import GroundConfig, run_ground

#: Debian's Chromium (tools/install-browser.sh); the flags keep it off the network (no
#: background, component or sync traffic: this machine's network is closed)
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]


def pytest_collection_modifyitems(config: Any, items: list[Any]) -> None:
    skip = pytest.mark.skip(reason=f"{CHROMIUM} absent: run tools/install-browser.sh")
    if not CHROMIUM.exists():
        for item in items:
            if "browser" in item.keywords:
                item.add_marker(skip)


@pytest.fixture
def open_page(tmp_path: Path) -> Iterator[Callable[..., Any]]:
    """``open_page(width=1600, height=1000, timeout_ms=15000)``: a new page in a
    headless Chromium with a profile of the test's own; closed at teardown."""
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        contexts: list[Any] = []

        def _open(width: int = 1600, height: int = 1000, timeout_ms: int = 15_000) -> Any:
            ctx = p.chromium.launch_persistent_context(
                str(tmp_path / f"chromium-profile-{len(contexts)}"),
                executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_FLAGS,
                viewport={"width": width, "height": height})
            contexts.append(ctx)
            page = ctx.new_page()
            page.set_default_timeout(timeout_ms)
            return page

        try:
            yield _open
        finally:
            for ctx in contexts:
                ctx.close()


@pytest.fixture
def page(ground: RunningGround, open_page: Callable[..., Any]) -> Any:
    """A console page (1600 x 1000) beside a running ground."""
    return open_page()


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


@dataclass
class RunningGround:
    base_url: str
    token: str
    key_file: Path
    ground_port: int
    fsw_port: int
    archive_path: Path
    events: list[str] = field(default_factory=list)
    result: dict[str, Any] = field(default_factory=dict)

    def link(self, emulation: LinkEmulation | None = None) -> SpacecraftLink:
        return SpacecraftLink(LinkConfig(("127.0.0.1", self.ground_port),
                                         ("127.0.0.1", self.fsw_port), self.key_file,
                                         emulation=emulation))


@pytest.fixture
def ground(tmp_path: Path) -> Iterator[RunningGround]:
    gp, fp = free_udp_port(), free_udp_port()
    key = tmp_path / "secrets" / "link.key"
    cfg = GroundConfig(mavlink_listen=("127.0.0.1", gp), fsw_addr=("127.0.0.1", fp),
                       http_addr=("127.0.0.1", 0), archive_url=f"sqlite:///{tmp_path}/g.sqlite",
                       key_file=key, command_timeout_s=3.0)
    stop = threading.Event()
    rg = RunningGround("", "", key, gp, fp, tmp_path / "g.sqlite")
    th = threading.Thread(target=lambda: rg.result.setdefault(
        "stats", run_ground(cfg, stop, rg.events.append)), daemon=True)
    th.start()
    end = time.monotonic() + 20
    while time.monotonic() < end and not any("console:" in e for e in rg.events):
        time.sleep(0.02)
    url = next(e for e in rg.events if "console:" in e).split()[-1]
    rg.base_url, rg.token = url.split("/?token=")
    yield rg
    stop.set()
    th.join(10)
    assert not th.is_alive()
