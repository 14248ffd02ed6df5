"""Stage 1 (fsw.gnc.health) as a unit: watchdogs and the wheel and magnetorquer tracking
checks on hand-made samples, against the tolerances written out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsw.control.actuators import H_MAX_WHEEL_Nms
from fsw.control.attitude import C_RW
from fsw.gnc import GncConfig, GncInputs, GncState
from fsw.gnc.common import RPM_TO_RADPS
from fsw.gnc.health import health_step, mtq_tracking, wheel_tracking
from fsw.nav import init_state
from icd.events import event
from vleo_hil.harness import load_harness
from vleo_hil.messages import GyroSample, MagnetorquerStatus, WheelSample

NS = 1_000_000_000
J = 3e-5  # GncConfig.wheel_inertia_kgm2


def _cfg() -> GncConfig:
    return GncConfig.from_harness(load_harness())


def _rpm(h_Nms: float) -> float:
    return h_Nms / (J * RPM_TO_RADPS)


def _wheels(t_ns: int, h: tuple[float, float, float, float]) -> tuple[WheelSample, ...]:
    return tuple(WheelSample(t_ns=t_ns, wheel_id=i + 1, speed_rpm=_rpm(h[i]), torque_Nm=0.0,
                             current_A=0.0, status=0) for i in range(4))


def _track(state: GncState, h1: tuple[float, float, float, float], t1_ns: int,
           gyro: GyroSample | None = None, silent: frozenset[str] = frozenset()):
    events: list[str] = []
    out = wheel_tracking(state, GncInputs(wheels=_wheels(t1_ns, h1), gyro=gyro), _cfg(),
                         set(silent), events)
    return (*out, events)


HDOT = (1e-4, -2e-4, 0.0, 5e-5)
#: the check's tolerance over 1 s for a steady command: 2e-6 N m s + 10 % of the command
TOL = tuple(2e-6 + 0.1 * abs(c) for c in HDOT)


def _state(h0: tuple[float, ...], t0_ns: int = 0, off: tuple[int, ...] = (0, 0, 0, 0),
           **kw: object) -> GncState:
    return GncState(wheel_h_prev=tuple((t0_ns, x) for x in h0), wheel_hdot_cmd=(HDOT, HDOT),
                    wheel_off_track=off, **kw)  # type: ignore[arg-type]


def test_a_wheel_that_follows_its_command_is_on_track() -> None:
    h0 = (0.01, 0.02, -0.01, 0.0)
    h1 = tuple(h + c * 1.0 for h, c in zip(h0, HDOT, strict=True))
    now, off, latched, dh, rejected, events = _track(_state(h0), h1, NS)  # type: ignore[arg-type]
    assert off == (0, 0, 0, 0) and latched == () and rejected == () and events == []
    assert [t for t, _ in now] == [NS] * 4
    assert [x for _, x in now] == pytest.approx(h1, rel=1e-12)
    assert not np.any(dh)


def test_off_by_more_than_the_tolerance_counts_and_latches_in_three_cycles() -> None:
    h0 = (0.01, 0.02, -0.01, 0.0)
    # wheel 1 short of its command by 1.5 tolerances, wheel 2 by 0.9 (inside)
    miss = (1.5 * TOL[0], 0.9 * TOL[1], 0.0, 0.0)
    state = _state(h0)
    for k in range(1, 4):
        h1 = tuple(h + c - m for h, c, m in zip(h0, HDOT, miss, strict=True))
        now, off, latched, dh, _rej, events = _track(state, h1, k * NS)  # type: ignore[arg-type]
        assert off[1:] == (0, 0, 0)
        if k < 3:
            assert off[0] == k and latched == () and events == []
        else:
            assert latched == ("wheel1",) and len(events) == 1
            assert events[0].name == "wheel_off_track" and events[0].get("device") == "wheel1"
            assert events[0].text.startswith("wheel1 failed (not following its torque command")
            assert dh[0] == pytest.approx(-miss[0], rel=1e-6) and not np.any(dh[1:])
        state = GncState(wheel_h_prev=now, wheel_hdot_cmd=(HDOT, HDOT), wheel_off_track=off,
                         wheels_latched=latched)
        h0 = h1  # type: ignore[assignment]
    # latched: no longer checked
    _now, off2, latched2, *_ = _track(state, h0, 4 * NS)  # type: ignore[arg-type]
    assert latched2 == ("wheel1",) and off2[0] == 3


def test_tolerance_grows_with_the_command_change() -> None:
    """A command step Δ adds Δ/4 · dt to the tolerance (the command's one-tick latency)."""
    h0 = (0.0, 0.0, 0.0, 0.0)
    new = (1e-3, 0.0, 0.0, 0.0)
    state = GncState(wheel_h_prev=tuple((0, x) for x in h0),
                     wheel_hdot_cmd=(new, (0.0, 0.0, 0.0, 0.0)))
    tol = 2e-6 + 0.1 * 1e-3 + 0.25 * 1e-3
    for frac, expect in ((0.95, 0), (1.05, 1)):
        h1 = (new[0] - frac * tol, 0.0, 0.0, 0.0)
        _now, off, *_ = _track(state, h1, NS)
        assert off[0] == expect, frac


def test_skipped_near_saturation_across_a_gap_and_when_silent() -> None:
    h_sat = 0.98 * H_MAX_WHEEL_Nms
    far = 1e-3  # 100 tolerances off
    state = _state((h_sat, 0.0, 0.0, 0.0), off=(2, 2, 2, 0))
    _now, off, latched, _dh, _rej, _ev = _track(state, (h_sat, far, 0.0, 0.0), NS,
                                                silent=frozenset({"wheel3"}))
    # wheel 1 saturated: reset; wheel 2 checked and failed at once (no filter: believed);
    # wheel 3 silent: untouched
    assert off[0] == 0 and off[2] == 2 and latched == ("wheel2",)
    gap = _state((0.0, 0.0, 0.0, 0.0), off=(2, 2, 2, 2))
    _now, off, latched, *_ = _track(gap, (far, far, far, far), 2 * NS)  # 2 s > 1.5 dt
    assert off == (0, 0, 0, 0) and latched == ()


def _nav_at_rest():
    x0 = np.concatenate(([7e6, 0, 0], [0, 7.5e3, 0], [1.0, 0, 0, 0], np.zeros(3), np.zeros(3)))
    return init_state("mekf", x0, np.full(15, 1e-3))


def test_a_momentum_jump_is_believed_only_if_the_gyro_sees_it() -> None:
    """Δω = −I⁻¹ c_j Δh: a 0.01 N m s dump (5300 rpm) of wheel 3 into the body, with the gyro
    reading either that body-rate jump (a seized bearing: failed at once) or nothing
    (a corrupted speed sample: rejected, the previous sample kept)."""
    cfg = _cfg()
    nav = _nav_at_rest()
    inertia = np.asarray(cfg.nav.inertia_kgm2)
    h0 = (0.0, 0.0, 0.01, 0.0)
    h1 = (HDOT[0], HDOT[1], 0.0, HDOT[3])  # wheel 3 stopped dead
    dh = -0.01 - HDOT[2]
    dw = -C_RW[:, 2] * dh / inertia
    state = _state(h0, nav=nav)
    seen = GyroSample(t_ns=NS, omega_B_radps=tuple(dw), temperature_C=20.0, counter=1)
    _now, _off, latched, dh_u, rejected, events = _track(state, h1, NS, gyro=seen)
    assert latched == ("wheel3",) and rejected == ()
    assert dh_u[2] == pytest.approx(dh) and events[0].get("device") == "wheel3"
    assert events[0].get("dh_Nms") == pytest.approx(-0.01)
    still = GyroSample(t_ns=NS, omega_B_radps=(0.0, 0.0, 0.0), temperature_C=20.0, counter=1)
    now, _off, latched, dh_u, rejected, events = _track(state, h1, NS, gyro=still)
    assert latched == () and rejected == (3,) and events == [] and not np.any(dh_u)
    assert now[2] == (0, 0.01)  # the previous sample stands


def _mtq(cmd: tuple[tuple[float, float, float], tuple[float, float, float]],
         rep: tuple[float, float, float], off: tuple[int, int, int] = (0, 0, 0),
         t_ns: int = NS, silent: frozenset[str] = frozenset()):
    state = GncState(dipole_cmd_prev=cmd, mtq_off_track=off, last_ns=(("mtq", 0),))
    events: list[str] = []
    m = MagnetorquerStatus(t_ns=t_ns, dipole_B_Am2=rep, status=0)
    out = mtq_tracking(state, GncInputs(magnetorquer=m), _cfg(), set(silent), events)
    return (*out, events)


def test_magnetorquer_tracking_against_either_of_the_last_two_commands() -> None:
    cmd = ((0.2, -0.1, 0.0), (0.1, -0.1, 0.0))
    # tolerance 0.02 + 5 % of the larger command: x 0.03, y 0.025, z 0.02
    off, failed, events = _mtq(cmd, (0.1, -0.1 + 0.024, 0.019))  # x = the older command
    assert off == (0, 0, 0) and failed == (False, False, False) and events == []
    off, failed, events = _mtq(cmd, (0.2 + 0.031, -0.1 - 0.026, 0.021))
    assert off == (1, 1, 1) and failed == (False, False, False)
    off, failed, events = _mtq(cmd, (0.0, -0.1, 0.0), off=(2, 0, 0))
    assert off == (3, 0, 0) and failed == (True, False, False)
    assert len(events) == 1 and events[0].name == "mtq_axis_failed"
    assert events[0].get("axis") == "x" and events[0].get("commanded_Am2") == 0.2
    assert events[0].text.startswith("mtq axis x failed")


def test_magnetorquer_tracking_skips_stale_or_silent_status() -> None:
    cmd = ((0.2, 0.0, 0.0), (0.2, 0.0, 0.0))
    assert _mtq(cmd, (0.0, 0.0, 0.0), t_ns=0)[:2] == ((0, 0, 0), (False, False, False))
    assert _mtq(cmd, (0.0, 0.0, 0.0), silent=frozenset({"mtq"}))[:2] == (
        (0, 0, 0), (False, False, False))


def test_watchdog_fails_a_silent_device_and_recovers_it() -> None:
    cfg = _cfg()
    tmo = dict(cfg.timeouts_ns)["gyro"]
    g0 = GyroSample(t_ns=0, omega_B_radps=(0.0, 0.0, 0.0), temperature_C=20.0, counter=0)
    hl = health_step(GncState(), GncInputs(gyro=g0), 0, 0, cfg)
    assert hl.gyro is g0 and hl.gyro_ok and "gyro" not in hl.failed
    state = GncState(last_ns=hl.last_ns, failed=hl.failed)
    # the same sample again: not fresh, and at the timeout + 1 ns the gyro is failed
    hl2 = health_step(state, GncInputs(gyro=g0), tmo + 1, 0, cfg)
    assert hl2.gyro is None and not hl2.gyro_ok
    assert event("device_silent", device="gyro") in hl2.events  # (the others are silent too)
    assert health_step(state, GncInputs(gyro=g0), tmo, 0, cfg).gyro_ok  # not yet
    g1 = GyroSample(t_ns=tmo + 2, omega_B_radps=(0.0, 0.0, 0.0), temperature_C=20.0,
                    counter=1)
    hl3 = health_step(GncState(last_ns=hl2.last_ns, failed=hl2.failed), GncInputs(gyro=g1),
                      tmo + 2, 0, cfg)
    assert hl3.gyro_ok and event("device_recovered", device="gyro") in hl3.events
    assert math.isfinite(tmo)
