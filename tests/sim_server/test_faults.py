"""Fault model: vocabulary, schedule parsing, expiry, and the pure application hooks.

References: closed forms (expiry bounds, products and sums of factors, rotation angle
of a star-tracker bias = |bias|), binomial bounds for random drops and byte errors,
bit counts for corruption, and the run's own harness for target checks.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from drivers.errors import DecodeError
from sim_server import faults as fm
from sim_server.faults import Fault, FaultError, FaultSchedule, FaultState
from vleo_hil.gnc import quat
from vleo_hil.harness import load_harness
from vleo_hil.messages import (
    GpsSample,
    GyroSample,
    MagnetometerSample,
    StarTrackerSample,
    SunSensorSample,
    WheelSample,
)

S = 1_000_000_000


def gyro(t_ns: int, w: tuple[float, float, float] = (0.01, -0.02, 0.03)) -> GyroSample:
    return GyroSample(t_ns=t_ns, omega_B_radps=w, temperature_C=20.0, counter=t_ns // S)


# --------------------------------------------------------------------------- faults


def test_expiry_is_half_open_in_simulated_time() -> None:
    f = Fault.make("sensor_off", "gyro", start_s=10.0, duration_s=5.0)
    assert (f.start_ns, f.end_ns) == (10 * S, 15 * S)
    assert not f.active_at(10 * S - 1)
    assert f.active_at(10 * S) and f.active_at(15 * S - 1)
    assert not f.active_at(15 * S)
    forever = Fault.make("sensor_off", "gyro", start_s=1.0)
    assert forever.end_ns is None and forever.active_at(10**18)


def test_defaults_filled_and_unknown_or_missing_params_named() -> None:
    f = Fault.make("bus_delay", "can0")
    assert dict(f.params) == {"delay_s": 0.01, "jitter_s": 0.0}
    with pytest.raises(FaultError, match=r"params\.bogus: unknown parameter of bus_drop"):
        Fault.make("bus_drop", "can0", bogus=1)
    with pytest.raises(FaultError, match=r"params\.k: missing required parameter"):
        Fault.make("density_scale", "atmosphere")
    with pytest.raises(FaultError, match=r"params\.rate: 1\.5 outside \[0\.0, 1\.0\]"):
        Fault.make("bus_drop", "can0", rate=1.5)
    with pytest.raises(FaultError, match=r"params\.axis: expected an axis"):
        Fault.make("mtq_axis_off", "magnetorquer", axis="w")
    with pytest.raises(FaultError, match="unknown fault kind 'melt'"):
        Fault.make("melt", "gyro")
    with pytest.raises(FaultError, match="duration_ns"):
        Fault("sensor_off", "gyro", 0, 0)
    with pytest.raises(FaultError, match="start_s"):
        Fault.make("sensor_off", "gyro", start_s=-1.0)


def test_every_kind_has_a_layer_doc_and_valid_defaults() -> None:
    h = load_harness()
    plan = fm.campaign_plan(h)
    # the default harness has a target for every kind of the vocabulary
    assert sorted(f.kind for f in plan) == sorted(fm.KINDS)
    for f in plan:
        fm.check_target(f.kind, f.target, h)
        assert fm.KINDS[f.kind].doc and f.layer in ("sensor", "actuator", "bus", "uart", "truth")


# --------------------------------------------------------------------------- schedule

SCENARIO = """
[scenario]
name = "x"

[[faults]]
kind = "sensor_bias"
target = "gyro"
start_s = 20.0
duration_s = 10.0
params = { bias = [1e-3, 0, 0] }

[[faults]]
id = "storm"
kind = "density_scale"
target = "atmosphere"
start_s = 5
[faults.params]
k = 2.5
"""


def test_schedule_from_toml_sorted_with_ids_and_checked_targets() -> None:
    sch = FaultSchedule.from_toml(SCENARIO, "s.toml")
    assert [(f.fault_id, f.kind, f.start_ns, f.duration_ns) for f in sch.faults] == [
        ("storm", "density_scale", 5 * S, None), ("faults0", "sensor_bias", 20 * S, 10 * S)]
    sch.check_targets(load_harness())
    assert FaultSchedule.from_toml("[scenario]\nname='x'\n").faults == ()


@pytest.mark.parametrize(("body", "message"), [
    ("faults = 3", r"s\.toml: faults: expected an array of tables"),
    ("[[faults]]\ntarget='gyro'", r"faults\[0\]\.kind: missing required key"),
    ("[[faults]]\nkind='sensor_off'\ntarget='gyro'\nstart='1'",
     r"faults\[0\]\.start: unknown key"),
    ("[[faults]]\nkind='sensor_off'\ntarget='gyro'\nstart_s='1'",
     r"faults\[0\]\.start_s: expected a number of seconds"),
    ("[[faults]]\nkind='sensor_off'\ntarget='gyro'\nduration_s=0",
     r"faults\[0\]\.duration_s: must be > 0"),
    ("[[faults]]\nkind='sensor_off'\ntarget='gyro'\n[[faults]]\nkind='bus_drop'\n"
     "target='can0'\nparams={rate='high'}", r"faults\[1\]\.params\.rate: expected a number"),
    ("[[faults]]\nkind='sensor_off'\ntarget='gyro'\nid='a'\n"
     "[[faults]]\nkind='sensor_off'\ntarget='gyro'\nid='a'", r"faults\[1\]\.id: duplicate"),
    ("[[faults]\n", r"s\.toml: invalid TOML"),
])
def test_schedule_errors_name_the_key(body: str, message: str) -> None:
    with pytest.raises(FaultError, match=message):
        FaultSchedule.from_toml(body, "s.toml")


@pytest.mark.parametrize(("kind", "target", "message"), [
    ("st_blind", "gyro", "needs a star_tracker device, got 'gyro' "
     r"\(candidates: star_tracker_1, star_tracker_2\)"),
    ("bus_drop", "uart1", "needs a can/zenoh bus"),
    ("uart_byte_errors", "can0", "needs a uart bus"),
    ("sensor_off", "nope", "needs a sensor device"),
    ("cog_shift", "gyro", "applies to 'spacecraft'"),
])
def test_targets_checked_against_the_harness(kind: str, target: str, message: str) -> None:
    with pytest.raises(FaultError, match=message):
        fm.check_target(kind, target, load_harness())


# --------------------------------------------------------------------------- state


def test_state_active_clear_and_expire() -> None:
    st = FaultState([Fault.make("sensor_off", "gyro", 1.0, 1.0),
                     Fault.make("sensor_bias", "gyro", 0.0, None, bias=[1, 2, 3])])
    assert [f.fault_id for f in st.faults] == ["f1", "f2"]
    assert [f.kind for f in st.active("gyro", None, int(1.5 * S))] == ["sensor_off",
                                                                        "sensor_bias"]
    assert st.active("gyro", "sensor_off", 3 * S) == []
    assert [f.fault_id for f in st.expire(2 * S)] == ["f1"]
    with pytest.raises(FaultError, match="no fault 'zz'"):
        st.clear("zz")
    # clearing at a time ends the fault there (kept for the record)
    st.clear("f2", t_ns=5 * S)
    (f2,) = st.faults
    assert f2.end_ns == 5 * S and not f2.active_at(5 * S) and f2.active_at(5 * S - 1)
    st.clear()
    assert st.faults == ()


# --------------------------------------------------------------------------- sensors


def test_sensor_off_stuck_and_bias() -> None:
    st = FaultState([Fault.make("sensor_stuck", "gyro", 1.0, 2.0, "stuck")])
    assert fm.apply_sensor(st, "gyro", 0, gyro(0)) == gyro(0)
    first = fm.apply_sensor(st, "gyro", S, gyro(S, (0.1, 0.2, 0.3)))
    later = fm.apply_sensor(st, "gyro", 2 * S, gyro(2 * S, (9.0, 9.0, 9.0)))
    assert isinstance(first, GyroSample) and isinstance(later, GyroSample)
    assert later.omega_B_radps == (0.1, 0.2, 0.3)       # frozen at onset
    assert later.t_ns == 2 * S and later.counter == 2   # time and counter go on
    after = fm.apply_sensor(st, "gyro", 3 * S, gyro(3 * S, (9.0, 9.0, 9.0)))
    assert isinstance(after, GyroSample) and after.omega_B_radps == (9.0, 9.0, 9.0)

    st = FaultState([Fault.make("sensor_bias", "gyro", bias=[1e-3, -2e-3, 0.5]),
                     Fault.make("sensor_off", "gyro", 5.0, 1.0)])
    out = fm.apply_sensor(st, "gyro", 0, gyro(0))
    assert isinstance(out, GyroSample)
    np.testing.assert_allclose(out.omega_B_radps, [0.011, -0.022, 0.53], rtol=0, atol=1e-15)
    assert fm.apply_sensor(st, "gyro", 5 * S, gyro(5 * S)) is None
    w = WheelSample(t_ns=0, wheel_id=1, speed_rpm=1000.0, torque_Nm=0.0, current_A=0.1,
                    status=0)
    st = FaultState([Fault.make("sensor_bias", "wheel_1", bias=25.0)])
    out_w = fm.apply_sensor(st, "wheel_1", 0, w)
    assert isinstance(out_w, WheelSample) and out_w.speed_rpm == 1025.0


def test_star_tracker_bias_rotates_by_its_norm_and_blinding_invalidates() -> None:
    q = tuple(float(x) for x in quat.normalize(np.array([0.9, 0.1, -0.3, 0.2])))
    s = StarTrackerSample(t_ns=0, tracker_id=1, q_ECI2S=q, valid=True, star_count=12)  # type: ignore[arg-type]
    bias = np.array([3e-4, -4e-4, 1.2e-3])
    st = FaultState([Fault.make("sensor_bias", "star_tracker_1", bias=bias.tolist())])
    out = fm.apply_sensor(st, "star_tracker_1", 0, s)
    assert isinstance(out, StarTrackerSample)
    dq = quat.multiply(np.asarray(out.q_ECI2S), quat.conjugate(np.asarray(q)))
    assert quat.angle_rad(dq) == pytest.approx(float(np.linalg.norm(bias)), rel=1e-9)
    st = FaultState([Fault.make("st_blind", "star_tracker_1", 0.0, 1.0)])
    out = fm.apply_sensor(st, "star_tracker_1", 0, s)
    assert isinstance(out, StarTrackerSample) and not out.valid and out.star_count == 0
    assert fm.apply_sensor(st, "star_tracker_1", S, s) == s


def test_sun_bias_stays_unit_and_gps_outage_loses_fix() -> None:
    sun = SunSensorSample(t_ns=0, sensor_id=1, sun_S=(0.0, 0.0, 1.0), valid=True)
    st = FaultState([Fault.make("sensor_bias", "sun_sensor_1", bias=[0.1, 0.0, 0.0])])
    out = fm.apply_sensor(st, "sun_sensor_1", 0, sun)
    assert isinstance(out, SunSensorSample)
    assert math.fsum(x * x for x in out.sun_S) == pytest.approx(1.0, abs=1e-15)
    assert math.degrees(math.atan2(out.sun_S[0], out.sun_S[2])) == pytest.approx(
        math.degrees(math.atan(0.1)), abs=1e-12)
    g = GpsSample(t_ns=0, r_ECEF_m=(6.6e6, 0, 0), v_ECEF_mps=(0, 7.7e3, 0), gps_week=1684,
                  gps_ms=0, valid=True, sigma_r_m=1.5)
    st = FaultState([Fault.make("gps_outage", "gps")])
    out_g = fm.apply_sensor(st, "gps", 0, g)
    assert isinstance(out_g, GpsSample) and not out_g.valid and out_g.r_ECEF_m == (0, 0, 0)


def test_noise_factor_is_the_product_of_active_factors() -> None:
    st = FaultState([Fault.make("sensor_noise_scale", "magnetometer", 0.0, 2.0, k=3.0),
                     Fault.make("sensor_noise_scale", "magnetometer", 1.0, None, k=0.5)])
    assert [fm.noise_factor(st, "magnetometer", t * S) for t in (0, 1, 2)] == [3.0, 1.5, 0.5]
    assert fm.noise_factor(st, "gyro", 0) == 1.0


def _encoded_frames() -> dict[str, tuple[bytes, Any]]:
    """A valid encoded frame of every device codec and the driver-side check of it."""
    from drivers.codecs import fss, gst600, gsw600, m315, mpu3300, oem719, ppu, twinkle
    from vleo_hil import messages as m

    t = 1_000_000_000
    q = tuple(float(x) for x in quat.normalize(np.array([0.9, 0.1, -0.3, 0.2])))
    gps = m.GpsSample(t_ns=t, r_ECEF_m=(6.6e6, 0, 0), v_ECEF_mps=(0, 7.6e3, 0), gps_week=1684,
                      gps_ms=1000, valid=True, sigma_r_m=1.5)

    def oem7(raw: bytes) -> Any:
        from drivers.errors import RejectCounters

        frames = oem719.Oem7Deframer(RejectCounters()).feed(raw)
        if not frames:
            raise DecodeError("framing", "no frame")
        return oem719.decode_bestxyz(frames[0], t_ns=t)

    return {
        "gyro": (mpu3300.encode_sample(gyro(t), 1), mpu3300.decode_sample),
        "wheel_1": (gsw600.encode_sample(m.WheelSample(
            t_ns=t, wheel_id=1, speed_rpm=100.0, torque_Nm=0.0, current_A=0.1, status=0), 1),
            lambda raw: gsw600.decode_sample(raw, wheel_id=1)),
        "magnetorquer": (gst600.encode_status(m.MagnetorquerStatus(
            t_ns=t, dipole_B_Am2=(0.1, 0, 0), status=0), 1), gst600.decode_status),
        "sun_sensor_1": (fss.encode_sample(m.SunSensorSample(
            t_ns=t, sensor_id=1, sun_S=(0.0, 0.6, 0.8), valid=True), 1),
            lambda raw: fss.decode_sample(raw, sensor_id=1)),
        "magnetometer": (m315.encode_sample(m.MagnetometerSample(
            t_ns=t, B_S_T=(1e-5, 0, 0), temperature_C=0.0, status=0), 1), m315.decode_sample),
        "ppu": (ppu.encode_telemetry(m.PpuTelemetry(
            t_ns=t, voltage_V=1500.0, beam_current_A=0.01, power_W=20.0, enabled=True,
            fault_flags=0), 1), ppu.decode_telemetry),
        "star_tracker_1": (twinkle.encode_solution(m.StarTrackerSample(
            t_ns=t, tracker_id=1, q_ECI2S=q, valid=True, star_count=9), 1),  # type: ignore[arg-type]
            lambda raw: twinkle.decode_solution(raw, tracker_id=1)),
        "gps": (oem719.encode_bestxyz(gps), oem7),
    }


def test_invalid_frames_are_rejected_by_every_real_decoder() -> None:
    """Reference: the drivers' own decoders accept the clean frame, refuse every damaged one."""
    for device, (raw, decode) in _encoded_frames().items():
        decode(raw)  # the clean frame passes
        st = FaultState([Fault.make("sensor_invalid_frames", device)], seed=1)
        for _ in range(64):
            bad = fm.sensor_frame_bytes(st, device, 0, raw)
            diff = int.from_bytes(bytes(a ^ b for a, b in zip(bad, raw, strict=True)), "little")
            assert diff.bit_count() == 1
            with pytest.raises(DecodeError):
                decode(bad)
        st = FaultState([Fault.make("sensor_invalid_frames", device, rate=0.25)], seed=2)
        hits = sum(fm.sensor_frame_bytes(st, device, 0, raw) != raw for _ in range(4000))
        assert _binomial_ok(hits, 4000, 0.25), device


def test_uart_byte_errors_on_a_real_star_tracker_stream_are_counted() -> None:
    """Reference: SLIP deframer + Twinkle decoder count every frame the errors destroyed."""
    from drivers.codecs import twinkle
    from drivers.codecs.common import Receiver
    from drivers.codecs.slip import SlipDeframer
    from drivers.errors import RejectCounters

    raw, _ = _encoded_frames()["star_tracker_1"]
    frames = [twinkle.frame(twinkle.encode_solution(
        twinkle.decode_solution(raw, tracker_id=1)[0], seq)) for seq in range(1, 2001)]
    st = FaultState([Fault.make("uart_byte_errors", "uart1", rate=0.002)], seed=8)
    rc = RejectCounters()
    slip = SlipDeframer(counters=rc)
    rx = Receiver("twinkle", twinkle.decode_solution, rc)
    intact = 0
    for fr in frames:
        out = fm.uart_bytes(st, "uart1", 0, fr)
        intact += out == fr
        for got in slip.feed(out):
            rx(got, tracker_id=1)
    assert rx.accepted == intact  # every damaged frame rejected, every intact one accepted
    assert rc.total >= len(frames) - intact - 5  # damaged frames counted (merged ones once)
    p_intact = (1 - 0.002) ** len(frames[0])
    assert _binomial_ok(intact, len(frames), p_intact)


def test_sensor_hooks_accept_every_sample_type() -> None:
    m = MagnetometerSample(t_ns=0, B_S_T=(1e-5, 2e-5, -3e-5), temperature_C=0.0, status=0)
    st = FaultState([Fault.make("sensor_stuck", "magnetometer"),
                     Fault.make("sensor_bias", "magnetometer", bias=[1e-7, 0, 0])])
    out = fm.apply_sensor(st, "magnetometer", 0, m)
    assert isinstance(out, MagnetometerSample)
    assert out.B_S_T[0] == pytest.approx(1.01e-5, rel=1e-12)


# --------------------------------------------------------------------------- actuators


def test_wheel_limits_take_the_strictest() -> None:
    st = FaultState([Fault.make("wheel_torque_limit", "wheel_2", max_torque_Nm=2e-3),
                     Fault.make("wheel_torque_limit", "wheel_2", max_torque_Nm=1e-3),
                     Fault.make("wheel_friction", "wheel_2", k=4.0),
                     Fault.make("wheel_off", "wheel_3", 10.0, 1.0),
                     Fault.make("wheel_stuck", "wheel_4", ramp_s=2.0)])
    lim = fm.wheel_limits(st, "wheel_2", 0)
    assert (lim.max_torque_Nm, lim.friction_scale, lim.powered) == (1e-3, 4.0, True)
    assert lim.clip_torque(5e-3) == 1e-3 and lim.clip_torque(-5e-3) == -1e-3
    assert lim.clip_torque(5e-4) == 5e-4
    assert fm.wheel_limits(st, "wheel_3", 0) is fm.NOMINAL_WHEEL
    off = fm.wheel_limits(st, "wheel_3", 10 * S)
    assert not off.powered and off.clip_torque(1e-3) == 0.0
    stuck = fm.wheel_limits(st, "wheel_4", 0)
    assert stuck.stuck and stuck.stuck_ramp_s == 2.0
    w = WheelSample(t_ns=0, wheel_id=3, speed_rpm=1.0, torque_Nm=0.0, current_A=0.0, status=0)
    assert fm.apply_sensor(st, "wheel_3", 10 * S, w) is None  # unpowered: silent


def test_magnetorquer_axis_and_ppu_faults() -> None:
    st = FaultState([Fault.make("mtq_axis_off", "magnetorquer", axis="y"),
                     Fault.make("mtq_axis_off", "magnetorquer", 1.0, None, axis=2)])
    assert fm.apply_dipole(st, "magnetorquer", 0, (0.1, 0.2, 0.3)) == (0.1, 0.0, 0.3)
    assert fm.apply_dipole(st, "magnetorquer", S, (0.1, 0.2, 0.3)) == (0.1, 0.0, 0.0)
    st = FaultState([Fault.make("ppu_voltage_limit", "ppu", 0, 1, max_voltage_V=800.0),
                     Fault.make("ppu_flameout", "ppu", 1, 1),
                     Fault.make("ppu_trip", "ppu", 2, 1)])
    assert fm.ppu_limits(st, "ppu", 0, 1500.0, True) == fm.PpuState(
        800.0, True, True, fm.PPU_FLAG_VOLTAGE_LIMIT)
    assert fm.ppu_limits(st, "ppu", 0, 600.0, True) == fm.PpuState(600.0, True, True, 0)
    assert fm.ppu_limits(st, "ppu", S, 1500.0, True) == fm.PpuState(
        1500.0, True, False, fm.PPU_FLAG_FLAMEOUT)
    assert fm.ppu_limits(st, "ppu", 2 * S, 1500.0, True) == fm.PpuState(
        1500.0, False, False, fm.PPU_FLAG_TRIP)
    assert fm.ppu_limits(st, "ppu", 3 * S, 1500.0, False) == fm.PpuState(1500.0, False, False, 0)


# --------------------------------------------------------------------------- buses


def _binomial_ok(k: int, n: int, p: float) -> bool:
    """k within 5 σ of n p (false alarm ~ 6e-7)."""
    return abs(k - n * p) <= 5 * math.sqrt(n * p * (1 - p)) + 1


def test_bus_drop_and_corrupt_rates_follow_the_binomial() -> None:
    n = 20_000
    st = FaultState([Fault.make("bus_drop", "can0", rate=0.2),
                     Fault.make("bus_corrupt", "can0", rate=0.25, bits=3)], seed=7)
    frame = bytes(8)
    acts = [fm.bus_action(st, "can0", 0, frame) for _ in range(n)]
    drops = sum(a.verdict == "drop" for a in acts)
    corrupt = [a for a in acts if a.verdict == "corrupt"]
    assert _binomial_ok(drops, n, 0.2)
    assert _binomial_ok(len(corrupt), n - drops, 0.25)
    assert all(sum(b.bit_count() for b in a.data) == 3 for a in corrupt)
    assert fm.bus_action(st, "can1", 0, frame) == fm.BusAction("pass", frame)


def test_bus_delay_jitter_is_uniform_and_bus_off_drops_by_node() -> None:
    st = FaultState([Fault.make("bus_delay", "can0", delay_s=0.05, jitter_s=0.01)], seed=3)
    d = np.array([fm.bus_action(st, "can0", 0, b"x").delay_ns for _ in range(20_000)]) / S
    assert d.min() >= 0.04 and d.max() <= 0.06
    # uniform on [0.04, 0.06]: mean 0.05, std 0.02/sqrt(12)
    assert d.mean() == pytest.approx(0.05, abs=5 * 0.0057735 / math.sqrt(d.size))
    assert d.std() == pytest.approx(0.02 / math.sqrt(12), rel=0.03)
    st = FaultState([Fault.make("bus_off", "can0", node=21)])
    assert fm.bus_action(st, "can0", 0, b"x", node=21).verdict == "drop"
    assert fm.bus_action(st, "can0", 0, b"x", node=22).verdict == "pass"
    st = FaultState([Fault.make("bus_off", "can0")])
    assert fm.bus_action(st, "can0", 0, b"x", node=22).verdict == "drop"


def test_delay_line_releases_in_time_order() -> None:
    st = FaultState([Fault.make("bus_delay", "can0", delay_s=0.05, jitter_s=0.04)], seed=4)
    line = fm.DelayLine()
    sent = []
    for k in range(200):
        t = k * 10_000_000
        act = fm.bus_action(st, "can0", t, k.to_bytes(2, "little"))
        line.push(t + act.delay_ns, (t + act.delay_ns, act.data))
        sent.append(t + act.delay_ns)
    got = []
    for k in range(300):
        got += line.due(k * 10_000_000)
    assert len(line) == 0 and len(got) == 200
    releases = [r for r, _ in got]
    assert releases == sorted(sent)  # jitter reorders frames; the line keeps release order


def test_babble_mean_rate_is_exact_over_many_steps() -> None:
    st = FaultState([Fault.make("bus_babble", "can0", frames_per_s=2345.0,
                                arbitration_id=0x7, extended=0)], seed=5)
    step = S // 10
    total = 0
    for k in range(400):
        frames = fm.babble_frames(st, "can0", k * step, step)
        total += len(frames)
        assert all(a == 0x7 and not ext and len(d) == 8 for a, ext, d in frames)
    # per step: 234 + Bernoulli(0.5): total = 93 600 + Binomial(400, 0.5)
    assert _binomial_ok(total - 93_600, 400, 0.5)


@pytest.mark.parametrize("mode", ["flip", "drop", "insert"])
def test_uart_byte_errors(mode: str) -> None:
    st = FaultState([Fault.make("uart_byte_errors", "uart1", rate=0.01, mode=mode)], seed=11)
    data = bytes(200_000)  # zeros: flips show as one set bit
    out = fm.uart_bytes(st, "uart1", 0, data)
    if mode == "flip":
        assert len(out) == len(data)
        hits = [b for b in out if b]
        assert all(b.bit_count() == 1 for b in hits)
        assert _binomial_ok(len(hits), len(data), 0.01)
    elif mode == "drop":
        assert _binomial_ok(len(data) - len(out), len(data), 0.01)
    else:
        assert _binomial_ok(len(out) - len(data), len(data), 0.01)
    assert fm.uart_bytes(st, "uart2", 0, data) == data


def test_random_faults_are_reproducible_from_the_seed() -> None:
    def run(seed: int) -> list[fm.BusAction]:
        st = FaultState([Fault.make("bus_corrupt", "can0", rate=0.5)], seed=seed)
        return [fm.bus_action(st, "can0", 0, bytes(8)) for _ in range(100)]

    assert run(1) == run(1)
    assert run(1) != run(2)


# --------------------------------------------------------------------------- truth


def test_density_scale_and_cog_shift_compose() -> None:
    st = FaultState([Fault.make("density_scale", "atmosphere", 0.0, 10.0, k=2.0),
                     Fault.make("density_scale", "atmosphere", 5.0, 10.0, k=1.5),
                     Fault.make("cog_shift", "spacecraft", 1.0, None, dr_B_m=[0.0, 0.01, 0]),
                     Fault.make("cog_shift", "spacecraft", 2.0, None, dr_B_m=[0.002, 0, 0])])
    assert [fm.density_scale(st, t * S) for t in (0, 5, 10, 15)] == [2.0, 3.0, 1.5, 1.0]
    np.testing.assert_array_equal(fm.cog_shift(st, 0), [0, 0, 0])
    np.testing.assert_allclose(fm.cog_shift(st, 2 * S), [0.002, 0.01, 0.0], atol=0)
    assert fm.changes_at(st, 0, S) and not fm.changes_at(st, 2 * S, 5 * S - 1)
    assert fm.changes_at(st, 9 * S, 10 * S)


# --------------------------------------------------------------------------- requests


@pytest.mark.parametrize(("raw", "message"), [
    (b"\xff", "not JSON"),
    (b"[]", "expected a JSON object"),
    (b'{"kind":"sensor_off","target":"gyro"}', "request_id"),
    (b'{"request_id":"a","op":"explode"}', "unknown operation"),
    (b'{"request_id":"b","op":{"rate":0.5}}', "unknown operation"),  # found by the fuzzer
    (b'{"request_id":"a","kind":"sensor_off"}', "target: expected a non-empty string"),
    (b'{"request_id":"a","kind":"bus_drop","target":"can0","params":{"rate":-1}}',
     r"params\.rate: -1\.0 outside"),
    (b'{"request_id":"a","kind":"sensor_off","target":"gyro","duration_s":"x"}',
     "duration_s: expected a number"),
    (b'{"request_id":"a","op":"list","kind":"x"}', "kind: unknown key for op list"),
])
def test_bad_requests_named(raw: bytes, message: str) -> None:
    with pytest.raises(FaultError, match=message):
        fm.parse_request(raw)


def test_every_kind_is_documented() -> None:
    from pathlib import Path

    doc = (Path(__file__).parents[2] / "docs" / "faults.md").read_text()
    missing = [k for k in fm.KINDS if f"| `{k}` |" not in doc]
    assert missing == []
