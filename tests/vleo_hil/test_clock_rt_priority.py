"""Real-time scheduling of a bench (``--rt-priority N``): every thread of the process under
SCHED_FIFO, those running and those started after; refused with a clear error when not
permitted or out of range. Each case runs in a child process, as the option does."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from vleo_hil.clock import RealtimePriorityError, check_realtime_priority

_CHILD = textwrap.dedent("""
    import json, os, sys, threading
    from vleo_hil.clock import RealtimePriorityError, use_realtime_priority
    if len(sys.argv) > 2:  # drop privileges first: an ordinary user with rtprio 0
        import resource
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
        os.setgid(65534)
        os.setuid(65534)
    go = threading.Event()
    before = threading.Thread(target=go.wait)
    before.start()
    try:
        n = use_realtime_priority(int(sys.argv[1]))
    except RealtimePriorityError as exc:
        go.set()
        print(json.dumps({"error": str(exc)}))
        raise SystemExit(0)
    after = threading.Thread(target=go.wait)
    after.start()
    tids = sorted(int(t) for t in os.listdir("/proc/self/task"))
    pol = {t: [os.sched_getscheduler(t), os.sched_getparam(t).sched_priority] for t in tids}
    go.set()
    print(json.dumps({"set": n, "policies": pol, "fifo": os.SCHED_FIFO}))
""")


def _child(*args: str) -> dict[str, object]:
    out = subprocess.run([sys.executable, "-c", _CHILD, *args], capture_output=True, text=True,
                         timeout=60, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def _permitted() -> bool:
    try:
        check_realtime_priority(10)
    except RealtimePriorityError:
        return False
    return True


@pytest.mark.skipif(not _permitted(), reason="SCHED_FIFO not permitted to this user")
def test_every_thread_runs_under_sched_fifo_also_those_started_after() -> None:
    got = _child("10")
    pol = got["policies"]
    assert isinstance(pol, dict) and len(pol) >= 3  # main, one before, one after
    assert got["set"] >= 2  # type: ignore[operator]
    assert all(p == [got["fifo"], 10] for p in pol.values()), pol


@pytest.mark.parametrize("prio", [0, 100, -3])
def test_a_priority_out_of_range_is_refused_with_the_range(prio: int) -> None:
    with pytest.raises(RealtimePriorityError, match=r"SCHED_FIFO priorities are 1\.\.99"):
        check_realtime_priority(prio)


@pytest.mark.skipif(os.geteuid() != 0 and _permitted(),
                    reason="needs root (to drop to an ordinary user) or an unprivileged user")
def test_not_permitted_is_refused_with_a_clear_error() -> None:
    got = _child("10", "drop") if os.geteuid() == 0 else _child("10")
    err = str(got.get("error"))
    assert "SCHED_FIFO not permitted" in err and "rtprio" in err, got


def test_up_refuses_an_impossible_priority_before_starting_anything(tmp_path: object) -> None:
    out = subprocess.run([sys.executable, "-m", "testbed.cli", "up", "--realtime",
                          "--rt-priority", "0", "--duration", "5", "--no-console",
                          "--run-dir", str(tmp_path)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "--rt-priority 0: SCHED_FIFO priorities are 1..99" in out.stderr
    assert "Traceback" not in out.stderr
