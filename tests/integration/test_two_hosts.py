"""Two hosts in network namespaces (tools/obc/two-hosts.sh): sim + ground in one, the FSW
in the other, joined by a veth pair with 10.203.0.1/30 and 10.203.0.2/30 only inside them.
Skips with the reason when this machine does not permit ``ip netns``."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _netns_permitted() -> str | None:
    if shutil.which("ip") is None:
        return "no ip(8) on this machine"
    probe = "vleo-probe-two-hosts"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True,
                       check=False, timeout=30)
    if r.returncode != 0:
        return f"ip netns not permitted here: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], check=False, timeout=30)
    return None


@pytest.mark.timeout(600)
def test_fsw_in_its_own_namespace_reaches_sim_and_ground_across_the_veth(
        tmp_path: Path) -> None:
    reason = _netns_permitted()
    if reason is not None:
        pytest.skip(reason)
    before = subprocess.run(["ip", "-o", "addr"], capture_output=True, text=True,
                            check=True).stdout
    r = subprocess.run(["bash", str(ROOT / "tools" / "obc" / "two-hosts.sh"), "--duration",
                        "20", "--run-dir", str(tmp_path / "run")], capture_output=True,
                       text=True, timeout=540, check=False, cwd=ROOT)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert "check_run: OK" in r.stdout
    # Zenoh authenticates across the veth: an anonymous client is refused
    assert "anonymous session: refused" in r.stdout, r.stdout[-2000:]
    assert "ground received" in r.stdout and "gaps 0" in r.stdout
    ground = (tmp_path / "run" / "ground.log").read_text()
    assert "MAVLink on udp 10.203.0.1:" in ground and "commands to 10.203.0.2:" in ground
    # nothing was left on (or added to) this machine's own interfaces
    after = subprocess.run(["ip", "-o", "addr"], capture_output=True, text=True,
                           check=True).stdout
    assert "10.203.0." not in after and after.count("\n") == before.count("\n")
    assert "vleo-sim-" not in subprocess.run(["ip", "netns", "list"], capture_output=True,
                                             text=True, check=True).stdout
