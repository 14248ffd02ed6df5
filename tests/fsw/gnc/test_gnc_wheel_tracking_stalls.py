"""The wheel tracking check against scheduling stalls in real time (a stall is not a
wheel fault) and against a real seizure across stalls."""

from __future__ import annotations

import pytest

from fsw.gnc import GncConfig, GncInputs, GncState
from fsw.gnc.common import RPM_TO_RADPS
from fsw.gnc.health import wheel_tracking
from icd.events import FswEvent
from vleo_hil.harness import load_harness
from vleo_hil.messages import WheelSample

NS = 1_000_000_000
CFG = GncConfig.from_harness(load_harness())
HDOT = 1e-4  # commanded ḣ of every wheel [N m]


def _samples(stamp_ns: int, h_Nms: float) -> tuple[WheelSample, ...]:
    rpm = h_Nms / (CFG.wheel_inertia_kgm2 * RPM_TO_RADPS)
    return tuple(WheelSample(t_ns=stamp_ns, wheel_id=i, speed_rpm=rpm, torque_Nm=HDOT,
                             current_A=0.1, status=0) for i in CFG.wheel_ids)


def _fly(steps: list[tuple[float, float, bool]]) -> list[tuple[str, ...]]:
    """Steps at 1 s (the GNC rate) of (physical time of the wheel samples [s], momentum
    rate of the wheels [N m], read late); each sample carries the receiving step's stamp
    (real time: the FSW's cycle tags the samples it read). Returns the latched wheels
    after each step."""
    st = GncState(wheel_h_prev=None, wheel_hdot_cmd=((HDOT,) * 4, (HDOT,) * 4))
    h, t_phys, out = 0.01, 0.0, []
    for k, (t_s, rate, late) in enumerate(steps):
        h += rate * (t_s - t_phys)
        t_phys = t_s
        inputs = GncInputs(wheels=_samples(k * NS, h), samples_late=late)
        events: list[FswEvent] = []
        prev, off, latched, _, bad = wheel_tracking(st, inputs, CFG, set(), events)
        assert bad == ()
        st = GncState(wheel_h_prev=prev, wheel_hdot_cmd=st.wheel_hdot_cmd,
                      wheel_off_track=off, wheels_latched=latched)
        out.append(latched)
    return out


def _stalls(n: int, late_flag: bool) -> list[tuple[float, float, bool]]:
    """A 0.4 s stall before every other step: the step's read takes the samples of 0.4 s
    later than its stamp says (several at once), the next step is on time."""
    return [(k + (0.4 if k % 2 == 0 and k > 0 else 0.0), HDOT, late_flag and k % 2 == 0
             and k > 0) for k in range(n)]


def test_stalls_trip_the_check_when_it_is_not_told() -> None:
    """The premise: the stamps of a late read do not give the interval the momenta span
    (0.6 s and 1.4 s behind 1 s stamps): unflagged, the check fails every wheel."""
    latched = _fly(_stalls(12, late_flag=False))
    assert latched[-1] == ("wheel1", "wheel2", "wheel3", "wheel4")


def test_late_reads_are_not_compared_and_fail_no_wheel() -> None:
    latched = _fly(_stalls(40, late_flag=True))
    assert latched[-1] == ()


def test_a_seized_wheel_is_still_failed_after_stalls() -> None:
    """Stalls for 20 s, then every wheel seizes (momentum constant, ḣ still commanded):
    failed within the check's cycles of on-time comparisons."""
    steps = _stalls(20, late_flag=True)
    steps += [(float(k), 0.0, False) for k in range(20, 20 + CFG.wheel_track_cycles + 2)]
    latched = _fly(steps)
    assert latched[19] == ()
    first = next(i for i, lat in enumerate(latched) if lat)
    # step 19 is on time and compared with nothing (step 18 was read late); the seizure
    # counts from step 20: failed at the check's cycle count
    assert first == 20 + CFG.wheel_track_cycles - 1
    assert latched[-1] == ("wheel1", "wheel2", "wheel3", "wheel4")


@pytest.mark.parametrize("late", [False, True])
def test_on_time_steps_follow_the_command(late: bool) -> None:
    """No stall, momentum following the command: nothing failed, flagged or not."""
    latched = _fly([(float(k), HDOT, late) for k in range(10)])
    assert latched[-1] == ()
