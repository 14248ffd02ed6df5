"""Fault hooks of the running simulator, seen where an independent observer sees them.

Each test runs the real :class:`sim_server.server.Simulator` in lockstep in a thread,
against a probe flight computer in this thread: the real FSW-side links and drivers
(:class:`fsw.device_io.DeviceIO`, ``drivers/devices.py``) and the real lockstep
follower, which polls every device at its rate and records every decoded message
(and the drivers' reject counters). A faulted run is compared with a nominal run of
the same seed: outside the fault the two are identical (docs/faults.md, "Randomness").
"""

from __future__ import annotations

import dataclasses
import math
import os
import random
import threading
from collections import defaultdict
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

import numpy as np
import pytest

from fsw.device_io import DeviceIO
from sim_server.faults import KINDS, Fault, FaultSchedule
from sim_server.params import SpacecraftParams
from sim_server.server import (
    TRUTH_KEY,
    SimOptions,
    SimSetup,
    SimSummary,
    Simulator,
    reference_initial_state,
)
from vleo_hil.harness import Harness, default_harness_path, parse_harness
from vleo_hil.lockstep import make_follower_clock
from vleo_hil.messages import Message, TruthState, decode
from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint

NS = 1_000_000_000
STEP_NS = 100_000_000


def make_harness(can_interface: str = "virtual") -> Harness:
    """The default harness on an in-process python-can virtual bus (unique channel)."""
    text = default_harness_path().read_text()
    if can_interface == "virtual":
        text = text.replace('interface = "zenoh"      # "socketcan"',
                            'interface = "virtual"    # "socketcan"')
        text = text.replace('channel = "can0"',
                            f'channel = "fh-{os.getpid()}-{random.random()}"')
    return parse_harness(text, "test.toml")


@dataclasses.dataclass
class ProbeRun:
    """What the probe flight computer saw."""

    rx: dict[str, list[tuple[int, Message]]]  # per device: (tick it arrived, message)
    rejects: dict[str, int]
    fsw_rx: dict[str, int]                    # units the FSW side read per link
    truth: list[TruthState]
    summary: SimSummary
    sim: Simulator

    @property
    def msgs(self) -> dict[str, list[Message]]:
        return {k: [m for _, m in v] for k, v in self.rx.items()}

    def samples(self, device: str, t0_s: float = 0.0, t1_s: float = math.inf) -> list[Any]:
        """Decoded messages of ``device`` with sample time in [t0, t1)."""
        return [m for _, m in self.rx.get(device, [])
                if t0_s * NS <= m.t_ns < t1_s * NS]

    def truth_at(self, t_s: float) -> TruthState:
        return next(m for m in self.truth if m.t_ns == round(t_s * NS))


Commander = Callable[[DeviceIO, int], None]


def run_probe(duration_s: float, setup: SimSetup | None = None,
              commander: Commander | None = None, harness: Harness | None = None,
              during: Callable[[Simulator, ZenohSettings, int], None] | None = None,
              options: dict[str, Any] | None = None) -> ProbeRun:
    """Simulator (thread) + probe FSW (this thread) in lockstep for ``duration_s``."""
    harness = harness or make_harness()
    settings = ZenohSettings().with_endpoint(loopback_endpoint(free_tcp_port()), listen=True)
    opts = SimOptions(lockstep=True, duration_s=duration_s, fidelity="fast", aero="flat",
                      publish_devices=False, fsw_timeout_s=20.0, fsw_start_timeout_s=60.0,
                      **(options or {}))
    sim = Simulator(harness, settings, opts, setup=setup)
    truth: list[TruthState] = []
    sub = sim.session.declare_subscriber(
        TRUTH_KEY, lambda s: truth.append(decode(bytes(s.payload))))  # type: ignore[arg-type]
    io = DeviceIO(sim.harness, settings)
    stop = threading.Event()
    now = [0]
    clock, tr = make_follower_clock(
        sim.session, io.tx_counts, lambda counts: io.wait_rx(counts, now[0], 20.0), 20.0, stop)
    result: dict[str, Any] = {}

    def sim_thread() -> None:
        try:
            result["summary"] = sim.run()
        except BaseException as exc:  # surfaced below
            result["error"] = exc

    th = threading.Thread(target=sim_thread, daemon=True)
    th.start()
    rx: dict[str, list[tuple[int, Message]]] = defaultdict(list)
    t_ns = 0
    try:
        while not result.get("error") and clock.sleep_until(t_ns):
            t_ns = now[0] = clock.now_ns()
            for link in io.links.values():
                link.pump(t_ns)
            for d in io.drivers:
                rx[d.name].extend((t_ns, m) for m in d.poll())
            if during is not None:
                during(sim, settings, t_ns)
            io.poll_due(t_ns)
            if commander is not None:
                commander(io, t_ns)
            io.flush()
            t_ns += STEP_NS
        for link in io.links.values():
            link.pump(t_ns)
        for d in io.drivers:
            rx[d.name].extend((t_ns, m) for m in d.poll())
    except Exception:
        th.join(5.0)
        if "error" in result:
            raise result["error"] from None
        raise
    finally:
        th.join(30.0)
        tr.close()
        sub.undeclare()
        rejects = io.rejected()
        fsw_rx = io.rx_counts()
        io.close()
        sim.close()
    if "error" in result:
        raise result["error"]
    truth.sort(key=lambda m: m.t_ns)
    return ProbeRun(dict(rx), rejects, fsw_rx, truth, result["summary"], sim)


def test_setup_x0_is_published_at_t0() -> None:
    p = SpacecraftParams()
    x0 = reference_initial_state(p)
    x0[0:3] *= 1.01                      # 1 % higher, spinning about z, wheel 2 at 300 rpm
    x0[6:10] = np.array([math.cos(0.3), 0.0, 0.0, math.sin(0.3)])
    x0[10:13] = [0.0, 0.0, 0.02]
    x0[14] = 300.0 / 60.0 * 2 * math.pi * p.I_RW_kgm2
    run = run_probe(0.3, SimSetup(x0=x0))
    first = min(run.truth, key=lambda m: m.t_ns)
    assert first.t_ns == 0
    np.testing.assert_allclose(first.r_ECI_m, x0[0:3], rtol=0, atol=1e-6)
    np.testing.assert_allclose(first.q_ECI2B, x0[6:10], atol=1e-12)
    np.testing.assert_allclose(first.omega_BN_B_radps, x0[10:13], atol=1e-15)
    assert first.wheel_speed_rpm[1] == pytest.approx(300.0, rel=1e-12)
    # the gyro the probe decoded measures the set-up's spin, not the default rest
    w = np.array([m.omega_B_radps for m in run.msgs["gyro"]])  # type: ignore[attr-defined]
    assert abs(w[:, 2].mean() - 0.02) < 0.005


def test_setup_epoch_reaches_environment_and_emulators() -> None:
    epoch = datetime(2013, 6, 1, 12, 0, tzinfo=UTC)
    run = run_probe(1.1, SimSetup(epoch_utc=epoch))
    assert run.sim.harness.epoch_utc == epoch
    env: Any = run.sim.truth.env
    assert env.config.epoch_utc == epoch
    from drivers.devices import gps_ms_at

    gps = run.msgs["gps"]
    assert gps, "no GPS log decoded"
    ms = gps_ms_at(epoch)
    assert gps[0].gps_week == ms // (7 * 86400 * 1000)  # type: ignore[attr-defined]


def test_setup_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="x0"):
        SimSetup(x0=np.zeros(5))
    with pytest.raises(ValueError, match="noise_scale"):
        SimSetup(noise_scale=-1.0)
    with pytest.raises(ValueError, match="space_weather_scale"):
        SimSetup(space_weather_scale=(1.0, 0.0))
    with pytest.raises(ValueError, match="epoch_utc"):
        SimSetup(epoch_utc=datetime(2012, 1, 1))  # naive
    with pytest.raises(ValueError, match=r"env_settings\.corotating"):
        SimSetup(env_settings={"corotating": False})


def test_env_settings_and_space_weather_reach_the_environment() -> None:
    harness = make_harness()
    settings = ZenohSettings().with_endpoint(loopback_endpoint(free_tcp_port()), listen=True)
    setup = SimSetup(env_settings={"gravity_kind": "point"}, corotating=False,
                     space_weather_scale=(1.5, 2.0))
    sim = Simulator(harness, settings, SimOptions(lockstep=False, fidelity="fast",
                                                  aero="flat", publish_devices=False),
                    setup=setup)
    try:
        env: Any = sim.truth.env
        cfg = env.config
        assert cfg.gravity_kind == "point" and cfg.sun_model == "analytic"
        assert cfg.corotating is False and sim.truth.config.corotating is False
        sw = env.atmosphere.space_weather
        base = sw.base.indices(harness.epoch_utc)
        got = sw.indices(harness.epoch_utc)
        assert got.f107_sfu == pytest.approx(1.5 * base.f107_sfu)
        assert got.ap[0] == pytest.approx(2.0 * base.ap[0])
    finally:
        sim.close()



# --------------------------------------------------------------------------- every kind
#
# One faulted run per kind against a nominal run of the same seed and set-up (cached).
# The fault is active over [T0, T1) of simulated time unless a case says otherwise.

T0, T1, DUR = 0.5, 1.5, 2.0
P = SpacecraftParams()
RPM = 60.0 / (2.0 * math.pi)


def _x0(wheel_rpm: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    x = reference_initial_state(P)
    x[13:17] = np.asarray(wheel_rpm) / RPM * P.I_RW_kgm2
    return x


def cmd_wheel1(io: DeviceIO, t_ns: int) -> None:
    io.command_wheel_torques(t_ns, [1e-3, 0.0, 0.0, 0.0])


def cmd_mtq(io: DeviceIO, t_ns: int) -> None:
    io.command_dipole(t_ns, [0.2, 0.1, -0.1])


def cmd_ppu(io: DeviceIO, t_ns: int) -> None:
    if t_ns % NS == 0:
        io.command_ppu(t_ns, 2000.0, True)


COMMANDERS: dict[str, Commander | None] = {"none": None, "wheel1": cmd_wheel1,
                                           "mtq": cmd_mtq, "ppu": cmd_ppu}
def _x0_ram() -> np.ndarray:
    """At rest in the VNB frame: intake (x_B) into the co-rotating flow, z_B zenith."""
    from vleo_hil.gnc import quat
    from vleo_hil.gnc.frames import OMEGA_EARTH_radps

    x = _x0()
    r, v = x[0:3], x[3:6]
    u = v - np.cross([0.0, 0.0, OMEGA_EARTH_radps], r)
    xb = u / np.linalg.norm(u)
    zb = r - (r @ xb) * xb
    zb /= np.linalg.norm(zb)
    x[6:10] = quat.from_dcm(np.vstack([xb, np.cross(zb, xb), zb]))  # rows: body axes
    return x


X0S = {"rest": _x0(), "spin3000": _x0((3000.0, 0.0, 0.0, 0.0)), "ram": _x0_ram()}
_NOMINAL: dict[tuple[str, str, float], ProbeRun] = {}


def nominal(cmd: str = "none", x0: str = "rest", dur: float = DUR) -> ProbeRun:
    key = (cmd, x0, dur)
    if key not in _NOMINAL:
        _NOMINAL[key] = run_probe(dur, SimSetup(x0=X0S[x0]), COMMANDERS[cmd])
    return _NOMINAL[key]


def faulted(*faults: Fault, cmd: str = "none", x0: str = "rest",
            dur: float = DUR) -> ProbeRun:
    return run_probe(dur, SimSetup(x0=X0S[x0], faults=FaultSchedule(tuple(faults))),
                     COMMANDERS[cmd])


def window(kind: str, target: str, **params: Any) -> Fault:
    return Fault.make(kind, target, T0, T1 - T0, f"t_{kind}", **params)


def assert_same_outside(f: ProbeRun, n: ProbeRun, device: str, t0: float = T0,
                        t1: float = T1) -> None:
    """Before the fault and after it the device reports exactly what it did nominally."""
    assert f.samples(device, 0, t0) == n.samples(device, 0, t0)
    assert f.samples(device, 0, t0), f"{device}: nothing before the fault"
    assert f.samples(device, t1) == n.samples(device, t1)


def assert_same_before_and_resumes(f: ProbeRun, n: ProbeRun, device: str, t0: float = T0,
                                   t1: float = T1) -> None:
    """Bus faults: identical before; the device answers again after (its own noise
    stream has moved on by the requests it never received, so values differ)."""
    assert f.samples(device, 0, t0) == n.samples(device, 0, t0)
    assert f.samples(device, 0, t0), f"{device}: nothing before the fault"
    assert len(f.samples(device, t1 + 0.05)) == len(n.samples(device, t1 + 0.05)) > 0


def vec(ms: list[Any], name: str) -> np.ndarray:
    return np.array([getattr(m, name) for m in ms], dtype=float)


def case_sensor_off() -> None:
    n, f = nominal(), faulted(window("sensor_off", "gyro"))
    assert len(n.samples("gyro", T0, T1)) == 10
    assert f.samples("gyro", T0, T1) == []
    assert f.summary.frames_silenced["gyro"] == 10
    assert_same_outside(f, n, "gyro")


def case_sensor_stuck() -> None:
    n, f = nominal(), faulted(window("sensor_stuck", "gyro"))
    fw, nw = f.samples("gyro", T0, T1), n.samples("gyro", T0, T1)
    assert len(fw) == len(nw) == 10
    for m in fw:                                   # frozen at the onset sample
        assert m.omega_B_radps == nw[0].omega_B_radps
    assert [m.counter for m in fw] == [m.counter for m in nw]  # counters still advance
    assert len({m.omega_B_radps for m in nw}) == 10            # nominal: all different
    assert_same_outside(f, n, "gyro")


def case_sensor_bias() -> None:
    b = [1e-3, -2e-3, 5e-4]
    n, f = nominal(), faulted(window("sensor_bias", "gyro", bias=b))
    d = vec(f.samples("gyro", T0, T1), "omega_B_radps") - vec(
        n.samples("gyro", T0, T1), "omega_B_radps")
    from drivers.codecs.mpu3300 import RATE_SCALE_RADPS

    assert d.shape == (10, 3)   # both roundings to the codec's LSB: within one LSB
    np.testing.assert_allclose(d, np.tile(b, (10, 1)), rtol=0, atol=1.0001 * RATE_SCALE_RADPS)
    assert_same_outside(f, n, "gyro")


def case_sensor_noise_scale() -> None:
    n, f = nominal(), faulted(window("sensor_noise_scale", "gyro", k=20.0))
    # same draws: faulted − truth = 20 (nominal − truth) for the white noise; the body
    # is at rest (ω ≈ 0), the bias nearly constant over a second
    wn = vec(n.samples("gyro", T0, T1), "omega_B_radps")
    wf = vec(f.samples("gyro", T0, T1), "omega_B_radps")
    ratio = (wf - wf.mean(axis=0)).std() / (wn - wn.mean(axis=0)).std()
    assert 17.0 < ratio < 23.0
    assert_same_outside(f, n, "gyro")


def case_sensor_invalid_frames() -> None:
    n, f = nominal(), faulted(window("sensor_invalid_frames", "magnetometer"))
    assert len(n.samples("magnetometer", T0, T1)) == 2
    assert f.samples("magnetometer", T0, T1) == []
    rej = sum(v for k, v in f.rejects.items() if k.startswith("magnetometer"))
    rej_n = sum(v for k, v in n.rejects.items() if k.startswith("magnetometer"))
    assert rej - rej_n == 2                         # the driver counted both bad frames
    assert_same_outside(f, n, "magnetometer")


def case_st_blind() -> None:
    n, f = nominal(), faulted(window("st_blind", "star_tracker_1"))
    nw, fw = n.samples("star_tracker_1", T0, T1), f.samples("star_tracker_1", T0, T1)
    assert nw and all(m.valid and m.star_count > 0 for m in nw)
    assert len(fw) == len(nw) and all(not m.valid and m.star_count == 0 for m in fw)
    assert f.samples("star_tracker_2", 0) == n.samples("star_tracker_2", 0)
    assert_same_outside(f, n, "star_tracker_1")


def case_gps_outage() -> None:
    fault = Fault.make("gps_outage", "gps", 0.5, 1.0, "g")
    n, f = nominal(), faulted(fault)
    nw, fw = n.samples("gps", 0.5, 1.5), f.samples("gps", 0.5, 1.5)
    assert len(nw) == len(fw) == 1 and nw[0].valid
    assert not fw[0].valid and fw[0].r_ECEF_m == (0.0, 0.0, 0.0)
    assert_same_outside(f, n, "gps", 0.5, 1.5)


def _wheel_rpm(run: ProbeRun, i: int, t_s: float) -> float:
    return run.truth_at(t_s).wheel_speed_rpm[i]


def case_wheel_off() -> None:
    n, f = nominal("wheel1"), faulted(window("wheel_off", "wheel_1"), cmd="wheel1")
    assert f.samples("wheel_1", T0 + 0.2, T1) == []         # no telemetry
    assert len(n.samples("wheel_1", T0 + 0.2, T1)) == 8
    # commanded 1e-3 N m: nominal spins up at τ/I; the unpowered wheel only coasts
    from sim_server.truth import BEARING_COULOMB_Nm, BEARING_VISCOUS_Nms

    rate_n = (_wheel_rpm(n, 0, 1.4) - _wheel_rpm(n, 0, 0.6)) / 0.8
    rate_f = (_wheel_rpm(f, 0, 1.4) - _wheel_rpm(f, 0, 0.6)) / 0.8
    assert rate_n == pytest.approx(1e-3 / P.I_RW_kgm2 * RPM, rel=1e-6)
    # coasting: I dω/dt = −(τc + c ω), ω nearly constant over the window
    w_mid = _wheel_rpm(f, 0, 1.0) / RPM
    assert w_mid > 10.0
    rate_exp = -(BEARING_COULOMB_Nm + BEARING_VISCOUS_Nms * w_mid) / P.I_RW_kgm2 * RPM
    assert rate_f == pytest.approx(rate_exp, rel=1e-3)
    # the motor comes back when the fault ends
    rate_after = (_wheel_rpm(f, 0, 1.9) - _wheel_rpm(f, 0, 1.6)) / 0.3
    assert rate_after == pytest.approx(rate_n, rel=1e-6)


def case_wheel_stuck() -> None:
    fault = Fault.make("wheel_stuck", "wheel_1", T0, None, "s", ramp_s=0.5)
    n, f = nominal(x0="spin3000"), faulted(fault, x0="spin3000")
    assert _wheel_rpm(n, 0, 1.5) == pytest.approx(3000.0, abs=1e-6)
    assert _wheel_rpm(f, 0, 0.5) == pytest.approx(3000.0, abs=1e-6)
    assert _wheel_rpm(f, 0, 0.8) == pytest.approx(1200.0, rel=1e-6)   # linear ramp
    assert abs(_wheel_rpm(f, 0, 1.0)) < 1e-6 and abs(_wheel_rpm(f, 0, 1.9)) < 1e-6
    # the wheel's momentum went into the body: the total H_ECI = C_B2ECI (I ω + C_RW h)
    # is conserved up to the environment torques (~1e-5 N m s over the window, a little
    # different once the body turns): without the reaction ΔH would be h0 itself
    def H(run: ProbeRun, t_s: float) -> np.ndarray:
        from vleo_hil.gnc import quat

        m = run.truth_at(t_s)
        h = np.asarray(m.wheel_speed_rpm) / RPM * P.I_RW_kgm2
        H_B = P.inertia @ np.asarray(m.omega_BN_B_radps) + P.C_RW_array @ h
        return quat.rotate(quat.conjugate(np.asarray(m.q_ECI2B)), H_B)

    h0 = 3000.0 / RPM * P.I_RW_kgm2
    dH_f, dH_n = H(f, 1.9) - H(f, 0.5), H(n, 1.9) - H(n, 0.5)
    assert np.linalg.norm(dH_f - dH_n) < 1e-4 * h0
    w_f = np.asarray(f.truth_at(1.9).omega_BN_B_radps)   # and the body turns with it
    assert np.linalg.norm(P.inertia @ w_f) == pytest.approx(h0, rel=1e-3)


def case_wheel_torque_limit() -> None:
    n = nominal("wheel1")
    f = faulted(window("wheel_torque_limit", "wheel_1", max_torque_Nm=2e-4), cmd="wheel1")
    rate_f = (_wheel_rpm(f, 0, 1.4) - _wheel_rpm(f, 0, 0.6)) / 0.8
    assert rate_f == pytest.approx(2e-4 / P.I_RW_kgm2 * RPM, rel=1e-6)
    tq = vec(f.samples("wheel_1", T0 + 0.1, T1), "torque_Nm")  # telemetry shows it too
    np.testing.assert_allclose(tq, 2e-4, rtol=1e-3)
    assert _wheel_rpm(n, 0, 1.4) > _wheel_rpm(f, 0, 1.4)


def case_wheel_friction() -> None:
    from sim_server.truth import BEARING_COULOMB_Nm, BEARING_VISCOUS_Nms

    k = 50.0
    n = nominal(x0="spin3000")
    f = faulted(window("wheel_friction", "wheel_1", k=k), x0="spin3000")
    assert _wheel_rpm(n, 0, 1.5) == pytest.approx(3000.0, abs=1e-6)  # idle: no friction
    # closed form of I dω/dt = −(k − 1)(τc + c ω): ω(t) = (ω0 + τc/c) e^(−(k−1)c t/I) − τc/c
    w0 = 3000.0 / RPM
    a = BEARING_COULOMB_Nm / BEARING_VISCOUS_Nms
    w1 = (w0 + a) * math.exp(-(k - 1) * BEARING_VISCOUS_Nms * (T1 - T0) / P.I_RW_kgm2) - a
    assert _wheel_rpm(f, 0, T1) == pytest.approx(w1 * RPM, rel=2e-3)  # explicit hold per tick
    assert _wheel_rpm(f, 0, 1.9) == pytest.approx(_wheel_rpm(f, 0, T1), abs=1e-6)


def case_mtq_axis_off() -> None:
    n = nominal("mtq")
    f = faulted(Fault.make("mtq_axis_off", "magnetorquer", 0.5, 1.0, "m", axis="x"),
                cmd="mtq")
    nw, fw = n.samples("magnetorquer", 0.5, 1.5), f.samples("magnetorquer", 0.5, 1.5)
    assert len(nw) == len(fw) == 1
    assert nw[0].dipole_B_Am2 == pytest.approx((0.2, 0.1, -0.1))
    assert fw[0].dipole_B_Am2 == pytest.approx((0.0, 0.1, -0.1))
    # the truth: the rod torque m × B loses its x component: body rates differ after onset
    assert f.truth_at(0.5) == n.truth_at(0.5)
    assert f.truth_at(1.5).omega_BN_B_radps != n.truth_at(1.5).omega_BN_B_radps


def _ppu_case(kind: str, flag: int, **params: Any) -> tuple[Any, Any]:
    n = nominal("ppu", x0="ram", dur=3.0)
    f = faulted(Fault.make(kind, "ppu", 1.5, 1.0, "p", **params), cmd="ppu", x0="ram",
                dur=3.0)
    nw, fw = n.samples("ppu", 2.0, 2.5), f.samples("ppu", 2.0, 2.5)
    assert len(nw) == len(fw) == 1
    assert fw[0].fault_flags & flag and not nw[0].fault_flags & flag
    assert_same_outside(f, n, "ppu", 1.5, 2.5)
    return nw[0], fw[0]


def case_ppu_trip() -> None:
    from sim_server.faults import PPU_FLAG_TRIP

    nom, got = _ppu_case("ppu_trip", PPU_FLAG_TRIP)
    assert nom.enabled and nom.beam_current_A > 0
    assert not got.enabled and got.beam_current_A == 0.0 and got.power_W == 0.0


def case_ppu_voltage_limit() -> None:
    from sim_server.faults import PPU_FLAG_VOLTAGE_LIMIT

    nom, got = _ppu_case("ppu_voltage_limit", PPU_FLAG_VOLTAGE_LIMIT, max_voltage_V=1200.0)
    assert nom.voltage_V == pytest.approx(2000.0, abs=1.0)
    assert got.voltage_V == pytest.approx(1200.0, abs=1.0) and got.enabled


def case_ppu_flameout() -> None:
    from sim_server.faults import PPU_FLAG_FLAMEOUT

    nom, got = _ppu_case("ppu_flameout", PPU_FLAG_FLAMEOUT)
    assert nom.beam_current_A > 0
    assert got.enabled and got.beam_current_A == 0.0 and got.power_W == 0.0


CAN_DEVICES = ("gyro", "wheel_1", "sun_sensor_1", "magnetometer")


def case_bus_drop() -> None:
    n, f = nominal(), faulted(window("bus_drop", "can0"))
    for dev in CAN_DEVICES:
        assert f.samples(dev, T0 - 0.05, T1) == [] and n.samples(dev, T0, T1)
        assert_same_before_and_resumes(f, n, dev)
    c = f.summary.bus_faults["can0"]
    assert c["dropped"] > 0 and c["corrupted"] == c["delayed"] == c["babbled"] == 0
    assert f.samples("star_tracker_1") == n.samples("star_tracker_1")  # UART untouched


def case_bus_corrupt() -> None:
    n, f = nominal(), faulted(window("bus_corrupt", "can0", bits=3))
    changed = 0
    for dev in CAN_DEVICES:
        if f.samples(dev, T0, T1) != n.samples(dev, T0, T1):
            changed += 1
        assert_same_before_and_resumes(f, n, dev)
    assert changed == len(CAN_DEVICES)
    assert sum(f.rejects.values()) > sum(n.rejects.values())  # the FSW counted bad frames
    assert f.summary.bus_faults["can0"]["corrupted"] > 0


def case_bus_delay() -> None:
    n = nominal()
    f = faulted(window("bus_delay", "can0", delay_s=0.3))
    # a request sent in the window reaches the gyro 0.3 s late, its reply 0.3 s later
    late = [(arr - m.t_ns) / NS for arr, m in f.rx["gyro"] if T0 <= arr / NS < T1 + 0.6]
    assert late and all(d == pytest.approx(0.3, abs=1e-9) or d == 0.0 for d in late)
    assert any(d == pytest.approx(0.3, abs=1e-9) for d in late)
    assert all(arr == m.t_ns for arr, m in n.rx["gyro"])
    assert f.summary.bus_faults["can0"]["delayed"] > 0
    assert f.samples("gyro", 0, T0) == n.samples("gyro", 0, T0)


def case_bus_babble() -> None:
    n, f = nominal(), faulted(window("bus_babble", "can0", frames_per_s=500.0))
    assert f.summary.bus_faults["can0"]["babbled"] == 500  # 50 per 0.1 s tick, 10 ticks
    assert f.fsw_rx["can0"] - n.fsw_rx["can0"] == 500       # the FSW's CAN saw them all
    for dev in CAN_DEVICES:                                 # and still decodes the devices
        assert f.samples(dev) == n.samples(dev)


def case_bus_off() -> None:
    gyro_addr = 10
    n, f = nominal(), faulted(window("bus_off", "can0", node=gyro_addr))
    assert f.samples("gyro", T0, T1) == [] and n.samples("gyro", T0, T1)
    assert_same_outside(f, n, "gyro")  # requests still arrive: only its replies are lost
    for dev in CAN_DEVICES[1:]:                             # only that node went bus-off
        assert f.samples(dev) == n.samples(dev)


def case_uart_byte_errors() -> None:
    n, f = nominal(), faulted(window("uart_byte_errors", "uart1", rate=0.02))
    nw, fw = n.samples("star_tracker_1", T0, T1), f.samples("star_tracker_1", T0, T1)
    assert len(fw) < len(nw)
    rej = {k: v for k, v in f.rejects.items() if k.startswith("star_tracker_1")}
    assert sum(rej.values()) > sum(v for k, v in n.rejects.items()
                                   if k.startswith("star_tracker_1"))
    assert f.summary.bus_faults["uart1"]["uart_frames_hit"] > 0
    assert f.samples("star_tracker_2") == n.samples("star_tracker_2")
    assert f.samples("star_tracker_1", 0, T0) == n.samples("star_tracker_1", 0, T0)


def case_cog_shift() -> None:
    dr = np.array([0.0, 0.0, 0.05])
    n = nominal()
    f = faulted(Fault.make("cog_shift", "spacecraft", T0, None, "c", dr_B_m=list(dr)))
    assert f.truth_at(T0) == n.truth_at(T0)
    # (39): τ = Σ (r_cp − Δr_CoG) × F, so the shift adds −Δr × F; over the 1.4 s after
    # onset Δω = I⁻¹ (−Δr × F) t (F nearly constant: at rest in a steady flow)
    F = n.sim.truth.output().drag_B_N
    w_exp = np.linalg.solve(P.inertia, -np.cross(dr, F)) * (1.9 - T0)
    dw = np.asarray(f.truth_at(1.9).omega_BN_B_radps) - np.asarray(
        n.truth_at(1.9).omega_BN_B_radps)
    assert np.linalg.norm(w_exp) > 1e-9
    # (the aero is held 1 s at a time, F turns with the orbit: 2 % of the vector)
    np.testing.assert_allclose(dw, w_exp, rtol=0, atol=0.02 * float(np.linalg.norm(w_exp)))


def case_density_scale() -> None:
    k = 3.0
    n = nominal()
    f = faulted(Fault.make("density_scale", "atmosphere", T0, None, "d", k=k))
    assert f.truth_at(T0) == n.truth_at(T0)
    assert f.sim.truth.output().rho_kgm3 == pytest.approx(k * n.sim.truth.output().rho_kgm3,
                                                          rel=1e-6)
    # drag deceleration k times: Δv = (k − 1) a_drag t along the drag
    out = n.sim.truth.output()
    from vleo_hil.gnc import quat

    a_ECI = quat.rotate(quat.conjugate(out.q_ECI2B), out.drag_B_N) / P.mass_kg
    dv = np.asarray(f.truth_at(1.9).v_ECI_mps) - np.asarray(n.truth_at(1.9).v_ECI_mps)
    np.testing.assert_allclose(dv, (k - 1) * a_ECI * (1.9 - T0), rtol=0.02,
                               atol=0.02 * float(np.linalg.norm(a_ECI)))


CASES: dict[str, Callable[[], None]] = {
    name[len("case_"):]: fn for name, fn in globals().items()
    if name.startswith("case_") and callable(fn)
}


def test_every_kind_has_a_hook_test() -> None:
    assert sorted(CASES) == sorted(KINDS), (
        f"kinds without a hook test: {sorted(set(KINDS) - set(CASES))}; "
        f"tests of unknown kinds: {sorted(set(CASES) - set(KINDS))}")


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_fault_kind_acts_on_the_running_simulator(kind: str) -> None:
    if kind not in CASES:
        pytest.fail(f"fault kind {kind!r} has no hook test (add case_{kind})")
    CASES[kind]()


# --------------------------------------------------------------------------- live injection


def test_live_injection_through_the_cli_client_acts_at_the_acked_tick() -> None:
    from icd.fault_injection import FaultClient
    from vleo_hil.zenoh_session import open_session

    answers: list[dict[str, Any] | None] = []
    started: list[threading.Thread] = []

    def inject(settings: ZenohSettings) -> None:
        session = open_session(ZenohSettings("client", (settings.listen[0],), ()))
        client = FaultClient(session)
        try:
            answers.append(client.request({"op": "inject", "kind": "sensor_off",
                                           "target": "gyro", "duration_s": 0.5,
                                           "fault_id": "live1"}, timeout_s=20.0))
        finally:
            client.close()
            session.close()

    def during(sim: Simulator, settings: ZenohSettings, t_ns: int) -> None:
        if t_ns == round(0.5 * NS) and not started:
            th = threading.Thread(target=inject, args=(settings,), daemon=True)
            th.start()
            started.append(th)
        elif started and not answers:
            threading.Event().wait(0.05)  # hold the lockstep back until the ack is in

    run = run_probe(4.0, during=during)
    started[0].join(20.0)
    ans = answers[0]
    assert ans is not None and ans["ok"], ans
    t_ack = ans["t_ns"]
    assert 0.5 * NS <= t_ack <= 3.0 * NS and ans["fault"]["fault_id"] == "live1"
    assert ans["tick"] == t_ack // STEP_NS
    t0 = t_ack / NS
    assert run.samples("gyro", t0, t0 + 0.5) == []               # silent from the acked tick
    assert len(run.samples("gyro", t0 - 0.1, t0)) == 1           # answered the tick before
    assert len(run.samples("gyro", t0 + 0.5, t0 + 0.6)) == 1     # back when it expired
    assert run.summary.faults_injected == 1 and run.summary.faults_total == 1
    sched = run.sim.injector.to_schedule()                      # replayable without the CLI
    assert [(f.kind, f.target, f.start_ns) for f in sched.faults] == [
        ("sensor_off", "gyro", t_ack)]


def test_schedule_targets_are_checked_at_start() -> None:
    from sim_server.faults import FaultError

    bad = FaultSchedule((Fault.make("st_blind", "gyro", 1.0, None, "b"),))
    settings = ZenohSettings().with_endpoint(loopback_endpoint(free_tcp_port()), listen=True)
    with pytest.raises(FaultError, match=r"fault b: target: st_blind needs a star_tracker"):
        Simulator(make_harness(), settings, SimOptions(lockstep=False, fidelity="fast",
                                                       aero="flat"),
                  setup=SimSetup(faults=bad))


def test_noise_scale_of_the_setup_scales_every_sensor() -> None:
    n = nominal()
    f = run_probe(DUR, SimSetup(x0=X0S["rest"], noise_scale=0.0))
    # σ = 0: the gyro reads the truth plus its (stationary-start) bias, constant
    w = vec(f.samples("gyro"), "omega_B_radps")
    from drivers.codecs.mpu3300 import RATE_SCALE_RADPS

    assert np.ptp(w, axis=0).max() <= 1.0001 * RATE_SCALE_RADPS
    assert np.ptp(vec(n.samples("gyro"), "omega_B_radps"), axis=0).max() > 1e-3
    mag = vec(f.samples("magnetometer"), "B_S_T")
    mag_n = vec(n.samples("magnetometer"), "B_S_T")
    assert np.abs(np.diff(mag, axis=0)).max() < np.abs(np.diff(mag_n, axis=0)).max()


def test_fsw_rejoin_option_makes_a_rejoining_leader() -> None:
    from vleo_hil.lockstep import RejoiningLeader

    settings = ZenohSettings().with_endpoint(loopback_endpoint(free_tcp_port()), listen=True)
    for rejoin in (False, True):
        sim = Simulator(make_harness(), settings, SimOptions(
            lockstep=True, fidelity="fast", aero="flat", publish_devices=False,
            fsw_rejoin=rejoin))
        try:
            assert isinstance(sim.leader, RejoiningLeader) is rejoin
        finally:
            sim.close()


def test_bus_faults_over_the_zenoh_carried_can_bus() -> None:
    """The default harness's CAN (python-can over Zenoh, batched per tick) takes the same
    hooks: a dropped window and a babbling node, counted on both sides."""
    h = make_harness("zenoh")
    assert h.buses["can0"].interface == "zenoh"
    n = run_probe(DUR, SimSetup(x0=X0S["rest"]), harness=h)
    f = run_probe(DUR, SimSetup(x0=X0S["rest"], faults=FaultSchedule((
        window("bus_drop", "can0"),
        Fault.make("bus_babble", "can0", 1.6, 0.2, "bab", frames_per_s=100.0)))),
        harness=make_harness("zenoh"))
    assert f.samples("gyro", T0 - 0.05, T1) == [] and len(n.samples("gyro", T0, T1)) == 10
    assert f.samples("gyro", 0, T0) == n.samples("gyro", 0, T0)
    c = f.summary.bus_faults["can0"]
    assert c["babbled"] == 20 and c["dropped"] > 0
    # the FSW read exactly what the simulator put on the wire: the sent count is the
    # barrier's, so the run completed in lockstep; and the junk came on top
    assert f.summary.frames_tx["can0"] == f.fsw_rx["can0"]
    assert n.summary.frames_tx["can0"] == n.fsw_rx["can0"]
