"""Scenario configuration: TOML files S1..S5, defaults, dotted-key overrides.

A scenario is a nested table. Every key has a default in :data:`DEFAULTS` (the
``[spacecraft]`` table takes every field of :class:`sim_server.params.SpacecraftParams`);
a scenario file overrides some of them and ``--set section.key=value`` overrides further.
An unknown key or a value of the wrong type raises :class:`ScenarioError` naming the key.

Sections (units in the key names, docs/model.md numbers in the comments of the TOML files):

* ``[scenario]`` id, kind (attitude / grid_attitude / decay / maintenance / requirements),
  fidelity (campaign / hil), duration_s, output_dt_s, seed, settle_threshold_deg.
* ``[orbit]`` initial orbit (docs/model.md section 9): epoch_utc, a_m, e, i_deg, raan_deg,
  argp_deg, arglat_deg; initial attitude ``attitude0`` ("eci" or "vnb").
* ``[environment]`` gravity_kind, gravity_degree, corotating, f107_scale, ap_scale.
* ``[spacecraft]`` every :class:`~sim_server.params.SpacecraftParams` field, and
  ``layout``: the named wing layout (``sim_server.aero.layouts``: "symmetric", the
  default, or "wings_up"); empty: the default layout at the campaign level, the
  harness's ``[spacecraft] layout`` at the HIL level.
* ``[sensors]`` noise_scale (multiplies every 3σ figure of docs/model.md section 1).
* ``[control]`` attitude gain preset, orbit-law gains and targets (57), and
  ``law_elements``: the elements the law is fed, "mean" (default, first-order J2 mean
  elements) or "osculating" (docs/model.md section 8: the elements of r̂, v̂).
* ``[campaign]`` attitude ("ideal_vnb" or "simulated"), fsw for the simulated attitude
  ("gnc_step": fsw.gnc.gnc_step on generated device messages, or "direct": the FSW
  algorithms chained here), method ("averaged" or "cowell"),
  samples_per_orbit, cowell_dt_s, stop_alt_km.
* ``[sweep]`` grid axes of S2 and S5.
* ``[[faults]]`` a timed fault schedule (docs/faults.md "Scenario files"), checked by
  :meth:`sim_server.faults.FaultSchedule.from_table`; kept as ``cfg["faults"]`` (a list
  of tables) and flown by the simulator at the HIL level.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import tomllib
from datetime import datetime
from importlib import resources
from pathlib import Path
from typing import Any

from sim_server.params import ParamsError, SpacecraftParams
from vleo_hil.clock import parse_utc
from vleo_hil.gnc.frames import WGS84_A_m
from vleo_hil.textload import NestingError, loads_toml

SCENARIO_IDS = ("S1", "S2", "S3", "S4", "S5")


class ScenarioError(ValueError):
    """Bad scenario file or override; the message names the key."""


def _spacecraft_defaults() -> dict[str, Any]:
    p = SpacecraftParams()
    out: dict[str, Any] = {}
    for f in dataclasses.fields(p):
        v = getattr(p, f.name)
        out[f.name] = json.loads(json.dumps(v))  # tuples -> lists
    return out


#: Every overridable key with its default value (the type of the default is enforced).
DEFAULTS: dict[str, dict[str, Any]] = {
    "scenario": {
        "id": "",
        "description": "",
        "kind": "maintenance",
        "fidelity": "campaign",
        "duration_s": 86400.0,
        "output_dt_s": 60.0,
        "seed": 1,
        "settle_threshold_deg": 1.0,
        "dissociation_cases": [False, True],
        "disperse": "",
    },
    "orbit": {
        "epoch_utc": "2012-04-18T00:00:00Z",
        "a_m": 6_621_000.0,
        "e": 0.0,
        "i_deg": 96.5,
        "raan_deg": 296.4,
        "argp_deg": 0.0,
        "arglat_deg": 0.0,
        "attitude0": "vnb",
        "elements": "mean",
    },
    "environment": {
        "gravity_kind": "egm2008",
        "gravity_degree": 120,
        "corotating": True,
        "f107_scale": 1.0,
        "ap_scale": 1.0,
        "sun_model": "de421",
    },
    "spacecraft": _spacecraft_defaults(),
    "sensors": {
        "noise_scale": 1.0,
        "truth_dt_s": 0.1,
        "nav_kind": "ekf",
    },
    "control": {
        "attitude_preset": "tuned",
        "thruster_enable": True,
        "delta_a_target_m": 10_000.0,
        "e_target": 0.0,
        "k_a": 1e-5,
        "k_e": 1e9,
        "k_i": 1.16e-8,
        "antiwindup": "conditional",
        "unloading": True,
        # attitude reference of the hold: "vnb" (docs/model.md) or "wind" (x_B into the
        # co-rotating relative wind, docs/fsw_algorithms.md section 4.2)
        "reference": "vnb",
        "k_MT_per_s": 8.7e-4,   # unloading gain of (47)
    },
    "campaign": {
        "attitude": "ideal_vnb",
        "fsw": "gnc_step",
        "method": "averaged",
        "samples_per_orbit": 24,
        "cowell_dt_s": 10.0,
        "stop_alt_km": 150.0,
        "max_da_per_step_m": 2000.0,
    },
    "sweep": {
        "alt_km": [200.0, 250.0, 300.0],
        "cog_y_m": [0.0, 0.01, 0.02, 0.03],
        "eta_prod": [0.01, 0.05, 0.1, 0.2, 0.3],
        "eta_c": [0.2, 0.3, 0.4],
        "r_itk": [30.0, 100.0, 300.0],
        "impulse_alt_km": [200.0, 250.0, 300.0],
        "impulse_years": 5.0,
        "epochs": 60,
    },
}

_CHOICES: dict[str, tuple[str, ...]] = {
    "scenario.kind": ("attitude", "grid_attitude", "decay", "maintenance", "requirements"),
    "scenario.fidelity": ("campaign", "hil"),
    "orbit.attitude0": ("eci", "vnb"),
    "orbit.elements": ("mean", "osculating"),
    "environment.gravity_kind": ("egm2008", "j2", "point"),
    "environment.sun_model": ("de421", "analytic"),
    "campaign.attitude": ("ideal_vnb", "simulated"),
    "campaign.method": ("averaged", "cowell"),
    "campaign.fsw": ("gnc_step", "direct"),
    "control.attitude_preset": ("tuned", "paper"),
    "control.antiwindup": ("conditional", "backcalc"),
    "control.reference": ("vnb", "wind"),
    "sensors.nav_kind": ("ekf", "mekf"),
}


#: closed ranges ``(low, high)`` of numeric keys (None: unbounded on that side); checked
#: at load for every file and ``--set``, so a bad number fails naming its key before a
#: run starts. Steps and durations are strictly positive (:data:`_POSITIVE`).
_RANGES: dict[str, tuple[float | None, float | None]] = {
    "scenario.duration_s": (0.0, 100 * 365.25 * 86400.0),
    "scenario.output_dt_s": (0.0, 365.25 * 86400.0),
    "scenario.seed": (0, 2**63 - 1),
    "scenario.settle_threshold_deg": (0.0, 180.0),
    "orbit.i_deg": (0.0, 180.0),
    "orbit.raan_deg": (0.0, 360.0),
    "orbit.argp_deg": (0.0, 360.0),
    "orbit.arglat_deg": (0.0, 360.0),
    "environment.gravity_degree": (0, 120),
    "environment.f107_scale": (0.0, 10.0),
    "environment.ap_scale": (0.0, 10.0),
    "sensors.noise_scale": (0.0, 100.0),
    "sensors.truth_dt_s": (0.0, 3600.0),
    "control.delta_a_target_m": (-1e6, 1e6),
    "control.e_target": (0.0, 0.05),
    "control.k_a": (0.0, None),
    "control.k_e": (0.0, None),
    "control.k_i": (0.0, None),
    "control.k_MT_per_s": (0.0, None),
    "campaign.samples_per_orbit": (4, 360),
    "campaign.cowell_dt_s": (0.0, 60.0),
    "campaign.stop_alt_km": (0.0, 2000.0),
    "campaign.max_da_per_step_m": (0.0, 1e6),
    "sweep.impulse_years": (0.0, 100.0),
    "sweep.epochs": (1, 100_000),
}
_POSITIVE = frozenset({"scenario.duration_s", "scenario.output_dt_s", "sensors.truth_dt_s",
                       "control.k_MT_per_s", "campaign.cowell_dt_s",
                       "campaign.max_da_per_step_m", "sweep.impulse_years",
                       "environment.f107_scale", "environment.ap_scale"})


def _check_range(key: str, value: float) -> None:
    lo, hi = _RANGES.get(key, (None, None))
    if lo is not None and (value <= lo if key in _POSITIVE else value < lo):
        rel = ">" if key in _POSITIVE else ">="
        raise ScenarioError(f"{key}: must be {rel} {lo:g}, got {value!r}")
    if hi is not None and value > hi:
        raise ScenarioError(f"{key}: must be <= {hi:g}, got {value!r}")


def _check_finite_list(key: str, value: list[Any], depth: int = 0) -> None:
    """Numbers inside a list value are finite; nesting is bounded (a list of lists at most)."""
    if depth > 2:
        raise ScenarioError(f"{key}: nested too deeply")
    for x in value:
        if isinstance(x, float) and not math.isfinite(x):
            raise ScenarioError(f"{key}: non-finite number {x!r}")
        if isinstance(x, list):
            _check_finite_list(key, x, depth + 1)
        elif isinstance(x, dict):
            raise ScenarioError(f"{key}: expected a list of values, got a table")


def _add_layout_and_law_element_keys() -> None:
    """The keys that are not SpacecraftParams fields: the wing layout by name
    and the orbit law's element source (both checked against their one list of names)."""
    from fsw.control.orbit_law import LAW_ELEMENTS
    from vleo_hil.harness import WING_LAYOUTS

    DEFAULTS["spacecraft"]["layout"] = ""
    _CHOICES["spacecraft.layout"] = ("", *WING_LAYOUTS)
    DEFAULTS["control"]["law_elements"] = LAW_ELEMENTS[0]
    _CHOICES["control.law_elements"] = tuple(LAW_ELEMENTS)


_add_layout_and_law_element_keys()


def layout_of(cfg: dict[str, Any]) -> str:
    """The wing layout a campaign-level run flies (the default layout if unset)."""
    from vleo_hil.harness import DEFAULT_WING_LAYOUT

    return str(cfg["spacecraft"].get("layout") or DEFAULT_WING_LAYOUT)


def _check_value(key: str, default: Any, value: Any) -> Any:
    """``value`` coerced to the type of ``default`` (finite, in :data:`_RANGES`) or
    ScenarioError naming ``key``."""
    out = _check_type(key, default, value)
    if isinstance(out, float) and not math.isfinite(out):
        raise ScenarioError(f"{key}: expected a finite number, got {value!r}")
    if isinstance(out, (int, float)) and not isinstance(out, bool):
        _check_range(key, out)
    if isinstance(out, list):
        _check_finite_list(key, out)
    return out


def _check_type(key: str, default: Any, value: Any) -> Any:
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ScenarioError(f"{key}: expected true/false, got {value!r}")
        return value
    if isinstance(default, int) and not isinstance(default, bool):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{key}: expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{key}: expected a number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ScenarioError(f"{key}: expected a string, got {value!r}")
        if key in _CHOICES and value not in _CHOICES[key]:
            raise ScenarioError(f"{key}: must be one of {_CHOICES[key]}, got {value!r}")
        return value
    if isinstance(default, list):
        if not isinstance(value, list):
            raise ScenarioError(f"{key}: expected a list, got {value!r}")
        return value
    raise ScenarioError(f"{key}: unsupported default type")  # pragma: no cover


def _merge(base: dict[str, Any], over: dict[str, Any], origin: str) -> None:
    for section, table in over.items():
        if section not in DEFAULTS:
            raise ScenarioError(f"{section}: unknown section in {origin} "
                                f"(known: {', '.join(DEFAULTS)})")
        if not isinstance(table, dict):
            raise ScenarioError(f"{section}: expected a table in {origin}")
        for key, value in table.items():
            set_value(base, f"{section}.{key}", value)


def set_value(cfg: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``section.key`` in ``cfg`` (validated against :data:`DEFAULTS`)."""
    parts = dotted.split(".")
    if len(parts) != 2:
        raise ScenarioError(f"{dotted}: expected section.key (e.g. spacecraft.eta_c)")
    section, key = parts
    if section not in DEFAULTS:
        raise ScenarioError(f"{dotted}: unknown section {section!r} "
                            f"(known: {', '.join(DEFAULTS)})")
    if key not in DEFAULTS[section]:
        raise ScenarioError(f"{dotted}: unknown key {key!r} in [{section}]")
    cfg[section][key] = _check_value(dotted, DEFAULTS[section][key], value)


def parse_override(text: str) -> tuple[str, Any]:
    """``key=value`` with a TOML value (bare words are strings): ``('a.b', value)``."""
    if "=" not in text:
        raise ScenarioError(f"{text!r}: an override is key=value (e.g. spacecraft.eta_c=0.3)")
    key, raw = text.split("=", 1)
    key = key.strip()
    raw = raw.strip()
    try:
        value = loads_toml(f"v = {raw}", max_depth=4)["v"]
    except NestingError:
        raise ScenarioError(f"{key}: value nested too deeply") from None
    except tomllib.TOMLDecodeError:
        value = raw  # bare string, e.g. campaign.method=cowell
    return key, value


def scenario_path(scenario_id: str) -> Path:
    """Packaged TOML file of a scenario id (S1..S5)."""
    sid = scenario_id.upper()
    if sid not in SCENARIO_IDS:
        raise ScenarioError(f"scenario: unknown id {scenario_id!r} (known: {SCENARIO_IDS})")
    return Path(str(resources.files("testbed.scenarios") / "data" / f"{sid}.toml"))


def load_scenario(source: str | Path, overrides: dict[str, Any] | None = None
                  ) -> dict[str, Any]:
    """Defaults + scenario file (id S1..S5 or a path) + dotted overrides, validated."""
    src = str(source)
    path = scenario_path(src) if src.upper() in SCENARIO_IDS else Path(src)
    try:
        doc = loads_toml(path.read_bytes().decode("utf-8"))
    except NestingError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    except FileNotFoundError:
        raise ScenarioError(f"{path}: scenario file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: invalid TOML ({exc})") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not a UTF-8 text file (byte {exc.start})") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}") from None
    cfg: dict[str, Any] = copy.deepcopy(DEFAULTS)
    faults = doc.pop("faults", [])
    _merge(cfg, doc, str(path))
    cfg["faults"] = check_faults(faults, str(path))
    for key, value in (overrides or {}).items():
        set_value(cfg, key, value)
    validate(cfg)
    return cfg


def check_faults(items: Any, origin: str) -> list[dict[str, Any]]:
    """The ``[[faults]]`` array, validated now so that a bad entry fails before a run."""
    from sim_server.faults import FaultError, FaultSchedule

    try:
        FaultSchedule.from_table(items)
    except FaultError as exc:
        raise ScenarioError(f"{origin}: {exc}") from None
    return [dict(t) for t in items]


def fault_schedule(cfg: dict[str, Any]) -> Any:
    """The scenario's :class:`sim_server.faults.FaultSchedule` (empty without faults)."""
    from sim_server.faults import FaultSchedule

    return FaultSchedule.from_table(cfg.get("faults", []))


#: Monte-Carlo dispersions drawn from ``scenario.seed`` (names of ``scenario.disperse``).
DISPERSIONS = ("seed", "noise", "cog", "eta", "sw")


def apply_dispersion(cfg: dict[str, Any]) -> dict[str, Any]:
    """Overrides drawn from ``scenario.seed`` for the names in ``scenario.disperse``.

    * ``seed``: only the random seed of the sensor noise (nothing to draw);
    * ``noise``: sensors.noise_scale ~ U(0.5, 1.5);
    * ``cog``: spacecraft.dr_cog_B_m = [0, U(0, 0.03), 0] m (docs/model.md section 1);
    * ``eta``: spacecraft.eta_c ~ U(0.2, 0.4), eta_T ~ U(0.1, 0.5) (docs/model.md section 6);
    * ``sw``: environment.f107_scale ~ N(1, 0.1) (clipped to [0.7, 1.3]) and
      ap_scale ~ logN(0, 0.3).

    The draws depend only on the seed, so ``scenario run ID --seed N --set
    scenario.disperse=...`` re-runs one Monte-Carlo case alone. Applied in place (and
    returned as a dict of the values set).
    """
    import numpy as np

    names = [x.strip() for x in str(cfg["scenario"]["disperse"]).split(",") if x.strip()]
    for n in names:
        if n not in DISPERSIONS:
            raise ScenarioError(f"scenario.disperse: unknown dispersion {n!r} "
                                f"(known: {', '.join(DISPERSIONS)})")
    rng = np.random.default_rng([int(cfg["scenario"]["seed"]), 8])
    draws = {"noise": rng.uniform(0.5, 1.5), "cog": rng.uniform(0.0, 0.03),
             "eta_c": rng.uniform(0.2, 0.4), "eta_T": rng.uniform(0.1, 0.5),
             "f107": float(np.clip(rng.normal(1.0, 0.1), 0.7, 1.3)),
             "ap": float(rng.lognormal(0.0, 0.3))}
    applied: dict[str, Any] = {}
    if "noise" in names:
        applied["sensors.noise_scale"] = float(draws["noise"])
    if "cog" in names:
        applied["spacecraft.dr_cog_B_m"] = [0.0, float(draws["cog"]), 0.0]
    if "eta" in names:
        applied["spacecraft.eta_c"] = float(draws["eta_c"])
        applied["spacecraft.eta_T"] = float(draws["eta_T"])
    if "sw" in names:
        applied["environment.f107_scale"] = draws["f107"]
        applied["environment.ap_scale"] = draws["ap"]
    for k, v in applied.items():
        set_value(cfg, k, v)
    validate(cfg)
    return applied


def epoch_of(cfg: dict[str, Any]) -> datetime:
    """The run epoch (UTC) of a configuration."""
    try:
        return parse_utc(cfg["orbit"]["epoch_utc"], naive_is_utc=True)
    except ValueError as exc:
        raise ScenarioError(f"orbit.epoch_utc: {exc}") from None


def spacecraft_of(cfg: dict[str, Any]) -> SpacecraftParams:
    """SpacecraftParams of the configuration (errors name the key)."""
    try:
        return SpacecraftParams.from_mapping(
            {k: v for k, v in cfg["spacecraft"].items() if k != "layout"})
    except ParamsError as exc:
        raise ScenarioError(f"spacecraft.{exc}") from None


def validate(cfg: dict[str, Any]) -> None:
    """Cross-field checks; each error names the key."""
    s = cfg["scenario"]
    if not s["duration_s"] > 0:
        raise ScenarioError(f"scenario.duration_s: must be > 0, got {s['duration_s']}")
    if not s["output_dt_s"] > 0:
        raise ScenarioError(f"scenario.output_dt_s: must be > 0, got {s['output_dt_s']}")
    o = cfg["orbit"]
    if not o["a_m"] > WGS84_A_m + 100e3:
        raise ScenarioError(f"orbit.a_m: must be above 100 km altitude, got {o['a_m']}")
    if not 0.0 <= o["e"] < 0.05:
        raise ScenarioError(f"orbit.e: near-circular orbits only (0 <= e < 0.05), got {o['e']}")
    epoch_of(cfg)
    spacecraft_of(cfg)
    for k in ("f107_scale", "ap_scale"):
        if not cfg["environment"][k] > 0:
            raise ScenarioError(f"environment.{k}: must be > 0")
    if not cfg["control"]["k_MT_per_s"] > 0:
        raise ScenarioError("control.k_MT_per_s: must be > 0")
    if cfg["sensors"]["noise_scale"] < 0:
        raise ScenarioError("sensors.noise_scale: must be >= 0")
    c = cfg["campaign"]
    if not 4 <= c["samples_per_orbit"] <= 360:
        raise ScenarioError("campaign.samples_per_orbit: must lie in [4, 360]")
    if not 0 < c["cowell_dt_s"] <= 60:
        raise ScenarioError("campaign.cowell_dt_s: must lie in (0, 60] s")
    for k in ("alt_km", "cog_y_m", "eta_prod", "eta_c", "r_itk", "impulse_alt_km"):
        v = cfg["sweep"][k]
        if not v or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise ScenarioError(f"sweep.{k}: expected a non-empty list of numbers")
