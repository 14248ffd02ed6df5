"""What every scenario run writes: the CSV columns, summary.json, the progress bar.

Shared by the runner (:mod:`.runner`), the HIL level (:mod:`.hil`), the detail window
(:mod:`.detail`) and the sweeps (:mod:`.sweep`), so none of them imports another for it.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import subprocess
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

COLUMNS: dict[str, tuple[str, ...]] = {
    "S1": ("t_s", "q_err_deg", "omega_err_dps", "alpha_deg", "beta_deg", "wheel_rpm_1",
           "wheel_rpm_2", "wheel_rpm_3", "wheel_rpm_4", "dipole_Am2_x", "dipole_Am2_y",
           "dipole_Am2_z", "tau_rw_Nm_x", "tau_rw_Nm_y", "tau_rw_Nm_z", "power_actuators_W",
           "tau_dist_Nm", "tau_aero_Nm"),
    "S3": ("t_s", "alt_mean_km", "alt_km", "rho_kgm3", "n_O_m3", "n_N2_m3", "n_O2_m3",
           "drag_N", "a_km", "e"),
    "S4": ("t_s", "dissociation", "a_km", "e", "e_err", "voltage_V", "mdot_ugs", "drag_N",
           "thrust_N", "power_abep_W", "power_sa_W", "alt_mean_km"),
    "S2": ("alt_km", "cog_y_m", "mean_disturbance_torque_Nm", "mean_actuator_power_W",
           "pointing_rms_deg", "wheel_saturation", "max_wheel_rpm", "settling_time_s"),
    "S5": ("alt_km", "eta_prod", "eta_c", "r_itk", "drag_N", "rho_kgm3", "power_abep_W",
           "mdot_ugs", "voltage_nodiss_V", "voltage_diss_V", "n_thr_m3", "impulse_Ns"),
}
KIND_COLUMNS = {"attitude": "S1", "grid_attitude": "S2", "decay": "S3",
                "maintenance": "S4", "requirements": "S5"}


def software_version() -> str:
    """Package version and, if available, the git commit of the source tree."""
    try:
        from importlib.metadata import version

        v = version("vleo-hil")
    except Exception:  # not installed: fall back
        v = "unknown"
    try:
        root = Path(__file__).resolve().parents[2]
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=5).stdout.strip()
        if sha:
            v += f"+g{sha}"
    except (OSError, subprocess.SubprocessError):
        pass
    return v


def machine() -> dict[str, Any]:
    """Host description for the summary."""
    return {"platform": platform.platform(), "python": platform.python_version(),
            "cpus": os.cpu_count(), "processor": platform.processor() or platform.machine()}


class Progress:
    """tqdm bar over simulated seconds (shows speed as sim-s per wall-s and the ETA)."""

    def __init__(self, total_s: float, enabled: bool, desc: str) -> None:
        self.bar: Any = None
        self.done = 0.0
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=round(total_s), unit="sim-s", unit_scale=True, desc=desc,
                            dynamic_ncols=True, smoothing=0.1)

    def __call__(self, t_s: float) -> None:
        if self.bar is not None and t_s > self.done:
            self.bar.update(round(t_s) - round(self.done))
            self.done = t_s

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@contextmanager
def progress_bar(total_s: float, enabled: bool, desc: str) -> Iterator[Progress]:
    p = Progress(total_s, enabled, desc)
    try:
        yield p
    finally:
        p.close()


def write_csv(path: Path, rows: list[dict[str, Any]], columns: tuple[str, ...]) -> None:
    """Rows as CSV with the given leading columns, then any further keys (sorted)."""
    extra = sorted({k for r in rows for k in r} - set(columns))
    cols = list(columns) + extra
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([_fmt(r.get(c)) for c in cols])


def _fmt(v: Any) -> Any:
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, float):
        return repr(float(v)) if math.isfinite(v) else "nan"
    return "" if v is None else v


def offset_progress(prog: Callable[[float], None], base_s: float) -> Callable[[float], None]:
    """Progress callback of a sub-run that starts ``base_s`` into the bar."""

    def f(t_s: float) -> None:
        prog(base_s + t_s)

    return f


def write_summary(out: Path, cfg: dict[str, Any], summary: dict[str, Any], started: str
                   ) -> None:
    s = cfg["scenario"]
    doc = {
        "scenario": s["id"], "kind": s["kind"], "fidelity": s["fidelity"],
        "campaign": cfg["campaign"], "seed": s["seed"], "software_version": software_version(),
        "started_utc": started, "machine": machine(), "inputs": cfg, **summary,
    }
    (out / "summary.json").write_text(json.dumps(doc, indent=2, default=_json_default) + "\n")


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
