"""ABEP acceleration-voltage orbit-control law (57) as corrected in docs/model.md (pure step).

    φ = φ0 + √(â/μ) [ â k_a (ā − â) + k_e (ē − ê)(cos(ν̂+ω̂) cos ω̂ + sin(ν̂+ω̂) sin ω̂) ]
          + k_i ∫ (ā − â) dt,            clipped to [φ_min, φ_max]

(the bracketed trigonometric factor equals cos ν̂). Anti-windup, selectable:

* ``"conditional"`` (default): the integral is advanced only if the output is not
  saturated, or if the new error drives it back inside the range (conditional
  integration / clamping);
* ``"backcalc"``: back-calculation, İ = (ā − â) + (φ_sat − φ_unsat)/(k_i T_t).

The targets (ā, ē) are inputs (ground-settable). The element source is
``OrbitLawParams.elements`` (:func:`law_elements` picks them from the navigation's derived
outputs):

* ``"mean"`` (default): first-order J2 mean elements (``fsw.nav.derived_outputs``:
  ``a_mean_m``, ``e_mean``, ``argp_mean_rad``, ``nu_mean_rad``), so that the J2
  short-period oscillations of the osculating a (±10 km, ±85 V) and e (to 2.1e-3, up to
  270 V) do not drive the voltage;
* ``"osculating"``: the osculating elements of r̂, v̂ (docs/model.md section 8, the paper's
  choice), which puts those oscillations on the voltage (docs/scenarios.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from vleo_hil.gnc.orbit import MU_EARTH_m3ps2

#: element sources of the law (the first is the default)
LAW_ELEMENTS = ("mean", "osculating")


@dataclass(frozen=True, slots=True)
class OrbitLawParams:
    """Gains [k_a V/(m s), k_e V m/s, k_i V/(m s)] and the voltage envelope [V]."""

    k_a: float = 1e-5
    k_e: float = 1e9
    k_i: float = 1.16e-8
    phi0_V: float = 1500.0
    phi_min_V: float = 1000.0
    phi_max_V: float = 3000.0
    mu_m3ps2: float = MU_EARTH_m3ps2
    antiwindup: str = "conditional"
    #: tracking time constant of the back-calculation [s].
    t_track_s: float = 86400.0
    #: element source (one of LAW_ELEMENTS), see the module doc
    elements: str = LAW_ELEMENTS[0]

    def __post_init__(self) -> None:
        if self.elements not in LAW_ELEMENTS:
            raise ValueError(f"OrbitLawParams.elements: one of {LAW_ELEMENTS}, got "
                             f"{self.elements!r}")
        if self.antiwindup not in ("conditional", "backcalc"):
            raise ValueError(f"OrbitLawParams.antiwindup: 'conditional' or 'backcalc', got "
                             f"{self.antiwindup!r}")
        if not self.phi_min_V < self.phi_max_V:
            raise ValueError("OrbitLawParams: phi_min_V must be below phi_max_V")
        if self.k_i < 0 or self.k_a < 0 or self.k_e < 0 or self.t_track_s <= 0:
            raise ValueError("OrbitLawParams: gains must be >= 0 and t_track_s > 0")


@dataclass(frozen=True, slots=True)
class OrbitLawState:
    """Integral of the semi-major-axis error ∫(ā − â) dt [m s]."""

    integral_ms: float = 0.0


@dataclass(frozen=True, slots=True)
class VoltageCommand:
    """Output: clipped voltage, the unclipped value and whether it saturated."""

    voltage_V: float
    unclipped_V: float
    saturated: bool


def law_elements(derived: Any, params: OrbitLawParams) -> tuple[float, float, float, float]:
    """(â, ê, ω̂, ν̂) for :func:`voltage_step` from the navigation's derived outputs
    (``fsw.nav.filter.DerivedNav``: its mean fields or its osculating ``elements``)."""
    if params.elements == "osculating":
        el = derived.elements
        return float(el.a_m), float(el.e), float(el.argp_rad), float(el.nu_rad)
    return (float(derived.a_mean_m), float(derived.e_mean), float(derived.argp_mean_rad),
            float(derived.nu_mean_rad))


def _finite(name: str, v: float) -> float:
    if not math.isfinite(v):
        raise ValueError(f"{name}: non-finite value {v!r}")
    return float(v)


def voltage_step(
    state: OrbitLawState,
    a_hat_m: float,
    e_hat: float,
    argp_hat_rad: float,
    nu_hat_rad: float,
    a_target_m: float,
    e_target: float,
    dt_s: float,
    params: OrbitLawParams = OrbitLawParams(),
    integrate: bool = True,
) -> tuple[OrbitLawState, VoltageCommand]:
    """One step of (57). ``integrate=False`` holds the integral (e.g. no valid fix)."""
    a = _finite("a_hat_m", a_hat_m)
    if a <= 0:
        raise ValueError(f"a_hat_m: must be positive, got {a!r}")
    e = _finite("e_hat", e_hat)
    w = _finite("argp_hat_rad", argp_hat_rad)
    nu = _finite("nu_hat_rad", nu_hat_rad)
    da = _finite("a_target_m", a_target_m) - a
    de = _finite("e_target", e_target) - e
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s: must be positive, got {dt_s!r}")
    p = params
    trig = math.cos(nu + w) * math.cos(w) + math.sin(nu + w) * math.sin(w)
    prop = p.phi0_V + math.sqrt(a / p.mu_m3ps2) * (a * p.k_a * da + p.k_e * de * trig)  # (57)

    def output(integral: float) -> tuple[float, float]:
        u = prop + p.k_i * integral
        return u, min(max(u, p.phi_min_V), p.phi_max_V)

    integral = state.integral_ms
    if integrate:
        if p.antiwindup == "conditional":
            trial = integral + da * dt_s
            u_trial, _ = output(trial)
            u_now, _ = output(integral)
            if p.phi_min_V <= u_trial <= p.phi_max_V or abs(
                    u_trial - min(max(u_trial, p.phi_min_V), p.phi_max_V)) < abs(
                    u_now - min(max(u_now, p.phi_min_V), p.phi_max_V)):
                integral = trial
        else:
            u_now, s_now = output(integral)
            corr = (s_now - u_now) / (p.k_i * p.t_track_s) if p.k_i > 0 else 0.0
            integral = integral + (da + corr) * dt_s
    u, s = output(integral)
    return OrbitLawState(integral), VoltageCommand(s, u, s != u)
