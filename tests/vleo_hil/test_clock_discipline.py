"""Clock discipline (real-time time base): the pure estimator against the analytic
recursion of its loop, steps, holdover and a restarted source (docs/fsw.md "Time base")."""

from __future__ import annotations

import pytest

from vleo_hil.clock import (
    NS_PER_S,
    DisciplineConfig,
    DisciplinedClock,
    DisciplineState,
    discipline_check,
    discipline_edge,
    disciplined_time_ns,
)

CFG = DisciplineConfig()


def _locked(speed: float, local0: int, ref0: int, epoch: int = 7) -> DisciplineState:
    st, off, ev = discipline_edge(DisciplineState(local_ns=0), CFG, speed, local0, ref0, epoch)
    assert off is None and len(ev) == 1 and ev[0].startswith("time locked")
    assert disciplined_time_ns(st, local0, speed, CFG) == ref0
    return st


@pytest.mark.parametrize("speed", [1.0, 5.0, 10.0])
@pytest.mark.parametrize(("e0_ns", "drift"), [(2_000_000, 0.0), (0, 200e-6),
                                              (-1_500_000, -300e-6)])
def test_offset_and_rate_follow_the_loop_recursion_and_converge(
        speed: float, e0_ns: int, drift: float) -> None:
    """Source with an initial offset e0 and a rate (1 + drift) against the FSW oscillator.

    Reference: with D the edge interval, e_k the offset measured at edge k and rho_k the
    rate estimate times D, the loop is e_{k+1} = (1 - k_off) e_k + drift D - rho_{k+1},
    rho_{k+1} = rho_k + k_rate e_k (no bound reached, |e| < step_ns / 4), i.e. e -> 0 and
    rate -> drift."""
    D = CFG.edge_interval_ns
    dl = round(D / speed)  # local ns between edges
    local, ref = 10**12, 50 * NS_PER_S
    st = _locked(speed, local, ref)
    ref += e0_ns  # the source is e0 ahead from here on
    e_ref, rho = float(e0_ns), 0.0
    e_k = None
    for k in range(3000):
        local += dl
        ref += round(D * (1.0 + drift))
        st, e_k, ev = discipline_edge(st, CFG, speed, local, ref, 7)
        assert ev == ()
        assert e_k is not None
        if k == 0:
            e_ref = e0_ns + drift * D
        assert e_k == pytest.approx(e_ref, abs=5.0 + 1e-9 * abs(e_ref)), k
        rho_next = rho + CFG.k_rate * e_ref
        e_ref, rho = (1 - CFG.k_offset) * e_ref + drift * D - rho_next, rho_next
    assert e_k is not None and abs(e_k) < 100  # ns
    assert st.rate == pytest.approx(drift, abs=1e-9)
    assert st.steps == 0


def test_slew_is_bounded_and_time_never_goes_back() -> None:
    speed = 2.0
    local, ref = 0, 0
    st = _locked(speed, local, ref)
    ref += 15_000_000  # 15 ms: under the step threshold, slewed out
    dl = round(CFG.edge_interval_ns / speed)
    prev_t = disciplined_time_ns(st, local, speed, CFG)
    for _ in range(1000):
        local += dl
        ref += CFG.edge_interval_ns
        st, off, _ = discipline_edge(st, CFG, speed, local, ref, 7)
        # between edges the FSW clock runs at most (max_rate + max_slew) off nominal
        for frac in (0.25, 0.5, 1.0):
            t = disciplined_time_ns(st, local + round(frac * dl), speed, CFG)
            nominal = speed * frac * dl
            assert abs((t - disciplined_time_ns(st, local, speed, CFG)) - nominal) <= (
                (CFG.max_rate + CFG.max_slew) * nominal + 2)
            assert t >= prev_t
            prev_t = t
    assert off is not None and abs(off) < 50_000  # slewed out


def test_while_settling_a_far_edge_steps_at_once() -> None:
    st = _locked(1.0, 0, 0)  # the locking edge came 250 ms late
    st, off, ev = discipline_edge(st, CFG, 1.0, NS_PER_S, NS_PER_S + 250_000_000, 7)
    assert off == 250_000_000 and st.steps == 1 and "time step" in ev[0]


def test_one_far_edge_is_an_outlier_two_are_a_step_with_an_event() -> None:
    st = _locked(1.0, -3 * NS_PER_S, -3 * NS_PER_S)
    for k in (-2, -1, 0):  # settled
        st, _, _ = discipline_edge(st, CFG, 1.0, k * NS_PER_S, k * NS_PER_S, 7)
    st, off, ev = discipline_edge(st, CFG, 1.0, NS_PER_S, NS_PER_S + 250_000_000, 7)
    assert off == 250_000_000 and ev == () and st.outliers == 1 and st.steps == 0
    assert disciplined_time_ns(st, NS_PER_S, 1.0, CFG) == NS_PER_S  # not followed
    st, off, ev = discipline_edge(st, CFG, 1.0, 2 * NS_PER_S, 2 * NS_PER_S + 250_000_000, 7)
    assert off == 250_000_000
    assert len(ev) == 1 and "time step" in ev[0] and "+250.0 ms" in ev[0]
    assert st.steps == 1 and st.outliers == 1
    assert disciplined_time_ns(st, 2 * NS_PER_S, 1.0, CFG) == 2 * NS_PER_S + 250_000_000
    # an outlier between good edges leaves the loop as it was
    st2, _, _ = discipline_edge(st, CFG, 1.0, 3 * NS_PER_S, 3 * NS_PER_S + 210_000_000, 7)
    st3, off, ev = discipline_edge(st2, CFG, 1.0, 4 * NS_PER_S, 4 * NS_PER_S + 250_000_000, 7)
    assert st2.outliers == 2 and off == 0 and ev == () and st3.steps == 1


def test_holdover_runs_on_the_rate_estimate_and_resynchronises() -> None:
    speed, drift = 1.0, 100e-6
    local, ref = 0, 0
    st = _locked(speed, local, ref)
    for _ in range(3000):  # learn the rate
        local += NS_PER_S
        ref += round(NS_PER_S * (1 + drift))
        st, _, _ = discipline_edge(st, CFG, speed, local, ref, 7)
    assert st.rate == pytest.approx(drift, abs=1e-8)
    st2, ev = discipline_check(st, CFG, speed, local + CFG.holdover_ns)
    assert ev == () and not st2.holdover
    st2, ev = discipline_check(st, CFG, speed, local + CFG.holdover_ns + 1)
    assert st2.holdover and len(ev) == 1 and "holdover" in ev[0]
    assert discipline_check(st2, CFG, speed, local + 5 * NS_PER_S)[1] == ()  # once
    # 30 s without edges: the clock extrapolates with its rate (analytic: +30 s (1+drift))
    local += 30 * NS_PER_S
    ref += round(30 * NS_PER_S * (1 + drift))
    t_hold = disciplined_time_ns(st2, local, speed, CFG)
    assert abs(ref - t_hold) < 20_000  # 20 µs after 30 s on the learnt rate
    st3, off, ev = discipline_edge(st2, CFG, speed, local, ref, 7)
    assert not st3.holdover and any("time source back after 30.0 s" in e for e in ev)
    assert off is not None and abs(off) < 20_000 and st3.steps == 0


def test_a_restarted_source_relocks_with_a_step_event() -> None:
    st = _locked(5.0, 0, 100 * NS_PER_S, epoch=1)
    st, off, ev = discipline_edge(st, CFG, 5.0, NS_PER_S, 0, epoch=2)
    assert off is None and st.epoch == 2 and st.steps == 1
    assert "time source restarted" in ev[0] and "ms)" in ev[0]
    assert disciplined_time_ns(st, NS_PER_S, 5.0, CFG) == 0


def test_disciplined_clock_applies_edges_and_counts_steps() -> None:
    now = [1_000]
    clk = DisciplinedClock(speed=2.0, _monotonic_ns=lambda: now[0])
    assert clk.steps == 0 and clk.now_ns() == 0
    now[0] += 500_000_000
    assert clk.now_ns() == 1_000_000_000  # free running at x2 before the first edge
    clk.edge(40 * NS_PER_S, epoch=3)
    assert clk.now_ns() == 40 * NS_PER_S and clk.steps == 1
    assert clk.take_events()[0].startswith("time locked")
    now[0] += NS_PER_S // 2
    clk.edge(41 * NS_PER_S + 1_000_000, epoch=3)  # 1 ms ahead
    assert clk.now_ns() == 41 * NS_PER_S and clk.offsets_ns == [1_000_000]
    assert clk.steps == 1
    with pytest.raises(ValueError):
        DisciplineConfig(k_offset=0.0)
