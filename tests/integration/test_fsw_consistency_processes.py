"""Estimator consistency through the real processes: the FSW's downlinked
attitude and rate estimates and their 1σ against the simulator's truth topic.

One lockstep run (`vleo-hil up --scenario`, fast fidelity, panel-method aero table,
starting in VNB): after the hold has settled, the error of each axis divided by the
filter's own σ must have an rms near 1 (only the covariance diagonal is downlinked, so
this is the per-axis form of the NEES test of tests/fsw/test_gnc_closed_loop.py).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from testbed.fault_campaign import read_archive
from testbed.scenarios.hil import run_hil
from vleo_hil.gnc import quat

SCENARIO = """
[scenario]
id = "fsw_consistency"
kind = "attitude"
duration_s = 1200.0
[orbit]
attitude0 = "vnb"
"""


# slow (70 s): the default suite keeps the in-process 1-h NEES test; this one checks the
# same consistency through the processes and the downlink
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_attitude_and_rate_estimates_are_consistent_in_hil(tmp_path: Path) -> None:
    scen = tmp_path / "consistency.toml"
    scen.write_text(SCENARIO)
    res = run_hil(1200.0, tmp_path / "run", extra_args=("--fidelity", "fast", "--scenario",
                                                        str(scen)), timeout_s=800)
    assert res.returncode == 0, "\n".join(res.output_tail)
    truth = {round(s["t_s"], 3): s for s in res.truth}
    groups = {"q": [f"att.q{i}" for i in range(4)],
              "w": [f"att.omega_{a}_radps" for a in "xyz"],
              "s_att": [f"nav.sigma_att_rad_{a}" for a in "xyz"],
              "s_w": [f"nav.sigma_omega_radps_{a}" for a in "xyz"], "mode": ["fsw.mode"]}
    arch = read_archive(tmp_path / "run" / "ground.sqlite",
                        [n for names in groups.values() for n in names])
    by_t = {n: {round(float(t), 3): float(v) for t, v in zip(*tv, strict=True)}
            for n, tv in arch.items()}
    q, w, s_att, s_w = ([by_t[n] for n in groups[g]] for g in ("q", "w", "s_att", "s_w"))
    mode = by_t["fsw.mode"]
    e_att, e_w = [], []
    for t in sorted(q[0]):
        if t < 300.0 or t not in truth or mode.get(t) != 3.0 \
                or any(t not in ch for ch in (*q, *w, *s_att, *s_w)):
            continue
        q_hat = quat.normalize(np.array([ch[t] for ch in q]))
        dq = quat.multiply(quat.conjugate(q_hat), np.asarray(truth[t]["q_ECI2B"]))
        dth = 2.0 * dq[1:] * (1.0 if dq[0] >= 0 else -1.0)  # true = estimate ∘ exp(δθ)
        e_att.append(dth / np.array([ch[t] for ch in s_att]))
        e_w.append((np.asarray(truth[t]["omega_BN_B_radps"]) - np.array([ch[t] for ch in w]))
                   / np.array([ch[t] for ch in s_w]))
    assert len(e_att) > 800, len(e_att)  # NOMINAL throughout the evaluated window
    r_att = np.sqrt(np.mean(np.square(e_att), axis=0))
    r_w = np.sqrt(np.mean(np.square(e_w), axis=0))
    print(f"HIL error/σ rms per axis after 300 s: attitude {np.round(r_att, 2)}, "
          f"rate {np.round(r_w, 2)} ({len(e_att)} samples)")
    # correlated 1-Hz samples over 900 s: ~15 independent ones per axis, so the rms of
    # a consistent axis lies well inside [0.6, 1.5]; a roll budget taken from the
    # flat-plate wings gave 2.7 (attitude) and 3.4 (rate) on roll here, and the former
    # white angular-acceleration model ~0.5 on the rate (in-process, aero table)
    assert np.all((r_att > 0.6) & (r_att < 1.5)), r_att
    assert np.all((r_w > 0.6) & (r_w < 1.5)), r_w
