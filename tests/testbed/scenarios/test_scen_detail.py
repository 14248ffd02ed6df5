"""Campaign to detail: ``scenario run S4 --detail DAY:ORBITS`` restarts a
full-environment Cowell window from the averaged campaign's state at DAY."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from sim_server.aero import AeroTable
from testbed.scenarios import load_scenario, run_scenario
from testbed.scenarios.cli import main
from testbed.scenarios.config import ScenarioError, epoch_of, spacecraft_of
from testbed.scenarios.derive import mean_state, orbit_law_params
from testbed.scenarios.detail import check_window, parse_window
from testbed.scenarios.orbit_avg import OrbitSampler, propagate_averaged
from vleo_hil.gnc import orbit

DAY, ORBITS = 1.0, 0.5


@pytest.fixture(scope="module")
def s4_detail(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("s4_detail")
    cfg = load_scenario("S4", {"scenario.duration_s": 2 * 86400.0})
    assert main(["run", "S4", "--duration", "172800", "--detail", f"{DAY}:{ORBITS}",
                 "--out", str(out), "--quiet"]) == 0
    return out, cfg


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_detail_writes_summary_timeseries_and_figure(s4_detail: tuple[Path, dict]) -> None:
    out, cfg = s4_detail
    d = json.loads((out / "detail" / "summary.json").read_text())
    assert set(d["results"]) == {"no_dissociation", "dissociation"}
    for case in d["results"].values():
        for key in ("voltage_V", "mdot_ugs", "drag_N", "thrust_N", "power_abep_W",
                    "power_sa_W"):
            lo, hi, mean = (case[key][k] for k in ("min", "max", "mean"))
            assert lo <= mean <= hi and all(math.isfinite(x) for x in (lo, hi, mean))
    rows = _rows(out / "detail" / "timeseries.csv")
    dt = cfg["campaign"]["cowell_dt_s"]
    t = np.array([float(r["t_s"]) for r in rows if r["dissociation"] == "0"])
    assert np.allclose(np.diff(t), dt)  # the Cowell step, the detail level's output rate
    period = d["start"]["no_dissociation"]["period_s"]
    assert t[-1] - t[0] == pytest.approx(ORBITS * period, abs=dt)
    assert (out / "detail" / "detail.png").stat().st_size > 10_000
    top = json.loads((out / "summary.json").read_text())
    assert top["detail"]["start_t_s"] == d["start_t_s"]


def test_detail_starts_from_the_campaign_state_at_day(s4_detail: tuple[Path, dict]) -> None:
    out, _ = s4_detail
    d = json.loads((out / "detail" / "summary.json").read_text())
    camp = _rows(out / "timeseries.csv")
    for name, diss in (("no_dissociation", False), ("dissociation", True)):
        st = d["start"][name]
        # the first campaign step at or after DAY
        times = sorted(float(r["t_s"]) for r in camp if r["dissociation"] == str(int(diss)))
        assert st["t_s"] == min(x for x in times if x >= DAY * 86400.0)
        row = next(r for r in camp if r["dissociation"] == str(int(diss))
                   and float(r["t_s"]) == st["t_s"])
        assert st["a_m"] == pytest.approx(float(row["a_km"]) * 1e3, rel=1e-12)
        # the ECI state handed over has the campaign's mean a and e (vleo_hil.gnc.orbit)
        r, v = np.array(st["r_ECI_m"]), np.array(st["v_ECI_mps"])
        assert orbit.mean_semi_major_axis(r, v) == pytest.approx(st["a_m"], abs=1.0)
        ex, ey = orbit.mean_eccentricity_vector(r, v)
        assert math.hypot(ex, ey) == pytest.approx(float(row["e"]), abs=2e-6)
        # the law integral is the campaign's: an independent campaign run stopped at the
        # hand-over time ends in the same state
        sub = load_scenario("S4", {"scenario.duration_s": st["t_s"],
                                   "spacecraft.dissociation": diss})
        p = spacecraft_of(sub)
        env = sub["environment"]
        res = propagate_averaged(
            mean_state(sub), st["t_s"], p,
            OrbitSampler(epoch_of(sub), env["f107_scale"], env["ap_scale"],
                         env["sun_model"], env["corotating"]),
            AeroTable.load(),
            orbit_law_params(sub), st["a_target_m"], 0.0, True,
            sub["campaign"]["samples_per_orbit"],
            J2=p.J2)
        assert res.final.law.integral_ms == pytest.approx(st["law_integral_ms"], rel=1e-9)
        assert res.final.a_m == pytest.approx(st["a_m"], rel=1e-12)
        # and the window flies on from there: its voltage, drag and mass flow over the
        # window agree with the campaign's orbit means at the hand-over within a few %
        cas = d["results"][name]
        assert cas["voltage_V"]["mean"] == pytest.approx(float(row["voltage_V"]), abs=10.0)
        assert cas["drag_N"]["mean"] == pytest.approx(float(row["drag_N"]), rel=0.1)
        assert cas["mdot_ugs"]["mean"] == pytest.approx(float(row["mdot_ugs"]), rel=0.1)


def test_osculating_law_swings_the_voltage_within_the_orbit(tmp_path: Path) -> None:
    """docs/model.md section 8: on osculating elements the first-order J2 short-period terms
    drive (57) twice per orbit, â = a + (3 J2 R² sin²i / 2a) cos 2u in the k_a term and
    ê cos ν̂ = k (1 − 1.5 sin²i + (5/6) sin²i cos 2u), k = 1.5 J2 (R/a)², in the k_e term,
    in phase: a peak-to-peak swing of 2 √(a/μ) (a k_a Δa + k_e Δe). On mean elements the
    voltage stays within a few per cent of that."""
    swing, a0 = {}, {}
    for src in ("mean", "osculating"):
        cfg = load_scenario("S4", {"scenario.duration_s": 2 * 86400.0,
                                   "scenario.dissociation_cases": [False],
                                   "control.law_elements": src})
        s = run_scenario(cfg, tmp_path / src, progress=False, detail=(1.0, 1.0))
        assert s["detail"]["figures"] == ["detail.png"]
        d = json.loads((tmp_path / src / "detail" / "summary.json").read_text())
        swing[src] = d["results"]["no_dissociation"]["voltage_swing_V"]["mean"]
        a0[src] = d["start"]["no_dissociation"]["a_m"]
    p = spacecraft_of(cfg)
    a, s2 = a0["osculating"], math.sin(math.radians(cfg["orbit"]["i_deg"])) ** 2
    d_a = 1.5 * p.J2 * p.R_earth_m**2 / a * s2
    d_e = 1.5 * p.J2 * (p.R_earth_m / a) ** 2 * 5.0 / 6.0 * s2
    c = cfg["control"]
    expected = 2.0 * math.sqrt(a / p.mu_m3ps2) * (a * c["k_a"] * d_a + c["k_e"] * d_e)
    assert swing["osculating"] == pytest.approx(expected, rel=0.05)
    assert swing["mean"] < 0.05 * swing["osculating"]


@pytest.mark.parametrize("text", ["300", "a:b", "1:2:3"])
def test_bad_window_text(text: str) -> None:
    with pytest.raises(ScenarioError, match="--detail"):
        parse_window(text)


@pytest.mark.parametrize(("sid", "day", "orbits", "needle"), [
    ("S4", 5.0, 1.0, "DAY must lie"), ("S4", 0.5, 0.0, "ORBITS"),
    ("S4", float("nan"), 1.0, "DAY"), ("S1", 0.0, 1.0, "no campaign orbit state")])
def test_bad_window_is_refused(sid: str, day: float, orbits: float, needle: str) -> None:
    cfg = load_scenario(sid, {"scenario.duration_s": 86400.0})
    with pytest.raises(ScenarioError, match=needle):
        check_window(cfg, day, orbits)


def test_window_in_the_last_orbit_is_reported(tmp_path: Path) -> None:
    cfg = load_scenario("S4", {"scenario.duration_s": 86400.0,
                               "scenario.dissociation_cases": [False]})
    with pytest.raises(ScenarioError, match="no step starting at or after DAY"):
        run_scenario(cfg, tmp_path, progress=False, detail=(86000.0 / 86400.0, 1.0))


def test_cli_bad_window_exit_code(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "S4", "--duration", "86400", "--detail", "3:1", "--out",
                 str(tmp_path), "--quiet"]) == 2
    assert "DAY must lie" in capsys.readouterr().err


@pytest.mark.slow
def test_s4_full_campaign_hands_day_300_to_the_detail_level(tmp_path: Path) -> None:
    """The 3-year S4 campaign and 3 detail orbits from day 300 (a few minutes of CPU)."""
    assert main(["run", "S4", "--detail", "300:3", "--out", str(tmp_path), "--quiet"]) == 0
    d = json.loads((tmp_path / "detail" / "summary.json").read_text())
    camp = _rows(tmp_path / "timeseries.csv")
    for name, diss in (("no_dissociation", "0"), ("dissociation", "1")):
        st = d["start"][name]
        row = next(r for r in camp if r["dissociation"] == diss
                   and float(r["t_s"]) == st["t_s"])
        assert 300 * 86400.0 <= st["t_s"] < 300 * 86400.0 + st["period_s"]
        assert st["a_m"] == pytest.approx(float(row["a_km"]) * 1e3, rel=1e-12)
        cas = d["results"][name]
        assert cas["voltage_V"]["mean"] == pytest.approx(float(row["voltage_V"]), abs=20.0)
        assert cas["drag_N"]["mean"] == pytest.approx(float(row["drag_N"]), rel=0.1)
    assert (tmp_path / "detail" / "detail.png").stat().st_size > 10_000
