"""fsw.app: the snapshot -> GNC inputs conversion and the rate groups of the executive."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from fsw.app import GNC_CHANNELS, gnc_inputs
from fsw.device_io import SensorSnapshot
from vleo_hil.messages import StarTrackerSample, WheelSample


def test_gnc_inputs_take_every_latest_sample_in_id_order() -> None:
    snap = SensorSnapshot()
    for i in (2, 1):
        snap.ingest(StarTrackerSample(t_ns=5, tracker_id=i, q_ECI2S=(1.0, 0.0, 0.0, 0.0),
                                      valid=True, star_count=9))
    for i in (4, 3, 1, 2):
        snap.ingest(WheelSample(t_ns=5, wheel_id=i, speed_rpm=10.0 * i, torque_Nm=0.0,
                                current_A=0.0, status=0))
    inp = gnc_inputs(snap, (("gyro", False),))
    assert [s.tracker_id for s in inp.star] == [1, 2]
    assert [w.wheel_id for w in inp.wheels] == [1, 2, 3, 4]
    assert inp.gyro is None and inp.gps is None and inp.device_ok == (("gyro", False),)


def test_gnc_channel_names_are_unique() -> None:
    names = [n for n, _ in GNC_CHANNELS]
    assert len(names) == len(set(names)) == 27
    # each getter reads its own element (no late binding of the loop index)
    tm = SimpleNamespace(sigma_err=tuple(float(i) for i in range(15)),
                         nis=(10.0, 11.0, 12.0, 13.0), x=tuple(float(i) for i in range(16)))
    get: dict[str, Any] = dict(GNC_CHANNELS)
    assert get["nav.sigma_r_m_x"](tm) == 0.0
    assert get["nav.sigma_att_rad_z"](tm) == 8.0
    assert get["nav.sigma_bias_radps_z"](tm) == 14.0
    assert get["nav.nis_gps"](tm) == 13.0
    assert get["nav.gyro_bias_y_radps"](tm) == 14.0
