"""The downlink mapping of wheel messages: wheel ``wheel_id`` (harness index 1..4) goes
to channels ``rw<wheel_column>``; anything else is refused, never mapped elsewhere."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import pytest

from fsw.comms.tm_map import TelemetryMapper
from icd import dialect
from vleo_hil import messages as m


def _mapper() -> TelemetryMapper:
    ml = dialect.load()
    return TelemetryMapper(ml, ml.MAVLink(None, srcSystem=1, srcComponent=1),
                           datetime(2012, 4, 18, tzinfo=UTC))


@pytest.mark.parametrize("wheel_id", [1, 2, 3, 4])
def test_wheel_n_lands_on_channel_rw_n_minus_one(wheel_id: int) -> None:
    mp = _mapper()
    (sample,) = mp.map(m.WheelSample(1, wheel_id, 100.0 * wheel_id, 1e-4, 0.1, 0))
    (cmd,) = mp.map(m.WheelCommand(2, wheel_id, m.WheelMode.TORQUE, -2e-4, 0.0))
    col = wheel_id - 1
    assert getattr(sample, f"rw{col}_speed_rpm") == pytest.approx(100.0 * wheel_id)
    assert getattr(cmd, f"rw{col}_torque_cmd_Nm") == pytest.approx(-2e-4)
    for other in set(range(4)) - {col}:  # no other wheel's channel was written
        assert math.isnan(getattr(cmd, f"rw{other}_speed_rpm"))
        assert math.isnan(getattr(cmd, f"rw{other}_torque_cmd_Nm"))


@pytest.mark.parametrize("wheel_id", [0, 5])
def test_a_wheel_outside_the_harness_numbering_is_refused(wheel_id: int) -> None:
    mp = _mapper()
    with pytest.raises(ValueError, match="wheel_id"):
        mp.map(m.WheelSample(1, wheel_id, 1.0, 0.0, 0.0, 0))
    with pytest.raises(ValueError, match="wheel_id"):
        mp.map(m.WheelCommand(1, wheel_id, m.WheelMode.TORQUE, 0.0, 0.0))
