"""Figures of a ``vleo-hil up --lockstep`` hold run, from its run directory.

    .venv/bin/vleo-hil up --lockstep --duration 86400 --run-dir DIR --no-console
    .venv/bin/python benchmarks/up_hold_figures.py DIR [--json FILE]

Reads ``DIR/summary.json`` (the supervisor's: reconcile, FSW counters, per-orbit figures)
and ``DIR/ground.sqlite`` (the ground archive: events and telemetry as downlinked) and
prints: simulated time reached and real-time factor; the mode timeline (every "mode A ->
B" event); SAFE entries and filter resets; frames lost (reconcile), device frames
rejected by the FSW drivers, archive gaps; the largest wheel speed after the acquisition
slew (from 600 s after the first NOMINAL, as the slow test
``tests/integration/test_up_hold.py`` counts it) as rpm and share of 6000 rpm; the
estimated VNB pointing error after the slew (rms, max); and the per-orbit lines (residual
torque, peak wheel speed, dipole use). The pass criteria of the issue are printed as
verdicts. A run stopped early (Ctrl-C / SIGINT: the supervisor still reconciles and
writes its summary) is reported to where it got.
"""

from __future__ import annotations

import argparse
import json
import re
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np

RPM_LIMIT = 6000.0
SLEW_S = 600.0
_MODE = re.compile(r"mode (\w+) -> (\w+)")


def _events(db: sqlite3.Connection) -> list[tuple[float, str]]:
    """STATUSTEXT events (t [s], text), the 50-character chunks of one event joined."""
    out: list[tuple[float, str]] = []
    for t_ns, text in db.execute("select t_ns, text from events where kind = 'statustext' "
                                 "order by rx_index"):
        t = t_ns / 1e9
        if out and out[-1][0] == t and len(out[-1][1]) % 50 == 0 and out[-1][1]:
            out[-1] = (t, out[-1][1] + text)
        else:
            out.append((t, text))
    return out


def _channel(db: sqlite3.Connection, name: str) -> tuple[np.ndarray, np.ndarray]:
    rows = db.execute("select s.t_ns, s.value from samples s join channels c on "
                      "c.id = s.channel_id where c.name = ? order by s.t_ns", (name,)
                      ).fetchall()
    a = np.array(rows, dtype=float).reshape(-1, 2)
    return a[:, 0] / 1e9, a[:, 1]


def figures(run_dir: Path) -> dict[str, Any]:
    summary = json.loads((run_dir / "summary.json").read_text())
    db = sqlite3.connect(f"file:{(run_dir / 'ground.sqlite').resolve()}?mode=ro", uri=True)
    try:
        ev = _events(db)
        modes = [(t, m.group(1), m.group(2), e) for t, e in ev if (m := _MODE.search(e))]
        t_nom = next((t for t, _, b, _ in modes if b == "NOMINAL"), None)
        gaps = db.execute("select count(*) from gaps").fetchone()[0]
        after = (t_nom or 0.0) + SLEW_S
        peak_rpm = 0.0
        for i in range(4):
            t, v = _channel(db, f"rw{i}.speed_rpm")
            if t.size and np.any(t > after):
                peak_rpm = max(peak_rpm, float(np.max(np.abs(v[t > after]))))
        t, err = _channel(db, "att.pointing_err_deg")
        m = t > after
    finally:
        db.close()
    f, s, rec = summary["fsw"], summary["sim"], summary.get("reconcile", {})
    res: dict[str, Any] = {
        "sim_time_s": s["sim_time_s"], "wall_time_s": s["wall_time_s"],
        "real_time_factor": s["real_time_factor"],
        "mode_at_end": f["mode"], "t_first_nominal_s": t_nom,
        "mode_timeline": [(t, a, b) for t, a, b, _ in modes],
        "left_nominal_after_acquisition": [e for t, a, _, e in modes
                                           if t_nom is not None and t > t_nom
                                           and a == "NOMINAL"],
        "safe_entries": f["safe_entries"], "nav_resets": f["nav_resets"],
        "saturation_forecasts": len(f["saturation_forecast"]),
        "frames_lost": rec.get("lost"), "reconcile_ok": rec.get("ok"),
        "frames_rejected_fsw": sum(f["rejected"].values()),
        "frames_rejected_sim": sum(s["rejected"].values()), "archive_gaps": gaps,
        "max_wheel_rpm_after_slew": peak_rpm,
        "max_wheel_fraction_after_slew": peak_rpm / RPM_LIMIT,
        "pointing_err_rms_deg_after_slew": float(np.sqrt(np.mean(err[m] ** 2)))
        if m.any() else None,
        "pointing_err_max_deg_after_slew": float(err[m].max()) if m.any() else None,
        "orbits": f["orbits"],
        "command_digest": f["command_digest"],
    }
    res["verdicts"] = {
        "nominal_from_acquisition_to_end": t_nom is not None and f["mode"] == "NOMINAL"
        and not res["left_nominal_after_acquisition"] and f["safe_entries"] == 0,
        "nothing_lost": rec.get("ok") is True and rec.get("lost") == 0 and gaps == 0,
        "wheels_under_half_limit_after_slew": peak_rpm < 0.5 * RPM_LIMIT,
    }
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--json", type=Path, help="write the figures there too")
    a = ap.parse_args()
    res = figures(a.run_dir)
    print(f"{res['sim_time_s']:.0f} s simulated in {res['wall_time_s']:.0f} s wall "
          f"(RTF {res['real_time_factor']:.1f}); first NOMINAL at {res['t_first_nominal_s']} s;"
          f" mode at the end {res['mode_at_end']}")
    for t, x, y in res["mode_timeline"]:
        print(f"  {t:9.1f} s  {x} -> {y}")
    print(f"SAFE entries {res['safe_entries']}, filter resets {res['nav_resets']}, saturation"
          f" forecasts {res['saturation_forecasts']}; frames lost {res['frames_lost']} "
          f"(reconcile ok {res['reconcile_ok']}), rejected by the FSW "
          f"{res['frames_rejected_fsw']}, by the simulator {res['frames_rejected_sim']}, "
          f"archive gaps {res['archive_gaps']}")
    print(f"after the slew: max |wheel| {res['max_wheel_rpm_after_slew']:.0f} rpm "
          f"({100 * res['max_wheel_fraction_after_slew']:.1f} % of 6000), pointing error "
          f"(estimated) rms {res['pointing_err_rms_deg_after_slew']} deg, max "
          f"{res['pointing_err_max_deg_after_slew']} deg")
    for o in res["orbits"]:
        print(f"  orbit {o['number']:3d}: tau_res {[f'{x:.2e}' for x in o['tau_res_B_Nm']]} "
              f"N m, max |rpm| {max(o['rpm_max']):.0f}, dipole use "
              f"{100 * o['dipole_use']:.1f} %")
    print("verdicts:", json.dumps(res["verdicts"]))
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
