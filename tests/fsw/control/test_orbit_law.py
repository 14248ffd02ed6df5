"""ABEP voltage law (57): hand-computed value, signs, clipping, anti-windup."""

from __future__ import annotations

import math

import pytest

from fsw.control.orbit_law import OrbitLawParams, OrbitLawState, voltage_step

A0 = 6621e3


def test_hand_computed_value() -> None:
    # â = 6621 km, ā = â + 10 km, ê = 1e-3, ē = 0, ω̂ = 1 rad, ν̂ = 0.3 rad:
    # √(â/μ) = √(6.621e6 / 3.986004418e14) = 1.2888219e-4 s/m
    # â k_a (ā − â) = 6.621e6 · 1e-5 · 1e4 = 662100 V m/s
    # k_e (ē − ê) cos ν̂ = 1e9 · (−1e-3) · 0.95533649 = −955336.49 V m/s
    # φ = 1500 + 1.2888219e-4 · (−293236.49) = 1462.2070 V
    _, out = voltage_step(OrbitLawState(), A0, 1e-3, 1.0, 0.3, A0 + 1e4, 0.0, 1.0,
                          integrate=False)
    assert out.voltage_V == pytest.approx(1462.2070, abs=1e-3)
    # with an integral of 5e9 m s: + k_i · 5e9 = 1.16e-8 · 5e9 = 58 V
    _, out = voltage_step(OrbitLawState(5e9), A0, 1e-3, 1.0, 0.3, A0 + 1e4, 0.0, 1.0,
                          integrate=False)
    assert out.voltage_V == pytest.approx(1520.2070, abs=1e-3)


def test_signs() -> None:
    # below the target -> higher voltage (more thrust); above -> lower
    _, lo = voltage_step(OrbitLawState(), A0, 0.0, 0.0, 0.0, A0 + 5e3, 0.0, 1.0)
    _, hi = voltage_step(OrbitLawState(), A0 + 1e4, 0.0, 0.0, 0.0, A0 + 5e3, 0.0, 1.0)
    assert lo.voltage_V > 1500.0 > hi.voltage_V
    # on target: nominal voltage
    _, on = voltage_step(OrbitLawState(), A0, 0.0, 0.0, 0.0, A0, 0.0, 1.0)
    assert on.voltage_V == pytest.approx(1500.0, abs=1e-9)
    # integral grows with a positive error, and the voltage with it
    s = OrbitLawState()
    v = []
    for _ in range(3):
        s, out = voltage_step(s, A0, 0.0, 0.0, 0.0, A0 + 1e3, 0.0, 86400.0)
        v.append(out.voltage_V)
    assert s.integral_ms == pytest.approx(3 * 1e3 * 86400.0)
    assert v[0] < v[1] < v[2]
    assert v[1] - v[0] == pytest.approx(1.0, rel=0.01)  # 1 V per day per km


def test_clipping() -> None:
    _, out = voltage_step(OrbitLawState(), A0, 0.0, 0.0, 0.0, A0 + 300e3, 0.0, 1.0)
    assert out.voltage_V == 3000.0 and out.saturated and out.unclipped_V > 3000.0
    _, out = voltage_step(OrbitLawState(), A0 + 300e3, 0.0, 0.0, 0.0, A0, 0.0, 1.0)
    assert out.voltage_V == 1000.0 and out.saturated and out.unclipped_V < 1000.0


@pytest.mark.parametrize("mode", ["conditional", "backcalc"])
def test_antiwindup(mode: str) -> None:
    p = OrbitLawParams(antiwindup=mode)
    # saturated high for 30 days with a large positive error
    s = OrbitLawState()
    for _ in range(30):
        s, out = voltage_step(s, A0, 0.0, 0.0, 0.0, A0 + 300e3, 0.0, 86400.0, p)
        assert out.voltage_V == 3000.0
    # without anti-windup the integral would be 300e3 * 30 * 86400 = 7.8e11 m s
    assert s.integral_ms * p.k_i < 1500.0 + 1.0  # never more than the headroom
    # once the target is reached the voltage leaves saturation at once (no windup)
    _, out = voltage_step(s, A0 + 300e3, 0.0, 0.0, 0.0, A0 + 300e3, 0.0, 1.0, p)
    assert out.voltage_V < 3000.0
    if mode == "conditional":
        # the integral stopped growing while saturated
        s3, _ = voltage_step(s, A0, 0.0, 0.0, 0.0, A0 + 300e3, 0.0, 86400.0, p)
        assert s3.integral_ms == s.integral_ms
    # an unsaturated loop integrates freely
    s4, out4 = voltage_step(OrbitLawState(), A0, 0.0, 0.0, 0.0, A0 + 1e3, 0.0, 10.0, p)
    assert not out4.saturated
    assert s4.integral_ms == pytest.approx(1e4, rel=1e-6 if mode == "conditional" else 1e-3)


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="a_hat_m"):
        voltage_step(OrbitLawState(), math.nan, 0, 0, 0, A0, 0, 1.0)
    with pytest.raises(ValueError, match="dt_s"):
        voltage_step(OrbitLawState(), A0, 0, 0, 0, A0, 0, 0.0)
    with pytest.raises(ValueError, match="antiwindup"):
        OrbitLawParams(antiwindup="none")
