"""FSW fault tests through the real processes: faults from a scenario's [[faults]]
act in the simulator, the FSW sees only their consequences on its buses.

One lockstep run (`vleo-hil up --scenario`, fast fidelity, starting in VNB with the
thruster under (57)):

* both star trackers blinded for 300 s: the filter continues on the sun sensors
  (attitude source 2) with a larger error and returns to the trackers afterwards;
* wheel 1 unpowered from 500 s on: three-wheel control still holds VNB;
* GPS outage of 600 s: the orbit estimate is propagated (orbit control keeps flying
  its last estimate) and is pulled back inside the GPS accuracy when fixes return.

Observed like an operator would: the ground archive (downlinked telemetry) and the
truth topic.
"""

from __future__ import annotations

import itertools
import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from testbed.fault_campaign import read_archive
from testbed.scenarios.hil import run_hil, truth_rows

SCENARIO = """
[scenario]
id = "fsw_faults"
kind = "attitude"
duration_s = 1500.0
[orbit]
attitude0 = "vnb"
[control]
thruster_enable = true
[[faults]]
kind = "st_blind"
target = "star_tracker_1"
start_s = 200.0
duration_s = 300.0
[[faults]]
kind = "st_blind"
target = "star_tracker_2"
start_s = 200.0
duration_s = 300.0
[[faults]]
kind = "wheel_off"
target = "wheel_1"
start_s = 580.0
[[faults]]
kind = "gps_outage"
target = "gps"
start_s = 700.0
duration_s = 600.0
"""


def _channel(db: Path, name: str) -> list[tuple[float, float]]:
    t, v = read_archive(db, (name,))[name]
    return list(zip(t.tolist(), v.tolist(), strict=True))


def _between(series: list[tuple[float, float]], t0: float, t1: float) -> list[float]:
    return [v for t, v in series if t0 <= t < t1]


@pytest.mark.long
@pytest.mark.timeout(900)
def test_star_trackers_lost_wheel_failed_gps_outage_through_processes(tmp_path: Path) -> None:
    scen = tmp_path / "fsw_faults.toml"
    scen.write_text(SCENARIO)
    res = run_hil(1500.0, tmp_path / "run", extra_args=("--fidelity", "fast", "--scenario",
                                                        str(scen)), timeout_s=800)
    assert res.returncode == 0, "\n".join(res.output_tail)
    db = tmp_path / "run" / "ground.sqlite"
    truth = {round(r["t_s"]): r for r in truth_rows(res.truth)}
    err = {t: r["q_err_deg"] for t, r in truth.items()}

    # from a VNB start the FSW reaches NOMINAL and stays there through every fault
    mode = _channel(db, "fsw.mode")
    assert set(_between(mode, 150, 1500)) == {3.0}, [
        (t, v) for i, (t, v) in enumerate(mode) if i and mode[i - 1][1] != v]
    assert max(e for t, e in err.items() if 150 <= t < 200) < 0.5

    # --- star trackers blinded [200, 500): sun-sensor attitude, then trackers again
    src = _channel(db, "nav.attitude_source")
    assert set(_between(src, 150, 200)) == {1.0}
    blind = _between(src, 210, 500)
    assert blind and set(blind) == {2.0}, sorted(set(blind))
    assert set(_between(src, 510, 1500)) == {1.0}
    # TRIAD from sun sensors and the field model: a few tenths to about 3 deg
    assert max(e for t, e in err.items() if 200 <= t < 500) < 5.0

    # --- wheel 1 unpowered from 580 s: detected, VNB held on three wheels
    mask = _channel(db, "fsw.wheels_failed_mask")
    detect = [t for t, v in mask if t >= 580 and int(v) & 1]
    assert detect and detect[0] < 600, detect[:3]
    # the silent wheel's last sample is not downlinked again: the other wheels' values
    # keep their own time stamps (archive order = arrival order)
    with sqlite3.connect(db) as con:
        t_rw1 = [t for (t,) in con.execute(
            "SELECT s.t_ns FROM samples s JOIN channels c ON c.id = s.channel_id "
            "WHERE c.name = 'rw1.speed_rpm' AND s.t_ns >= 600000000000 ORDER BY s.rx_index")]
    assert t_rw1 and all(b >= a for a, b in itertools.pairwise(t_rw1))
    held = [e for t, e in err.items() if 700 <= t < 1500]
    assert max(held) < 1.0 and math.sqrt(float(np.mean(np.square(held)))) < 0.5

    # --- GPS outage [700, 1300): the estimate is propagated, then corrected
    rx, ry, rz = (dict(_channel(db, f"orbit.r{c}_m")) for c in "xyz")
    pos_err = {}
    for t, x in rx.items():
        tt = round(t)
        if tt in truth and t in ry and t in rz:
            pos_err[tt] = math.dist((x, ry[t], rz[t]),
                                    [truth[tt][f"r_ECI_m_{c}"] for c in "xyz"])
    before = [e for t, e in pos_err.items() if 500 <= t < 700]
    outage = [e for t, e in pos_err.items() if 700 <= t < 1300]
    after = [e for t, e in pos_err.items() if 1350 <= t < 1500]
    assert before and outage and after
    assert max(before) < 50.0          # inside the GPS accuracy (docs/model.md section 1)
    assert max(outage) < 1000.0        # 10 min of J2 propagation, drag unmodelled
    assert max(after) < 50.0           # fixes pulled it back (without a filter reset)
    volt = _between(_channel(db, "abep.voltage_cmd_V"), 700, 1300)
    assert volt and all(1000.0 <= v <= 3000.0 for v in volt)
