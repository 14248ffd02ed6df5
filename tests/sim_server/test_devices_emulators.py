"""Every emulated device against its FSW driver, in one process, over real links.

The simulator side (emulators on ``open_links(..., "device")``) and the FSW side
(:class:`fsw.device_io.DeviceIO`) talk over a python-can virtual CAN bus and real
pseudo-terminals opened with pyserial; the lockstep accounting (frame and byte
counts) is exercised as in a run. The truth is a :class:`TruthOutput` with
chosen values, so each sample can be checked against geometry worked out here.
Then a fuzzer throws random CAN frames and UART bytes at the live FSW buses.
"""

from __future__ import annotations

import dataclasses
import math
import os
import random
from collections.abc import Iterator

import can
import numpy as np
import pytest

from drivers.errors import RejectCounters
from drivers.links import open_links
from fsw.device_io import DeviceIO
from sim_server.devices import EMULATORS, DeviceEmulator
from sim_server.truth import TruthOutput
from vleo_hil.gnc import quat
from vleo_hil.harness import Harness, default_harness_path, parse_harness
from vleo_hil.messages import Message
from vleo_hil.zenoh_session import ZenohSettings, free_tcp_port, loopback_endpoint

DEG = math.pi / 180.0
STEP_NS = 100_000_000


def make_harness() -> Harness:
    text = default_harness_path().read_text().replace(
        'interface = "zenoh"      # "socketcan"', 'interface = "virtual"    # "socketcan"')
    text = text.replace('channel = "can0"', f'channel = "devtest-{os.getpid()}-{random.random()}"')
    return parse_harness(text, "test.toml")


def truth_at(t_ns: int, **kw: object) -> TruthOutput:
    """A plausible truth sample: 250 km, body 5 deg off VNB (the star trackers' mountings
    are chosen clear of Sun and Earth in VNB), Sun, field, wheels."""
    from vleo_hil.gnc.orbit import q_ECI2VNB

    z3 = np.zeros(3)
    r = np.array([2_944_000.0, -5_930_000.0, 0.0])
    v = np.array([-100.0, -50.0, 7758.0])
    off = quat.normalize(np.array([1.0, 0.02, -0.03, 0.02]))  # about 5 deg
    base = dict(
        t_ns=t_ns, r_ECI_m=r, v_ECI_mps=v,
        q_ECI2B=quat.normalize(quat.multiply(q_ECI2VNB(r, v), off)),
        omega_BN_B_radps=np.array([0.01, -0.02, 0.005]),
        wheel_speed_rpm=np.array([1000.04, -250.0, 0.0, 3333.33]),
        wheel_torque_Nm=np.array([1e-4, -2e-4, 0.0, 5e-4]), dipole_B_Am2=np.array([0.1, 0.0, -0.2]),
        B_ECI_T=np.array([1e-5, 2e-5, -3e-5]), B_B_T=np.array([2.1e-5, -1.2e-5, 2.9e-5]),
        r_sun_ECI_m=np.array([1.32e11, 6.5e10, 2.8e10]), eclipse_factor=1.0, P_SA_W=80.0,
        thrust_B_N=z3, abep_power_W=0.0, mdot_thr_kgps=0.0, thruster_voltage_V=1500.0,
        thruster_on=False, drag_B_N=z3, tau_aero_B_Nm=z3, tau_gg_B_Nm=z3, tau_mt_B_Nm=z3,
        tau_thrust_B_Nm=z3, rho_kgm3=1e-10, u_rel_B_mps=z3, H_ECI_Nms=z3)
    base.update(kw)
    return TruthOutput(**base)  # type: ignore[arg-type]


class Rig:
    """Both sides of every link of a harness, stepped by hand like the lockstep loop."""

    def __init__(self, harness: Harness) -> None:
        self.harness = harness
        self.settings = ZenohSettings().with_endpoint(loopback_endpoint(free_tcp_port()),
                                                      listen=True)
        self.sim_rejects = RejectCounters()
        self.sim_links = open_links(harness, "device", self.settings, self.sim_rejects)
        self.emulators: list[DeviceEmulator] = []
        seen: dict[str, int] = {}
        seeds = np.random.SeedSequence(harness.seed).spawn(len(harness.devices))
        for dev, seed in zip(harness.devices.values(), seeds, strict=True):
            seen[dev.kind] = seen.get(dev.kind, 0) + 1
            em = EMULATORS[dev.kind](self.sim_links[dev.bus].port(dev), self.sim_rejects,
                                     seen[dev.kind], np.random.default_rng(seed),
                                     harness.epoch_utc)
            self.emulators.append(em)
        self.io = DeviceIO(harness, self.settings)
        self.t_ns = 0
        self.monitored: list[Message] = []
        for em in self.emulators:
            em.monitor = self.monitored.append

    def em(self, name: str) -> DeviceEmulator:
        return next(e for e in self.emulators if e.name == name)

    def cycle(self, truth: TruthOutput | None = None, poll: bool = True,
              read: bool = True) -> None:
        """FSW cycle at t (polls), simulator handles it, steps, serves the truth at t+1
        (``read=False``: the FSW's drivers do not decode it yet, as in a stalled cycle)."""
        if poll:
            self.io.poll_due(self.t_ns)
        for name, n in self.io.tx_counts().items():
            self.sim_links[name].wait_rx(n, self.t_ns, 5.0)
        for em in self.emulators:
            em.handle(self.t_ns)
        self.t_ns += STEP_NS
        out = truth if truth is not None else truth_at(self.t_ns)
        out = dataclasses.replace(out, t_ns=self.t_ns)
        for link in self.sim_links.values():
            link.advance(self.t_ns)
        for em in self.emulators:
            em.serve(out)
        counts = {}
        for name, link in self.sim_links.items():
            link.flush()
            counts[name] = link.tx_count
        self.io.wait_rx(counts, self.t_ns, 5.0)
        if read:
            self.io.receive(self.t_ns)

    def close(self) -> None:
        self.io.close()
        for link in self.sim_links.values():
            link.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig(make_harness())
    yield r
    r.close()


def test_every_device_answers_with_the_truth_through_its_link(rig: Rig) -> None:
    truth = truth_at(0)
    for _ in range(12):  # 1.2 s: every device (1 Hz .. 10 Hz) answered at least once
        rig.cycle(truth)
    s = rig.io.sensors
    q_true = truth.q_ECI2B
    # gyro: rate + bias (stationary σ ≈ 0.087 deg/s) + noise
    assert s.gyro is not None
    np.testing.assert_allclose(s.gyro.omega_B_radps, truth.omega_BN_B_radps, atol=0.5 * DEG)
    # star trackers: body attitude recovered through the mounting within 5σ
    for tid in (1, 2):
        q = s.star_q_ECI2B(tid)
        assert q is not None, rig.em(f"star_tracker_{tid}").invalid  # type: ignore[attr-defined]
        err = quat.angle_rad(quat.multiply(quat.conjugate(q_true), q))
        assert err < 5 * 0.01 * DEG * math.sqrt(3)
    # sun sensors: each valid iff the Sun is in its 60 deg cone; body vector recovered
    sun_B = quat.rotate(q_true, truth.r_sun_ECI_m - truth.r_ECI_m)
    sun_B /= np.linalg.norm(sun_B)
    for sid, boresight in ((1, np.array([0.0, -1.0, 0.0])), (2, np.array([0.0, 0.0, 1.0]))):
        in_fov = math.degrees(math.acos(float(np.dot(sun_B, boresight)))) < 60.0
        assert s.sun[sid].valid == in_fov
        if in_fov:
            v = s.sun_B(sid)
            assert v is not None and math.degrees(math.acos(float(np.dot(v, sun_B)))) < 3.0
    # magnetometer: field in body axes within 5σ (5e-9/3 T) and the 10 pT LSB
    B = s.mag_B_T()
    assert B is not None
    np.testing.assert_allclose(B, truth.B_B_T, atol=5 * 5e-9 / 3)
    # wheels: speed quantised to 0.1 rpm
    for i, w in s.wheels.items():
        assert w.speed_rpm == pytest.approx(round(truth.wheel_speed_rpm[i - 1] * 10) / 10,
                                            abs=1e-6)
    assert s.magnetorquer is not None
    assert s.magnetorquer.dipole_B_Am2 == pytest.approx(tuple(truth.dipole_B_Am2), abs=1e-5)
    assert s.ppu is not None and not s.ppu.enabled and s.ppu.voltage_V == 0.0
    # GPS over its UART: ECEF position within 5σ of the truth's
    assert s.gps is not None and s.gps.valid
    assert abs(np.linalg.norm(s.gps.r_ECEF_m) - np.linalg.norm(truth.r_ECI_m)) < 5 * 1.5 * 2
    # lockstep accounting: every byte / frame sent arrived, and every sample served accepted
    for name, link in rig.sim_links.items():
        assert rig.io.links[name].rx_count == link.tx_count, name
        assert link.rx_count == rig.io.links[name].tx_count, name
    served = {e.name: e.frames_served for e in rig.emulators}
    assert served == rig.io.accepted()
    assert rig.io.rejects.total == 0 and rig.sim_rejects.total == 0
    # every served sample was also handed to the monitor (Zenoh vleo/sim/dev/<device>)
    assert len([m for m in rig.monitored if type(m).__name__ != "WheelCommand"]) == sum(
        served.values())


def test_uart_bytes_are_paced_at_the_baud_rate(rig: Rig) -> None:
    """A 37-byte SLIP-framed Twinkle reply at 115200 baud takes 3.2 ms of line time: it is
    released at the first tick after that, never before; the GPS log likewise."""
    link = rig.sim_links["uart1"]
    rig.cycle()  # request at 0, handled; served at 0.1 s (queued on the line)
    before = link.tx_count
    assert rig.em("star_tracker_1").frames_served == 1
    assert rig.io.accepted()["star_tracker_1"] == 0  # still on the line
    rig.cycle(poll=False)  # at 0.2 s the bytes are out
    assert link.tx_count > before
    assert rig.io.accepted()["star_tracker_1"] == 1


def test_actuator_commands_reach_the_emulators_and_are_checked(rig: Rig) -> None:
    assert rig.io.command_dipole(0, [0.5, -0.1, 0.05])  # x clipped to the 0.3 A m² saturation
    assert rig.io.command_ppu(0, 1800.0, True)
    assert not rig.io.command_ppu(0, 3500.0, True)  # outside the PPU's set-point range
    assert rig.io.rejects.get("ppu.tx", "range") == 1
    assert not rig.io.command_dipole(0, [math.nan, 0.0, 0.0])
    rig.cycle()
    mt, ppu = rig.em("magnetorquer"), rig.em("ppu")
    np.testing.assert_allclose(mt.dipole_B_Am2, [0.3, -0.1, 0.05], atol=1e-5)  # type: ignore[attr-defined]
    assert ppu.setpoint_V == pytest.approx(1800.0) and ppu.enable  # type: ignore[attr-defined]
    # PPU telemetry from the truth's ABEP state: V, P and I = P/V
    on = truth_at(0, thruster_on=True, thruster_voltage_V=1800.0, abep_power_W=54.0,
                  mdot_thr_kgps=1e-9)
    for _ in range(10):
        rig.cycle(on)
    tm = rig.io.sensors.ppu
    assert tm is not None and tm.enabled
    assert tm.voltage_V == pytest.approx(1800.0, abs=0.1)
    assert tm.power_W == pytest.approx(54.0, abs=0.01)
    assert tm.beam_current_A == pytest.approx(0.03, abs=1e-5)
    assert tm.fault_flags == 0


def test_star_tracker_is_blinded_by_the_earth_and_reports_invalid(rig: Rig) -> None:
    # turn the body so that tracker 1 looks at the Earth's centre
    truth = truth_at(0)
    em = rig.em("star_tracker_1")
    b_B = quat.rotate(quat.conjugate(em.q_B2S), np.array([0.0, 0.0, 1.0]))
    nadir = -truth.r_ECI_m / np.linalg.norm(truth.r_ECI_m)
    axis = np.cross(nadir, b_B)
    ang = math.atan2(np.linalg.norm(axis), float(np.dot(nadir, b_B)))
    q = quat.from_axis_angle(axis / np.linalg.norm(axis), -ang)  # nadir (ECI) -> b_B
    assert np.allclose(quat.rotate(q, nadir), b_B)
    blind = truth_at(0, q_ECI2B=q)
    for _ in range(6):
        rig.cycle(blind)
    assert em.invalid["earth"] >= 2  # type: ignore[attr-defined]
    assert rig.io.sensors.star[1].valid is False
    assert rig.io.sensors.star_q_ECI2B(1) is None
    assert rig.io.rejects.total == 0  # an invalid frame is a valid message


def test_fuzzed_can_frames_and_uart_bytes_are_counted_and_survived(rig: Rig) -> None:
    """Random and mutated frames on the live FSW CAN bus, random bytes on its UARTs:
    DeviceIO keeps decoding the genuine traffic and counts the junk."""
    rnd = random.Random(20261212)
    can_spec = rig.harness.buses["can0"]
    junk = can.Bus(interface="virtual", channel=can_spec.channel, receive_own_messages=False)
    genuine: list[can.Message] = []
    tap = can.Bus(interface="virtual", channel=can_spec.channel, receive_own_messages=False)
    try:
        for _ in range(30):
            rig.cycle()
            m = tap.recv(timeout=0.0)
            while m is not None:
                genuine.append(m)
                m = tap.recv(timeout=0.0)
            for _ in range(8):
                if genuine and rnd.random() < 0.5:  # a real frame with bytes flipped
                    g = rnd.choice(genuine)
                    data = bytearray(g.data)
                    if data:
                        data[rnd.randrange(len(data))] ^= 1 << rnd.randrange(8)
                    msg = can.Message(arbitration_id=g.arbitration_id, data=bytes(data),
                                      is_extended_id=True)
                else:
                    ext = rnd.random() < 0.8
                    msg = can.Message(arbitration_id=rnd.getrandbits(29 if ext else 11),
                                      data=rnd.randbytes(rnd.randint(0, 8)), is_extended_id=ext)
                junk.send(msg)
            for name in ("uart1", "uart2", "uart3"):
                rig.sim_links[name].inject(rnd.randbytes(rnd.randint(1, 40)))  # type: ignore[attr-defined]
                if rnd.random() < 0.3:  # a SLIP END in the noise, then a broken frame
                    rig.sim_links[name].inject(b"\xc0" + rnd.randbytes(20) + b"\xc0")  # type: ignore[attr-defined]
            rig.io.receive(rig.t_ns)  # the junk arrives between cycles
        rig.cycle()
    finally:
        junk.shutdown()
        tap.shutdown()
    acc = rig.io.accepted()
    assert rig.io.rejects.total > 30, rig.io.rejected()
    for dev in ("gyro", "wheel_1", "star_tracker_1", "gps", "magnetometer"):
        # mutated copies of genuine frames can spoil a genuine packet's reassembly:
        # at least half of the polled samples must still get through
        assert acc[dev] >= {"gyro": 15, "wheel_1": 15, "star_tracker_1": 5, "gps": 2,
                            "magnetometer": 5}[dev], (dev, acc, rig.io.rejected())
    assert any(k.startswith("star_tracker_1") for k in rig.io.rejected())


def test_a_real_time_read_of_two_samples_of_a_device_is_a_burst(rig: Rig) -> None:
    """Real time: one read that decodes two ticks' samples of a device (a simulator
    catching up after a stall) flags ``DeviceIO.burst`` (the wheel tracking check then
    skips those samples); a read of one tick's does not, nor does a lockstep read."""
    rig.cycle()
    rig.cycle()
    assert not rig.io.burst  # lockstep reads never flag
    rig.cycle(read=False)
    rig.io.receive(rig.t_ns, rig.t_ns)  # one tick's samples, real-time stamps
    assert not rig.io.burst
    rig.cycle(read=False)
    rig.cycle(read=False)
    rig.io.receive(rig.t_ns, rig.t_ns)  # two ticks' samples in one read
    assert rig.io.burst
    assert rig.io.sensors.gyro is not None and rig.io.sensors.gyro.t_ns == rig.t_ns
