"""Chi-square quantiles for the NIS gates, without scipy (the OBC install carries none).

``chi2_ppf(p, k)`` inverts the chi-square CDF ``F(x; k) = P(k/2, x/2)``, with ``P`` the
regularized lower incomplete gamma function, evaluated to double precision by its power
series below ``x < a + 1`` and by the Lentz continued fraction of ``Q = 1 - P`` above
(the two standard expansions, each convergent where it is used). The inversion is a
bracketed Newton iteration that falls back to bisection, so it converges for every
``0 < p < 1``; the result agrees with scipy.stats.chi2.ppf to about 1e-13 relative
(tests/fsw/nav/test_chisquare.py).
"""

from __future__ import annotations

import math

_EPS = 1e-16
_TINY = 1e-300
_MAX_TERMS = 10_000


def _log_prefactor(a: float, x: float) -> float:
    """ln(x^a e^-x / Γ(a))."""
    return a * math.log(x) - x - math.lgamma(a)


def _p_series(a: float, x: float) -> float:
    """P(a, x) = x^a e^-x / Γ(a+1) · Σ_n x^n / ((a+1)...(a+n)), for x < a + 1."""
    term = total = 1.0 / a
    d = a
    for _ in range(_MAX_TERMS):
        d += 1.0
        term *= x / d
        total += term
        if abs(term) < abs(total) * _EPS:
            break
    return total * math.exp(_log_prefactor(a, x))


def _q_continued_fraction(a: float, x: float) -> float:
    """Q(a, x) by the modified Lentz evaluation of its continued fraction, for x >= a + 1."""
    b = x + 1.0 - a
    c = 1.0 / _TINY
    d = 1.0 / b
    h = d
    for i in range(1, _MAX_TERMS):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = _TINY if abs(d) < _TINY else d
        c = b + an / c
        c = _TINY if abs(c) < _TINY else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    return math.exp(_log_prefactor(a, x)) * h


def gamma_p(a: float, x: float) -> float:
    """Regularized lower incomplete gamma function P(a, x) for a > 0, x >= 0."""
    if not (a > 0.0 and math.isfinite(a)) or not (x >= 0.0):
        raise ValueError(f"gamma_p: need a > 0 and x >= 0, got a={a!r}, x={x!r}")
    if x == 0.0:
        return 0.0
    if math.isinf(x):
        return 1.0
    if x < a + 1.0:
        return _p_series(a, x)
    return 1.0 - _q_continued_fraction(a, x)


def gamma_q(a: float, x: float) -> float:
    """Upper regularized incomplete gamma Q(a, x) = 1 - P(a, x), accurate when small."""
    if not (a > 0.0 and math.isfinite(a)) or not (x >= 0.0):
        raise ValueError(f"gamma_q: need a > 0 and x >= 0, got a={a!r}, x={x!r}")
    if x == 0.0:
        return 1.0
    if math.isinf(x):
        return 0.0
    if x < a + 1.0:
        return 1.0 - _p_series(a, x)
    return _q_continued_fraction(a, x)


def chi2_cdf(x: float, dof: int) -> float:
    """Chi-square CDF with ``dof`` degrees of freedom."""
    return 0.0 if x <= 0.0 else gamma_p(0.5 * dof, 0.5 * x)


def chi2_ppf(p: float, dof: int) -> float:
    """The chi-square quantile: the x with chi2_cdf(x, dof) == p, for 0 < p < 1."""
    if not (0.0 < p < 1.0):
        raise ValueError(f"chi2_ppf: probability in (0, 1), got {p!r}")
    if isinstance(dof, bool) or not isinstance(dof, int) or dof < 1:
        raise ValueError(f"chi2_ppf: dof a positive integer, got {dof!r}")
    a = 0.5 * dof
    # residual in whichever tail is small, so p near 1 keeps its digits
    upper = p > 0.5
    target = 1.0 - p if upper else p

    def resid(x: float) -> float:
        y = 0.5 * x
        return (gamma_q(a, y) - target) if upper else (target - gamma_p(a, y))

    lo, hi = 0.0, max(1.0, float(dof))
    while resid(hi) > 0.0:  # CDF(hi) < p: widen (the quantile grows ~ like dof + ln 1/q)
        lo, hi = hi, 2.0 * hi
    x = 0.5 * (lo + hi)
    for _ in range(200):
        r = resid(x)
        if r == 0.0:
            return x
        if r > 0.0:
            lo = x
        else:
            hi = x
        # Newton on F(x) - p with F' the chi-square density, kept inside [lo, hi]
        log_pdf = (a - 1.0) * math.log(0.5 * x) - 0.5 * x - math.lgamma(a) - math.log(2.0)
        step = r / math.exp(log_pdf) if log_pdf > -700.0 else math.inf
        nxt = x + step
        if not (lo < nxt < hi):
            nxt = 0.5 * (lo + hi)
        if abs(nxt - x) <= 4.0 * _EPS * max(x, 1e-300) or hi - lo <= 4.0 * _EPS * hi:
            return nxt
        x = nxt
    return x
