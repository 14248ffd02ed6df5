"""fsw.executive: groups run at their rates, in the given order, on the base tick."""

from __future__ import annotations

import pytest

from fsw.executive import Executive, RateGroup

MS = 1_000_000


def test_rates_and_order() -> None:
    log: list[tuple[str, int]] = []
    ex = Executive(100 * MS, [
        RateGroup("io", 100 * MS, lambda t: log.append(("io", t))),
        RateGroup("gnc", 1000 * MS, lambda t: log.append(("gnc", t))),
        RateGroup("tm", 1000 * MS, lambda t: log.append(("tm", t)), offset_ns=500 * MS),
    ])
    for k in range(20):
        ex.cycle(k * 100 * MS)
    assert [n for n, t in log if t == 0] == ["io", "gnc"]
    assert [n for n, t in log if t == 500 * MS] == ["io", "tm"]
    assert ex.group("io").runs == 20 and ex.group("gnc").runs == 2 and ex.group("tm").runs == 2
    assert ex.cycles == 20 and len(ex.cycle_ns) == 20
    p50, p99 = Executive.percentiles_us(ex.cycle_ns)
    assert 0 <= p50 <= p99


def test_bad_configuration() -> None:
    with pytest.raises(ValueError, match="multiples"):
        Executive(100 * MS, [RateGroup("a", 150 * MS, lambda t: None)])
    with pytest.raises(ValueError, match="unique"):
        Executive(100 * MS, [RateGroup("a", 100 * MS, lambda t: None),
                             RateGroup("a", 200 * MS, lambda t: None)])
    with pytest.raises(ValueError, match="offset_ns"):
        RateGroup("a", 100 * MS, lambda t: None, offset_ns=100 * MS)
    with pytest.raises(ValueError, match="base tick"):
        Executive(100 * MS, []).cycle(50 * MS)
    with pytest.raises(KeyError):
        Executive(100 * MS, []).group("x")
