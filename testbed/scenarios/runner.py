"""Scenario runner: dispatch by kind, write summary.json, timeseries.csv / grid.csv, PNGs.

``run_scenario(setup, out_dir)`` runs one resolved scenario (:class:`.setup.ScenarioSetup`,
or a configuration dict of :mod:`.config`, resolved on entry) at its fidelity and writes
into ``out_dir``:

* ``summary.json``: inputs (the full configuration), software version, seed, wall time,
  fidelity/method, machine, and the scenario's result figures;
* ``timeseries.csv`` (S1, S3, S4): first column ``t_s``, one column per named output
  (S4: second column ``dissociation`` 0/1, one block of rows per case);
  ``grid.csv`` (S2, S5): one row per grid point with the swept parameters and results;
* figures as PNG (matplotlib, Agg backend).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vleo_hil.clock import WallTimer, host_utc_now

from .config import ScenarioError, apply_dispersion
from .derive import mean_state
from .results import (
    COLUMNS,
    KIND_COLUMNS,
    Progress,
    offset_progress,
    progress_bar,
    write_csv,
    write_summary,
)
from .setup import Scenario, ScenarioSetup, as_setup

if TYPE_CHECKING:
    from .attitude_sim import AttitudeRunSettings


# ---------------------------------------------------------------------------- kinds
def run_orbit_case(scenario: Scenario, thruster_on: bool, law_on: bool,
                   progress: Callable[[float], None] | None = None,
                   snapshot_s: float | None = None) -> dict[str, Any]:
    """Orbit-only campaign run (attitude ideal in VNB) by ``campaign.method``.

    ``snapshot_s``: also return (key ``snapshot``) the averaged state at the start of the
    first step at or after it, the hand-over point of a detail window (:mod:`.detail`).
    """
    from sim_server.aero import AeroTable

    from .cowell import propagate_cowell
    from .orbit_avg import OrbitSampler, propagate_averaged

    setup = as_setup(scenario)
    cfg = setup.config()
    p = setup.params
    epoch = setup.epoch_utc
    env = cfg["environment"]
    c = cfg["campaign"]
    dur = setup.duration_s
    aero = AeroTable.load(layout=setup.campaign_layout)
    a_target = cfg["orbit"]["a_m"] + cfg["control"]["delta_a_target_m"]
    e_target = cfg["control"]["e_target"]
    law = setup.orbit_law if law_on else None
    if c["method"] == "averaged":
        sampler = OrbitSampler(epoch, env["f107_scale"], env["ap_scale"], env["sun_model"],
                               env["corotating"])
        sampler.check(dur)
        res = propagate_averaged(mean_state(cfg), dur, p, sampler, aero, law, a_target,
                                 e_target, thruster_on, c["samples_per_orbit"],
                                 c["stop_alt_km"], c["max_da_per_step_m"], progress,
                                 J2=p.J2, snapshot_s=snapshot_s)
        return {"rows": res.rows, "reason": res.stopped_reason, "a_target_m": a_target,
                "snapshot": res.snapshot}
    if snapshot_s is not None:
        raise ScenarioError("campaign.method: a detail window starts from the averaged "
                            "campaign's state; use campaign.method = \"averaged\"")
    r0, v0 = (np.array(x) for x in setup.initial_rv)
    rows = propagate_cowell(r0, v0, epoch, dur, p, aero, law, a_target, e_target,
                            thruster_on, c["cowell_dt_s"], cfg["scenario"]["output_dt_s"],
                            env["gravity_kind"], env["gravity_degree"], env["f107_scale"],
                            env["ap_scale"], env["corotating"], env["sun_model"],
                            c["stop_alt_km"], progress)
    return {"rows": rows, "reason": "duration", "a_target_m": a_target}


def _s3(setup: ScenarioSetup, prog: Progress, handover: dict[str, Any] | None = None
        ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    cfg = setup.config()
    snap = None if handover is None else handover["t_s"]
    out = run_orbit_case(setup, thruster_on=False, law_on=False, progress=prog,
                         snapshot_s=snap)
    if handover is not None:
        name = "dissociation" if cfg["spacecraft"]["dissociation"] else "no_dissociation"
        handover["cases"][name] = _handover_case(setup, out)
    rows = out["rows"]
    alt = np.array([r["alt_mean_km"] for r in rows])
    t = np.array([r["t_s"] for r in rows])
    below = np.nonzero(alt < cfg["campaign"]["stop_alt_km"])[0]
    res = {
        "days_to_150km": float(t[below[0]] / 86400.0) if below.size else None,
        "alt_mean_end_km": float(alt[-1]),
        "alt_mean_start_km": float(alt[0]),
        "days_simulated": float(t[-1] / 86400.0),
        "stopped": out["reason"],
    }
    return rows, res


def _handover_case(setup: ScenarioSetup, out: dict[str, Any]) -> dict[str, Any]:
    """What a detail window takes from one campaign case (:func:`.detail.run_detail`):
    the case's set-up, the snapshot, the target and the campaign rows."""
    return {"setup": setup, "snapshot": out["snapshot"], "a_target_m": out["a_target_m"],
            "rows": out["rows"]}


def _s4(setup: ScenarioSetup, prog: Progress, handover: dict[str, Any] | None = None
        ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    from .orbit_avg import result_summary_s4

    cfg = setup.config()
    rows: list[dict[str, Any]] = []
    res: dict[str, Any] = {}
    cases = cfg["scenario"]["dissociation_cases"]
    for j, diss in enumerate(cases):
        sub = setup.with_overrides({"spacecraft.dissociation": bool(diss)})
        base = j * setup.duration_s
        out = run_orbit_case(sub, thruster_on=cfg["control"]["thruster_enable"], law_on=True,
                             progress=offset_progress(prog, base),
                             snapshot_s=None if handover is None else handover["t_s"])
        if handover is not None:
            handover["cases"]["dissociation" if diss else "no_dissociation"] = \
                _handover_case(sub, out)
        for r in out["rows"]:
            r["dissociation"] = int(bool(diss))
        rows.extend(out["rows"])
        res["dissociation" if diss else "no_dissociation"] = result_summary_s4(
            out["rows"], out["a_target_m"])
    res["a_target_km"] = (cfg["orbit"]["a_m"] + cfg["control"]["delta_a_target_m"]) * 1e-3
    return rows, res


def _attitude_settings(setup: ScenarioSetup, thruster: bool, a_target_m: float | None
                       ) -> AttitudeRunSettings:
    from .attitude_sim import AttitudeRunSettings

    cfg = setup.config()
    s, se, c = cfg["scenario"], cfg["sensors"], cfg["control"]
    return AttitudeRunSettings(duration_s=s["duration_s"], output_dt_s=s["output_dt_s"],
                               seed=s["seed"], noise_scale=se["noise_scale"],
                               truth_dt_s=se["truth_dt_s"], preset=c["attitude_preset"],
                               nav_kind=se["nav_kind"], thruster_on=thruster,
                               a_target_m=a_target_m, e_target=c["e_target"],
                               law=setup.orbit_law if thruster else None,
                               unloading=c["unloading"], fsw=cfg["campaign"]["fsw"],
                               layout=setup.campaign_layout,
                               gnc_options=(("reference", c["reference"]),
                                            ("k_MT_per_s", float(c["k_MT_per_s"]))))


def attitude_case(scenario: Scenario, progress: Callable[[float], None] | None = None,
                  thruster: bool = False) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """One closed-loop attitude run (S1, or one S2 grid point) from the set-up's initial
    state; with ``thruster`` the law (57) holds the initial mean a."""
    from .attitude_sim import attitude_figures, run_attitude

    setup = as_setup(scenario)
    p = setup.params
    x0 = np.array(setup.x0)
    a_target = setup.a_mean0_m if thruster else None
    env = {**setup.env_settings, "corotating": setup.corotating}
    rows = run_attitude(x0, setup.epoch_utc, p, _attitude_settings(setup, thruster, a_target),
                        env, setup.space_weather_scale, progress)
    return rows, attitude_figures(rows, float(setup.get("scenario.settle_threshold_deg")),
                                  p.wheel_speed_max_rpm)


def s2_point(scenario: Scenario, alt_km: float, cog_y_m: float,
             progress: Callable[[float], None] | None = None) -> dict[str, Any]:
    """One S2 grid point: CoG offset along y_B, thruster on under (57) holding the mean a."""
    sub = as_setup(scenario).with_overrides({
        "spacecraft.dr_cog_B_m": [0.0, float(cog_y_m), 0.0], "orbit.attitude0": "vnb",
        "orbit.a_m": 6_371_000.0 + alt_km * 1e3})
    _, fig = attitude_case(sub, progress, thruster=True)
    return {"alt_km": float(alt_km), "cog_y_m": float(cog_y_m), **fig}


def _s2(setup: ScenarioSetup, prog: Progress
        ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    cfg = setup.config()
    rows = []
    k = 0
    for alt in cfg["sweep"]["alt_km"]:
        for y in cfg["sweep"]["cog_y_m"]:
            base = k * cfg["scenario"]["duration_s"]
            rows.append(s2_point(setup, alt, y, offset_progress(prog, base)))
            k += 1
    return rows, {"n_points": len(rows),
                  "n_saturated": int(sum(bool(r["wheel_saturation"]) for r in rows))}


def _s5(setup: ScenarioSetup, prog: Progress
        ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    from sim_server.aero import AeroTable

    from .requirements import grid_rows, requirements_at_altitude

    cfg = setup.config()
    p = setup.params
    aero = AeroTable.load(layout=setup.campaign_layout)
    alts = sorted(set(float(a) for a in cfg["sweep"]["alt_km"])
                  | set(float(a) for a in cfg["sweep"]["impulse_alt_km"]))
    results = []
    for j, alt in enumerate(alts):
        results.append(requirements_at_altitude(cfg, alt, p, setup.epoch_utc, aero))
        prog((j + 1) * cfg["scenario"]["duration_s"] / len(alts))
    imp = {f"{r['alt_km']:g}km": r["impulse_Ns"] for r in results
           if r["alt_km"] in [float(a) for a in cfg["sweep"]["impulse_alt_km"]]}
    return grid_rows(results, cfg), {"total_impulse_Ns": imp,
                                     "impulse_years": cfg["sweep"]["impulse_years"]}


def run_scenario(scenario: Scenario, out_dir: str | Path, progress: bool = True,
                 detail: tuple[float, float] | None = None) -> dict[str, Any]:
    """Run the scenario and write the outputs into ``out_dir``; returns the summary dict.

    ``scenario``: a :class:`.setup.ScenarioSetup` (a configuration dict is resolved into
    one first). Its ``scenario.disperse`` draws give the set-up that runs.
    ``detail = (day, orbits)``: after the campaign, restart from its state at ``day`` a
    full-fidelity run of ``orbits`` revolutions per case into ``out_dir/detail``
    (:func:`.detail.run_detail`; campaign kinds decay and maintenance)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    setup = as_setup(scenario)
    dispersed = apply_dispersion(setup.config())
    if dispersed:
        setup = setup.with_overrides(dispersed)
    cfg = setup.config()
    s = cfg["scenario"]
    kind = s["kind"]
    sid = s["id"] or KIND_COLUMNS[kind]
    t0 = WallTimer()
    started = host_utc_now().isoformat()
    handover: dict[str, Any] | None = None
    if detail is not None:
        from .detail import check_window

        check_window(setup, *detail)
        handover = {"t_s": float(detail[0]) * 86400.0, "cases": {}}
    if s["fidelity"] == "hil":
        from .hil import run_hil_scenario

        summary = run_hil_scenario(setup, out)
        summary["wall_time_s"] = t0.elapsed_s()
        write_summary(out, cfg, summary, started)
        return summary
    total = s["duration_s"]
    if kind == "maintenance":
        total *= len(s["dissociation_cases"])
    if kind == "grid_attitude":
        total *= len(cfg["sweep"]["alt_km"]) * len(cfg["sweep"]["cog_y_m"])
    runners: dict[str, Callable[[ScenarioSetup, Progress],
                                tuple[list[dict[str, Any]], dict[str, Any]]]] = {
        "attitude": lambda c, pr: attitude_case(c, pr), "grid_attitude": _s2,
        "decay": lambda c, pr: _s3(c, pr, handover),
        "maintenance": lambda c, pr: _s4(c, pr, handover), "requirements": _s5}
    if kind in ("attitude", "grid_attitude") and cfg["campaign"]["attitude"] != "simulated":
        raise ScenarioError(
            f"campaign.attitude: {sid} ({kind}) needs 'simulated' (the attitude is its "
            "output), got 'ideal_vnb'")
    if kind in ("decay", "maintenance") and cfg["campaign"]["attitude"] == "simulated":
        raise NotImplementedError(
            "campaign.attitude: 'simulated' is available for S1/S2 (kinds attitude, "
            "grid_attitude); S3/S4 run with the attitude held ideal in VNB")
    with progress_bar(total, progress, sid) as prog:
        rows, results = runners[kind](setup, prog)
    wall = t0.elapsed_s()
    cols = COLUMNS[KIND_COLUMNS[kind]]
    name = "grid.csv" if kind in ("grid_attitude", "requirements") else "timeseries.csv"
    write_csv(out / name, rows, cols)
    from .figures import make_figures

    figs = make_figures(kind, rows, results, out, cfg)
    summary = {"results": results, "dispersion": dispersed, "wall_time_s": wall,
               "rows": len(rows), "figures": figs, "outputs": [name]}
    if handover is not None and detail is not None:
        from .detail import run_detail

        d = run_detail(handover, out / "detail", float(detail[1]), progress=progress)
        summary["detail"] = {"dir": "detail", "start_t_s": d["start_t_s"],
                             "outputs": d["outputs"], "figures": d["figures"]}
        summary["outputs"].append("detail/summary.json")
    write_summary(out, cfg, summary, started)
    return summary
