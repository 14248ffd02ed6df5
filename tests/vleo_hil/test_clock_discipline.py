"""Clock discipline (real-time time base): the pure estimator against the analytic
recursion of its loop, steps, holdover and a restarted source (docs/fsw.md "Time base")."""

from __future__ import annotations

import numpy as np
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

    Reference: with D the edge interval and e_k the offset measured at edge k, until the
    first rate measurement (W = rate_window_edges edges; the rate estimate is 0) the loop
    is e_{k+1} = (1 - k_offset) e_k + drift D (k_offset_late applies to late edges only
    once the rate is measured; slew not bounded here). On exact edges the rate measured
    over two windows is drift (to rounding), then e -> 0."""
    D = CFG.edge_interval_ns
    W = CFG.rate_window_edges
    dl = round(D / speed)  # local ns between edges
    local, ref = 10**12, 50 * NS_PER_S
    st = _locked(speed, local, ref)
    ref += e0_ns  # the source is e0 ahead from here on
    e_ref = float(e0_ns)
    e_k = None
    for k in range(3000):
        local += dl
        ref += round(D * (1.0 + drift))
        st, e_k, ev = discipline_edge(st, CFG, speed, local, ref, 7)
        assert ev == ()
        assert e_k is not None
        if k == 0:
            e_ref = e0_ns + drift * D
        if k < W:
            assert st.rate == 0.0
            assert e_k == pytest.approx(e_ref, abs=5.0 + 1e-9 * abs(e_ref)), k
            k_off = CFG.k_offset  # either sign: the rate is not measured yet
            e_ref = (1 - k_off) * e_ref + drift * D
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


@pytest.mark.parametrize("speed", [1.0, 5.0, 10.0])
@pytest.mark.parametrize("drift", [0.0, 250e-6, -400e-6])
def test_rate_estimate_tracks_a_known_rate_through_jitter_and_run_ending_notices(
        speed: float, drift: float) -> None:
    """Synthetic time edges against an independent truth: a source whose second lasts
    1/(1 + drift) of the FSW oscillator's, a start-up offset, an edge delay of an
    exponential 0.5 ms (wall) plus a 15 ms stall on one edge in 50, and after one edge
    in 100 the run-ending notice repeating its second 0.3 ms later (as the simulator
    sends it). The estimate must settle near the true rate, not at a bound."""
    rng = np.random.default_rng(20261218)
    cfg = DisciplineConfig.for_speed(speed)
    D = cfg.edge_interval_ns
    wall_per_edge = D / speed / (1.0 + drift)  # local ns between the source's seconds
    local0, ref0 = 10**12, 50 * NS_PER_S
    st = _locked(speed, local0, ref0 + 3_000_000)  # locked on an edge 3 ms off
    rates = []
    for k in range(1, 3001):
        delay = rng.exponential(500_000) + (15_000_000 if k % 50 == 25 else 0)
        local = local0 + round(k * wall_per_edge + delay)
        st, _, _ = discipline_edge(st, cfg, speed, local, ref0 + k * D, 7)
        if k % 100 == 0:
            st, _, _ = discipline_edge(st, cfg, speed, local + 300_000, ref0 + k * D, 7)
        if k > 1500:
            rates.append(st.rate)
    assert st.steps == 0
    # unbiased (the loop-integrator estimate was off by +41, -37 and -203 ppm at x1, x5
    # and x10 here: a bounded slew under one-sided delays), and its spread is the edge
    # jitter in simulated time (speed x the wall delay) over the rate window
    assert abs(float(np.mean(rates)) - drift) < 10e-6
    assert float(np.max(np.abs(np.asarray(rates) - drift))) < 25e-6 * speed


def test_late_far_edges_step_back_only_after_late_step_edges_in_a_row() -> None:
    """A stall making a few edges late in a row (one-sided: none comes early) is not a
    time step; a source really behind the clock is stepped to after late_step_edges."""
    st = _locked(1.0, 0, 0)
    for k in (1, 2, 3):  # settled
        st, _, _ = discipline_edge(st, CFG, 1.0, k * NS_PER_S, k * NS_PER_S, 7)
    late = 80_000_000  # 80 ms late for the clock: beyond step_ns
    k = 4
    for _ in range(CFG.late_step_edges - 1):
        st, off, ev = discipline_edge(st, CFG, 1.0, k * NS_PER_S + late, k * NS_PER_S, 7)
        assert off == -late and ev == () and st.steps == 0
        k += 1
    # an on-time edge ends the run of late ones: nothing stepped, the count restarts
    st, off, ev = discipline_edge(st, CFG, 1.0, k * NS_PER_S, k * NS_PER_S, 7)
    assert off == 0 and st.steps == 0 and st.late_pending == 0
    assert st.outliers == CFG.late_step_edges - 1
    for i in range(CFG.late_step_edges):
        k += 1
        st, off, ev = discipline_edge(st, CFG, 1.0, k * NS_PER_S + late, k * NS_PER_S, 7)
        assert (st.steps == 1) == (i == CFG.late_step_edges - 1)
    assert "time step" in ev[0] and "-80.0 ms" in ev[0]
    assert disciplined_time_ns(st, k * NS_PER_S + late, 1.0, CFG) == k * NS_PER_S


def test_while_settling_a_late_far_edge_is_an_outlier() -> None:
    """Right after the lock an early far edge steps at once (the locking edge was the
    late one), a late one does not (seen: -64 then +63 ms steps 2 s apart at x1)."""
    st = _locked(1.0, 0, 0)
    st, off, ev = discipline_edge(st, CFG, 1.0, NS_PER_S + 64_000_000, NS_PER_S, 7)
    assert off == -64_000_000 and ev == () and st.steps == 0 and st.outliers == 1
    st, off, ev = discipline_edge(st, CFG, 1.0, 2 * NS_PER_S, 2 * NS_PER_S, 7)
    assert off == 0 and st.steps == 0
