"""A scenario resolved once: :class:`ScenarioSetup`.

``resolve_scenario(ID|FILE, ["section.key=value", ...])`` reads the scenario file,
applies its ``--set`` overrides and checks every key (:mod:`.config`); the result is one
frozen object that carries the resolved configuration and, computed from it once, what
each consumer needs: the spacecraft parameters, epoch, seed, wing layout, fault
schedule, initial state, environment settings, orbit law (57) and the FSW's on-board
configuration. The campaign (:func:`.runner.run_scenario`), the detail window
(:func:`.detail.run_detail`) and the HIL level (:func:`.hil.run_hil_scenario`) take it;
``vleo-hil up --scenario`` resolves it once in the supervisor and hands the processes
the resolved values as files, so no process parses the scenario again:

* ``<run dir>/scenario_resolved.toml``: every key explicit (:meth:`ScenarioSetup.to_toml`;
  resolving that file gives the same set-up);
* ``<run dir>/sim_setup.toml``: the simulator's spacecraft, initial state, epoch, seed,
  layout, environment, noise and faults (:meth:`ScenarioSetup.sim_setup_toml`, read by
  ``sim --setup`` through :func:`load_sim_setup`);
* ``<run dir>/fsw_config.toml``: what an operator loads into the OBC
  (:meth:`ScenarioSetup.fsw_config_toml`, read by ``fsw --config``).

Bad values raise :class:`.config.ScenarioError` naming the key.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import tomli_w

from vleo_hil.clock import parse_utc
from vleo_hil.devices import GST600_DIPOLE_MAX_Am2

from .config import (
    DEFAULTS,
    ScenarioError,
    check_faults,
    epoch_of,
    layout_of,
    load_scenario,
    parse_override,
    set_value,
    spacecraft_of,
    validate,
)

if TYPE_CHECKING:
    from fsw.control.orbit_law import OrbitLawParams
    from sim_server.faults import FaultSchedule
    from sim_server.params import SpacecraftParams
    from sim_server.server import SimSetup
    from vleo_hil.harness import Harness

Overrides = Sequence[str] | Mapping[str, object]

#: file names of the resolved set-up in a run directory
RESOLVED_NAME = "scenario_resolved.toml"
SIM_SETUP_NAME = "sim_setup.toml"
FSW_CONFIG_NAME = "fsw_config.toml"


def _override_map(overrides: Overrides) -> dict[str, object]:
    if isinstance(overrides, Mapping):
        return dict(overrides)
    if isinstance(overrides, str):
        raise ScenarioError(f"{overrides!r}: overrides are a list of key=value strings")
    return dict(parse_override(t) for t in overrides)


def _frozen_json(cfg: Mapping[str, object]) -> str:
    try:
        return json.dumps(cfg, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"scenario: a value TOML/JSON cannot hold ({exc})") from None


def resolve_scenario(source: str | Path, overrides: Overrides = ()) -> ScenarioSetup:
    """Defaults + scenario file (id S1..S5 or a path) + ``overrides`` (``key=value``
    strings as given to ``--set``, or a mapping of dotted keys), validated, resolved."""
    cfg = load_scenario(source, _override_map(overrides))
    return ScenarioSetup(_frozen_json(cfg), source=str(source))


@dataclass(frozen=True)
class ScenarioSetup:
    """One resolved scenario (frozen). Build it with :func:`resolve_scenario`,
    :meth:`from_config` or :meth:`with_overrides`; two set-ups are equal when their
    resolved configurations are."""

    #: the resolved configuration as JSON (immutable; :meth:`config` gives a copy)
    resolved_json: str
    #: what it was resolved from (an id, a path or ``<config>``), for messages
    source: str = field(default="<config>", compare=False)

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_config(cls, cfg: Mapping[str, object], source: str = "<config>"
                    ) -> ScenarioSetup:
        """From a configuration dict (e.g. one :func:`.config.load_scenario` returned),
        checked again key by key: a hand-edited dict fails as a file would."""
        base: dict[str, Any] = copy.deepcopy(DEFAULTS)
        for section, table in cfg.items():
            if section == "faults":
                continue
            if not isinstance(table, Mapping):
                raise ScenarioError(f"{section}: expected a table")
            for key, value in table.items():
                set_value(base, f"{section}.{key}", value)
        base["faults"] = check_faults(cfg.get("faults", []), source)
        validate(base)
        return cls(_frozen_json(base), source=source)

    def with_overrides(self, overrides: Overrides) -> ScenarioSetup:
        """A new set-up with some dotted keys changed (each checked as ``--set`` is)."""
        cfg = self.config()
        for key, value in _override_map(overrides).items():
            set_value(cfg, key, value)
        validate(cfg)
        return ScenarioSetup(_frozen_json(cfg), source=self.source)

    def config(self) -> dict[str, Any]:
        """The resolved configuration as a fresh nested dict (changing it changes no
        set-up)."""
        out: dict[str, Any] = json.loads(self.resolved_json)
        return out

    @cached_property
    def _cfg(self) -> dict[str, Any]:
        # the private read-only copy the properties below derive from
        return self.config()

    def get(self, dotted: str) -> Any:
        """One value by ``section.key`` (a copy for lists)."""
        section, _, key = dotted.partition(".")
        try:
            return copy.deepcopy(self._cfg[section][key])
        except KeyError:
            raise ScenarioError(f"{dotted}: no such key") from None

    # ----------------------------------------------------------------- resolved facts
    @property
    def scenario_id(self) -> str:
        return str(self._cfg["scenario"]["id"])

    @property
    def kind(self) -> str:
        return str(self._cfg["scenario"]["kind"])

    @property
    def fidelity(self) -> str:
        return str(self._cfg["scenario"]["fidelity"])

    @property
    def seed(self) -> int:
        return int(self._cfg["scenario"]["seed"])

    @property
    def duration_s(self) -> float:
        return float(self._cfg["scenario"]["duration_s"])

    @cached_property
    def epoch_utc(self) -> datetime:
        return epoch_of(self._cfg)

    @property
    def epoch_text(self) -> str:
        """The epoch as ISO 8601 UTC with ``Z`` (what the command lines carry)."""
        return self.epoch_utc.isoformat().replace("+00:00", "Z")

    @cached_property
    def params(self) -> SpacecraftParams:
        return spacecraft_of(self._cfg)

    @property
    def layout(self) -> str:
        """The wing layout the scenario names ("": none, the harness's at the HIL level)."""
        return str(self._cfg["spacecraft"].get("layout") or "")

    @property
    def campaign_layout(self) -> str:
        """The layout a campaign-level run flies (the default layout if unnamed)."""
        return layout_of(self._cfg)

    @property
    def faults_table(self) -> list[dict[str, object]]:
        return copy.deepcopy(list(self._cfg["faults"]))

    @cached_property
    def faults(self) -> FaultSchedule:
        from .config import fault_schedule

        return fault_schedule(self._cfg)  # type checked at resolution

    @cached_property
    def initial_rv(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Initial ECI position [m] and velocity [m/s] of ``[orbit]``."""
        from .derive import initial_rv

        r, v = initial_rv(self._cfg)
        return tuple(float(x) for x in r), tuple(float(x) for x in v)

    @cached_property
    def x0(self) -> tuple[float, ...]:
        """Initial 17-element truth state (attitude ``orbit.attitude0``, wheels at rest)."""
        from .attitude_sim import initial_state

        r, v = self.initial_rv
        return tuple(float(x) for x in initial_state(np.array(r), np.array(v),
                                                      self._cfg["orbit"]["attitude0"]))

    @cached_property
    def a_mean0_m(self) -> float:
        """First-order J2 mean semi-major axis of the initial state [m]."""
        from .cowell import mean_elements

        r, v = self.initial_rv
        return float(mean_elements(np.array(r), np.array(v), self.params.mu_m3ps2)[0])

    @property
    def env_settings(self) -> dict[str, Any]:
        """Truth environment settings (EnvironmentConfig fields, without ``corotating``)."""
        from .derive import env_settings

        env = env_settings(self._cfg)
        env.pop("corotating")
        return env

    @property
    def corotating(self) -> bool:
        return bool(self._cfg["environment"]["corotating"])

    @property
    def noise_scale(self) -> float:
        return float(self._cfg["sensors"]["noise_scale"])

    @property
    def space_weather_scale(self) -> tuple[float, float]:
        e = self._cfg["environment"]
        return float(e["f107_scale"]), float(e["ap_scale"])

    @cached_property
    def orbit_law(self) -> OrbitLawParams:
        from .derive import orbit_law_params

        return orbit_law_params(self._cfg)

    @property
    def a_target_m(self) -> float:
        """The orbit law's target at the HIL level: the mean a of x0 plus the offset."""
        return self.a_mean0_m + float(self._cfg["control"]["delta_a_target_m"])

    @cached_property
    def gnc_overrides(self) -> dict[str, Any]:
        """The FSW's GncConfig keyword arguments of this scenario (targets, law, gains,
        reference, unloading gain, dipole limit): what the FSW config file carries."""
        from fsw.control import PRESETS

        c = self._cfg["control"]
        return {"a_target_m": self.a_target_m, "e_target": float(c["e_target"]),
                "thruster_enabled": bool(c["thruster_enable"]),
                "gains": PRESETS[c["attitude_preset"]], "orbit_law": self.orbit_law,
                "reference": str(c["reference"]), "k_MT_per_s": float(c["k_MT_per_s"]),
                # the harness's magnetorquer is a GST-600: its limit binds
                "dipole_max_Am2": min(float(self.params.dipole_max_Am2),
                                      GST600_DIPOLE_MAX_Am2)}

    # ----------------------------------------------------------------- consumers
    def harness_for(self, harness: Harness) -> Harness:
        """The harness a run of this scenario uses: its epoch and seed, and its wing
        layout if it names one (else the harness's own ``[spacecraft] layout``)."""
        h = harness.with_overrides(epoch_utc=self.epoch_utc, seed=self.seed)
        return h.with_overrides(layout=self.layout) if self.layout else h

    def sim_setup(self) -> SimSetup:
        """The simulator's :class:`sim_server.server.SimSetup` of this scenario."""
        from sim_server.server import SimSetup

        return SimSetup(x0=np.array(self.x0), epoch_utc=self.epoch_utc,
                        env_settings=self.env_settings, corotating=self.corotating,
                        space_weather_scale=self.space_weather_scale,
                        noise_scale=self.noise_scale, faults=self.faults)

    def sim_scenario(self) -> SimScenario:
        """What the simulator flies (the same as :func:`load_sim_setup` of
        :meth:`sim_setup_toml`)."""
        return SimScenario(self.params, self.sim_setup(), self.epoch_utc, self.seed,
                           self.layout, self.duration_s)

    def to_toml(self) -> str:
        """The resolved configuration as a scenario file (every key explicit)."""
        return (f"# resolved scenario {self.scenario_id} (every key explicit)\n"
                + dumps_toml(self._cfg))

    def fsw_config_toml(self) -> str:
        """The flight software's on-board configuration (``fsw --config``): epoch, the
        orbit-control targets and law (57), thruster enable, gain preset by name,
        reference, unloading gain and dipole limit. Nothing in it is truth."""
        g = self.gnc_overrides
        doc = {
            "epoch_utc": self.epoch_text,
            "gnc": {
                "a_target_m": float(g["a_target_m"]),
                "e_target": float(g["e_target"]),
                "thruster_enabled": bool(g["thruster_enabled"]),
                "gains": str(self._cfg["control"]["attitude_preset"]),
                "reference": str(g["reference"]),
                "k_MT_per_s": float(g["k_MT_per_s"]),
                "dipole_max_Am2": float(g["dipole_max_Am2"]),
                "orbit_law": dataclasses.asdict(g["orbit_law"]),
            },
        }
        return (f"# FSW configuration written by vleo-hil up for scenario "
                f"{self.scenario_id} (fsw --config)\n" + dumps_toml(doc))

    def sim_setup_toml(self) -> str:
        """What the simulator process flies (``sim --setup``, :func:`load_sim_setup`)."""
        p = self.params
        doc: dict[str, Any] = {
            "scenario": self.scenario_id, "epoch_utc": self.epoch_text, "seed": self.seed,
            "duration_s": self.duration_s, "layout": self.layout, "x0": list(self.x0),
            "corotating": self.corotating, "noise_scale": self.noise_scale,
            "space_weather_scale": list(self.space_weather_scale),
            "environment": self.env_settings,
            "spacecraft": {f.name: getattr(p, f.name) for f in dataclasses.fields(p)},
        }
        if self.faults_table:
            doc["faults"] = self.faults_table
        return (f"# simulator set-up of scenario {self.scenario_id} (resolved once by "
                "vleo-hil up; sim --setup)\n" + dumps_toml(doc))

    def write(self, run_dir: Path) -> dict[str, Path]:
        """The three resolved files into ``run_dir``; returns their paths by name."""
        run_dir.mkdir(parents=True, exist_ok=True)
        out = {}
        for name, text in ((RESOLVED_NAME, self.to_toml()),
                           (SIM_SETUP_NAME, self.sim_setup_toml()),
                           (FSW_CONFIG_NAME, self.fsw_config_toml())):
            (run_dir / name).write_text(text, encoding="utf-8")
            out[name] = run_dir / name
        return out


#: what the runners accept: a resolved set-up, or a configuration dict to resolve
Scenario = ScenarioSetup | Mapping[str, object]


def as_setup(scenario: Scenario) -> ScenarioSetup:
    """``scenario`` itself if resolved, else :meth:`ScenarioSetup.from_config` of it."""
    if isinstance(scenario, ScenarioSetup):
        return scenario
    return ScenarioSetup.from_config(scenario)


# ----------------------------------------------------------------------- the sim's file
@dataclass(frozen=True)
class SimScenario:
    """What ``sim --setup FILE`` flies: the spacecraft, the set-up, and the run's epoch,
    seed, wing layout ("": the harness's) and duration."""

    params: SpacecraftParams
    setup: SimSetup
    epoch_utc: datetime
    seed: int
    layout: str
    duration_s: float

    def harness_for(self, harness: Harness) -> Harness:
        h = harness.with_overrides(epoch_utc=self.epoch_utc, seed=self.seed)
        return h.with_overrides(layout=self.layout) if self.layout else h


_SIM_KEYS = {"scenario", "epoch_utc", "seed", "duration_s", "layout", "x0", "corotating",
             "noise_scale", "space_weather_scale", "environment", "spacecraft", "faults"}


def load_sim_setup(path: str | Path) -> SimScenario:
    """Read a :meth:`ScenarioSetup.sim_setup_toml` file; ScenarioError naming the key."""
    from sim_server.faults import FaultError, FaultSchedule
    from sim_server.params import ParamsError, SpacecraftParams
    from sim_server.server import SimSetup
    from vleo_hil.harness import WING_LAYOUTS

    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{p}: not a set-up file ({exc})") from None
    unknown = set(doc) - _SIM_KEYS
    missing = _SIM_KEYS - {"faults"} - set(doc)
    if unknown or missing:
        raise ScenarioError(f"{p}: {sorted(unknown)[0] if unknown else sorted(missing)[0]}: "
                            f"{'unknown' if unknown else 'missing'} key")

    def num(key: str) -> float:
        v = doc[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ScenarioError(f"{p}: {key}: expected a finite number, got {v!r}")
        return float(v)

    try:
        epoch = parse_utc(doc["epoch_utc"])
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{p}: epoch_utc: {exc}") from None
    seed = doc["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ScenarioError(f"{p}: seed: expected an integer in [0, 2**63), got {seed!r}")
    layout = doc["layout"]
    if layout not in ("", *WING_LAYOUTS):
        raise ScenarioError(f"{p}: layout: one of {WING_LAYOUTS} or empty, got {layout!r}")
    if not isinstance(doc["spacecraft"], dict) or not isinstance(doc["environment"], dict):
        raise ScenarioError(f"{p}: spacecraft/environment: expected tables")
    if not isinstance(doc["corotating"], bool):
        raise ScenarioError(f"{p}: corotating: expected true/false")
    sw = doc["space_weather_scale"]
    if not isinstance(sw, list) or len(sw) != 2:
        raise ScenarioError(f"{p}: space_weather_scale: expected [F10.7, Ap] factors")
    try:
        params = SpacecraftParams.from_mapping(doc["spacecraft"])
    except ParamsError as exc:
        raise ScenarioError(f"{p}: spacecraft.{exc}") from None
    try:
        faults = FaultSchedule.from_table(doc.get("faults", []))
    except FaultError as exc:
        raise ScenarioError(f"{p}: {exc}") from None
    try:
        setup = SimSetup(x0=np.asarray(doc["x0"], dtype=float), epoch_utc=epoch,
                         env_settings=dict(doc["environment"]),
                         corotating=doc["corotating"],
                         space_weather_scale=(sw[0], sw[1]),
                         noise_scale=num("noise_scale"), faults=faults)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{p}: {exc}") from None
    duration = num("duration_s")
    if not duration > 0:
        raise ScenarioError(f"{p}: duration_s: must be > 0, got {duration}")
    return SimScenario(params, setup, epoch, seed, layout, duration)


# ----------------------------------------------------------------------- TOML writing
def _toml_ready(v: object, where: str) -> object:
    """``v`` as the plain types TOML has (tuples become arrays), or a clear error: no
    non-finite number and nothing TOML cannot say reaches a file a process reads."""
    if isinstance(v, bool | str):
        return v
    if isinstance(v, int | float):
        if not math.isfinite(float(v)):
            raise ScenarioError(f"{where}: not a finite number: {v!r}")
        return v
    if isinstance(v, list | tuple):
        return [_toml_ready(x, f"{where}[{i}]") for i, x in enumerate(v)]
    if isinstance(v, dict):
        return {str(k): _toml_ready(x, f"{where}.{k}") for k, x in v.items()}
    raise ScenarioError(f"{where}: cannot write {type(v).__name__} to TOML")


def dumps_toml(doc: Mapping[str, object]) -> str:
    """A TOML document (tomli-w) from plain values, checked by :func:`_toml_ready`."""
    ready = _toml_ready(dict(doc), "toml")
    assert isinstance(ready, dict)
    return tomli_w.dumps(ready)
