"""The supervisor's watch on its children: who hangs (threat class 8).

A child can stop making progress without dying: stopped (``SIGSTOP``, a debugger,
``Ctrl-Z`` of a terminal), stuck in a loop or a lock, or blocked at exit. The
supervisor then must neither wait forever nor blame the process that merely
noticed (the simulator, whose lockstep wait times out when the FSW is stopped).
:class:`ChildWatch` tells it who hangs, from two independent signs:

* the process state in ``/proc/<pid>/stat``: ``T``/``t`` (stopped) for
  ``stop_timeout_s`` is a hang of that process;
* in lockstep, the run's own protocol seen on the router (``vleo/clock/tick`` from
  the simulator, ``vleo/clock/ack`` from the FSW): a tick not acknowledged for
  ``hang_timeout_s`` is a hang of the FSW (judged from the FSW's first ack on, so a
  slowly booting FSW is not ended); an acknowledged tick followed by no new
  tick for ``hang_timeout_s`` is a hang of the simulator.

:meth:`ChildWatch.verdict` names the hung role and why; the supervisor ends that
child (``SIGKILL``: a stopped process takes no other signal), restarts it with
``--restart`` or fails the run naming it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

from vleo_hil.clock import WallTimer
from vleo_hil.lockstep_wire import KIND_ACK, KIND_TICK, WireError, read_header


def process_state(pid: int) -> str | None:
    """The one-letter state of a process (``R``, ``S``, ``T``, ``Z``...), None if gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            raw = f.read()
    except OSError:
        return None
    # the command name is in parentheses and may hold spaces: the state follows the last ')'
    end = raw.rfind(b")")
    if end < 0 or end + 2 >= len(raw):
        return None
    return chr(raw[end + 2])


@dataclass
class _Lockstep:
    tick_seq: int = -1
    tick_timer: WallTimer | None = None
    acked_seq: int = -1
    final: bool = False


class ChildWatch:
    """See module docstring. Feed :meth:`on_tick` / :meth:`on_ack` from Zenoh."""

    def __init__(self, lockstep: bool, stop_timeout_s: float = 5.0,
                 hang_timeout_s: float = 45.0) -> None:
        self.lockstep = lockstep
        self.stop_timeout_s = stop_timeout_s
        self.hang_timeout_s = hang_timeout_s
        self._lock = threading.Lock()
        self._ls = _Lockstep()
        self._stopped: dict[str, WallTimer] = {}

    # ------------------------------------------------------------ Zenoh callbacks
    # Only the fixed header of a tick or ack is read (kind, seq, final: what the verdict
    # needs); the frame counts behind it are the simulator's and the FSW's business.
    def on_tick(self, sample: Any) -> None:
        try:
            msg = read_header(bytes(sample.payload))
        except WireError:
            return
        if msg.kind != KIND_TICK:
            return
        with self._lock:
            if msg.seq != self._ls.tick_seq:  # a repeated tick does not restart the clock
                self._ls.tick_seq = msg.seq
                self._ls.tick_timer = WallTimer()
                if msg.seq < self._ls.acked_seq:  # a new simulator counts from 0 again
                    self._ls.acked_seq = -1
            self._ls.final = msg.final

    def on_ack(self, sample: Any) -> None:
        try:
            msg = read_header(bytes(sample.payload))
        except WireError:
            return
        if msg.kind != KIND_ACK:
            return
        with self._lock:
            self._ls.acked_seq = max(self._ls.acked_seq, msg.seq)
            self._ls.tick_timer = WallTimer()  # the simulator's turn starts now

    def reset(self) -> None:
        """Forget the protocol state (a child was restarted: it rejoins)."""
        with self._lock:
            self._ls = _Lockstep()
            self._stopped.clear()

    # ------------------------------------------------------------ verdict
    def stopped_for(self, role: str, pid: int) -> float | None:
        """Seconds the process has been seen stopped (None: not stopped)."""
        state = process_state(pid)
        if state not in ("T", "t"):
            self._stopped.pop(role, None)
            return None
        timer = self._stopped.setdefault(role, WallTimer())
        return timer.elapsed_s()

    def verdict(self, pids: dict[str, int]) -> tuple[str, str] | None:
        """``(role, why)`` of a hung child, or None. ``pids``: the live children."""
        for role, pid in pids.items():
            s = self.stopped_for(role, pid)
            if s is not None and s >= self.stop_timeout_s:
                return role, f"hung: stopped (process state T, e.g. SIGSTOP) for {s:.0f} s"
        if not self.lockstep or "sim" not in pids or "fsw" not in pids:
            return None
        with self._lock:
            ls = self._ls
            if ls.tick_timer is None or ls.final:
                return None
            idle = ls.tick_timer.elapsed_s()
            if idle < self.hang_timeout_s:
                return None
            if ls.acked_seq < 0:
                return None  # a (re)starting FSW is judged from its first ack on
            if ls.acked_seq < ls.tick_seq:
                return "fsw", (f"hung: tick {ls.tick_seq} not acknowledged for {idle:.0f} s "
                               "(lockstep)")
            return "sim", (f"hung: no tick for {idle:.0f} s after tick {ls.tick_seq} was "
                           "acknowledged (lockstep)")

    def blame(self, pids: dict[str, int]) -> tuple[str, str] | None:
        """When a child fails: is another one stopped or owing an ack right now (then the
        failure is a consequence, and that one is named)? No timeout applies."""
        for role, pid in pids.items():
            if process_state(pid) in ("T", "t"):
                return role, "hung: stopped (process state T, e.g. SIGSTOP)"
        if self.lockstep and "fsw" in pids:
            with self._lock:
                ls = self._ls
                if (ls.tick_timer is not None and 0 <= ls.acked_seq < ls.tick_seq
                        and not ls.final):
                    idle = ls.tick_timer.elapsed_s()
                    if idle >= 1.0:
                        return "fsw", (f"hung: tick {ls.tick_seq} not acknowledged for "
                                       f"{idle:.0f} s (lockstep)")
        return None
