"""Closed loop through the real processes and buses (lockstep): scenario S1 (docs/model.md
section 9: ECI-aligned, at rest, wheels at 0 rpm; sim_server.server.reference_initial_state)
converges to VNB and holds it. The pointing error is measured on the simulator's truth
(``vleo/sim/truth/state``), which this test subscribes to on its own Zenoh router."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import zenoh

from vleo_hil.gnc import orbit, quat
from vleo_hil.messages import TruthState, decode
from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint, make_config

ENV = dict(os.environ, PYTHONUNBUFFERED="1")
I_RW = 3e-5
RPM = 2 * math.pi / 60


def vleo(*args: str) -> list[str]:
    return [sys.executable, "-m", "testbed.cli", *args]


def summary_of(out: str) -> dict:
    line = next(x for x in out.splitlines() if x.startswith("VLEO-SUMMARY"))
    return json.loads(line.split(" ", 2)[2])


def run_s1(tmp: Path, duration: float, timeout: float) -> tuple[list[TruthState], dict, str]:
    ep = loopback_endpoint(free_tcp_port())
    truth: list[TruthState] = []
    lock = threading.Lock()

    def on(sample: zenoh.Sample) -> None:
        msg = decode(bytes(sample.payload.to_bytes()))
        if isinstance(msg, TruthState) and msg.t_ns % 1_000_000_000 == 0:
            with lock:
                truth.append(msg)

    with zenoh.open(make_config(ZenohSettings().with_endpoint(ep, listen=True))) as session:
        sub = session.declare_subscriber("vleo/sim/truth/state", on)
        sim = subprocess.Popen(
            vleo("sim", "--zenoh-connect", ep, "--lockstep", "--duration", str(duration),
                 "--fidelity", "fast"),
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp, env=ENV)
        fsw = subprocess.Popen(
            vleo("fsw", "--zenoh-connect", ep, "--lockstep", "--no-ground", "--record",
                 str(tmp / "cmds.jsonl")),
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp, env=ENV)
        try:
            sout, _ = sim.communicate(timeout=timeout)
            fout, _ = fsw.communicate(timeout=60)
        finally:
            for p in (sim, fsw):
                if p.poll() is None:
                    p.kill()
                    p.wait()
        sub.undeclare()
    assert sim.returncode == 0, sout[-3000:]
    assert fsw.returncode == 0, fout[-3000:]
    truth.sort(key=lambda m: m.t_ns)
    return truth, summary_of(fout), fout


def _analyse(truth: list[TruthState], tmp: Path) -> dict[str, float]:
    err = []
    for m in truth:
        q_err, _ = orbit.attitude_error(np.asarray(m.q_ECI2B), np.asarray(m.omega_BN_B_radps),
                                        np.asarray(m.r_ECI_m), np.asarray(m.v_ECI_mps))
        err.append(math.degrees(quat.angle_rad(q_err)))
    e = np.asarray(err)
    above = np.nonzero(e > 0.5)[0]
    settle = int(above[-1]) + 1 if above.size else 0
    speeds = np.array([m.wheel_speed_rpm for m in truth])
    dip = [json.loads(x)["dipole_B_Am2"] for x in (tmp / "cmds.jsonl").read_text().splitlines()
           if '"MagnetorquerCommand"' in x]
    return {"initial_deg": float(e[0]), "settle_s": float(settle),
            "rms_after_deg": float(np.sqrt(np.mean(e[settle:] ** 2))) if settle < len(e)
            else math.nan,
            "max_after_deg": float(e[settle:].max()) if settle < len(e) else math.nan,
            "wheel_rpm_max": float(np.abs(speeds).max()),
            "wheel_rpm_final": speeds[-1].tolist(),
            "dipole_max_Am2": float(np.abs(np.asarray(dip)).max()) if dip else 0.0,
            "n": float(len(e))}


def _check(r: dict[str, float], s: dict, duration: float) -> None:
    assert r["n"] >= duration - 2
    assert r["initial_deg"] > 30.0
    assert r["settle_s"] < 300.0
    assert r["rms_after_deg"] < 0.3
    assert r["wheel_rpm_max"] < 6000.0
    assert s["mode"] == "NOMINAL"


@pytest.mark.timeout(600)
def test_s1_converges_to_vnb_through_the_processes(tmp_path: Path) -> None:
    duration = 400.0
    truth, s, _out = run_s1(tmp_path, duration, timeout=500)
    r = _analyse(truth, tmp_path)
    print(f"S1 lockstep {duration:.0f} s (fast fidelity, tuned gains + integral): {r}")
    _check(r, s, duration)


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_s1_holds_vnb_for_20_minutes_through_the_processes(tmp_path: Path) -> None:
    duration = 1200.0
    truth, s, _out = run_s1(tmp_path, duration, timeout=1700)
    r = _analyse(truth, tmp_path)
    print(f"S1 lockstep {duration:.0f} s (fast fidelity): {r}")
    _check(r, s, duration)
