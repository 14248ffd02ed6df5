"""FDIR helpers of the GNC cycle (pure step functions, no I/O):

* the wheel-saturation forecast: a least-squares line through each healthy wheel's |h|
  over the last ``window`` samples (one every ``sample_s``) gives its growth rate; the
  time to saturation is (h_limit − |h|_fit(now)) / slope for a growing wheel
  (docs/fsw_algorithms.md section 4.3);
* the per-orbit figures of the hold: orbit-averaged residual torque (the torque the
  wheels and magnetorquers counter: the filter's disturbance state, or the attitude
  integrator's output without it), peak and mean |wheel speed|, mean dipole use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from icd.events import FswEvent, event

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class ForecastParams:
    """:param sample_s: spacing of the samples kept [s].
    :param window: samples in the fit (window × sample_s is the memory).
    :param h_limit_Nms: the momentum that counts as saturated.
    :param warn_min: a forecast below this many minutes raises the event."""

    h_limit_Nms: float
    sample_s: float = 30.0
    window: int = 40
    warn_min: float = 30.0

    def __post_init__(self) -> None:
        if not (self.h_limit_Nms > 0 and self.sample_s > 0 and self.warn_min > 0):
            raise ValueError("ForecastParams: h_limit_Nms, sample_s and warn_min positive")
        if self.window < 3:
            raise ValueError("ForecastParams.window: at least 3 samples")


@dataclass(frozen=True, slots=True)
class ForecastState:
    """The kept samples (t [s], |h| per wheel [N m s], oldest first) and whether the
    warning is raised (an event on each change)."""

    samples: tuple[tuple[float, tuple[float, ...]], ...] = ()
    warned: bool = False


def time_to_saturation_s(t_s: np.ndarray, h_abs_Nms: np.ndarray, h_limit_Nms: float
                         ) -> tuple[float, int]:
    """Seconds from the last sample until the fitted line of the fastest-approaching
    wheel reaches ``h_limit_Nms`` (inf if none grows), and that wheel's index (−1).

    ``t_s`` (n,), ``h_abs_Nms`` (n, wheels); columns with NaN (failed wheels) are skipped.
    """
    t = np.asarray(t_s, dtype=float)
    h = np.asarray(h_abs_Nms, dtype=float)
    if t.ndim != 1 or h.ndim != 2 or h.shape[0] != t.size or t.size < 2:
        raise ValueError("time_to_saturation_s: t (n,) and h (n, wheels), n >= 2")
    tc = t - t[-1]
    best, idx = math.inf, -1
    var = float(np.sum((tc - tc.mean()) ** 2))
    if var <= 0:
        return best, idx
    for j in range(h.shape[1]):
        col = h[:, j]
        if not np.all(np.isfinite(col)):
            continue
        slope = float(np.sum((tc - tc.mean()) * (col - col.mean())) / var)
        if slope <= 0:
            continue
        now = float(col.mean() + slope * (0.0 - tc.mean()))  # fitted |h| at the last sample
        left = max(0.0, h_limit_Nms - now) / slope
        if left < best:
            best, idx = left, j
    return best, idx


def forecast_step(state: ForecastState, t_s: float, h_Nms: tuple[float, ...],
                  failed: tuple[bool, ...], p: ForecastParams,
                  wheel_keys: tuple[str, ...] | None = None
                  ) -> tuple[ForecastState, float, int, list[FswEvent]]:
    """Keep a sample every ``sample_s``; returns (state, minutes to saturation (inf: no
    growing wheel or too few samples), wheel index or −1, events). ``wheel_keys``: the
    wheels' names in the order of ``h_Nms`` (default ``wheel1``...)."""
    samples = state.samples
    if not samples or t_s - samples[-1][0] >= p.sample_s - 1e-9:
        row = tuple(math.nan if f else abs(float(x)) for x, f in zip(h_Nms, failed,
                                                                      strict=True))
        samples = (*samples, (float(t_s), row))[-p.window:]
    minutes, idx = math.inf, -1
    if len(samples) >= max(3, p.window // 2):
        t = np.array([s[0] for s in samples])
        h = np.array([s[1] for s in samples])
        sec, idx = time_to_saturation_s(t, h, p.h_limit_Nms)
        minutes = (sec - (t_s - samples[-1][0])) / 60.0 if math.isfinite(sec) else math.inf
        minutes = max(0.0, minutes)
    events: list[FswEvent] = []
    warn = minutes < p.warn_min
    if warn and not state.warned:
        keys = wheel_keys or tuple(f"wheel{j + 1}" for j in range(len(h_Nms)))
        events.append(event("saturation_predicted", minutes=minutes, device=keys[idx],
                            trend_min=len(samples) * p.sample_s / 60))
    elif state.warned and not warn:
        events.append(event("saturation_cleared", minutes=minutes))
    return ForecastState(samples, warn), minutes, idx, events


@dataclass(frozen=True, slots=True)
class OrbitStats:
    """Running sums of the current orbit (period ``period_s`` from its start)."""

    t0_s: float | None = None
    n: int = 0
    tau_sum_Nm: Vec3 = (0.0, 0.0, 0.0)
    rpm_abs_sum: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    rpm_abs_max: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    dipole_use_sum: float = 0.0
    number: int = 0
    #: the figures of the last completed orbit (None before the first)
    last: OrbitFigures | None = None


@dataclass(frozen=True, slots=True)
class OrbitFigures:
    """One completed orbit: its number (1 = the first), start and end [s], mean residual
    torque per body axis [N m], mean and peak |speed| per wheel [rpm], mean dipole use
    (mean over axes and cycles of |m_i| / m_max) [0-1]."""

    number: int
    t0_s: float
    t1_s: float
    tau_res_B_Nm: Vec3
    rpm_mean: tuple[float, ...]
    rpm_max: tuple[float, ...]
    dipole_use: float

    def event(self) -> FswEvent:
        """The completed orbit as a typed event (icd.events ``orbit_figures``)."""
        r = self.rpm_mean
        return event("orbit_figures", number=self.number, t0_s=self.t0_s, t1_s=self.t1_s,
                     tau_res_x_Nm=self.tau_res_B_Nm[0], tau_res_y_Nm=self.tau_res_B_Nm[1],
                     tau_res_z_Nm=self.tau_res_B_Nm[2], rpm_max=max(self.rpm_max),
                     rpm_mean_1=r[0], rpm_mean_2=r[1], rpm_mean_3=r[2], rpm_mean_4=r[3],
                     dipole_use=self.dipole_use)

    def text(self) -> str:
        return self.event().text


def orbit_stats_step(acc: OrbitStats, t_s: float, period_s: float, tau_res_B_Nm: Vec3,
                     rpm: tuple[float, ...], dipole_B_Am2: Vec3, m_max_Am2: float
                     ) -> tuple[OrbitStats, OrbitFigures | None]:
    """Add one cycle; returns the figures of an orbit when it completes."""
    if not (math.isfinite(period_s) and period_s > 0):
        raise ValueError(f"period_s: positive, got {period_s!r}")
    if acc.t0_s is None:
        acc = OrbitStats(t0_s=t_s, number=acc.number, last=acc.last,
                         rpm_abs_sum=(0.0,) * len(rpm), rpm_abs_max=(0.0,) * len(rpm))
    t0 = float(acc.t0_s) if acc.t0_s is not None else t_s
    tau = tuple(a + float(b) for a, b in zip(acc.tau_sum_Nm, tau_res_B_Nm, strict=True))
    rsum = tuple(a + abs(float(b)) for a, b in zip(acc.rpm_abs_sum, rpm, strict=True))
    rmax = tuple(max(a, abs(float(b))) for a, b in zip(acc.rpm_abs_max, rpm, strict=True))
    use = acc.dipole_use_sum + sum(abs(float(m)) for m in dipole_B_Am2) / (3 * m_max_Am2)
    n = acc.n + 1
    if t_s - t0 < period_s:
        return OrbitStats(t0, n, (tau[0], tau[1], tau[2]), rsum, rmax, use, acc.number,
                          acc.last), None
    fig = OrbitFigures(acc.number + 1, t0, t_s, (tau[0] / n, tau[1] / n, tau[2] / n),
                       tuple(v / n for v in rsum), rmax, use / n)
    return OrbitStats(number=acc.number + 1, last=fig), fig


__all__ = ["ForecastParams", "ForecastState", "OrbitFigures", "OrbitStats", "forecast_step",
           "orbit_stats_step", "time_to_saturation_s"]
