"""Days of VNB hold on the default platform: the in-process closed loop of
test_gnc_closed_loop (truth at fast fidelity with the simulator's panel-method aero table
for the symmetric layout, docs/model.md sensors, fsw.gnc.gnc_step) with the paper's hardware
(0.3 A m²) and the default gains. The wheel momentum stays bounded by the unloading, far
from saturation; the per-orbit figures (fsw.fdir) come out as one event per orbit.

Slow (1 day ≈ 10-20 min, 7 days ≈ 1-2 h on one core); run with ``-m slow``.
``VLEO_HOLD_S`` shortens them (seconds of flight) for a quick check."""

from __future__ import annotations

import math
import os
import re

import numpy as np
import pytest
from test_gnc_closed_loop import closed_loop  # beside this file (rootdir import mode)

from fsw.control.actuators import H_MAX_WHEEL_Nms
from vleo_hil.messages import Mode

RPM_LIMIT = 6000.0


def hold_figures(duration_s: int, layout: str = "symmetric") -> dict[str, object]:
    run = closed_loop(duration_s, aero_table=True, layout=layout, record_every=10)
    t = np.asarray(run.truth_t_s)
    modes = [tm.mode for tm in run.tm]
    t_nom = next(t[i] for i, m in enumerate(modes) if m == Mode.NOMINAL)
    after = t >= t_nom + 600.0  # after the acquisition slew and its settling
    rpm = np.abs(np.array([tm.h_RW_Nms for tm in run.tm])) / H_MAX_WHEEL_Nms * RPM_LIMIT
    err = np.asarray(run.truth_err_deg)
    orbits = [e for _, e in run.events if e.startswith("orbit ")]
    per_orbit = []
    for e in orbits:
        m = re.search(r"residual torque \[(.*?)\] N m, wheel \|rpm\| max (\d+).*dipole use "
                      r"([\d.]+) %", e)
        assert m, e
        per_orbit.append(([float(x) for x in m.group(1).split(",")], float(m.group(2)),
                          float(m.group(3))))
    return {"run": run, "t_nominal_s": float(t_nom), "modes_after": set(modes[int(
        np.argmax(t >= t_nom)):]), "rpm_max_after": float(rpm[after].max()),
            "rms_deg": float(np.sqrt(np.mean(err[after] ** 2))),
            "max_err_deg": float(err[after].max()), "orbits": per_orbit,
            "safe_entries": run.tm[-1].safe_entries, "nav_resets": run.tm[-1].nav_resets,
            "warnings": [e for _, e in run.events if "saturation predicted" in e]}


@pytest.mark.slow
@pytest.mark.timeout(4 * 3600)
@pytest.mark.parametrize("days", [1, 7])
def test_vnb_hold_for_days_on_the_symmetric_platform(days: int) -> None:
    duration = int(os.environ.get("VLEO_HOLD_S", days * 86400))
    f = hold_figures(duration)
    print(f"{duration / 86400:.2f} d: NOMINAL at {f['t_nominal_s']:.0f} s, max |rpm| after "
          f"the slew {f['rpm_max_after']:.0f}, pointing rms {f['rms_deg']:.4f} deg (max "
          f"{f['max_err_deg']:.3f}), SAFE entries {f['safe_entries']}, resets "
          f"{f['nav_resets']}, orbits {len(f['orbits'])}")
    for k, (tau, rmax, use) in enumerate(f["orbits"], 1):  # type: ignore[arg-type]
        print(f"  orbit {k}: tau_res {tau} N m, max |rpm| {rmax:.0f}, dipole use {use:.1f} %")
    assert f["modes_after"] == {Mode.NOMINAL}
    assert f["safe_entries"] == 0 and f["nav_resets"] == 0
    assert f["rpm_max_after"] < 0.5 * RPM_LIMIT
    assert not f["warnings"]
    assert f["rms_deg"] < 0.3
    n_orb = len(f["orbits"])  # type: ignore[arg-type]
    assert n_orb >= math.floor((duration - f["t_nominal_s"]) / 5400.0) - 1  # type: ignore[operator]
    # bounded: the last orbits' peak speed is not growing against the first full ones
    if n_orb >= 6:
        first = max(o[1] for o in f["orbits"][1:3])  # type: ignore[index]
        last = max(o[1] for o in f["orbits"][-2:])  # type: ignore[index]
        assert last < max(2.0 * first, 0.25 * RPM_LIMIT)


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_wings_up_survival_in_process() -> None:
    """``wings_up`` (the paper's warning case), 80 min in-process with the aero table: the
    saturation is predicted before it happens, SAFE is entered once and not left, no
    filter reset, and in SAFE the wings face the Sun (true power ≥ 90 W: the spin-down
    ceiling 1e-6 N m; 2e-6 lost the Sun after 30 min, docs/fsw.md 6b)."""
    run = closed_loop(4800, layout="wings_up", aero_table=True, record_every=10)
    ev = run.events
    pred = [k for k, e in ev if e.startswith("wheel saturation predicted")]
    safe = [k for k, e in ev if "-> SAFE" in e]
    modes = [tm.mode for tm in run.tm]
    i0 = modes.index(Mode.SAFE)
    power = 100.0 * np.maximum(0.0, np.cos(np.radians(np.asarray(run.sun_angle_deg[i0:]))))
    print(f"forecast at {pred[:1]} s, SAFE at {safe} s, resets {run.tm[-1].nav_resets}, "
          f"power in SAFE min {power.min():.1f} W mean {power.mean():.1f} W")
    assert pred and safe and pred[0] < safe[0] and len(safe) == 1
    assert set(modes[i0:]) == {Mode.SAFE}
    assert run.tm[-1].nav_resets == 0
    assert float(power.min()) >= 90.0
