"""fsw.nav.chisquare against scipy (the independent reference, a dev dependency only)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special, stats

from fsw.nav import chisquare as cs
from fsw.nav.ekf import gate_threshold
from fsw.nav.params import NIS_DOF, NavParams

PROBS = [1e-12, 1e-6, 1e-3, 0.05, 0.3, 0.5, 0.7, 0.9, 0.99, 0.9999, 1 - 1e-8, 1 - 1e-13]


@pytest.mark.parametrize("dof", [*range(1, 13), 15, 20, 30, 50, 100])
def test_ppf_matches_scipy(dof: int) -> None:
    for p in PROBS:
        assert cs.chi2_ppf(p, dof) == pytest.approx(stats.chi2.ppf(p, dof), rel=1e-12), p


def test_gamma_p_q_match_scipy_on_both_sides_of_the_switch() -> None:
    rng = np.random.default_rng(7)
    for a in [0.5, 1.0, 1.5, 2.5, 7.0, 40.0]:
        for x in np.concatenate([rng.uniform(0, 3 * a + 10, 40), [a + 1.0, a + 1.0 - 1e-9]]):
            assert cs.gamma_p(a, float(x)) == pytest.approx(special.gammainc(a, x),
                                                            rel=1e-12, abs=1e-300)
            assert cs.gamma_q(a, float(x)) == pytest.approx(special.gammaincc(a, x),
                                                            rel=1e-11, abs=1e-300)


def test_closed_forms() -> None:
    # dof 2: F(x) = 1 - exp(-x/2); dof 1: F(x) = erf(sqrt(x/2))
    for p in PROBS:
        assert cs.chi2_ppf(p, 2) == pytest.approx(-2.0 * math.log1p(-p), rel=1e-13)
        x = cs.chi2_ppf(p, 1)
        assert math.erf(math.sqrt(x / 2)) == pytest.approx(p, rel=1e-13)


def test_the_fsw_gates_match_scipy() -> None:
    p = NavParams().gate_probability
    assert p is not None
    for dof in set(NIS_DOF.values()):
        assert gate_threshold(p, dof) == pytest.approx(stats.chi2.ppf(p, dof), rel=1e-13)


@pytest.mark.parametrize("bad", [(0.0, 3), (1.0, 3), (-0.1, 3), (math.nan, 3), (0.5, 0),
                                 (0.5, 2.5), (0.5, True)])
def test_bad_arguments_are_value_errors(bad: tuple[float, object]) -> None:
    with pytest.raises(ValueError):
        cs.chi2_ppf(bad[0], bad[1])  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        cs.gamma_p(-1.0, 1.0)
    with pytest.raises(ValueError):
        cs.gamma_q(1.0, math.nan)
