"""Two-way time exchange (path delay, docs/fsw.md "Time base"): the pure functions against
synthetic exchanges whose delays are known, and the disciplined clock against a synthetic
source whose time at every oscillator reading is known (the exact offset)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vleo_hil.clock import (
    NS_PER_S,
    DisciplineConfig,
    DisciplinedClock,
    PathDelayConfig,
    PathDelayState,
    path_delay_answer,
    path_delay_ns,
    path_delay_request,
    two_way_gain,
)

PCFG = PathDelayConfig()


def _exchange(st: PathDelayState, cfg: PathDelayConfig, t1: int, rtt: int
              ) -> tuple[PathDelayState, int | None]:
    st, seq = path_delay_request(st, cfg, t1)
    return path_delay_answer(st, cfg, seq, t1, t1 + rtt)


def test_path_delay_is_half_the_fastest_round_trip_of_the_window() -> None:
    """Legs = floor + exponential jitter (one-sided): the estimate is half the fastest round
    trip of the last ``window`` exchanges, exactly; an exchange at the floor sets it to
    the floor, and it leaves the window after ``window`` more."""
    rng = np.random.default_rng(3)
    cfg = dataclasses.replace(PCFG, window=50)
    floor = 400_000
    st, t = PathDelayState(), 10**12
    rtts = []
    for _ in range(200):
        rtt = 2 * floor + int(rng.exponential(300_000)) + int(rng.exponential(300_000)) + 1
        st, d = _exchange(st, cfg, t, rtt)
        assert d == rtt // 2
        rtts.append(rtt)
        assert path_delay_ns(st, cfg) == min(rtts[-50:]) // 2
        t += 100_000_000
    st, d = _exchange(st, cfg, t, 2 * floor)  # both legs at the floor
    assert d == floor and path_delay_ns(st, cfg) == floor
    for _ in range(49):
        st, _ = _exchange(st, cfg, t, 3 * floor)
    assert path_delay_ns(st, cfg) == floor  # still in the window
    st, _ = _exchange(st, cfg, t, 3 * floor)
    assert path_delay_ns(st, cfg) == 3 * floor // 2  # gone
    assert st.answered == 251 and st.rejected == 0 and st.pending == ()


def test_before_any_answer_the_fixed_delay_is_taken() -> None:
    assert path_delay_ns(PathDelayState(), PCFG) == 0
    cfg = dataclasses.replace(PCFG, fixed_delay_ns=1_200_000)
    assert path_delay_ns(PathDelayState(), cfg) == 1_200_000
    st, _ = path_delay_request(PathDelayState(), cfg, 5)  # asked, never answered
    assert path_delay_ns(st, cfg) == 1_200_000


def test_stray_forged_repeated_and_late_answers_are_rejected_and_counted() -> None:
    st, s0 = path_delay_request(PathDelayState(), PCFG, 1_000)
    st, s1 = path_delay_request(st, PCFG, 2_000)
    st, s2 = path_delay_request(st, PCFG, 3_000)
    st, d = path_delay_answer(st, PCFG, 99, 1_000, 5_000)  # no such request
    assert d is None and st.rejected == 1
    st, d = path_delay_answer(st, PCFG, s0, 1_001, 5_000)  # wrong origin: forged
    assert d is None and st.rejected == 2 and len(st.pending) == 3
    st, d = path_delay_answer(st, PCFG, s0, 1_000, 5_000)
    assert d == 2_000
    st, d = path_delay_answer(st, PCFG, s0, 1_000, 5_000)  # the same answer again
    assert d is None and st.rejected == 3
    st, d = path_delay_answer(st, PCFG, s1, 2_000, 1_999)  # before its request
    assert d is None and st.rejected == 4
    st, d = path_delay_answer(st, PCFG, s2, 3_000, 3_000 + PCFG.max_round_trip_ns + 1)
    assert d is None and st.rejected == 5 and st.pending == ()  # late: retired
    assert st.answered == 1 and path_delay_ns(st, PCFG) == 2_000


def test_requests_in_flight_are_bounded() -> None:
    st = PathDelayState()
    for i in range(PCFG.max_pending + 3):
        st, seq = path_delay_request(st, PCFG, 1_000 * (i + 1))
        assert seq == i
    assert len(st.pending) == PCFG.max_pending and st.pending[0][0] == 3
    st, d = path_delay_answer(st, PCFG, 0, 1_000, 9_000)  # dropped: too old
    assert d is None and st.rejected == 1


def test_two_way_gain_falls_with_the_round_trip_beyond_the_margin() -> None:
    st = PathDelayState(delays_ns=(500_000, 900_000))  # fastest round trip 1 ms
    assert two_way_gain(st, PCFG, 1_000_000) == PCFG.k_offset
    assert two_way_gain(st, PCFG, 1_500_000) == PCFG.k_offset
    assert two_way_gain(st, PCFG, 15_000_000) == pytest.approx(PCFG.k_offset * 0.1)
    assert two_way_gain(PathDelayState(), PCFG, 7_000_000) == PCFG.k_offset


def test_config_is_checked() -> None:
    for bad in ({"window": 0}, {"max_round_trip_ns": 0}, {"fixed_delay_ns": -1},
                {"k_offset": 0.0}, {"k_offset": 1.5}, {"quality_margin_ns": -1}):
        with pytest.raises(ValueError, match="PathDelayConfig"):
            PathDelayConfig(**bad)  # type: ignore[arg-type]


class _Osc:
    """The FSW oscillator of a test: a settable monotonic reading [ns]."""

    def __init__(self, t: int) -> None:
        self.t = t

    def __call__(self) -> int:
        return self.t


def _fly(speed: float, two_way: bool, seconds: int = 150, fixed_delay_ns: int = 0,
         asym_ns: int = 0, seed: int = 1, skip: int = 10, first_delay_ns: int = 0
         ) -> np.ndarray:
    """A source clock ``src(L) = a + s L`` (exact), edges each second delayed one way by
    1 ms + Exp(0.5 ms) wall (the first, the lock, ``first_delay_ns`` more), and
    (``two_way``) ten exchanges a second whose legs are 0.4 ms + Exp(0.3 ms) each (the
    forward one ``asym_ns`` longer). Returns the exact offset src(L) - T(L) at each edge
    arrival after the first ``skip`` [ms]."""
    rng = np.random.default_rng(seed)
    osc = _Osc(10**12)
    clk = DisciplinedClock(speed=speed, config=DisciplineConfig.for_speed(speed),
                           path_config=PathDelayConfig(fixed_delay_ns=fixed_delay_ns),
                           _monotonic_ns=osc)
    a = 7 * NS_PER_S - round(speed * osc.t)

    def src(local: int) -> int:
        return a + round(speed * local)

    period = round(NS_PER_S / speed)  # wall ns between edges
    t_edge0 = osc.t + period
    exact = []
    for k in range(seconds):
        sent = t_edge0 + k * period
        if two_way:
            for j in range(10):
                t1 = sent + round((j + 0.5) * period / 10)
                fwd = 400_000 + asym_ns + int(rng.exponential(300_000))
                back = 400_000 + int(rng.exponential(300_000))
                osc.t = t1
                seq, origin = clk.sync_request()
                assert origin == t1
                osc.t = t1 + fwd + back
                assert clk.sync_answer(seq, origin, src(t1 + fwd), epoch=3)
        arrive = sent + period + 1_000_000 + int(rng.exponential(500_000)) + (
            first_delay_ns if k == 0 else 0)
        osc.t = arrive
        # the source's time at the send; the exact offset at the arrival, before the edge
        if k >= skip:
            exact.append(src(arrive) - clk.now_ns())
        clk.edge(src(sent + period), epoch=3, local_ns=arrive)
        clk.now_ns()  # the edge is applied
    assert clk.steps == 1  # the lock only
    return np.asarray(exact, dtype=float) / 1e6


@pytest.mark.parametrize("speed", [1.0, 10.0])
def test_two_way_exchanges_remove_the_one_way_delay_bias(speed: float) -> None:
    """Known answer: the source's time at every oscillator reading. One way, the clock
    lags by about the edges' delay floor (1 ms of wall, speed x that in simulated
    time): the discipline follows the least-delayed edges. With the exchanges it is
    within a small fraction of that, on either side."""
    one_way = _fly(speed, two_way=False)
    two_way = _fly(speed, two_way=True)
    floor_ms = 1.0 * speed
    assert np.percentile(one_way, 50) > 0.8 * floor_ms, one_way
    assert np.percentile(np.abs(two_way), 50) < 0.1 * floor_ms, two_way
    assert np.percentile(np.abs(two_way), 99) < 0.25 * floor_ms, two_way
    # the error left is the legs' asymmetry, halved: a forward leg 0.4 ms longer reads
    # the source late, so the clock runs 0.2 ms (of wall) ahead of it
    skew = _fly(speed, two_way=True, asym_ns=400_000)
    assert np.percentile(skew, 50) == pytest.approx(-0.2 * speed, abs=0.05 * speed)


def test_without_answers_the_edges_count_one_way_with_the_fixed_delay() -> None:
    """The GPS-only case (no two-way path): the edges as before, minus a configured fixed
    delay when there is one."""
    assert np.percentile(_fly(1.0, two_way=False, fixed_delay_ns=1_000_000), 50) == \
        pytest.approx(0.0, abs=0.1)


def test_answers_of_another_time_base_are_not_taken_for_the_edge() -> None:
    osc = _Osc(10**12)
    clk = DisciplinedClock(speed=1.0, _monotonic_ns=osc)
    clk.edge(5 * NS_PER_S, epoch=1, local_ns=osc.t)
    clk.now_ns()
    osc.t += NS_PER_S // 2
    seq, origin = clk.sync_request()
    osc.t += 1_000_000
    assert clk.sync_answer(seq, origin, 999 * NS_PER_S, epoch=2)  # a delay, not a time
    osc.t += NS_PER_S // 2
    clk.edge(6 * NS_PER_S, epoch=1, local_ns=osc.t)
    clk.now_ns()
    # measured one way at the edge, with the path delay (0.5 ms): 6.0005 s at 6.001 s
    assert clk.offsets_ns[-1] == -500_000
    assert clk.two_way_edges == 0 and clk.steps == 1
    assert not clk.sync_answer(seq, origin, 0, epoch=1)  # answered already
    assert clk.path.rejected == 1


@pytest.mark.parametrize("speed", [1.0, 10.0])
def test_a_lock_on_a_delayed_edge_is_set_right_two_way_before_the_first_cycle(
        speed: float) -> None:
    """The locking edge 10 ms late (a loaded host): one way, the clock slews it out at
    max_slew (2 ms a second); two way, the lock and the settling edges (the FSW waits
    for ``settle_edges`` before its first cycle) take the exchanges whole, so the clock
    is right from the first cycle on."""
    cfg = DisciplineConfig.for_speed(speed)
    kw = {"seconds": 12, "skip": cfg.settle_edges, "first_delay_ns": 10_000_000}
    one_way = _fly(speed, two_way=False, **kw)  # type: ignore[arg-type]
    two_way = _fly(speed, two_way=True, **kw)  # type: ignore[arg-type]
    assert one_way[0] > 4.0 * speed, one_way
    assert np.abs(two_way).max() < 0.3 * speed, two_way


@pytest.mark.parametrize("payload", [
    b'{"type":"TimeSyncReply","t_ns":NaN,"seq":0,"origin_ns":1,"epoch":0,'
    b'"host_clock":"","host_rx_ns":0}',
    b'{"type":"TimeSyncReply","t_ns":1.5,"seq":0,"origin_ns":1,"epoch":0,'
    b'"host_clock":"","host_rx_ns":0}',
    b'{"type":"TimeSyncReply","t_ns":1,"seq":0,"origin_ns":Infinity,"epoch":0,'
    b'"host_clock":"","host_rx_ns":0}',
    b'{"type":"TimeSyncReply","t_ns":1,"seq":0}',
    b"\xff\x00",
])
def test_a_non_finite_or_malformed_answer_does_not_decode(payload: bytes) -> None:
    """What the FSW's answer callback counts as rejected: the schema refuses it."""
    from vleo_hil.messages import MessageError, decode

    with pytest.raises(MessageError):
        decode(payload)
