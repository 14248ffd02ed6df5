"""Integrators: fixed-step RK4 and adaptive Dormand-Prince 8(5,3), plus an orbit propagator.

* :func:`rk4_step` — classical 4th-order Runge-Kutta, the hardware-in-the-loop tick (the
  truth model uses its numba twin :func:`sim_server.dynamics.rigid_body.rk4_step_core`).
* :func:`dop853` / :func:`dop853_step` — the explicit 12-stage, 8th-order Dormand-Prince
  pair with the combined 5th/3rd-order error estimator of Hairer, Nørsett & Wanner,
  *Solving ODEs I*, 2nd ed., section II.10 (own implementation; the Butcher tableau is
  the published one, read from the class attributes of SciPy's public
  ``scipy.integrate.DOP853`` solver rather than retyped).
  Written with arrays only, so the step can be numba-compiled together with a jitted
  right-hand side.
* :func:`propagate_orbit` — translational state only (for campaigns), with an
  acceleration callback ``accel(t_s, r_ECI_m, v_ECI_mps) -> a_ECI_mps2``.

Any integrator accepts ``post(x) -> x`` applied after every accepted step (used to
renormalise the quaternion of the full state).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import DOP853 as _DOP853

FloatArray = NDArray[np.float64]
Rhs = Callable[[float, FloatArray], FloatArray]
Post = Callable[[FloatArray], FloatArray]

_NS = 12  # stages of the 8th-order solution
# DOP853 keeps the 12-stage tableau (A, C already cut to the stages) and both error rows.
assert _DOP853.n_stages == _NS
_A = np.ascontiguousarray(_DOP853.A, dtype=float)
_B = np.ascontiguousarray(_DOP853.B, dtype=float)
_C = np.ascontiguousarray(_DOP853.C, dtype=float)
_E3 = np.ascontiguousarray(_DOP853.E3, dtype=float)
_E5 = np.ascontiguousarray(_DOP853.E5, dtype=float)


def rk4_step(
    f: Rhs, t_s: float, x: FloatArray, dt_s: float, post: Post | None = None
) -> FloatArray:
    """One classical RK4 step of ``ẋ = f(t, x)`` over ``dt_s`` [s]."""
    k1 = f(t_s, x)
    k2 = f(t_s + 0.5 * dt_s, x + 0.5 * dt_s * k1)
    k3 = f(t_s + 0.5 * dt_s, x + 0.5 * dt_s * k2)
    k4 = f(t_s + dt_s, x + dt_s * k3)
    xn = x + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return post(xn) if post is not None else xn


def dop853_step(
    f: Rhs, t_s: float, x: FloatArray, h_s: float, k0: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One Dormand-Prince 8 step from (t, x) with ``k0 = f(t, x)``.

    Returns:
        x_new (8th order), K (13, n) stage derivatives with K[12] = f(t+h, x_new)
        (first-same-as-last), and the scaled-free error vectors stacked as (2, n):
        row 0 the 5th-order, row 1 the 3rd-order estimate (both times h).
    """
    n = x.shape[0]
    K = np.empty((_NS + 1, n))
    K[0] = k0
    for s in range(1, _NS):
        dx = _A[s, :s] @ K[:s]
        K[s] = f(t_s + _C[s] * h_s, x + h_s * dx)
    x_new = x + h_s * (_B @ K[:_NS])
    K[_NS] = f(t_s + h_s, x_new)
    err = np.empty((2, n))
    err[0] = h_s * (_E5 @ K)
    err[1] = h_s * (_E3 @ K)
    return x_new, K, err


def _error_norm(
    err: FloatArray, x: FloatArray, x_new: FloatArray, rtol: float, atol: FloatArray
) -> float:
    """Hairer's combined norm: ‖e5‖² / sqrt(n (‖e5‖² + 0.01 ‖e3‖²))."""
    scale = atol + rtol * np.maximum(np.abs(x), np.abs(x_new))
    e5 = float(np.sum((err[0] / scale) ** 2))
    e3 = float(np.sum((err[1] / scale) ** 2))
    if e5 == 0.0 and e3 == 0.0:
        return 0.0
    return e5 / math.sqrt(x.shape[0] * (e5 + 0.01 * e3))


@dataclass(frozen=True, slots=True)
class AdaptiveStats:
    """Counters of an adaptive run."""

    n_accepted: int
    n_rejected: int
    n_rhs: int
    last_h_s: float


def dop853(
    f: Rhs,
    t0_s: float,
    x0: FloatArray,
    t_out_s: FloatArray,
    rtol: float = 1e-12,
    atol: float | FloatArray = 1e-9,
    h0_s: float | None = None,
    max_step_s: float = math.inf,
    post: Post | None = None,
    max_steps: int = 10_000_000,
    beta: float = 0.04,
) -> tuple[FloatArray, AdaptiveStats]:
    """Integrate ``ẋ = f(t, x)`` with adaptive DOP853, returning x at the times ``t_out_s``.

    The step is shortened to land exactly on each output time (no dense output, so the
    outputs carry the full 8th-order accuracy).

    Args:
        f: right-hand side ``f(t_s, x) -> ẋ``.
        t0_s: initial time [s].
        x0: initial state.
        t_out_s: increasing output times >= t0_s [s].
        rtol, atol: relative and absolute tolerances (atol scalar or per component).
        h0_s: first step [s] (default: a guess from the derivative scale).
        max_step_s: largest step [s].
        post: applied to the state after each accepted step.
        max_steps: guard against a stalled step size.
        beta: PI step-control coefficient (0: classical controller; 0.04 default, which
            cuts the rejected steps on the 120x120 field from ~25 % to ~5 %).

    Returns:
        states (len(t_out_s), n) and :class:`AdaptiveStats`.
    """
    x = np.array(x0, dtype=float)
    t_out = np.atleast_1d(np.asarray(t_out_s, dtype=float))
    if x.ndim != 1 or not np.all(np.isfinite(x)):
        raise ValueError("x0: expected a finite 1-D state")
    if t_out.size and (t_out[0] < t0_s or np.any(np.diff(t_out) < 0.0)):
        raise ValueError("t_out_s: output times must be increasing and >= t0_s")
    if not (rtol > 0.0 and np.all(np.asarray(atol) > 0.0)):
        raise ValueError(f"rtol/atol: tolerances must be > 0, got {rtol}, {atol}")
    atol_v = np.broadcast_to(np.asarray(atol, dtype=float), x.shape).copy()
    out = np.empty((t_out.size, x.size))
    t = float(t0_s)
    k = f(t, x)
    n_rhs = 1
    if h0_s is None:
        scale = atol_v + rtol * np.abs(x)
        d0 = float(np.linalg.norm(x / scale))
        d1 = float(np.linalg.norm(k / scale))
        h = 0.01 * d0 / d1 if d0 > 1e-5 and d1 > 1e-5 else 1e-6
    else:
        h = float(h0_s)
    h = min(h, max_step_s)
    n_acc = n_rej = 0
    rejected = False
    err_old = 1e-4
    if not 0.0 <= beta <= 0.1:
        raise ValueError(f"beta: PI coefficient must lie in [0, 0.1], got {beta}")
    for j, t_target in enumerate(t_out):
        while t < t_target:
            if n_acc + n_rej >= max_steps:
                raise RuntimeError(f"dop853: more than max_steps={max_steps} steps")
            h_try = min(h, t_target - t)
            last = h_try >= t_target - t
            x_new, K, err = dop853_step(f, t, x, h_try, k)
            n_rhs += _NS
            en = _error_norm(err, x, x_new, rtol, atol_v)
            if en <= 1.0:
                t = t_target if last else t + h_try
                x = post(x_new) if post is not None else x_new
                k = K[_NS] if post is None else f(t, x)
                n_rhs += 0 if post is None else 1
                n_acc += 1
                # PI step control (Hairer's DOP853: err^-(1/8 - 0.75 β) · err_old^β)
                if en == 0.0:
                    fac = 10.0
                else:
                    fac = 0.9 * en ** (-(1.0 / 8.0 - 0.75 * beta)) * err_old**beta
                    fac = min(10.0, max(0.2, fac))
                err_old = max(en, 1e-4)
                if rejected:
                    fac = min(fac, 1.0)  # no growth right after a rejection (Hairer)
                rejected = False
                if not last or fac < 1.0:
                    h = min(h_try * fac, max_step_s)
            else:
                n_rej += 1
                rejected = True
                h = h_try * max(0.2, 0.9 * en ** (-1.0 / 8.0))
                if h < 1e-12 * max(1.0, abs(t)):
                    raise RuntimeError(f"dop853: step size underflow at t = {t} s")
        out[j] = x
    return out, AdaptiveStats(n_acc, n_rej, n_rhs, h)


def propagate_orbit(
    accel: Callable[[float, FloatArray, FloatArray], FloatArray],
    t0_s: float,
    r0_ECI_m: FloatArray,
    v0_ECI_mps: FloatArray,
    t_out_s: FloatArray,
    rtol: float = 1e-12,
    atol_m: float = 1e-6,
    max_step_s: float = math.inf,
    beta: float = 0.04,
) -> tuple[FloatArray, FloatArray, AdaptiveStats]:
    """Orbit-only propagation (translational state, (1)-(2)) with DOP853.

    Args:
        accel: total acceleration ``accel(t_s, r_ECI_m, v_ECI_mps) -> a_ECI_mps2``.
        t0_s: initial time [s]; r0_ECI_m, v0_ECI_mps: initial state [m, m/s].
        t_out_s: output times [s].
        rtol: relative tolerance; atol_m: absolute tolerance on position [m] (velocity
            gets atol_m / 1000 s).
        max_step_s: largest step [s].
        beta: PI step-control coefficient (see :func:`dop853`).

    Returns:
        r (n, 3) [m], v (n, 3) [m/s] at the output times, and the run statistics.
    """
    r0 = np.asarray(r0_ECI_m, dtype=float)
    v0 = np.asarray(v0_ECI_mps, dtype=float)
    if r0.shape != (3,) or v0.shape != (3,):
        raise ValueError("r0_ECI_m, v0_ECI_mps: expected 3 numbers each")

    def f(t: float, y: FloatArray) -> FloatArray:
        a = accel(t, y[0:3], y[3:6])
        return np.concatenate((y[3:6], a))

    atol = np.array([atol_m] * 3 + [atol_m * 1e-3] * 3)
    Y, stats = dop853(f, t0_s, np.concatenate((r0, v0)), t_out_s, rtol=rtol, atol=atol,
                      max_step_s=max_step_s, beta=beta)
    return Y[:, 0:3], Y[:, 3:6], stats
