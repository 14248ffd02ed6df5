"""Trusted paths (threat class 6): private per-run directories, no import of code
from a shared path, no delete of a path the run did not create.

* The emulated UART's pty symlink lives in a per-user directory (0700) that the
  simulator creates or checks: one of another user, open to others, or a symlink
  stops the run with a clear error; the FSW refuses to open a link that is not ours.
* A harness ``device`` path on a pty bus is never replaced when something is there,
  and at the end only the symlink and the directories the run created go.
* The MAVLink dialect cache imports only a module of ours that nobody else can
  write; otherwise (and when the cache cannot be written) it generates into a fresh
  ``mkdtemp`` directory, never into the predictable ``<tmp>/vleo-hil-mavlink-<uid>``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.errors import RejectCounters
from drivers.links import LinkError
from drivers.uart.link import UartLink
from drivers.uart.pty_link import LinkPathError, check_pty_link, private_dir
from vleo_hil.harness import BusSpec, uart_device_path
from vleo_hil.zenoh_session import free_tcp_port, loopback_endpoint

OTHER_UID = 65534  # nobody
as_root = pytest.mark.skipif(os.getuid() != 0, reason="needs root to make another user's file")


def _pty_bus(device: str = "") -> BusSpec:
    return BusSpec("uart_t", "uart", "pty", "uart_t", 0, device, 115200)


@pytest.fixture
def runtime_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A stand-in for $XDG_RUNTIME_DIR (the pty links go under it)."""
    d = tmp_path / "run-user"
    d.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(d))
    return d


def test_pty_link_dir_is_private_and_per_user(runtime_dir: Path) -> None:
    ep = loopback_endpoint(free_tcp_port())
    path = Path(uart_device_path(_pty_bus(), ep))
    assert path.parent == runtime_dir / f"vleo-hil-{os.getuid()}"
    dev = UartLink(_pty_bus(), "device", RejectCounters(), ep)
    try:
        assert (path.parent.stat().st_mode & 0o777) == 0o700
        assert path.is_symlink() and os.readlink(path).startswith("/dev/pts/")
        assert check_pty_link(path)
    finally:
        dev.close()
    assert not path.is_symlink()


@pytest.mark.parametrize("attack", ["open_mode", "symlink", "file",
                                    pytest.param("other_owner", marks=as_root)])
def test_pre_created_link_dir_stops_the_run(runtime_dir: Path, tmp_path: Path,
                                            attack: str) -> None:
    ep = loopback_endpoint(free_tcp_port())
    d = runtime_dir / f"vleo-hil-{os.getuid()}"
    if attack == "open_mode":
        d.mkdir()
        d.chmod(0o777)
    elif attack == "symlink":
        (tmp_path / "attacker").mkdir(mode=0o700)
        d.symlink_to(tmp_path / "attacker")
    elif attack == "file":
        d.write_text("x")
    else:
        d.mkdir(mode=0o700)
        os.chown(d, OTHER_UID, OTHER_UID)
    with pytest.raises(LinkError, match=str(d)):
        UartLink(_pty_bus(), "device", RejectCounters(), ep)
    # the FSW side refuses too (it would read an attacker's stream)
    with pytest.raises(LinkError, match=str(d)):
        UartLink(_pty_bus(), "fsw", RejectCounters(), ep, open_timeout_s=5.0)


@as_root
def test_fsw_refuses_a_link_that_is_not_ours(runtime_dir: Path) -> None:
    ep = loopback_endpoint(free_tcp_port())
    path = Path(uart_device_path(_pty_bus(), ep))
    private_dir(path.parent)
    os.symlink("/dev/null", path)
    os.lchown(path, OTHER_UID, OTHER_UID)
    with pytest.raises(LinkPathError, match="not a symlink of ours"):
        check_pty_link(path)
    with pytest.raises(LinkError, match="not a symlink of ours"):
        UartLink(_pty_bus(), "fsw", RejectCounters(), ep, open_timeout_s=5.0)


def test_harness_device_path_is_never_replaced_nor_its_parent_deleted(tmp_path: Path) -> None:
    ep = loopback_endpoint(free_tcp_port())
    keep = tmp_path / "lab"
    keep.mkdir()
    (keep / "notes.txt").write_text("operator's file")
    taken = keep / "ttyST"
    taken.write_text("someone's file")
    with pytest.raises(LinkError, match="already exists"):
        UartLink(_pty_bus(str(taken)), "device", RejectCounters(), ep)
    assert taken.read_text() == "someone's file"

    # a path in an existing directory: only the symlink goes at the end
    dev = UartLink(_pty_bus(str(keep / "ttyGPS")), "device", RejectCounters(), ep)
    assert (keep / "ttyGPS").is_symlink()
    dev.close()
    assert not (keep / "ttyGPS").exists() and (keep / "notes.txt").exists() and keep.is_dir()

    # missing parents: created by the run, and removed again (only they)
    deep = tmp_path / "new1" / "new2" / "ttyX"
    dev = UartLink(_pty_bus(str(deep)), "device", RejectCounters(), ep)
    dev.close()
    assert not (tmp_path / "new1").exists() and tmp_path.is_dir()


# ---------------------------------------------------------------- MAVLink dialect
def test_dialect_is_the_packaged_module_never_a_cache(tmp_path: Path) -> None:
    """The generated dialect ships inside icd/ (checked in): no process generates code
    into, or imports code from, a cache or temporary directory another user could plant."""
    cache = tmp_path / "cache"
    env = {**os.environ, "VLEO_HIL_CACHE": str(cache), "HOME": str(tmp_path / "home"),
           "TMPDIR": str(tmp_path / "tmp")}
    (tmp_path / "tmp").mkdir()
    code = ("from icd import dialect\nm = dialect.load()\n"
            "print(m.__file__)\nprint(hasattr(m, 'MAVLink_heartbeat_message'))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300, env=env, check=False)
    assert r.returncode == 0, r.stderr
    path, ok = r.stdout.split()
    from icd import dialect

    assert path == str(dialect.MODULE_PATH) and ok == "True"
    assert not cache.exists() and list((tmp_path / "tmp").iterdir()) == []
