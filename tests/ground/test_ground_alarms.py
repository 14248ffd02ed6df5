"""Limit alarms: hysteresis, raise once, latch until acknowledged, re-trigger count."""

from __future__ import annotations

import math

import pytest

from ground.alarms import HYSTERESIS_FRACTION, AlarmTable, level_with_hysteresis
from ground.archive import Archive
from ground.station import GroundStation
from icd import teledict as td

SOLAR = td.BY_NAME["power.solar_W"]  # yellow (5, 100), red (0, 105) W
CID = td.CHANNEL_ID["power.solar_W"]


def test_level_needs_the_hysteresis_margin_to_return() -> None:
    h = HYSTERESIS_FRACTION * (100.0 - 5.0)
    assert level_with_hysteresis(SOLAR, 101.0, 0) == 1
    # just inside the yellow band: still yellow for a channel that was yellow ...
    assert level_with_hysteresis(SOLAR, 100.0 - h / 2, 1) == 1
    # ... but nominal for one that was not, and nominal once inside by the margin
    assert level_with_hysteresis(SOLAR, 100.0 - h / 2, 0) == 0
    assert level_with_hysteresis(SOLAR, 100.0 - 1.01 * h, 1) == 0
    assert level_with_hysteresis(SOLAR, 106.0, 0) == 2
    assert level_with_hysteresis(SOLAR, 104.0, 2) == 2  # red margin: 2 % of 105 W
    assert level_with_hysteresis(SOLAR, 102.0, 2) == 1
    assert level_with_hysteresis(SOLAR, math.nan, 0) == 2


def test_alarm_raised_once_counts_retriggers_and_latches() -> None:
    t = AlarmTable()
    events = []
    for k in range(10):  # out of limits, back in, ten times
        events.append(t.update(CID, SOLAR, 102.0, 2 * k)[1])
        events.append(t.update(CID, SOLAR, 50.0, 2 * k + 1)[1])
    raised = [e for e in events if e is not None]
    assert len(raised) == 1 and "YELLOW" in raised[0][1] and raised[0][0] == 4
    (a,) = t.as_json()
    assert a["count"] == 10 and a["state"] == "returned" and not a["acked"]
    # escalation to red: one more event, same alarm, count 11
    _, ev = t.update(CID, SOLAR, 110.0, 100)
    assert ev is not None and "RED" in ev[1] and ev[0] == 2
    (a,) = t.as_json()
    assert a["count"] == 11 and a["level"] == 2 and a["state"] == "active"
    # acknowledged while active: stays until back in limits, then goes
    assert t.ack(CID)
    assert len(t) == 1
    t.update(CID, SOLAR, 50.0, 101)
    assert len(t) == 0
    # a new violation after that is a new alarm (new event)
    _, ev = t.update(CID, SOLAR, 1.0, 102)
    assert ev is not None and t.as_json()[0]["count"] == 1
    assert not t.ack(td.CHANNEL_ID["att.pointing_err_deg"])


def test_station_logs_one_alarm_event_for_ten_violations() -> None:
    st = GroundStation(Archive("sqlite://:memory:"), None, ("127.0.0.1", 9), None)
    for k in range(10):
        st._sample(CID, SOLAR, 2 * k, 102.0, 2 * k)
        st._sample(CID, SOLAR, 2 * k + 1, 50.0, 2 * k + 1)
    alarm_events = [e for e in st.events if e["kind"] == "alarm"]
    assert len(alarm_events) == 1
    snap = st.snapshot(0, 0, 0)
    assert [(a["channel"], a["count"]) for a in snap["alarms"]] == [("power.solar_W", 10)]
    assert st.ack_alarm("power.solar_W")
    assert st.snapshot(0, 0, 0)["alarms"] == []  # returned + acked: gone
    assert [e["kind"] for e in st.events][-1] == "operator"
    st.archive.flush()
    assert len(st.archive.events("alarm")) == 1


@pytest.mark.parametrize("value", [math.inf, -math.inf])
def test_non_finite_value_is_red(value: float) -> None:
    t = AlarmTable()
    lvl, ev = t.update(CID, SOLAR, value, 0)
    assert lvl == 2 and ev is not None and ev[0] == 2
