"""Aerodynamics speed: table build time and interpolator cost per call (not a test).

Prints
  (a) the time to build the table for the default geometry and grid (5 deg, packaged
      platform at its panel size), with panel and occluder counts, and the cost of one
      direct panel evaluation;
  (b) the cost per call of ``AeroTable.coefficients`` and ``AeroTable.force_torque``
      (the simulator's hot-loop call, target < 5 us), of the batched API per element,
      and of two baselines measured in the same run: scipy RegularGridInterpolator
      (one point per call) and a plain-numpy bilinear lookup; speeds are reported as
      ratios against them (bilinear against bilinear).

Usage:  .venv/bin/python benchmarks/bench_aero.py [--quick] [--calls N]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim_server.aero import (  # noqa: E402
    AeroTable,
    FlowState,
    build_table,
    direct_coefficients,
    load_geometry,
    mesh_geometry,
)


def per_call(fn: Callable[[], object], n: int, repeats: int = 5) -> float:
    """Best-of-``repeats`` mean wall time per call [s]."""
    fn()
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def numpy_bilinear(table: AeroTable) -> Callable[[float, float], np.ndarray]:
    """A straightforward numpy bilinear lookup of the same table (baseline)."""
    a0, b0 = math.radians(table.alpha_deg[0]), math.radians(table.beta_deg[0])
    da = math.radians(table.alpha_deg[1] - table.alpha_deg[0])
    db = math.radians(table.beta_deg[1] - table.beta_deg[0])
    data = table.data
    na, nb = data.shape[:2]

    def f(alpha: float, beta: float) -> np.ndarray:
        a = (alpha + math.pi) % (2 * math.pi) - math.pi
        fa, fb = (a - a0) / da, (beta - b0) / db
        i = int(np.clip(np.floor(fa), 0, na - 2))
        j = int(np.clip(np.floor(fb), 0, nb - 2))
        ta, tb = fa - i, fb - j
        w = np.array([(1 - ta) * (1 - tb), ta * (1 - tb), (1 - ta) * tb, ta * tb])
        cell = np.stack([data[i, j], data[i + 1, j], data[i, j + 1], data[i + 1, j + 1]])
        return w @ cell

    return f


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="10 deg grid, fewer calls")
    ap.add_argument("--calls", type=int, default=100_000, help="calls per timing")
    args = ap.parse_args()
    n = 10_000 if args.quick else args.calls
    res = 10.0 if args.quick else 5.0

    geom = load_geometry()
    panels = mesh_geometry(geom)
    flow = FlowState.from_msis()
    direct_coefficients(panels, 0.1, 0.1, flow)  # JIT warm-up (cached after first run)
    t_direct = per_call(lambda: direct_coefficients(panels, 0.3, 0.2, flow), 50, 3)
    t0 = time.perf_counter()
    cubic = build_table(panels, flow, res)
    t_build = time.perf_counter() - t0
    table = cubic.with_method("linear")  # same computation as the baselines
    n_pts = table.data.shape[0] * table.data.shape[1]
    print("(a) table build")
    print(f"    panels {panels.n_panels}, occluders {panels.occluders_B_m.shape[0]}, "
          f"panel size {geom.panel_size_m} m, grid {res} deg = {n_pts} points")
    print(f"    build time {t_build:.2f} s; one direct evaluation {t_direct * 1e3:.3f} ms")

    from scipy.interpolate import RegularGridInterpolator

    rgi = RegularGridInterpolator((np.radians(table.alpha_deg), np.radians(table.beta_deg)),
                                  table.data, method="linear")
    npb = numpy_bilinear(table)
    u = np.array([7700.0, 150.0, -300.0])
    dr = np.array([0.0, 0.01, 0.0])
    a, b = math.atan2(u[2], u[0]), math.asin(u[1] / float(np.linalg.norm(u)))
    # all four give the same numbers
    ref = np.concatenate(table.coefficients(a, b))
    assert np.allclose(rgi([a, b])[0], ref, rtol=1e-12)
    assert np.allclose(npb(a, b), ref, rtol=1e-12)

    t_coef = per_call(lambda: table.coefficients(a, b), n)
    t_ft_cubic = per_call(lambda: cubic.force_torque(u, 5.3e-11, dr), n)
    t_coef_cubic = per_call(lambda: cubic.coefficients(a, b), n)
    t_ft = per_call(lambda: table.force_torque(u, 5.3e-11, dr), n)
    t_rgi = per_call(lambda: rgi([a, b]), max(n // 20, 500))
    t_np = per_call(lambda: npb(a, b), max(n // 5, 1000))
    m = 100_000
    rng = np.random.default_rng(0)
    A = rng.uniform(-math.pi, math.pi, m)
    B = np.arcsin(rng.uniform(-1, 1, m))
    t_batch = per_call(lambda: table.coefficients_batch(A, B), 5, 3) / m
    t_rgi_batch = per_call(lambda: rgi(np.column_stack([A, B])), 3, 3) / m

    print("(b) interpolator, per call")
    print(f"    force_torque, cubic (default){t_ft_cubic * 1e6:8.3f} us   (target < 5 us)")
    print(f"    force_torque, linear         {t_ft * 1e6:8.3f} us")
    print(f"    coefficients, cubic          {t_coef_cubic * 1e6:8.3f} us")
    print(f"    coefficients, linear         {t_coef * 1e6:8.3f} us")
    print(f"    numpy bilinear (baseline)    {t_np * 1e6:8.3f} us   "
          f"-> coefficients is {t_np / t_coef:.1f}x faster")
    print(f"    scipy RGI, 1 point (baseline){t_rgi * 1e6:8.3f} us   "
          f"-> coefficients is {t_rgi / t_coef:.1f}x faster")
    print(f"    coefficients_batch, linear   {t_batch * 1e9:8.1f} ns/point; scipy RGI batch "
          f"{t_rgi_batch * 1e9:.1f} ns/point ({t_rgi_batch / t_batch:.1f}x)")


if __name__ == "__main__":
    main()
