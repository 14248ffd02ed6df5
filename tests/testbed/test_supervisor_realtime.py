"""The real-time verdict and the early overload notice of `vleo-hil up`, on
summaries and status messages as the processes send them (no process is started)."""

from __future__ import annotations

import io

from testbed.supervisor import Supervisor, UpOptions
from vleo_hil.harness import load_harness
from vleo_hil.messages import SimStatus


def sup(speed: float = 5.0, lockstep: bool = False) -> tuple[Supervisor, io.StringIO]:
    out = io.StringIO()
    return Supervisor(load_harness(), UpOptions(lockstep=lockstep, speed=speed), out), out


def sim_summary(sim_s: float, wall_s: float, overruns: int) -> dict:
    return {"sim_time_s": sim_s, "wall_time_s": wall_s, "overruns": overruns,
            "max_speed": 7.5, "tick_busy_p99_us": 13_000.0}


def test_a_run_that_kept_its_deadlines_is_real_time() -> None:
    s, _ = sup()
    v = s.realtime_verdict(sim_summary(100.0, 20.0, 10), {"cycles": 1000,
                                                          "realtime": {"overruns": 3}})
    assert v["real_time"] and v["reasons"] == [] and v["measured_max_speed"] == 7.5
    assert v["sim_overrun_fraction"] == 10 / 1000


def test_overruns_or_a_slow_run_flag_the_run_with_the_reasons() -> None:
    s, _ = sup()
    v = s.realtime_verdict(sim_summary(100.0, 20.0, 60), {"cycles": 1000,
                                                          "realtime": {"overruns": 0}})
    assert not v["real_time"] and v["reasons"] == ["sim overran 6.0 % of ticks"]
    v = s.realtime_verdict(sim_summary(100.0, 25.0, 0), {"cycles": 1000,
                                                         "realtime": {"overruns": 80}})
    assert v["reasons"] == ["fsw overran 8.0 % of cycles", "ran at x4.00"]
    assert sup(lockstep=True)[0].realtime_verdict(sim_summary(1.0, 1.0, 0), None) == {}


def test_the_overload_notice_comes_once_from_the_status() -> None:
    s, out = sup(speed=20.0)
    st = SimStatus(t_ns=0, sim_time_s=60.0, wall_time_s=5.0, real_time_factor=12.0,
                   overruns=240, frames_tx=(), frames_rx=(), rejected=())
    s.status = st
    s._check_overload()
    s._check_overload()
    text = out.getvalue()
    assert text.count("cannot keep x20 real time: sim overran 40 % of ticks, running at "
                      "x12.0") == 1
    s2, out2 = sup(speed=5.0)
    s2.status = SimStatus(t_ns=0, sim_time_s=25.0, wall_time_s=5.0, real_time_factor=5.0,
                          overruns=2, frames_tx=(), frames_rx=(), rejected=())
    s2._check_overload()
    assert out2.getvalue() == ""  # kept: nothing to say


def test_rt_priority_goes_to_the_simulator_and_the_fsw_only() -> None:
    s = Supervisor(load_harness(), UpOptions(lockstep=False, speed=1.0, rt_priority=12),
                   io.StringIO())
    for role in ("sim", "fsw"):
        cmd = s._cmd(role)
        i = cmd.index("--rt-priority")
        assert cmd[i + 1] == "12" and cmd[cmd.index("--speed") + 1] == "1.0", cmd
    assert "--rt-priority" not in s._cmd("ground")
    assert "--rt-priority" not in sup()[0]._cmd("sim")  # off by default
