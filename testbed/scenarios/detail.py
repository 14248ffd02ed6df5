"""Campaign to detail: a window of a campaign run flown again at full fidelity.

Each handed-over case carries its resolved :class:`.setup.ScenarioSetup` (the campaign's
own, with the case's dissociation), so the window flies the same spacecraft, epoch,
layout and law without deriving them again.

``vleo-hil scenario run S4 --detail DAY:ORBITS --out DIR`` runs the orbit-averaged
campaign, keeps its state at the start of the first averaged step at or after ``DAY``
(mean elements a, e_x, e_y, i, Ω, u; the voltage law's integral; the targets ā, ē; the
mode: thruster enabled under (57) or not) and restarts from it, per case, the Cowell
propagation with the full environment (:func:`.cowell.propagate_cowell`: EGM2008 at
every RK4 stage, NRLMSISE-00 at every step, aero table of the scenario's layout, thrust
(51)-(56)) for ``ORBITS`` revolutions. The hand-over state is turned into an ECI state
whose first-order J2 mean a and e-vector equal the campaign's
(:func:`.cowell.osculating_from_mean`, i, Ω, u taken as osculating as the averaged
propagation samples them); the window's epoch is the campaign epoch plus the hand-over
time.

Outputs in ``DIR/detail``: ``summary.json`` (``results.<case>`` with the campaign
summary's names: voltage_V, mdot_ugs, drag_N, thrust_N, power_abep_W, power_sa_W as
{min, max, mean}, plus the within-orbit voltage swing; ``start`` the hand-over state;
``campaign_at_start`` the campaign row there), ``timeseries.csv`` at the Cowell step
(the detail level's output rate, ``campaign.cowell_dt_s``) and ``detail.png`` (the
paper's Fig. 8: mass flow, voltage, drag and thrust over the orbits).

Any campaign kind with an orbit state hands a window over: maintenance (S4) and decay
(S3). The attitude kinds (S1, S2) already run at full fidelity.
"""

from __future__ import annotations

import copy
import math
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np

from .config import ScenarioError
from .setup import Scenario, as_setup

#: scenario kinds whose campaign can hand a window to the detailed level
DETAIL_KINDS = ("decay", "maintenance")
#: longest window [orbits] (a Cowell step costs about a millisecond of EGM2008 and MSIS)
MAX_ORBITS = 200.0
#: the summary names of one case (same as the campaign's result_summary_s4)
SUMMARY_KEYS = ("voltage_V", "mdot_ugs", "power_abep_W", "power_sa_W", "thrust_N", "drag_N")


def parse_window(text: str) -> tuple[float, float]:
    """``DAY:ORBITS`` (numbers, e.g. ``300:3``) as (day, orbits); ScenarioError if bad."""
    parts = str(text).split(":")
    if len(parts) != 2:
        raise ScenarioError(f"--detail: expected DAY:ORBITS (e.g. 300:3), got {text!r}")
    try:
        day, orbits = float(parts[0]), float(parts[1])
    except ValueError:
        raise ScenarioError(f"--detail: DAY and ORBITS must be numbers, got {text!r}"
                            ) from None
    return day, orbits


def check_window(scenario: Scenario, day: float, orbits: float) -> None:
    """A window the scenario can hand over (ScenarioError naming the problem)."""
    cfg = as_setup(scenario).config()
    s = cfg["scenario"]
    if s["kind"] not in DETAIL_KINDS:
        raise ScenarioError(f"--detail: {s['id'] or s['kind']} ({s['kind']}) has no campaign "
                            f"orbit state to hand over; kinds: {', '.join(DETAIL_KINDS)}")
    if s["fidelity"] != "campaign":
        raise ScenarioError("--detail: the window starts from a campaign run "
                            "(scenario.fidelity = \"campaign\")")
    if cfg["campaign"]["method"] != "averaged":
        raise ScenarioError("--detail: the window starts from the averaged campaign "
                            "(campaign.method = \"averaged\")")
    if not (math.isfinite(day) and 0.0 <= day * 86400.0 < s["duration_s"]):
        raise ScenarioError(f"--detail: DAY must lie in [0, {s['duration_s'] / 86400:g}) "
                            f"days (the campaign duration), got {day!r}")
    if not (math.isfinite(orbits) and 0.0 < orbits <= MAX_ORBITS):
        raise ScenarioError(f"--detail: ORBITS must lie in (0, {MAX_ORBITS:g}], got "
                            f"{orbits!r}")


def start_state(case: dict[str, Any]) -> dict[str, Any]:
    """The hand-over state of one case: the campaign snapshot and the ECI state of it."""
    from .cowell import osculating_from_mean
    from .orbit_avg import j2_secular_rates

    snap = case["snapshot"]
    if snap is None:
        end = case["rows"][-1]["t_s"] / 86400.0 if case["rows"] else 0.0
        raise ScenarioError(f"--detail: the campaign has no step starting at or after DAY "
                            f"(its last step starts at day {end:.3f}: re-entry, or DAY in "
                            "the last orbit of the run)")
    setup = case["setup"]
    cfg = setup.config()
    p = setup.params
    r, v = osculating_from_mean(snap.a_m, snap.ex, snap.ey, snap.i_rad, snap.raan_rad,
                                snap.u_rad, p.mu_m3ps2)
    e = math.hypot(snap.ex, snap.ey)
    _, wd, md = j2_secular_rates(snap.a_m, e, snap.i_rad, p.mu_m3ps2, p.J2, p.R_earth_m)
    return {"t_s": float(snap.t_s), "a_m": float(snap.a_m), "ex": float(snap.ex),
            "ey": float(snap.ey), "i_rad": float(snap.i_rad),
            "raan_rad": float(snap.raan_rad), "u_rad": float(snap.u_rad),
            "law_integral_ms": float(snap.law.integral_ms),
            "a_target_m": float(case["a_target_m"]),
            "e_target": float(cfg["control"]["e_target"]),
            "thruster_enabled": bool(cfg["control"]["thruster_enable"]
                                     and setup.kind == "maintenance"),
            "law_on": setup.kind == "maintenance",
            "period_s": 2.0 * math.pi / (wd + md),
            "r_ECI_m": [float(x) for x in r], "v_ECI_mps": [float(x) for x in v]}


def voltage_activity(rows: list[dict[str, Any]], period_s: float) -> dict[str, Any]:
    """Within-orbit voltage swing (max − min per whole revolution: mean and max) [V] and
    the mean ABEP power [W] of a detail window."""
    t = np.array([r["t_s"] for r in rows])
    phi = np.array([r["voltage_V"] for r in rows])
    swings = []
    k = 0
    while t[0] + (k + 1) * period_s <= t[-1] + 1e-6:
        sel = (t >= t[0] + k * period_s) & (t < t[0] + (k + 1) * period_s)
        swings.append(float(phi[sel].max() - phi[sel].min()))
        k += 1
    if not swings:  # shorter than one revolution: the swing over the window
        swings = [float(phi.max() - phi.min())]
    return {"voltage_swing_V": {"mean": float(np.mean(swings)), "max": float(np.max(swings)),
                                "orbits": k},
            "power_abep_mean_W": float(np.mean([r["power_abep_W"] for r in rows]))}


def case_summary(rows: list[dict[str, Any]], a_target_m: float, period_s: float
                 ) -> dict[str, Any]:
    """Results of one case, with the campaign summary's names."""
    out: dict[str, Any] = {}
    for key in SUMMARY_KEYS:
        vals = np.array([r[key] for r in rows])
        out[key] = {"min": float(vals.min()), "max": float(vals.max()),
                    "mean": float(vals.mean())}
    a = np.array([r["a_km"] for r in rows])
    out["a_mean_km"] = {"start": float(a[0]), "end": float(a[-1]), "target": a_target_m * 1e-3}
    out.update(voltage_activity(rows, period_s))
    return out


def _campaign_row(rows: list[dict[str, Any]], t_s: float) -> dict[str, Any]:
    for r in rows:
        if abs(r["t_s"] - t_s) < 1e-6:
            return dict(r)
    raise ScenarioError(f"--detail: no campaign row at the hand-over time {t_s} s")


def run_detail(handover: dict[str, Any], out_dir: Path, orbits: float,
               progress: bool = True) -> dict[str, Any]:
    """Fly the window of every handed-over case; writes ``out_dir`` (see module doc)."""
    from fsw.control.orbit_law import OrbitLawState
    from sim_server.aero import AeroTable

    from .cowell import propagate_cowell
    from .figures import detail_figure
    from .results import COLUMNS, Progress, offset_progress, write_csv, write_summary

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cases = handover["cases"]
    if not cases:
        raise ScenarioError("--detail: the campaign handed over no case")
    starts = {name: start_state(c) for name, c in cases.items()}
    first = next(iter(cases.values()))["setup"].config()
    total = sum(orbits * s["period_s"] for s in starts.values())
    bar = Progress(total, progress, f"{first['scenario']['id'] or 'detail'} detail")
    rows: list[dict[str, Any]] = []
    results: dict[str, Any] = {}
    campaign_at: dict[str, Any] = {}
    base = 0.0
    try:
        for name, case in cases.items():
            setup = case["setup"]
            cfg = setup.config()
            st = starts[name]
            p = setup.params
            env, c = cfg["environment"], cfg["campaign"]
            dur = orbits * st["period_s"]
            epoch = setup.epoch_utc + timedelta(seconds=st["t_s"])
            law = setup.orbit_law if st["law_on"] else None
            sub = propagate_cowell(
                np.array(st["r_ECI_m"]), np.array(st["v_ECI_mps"]), epoch, dur, p,
                AeroTable.load(layout=setup.campaign_layout), law, st["a_target_m"],
                st["e_target"], st["thruster_enabled"], c["cowell_dt_s"], c["cowell_dt_s"],
                env["gravity_kind"], env["gravity_degree"], env["f107_scale"],
                env["ap_scale"], env["corotating"], env["sun_model"], 0.0,
                offset_progress(bar, base),
                law_state0=OrbitLawState(st["law_integral_ms"]), t0_s=st["t_s"])
            base += dur
            diss = int(bool(cfg["spacecraft"]["dissociation"]))
            for r in sub:
                r["dissociation"] = diss
            rows.extend(sub)
            results[name] = case_summary(sub, st["a_target_m"], st["period_s"])
            campaign_at[name] = _campaign_row(case["rows"], st["t_s"])
    finally:
        bar.close()
    cols = COLUMNS["S4"][:2] + tuple(k for k in COLUMNS["S4"][2:] if k != "alt_mean_km") \
        + ("alt_km", "alt_mean_km", "rho_kgm3")
    write_csv(out / "timeseries.csv", rows, cols)
    t0 = min(s["t_s"] for s in starts.values())
    period = float(np.mean([s["period_s"] for s in starts.values()]))
    fig = detail_figure(rows, out, first, first["scenario"]["id"] or "detail", period)
    summary = {"results": results, "start": starts, "campaign_at_start": campaign_at,
               "start_t_s": t0, "orbits": orbits, "level": "cowell (full environment)",
               "output_dt_s": first["campaign"]["cowell_dt_s"], "rows": len(rows),
               "figures": [fig], "outputs": ["timeseries.csv"]}
    doc_cfg = copy.deepcopy(first)
    doc_cfg["scenario"]["description"] = (f"detail window of {doc_cfg['scenario']['id']}: "
                                          f"{orbits:g} orbits from t = {t0:.0f} s")
    from vleo_hil.clock import host_utc_now

    write_summary(out, doc_cfg, summary, host_utc_now().isoformat())
    return summary
