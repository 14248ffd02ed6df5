"""End-of-run reconciliation on a real run of the three processes, and on the same logs
with frames removed, corrupted or delayed by the test: each removal is found and located."""

from __future__ import annotations

import json
import os
import re
import shutil
import sqlite3
import subprocess
import sys
from itertools import count
from pathlib import Path

import can
import pytest

from drivers.csp.cfp import cfp1_fields
from drivers.errors import RejectCounters
from drivers.links import open_links
from fsw.comms.downlink_log import read_downlink_log
from fsw.device_io import DeviceIO
from icd import dialect
from testbed import reconcile as rc
from testbed.cli import main as cli_main
from vleo_hil.harness import load_harness, parse_harness
from vleo_hil.zenoh_session import ZenohSettings

NS = 1_000_000_000
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def real_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`vleo-hil up --lockstep --duration 10 --fidelity fast --can-log`: the real processes."""
    cwd = tmp_path_factory.mktemp("run")  # the signing key goes to <cwd>/secrets
    run = cwd / "r"
    proc = subprocess.run(
        [sys.executable, "-m", "testbed.cli", "up", "--lockstep", "--duration", "10",
         "--fidelity", "fast", "--aero", "flat", "--can-log", "--run-dir", str(run),
         "--no-console", "--quiet"],
        cwd=cwd, capture_output=True, text=True, timeout=180,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return run


def _copy(run: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "copy"
    shutil.copytree(run, dst)
    return dst


def _archived(run: Path) -> list[tuple[int, int, int]]:
    """(rx_index, seq, msgid) of the FSW's archived frames."""
    con = sqlite3.connect(run / "ground.sqlite")
    rows = con.execute("SELECT rx_index, seq, msgid FROM frames WHERE sysid = 1 "
                       "ORDER BY rx_index").fetchall()
    con.close()
    return [(int(a), int(b), int(c)) for a, b, c in rows]


def _delete_rx(run: Path, rx: list[int]) -> None:
    con = sqlite3.connect(run / "ground.sqlite")
    con.executemany("DELETE FROM frames WHERE rx_index = ?", [(i,) for i in rx])
    con.commit()
    con.close()


def _names(msgids: list[int]) -> tuple[str, ...]:
    ml = dialect.load()
    return tuple(sorted({ml.mavlink_map[i].msgname for i in msgids}))


# ---------------------------------------------------------------------- the real run
def test_real_run_reconciles_with_nothing_lost(real_run: Path) -> None:
    rep = rc.reconcile_run(real_run)
    assert rep.ok and rep.lost == 0, rep.format()
    summary = json.loads((real_run / "summary.json").read_text())
    # counts against what the processes themselves reported
    assert rep.downlink["archived"] == summary["ground"]["messages_total"]
    assert rep.downlink["made"] == rep.downlink["matched"] == summary["fsw"]["link"]["made"]
    can0 = rep.can["can0"]
    assert can0["sim->fsw"]["sent"] == summary["sim"]["frames_tx"]["can0"]
    assert can0["fsw->sim"]["sent"] == summary["fsw"]["frames_tx"]["can0"]
    assert can0["sim->fsw"]["matched"] == summary["fsw"]["frames_rx"]["can0"]
    assert can0["fsw->sim"]["matched"] == summary["sim"]["frames_rx"]["can0"]
    assert rep.archive_gaps == []
    # both sides stamp a frame with the tick it was sent in: no latency in lockstep
    assert can0["sim->fsw"]["latency_min_ns"] == can0["sim->fsw"]["latency_max_ns"] == 0
    assert can0["fsw->sim"]["latency_min_ns"] == can0["fsw->sim"]["latency_max_ns"] == 0


def test_cli_exit_codes(real_run: Path, tmp_path: Path,
                        capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["reconcile", str(real_run), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] is True and out["lost"] == 0
    run = _copy(real_run, tmp_path)
    _delete_rx(run, [_archived(run)[50][0]])
    assert cli_main(["reconcile", str(run)]) == 1
    assert "LOST 1" in capsys.readouterr().out
    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli_main(["reconcile", str(empty)]) == 2
    assert cli_main(["reconcile", str(tmp_path / "nope")]) == 2


# ---------------------------------------------------------------------- downlink removals
def test_frames_removed_from_the_archive_are_found_and_located(real_run: Path,
                                                               tmp_path: Path) -> None:
    run = _copy(real_run, tmp_path)
    arch = _archived(run)
    sent = read_downlink_log(run / "fsw_store" / "downlink.jsonl").frames
    lo, hi = 300, 306  # positions among the FSW's archived frames = its frame numbers
    _delete_rx(run, [arch[i][0] for i in range(lo, hi + 1)])
    rep = rc.reconcile_run(run)
    assert not rep.ok and rep.lost == hi - lo + 1
    assert len(rep.downlink_gaps) == 1
    g = rep.downlink_gaps[0]
    assert (g.reason, g.boot, g.n_first, g.n_last, g.count) == ("link", 0, lo, hi, 7)
    assert (g.seq_first, g.seq_last) == (arch[lo][1], arch[hi][1]) == (lo & 0xFF, hi & 0xFF)
    assert g.messages == _names([arch[i][2] for i in range(lo, hi + 1)])
    assert (g.t_first_ns, g.t_last_ns) == (sent[lo].t_ns, sent[hi].t_ns)
    assert rep.can_gaps == []


def test_lost_end_of_the_downlink_is_a_tail_gap(real_run: Path, tmp_path: Path) -> None:
    run = _copy(real_run, tmp_path)
    arch = _archived(run)
    _delete_rx(run, [r[0] for r in arch[-5:]])
    rep = rc.reconcile_run(run)
    assert [(g.reason, g.count, g.n_last) for g in rep.downlink_gaps] == [
        ("tail", 5, len(arch) - 1)]


def test_store_overflow_is_classed_as_dropped_on_board(real_run: Path, tmp_path: Path) -> None:
    run = _copy(real_run, tmp_path)
    arch = _archived(run)
    n = 123
    with (run / "fsw_store" / "downlink.jsonl").open("a") as f:
        f.write(json.dumps({"ev": "overflow", "n": n, "t_ns": 9 * NS}) + "\n")
    _delete_rx(run, [arch[n][0]])
    rep = rc.reconcile_run(run)
    assert [(g.reason, g.n_first, g.count) for g in rep.downlink_gaps] == [
        ("store_overflow", n, 1)]
    assert rep.downlink["unknown"] == 0


def test_without_a_downlink_log_the_archive_gap_table_decides(real_run: Path,
                                                             tmp_path: Path) -> None:
    run = _copy(real_run, tmp_path)
    (run / "fsw_store" / "downlink.jsonl").unlink()
    rep = rc.reconcile_run(run)
    assert rep.ok and any("no downlink log" in n for n in rep.notes)
    con = sqlite3.connect(run / "ground.sqlite")
    con.execute("INSERT INTO gaps VALUES (5000000000, 77, 1, 1, 12, 15, 3)")
    con.commit()
    con.close()
    rep = rc.reconcile_run(run)
    assert not rep.ok and rep.lost == 3


# ---------------------------------------------------------------------- CAN removals
_LINE = re.compile(r"^\s*(\d+\.\d+)\s+\d+\s+([0-9A-Fa-f]+)x\s+(Rx|Tx)\s+d\s+\d+\s*(.*)$")


def _frame_lines(path: Path, direction: str) -> list[int]:
    lines = path.read_text().splitlines()
    return [i for i, t in enumerate(lines) if (m := _LINE.match(t)) and m.group(3) == direction]


def _device_of(can_id: int) -> str:
    h = load_harness(None)
    src, dst = cfp1_fields(can_id)[:2]
    by_addr = {d.address: d.name for d in h.devices.values() if d.address is not None}
    return by_addr.get(src) or by_addr[dst]


def test_can_frame_removed_on_the_fsw_side_is_found(real_run: Path, tmp_path: Path) -> None:
    run = _copy(real_run, tmp_path)
    log = run / "fsw_can" / "can0.asc"
    lines = log.read_text().splitlines()
    k = _frame_lines(log, "Rx")[777]
    m = _LINE.match(lines[k])
    assert m is not None
    t_ns, can_id = round(float(m.group(1)) * NS), int(m.group(2), 16)
    del lines[k]
    log.write_text("\n".join(lines) + "\n")
    rep = rc.reconcile_run(run)
    assert rep.lost == 1 and rep.downlink_gaps == []
    (g,) = rep.can_gaps
    assert (g.bus, g.direction, g.kind, g.can_id, g.count) == ("can0", "sim->fsw", "missing",
                                                               can_id, 1)
    assert g.device == _device_of(can_id)
    # the gap is located at the simulator's send time, which the FSW's log agrees with
    assert rep.can["can0"]["sim->fsw"]["latency_min_ns"] == 0
    assert g.t_first_ns == g.t_last_ns == t_ns
    assert rep.can["can0"]["sim->fsw"]["missing"] == 1


def test_can_frame_the_simulator_never_sent_is_unexpected(real_run: Path,
                                                         tmp_path: Path) -> None:
    run = _copy(real_run, tmp_path)
    log = run / "can0.asc"  # the simulator's log: remove one frame it sent
    lines = log.read_text().splitlines()
    k = _frame_lines(log, "Tx")[2500]
    m = _LINE.match(lines[k])
    assert m is not None
    del lines[k]
    log.write_text("\n".join(lines) + "\n")
    rep = rc.reconcile_run(run)
    (g,) = rep.can_gaps
    assert (g.direction, g.kind, g.can_id) == ("sim->fsw", "unexpected", int(m.group(2), 16))
    # located at the FSW's receive stamp, the simulator's send time (same tick)
    assert g.t_first_ns == round(float(m.group(1)) * NS)


def test_corrupted_and_late_frames_are_found(real_run: Path, tmp_path: Path) -> None:
    run = _copy(real_run, tmp_path)
    log = run / "can0.asc"  # simulator side: what it received from the FSW
    lines = log.read_text().splitlines()
    rx = _frame_lines(log, "Rx")
    m1 = _LINE.match(lines[rx[100]])
    m2 = _LINE.match(lines[rx[1000]])
    assert m1 is not None and m2 is not None
    data = m1.group(4).split()
    data[-1] = f"{int(data[-1], 16) ^ 0x01:02X}"  # one flipped bit
    lines[rx[100]] = lines[rx[100]][: m1.start(4)] + " ".join(data)
    late = float(m2.group(1)) + 5.0  # received 5 s of simulation time after it was sent
    lines[rx[1000]] = lines[rx[1000]].replace(m2.group(1), f"{late:.6f}", 1)
    log.write_text("\n".join(lines) + "\n")
    rep = rc.reconcile_run(run)
    got = sorted((g.direction, g.kind, g.can_id, g.count) for g in rep.can_gaps)
    ids = (int(m1.group(2), 16), int(m2.group(2), 16))
    assert got == sorted([("fsw->sim", "missing", ids[0], 1), ("fsw->sim", "unexpected",
                                                               ids[0], 1),
                          ("fsw->sim", "missing", ids[1], 1), ("fsw->sim", "unexpected",
                                                               ids[1], 1)])
    # with a tolerance above the delay, only the corrupted frame remains
    rep = rc.reconcile_run(run, can_tolerance_ns=10 * NS)
    assert sorted(g.can_id for g in rep.can_gaps) == [ids[0], ids[0]]


# ---------------------------------------------------------------------- in process
_channels = count()


def _can_only_harness(tmp_path: Path) -> Path:
    """The packaged harness with the CAN devices only, on a python-can virtual bus."""
    text = Path(load_harness(None).path).read_text()
    blocks = re.split(r"(?m)^(?=\[)", text)
    keep = [b for b in blocks if not (b.startswith("[devices.") and 'bus = "uart' in b)]
    out = "".join(keep).replace('interface = "zenoh"      #',
                                'interface = "virtual"    #', 1)
    out = out.replace('channel = "can0"', f'channel = "h4rec{os.getpid()}_{next(_channels)}"')
    p = tmp_path / "harness.toml"
    p.write_text(out)
    parse_harness(out, str(p))  # valid
    return p


def test_fsw_can_log_from_device_io_in_process(tmp_path: Path) -> None:
    """DeviceIO(can_log_dir=) with the real drivers against a device side that answers
    every request: both logs reconcile, and the counts are the links' own counters."""
    hp = _can_only_harness(tmp_path)
    harness = load_harness(hp)
    settings = ZenohSettings()
    sim_dir, fsw_dir = tmp_path / "run", tmp_path / "run" / "fsw_can"
    dev_links = open_links(harness, "device", settings, RejectCounters(), can_log_dir=sim_dir)
    for dev in harness.devices.values():
        dev_links[dev.bus].port(dev)  # the device ends, as the simulator's emulators open them
    io = DeviceIO(harness, settings, can_log_dir=fsw_dir)
    try:
        for k in range(20):
            t = k * NS // 10
            for link in dev_links.values():
                link.advance(t)
            io.receive(t)
            io.poll_due(t)
            io.command_wheel_torques(t, [1e-4, 0.0, -1e-4, 0.0])
            io.flush()
            for link in dev_links.values():
                link.pump(t, timeout_s=0.05)
                for port in link.ports.values():
                    for pkt in port.receive():
                        port.send(bytes(range(24)), pkt.port)  # an answer of 4 frames
        io.receive(2 * NS)
        fsw_tx, fsw_rx = io.tx_counts()["can0"], io.rx_counts()["can0"]
        sim_tx, sim_rx = dev_links["can0"].tx_count, dev_links["can0"].rx_count
    finally:
        io.close()
        for link in dev_links.values():
            link.close()
    assert fsw_tx > 50 and sim_tx > 100
    rep = rc.ReconcileReport(str(sim_dir))
    rc.reconcile_can_bus(rep, "can0", sim_dir / "can0.asc", fsw_dir / "can0.asc", harness,
                         NS)
    assert rep.can_gaps == []
    assert rep.can["can0"]["fsw->sim"]["sent"] == fsw_tx
    assert rep.can["can0"]["fsw->sim"]["matched"] == sim_rx
    assert rep.can["can0"]["sim->fsw"]["sent"] == sim_tx
    assert rep.can["can0"]["sim->fsw"]["matched"] == fsw_rx == sim_tx
    with can.LogReader(str(fsw_dir / "can0.asc")) as r:
        assert sum(1 for _ in r) == fsw_tx + fsw_rx


# ---------------------------------------------------------------------- matcher
def test_match_in_order_cases() -> None:
    sent = list("abcdefgh")
    assert rc.match_in_order(sent, list("abcdefgh")) == ([], [], 0)
    assert rc.match_in_order(sent, list("abdefh")) == ([2, 6], [], 0)
    assert rc.match_in_order(sent, list("abdcefgh")) == ([], [], 1)  # c after d
    assert rc.match_in_order(sent, list("abXcdefgh")) == ([], [2], 0)
    assert rc.match_in_order(sent, list("abc")) == ([3, 4, 5, 6, 7], [], 0)
    assert rc.match_in_order(list("aaaa"), list("aa")) == ([2, 3], [], 0)


# ---------------------------------------------------------------------- soak
@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_one_hour_soak_loses_nothing_and_memory_stays_flat(tmp_path: Path) -> None:
    """benchmarks/soak.py for 1 simulated hour at full fidelity: nothing lost, and no
    process's RSS grows by more than 30 MB from the 20-minute sample to the end (the
    ground's bounded buffers - 200,000 console samples, 20,000 track points - fill in
    the first half hour; a leak of one object per frame would be ~40 MB per hour)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("vleo_soak_bench",
                                                  ROOT / "benchmarks" / "soak.py")
    assert spec is not None and spec.loader is not None
    soak = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = soak  # dataclasses look their module up
    spec.loader.exec_module(soak)
    (tmp_path / "secrets").mkdir()
    cwd = Path.cwd()
    os.chdir(tmp_path)  # the run's signing key goes to <tmp>/secrets
    try:
        res = soak.run_soak(1.0, tmp_path / "run", sample_s=600.0, fidelity="full",
                            say=lambda s: None)
    finally:
        os.chdir(cwd)
    assert res.exit_code == 0, "\n".join(res.tail)
    assert res.reconcile["ok"] and res.reconcile["lost"] == 0
    assert res.reconcile["downlink"]["matched"] == res.reconcile["downlink"]["made"] > 100_000
    mid = next(s for s in res.samples if s.sim_time_s >= 1200.0)
    end = res.samples[-1]
    assert end.sim_time_s >= 3000.0
    for role in ("supervisor", "sim", "fsw", "ground"):
        assert end.rss_MB[role] - mid.rss_MB[role] < 30.0, (role, mid, end)


def test_match_in_order_across_an_outage_longer_than_the_window() -> None:
    from array import array

    sent = array("Q", range(10_000))
    got = list(range(100)) + list(range(5_000, 10_000))  # 4,900 frames lost in a row
    missing, unexpected, reordered = rc.match_in_order(sent, got, lookahead=1_000)
    assert missing == list(range(100, 5_000)) and unexpected == [] and reordered == 0
    # with far searches exhausted, only the window is searched
    missing, unexpected, _ = rc.match_in_order(sent, got, lookahead=1_000, max_far_searches=0)
    assert unexpected == list(range(100, 5_100))
