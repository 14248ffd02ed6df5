"""HIL level (real processes, lockstep, Zenoh truth topic) against the campaign level.

Both start from the spine default (docs/model.md section 9 orbit, body aligned with ECI,
wheels at rest) and run the same physics; the HIL FSW runs its own GNC over the buses,
the campaign level calls the FSW algorithms in process with its own sensor noise.
Default suite: a 60 s window (acquisition in progress; the run costs ~20-30 s of wall
time with the process start-up). The 6 h window is marked slow.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from testbed.scenarios.hil import compare_hil_campaign


def test_hil_and_campaign_agree_60s(tmp_path: Path) -> None:
    r = compare_hil_campaign(60.0, tmp_path / "hil")
    assert r["n_common"] >= 55  # truth samples collected over the Zenoh topic
    # same orbit physics: position to 1 m, mean semi-major axis to 5 m
    assert r["max_dr_m"] < 1.0
    assert r["max_da_mean_m"] < 5.0
    # same control law (42), different noise realisations and estimators: the
    # acquisitions track each other (140 deg -> about 20 deg in 60 s) within 5 deg
    assert r["q_err_start_deg"] > 130.0
    assert r["q_err_end_hil_deg"] < 40.0 and r["q_err_end_campaign_deg"] < 40.0
    assert abs(r["q_err_end_hil_deg"] - r["q_err_end_campaign_deg"]) < 5.0


@pytest.mark.slow
def test_hil_and_campaign_agree_6h(tmp_path: Path) -> None:
    """6 h window (about 30 min of HIL wall time). Both levels fly the panel-method aero
    table. With the docs/model.md torquers the wing torque saturates a wheel after about 34 min
    in both levels (measured 2046 s HIL, 2045 s campaign; docs/fsw_algorithms.md 4.2),
    after which the attitude is lost and the tumbling histories differ, so the agreement
    is asserted up to saturation. Measured (00:07 UTC): position 0.09 m and mean a 0.03 m
    apart at saturation, pointing rms from 5 to 30 min 0.0732 vs 0.0731 deg, wheel speeds
    within 5 rpm at 30 min."""
    import math

    r = compare_hil_campaign(6 * 3600.0, tmp_path / "hil", settle_after_s=300.0,
                             settle_until_s=1800.0)
    t_h, t_c = r["first_wheel_saturation_hil_s"], r["first_wheel_saturation_campaign_s"]
    t_sat = min(t for t in (t_h, t_c, 6 * 3600.0) if t is not None)
    if t_h is not None or t_c is not None:
        assert t_h is not None and t_c is not None and abs(t_h - t_c) < 30.0
    assert t_sat > 1800.0
    by_t = {round(c["t_s"]): c for c in r["campaign_rows"]}
    dr = da = 0.0
    for h in r["hil_rows"]:
        c = by_t.get(round(h["t_s"]))
        if c is None or h["t_s"] > t_sat:
            continue
        dr = max(dr, math.dist([h[f"r_ECI_m_{k}"] for k in "xyz"],
                               [c[f"r_ECI_m_{k}"] for k in "xyz"]))
        da = max(da, abs(h["a_mean_km"] - c["a_mean_km"]) * 1e3)
    assert dr < 1.0
    assert da < 1.0
    # attitude: both settled in VNB between 5 and 30 min, to the same accuracy
    assert r["pointing_rms_hil_deg"] < 0.2 and r["pointing_rms_campaign_deg"] < 0.2
    assert abs(r["pointing_rms_hil_deg"] - r["pointing_rms_campaign_deg"]) < 0.02


def test_hil_setup_of_s1_is_the_spine_default() -> None:
    import numpy as np

    from sim_server.params import SpacecraftParams
    from sim_server.server import reference_initial_state
    from testbed.scenarios import resolve_scenario

    setup = resolve_scenario("S1", ["orbit.elements=osculating"])
    ref = reference_initial_state(SpacecraftParams())
    # (the spine uses the FSW μ 3.986004418e14, the params 3.986004415e14: 4e-10 in v)
    np.testing.assert_allclose(setup.x0, ref, rtol=1e-9, atol=1e-6)
    assert setup.gnc_overrides["thruster_enabled"] is False
