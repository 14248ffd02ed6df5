"""What the runs derive from a scenario's configuration: initial state, orbit law, environment.

The derivations behind :class:`.setup.ScenarioSetup` (which computes each once per
resolved scenario and is what the runner, the detail window and the HIL level use).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from .config import spacecraft_of

if TYPE_CHECKING:
    from fsw.control.orbit_law import OrbitLawParams

    from .orbit_avg import MeanState


def initial_rv(cfg: dict[str, Any]) -> tuple[Any, Any]:
    """Initial ECI position [m] and velocity [m/s] of ``[orbit]`` (mean or osculating
    elements)."""
    from vleo_hil.gnc import orbit

    from .cowell import osculating_from_mean

    o = cfg["orbit"]
    p = spacecraft_of(cfg)
    a = o["a_m"]
    ex = o["e"] * math.cos(math.radians(o["argp_deg"]))
    ey = o["e"] * math.sin(math.radians(o["argp_deg"]))
    i, raan, u = (math.radians(o[k]) for k in ("i_deg", "raan_deg", "arglat_deg"))
    if o["elements"] == "mean":
        return osculating_from_mean(a, ex, ey, i, raan, u, p.mu_m3ps2)
    el = orbit.OrbitalElements(a_m=a, e=o["e"], i_rad=i, raan_rad=raan,
                               argp_rad=math.radians(o["argp_deg"]),
                               nu_rad=(u - math.radians(o["argp_deg"])) % (2 * math.pi),
                               arglat_rad=u)
    return orbit.state_from_elements(el, p.mu_m3ps2)


def mean_state(cfg: dict[str, Any]) -> MeanState:
    """Initial mean elements of the averaged propagation."""
    from .cowell import mean_elements
    from .orbit_avg import MeanState

    o = cfg["orbit"]
    p = spacecraft_of(cfg)
    i, raan, u = (math.radians(o[k]) for k in ("i_deg", "raan_deg", "arglat_deg"))
    if o["elements"] == "mean":
        w = math.radians(o["argp_deg"])
        return MeanState(0.0, o["a_m"], o["e"] * math.cos(w), o["e"] * math.sin(w), i, raan,
                         u)
    r, v = initial_rv(cfg)
    a, e, w, _nu = mean_elements(r, v, p.mu_m3ps2)
    return MeanState(0.0, a, e * math.cos(w), e * math.sin(w), i, raan, u)


def orbit_law_params(cfg: dict[str, Any]) -> OrbitLawParams:
    """The orbit law (57) of ``[control]`` with the spacecraft's voltage range."""
    from fsw.control.orbit_law import OrbitLawParams

    c = cfg["control"]
    p = spacecraft_of(cfg)
    return OrbitLawParams(k_a=c["k_a"], k_e=c["k_e"], k_i=c["k_i"],
                          phi0_V=p.voltage_nominal_V, phi_min_V=p.voltage_min_V,
                          phi_max_V=p.voltage_max_V, antiwindup=c["antiwindup"],
                          elements=c["law_elements"])


def env_settings(cfg: dict[str, Any]) -> dict[str, Any]:
    """The truth environment settings of ``[environment]`` (EnvironmentConfig fields)."""
    e = cfg["environment"]
    return {"gravity_kind": e["gravity_kind"], "gravity_degree": e["gravity_degree"],
            "gravity_order": e["gravity_degree"], "sun_model": e["sun_model"],
            "corotating": e["corotating"]}
