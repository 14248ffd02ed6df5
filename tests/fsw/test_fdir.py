"""fsw.fdir: wheel-saturation forecast against a known linear trend, per-orbit figures
against sums taken by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsw.fdir import (
    ForecastParams,
    ForecastState,
    OrbitStats,
    forecast_step,
    orbit_stats_step,
    time_to_saturation_s,
)

H_LIM = 0.018


def test_time_to_saturation_of_a_linear_trend_is_exact() -> None:
    """|h| = h0 + r t reaches the limit at (H − h0 − r t_last)/r after the last sample;
    a shrinking or flat wheel never does, a failed (NaN) one is skipped."""
    t = np.arange(0.0, 1200.0, 30.0)
    r = 4e-6  # N m s per s
    h = np.column_stack([2e-3 + r * t, 1e-2 - 1e-6 * t, np.full(t.size, 5e-3),
                         np.full(t.size, math.nan)])
    sec, idx = time_to_saturation_s(t, h, H_LIM)
    assert idx == 0
    assert sec == pytest.approx((H_LIM - 2e-3 - r * t[-1]) / r, rel=1e-9)
    sec2, idx2 = time_to_saturation_s(t, h[:, 1:], H_LIM)
    assert math.isinf(sec2) and idx2 == -1


def test_time_to_saturation_fits_through_noise() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 1200.0, 30.0)
    r = 5e-6
    h = (1e-3 + r * t + rng.normal(scale=2e-4, size=t.size))[:, None]
    sec, _ = time_to_saturation_s(t, h, H_LIM)
    truth = (H_LIM - 1e-3 - r * t[-1]) / r
    # the slope's standard error here is ~2 % (σ/√Σ(t−t̄)²): 10 % bound
    assert sec == pytest.approx(truth, rel=0.1)


def test_time_to_saturation_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError):
        time_to_saturation_s(np.zeros(3), np.zeros((4, 2)), H_LIM)


def test_forecast_step_warns_once_before_saturation_and_clears() -> None:
    """A wheel growing at 1e-5 N m s/s from 0 reaches 0.018 at 1800 s: the warning (30 min
    ahead by default) comes once the window is half full, and the predicted minutes fall
    in step with the clock; a wheel that turns back clears it."""
    p = ForecastParams(h_limit_Nms=H_LIM)
    st = ForecastState()
    warned_at = None
    minutes = math.inf
    for k in range(0, 1700):
        h = (1e-5 * k, 0.0, 0.0, 0.0)
        st, minutes, idx, ev = forecast_step(st, float(k), h, (False,) * 4, p)
        if ev:
            assert warned_at is None and ev[0].name == "saturation_predicted"
            assert ev[0].get("device") == "wheel1"
            assert ev[0].text.startswith("wheel saturation predicted")
            warned_at = k
            assert idx == 0
    assert warned_at is not None and warned_at == (p.window // 2 - 1) * 30
    assert minutes == pytest.approx((1800 - 1699) / 60, abs=0.05)
    for k in range(1700, 3000):
        st, minutes, _, ev = forecast_step(st, float(k), (1.7e-2 - 1e-5 * (k - 1700), 0, 0, 0),
                                           (False,) * 4, p)
        if ev:
            assert ev[0].name == "saturation_cleared"
            assert ev[0].text.startswith("wheel saturation no longer predicted")
            break
    else:
        raise AssertionError("warning never cleared")


def test_forecast_ignores_failed_wheels() -> None:
    p = ForecastParams(h_limit_Nms=H_LIM)
    st = ForecastState()
    for k in range(0, 1500, 30):
        st, minutes, _, _ = forecast_step(st, float(k), (1e-5 * k, 0, 0, 0),
                                          (True, False, False, False), p)
    assert math.isinf(minutes)


def test_orbit_stats_means_and_peaks() -> None:
    """Over one 100-s 'orbit' of known inputs the means and peaks are the hand sums (the
    cycle that completes an orbit belongs to it: samples 0..100, then 101..201)."""
    acc = OrbitStats()
    figs = []
    for k in range(0, 202):
        tau = (1e-6 * k, -2e-6, 0.0)
        rpm = (10.0 * k, -5.0, 0.0, 100.0)
        acc, fig = orbit_stats_step(acc, float(k), 100.0, tau, rpm, (0.3, 0.0, -0.15), 0.3)
        if fig is not None:
            figs.append(fig)
    assert [f.number for f in figs] == [1, 2]
    f = figs[0]
    assert (f.t0_s, f.t1_s) == (0.0, 100.0)
    assert f.tau_res_B_Nm[0] == pytest.approx(1e-6 * 50.0)
    assert f.tau_res_B_Nm[1] == pytest.approx(-2e-6)
    assert f.rpm_max == (1000.0, 5.0, 0.0, 100.0)
    assert f.rpm_mean[0] == pytest.approx(500.0)
    assert f.dipole_use == pytest.approx(0.5)
    assert "orbit 1" in f.text() and "dipole use 50.0 %" in f.text()
    with pytest.raises(ValueError):
        orbit_stats_step(acc, 0.0, 0.0, tau, rpm, (0, 0, 0), 0.3)
