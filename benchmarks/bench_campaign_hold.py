"""The campaign-level VNB hold over days (S1 set-up, ``campaign.attitude = "simulated"``).

    .venv/bin/python benchmarks/bench_campaign_hold.py --out DIR [--duration 604800]
        [--preset tuned|paper]

The S1 start (ECI-aligned, wheels at rest, 250 km, full environment, panel-method table,
default symmetric layout, docs/model.md k_MT and 0.3 A m² torquers) closed through
``fsw.gnc.gnc_step`` for ``--duration`` simulated seconds (7 days by default: about 2 h of
wall time on a loaded 2-core machine). Writes ``DIR/timeseries.csv`` (10-s rows),
``DIR/hold.json`` (per-orbit figures: peak wheel speed, orbit-mean aerodynamic torque,
mean dipole use; and the whole-run figures after the acquisition: max wheel speed, VNB
error rms and max) and prints them. Both files are rewritten every 6 simulated hours, so
that a run stopped early keeps its figures (``duration_s`` says how far it got). The pass
criteria of the issue (wheels under 50 % of
6000 rpm after the slew, VNB rms < 0.3 deg, max < 1 deg, no secular growth) are checked by
``tests/fsw/test_gnc_momentum.py::test_campaign_hold_seven_days_default_platform``
(``-m slow``) on the same set-up; this script records the figures of a run.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

WHEEL_LIMIT_RPM = 6000.0
ORBIT_S = 5400.0
AFTER_S = 900.0
CHECKPOINT_S = 6 * 3600.0


def run(duration_s: float, preset: str, out: Path) -> dict[str, object]:
    from testbed.scenarios import derive, runner
    from testbed.scenarios.attitude_sim import initial_state, run_attitude
    from testbed.scenarios.config import epoch_of, load_scenario, spacecraft_of
    from vleo_hil.clock import host_monotonic_s as monotonic_s

    cfg = load_scenario("S1", {"scenario.duration_s": duration_s,
                               "control.attitude_preset": preset})
    p = spacecraft_of(cfg)
    r, v = derive.initial_rv(cfg)
    s = dataclasses.replace(runner._attitude_settings(cfg, False, None), output_dt_s=10.0)
    t_wall0 = monotonic_s()
    last = [0.0]
    out.mkdir(parents=True, exist_ok=True)
    made: list[dict[str, float]] = []

    def progress(t_s: float) -> None:
        if t_s - last[0] >= 3600.0:
            last[0] = t_s
            print(f"t = {t_s / 3600:.0f} h simulated, {monotonic_s() - t_wall0:.0f} s wall",
                  file=sys.stderr, flush=True)
            if round(t_s) % round(CHECKPOINT_S) == 0 and made:
                # a run stopped early keeps its figures up to the last checkpoint
                _write(made, t_s, preset, monotonic_s() - t_wall0, p.dipole_max_Am2, out)

    rows = run_attitude(initial_state(r, v, "eci"), epoch_of(cfg), p, s,
                        derive.env_settings(cfg), progress=progress, on_row=made.append)
    return _write(rows, duration_s, preset, monotonic_s() - t_wall0, p.dipole_max_Am2, out)


def _write(rows: list[dict[str, float]], duration_s: float, preset: str, wall: float,
           dipole_max_Am2: float, out: Path) -> dict[str, object]:
    with (out / "timeseries.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    t = np.array([r["t_s"] for r in rows])
    rpm = np.abs(np.array([[r[f"wheel_rpm_{i}"] for i in "1234"] for r in rows]))
    qe = np.array([r["q_err_deg"] for r in rows])
    aero = np.array([[r[f"tau_aero_B_Nm_{c}"] for c in "xyz"] for r in rows])
    dip = np.abs(np.array([[r[f"dipole_Am2_{c}"] for c in "xyz"] for r in rows]))
    after = t >= AFTER_S
    orbits = []
    for k in range(int(duration_s // ORBIT_S)):
        m = (t >= k * ORBIT_S) & (t < (k + 1) * ORBIT_S)
        orbits.append({"orbit": k + 1, "max_wheel_rpm": float(rpm[m].max()),
                       "mean_aero_torque_B_Nm": [float(x) for x in aero[m].mean(axis=0)],
                       "dipole_use": float(dip[m].mean() / dipole_max_Am2),
                       "q_err_rms_deg": float(np.sqrt(np.mean(qe[m] ** 2)))})
    res: dict[str, object] = {
        "duration_s": duration_s, "preset": preset, "wall_time_s": wall,
        "max_wheel_rpm_after_900s": float(rpm[after].max()),
        "max_wheel_fraction_after_900s": float(rpm[after].max() / WHEEL_LIMIT_RPM),
        "max_wheel_rpm_acquisition": float(rpm[~after].max()),
        "q_err_rms_deg_after_900s": float(np.sqrt(np.mean(qe[after] ** 2))),
        "q_err_max_deg_after_900s": float(qe[after].max()),
        "orbits": orbits}
    tmp = out / "hold.json.tmp"
    tmp.write_text(json.dumps(res, indent=1))
    tmp.replace(out / "hold.json")
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--duration", type=float, default=7 * 86400.0)
    ap.add_argument("--preset", default="tuned", choices=("tuned", "paper"))
    a = ap.parse_args()
    res = run(a.duration, a.preset, a.out)
    for o in res["orbits"]:  # type: ignore[attr-defined]
        print(f"orbit {o['orbit']:3d}: max |rpm| {o['max_wheel_rpm']:6.0f}, mean aero torque "
              f"{o['mean_aero_torque_B_Nm']} N m, dipole use {100 * o['dipole_use']:.1f} %, "
              f"VNB rms {o['q_err_rms_deg']:.4f} deg")
    print(json.dumps({k: v for k, v in res.items() if k != "orbits"}, indent=1))


if __name__ == "__main__":
    main()
