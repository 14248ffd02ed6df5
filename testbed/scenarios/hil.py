"""HIL level: run the real processes (``vleo-hil up --lockstep``) and collect the truth.

:func:`run_hil` starts ``python -m testbed.cli up --lockstep --duration D --run-dir DIR
--no-console`` as a subprocess (without ``--quiet``, so that its first line names the
run's Zenoh router ``[up] ... zenoh tcp/127.0.0.1:PORT ...``), joins that router as a
Zenoh client (scouting off, loopback only), subscribes to ``vleo/sim/truth/state``
(:class:`vleo_hil.messages.TruthState`, published every simulator tick) and keeps one
sample per ``sample_dt_s``. After the run it reads ``DIR/summary.json``.

A scenario reaches the processes through ``vleo-hil up --scenario FILE [--set K=V]``:
the supervisor resolves it once (:class:`.setup.ScenarioSetup`) and writes the
simulator's set-up (``sim --setup``) and the flight software's on-board configuration
(``fsw --config``), so that no process parses the scenario again and the FSW never
imports the simulator.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vleo_hil.clock import WallTimer
from vleo_hil.devices import GSW600_SPEED_MAX_rpm

if TYPE_CHECKING:
    from .setup import ScenarioSetup

TRUTH_KEY = "vleo/sim/truth/state"
_ENDPOINT_RE = re.compile(r"zenoh (tcp/127\.0\.0\.1:\d+)")


class HilError(RuntimeError):
    """The HIL run failed (the message carries the supervisor's last output)."""


@dataclass
class HilResult:
    """Outcome of :func:`run_hil` (``output_tail``: the last 40 lines of output)."""

    returncode: int
    summary: dict[str, Any]
    truth: list[dict[str, Any]] = field(default_factory=list)
    output_tail: list[str] = field(default_factory=list)
    wall_time_s: float = 0.0
    endpoint: str = ""
    timed_out: bool = False


def run_hil(duration_s: float, run_dir: str | Path, extra_args: Sequence[str] = (),
            sample_dt_s: float = 1.0, timeout_s: float | None = None,
            python: str = sys.executable, *,
            on_line: Callable[[str], None] | None = None,
            on_truth: Callable[[Any], None] | None = None,
            on_session: Callable[[Any], Callable[[], None] | None] | None = None,
            raise_on_timeout: bool = True,
            timing: Sequence[str] = ("--lockstep",)) -> HilResult:
    """Run ``vleo-hil up`` in lockstep for ``duration_s`` and collect the truth samples
    (one per ``sample_dt_s``).

    Hooks for callers that do more with the run (the fault campaign): ``on_line`` sees
    every output line, ``on_truth`` every :class:`~vleo_hil.messages.TruthState` (from
    the Zenoh callback thread), ``on_session`` the run's Zenoh session once it is open
    and may return a clean-up called before the session closes. Past ``timeout_s`` of
    wall time the run is stopped: :class:`HilError`, or with ``raise_on_timeout=False``
    a result with ``timed_out`` set and what was collected. ``timing``: the ``up`` timing
    arguments (``("--realtime", "--speed", "5")`` for a real-time run).
    """
    import zenoh

    from vleo_hil.messages import TruthState, decode
    from vleo_hil.zenoh_session import (
        CREDENTIALS_DIR,
        ZenohSettings,
        load_credentials,
        open_session,
    )

    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError(f"duration_s: must be > 0, got {duration_s!r}")
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    cmd = [python, "-m", "testbed.cli", "up", *timing, "--duration", f"{duration_s:g}",
           "--run-dir", str(run), "--no-console", *extra_args]
    t0 = WallTimer()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            bufsize=1, cwd=str(Path(__file__).resolve().parents[2]))
    lines: list[str] = []
    samples: dict[int, dict[str, Any]] = {}
    lock = threading.Lock()
    every_ns = round(sample_dt_s * 1e9)
    endpoint = ""
    session: Any = None
    sub: Any = None
    cleanup: Callable[[], None] | None = None
    timed_out = False

    def on_sample(sample: zenoh.Sample) -> None:
        msg = decode(bytes(sample.payload.to_bytes()))
        if not isinstance(msg, TruthState):
            return
        if on_truth is not None:
            on_truth(msg)
        if msg.t_ns % every_ns:
            return
        with lock:
            samples[msg.t_ns] = {
                "t_s": msg.t_ns / 1e9, "r_ECI_m": msg.r_ECI_m, "v_ECI_mps": msg.v_ECI_mps,
                "q_ECI2B": msg.q_ECI2B, "omega_BN_B_radps": msg.omega_BN_B_radps,
                "wheel_speed_rpm": msg.wheel_speed_rpm}

    try:
        assert proc.stdout is not None
        for raw in proc.stdout:
            line = raw.rstrip()
            lines.append(line)
            if on_line is not None:
                on_line(line)
            if session is None:
                m = _ENDPOINT_RE.search(line)
                if m:
                    endpoint = m.group(1)
                    # the run's router authenticates: join as its operator
                    creds = load_credentials(run / CREDENTIALS_DIR / "operator.json")
                    session = open_session(ZenohSettings("client", (endpoint,), ()),
                                           credentials=creds)
                    sub = session.declare_subscriber(TRUTH_KEY, on_sample)
                    if on_session is not None:
                        cleanup = on_session(session)
            if timeout_s is not None and t0.elapsed_s() > timeout_s:
                proc.terminate()
                if raise_on_timeout:
                    raise HilError(f"HIL run exceeded {timeout_s} s; last output: "
                                   + " | ".join(lines[-5:]))
                timed_out = True
                break
        rc = proc.wait()
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=30)
        if cleanup is not None:
            cleanup()
        if sub is not None:
            sub.undeclare()
        if session is not None:
            session.close()
    summary_path = run / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    with lock:
        truth = [samples[k] for k in sorted(samples)]
    return HilResult(rc, summary, truth, lines[-40:], t0.elapsed_s(), endpoint, timed_out)


def truth_rows(truth: list[dict[str, Any]]) -> list[dict[str, float]]:
    """S1-style rows from truth samples (attitude error w.r.t. VNB, wind angles, wheels,
    mean semi-major axis, position)."""
    from vleo_hil.gnc import orbit, quat
    from vleo_hil.gnc.frames import OMEGA_EARTH_radps

    w_e = np.array([0.0, 0.0, OMEGA_EARTH_radps])
    rows = []
    for s in truth:
        r = np.asarray(s["r_ECI_m"])
        v = np.asarray(s["v_ECI_mps"])
        q = np.asarray(s["q_ECI2B"])
        w = np.asarray(s["omega_BN_B_radps"])
        q_err, w_err = orbit.attitude_error(q, w, r, v)
        u = quat.to_dcm(q) @ (v - np.cross(w_e, r))
        un = float(np.linalg.norm(u))
        row = {
            "t_s": float(s["t_s"]),
            "q_err_deg": 2.0 * math.degrees(math.atan2(float(np.linalg.norm(q_err[1:])),
                                                       abs(float(q_err[0])))),
            "omega_err_dps": math.degrees(float(np.linalg.norm(w_err))),
            "alpha_deg": math.degrees(math.atan2(u[2], u[0])),
            "beta_deg": math.degrees(math.asin(max(-1.0, min(1.0, u[1] / un)))),
        }
        for i, x in enumerate(s["wheel_speed_rpm"][:4]):
            row[f"wheel_rpm_{i + 1}"] = float(x)
        row["a_mean_km"] = orbit.mean_semi_major_axis(r, v) * 1e-3
        for i, c in enumerate("xyz"):
            row[f"r_ECI_m_{c}"] = float(r[i])
        rows.append(row)
    return rows


def run_hil_scenario(setup: ScenarioSetup, out: Path) -> dict[str, Any]:
    """``scenario.fidelity = "hil"``: the resolved scenario through ``vleo-hil up
    --scenario`` (given the resolved file, so that the run flies exactly ``setup``).

    The outputs are what the truth topic carries (attitude error, wind angles, wheel
    speeds, mean semi-major axis); dipoles, wheel torques and powers are FSW telemetry,
    in the run's ground archive ``hil_run/ground.sqlite``.
    """
    from .attitude_sim import attitude_figures
    from .results import write_csv
    from .setup import RESOLVED_NAME

    s = setup.config()["scenario"]
    if s["kind"] in ("grid_attitude", "requirements"):
        raise HilError(f"scenario.fidelity: {s['id'] or s['kind']} is a grid of cases; "
                       "run it at the campaign level (one HIL run per case: `vleo-hil up "
                       "--scenario FILE --set ...`)")
    out.mkdir(parents=True, exist_ok=True)
    path = out / RESOLVED_NAME
    path.write_text(setup.to_toml())
    res = run_hil(s["duration_s"], out / "hil_run", extra_args=("--scenario", str(path)),
                  sample_dt_s=max(1.0, s["output_dt_s"]))
    if res.returncode != 0 and not res.truth:
        raise HilError("vleo-hil up failed: " + " | ".join(res.output_tail[-5:]))
    rows = truth_rows(res.truth)
    cols = ("t_s", "q_err_deg", "omega_err_dps", "alpha_deg", "beta_deg", "wheel_rpm_1",
            "wheel_rpm_2", "wheel_rpm_3", "wheel_rpm_4", "a_mean_km")
    write_csv(out / "timeseries.csv", rows, cols)
    figs: dict[str, Any] = {}
    if s["kind"] == "attitude" and rows:
        for r in rows:
            r.setdefault("tau_dist_Nm", math.nan)
            r.setdefault("power_actuators_W", math.nan)
        figs = attitude_figures(rows, s["settle_threshold_deg"], GSW600_SPEED_MAX_rpm)
        for k in ("mean_disturbance_torque_Nm", "mean_actuator_power_W"):
            figs.pop(k, None)  # not in the truth topic
    elif rows:
        figs = {"a_mean_km_start": rows[0]["a_mean_km"], "a_mean_km_end": rows[-1]["a_mean_km"]}
    return {"results": figs, "hil_returncode": res.returncode, "hil_summary": res.summary,
            "rows": len(rows), "outputs": ["timeseries.csv", "hil_run/summary.json",
                                           "scenario_resolved.toml"],
            "note": "dipole, wheel torque and actuator power are FSW telemetry: see "
                    "hil_run/ground.sqlite"}


def compare_hil_campaign(duration_s: float, run_dir: str | Path, seed: int = 1,
                         settle_after_s: float | None = None,
                         settle_until_s: float | None = None,
                         use_aero_table: bool = True) -> dict[str, Any]:
    """Run the HIL level and the campaign level (attitude simulated) from the same spine
    initial state for ``duration_s`` and return their differences.

    Returned: max |Δr| [m], max |Δa_mean| [m], the q-error of both at the end and
    (if ``settle_after_s``) their rms pointing between it and ``settle_until_s`` (default
    the end) [deg], the first time either has a wheel at 99 % of its speed limit, and both row
    lists. Both levels fly the same aerodynamics: the panel-method table by default
    (``use_aero_table=True``, the simulator's default ``--aero table``), or the flat-plate
    placeholder on both sides (``--aero flat`` for the HIL run).
    """
    from sim_server.params import SpacecraftParams
    from sim_server.server import reference_initial_state

    from .attitude_sim import AttitudeRunSettings, run_attitude
    from .config import DEFAULTS, epoch_of

    hil = run_hil(duration_s, run_dir, extra_args=("--aero", "table" if use_aero_table
                                                   else "flat"))
    if hil.returncode != 0 and not hil.truth:
        raise HilError("vleo-hil up failed: " + " | ".join(hil.output_tail[-5:]))
    h_rows = truth_rows(hil.truth)
    params = SpacecraftParams()
    x0 = reference_initial_state(params)
    c_rows = run_attitude(x0, epoch_of({"orbit": DEFAULTS["orbit"]}), params,
                          AttitudeRunSettings(duration_s=duration_s, output_dt_s=1.0,
                                              seed=seed, use_aero_table=use_aero_table),
                          {})
    by_t = {round(r["t_s"]): r for r in c_rows}
    dr, da, common = [], [], []
    for h in h_rows:
        c = by_t.get(round(h["t_s"]))
        if c is None:
            continue
        common.append((h, c))
        dr.append(math.dist([h[f"r_ECI_m_{k}"] for k in "xyz"],
                            [c[f"r_ECI_m_{k}"] for k in "xyz"]))
        da.append(abs(h["a_mean_km"] - c["a_mean_km"]) * 1e3)
    if not common:
        raise HilError("no common samples between the HIL and campaign runs")
    out: dict[str, Any] = {
        "n_common": len(common), "t_end_s": common[-1][0]["t_s"],
        "max_dr_m": max(dr), "max_da_mean_m": max(da),
        "q_err_end_hil_deg": common[-1][0]["q_err_deg"],
        "q_err_end_campaign_deg": common[-1][1]["q_err_deg"],
        "q_err_start_deg": common[0][0]["q_err_deg"],
        "hil_rows": h_rows, "campaign_rows": c_rows, "hil_wall_time_s": hil.wall_time_s,
    }
    for name, i in (("hil", 0), ("campaign", 1)):
        sat = [p[i]["t_s"] for p in common
               if max(abs(p[i][f"wheel_rpm_{k}"]) for k in range(1, 5))
               >= 0.99 * GSW600_SPEED_MAX_rpm]
        out[f"first_wheel_saturation_{name}_s"] = sat[0] if sat else None
    if settle_after_s is not None:
        for name, i in (("hil", 0), ("campaign", 1)):
            end = math.inf if settle_until_s is None else settle_until_s
            q = [p[i]["q_err_deg"] for p in common
                 if settle_after_s <= p[i]["t_s"] <= end]
            out[f"pointing_rms_{name}_deg"] = (float(np.sqrt(np.mean(np.square(q))))
                                               if q else math.nan)
    return out
