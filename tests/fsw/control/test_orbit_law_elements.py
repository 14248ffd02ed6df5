"""The orbit law's element source (OrbitLawParams.elements): mean elements by
default, osculating elements of r̂, v̂ on request, checked against the analytic
conversions of vleo_hil.gnc.orbit and the J2 short-period term of the averaged model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsw.control.orbit_law import LAW_ELEMENTS, OrbitLawParams, law_elements
from fsw.nav.filter import derived_outputs
from fsw.nav.params import NavParams
from testbed.scenarios.orbit_avg import states_on_orbit
from vleo_hil.gnc import orbit

MU = 3.986004418e14
R_E = 6378137.0
J2 = 1.0826358191967e-3


def _derived(a_mean: float, u: float) -> tuple[object, np.ndarray, np.ndarray]:
    """Navigation outputs of an exact state on the orbit of mean a (J2 short period)."""
    r, v = states_on_orbit(a_mean, 0.0, 0.0, math.radians(96.5), np.array([1.0]),
                           np.array([u]), MU, J2, R_E)
    x = np.zeros(16)
    x[0:3], x[3:6], x[6] = r[0], v[0], 1.0
    return derived_outputs(x, NavParams()), r[0], v[0]


def test_default_is_mean() -> None:
    assert OrbitLawParams().elements == LAW_ELEMENTS[0] == "mean"


def test_bad_source_is_refused() -> None:
    with pytest.raises(ValueError, match="elements"):
        OrbitLawParams(elements="keplerian")


@pytest.mark.parametrize("u_deg", [0.0, 45.0, 90.0, 200.0])
def test_mean_and_osculating_sources_against_the_analytic_conversions(u_deg: float) -> None:
    a_mean = 6_621_000.0
    u = math.radians(u_deg)
    d, r, v = _derived(a_mean, u)
    a_m, e_m, w_m, nu_m = law_elements(d, OrbitLawParams())
    a_o, e_o, w_o, nu_o = law_elements(d, OrbitLawParams(elements="osculating"))
    el = orbit.elements_from_state(r, v, MU)
    # osculating: exactly the elements of r, v
    assert (a_o, e_o, w_o, nu_o) == pytest.approx((el.a_m, el.e, el.argp_rad, el.nu_rad))
    # mean: the first-order J2 mean a of vleo_hil.gnc.orbit, which inverts the short-period
    # term of the averaged model (a and e only; i, u taken as osculating) to within 1 % of
    # its 10 km amplitude
    assert a_m == pytest.approx(orbit.mean_semi_major_axis(r, v, MU), abs=1e-6)
    assert a_m == pytest.approx(a_mean, abs=100.0)
    # their difference is the J2 short-period term 3 J2 R² sin²i cos 2u / (2 a)
    da = 1.5 * J2 * R_E**2 / a_mean * math.sin(math.radians(96.5)) ** 2 * math.cos(2 * u)
    assert abs(da) > 1000.0 or abs(math.cos(2 * u)) < 0.2
    assert a_o - a_m == pytest.approx(da, abs=100.0)
    assert e_m < 1e-4 < e_o or abs(math.cos(u)) < 0.2  # J2 short-period e is ~1e-3
    assert 0.0 <= nu_m < 2 * math.pi and 0.0 <= w_m < 2 * math.pi
