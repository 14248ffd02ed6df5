"""fsw.modes: every automatic transition and the ground SET_MODE rules."""

from __future__ import annotations

import dataclasses

import pytest

from fsw.modes import ModeInputs, ModeLimits, ModeState, ground_mode, next_mode
from vleo_hil.messages import Mode

OK = ModeInputs(nav_healthy=True, ever_navigated=True, gyro_ok=True, wheels_ok=4,
                rate_dps=0.1, pointing_err_deg=0.2, rate_err_dps=0.01)
LIM = ModeLimits()


def test_safe_to_acquire_to_nominal_and_back() -> None:
    s, why = next_mode(ModeState(Mode.SAFE), OK, LIM)
    assert s.mode == Mode.ACQUIRE and why
    for _ in range(LIM.nominal_enter_cycles - 1):
        s, _ = next_mode(s, OK, LIM)
        assert s.mode == Mode.ACQUIRE
    s, why = next_mode(s, OK, LIM)
    assert s.mode == Mode.NOMINAL and why == "VNB acquired"
    s, _ = next_mode(s, dataclasses.replace(OK, pointing_err_deg=3.0), LIM)  # hysteresis
    assert s.mode == Mode.NOMINAL
    s, _ = next_mode(s, dataclasses.replace(OK, pointing_err_deg=6.0), LIM)
    assert s.mode == Mode.ACQUIRE


def test_acquire_counter_restarts_on_a_bad_cycle() -> None:
    s = ModeState(Mode.ACQUIRE, False, LIM.nominal_enter_cycles - 1)
    s, _ = next_mode(s, dataclasses.replace(OK, rate_err_dps=1.0), LIM)
    assert s.mode == Mode.ACQUIRE and s.good_cycles == 0


@pytest.mark.parametrize("change,reason", [({"nav_healthy": False}, "no navigation"),
                                           ({"gyro_ok": False}, "gyro failed"),
                                           ({"wheels_ok": 2}, "fewer than 3 wheels")])
def test_faults_force_safe(change: dict[str, object], reason: str) -> None:
    s, why = next_mode(ModeState(Mode.NOMINAL), dataclasses.replace(OK, **change), LIM)
    assert s.mode == Mode.SAFE and why == reason
    s, _ = next_mode(ModeState(Mode.BOOT), dataclasses.replace(OK, ever_navigated=False,
                                                               nav_healthy=False), LIM)
    assert s.mode == Mode.BOOT


def test_three_wheels_still_point_and_high_rate_stays_safe() -> None:
    s, _ = next_mode(ModeState(Mode.NOMINAL), dataclasses.replace(OK, wheels_ok=3), LIM)
    assert s.mode == Mode.NOMINAL
    s, _ = next_mode(ModeState(Mode.SAFE), dataclasses.replace(OK, rate_dps=3.0), LIM)
    assert s.mode == Mode.SAFE


def test_ground_safe_latches_until_commanded_out() -> None:
    s, res = ground_mode(ModeState(Mode.NOMINAL), Mode.SAFE, OK)
    assert res == 0 and s.mode == Mode.SAFE and s.latched_safe
    s, _ = next_mode(s, OK, LIM)
    assert s.mode == Mode.SAFE
    s, res = ground_mode(s, Mode.NOMINAL, dataclasses.replace(OK, nav_healthy=False))
    assert res == 1 and s.mode == Mode.SAFE and not s.latched_safe
    s, res = ground_mode(s, Mode.NOMINAL, OK)
    assert res == 0 and s.mode == Mode.NOMINAL
    _, res = ground_mode(s, Mode.BOOT, OK)
    assert res == 2


def test_limits_are_checked() -> None:
    with pytest.raises(ValueError, match="hysteresis"):
        ModeLimits(nominal_enter_deg=5.0, nominal_exit_deg=2.0)
    with pytest.raises(ValueError, match="nominal_rate_dps"):
        ModeLimits(nominal_rate_dps=-1.0)
