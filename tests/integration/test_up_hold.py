"""The platform checks through the real processes (`vleo-hil up --lockstep`), slow:

* a day of VNB hold on the default (symmetric) platform: NOMINAL from acquisition to the
  end, nothing lost, wheel speeds under 50 % of 6000 rpm after the acquisition slew, one
  per-orbit figure line per orbit in the summary;
* 6 h on ``wings_up`` (the paper's warning case): the wheel saturation is predicted before
  it happens, SAFE is entered once, no reset loop, the solar-array power stays positive
  in sunlight, exit 0 with the events in the archive.

``VLEO_UP_HOLD_S`` / ``VLEO_UP_WINGS_UP_S`` shorten them (seconds of flight; a 3-h run is
~8 min at 25x on an idle machine)."""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fsw import refmodels
from ground.archive import Archive
from testbed.fault_campaign import read_archive
from vleo_hil.gnc import frames, quat
from vleo_hil.harness import load_harness

ROOT = Path(__file__).resolve().parents[2]
RPM_LIMIT = 6000.0
P_MAX_W = 100.0
R_E_m = 6378137.0
N_WINGS_B = np.array([0.0, -1.0, 0.0])


def run_up(run_dir: Path, duration: float, *extra: str) -> tuple[
        subprocess.CompletedProcess[str], dict]:
    proc = subprocess.run(
        [sys.executable, "-m", "testbed.cli", "up", "--lockstep", "--duration",
         str(duration), "--run-dir", str(run_dir), "--no-console", "--quiet", *extra],
        capture_output=True, text=True, timeout=duration / 2 + 600, cwd=run_dir,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    return proc, json.loads((run_dir / "summary.json").read_text())


def archive_events(run_dir: Path) -> list[tuple[float, str]]:
    """STATUSTEXT events (t [s], text), the 50-character chunks of one event joined."""
    arch = Archive(f"sqlite:///{(run_dir / 'ground.sqlite').resolve()}")
    try:
        rows = arch.events("statustext")
    finally:
        arch.close()
    out: list[tuple[float, str]] = []
    for t_ns, _rx, _kind, _sev, text in rows:
        if out and len(out[-1][1]) % 50 == 0 and out[-1][0] == t_ns / 1e9 and \
                len(out[-1][1]) > 0:
            out[-1] = (out[-1][0], out[-1][1] + text)  # the next chunk of the same event
        else:
            out.append((t_ns / 1e9, text))
    return out


def solar_power_W(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """P_SA = P_max max(0, n_SA · ŝ_B) (docs/model.md (58)) from the downlinked attitude and
    position estimates and the analytic Sun, in sunlight only (cylindrical shadow)."""
    ch = ["att.q0", "att.q1", "att.q2", "att.q3", "orbit.rx_m", "orbit.ry_m", "orbit.rz_m"]
    d = read_archive(run_dir / "ground.sqlite", ch)
    t = d["att.q0"][0]
    tr = d["orbit.rx_m"][0]
    ts = frames.TimeScales(load_harness().epoch_utc)
    power, times = [], []
    for k in range(0, t.size, 10):
        j = int(np.searchsorted(tr, t[k]))
        if j >= tr.size:
            break
        r = np.array([d[c][1][j] for c in ch[4:]])
        q = np.array([d[c][1][k] for c in ch[:4]])
        s_N = refmodels.sun_direction_ECI(ts.tt_days_since_j2000(round(t[k] * 1e9)), r)
        along = float(r @ s_N)
        if along < 0 and float(np.linalg.norm(r - along * s_N)) < R_E_m:
            continue  # eclipse: no power whatever the attitude
        power.append(P_MAX_W * max(0.0, float(N_WINGS_B @ quat.rotate(q, s_N))))
        times.append(t[k])
    return np.array(times), np.array(power)


@pytest.mark.slow
@pytest.mark.timeout(6 * 3600)
def test_up_day_of_vnb_hold_on_the_default_platform(tmp_path: Path) -> None:
    duration = float(os.environ.get("VLEO_UP_HOLD_S", 86400))
    proc, s = run_up(tmp_path, duration)
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert s["reconcile"]["ok"] and s["reconcile"]["lost"] == 0  # nothing lost
    f = s["fsw"]
    assert f["mode"] == "NOMINAL" and f["safe_entries"] == 0 and f["nav_resets"] == 0
    assert not f["saturation_forecast"]
    ev = archive_events(tmp_path)
    t_nom = next(t for t, e in ev if "-> NOMINAL" in e)
    assert not [e for t, e in ev if t > t_nom and "mode NOMINAL ->" in e]  # NOMINAL to the end
    d = read_archive(tmp_path / "ground.sqlite", [f"rw{i}.speed_rpm" for i in range(4)])
    peak = max(float(np.max(np.abs(v[t > t_nom + 600.0]))) for t, v in d.values())
    orbits = f["orbits"]
    print(f"{duration:.0f} s: NOMINAL at {t_nom:.0f} s, max |rpm| after the slew {peak:.0f}, "
          f"{len(orbits)} orbits")
    for o in orbits:
        print(f"  orbit {o['number']}: tau_res {o['tau_res_B_Nm']} N m, max |rpm| "
              f"{max(o['rpm_max']):.0f}, dipole use {100 * o['dipole_use']:.1f} %")
    assert peak < 0.5 * RPM_LIMIT
    assert len(orbits) >= math.floor((duration - t_nom) / 5400.0) - 1
    assert "per orbit" in proc.stdout or not orbits


@pytest.mark.slow
@pytest.mark.timeout(6 * 3600)
def test_up_wings_up_six_hours_survives_in_safe(tmp_path: Path) -> None:
    duration = float(os.environ.get("VLEO_UP_WINGS_UP_S", 6 * 3600))
    text = (ROOT / "vleo_hil" / "data" / "harness_default.toml").read_text()
    assert 'layout = "symmetric"' in text
    harness = tmp_path / "wings_up.toml"
    harness.write_text(text.replace('layout = "symmetric"', 'layout = "wings_up"'))
    proc, s = run_up(tmp_path, duration, "--harness", str(harness))
    assert proc.returncode == 0, proc.stdout[-3000:]
    f = s["fsw"]
    ev = archive_events(tmp_path)
    pred = [t for t, e in ev if e.startswith("wheel saturation predicted")]
    safe = [(t, e) for t, e in ev if "-> SAFE" in e]
    resets = [t for t, e in ev if e.startswith("navigation reset")]
    tp, power = solar_power_W(tmp_path)
    after = tp > safe[0][0] if safe else tp > 0
    print(f"wings_up {duration:.0f} s: forecast at {pred[:1]}, SAFE {safe}, resets "
          f"{len(resets)}, summary SAFE entries {f['safe_entries']}, mode {f['mode']}; "
          f"power in sunlight after SAFE min {power[after].min():.1f} W mean "
          f"{power[after].mean():.1f} W")
    assert pred and safe and pred[0] < safe[0][0]
    assert "wheel saturation" in safe[0][1]
    assert len(safe) == 1 and f["safe_entries"] == 1
    # no reset loop: a filter that fails in SAFE stays off for a doubling hold-off
    # (GncConfig.nav_holdoff_s, 10 min first), so resets are at least that far apart
    assert all(b - a >= 600.0 for a, b in itertools.pairwise(resets))
    assert len(resets) <= 1 + duration / 3600.0
    assert f["mode"] == "SAFE"
    assert power[after].size and float(power[after].min()) > 0.0
