"""End-of-run reconciliation: was anything lost, and if so where?

:func:`reconcile_run` compares, for one run directory,

(a) **downlink**: every frame the FSW's link made (its downlink log,
    :mod:`fsw.comms.downlink_log`, ``<store>/downlink.jsonl``) with every frame the
    ground archived (``ground.sqlite``, table ``frames``). Frames are matched in
    order by (MAVLink seq, msgid, frame CRC); each gap is reported with its frame
    numbers, seq range, message names, flight time and reason class:

    ``store_overflow``  dropped on board, the store-and-forward buffer was full
    ``emulated_loss``   dropped by the link emulation's loss model (a test setting)
    ``send_error``      refused by the FSW's socket (nobody listening, buffer full)
    ``on_board``        still in the store or the latency line when the FSW stopped
    ``link``            handed to the socket but never archived (UDP or ingest loss)
    ``tail``            the same, after the last archived frame (the ground stopped
                        before it had them)
    ``log_cut``         a boot's log has no clean ``end`` (the FSW was killed): its
                        last buffered second is not in the log, so what the archive
                        holds beyond the log (or one frame, if nothing) is a loss of
                        accounting, never NOTHING LOST

(b) **CAN**, per bus of the harness: the frames the simulator sent (its log
    ``<run>/<bus>.asc``, written with ``up --can-log``) with the frames the FSW
    received (``<fsw_can>/<bus>.asc``, ``fsw --can-log``) and the frames the FSW
    sent with those the simulator received. Frames are matched in order per CAN
    id by their data, and a match must lie within ``can_tolerance_ns`` of flight
    time; each gap names the bus, direction, CAN id, device of the harness and the
    simulation time.

(c) a counts summary. :attr:`ReconcileReport.ok` is False when anything was lost;
    ``vleo-hil reconcile RUN_DIR`` exits 1 then (2 when there was nothing to
    reconcile). Without a downlink log, the archive's own 8-bit sequence-gap
    accounting (table ``gaps``) stands in for (a) and the report says so.
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import sys
from array import array
from collections import defaultdict
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

NS_PER_S = 1_000_000_000
LOOKAHEAD = 100_000  # frames searched ahead for the next match (a long outage)

REASONS = {
    "overflow": "store_overflow",
    "lost_emulated": "emulated_loss",
    "send_error": "send_error",
    "unsent": "on_board",
    "store": "on_board",
}


class ReconcileError(RuntimeError):
    """A log or archive of the run is unreadable."""


@dataclass(frozen=True)
class DownlinkGap:
    """Consecutive downlink frames lost for one reason."""

    reason: str
    boot: int  # FSW boot (0 = first start; a restart appends a boot)
    n_first: int  # frame numbers (per boot, the link's running count)
    n_last: int
    count: int
    seq_first: int  # 8-bit MAVLink sequence numbers
    seq_last: int
    messages: tuple[str, ...]  # message names involved
    t_first_ns: int  # flight time the frames were made [ns]
    t_last_ns: int

    def describe(self) -> str:
        return (f"downlink {self.reason}: {self.count} frame(s) n {self.n_first}..{self.n_last}"
                f" (boot {self.boot}), seq {self.seq_first}..{self.seq_last}, "
                f"t {self.t_first_ns / NS_PER_S:.3f}..{self.t_last_ns / NS_PER_S:.3f} s, "
                f"{', '.join(self.messages)}")


@dataclass(frozen=True)
class CanGap:
    """Consecutive CAN frames of one id sent and not received (or received, not sent)."""

    bus: str
    direction: str  # "sim->fsw" or "fsw->sim"
    kind: str  # "missing" (sent, not received) or "unexpected" (received, never sent)
    can_id: int
    device: str  # harness device the frame belongs to ("?" if unknown)
    count: int
    t_first_ns: int  # simulation time of the frames [ns]
    t_last_ns: int

    def describe(self) -> str:
        return (f"CAN {self.bus} {self.direction} {self.kind}: {self.count} frame(s) id "
                f"0x{self.can_id:08X} ({self.device}) t {self.t_first_ns / NS_PER_S:.3f}.."
                f"{self.t_last_ns / NS_PER_S:.3f} s")


@dataclass
class ReconcileReport:
    """What :func:`reconcile_run` found (see the module docstring)."""

    run_dir: str
    downlink: dict[str, int] = field(default_factory=dict)
    downlink_gaps: list[DownlinkGap] = field(default_factory=list)
    archive_gaps: list[dict[str, int]] = field(default_factory=list)
    can: dict[str, dict[str, dict[str, int]]] = field(default_factory=dict)
    can_gaps: list[CanGap] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    downlink_checked: bool = False
    can_checked: bool = False

    @property
    def lost(self) -> int:
        """Frames lost (downlink and CAN; unexpected CAN frames count too)."""
        n = sum(g.count for g in self.downlink_gaps) + sum(g.count for g in self.can_gaps)
        if not self.downlink_checked:
            n += sum(g["missing"] for g in self.archive_gaps)
        return n

    @property
    def checked(self) -> bool:
        return self.downlink_checked or self.can_checked or bool(self.downlink)

    @property
    def ok(self) -> bool:
        """True when something was reconciled and nothing was lost."""
        return self.checked and self.lost == 0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ok"] = self.ok
        d["lost"] = self.lost
        return d

    def format(self) -> str:
        """Human-readable report."""
        out = [f"reconcile {self.run_dir}"]
        dl = self.downlink
        if dl:
            out.append(
                f"  downlink: made {dl.get('made', 0)}, handed to the link "
                f"{dl.get('handed', 0)}, archived {dl.get('archived', 0)}, matched "
                f"{dl.get('matched', 0)}, lost {dl.get('lost', 0)}, reordered "
                f"{dl.get('reordered', 0)}, archived but not in the FSW log "
                f"{dl.get('unknown', 0)}")
        for g in self.downlink_gaps:
            out.append("    " + g.describe())
        if self.archive_gaps:
            out.append(f"  archive sequence gaps (ground accounting): {len(self.archive_gaps)}")
            for a in self.archive_gaps[:20]:
                out.append(f"    t {a['t_ns'] / NS_PER_S:.3f} s sys {a['sysid']}/{a['compid']}"
                           f": expected seq {a['expected']} got {a['got']} "
                           f"({a['missing']} missing)")
        for bus, dirs in sorted(self.can.items()):
            for d, c in sorted(dirs.items()):
                out.append(f"  CAN {bus} {d}: sent {c['sent']}, received {c['received']}, "
                           f"matched {c['matched']}, missing {c['missing']}, unexpected "
                           f"{c['unexpected']}, receive - send time "
                           f"{c['latency_min_ns'] / 1e6:.1f}..{c['latency_max_ns'] / 1e6:.1f} ms")
        for cg in self.can_gaps:
            out.append("    " + cg.describe())
        for n in self.notes:
            out.append(f"  note: {n}")
        verdict = ("NOTHING LOST" if self.ok else
                   "NOTHING TO RECONCILE" if not self.checked else f"LOST {self.lost}")
        out.append(f"  result: {verdict}")
        return "\n".join(out)


# ---------------------------------------------------------------------- matching
def match_in_order(sent: Sequence[Any], received: Iterable[Any],
                   lookahead: int = LOOKAHEAD,
                   max_far_searches: int = 1000) -> tuple[list[int], list[int], int]:
    """Match ``received`` as a subsequence of ``sent`` (keys compared with ``==``).

    Greedy in order: each received key is looked for ahead of the last match, first
    within ``lookahead`` entries, then (at most ``max_far_searches`` times, so that a
    stream of foreign frames stays cheap) in the whole rest (an outage longer than the
    window). The sent entries skipped are missing unless a later received key matches
    one of them (a reordering). Returns ``(missing, unexpected, reordered)``: indices
    into ``sent`` never received, indices into ``received`` never sent, and the number
    of reordered matches.
    """
    pos = 0
    n = len(sent)
    far = 0
    skipped: dict[Any, list[int]] = defaultdict(list)
    unexpected: list[int] = []
    reordered = 0
    missing_set: set[int] = set()
    for j, key in enumerate(received):
        k = -1
        end = min(n, pos + lookahead)
        if pos < n and sent[pos] == key:  # the usual case: the next one
            k = pos
        else:
            try:
                k = sent.index(key, pos, end)
            except ValueError:
                if end < n and far < max_far_searches:
                    far += 1
                    try:
                        k = sent.index(key, end, n)
                    except ValueError:
                        k = -1
        if k >= 0:
            for i in range(pos, k):
                skipped[sent[i]].append(i)
                missing_set.add(i)
            pos = k + 1
            continue
        cand = skipped.get(key)
        if cand:
            missing_set.discard(cand.pop(0))
            reordered += 1
            continue
        unexpected.append(j)
    missing = sorted(missing_set) + list(range(pos, n))
    return missing, unexpected, reordered


def _runs(idx: Iterable[int]) -> list[tuple[int, int]]:
    """Consecutive runs [(first, last)] of sorted integers."""
    out: list[tuple[int, int]] = []
    for i in idx:
        if out and i == out[-1][1] + 1:
            out[-1] = (out[-1][0], i)
        else:
            out.append((i, i))
    return out


# ---------------------------------------------------------------------- downlink
def _archive_keys(db: Path, sysid: int, compid: int) -> Iterator[int]:
    """Frame keys (:func:`fsw.comms.downlink_log.frame_key`) of the archived frames of
    one MAVLink system/component, in receive order (streamed: a soak archive is big)."""
    from fsw.comms.downlink_log import frame_fields, frame_key

    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise ReconcileError(f"archive {db}: {exc}") from None
    try:
        cur = con.execute("SELECT data FROM frames WHERE sysid = ? AND compid = ? "
                          "ORDER BY rx_index", (sysid, compid))
        for (data,) in cur:
            try:
                yield frame_key(*frame_fields(bytes(data)))
            except (ValueError, IndexError):
                yield -1  # unparseable: shows as unexpected
    except sqlite3.Error as exc:
        raise ReconcileError(f"archive {db}: {exc}") from None
    finally:
        con.close()


def _archive_gaps(db: Path) -> list[dict[str, int]]:
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            rows = con.execute("SELECT t_ns, rx_index, sysid, compid, expected, got, missing "
                               "FROM gaps ORDER BY rx_index").fetchall()
        finally:
            con.close()
    except sqlite3.Error as exc:
        raise ReconcileError(f"archive {db}: {exc}") from None
    keys = ("t_ns", "rx_index", "sysid", "compid", "expected", "got", "missing")
    return [dict(zip(keys, (int(x) for x in r), strict=True)) for r in rows]


def _msg_names() -> dict[int, str]:
    from icd import dialect

    ml = dialect.load()
    return {int(k): str(getattr(v, "msgname", getattr(v, "name", k)))
            for k, v in ml.mavlink_map.items()}


def reconcile_downlink(report: ReconcileReport, sent_log: Path, archive: Path) -> None:
    """Fill ``report.downlink`` and ``report.downlink_gaps`` (see the module docstring)."""
    from fsw.comms.downlink_log import FATES, read_downlink_log

    try:
        rec = read_downlink_log(sent_log)
    except (OSError, ValueError) as exc:
        raise ReconcileError(f"downlink log {sent_log}: {exc}") from None
    if rec.bad_lines:
        report.notes.append(f"downlink log: {rec.bad_lines} unreadable line(s) ignored "
                            "(a killed FSW's last buffered second is not in the log)")
    ids = {(b["sysid"], b["compid"]) for b in rec.boots} or {(1, 1)}
    if len(ids) > 1:
        raise ReconcileError(f"downlink log {sent_log}: several MAVLink ids {sorted(ids)}")
    sysid, compid = next(iter(ids))
    handed = rec.handed_index()
    keys = array("Q", (rec.key[i] for i in handed))
    archived = [0]

    def counted(it: Iterator[int]) -> Iterator[int]:
        for k in it:
            archived[0] += 1
            yield k

    missing, unexpected, reordered = match_in_order(keys, counted(
        _archive_keys(archive, sysid, compid)))
    miss_set = set(missing)
    last_matched = next((i for i in range(len(handed) - 1, -1, -1) if i not in miss_set), -1)
    lost_ids: dict[int, str] = {}  # index into the log's frames -> reason
    for i in missing:
        lost_ids[handed[i]] = "tail" if i > last_matched else "link"
    handed_codes = {FATES.index("tx"), FATES.index("backlog")}
    for k, code in enumerate(rec.fate):
        if code not in handed_codes:
            fate = FATES[code]
            lost_ids[k] = REASONS.get(fate, fate)
    names = _msg_names() if lost_ids else {}
    gaps: list[DownlinkGap] = []
    run: list[int] = []

    def close_run() -> None:
        if not run:
            return
        fs = [rec.frame(k) for k in run]
        msgs = tuple(sorted({names.get(f.msgid, str(f.msgid)) for f in fs}))
        gaps.append(DownlinkGap(lost_ids[run[0]], fs[0].boot, fs[0].n, fs[-1].n, len(fs),
                                fs[0].seq, fs[-1].seq, msgs, fs[0].t_ns, fs[-1].t_ns))
        run.clear()

    for k in sorted(lost_ids):
        if run and (k != run[-1] + 1 or lost_ids[k] != lost_ids[run[-1]]):
            close_run()
        run.append(k)
    close_run()
    cut = [b for b, ended in enumerate(rec.ended) if not ended]
    if cut or rec.bad_lines:
        # the frames the log lost cannot be checked: at least one per cut boot, or the
        # archived frames the log does not know, whichever is more
        b = cut[-1] if cut else len(rec.boots) - 1
        in_boot = [k for k in range(len(rec)) if rec.boot[k] == b]
        n0 = len(in_boot)
        count = max(len(unexpected), len(cut), 1)
        t_last = rec.t_ns[in_boot[-1]] if in_boot else 0
        gaps.append(DownlinkGap("log_cut", b, n0, n0 + count - 1, count, 0, 0,
                                ("unlogged",), t_last, t_last))
        report.notes.append(
            f"downlink log cut in boot(s) {cut or [b]} (no clean end: the FSW was killed "
            f"or crashed; {rec.bad_lines} torn line(s)): frames after its last flush are "
            "unaccounted and counted as lost")
    report.downlink_gaps = gaps
    report.downlink = {
        "boots": len(rec.boots), "made": len(rec), "handed": len(handed),
        "archived": archived[0], "matched": len(handed) - len(missing),
        "lost": len(lost_ids), "reordered": reordered, "unknown": len(unexpected),
        "cut_boots": len(cut),
    }
    if unexpected:
        report.notes.append(f"{len(unexpected)} archived frame(s) of sys {sysid}/{compid} are "
                            "not in the downlink log (another FSW, or its log was cut)")
    report.downlink_checked = True


# ---------------------------------------------------------------------- CAN
def _read_asc(path: Path) -> tuple[list[tuple[int, int, bytes]], list[tuple[int, int, bytes]]]:
    """(tx, rx) frames of a CAN log: (t_ns, can id, data)."""
    import can

    tx: list[tuple[int, int, bytes]] = []
    rx: list[tuple[int, int, bytes]] = []
    try:
        with can.LogReader(str(path)) as reader:
            for msg in reader:
                if msg.is_error_frame:
                    continue
                item = (round(float(msg.timestamp) * NS_PER_S), int(msg.arbitration_id),
                        bytes(msg.data))
                (rx if msg.is_rx else tx).append(item)
    except (OSError, ValueError) as exc:
        raise ReconcileError(f"CAN log {path}: {exc}") from None
    return tx, rx


def _can_device(harness: Any, bus: str, can_id: int, csp_version: int) -> str:
    from drivers.canlog import harness_nodes
    from drivers.csp.cfp import cfp1_fields, cfp2_fields

    nodes = harness_nodes(harness, bus)
    if csp_version == 1:
        src, dst = cfp1_fields(can_id)[:2]
    else:
        _, dst, src = cfp2_fields(can_id)[:3]
    for a in (src, dst):
        if a in nodes:
            return nodes[a][0]
    return "?"


def reconcile_can_bus(report: ReconcileReport, bus: str, sim_log: Path, fsw_log: Path,
                      harness: Any, tolerance_ns: int, csp_version: int = 1) -> None:
    """Reconcile one CAN bus's two logs into ``report.can[bus]`` and ``report.can_gaps``."""
    sim_tx, sim_rx = _read_asc(sim_log)
    fsw_tx, fsw_rx = _read_asc(fsw_log)
    report.can[bus] = {}
    for direction, sent, got in (("sim->fsw", sim_tx, fsw_rx), ("fsw->sim", fsw_tx, sim_rx)):
        by_id_s: dict[int, list[tuple[int, bytes]]] = defaultdict(list)
        by_id_r: dict[int, list[tuple[int, bytes]]] = defaultdict(list)
        for t, cid, data in sent:
            by_id_s[cid].append((t, data))
        for t, cid, data in got:
            by_id_r[cid].append((t, data))
        counts = {"sent": len(sent), "received": len(got), "matched": 0, "missing": 0,
                  "unexpected": 0, "latency_min_ns": 0, "latency_max_ns": 0}
        lat: list[int] = []
        for cid in sorted(set(by_id_s) | set(by_id_r)):
            s, r = by_id_s.get(cid, []), by_id_r.get(cid, [])
            missing, unexpected, _ = match_in_order([d for _, d in s], [d for _, d in r])
            miss_set, unexp_set = set(missing), set(unexpected)
            # pair the matched ones in order and check their time stamps
            ms = [i for i in range(len(s)) if i not in miss_set]
            mr = [j for j in range(len(r)) if j not in unexp_set]
            late_s: list[int] = []
            late_r: list[int] = []
            for i, j in zip(ms, mr, strict=False):
                dt = r[j][0] - s[i][0]
                if abs(dt) > tolerance_ns:
                    late_s.append(i)
                    late_r.append(j)
                else:
                    lat.append(dt)
            all_missing = sorted(miss_set | set(late_s))
            all_unexp = sorted(unexp_set | set(late_r))
            counts["matched"] += len(s) - len(all_missing)
            counts["missing"] += len(all_missing)
            counts["unexpected"] += len(all_unexp)
            if all_missing or all_unexp:
                dev = _can_device(harness, bus, cid, csp_version)
                for kind, lst, src in (("missing", all_missing, s),
                                       ("unexpected", all_unexp, r)):
                    for a, b in _runs(lst):
                        report.can_gaps.append(CanGap(bus, direction, kind, cid, dev,
                                                      b - a + 1, src[a][0], src[b][0]))
        if lat:
            counts["latency_min_ns"], counts["latency_max_ns"] = min(lat), max(lat)
        report.can[bus][direction] = counts
    report.can_checked = True


# ---------------------------------------------------------------------- run
def reconcile_run(run_dir: Path, *, archive: Path | None = None,
                  sent_log: Path | None = None, sim_can_dir: Path | None = None,
                  fsw_can_dir: Path | None = None, harness_path: str | Path | None = None,
                  can_tolerance_ns: int = NS_PER_S, csp_version: int = 1) -> ReconcileReport:
    """Reconcile one run (see the module docstring).

    Defaults follow the supervisor's run directory: ``<run>/ground.sqlite``,
    ``<run>/fsw_store/downlink.jsonl``, the simulator's CAN logs in ``<run>/`` and
    the FSW's in ``<run>/fsw_can/``. A missing piece is skipped with a note.

    :param can_tolerance_ns: largest |receive - send| simulation time of a matched
        CAN frame [ns]; a frame further off counts as lost (and the one received as
        unexpected).
    :raises ReconcileError: a log or the archive is unreadable; ``FileNotFoundError``
        when ``run_dir`` does not exist.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run directory {run_dir} does not exist")
    archive = archive or run_dir / "ground.sqlite"
    sent_log = sent_log or run_dir / "fsw_store" / "downlink.jsonl"
    sim_can_dir = sim_can_dir or run_dir
    fsw_can_dir = fsw_can_dir or run_dir / "fsw_can"
    rep = ReconcileReport(str(run_dir))
    if archive.exists():
        rep.archive_gaps = _archive_gaps(archive)
        if sent_log.exists():
            reconcile_downlink(rep, sent_log, archive)
        else:
            rep.notes.append(f"no downlink log {sent_log}: downlink checked only by the "
                             "archive's sequence-gap accounting")
            rep.downlink = {"archived": sum(1 for _ in _archive_keys(archive, 1, 1))}
    else:
        rep.notes.append(f"no archive {archive}: downlink not reconciled")
    sim_logs = {p.stem: p for p in sorted(Path(sim_can_dir).glob("*.asc"))}
    fsw_logs = {p.stem: p for p in sorted(Path(fsw_can_dir).glob("*.asc"))}
    if sim_logs or fsw_logs:
        from vleo_hil.harness import load_harness

        harness = load_harness(harness_path)
        for bus in sorted(set(sim_logs) | set(fsw_logs)):
            if bus not in sim_logs or bus not in fsw_logs:
                side = "simulator" if bus not in sim_logs else "FSW"
                rep.notes.append(f"CAN bus {bus}: no {side} log, not reconciled")
                continue
            reconcile_can_bus(rep, bus, sim_logs[bus], fsw_logs[bus], harness,
                              can_tolerance_ns, csp_version)
    else:
        rep.notes.append("no CAN logs (up --can-log, fsw --can-log): CAN not reconciled")
    return rep


# ---------------------------------------------------------------------- CLI
def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``vleo-hil reconcile RUN_DIR [--json]``."""
    p = subparsers.add_parser(
        "reconcile", help="end-of-run check: FSW downlink log vs ground archive, CAN logs "
                          "of the simulator vs the FSW; exit 1 if anything was lost")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--archive", type=Path, help="ground archive (default RUN_DIR/ground.sqlite)")
    p.add_argument("--sent-log", type=Path,
                   help="FSW downlink log (default RUN_DIR/fsw_store/downlink.jsonl)")
    p.add_argument("--sim-can", type=Path, metavar="DIR",
                   help="simulator CAN logs (default RUN_DIR)")
    p.add_argument("--fsw-can", type=Path, metavar="DIR",
                   help="FSW CAN logs (default RUN_DIR/fsw_can)")
    p.add_argument("--harness", metavar="FILE", help="harness TOML of the run (default: packaged)")
    p.add_argument("--can-tolerance", type=float, default=1.0, metavar="S",
                   help="largest send-to-receive simulation time of a CAN frame (default 1 s)")
    p.add_argument("--csp-version", type=int, choices=(1, 2), default=1)
    p.set_defaults(func=_cmd_reconcile)


def _cmd_reconcile(args: argparse.Namespace) -> int:
    try:
        rep = reconcile_run(args.run_dir, archive=args.archive, sent_log=args.sent_log,
                            sim_can_dir=args.sim_can, fsw_can_dir=args.fsw_can,
                            harness_path=args.harness,
                            can_tolerance_ns=round(args.can_tolerance * NS_PER_S),
                            csp_version=args.csp_version)
    except (ReconcileError, FileNotFoundError) as exc:
        print(f"reconcile: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(rep.to_dict(), indent=2) if args.json else rep.format())
    if not rep.checked:
        return 2
    return 0 if rep.ok else 1


__all__ = ["CanGap", "DownlinkGap", "ReconcileError", "ReconcileReport", "add_commands",
           "match_in_order", "reconcile_can_bus", "reconcile_downlink", "reconcile_run"]
