"""S1 on the default (symmetric) platform at the campaign level and the HIL level, for the
tuned and the paper presets (slow): settles, no wheel saturation (the slew's bound); the rms
pointing after settling and the settling time are printed (docs/fsw.md section 6).

Through the CLI, as a user runs it: ``vleo-hil scenario run S1 --set
control.attitude_preset=P [--set scenario.fidelity=hil] --out DIR``. ``VLEO_S1_S``
shortens the runs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

#: both presets acquire through the rate-bounded slew (fsw/control/slew.py: 0.6 of the
#: wheel limit, ζ >= 0.7); the paper preset then holds with its own, lightly damped gains
#: (ζ ≈ 0.02, docs/model.md section 8), so its pointing after settling is looser
SETTLE_BOUND_S = {"tuned": 600.0, "paper": 600.0}
RMS_BOUND_DEG = {"tuned": 0.3, "paper": 1.0}
#: the slew's bound plus the orbit rate's momentum and the command lag
WHEEL_BOUND_RPM = 0.65 * 6000.0


def run_s1(out: Path, preset: str, fidelity: str, duration: float) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "testbed.cli", "scenario", "run", "S1", "--set",
         f"control.attitude_preset={preset}", "--set", f"scenario.fidelity={fidelity}",
         "--set", f"scenario.duration_s={duration}", "--out", str(out)],
        capture_output=True, text=True, timeout=duration + 1800, cwd=out.parent)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    return json.loads((out / "summary.json").read_text())["results"]


@pytest.mark.slow
@pytest.mark.timeout(4 * 3600)
@pytest.mark.parametrize("fidelity", ["campaign", "hil"])
@pytest.mark.parametrize("preset", ["tuned", "paper"])
def test_s1_settles_without_wheel_saturation(tmp_path: Path, preset: str,
                                             fidelity: str) -> None:
    duration = float(os.environ.get("VLEO_S1_S", 3600))
    r = run_s1(tmp_path / "out", preset, fidelity, duration)
    print(f"S1 {fidelity} {preset}: settling {r['settling_time_s']} s, rms after "
          f"{r['pointing_rms_deg']} deg, max wheel {r['max_wheel_rpm']:.0f} rpm, "
          f"saturation {r['wheel_saturation']}")
    assert r["wheel_saturation"] is False and r["max_wheel_rpm"] < WHEEL_BOUND_RPM
    assert r["settling_time_s"] is not None
    assert r["settling_time_s"] < SETTLE_BOUND_S[preset]
    assert r["pointing_rms_deg"] < RMS_BOUND_DEG[preset]
