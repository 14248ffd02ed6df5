"""Cost of the environment models: one full evaluation and each part.

Run: ``.venv/bin/python benchmarks/bench_environment.py [--n 2000]``. Times are medians of
repeated batches; every figure is also given as a ratio to a point-mass gravity call
measured in the same run (the baseline), so the table compares across machines.
The state advances 0.1 s per call along a 250 km circular orbit, as in the attitude loop,
so the cached paths (MSIS interval, Sun interpolation, IGRF epoch refresh) behave as in a run.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable
from datetime import datetime

import numpy as np

from sim_server.environment import Environment, EnvironmentConfig
from sim_server.environment.atmosphere import Atmosphere
from sim_server.environment.gravity import GravityModel
from sim_server.environment.magfield import MagneticField
from sim_server.environment.spaceweather import SpaceWeather
from sim_server.environment.sun import SunModel, eclipse_factor
from vleo_hil.gnc.frames import TimeScales

EPOCH = datetime(2012, 4, 18)
A_m = 6621e3
DT_NS = 100_000_000  # 0.1 s


def _orbit(k: int) -> tuple[np.ndarray, np.ndarray]:
    n = math.sqrt(3.986004415e14 / A_m**3)
    u = n * k * 0.1
    inc = math.radians(96.5)
    r = A_m * np.array([math.cos(u), math.sin(u) * math.cos(inc), math.sin(u) * math.sin(inc)])
    v = A_m * n * np.array([-math.sin(u), math.cos(u) * math.cos(inc),
                            math.cos(u) * math.sin(inc)])
    return r, v


def _time_per_call(fn: Callable[[int], object], n: int, repeats: int = 5) -> float:
    """Median seconds per call of fn(k) over ``repeats`` batches of ``n`` calls."""
    fn(0)  # warm-up (JIT, caches)
    out = []
    k0 = 1
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(k0, k0 + n):
            fn(k)
        out.append((time.perf_counter() - t0) / n)
        k0 += n
    return statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=2000, help="calls per batch")
    args = ap.parse_args()
    n = args.n

    ts = TimeScales(EPOCH)
    states = [_orbit(k) for k in range(6 * n + 10)]
    point = GravityModel.from_settings("point")
    g120 = GravityModel.from_settings("egm2008", 120, 120)
    j2 = GravityModel.from_settings("j2")
    sw = SpaceWeather()
    atm = Atmosphere(ts, sw)
    atm10 = Atmosphere(ts, sw, update_interval_s=10.0)
    mf = MagneticField()
    mf.set_epoch(EPOCH)
    sun_de = SunModel("de421")
    sun_de_i = SunModel("de421", interp_interval_s=60.0)
    sun_an = SunModel("analytic")
    r_sun = sun_de.sun_ECI_m(*ts.jd_tt(0))
    env_full = Environment(EnvironmentConfig(epoch_utc=EPOCH, duration_s=86400.0))
    env_fast = Environment(EnvironmentConfig(epoch_utc=EPOCH, duration_s=86400.0,
                                             msis_update_interval_s=10.0))
    C0 = ts.C_ECI2ECEF(0)
    r_e = [C0 @ s[0] for s in states]

    rows: list[tuple[str, Callable[[int], object]]] = [
        ("baseline: point-mass gravity (ECEF)", lambda k: point.acceleration_ECEF(r_e[k])),
        ("gravity J2 (ECEF)", lambda k: j2.acceleration_ECEF(r_e[k])),
        ("gravity EGM2008 120x120 (ECEF)", lambda k: g120.acceleration_ECEF(r_e[k])),
        ("Environment.gravity_only 120x120 (ECI, incl. ERA)",
         lambda k: env_full.gravity_only(k * DT_NS, states[k][0])),
        ("ECI->ECEF matrix (TimeScales.C_ECI2ECEF)", lambda k: ts.C_ECI2ECEF(k * DT_NS)),
        ("NRLMSISE-00 direct (pymsis, per call)", lambda k: atm.sample(k * DT_NS, r_e[k])),
        ("NRLMSISE-00 cached, 10 s interval", lambda k: atm10.sample(k * DT_NS, r_e[k])),
        ("IGRF-14 degree 13 (ECEF)", lambda k: mf.B_ECEF_T(r_e[k])),
        ("Sun DE421 direct", lambda k: sun_de.sun_ECI_m(*ts.jd_tt(k * DT_NS))),
        ("Sun DE421, 60 s interpolation", lambda k: sun_de_i.sun_ECI_m(*ts.jd_tt(k * DT_NS))),
        ("Sun analytic", lambda k: sun_an.sun_ECI_m(*ts.jd_tt(k * DT_NS))),
        ("eclipse factor", lambda k: eclipse_factor(states[k][0], r_sun)),
        ("FULL evaluate (120x120, MSIS every call, IGRF, DE421 interp)",
         lambda k: env_full.evaluate(k * DT_NS, *states[k])),
        ("FULL evaluate (120x120, MSIS cached 10 s, IGRF, DE421 interp)",
         lambda k: env_fast.evaluate(k * DT_NS, *states[k])),
    ]
    results = []
    for name, fn in rows:
        results.append((name, _time_per_call(fn, n)))
    base = results[0][1]
    print(f"{'part':66s} {'µs/call':>9s} {'x baseline':>11s}")
    for name, t in results:
        print(f"{name:66s} {t * 1e6:9.2f} {t / base:11.1f}")
    full = results[-1][1]
    print(f"\nfull environment at a 0.1 s step (MSIS cached): {0.1 / full:,.0f} x real time "
          "for the environment alone (one evaluation per step)")


if __name__ == "__main__":
    main()
