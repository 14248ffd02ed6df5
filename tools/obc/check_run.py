"""Check an OBC run (tools/obc/run-fsw.sh, two-hosts.sh) from its processes' summaries.

    python tools/obc/check_run.py RUN_DIR MACHINE

Reads the ``VLEO-SUMMARY`` lines of RUN_DIR/sim.log and RUN_DIR/fsw.log and fails (exit 1,
naming each problem) unless: the FSW ran on MACHINE (``platform.machine()``), reached
ACQUIRE or NOMINAL, accepted frames from every device the simulator served, rejected
none, and every frame each side sent on each link was received by the other (nothing
lost; in real time, at least 99 % of them: a device sends whether or not the FSW listens,
so frames sent before the FSW joined or after it stopped are not losses), and (with
RUN_DIR/ground.log) the ground received every MAVLink message the FSW
sent, without gaps. Prints the figures, including the FSW cycle time.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

PREFIX = "VLEO-SUMMARY "
#: real time: the share of a link's frames the other side must receive
REALTIME_RECEIVED_MIN = 0.99


def summary(log: Path, role: str) -> dict[str, object]:
    for line in log.read_text(errors="replace").splitlines():
        if line.startswith(f"{PREFIX}{role} "):
            out: dict[str, object] = json.loads(line[len(PREFIX) + len(role) + 1:])
            return out
    tail = "\n".join(log.read_text(errors="replace").splitlines()[-15:])
    raise SystemExit(f"check_run: no {role} summary in {log}; last lines:\n{tail}")


def problems(sim: dict[str, object], fsw: dict[str, object], machine: str) -> list[str]:
    bad = []
    if fsw.get("machine") != machine:
        bad.append(f"FSW ran on {fsw.get('machine')!r}, not {machine!r}")
    if fsw.get("mode") not in ("ACQUIRE", "NOMINAL"):
        bad.append(f"FSW ended in {fsw.get('mode')}, not ACQUIRE/NOMINAL")
    accepted = fsw.get("accepted")
    served = sim.get("served")
    assert isinstance(accepted, dict) and isinstance(served, dict)
    for dev in served:
        if not accepted.get(dev):
            bad.append(f"no frame accepted from {dev}")
    for role, s in (("fsw", fsw), ("sim", sim)):
        if s.get("rejected"):
            bad.append(f"{role} rejected frames: {s['rejected']}")
    for a, b, sa, sb in (("sim", "fsw", sim, fsw), ("fsw", "sim", fsw, sim)):
        tx, rx = sa.get("frames_tx"), sb.get("frames_rx")
        assert isinstance(tx, dict) and isinstance(rx, dict)
        for link, n in tx.items():
            got = rx.get(link)
            if "realtime" in fsw and isinstance(got, int) and isinstance(n, int) and n > 0:
                if got / n < REALTIME_RECEIVED_MIN:
                    bad.append(f"{link}: {a} sent {n} frames, {b} received {got} "
                               f"({100 * got / n:.2f} % < {100 * REALTIME_RECEIVED_MIN:g} %)")
            elif got != n:
                bad.append(f"{link}: {a} sent {n} frames, {b} received {got}")
    return bad


def main(run_dir: str, machine: str) -> int:
    d = Path(run_dir)
    sim, fsw = summary(d / "sim.log", "sim"), summary(d / "fsw.log", "fsw")
    print(f"check_run: fsw on {fsw.get('machine')} (Python {fsw.get('python')}): "
          f"{fsw.get('cycles')} cycles, {fsw.get('flight_time_s')} s, mode {fsw.get('mode')}, "
          f"cycle p50 {float(fsw.get('cycle_p50_us', 0.0)):.0f} us "  # type: ignore[arg-type]
          f"p99 {float(fsw.get('cycle_p99_us', 0.0)):.0f} us; "  # type: ignore[arg-type]
          f"sim wall {sim.get('wall_time_s')} s, real-time factor "
          f"{sim.get('real_time_factor')}; frames fsw rx {fsw.get('frames_rx')}")
    bad = problems(sim, fsw, machine)
    if (d / "ground.log").exists():  # the MAVLink downlink: every message made, received
        gnd = summary(d / "ground.log", "ground")
        link = fsw.get("link")
        assert isinstance(link, dict)
        print(f"check_run: ground received {gnd.get('messages_total')} of the FSW's "
              f"{link.get('sent')} MAVLink messages, gaps {gnd.get('gaps')}")
        if gnd.get("messages_total") != link.get("sent") or gnd.get("gaps") \
                or gnd.get("bad_frames"):
            bad.append(f"MAVLink: FSW sent {link.get('sent')}, ground received "
                       f"{gnd.get('messages_total')} (gaps {gnd.get('gaps')}, bad frames "
                       f"{gnd.get('bad_frames')})")
    for p in bad:
        print(f"check_run: FAIL {p}", file=sys.stderr)
    if not bad:
        lost = (f"at least {100 * REALTIME_RECEIVED_MIN:g} % of each link's frames received "
                "(real time)" if "realtime" in fsw else "nothing lost")
        print(f"check_run: OK - every device's frames accepted, nothing rejected, {lost}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
