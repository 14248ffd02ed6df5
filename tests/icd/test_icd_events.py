"""The typed FSW event vocabulary (icd/events.py): every kind renders, survives the Zenoh
and MAVLink wire forms unchanged, and bad input is refused with a clear error."""

from __future__ import annotations

import json
import math

import pytest

from icd import events as ev
from icd.events import EventError, Severity, event

#: one example per kind, with its rendering written out by hand
EXAMPLES = [
    (event("device_silent", device="gyro"), "gyro failed (silent)"),
    (event("device_recovered", device="star2"), "star2 recovered"),
    (event("wheel_off_track", device="wheel2", dh_Nms=-5.17e-4, expected_Nms=4.89e-7,
           dt_s=1.0),
     "wheel2 failed (not following its torque command: dh -0.000517 N m s, commanded "
     "4.89e-07 N m s over 1.00 s)"),
    (event("wheel_sample_rejected", device="wheel3"),
     "wheel3 sample rejected (momentum jump without a body-rate jump)"),
    (event("mtq_axis_failed", axis="x", reported_Am2=0.0, commanded_Am2=0.141),
     "mtq axis x failed (not producing its dipole: reports 0 A m2, commanded 0.141 A m2)"),
    (event("gps_fix"), "gps fix"),
    (event("gps_no_fix"), "gps no fix (receiver reports no solution: orbit estimate "
                          "propagated)"),
    (event("ppu_fault_flags", flags=1, description="0x01 (tripped)"),
     "ppu fault flags 0x01 (tripped)"),
    (event("thruster_by_ground", enabled=False), "thruster disabled by ground"),
    (event("orbit_target", a_target_m=6620e3, e_target=0.001),
     "orbit target a=6620.0 km e=0.001"),
    (event("nav_started", filter="mekf", attitude_source="sun"),
     "navigation started (mekf, attitude from sun)"),
    (event("nav_reset"), "navigation reset (covariance or innovations out of bounds)"),
    (event("nav_holdoff", holdoff_s=1200.0), "navigation off for 20 min (reset in SAFE)"),
    (event("saturation_predicted", minutes=12.34, device="wheel1", trend_min=20.0),
     "wheel saturation predicted in 12.3 min (wheel1, momentum trend over 20 min)"),
    (event("saturation_cleared", minutes=math.inf), "wheel saturation no longer predicted"),
    (event("saturation_cleared", minutes=95.0), "wheel saturation no longer predicted (95 min)"),
    (event("ground_set_mode", mode="NOMINAL", result=0), "ground SET_MODE NOMINAL: result 0"),
    (event("mode_change", from_mode="NOMINAL", to_mode="SAFE", reason="gyro failed"),
     "mode NOMINAL -> SAFE (gyro failed)"),
    (event("mode_change", from_mode="NOMINAL", to_mode="ACQUIRE", reason=""),
     "mode NOMINAL -> ACQUIRE"),
    (event("safe_phase", phase="damping", entry=True),
     "safe: rate damping (B-dot), wheels spinning down"),
    (event("safe_phase", phase="sun", entry=False), "safe: sun pointing (wings to the Sun)"),
    (event("orbit_figures", number=2, t0_s=5400.0, t1_s=10800.0, tau_res_x_Nm=1e-6,
           tau_res_y_Nm=-2.5e-5, tau_res_z_Nm=0.0, rpm_max=1234.4, rpm_mean_1=10.0,
           rpm_mean_2=20.0, rpm_mean_3=30.0, rpm_mean_4=40.0, dipole_use=0.1234),
     "orbit 2 (5400-10800 s): residual torque [1.00e-06, -2.50e-05, 0.00e+00] N m, wheel "
     "|rpm| max 1234 (mean 10, 20, 30, 40), dipole use 12.3 %"),
    (event("clock", text="time locked to GPS"), "time locked to GPS"),
]


def test_the_examples_cover_the_vocabulary_and_ids_are_unique() -> None:
    assert {e.name for e, _ in EXAMPLES} == set(ev.BY_NAME)
    assert len(ev.BY_ID) == len(ev.KINDS) == len(ev.BY_NAME)


@pytest.mark.parametrize(("e", "text"), EXAMPLES, ids=[e.name for e, _ in EXAMPLES])
def test_rendering_and_both_wire_forms(e: ev.FswEvent, text: str) -> None:
    assert e.text == text == str(e)
    t_ns, back = ev.decode(ev.encode(e, 123_000_000_000))
    assert t_ns == 123_000_000_000 and back == e
    wire = json.loads(ev.encode(e, 5))
    assert wire["id"] == e.id and wire["name"] == e.name and wire["text"] == text
    assert len(ev.mav_values(e)) <= ev.MAV_VALUES_LEN
    mav = ev.from_mav(e.id, ev.mav_values(e))
    assert mav.name == e.name and mav.text == text


def test_severity_follows_the_kind_and_a_safe_entry_warns() -> None:
    assert event("device_silent", device="gyro").severity == Severity.WARNING
    assert event("gps_fix").severity == Severity.NOTICE
    to_safe = event("mode_change", from_mode="NOMINAL", to_mode="SAFE", reason="x")
    to_nom = event("mode_change", from_mode="ACQUIRE", to_mode="NOMINAL", reason="")
    assert to_safe.warning and not to_nom.warning


@pytest.mark.parametrize(("make", "msg"), [
    (lambda: event("no_such_event"), "unknown event 'no_such_event'"),
    (lambda: event("device_silent"), "fields [], expected ['device']"),
    (lambda: event("device_silent", device=3), "device_silent.device: expected str"),
    (lambda: event("nav_holdoff", holdoff_s=math.nan), "nav_holdoff.holdoff_s: not a number"),
    (lambda: event("ground_set_mode", mode="SAFE", result=True), "result: expected int"),
    (lambda: event("device_silent", device="x" * 201), "longer than 200"),
])
def test_bad_events_are_refused(make, msg: str) -> None:
    with pytest.raises(EventError, match=msg.replace("[", r"\[").replace("]", r"\]")
                       .replace("(", r"\(").replace(")", r"\)")):
        make()


@pytest.mark.parametrize(("data", "msg"), [
    (b"\xff\xfe", "not JSON"),
    (b"[1, 2]", "expected a JSON object"),
    (b'{"id": 999, "t_ns": 0, "fields": {}}', "unknown id 999"),
    (b'{"id": 1, "name": "gps_fix", "t_ns": 0, "fields": {"device": "gyro"}}',
     "name 'gps_fix', expected 'device_silent'"),
    (b'{"id": 1, "t_ns": -1, "fields": {"device": "gyro"}}', "bad t_ns"),
    (b'{"id": 1, "t_ns": 0, "fields": []}', "fields must be an object"),
    (b'{"id": 1, "t_ns": 0, "fields": {"device": "gyro", "x": 1}}', "fields"),
    (b"x" * (ev.MAX_EVENT_BYTES + 1), "at most"),
])
def test_decode_refuses_what_is_not_an_event(data: bytes, msg: str) -> None:
    with pytest.raises(EventError, match=msg.replace("(", r"\(").replace(")", r"\)")):
        ev.decode(data)


def test_from_mav_refuses_wrong_values() -> None:
    with pytest.raises(EventError, match="unknown id"):
        ev.from_mav(0, "[]")
    with pytest.raises(EventError, match="expected 1 values"):
        ev.from_mav(1, "[]")
    with pytest.raises(EventError, match="not JSON"):
        ev.from_mav(1, "[gyro")
