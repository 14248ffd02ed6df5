"""Ground ingest load test: a synthetic MAVLink sender at 1,000 and 5,000 msg/s.

Usage: ``.venv/bin/python benchmarks/bench_ground.py [--seconds 60] [--rates 1000 5000]``

For each rate a sender *process* sends one MAVLink 2 frame per datagram (the
SpacecraftLink's pattern: ATTITUDE_QUATERNION, VLEO_TM_POINT, VLEO_ABEP, 1 Hz
HEARTBEAT) to a ground started with :func:`ground.app.run_ground` (console on,
SQLite archive in a temporary directory). Every frame's ``t_ns``/``time_boot_ms``
is the sender's elapsed time, so the ingest lag is ``sender time - newest
ingested sample time`` read from ``/api/snapshot`` twice a second.

Reported: frames sent / received / lost (sequence gaps), archive rows, lag
(mean, p95, max) and drain time after the sender stops. Also, in the same run,
the ground's offline ingest throughput as a ratio to pymavlink's bare parse
rate of the same frames (the baseline).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import socket
import statistics
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ground.app import GroundConfig, run_ground
from ground.archive import Archive
from ground.station import GroundStation
from icd import dialect
from icd import teledict as td


def _frame_maker() -> Any:
    ml = dialect.load()
    mav = ml.MAVLink(None, srcSystem=1, srcComponent=1)
    ch = td.CHANNEL_ID["power.solar_W"]

    def make(i: int, t_ns: int) -> bytes:
        k = i % 4
        if k == 0:
            mm = mav.attitude_quaternion_encode(t_ns // 1_000_000, 1.0, 0, 0, 0, 1e-3, 0, 0)
        elif k == 1:
            mm = ml.MAVLink_vleo_tm_point_message(t_ns, ch, i, 50.0)
        elif k == 2:
            mm = ml.MAVLink_vleo_abep_message(t_ns, 1500.0, 1, 1500.0, 0.01, 30.0, 1, 0)
        else:
            mm = mav.attitude_quaternion_encode(t_ns // 1_000_000, 1.0, 0, 0, 0, 2e-3, 0, 0)
        b = bytes(mm.pack(mav))
        mav.seq = (mav.seq + 1) & 0xFF
        return b

    return make, mav, ml


def _sender(port: int, rate: float, seconds: float, out: Any) -> None:
    make, mav, _ml = _frame_maker()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0 = time.monotonic()
    i = 0
    next_hb = 0.0
    while True:
        el = time.monotonic() - t0
        if el >= seconds:
            break
        due = int(el * rate)
        while i < due:
            s.sendto(make(i, int(el * 1e9)), ("127.0.0.1", port))
            i += 1
        if el >= next_hb:
            hb = mav.heartbeat_encode(0, 0, 1, 3, 4)
            s.sendto(bytes(hb.pack(mav)), ("127.0.0.1", port))
            mav.seq = (mav.seq + 1) & 0xFF
            next_hb += 1.0
        time.sleep(0.005)
    out.put({"sent_frames": i + int(next_hb), "t0": t0, "seconds": seconds})


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = int(s.getsockname()[1])
    s.close()
    return p


def run_rate(rate: float, seconds: float) -> dict[str, Any]:
    tmp = Path(tempfile.mkdtemp())
    port = _free_port()
    events: list[str] = []
    stop = threading.Event()
    cfg = GroundConfig(mavlink_listen=("127.0.0.1", port), fsw_addr=("127.0.0.1", _free_port()),
                       http_addr=("127.0.0.1", 0), archive_url=f"sqlite:///{tmp}/g.sqlite",
                       key_file=None, station=None, token="bench")
    res: dict[str, Any] = {}
    th = threading.Thread(target=lambda: res.setdefault("stats", run_ground(cfg, stop,
                                                                            events.append)))
    th.start()
    while not any("console:" in e for e in events):
        time.sleep(0.02)
    base = next(e for e in events if "console:" in e).split()[-1].split("/?")[0]

    def snap() -> dict[str, Any]:
        req = urllib.request.Request(base + "/api/snapshot",
                                     headers={"Authorization": "Bearer bench"})
        with urllib.request.urlopen(req, timeout=10) as r:
            return json.loads(r.read())

    q: Any = mp.Queue()
    p = mp.Process(target=_sender, args=(port, rate, seconds, q))
    p.start()
    lags = []  # (monotonic time of the snapshot, newest ingested sample time [s])
    while p.is_alive():
        s = snap()
        lags.append((time.monotonic(), s["t_ns"] / 1e9))
        time.sleep(0.5)
    info = q.get()
    p.join()
    # sender and ground share the host's monotonic clock: lag = sender elapsed - newest t
    lag_s = [(w - info["t0"]) - tn for w, tn in lags if tn > 0 and w - info["t0"] < seconds]
    t_stop = time.monotonic()
    while True:
        s = snap()
        if s["link"]["messages_total"] >= info["sent_frames"] or time.monotonic() - t_stop > 30:
            break
        time.sleep(0.05)
    drain_s = time.monotonic() - t_stop
    stop.set()
    th.join()
    stats = res["stats"]
    arch = Archive(cfg.archive_url)
    out = {
        "rate_msgps": rate, "seconds": seconds, "sent": info["sent_frames"],
        "achieved_msgps": info["sent_frames"] / seconds,
        "received": stats.messages_total, "lost": info["sent_frames"] - stats.messages_total,
        "gaps": stats.gaps, "frames_missing": stats.frames_missing,
        "archived_frames": arch.count("frames"), "archived_samples": arch.count("samples"),
        "lag_mean_s": statistics.fmean(lag_s) if lag_s else None,
        "lag_p95_s": sorted(lag_s)[int(0.95 * (len(lag_s) - 1))] if lag_s else None,
        "lag_max_s": max(lag_s) if lag_s else None, "drain_s": drain_s,
    }
    arch.close()
    return out


def offline_ratio(n: int = 20000) -> dict[str, float]:
    make, _, ml = _frame_maker()
    frames = [make(i, i * 1_000_000) for i in range(n)]
    rx = ml.MAVLink(None)
    t = time.perf_counter()
    for f in frames:
        rx.parse_buffer(f)
    base = n / (time.perf_counter() - t)
    st = GroundStation(Archive("sqlite://:memory:"), None, ("127.0.0.1", 9), None)
    t = time.perf_counter()
    for f in frames:
        st.ingest(f)
    st.archive.flush()
    ours = n / (time.perf_counter() - t)
    return {"pymavlink_parse_msgps": base, "ground_ingest_msgps": ours,
            "ratio_vs_parse": ours / base}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0,
                    help="per rate (60 for the docs/ground.md table)")
    ap.add_argument("--rates", type=float, nargs="+", default=[1000.0, 5000.0])
    a = ap.parse_args()
    print(json.dumps(offline_ratio(), indent=1))
    for r in a.rates:
        print(json.dumps(run_rate(r, a.seconds), indent=1), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
