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
from sim_server.faults import Fault, FaultSchedule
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

    msgs: dict[str, list[Message]]
    rejects: dict[str, int]
    truth: list[TruthState]
    summary: SimSummary
    sim: Simulator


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
    msgs: dict[str, list[Message]] = defaultdict(list)
    t_ns = 0
    try:
        while clock.sleep_until(t_ns):
            t_ns = now[0] = clock.now_ns()
            for link in io.links.values():
                link.pump(t_ns)
            for d in io.drivers:
                msgs[d.name].extend(d.poll())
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
            msgs[d.name].extend(d.poll())
    finally:
        th.join(30.0)
        tr.close()
        sub.undeclare()
        rejects = io.rejected()
        io.close()
        sim.close()
    if "error" in result:
        raise result["error"]
    return ProbeRun(dict(msgs), rejects, truth, result["summary"], sim)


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


def test_from_hil_converts_hil_setup() -> None:
    from sim_server.scenarios import load_scenario
    from sim_server.scenarios.hil import hil_setup

    d = hil_setup(load_scenario("S1", {"orbit.elements": "osculating"}))
    sched = FaultSchedule((Fault.make("sensor_off", "gyro", 1.0, 1.0, "g"),))
    st = SimSetup.from_hil(d, faults=sched)
    np.testing.assert_array_equal(st.x0, d["x0"])
    assert st.epoch_utc == d["epoch_utc"]
    assert st.corotating == d["corotating"]
    assert st.noise_scale == d["noise_scale"]
    assert st.faults is sched
    assert "corotating" not in st.env_settings
    assert st.env_settings == {k: v for k, v in d["env_settings"].items() if k != "corotating"}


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

