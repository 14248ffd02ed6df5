"""HIL level (real processes, lockstep, Zenoh truth topic) against the campaign level.

Both start from the spine default (MODEL.md section 9 orbit, body aligned with ECI,
wheels at rest) and run the same physics; the HIL FSW runs its own GNC over the buses,
the campaign level calls the FSW algorithms in process with its own sensor noise.
Default suite: a 60 s window (acquisition in progress; the run costs ~20-30 s of wall
time with the process start-up). The 6 h window of issue 8 is marked slow.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from sim_server.scenarios.hil import compare_hil_campaign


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
    # the campaign truth uses the flat-plate aero placeholder, as the HIL simulator does
    # today (with the aero table instead, the campaign's wheels saturated after 34 min
    # against 48 min in HIL and the runs diverged: 4.3 km, 267 m after 6 h)
    r = compare_hil_campaign(6 * 3600.0, tmp_path / "hil", settle_after_s=300.0)
    assert r["max_dr_m"] < 2000.0
    assert r["max_da_mean_m"] < 50.0
    # attitude: both settled in VNB after 5 min and kept there
    assert r["pointing_rms_hil_deg"] < 1.0
    assert r["pointing_rms_campaign_deg"] < 1.0


def test_hil_setup_of_s1_is_the_spine_default() -> None:
    import numpy as np

    from sim_server.params import SpacecraftParams
    from sim_server.scenarios import load_scenario
    from sim_server.scenarios.hil import hil_setup
    from sim_server.server import reference_initial_state

    setup = hil_setup(load_scenario("S1", {"orbit.elements": "osculating"}))
    ref = reference_initial_state(SpacecraftParams())
    # (the spine uses the FSW μ 3.986004418e14, the params 3.986004415e14: 4e-10 in v)
    np.testing.assert_allclose(setup["x0"], ref, rtol=1e-9, atol=1e-6)
    assert setup["gnc_overrides"]["thruster_enabled"] is False
