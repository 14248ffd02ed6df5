"""FSW cycle-time benchmark: navigation (EKF or MEKF) + derived outputs + control.

One 1 Hz cycle = nav_step with gyro, two star trackers and GPS, derived outputs
(elements, mean a, attitude error relative to VNB), attitude law (42), wheel allocation,
magnetorquer unloading and the ABEP voltage law. Reports p50/p99 in milliseconds and as
a ratio to a baseline measured in the same run: one numpy 16x16 covariance propagation
``F @ P @ F.T + Q``. Target: p99 < 2 ms per cycle. Wall-clock percentiles include
preemption by other processes on a shared machine; the thread-CPU percentiles do not
(thread_time has a coarse resolution on some kernels).

The full flight-software step :func:`fsw.gnc.gnc_step` (watchdogs, ground commands,
navigation with a separate update at the star-tracker sample time, TRIAD reference
models when needed, modes, PID VNB hold, allocation, unloading, (57), telemetry record)
is measured the same way ("gnc_step" lines), with the default harness configuration and
self-consistent samples from its own estimate.

Run: ``.venv/bin/python benchmarks/bench_fsw.py [--cycles N] [--repeat K]``
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from fsw.control import actuators, attitude, orbit_law
from fsw.gnc import GncConfig, GncInputs, GncState, gnc_step
from fsw.nav import NavInputs, NavParams, derived_outputs, init_state, nav_step
from vleo_hil.gnc import frames, orbit, quat
from vleo_hil.harness import load_harness
from vleo_hil.messages import (
    GpsSample,
    GyroSample,
    MagnetometerSample,
    MagnetorquerStatus,
    PpuTelemetry,
    StarTrackerSample,
    SunSensorSample,
    WheelSample,
)


def _percentiles(samples_s: list[float]) -> tuple[float, float]:
    a = np.array(samples_s) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


CPU: list[float] = []  # thread CPU time of each FSW cycle [s] (excludes preemption)


def baseline(n: int) -> list[float]:
    rng = np.random.default_rng(0)
    F = np.eye(16) + 1e-3 * rng.normal(size=(16, 16))
    P = np.eye(16)
    Q = 1e-6 * np.eye(16)
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        P = F @ P @ F.T + Q
        out.append(time.perf_counter() - t0)
        P = 0.5 * (P + P.T) / max(1.0, float(np.abs(P).max()))
    return out


def fsw_cycle(kind: str, n: int) -> list[float]:
    p = NavParams()
    el = orbit.OrbitalElements(6621e3, 0.0, math.radians(96.5), math.radians(296.4), 0, 0, 0)
    r, v = orbit.state_from_elements(el)
    q = orbit.q_ECI2VNB(r, v)
    x = np.concatenate((r, v, q, np.array([0.0, -1.16e-3, 0.0]), np.zeros(3)))
    sig0 = np.array([5.0] * 3 + [0.05] * 3 + [1e-3] * 3 + [1e-4] * 3 + [1e-4] * 3)
    s = init_state(kind, x, sig0)
    mounts = [np.array(mt) for mt in p.q_B2S_st]
    C = np.eye(3)
    h = np.zeros(4)
    B_B = np.array([1e-5, -2e-5, 2.5e-5])
    law = orbit_law.OrbitLawState()
    lp = orbit_law.OrbitLawParams()
    out = []
    for _ in range(n):
        xt = s.x
        inp = NavInputs(omega_B_radps=xt[10:13] + xt[13:16],
                        q_ECI2S_st=tuple(quat.multiply(xt[6:10], mt) for mt in mounts),
                        r_ECEF_gps_m=xt[0:3] + 0.5, C_ECI2ECEF=C)
        t0 = time.perf_counter()
        c0 = time.thread_time()
        s, _ = nav_step(s, inp, p)
        d = derived_outputs(s.x, p)
        tau = attitude.attitude_torque(d.q_VNB2B, d.omega_BV_B_radps, s.x[10:13], h)
        alloc = actuators.allocate_wheels(tau, h_RW_Nms=h)
        m = actuators.unloading_dipole(B_B, h)
        law, cmd = orbit_law.voltage_step(law, d.a_mean_m, d.e_mean, d.argp_mean_rad,
                                          d.nu_mean_rad, 6631e3, 0.0, 1.0, lp)
        out.append(time.perf_counter() - t0)
        CPU.append(time.thread_time() - c0)
        h = h + alloc.hdot_Nm
        del m, cmd
    return out


def gnc_cycles(kind: str, n: int, star_lag_ns: int = 400_000_000,
               reference: str = "vnb") -> list[float]:
    """Full gnc_step per 1 Hz cycle; samples made from the step's own estimate (VNB hold),
    tracker samples ``star_lag_ns`` old (as in HIL: 2 Hz, replies one tick after a poll);
    ``reference`` is GncConfig.reference ("wind": the wind-aligned frame, its rate too)."""
    cfg = GncConfig.from_harness(load_harness(), filter_kind=kind, reference=reference)
    ts = frames.TimeScales(cfg.epoch_utc)
    el = orbit.OrbitalElements(6621e3, 0.0, math.radians(96.5), math.radians(296.4), 0, 0, 0)
    r, v = orbit.state_from_elements(el)
    q = orbit.q_ECI2VNB(r, v)
    w = np.array([0.0, -1.16e-3, 0.0])
    state = GncState()
    out = []
    NS = 1_000_000_000
    for k in range(n):
        t_ns = k * NS
        if state.nav is not None:
            x = state.nav.x
            r, v, q, w = x[0:3], x[3:6], x[6:10], x[10:13]
        C = ts.C_ECI2ECEF(t_ns)
        t_st = max(0, t_ns - star_lag_ns)
        stars = tuple(StarTrackerSample(t_ns=t_st, tracker_id=i, q_ECI2S=tuple(
            quat.multiply(q, np.asarray(mt))), valid=True, star_count=12)
            for i, mt in zip(cfg.star_ids, cfg.nav.q_B2S_st, strict=True))
        inputs = GncInputs(
            gyro=GyroSample(t_ns=t_ns, omega_B_radps=tuple(w), temperature_C=20.0, counter=k),
            star=stars,
            sun=(SunSensorSample(t_ns=t_ns, sensor_id=1, sun_S=(0.0, 0.0, 1.0), valid=True),),
            mag=MagnetometerSample(t_ns=t_ns, B_S_T=(1e-5, -2e-5, 2.5e-5),
                                   temperature_C=20.0, status=0),
            gps=GpsSample(t_ns=t_ns, r_ECEF_m=tuple(C @ r),
                          v_ECEF_mps=tuple(frames.v_ECI_to_ECEF(r, v, C)), gps_week=0,
                          gps_ms=0, valid=True, sigma_r_m=1.5),
            wheels=tuple(WheelSample(t_ns=t_ns, wheel_id=i, speed_rpm=100.0 * i,
                                     torque_Nm=0.0, current_A=0.0, status=0)
                         for i in range(1, 5)),
            magnetorquer=MagnetorquerStatus(t_ns=t_ns, dipole_B_Am2=(0.0, 0.0, 0.0), status=0),
            ppu=PpuTelemetry(t_ns=t_ns, voltage_V=1500.0, beam_current_A=0.0, power_W=0.0,
                             enabled=False, fault_flags=0))
        t0 = time.perf_counter()
        c0 = time.thread_time()
        state, _, _ = gnc_step(state, inputs, t_ns, cfg)
        out.append(time.perf_counter() - t0)
        CPU.append(time.thread_time() - c0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cycles", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=1,
                    help="repeat the whole measurement (a shared machine is noisy)")
    args = ap.parse_args()
    for _ in range(args.repeat):
        _measure(args.cycles)


def _measure(cycles: int) -> None:
    base = baseline(cycles * 10)
    b50, b99 = _percentiles(base)
    print(f"baseline 16x16 F P F^T + Q: p50 {b50 * 1e3:.1f} us, p99 {b99 * 1e3:.1f} us")
    for kind in ("ekf", "mekf"):
        fsw_cycle(kind, 50)  # warm-up
        CPU.clear()
        c50, c99 = _percentiles(fsw_cycle(kind, cycles))
        t50, t99 = _percentiles(CPU)
        verdict = "PASS" if c99 < 2.0 else "FAIL"
        print(f"{kind}: FSW cycle wall p50 {c50:.3f} ms ({c50 / b50:.0f}x baseline), p99 "
              f"{c99:.3f} ms ({c99 / b99:.0f}x baseline)  target p99 < 2 ms: {verdict}; "
              f"thread CPU p50 {t50:.3f} ms, p99 {t99:.3f} ms")
    for kind, ref in (("ekf", "vnb"), ("mekf", "vnb"), ("mekf", "wind")):
        gnc_cycles(kind, 50, reference=ref)  # warm-up
        CPU.clear()
        c50, c99 = _percentiles(gnc_cycles(kind, cycles, reference=ref)[5:])
        t50, t99 = _percentiles(CPU[5:])
        verdict = "PASS" if c99 < 2.0 else "FAIL"
        print(f"{kind} ({ref} reference): gnc_step wall p50 {c50:.3f} ms "
              f"({c50 / b50:.0f}x baseline), p99 "
              f"{c99:.3f} ms ({c99 / b99:.0f}x baseline)  target p99 < 2 ms: {verdict}; "
              f"thread CPU p50 {t50:.3f} ms, p99 {t99:.3f} ms")


if __name__ == "__main__":
    main()
