"""On-board storage of the flight software: its configuration file and its persisted state.

Two files, both owned by the OBC (see docs/fsw.md, "On-board configuration" and
"Persisted state"):

* **configuration** (read only, ``vleo-hil fsw --config FILE``, TOML): GNC settings applied
  over :meth:`fsw.gnc.GncConfig.from_harness` and an optional run epoch.
  :func:`load_config` returns an :class:`FswConfigFile`; every error is a
  :class:`ConfigError` naming the file and the key
  (``fsw.toml: gnc.a_target_m: expected a number, got 'x'``).
* **store** (read/write, ``vleo-hil fsw --store DIR``): the orbit controller's state that
  must survive a restart (integral of (57), ground-set targets, thruster enable, manual
  voltage) and counters. :class:`Store` writes it atomically (temporary file, fsync,
  ``os.replace``, fsync of the directory) with a format version and a CRC-32 of the
  payload; a missing or corrupt file gives a message and the defaults, never an exception.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tomllib
import typing
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fsw import modes
from fsw.control import PRESETS
from fsw.control.attitude import AttitudeGains
from fsw.control.orbit_law import OrbitLawParams, OrbitLawState
from fsw.gnc import (
    A_TARGET_MAX_M,
    A_TARGET_MIN_M,
    E_TARGET_MAX,
    GncConfig,
    GncState,
    nav_defaults,
)
from fsw.nav import NavParams
from vleo_hil.clock import parse_utc
from vleo_hil.messages import Mode
from vleo_hil.textload import NestingError, loads_json, loads_toml

if TYPE_CHECKING:
    from vleo_hil.harness import Harness


class ConfigError(ValueError):
    """A bad on-board configuration file (the message names the file and the key)."""


# --------------------------------------------------------------------------- config file

#: GncConfig fields that come from the harness (mountings, rates, watchdogs, epoch).
HARNESS_FIELDS = frozenset({"epoch_utc", "dt_s", "star_ids", "sun_q_B2S", "mag_q_B2S",
                            "wheel_ids", "timeouts_ns"})
#: NavParams fields that come from the harness.
_NAV_HARNESS_FIELDS = frozenset({"dt_s", "q_B2S_st"})
#: nested settings given as a TOML table of the dataclass's fields.
_NESTED: dict[str, type] = {"orbit_law": OrbitLawParams, "limits": modes.ModeLimits,
                            "nav": NavParams}
_TOP_KEYS = ("epoch_utc", "gnc", "store")
_STORE_KEYS = ("period_s",)


@dataclass(frozen=True, slots=True)
class FswConfigFile:
    """A parsed configuration file.

    :param gnc_overrides: keyword arguments for :meth:`GncConfig.from_harness` (values of
        the field types: floats, ints, bools, strings, :class:`OrbitLawParams`,
        :class:`fsw.modes.ModeLimits`, :class:`NavParams`, :class:`AttitudeGains`).
    :param epoch_utc: run epoch replacing the harness's ``run.epoch_utc`` (aware, UTC).
    :param store_period_s: flight time between two writes of the store [s] (None: default).
    """

    gnc_overrides: Mapping[str, object] = field(default_factory=dict)
    epoch_utc: datetime | None = None
    store_period_s: float | None = None
    path: Path | None = None


def _kind(tp: object) -> str:
    if tp is bool:
        return "bool"
    if tp is int:
        return "int"
    if tp is float:
        return "float"
    if tp is str:
        return "str"
    args = typing.get_args(tp)
    if typing.get_origin(tp) is typing.Union or type(tp).__name__ == "UnionType":
        non_none = [a for a in args if a is not type(None)]
        if len(non_none) == 1:
            return _kind(non_none[0]) + "?"
    if typing.get_origin(tp) is tuple:
        if len(args) == 2 and args[1] is Ellipsis and args[0] is float:
            return "floats"
        if args and all(a is float for a in args):
            return f"floats{len(args)}"
    return "other"


def _value(where: str, kind: str, v: object) -> object:
    """``v`` checked against a field kind (see :func:`_kind`); ConfigError names ``where``."""
    optional = kind.endswith("?")
    kind = kind.rstrip("?")
    if optional and isinstance(v, str) and v.lower() == "none":
        return None
    if kind == "bool":
        if not isinstance(v, bool):
            raise ConfigError(f"{where}: expected true or false, got {v!r}")
        return v
    if kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{where}: expected an integer, got {v!r}")
        return v
    if kind == "float":
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {v!r}")
        if not math.isfinite(v):
            raise ConfigError(f"{where}: expected a finite number, got {v!r}")
        return float(v)
    if kind == "str":
        if not isinstance(v, str):
            raise ConfigError(f"{where}: expected a string, got {v!r}")
        return v
    if kind.startswith("floats"):
        n = int(kind[6:]) if kind[6:] else None
        if not isinstance(v, list) or (n is not None and len(v) != n):
            raise ConfigError(f"{where}: expected a list of {n or 'some'} numbers, got {v!r}")
        return tuple(_value(f"{where}[{i}]", "float", x) for i, x in enumerate(v))
    raise ConfigError(f"{where}: cannot be set in the configuration file")


def _dataclass_from_table(where: str, cls: type, table: object,
                          refused: frozenset[str] = frozenset(),
                          base: object | None = None) -> object:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table of {cls.__name__} fields, got {table!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kw: dict[str, object] = {}
    for k, v in table.items():
        if k not in names:
            raise ConfigError(f"{where}.{k}: unknown key (known: {', '.join(sorted(names))})")
        if k in refused:
            raise ConfigError(f"{where}.{k}: set by the harness, not by the configuration file")
        kw[k] = _value(f"{where}.{k}", _kind(hints[k]), v)
    try:
        return dataclasses.replace(base, **kw) if base is not None else cls(**kw)  # type: ignore[type-var]
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _gains(where: str, v: object) -> AttitudeGains:
    if isinstance(v, str):
        if v not in PRESETS:
            raise ConfigError(f"{where}: unknown gain preset {v!r} "
                              f"(presets: {', '.join(sorted(PRESETS))})")
        return PRESETS[v]
    if isinstance(v, dict):
        table = {"name": "config", **v}
        return typing.cast(AttitudeGains, _dataclass_from_table(where, AttitudeGains, table))
    raise ConfigError(f"{where}: expected a preset name ({', '.join(sorted(PRESETS))}) or a "
                      f"table with kp_Nm and kd_Nms, got {v!r}")


def parse_epoch(where: str, v: object) -> datetime:
    """An ISO 8601 date-time with a zone (string or TOML offset date-time) as aware UTC."""
    if not isinstance(v, (str, datetime)):
        raise ConfigError(f"{where}: expected an ISO 8601 date-time, got {v!r}")
    try:
        return parse_utc(v)
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def parse_config(data: Mapping[str, object], name: str = "fsw.toml") -> FswConfigFile:
    """Check a parsed configuration (a TOML document as a dict) and convert its values."""
    for k in data:
        if k not in _TOP_KEYS:
            raise ConfigError(f"{name}: {k}: unknown key (known: {', '.join(_TOP_KEYS)})")
    epoch = parse_epoch(f"{name}: epoch_utc", data["epoch_utc"]) if "epoch_utc" in data \
        else None
    period = None
    store = data.get("store", {})
    if not isinstance(store, dict):
        raise ConfigError(f"{name}: store: expected a table, got {store!r}")
    for k in store:
        if k not in _STORE_KEYS:
            raise ConfigError(f"{name}: store.{k}: unknown key (known: "
                              f"{', '.join(_STORE_KEYS)})")
    if "period_s" in store:
        period = typing.cast(float, _value(f"{name}: store.period_s", "float",
                                           store["period_s"]))
        if period <= 0:
            raise ConfigError(f"{name}: store.period_s: must be positive, got {period!r}")
    gnc = data.get("gnc", {})
    if not isinstance(gnc, dict):
        raise ConfigError(f"{name}: gnc: expected a table, got {gnc!r}")
    hints = typing.get_type_hints(GncConfig)
    names = {f.name for f in dataclasses.fields(GncConfig)}
    defaults = GncConfig(epoch_utc=datetime(2000, 1, 1, tzinfo=UTC))
    out: dict[str, object] = {}
    for k, v in gnc.items():
        where = f"{name}: gnc.{k}"
        if k not in names:
            raise ConfigError(f"{where}: unknown key (GncConfig fields: "
                              f"{', '.join(sorted(names - HARNESS_FIELDS))})")
        if k in HARNESS_FIELDS:
            raise ConfigError(f"{where}: set by the harness, not by the configuration file")
        if k == "gains":
            out[k] = _gains(where, v)
        elif k in _NESTED:
            out[k] = _dataclass_from_table(
                where, _NESTED[k], v, _NAV_HARNESS_FIELDS if k == "nav" else frozenset(),
                # the FSW's filter defaults for the configured reference (not NavParams')
                base=nav_defaults(str(gnc.get("reference", "vnb"))) if k == "nav" else None)
        else:
            out[k] = _value(where, _kind(hints[k]), v)
    try:  # the cross-field checks of GncConfig (harness fields at their defaults)
        dataclasses.replace(defaults, **{k: v for k, v in out.items()  # type: ignore[arg-type]
                                         if k != "nav"})
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{name}: gnc: {exc}") from None
    return FswConfigFile(gnc_overrides=out, epoch_utc=epoch, store_period_s=period)


def load_config(path: str | Path) -> FswConfigFile:
    """Read and check an on-board configuration file (TOML)."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the configuration file: "
                          f"{exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    try:
        data = loads_toml(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    except NestingError as exc:
        raise ConfigError(f"{p}: {exc}") from None
    return dataclasses.replace(parse_config(data, str(p)), path=p)


def gnc_config(harness: Harness, cfg: FswConfigFile | Mapping[str, object] | None = None,
               name: str = "fsw.toml") -> GncConfig:
    """:meth:`GncConfig.from_harness` with the file's overrides (errors as ConfigError)."""
    overrides = dict(cfg.gnc_overrides if isinstance(cfg, FswConfigFile) else (cfg or {}))
    try:
        return GncConfig.from_harness(harness, **overrides)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{name}: gnc: {exc}") from None


# --------------------------------------------------------------------------- the store

STORE_FORMAT = "vleo-hil fsw store"
STORE_VERSION = 1
STORE_FILE = "orbit_state.json"
#: bound of the integral of (57) a store may hold: 1000 km of a error for a year
MAX_ORBIT_INTEGRAL_MS = 1e6 * 3.2e7


@dataclass(frozen=True, slots=True)
class PersistedState:
    """What survives a restart of the flight software.

    :param orbit_integral_ms: integral of the a error of (57) [m s].
    :param a_target_m: target a set by ground command [m] (None: the configuration's).
    :param e_target: target e set by ground command (None: the configuration's).
    :param thruster_enabled: thruster enable set by ground command (None: configuration).
    :param manual_voltage_V: manual voltage set-point by ground command [V] (None: law).
    :param t_ns: flight time of the save [ns] (for the log).
    :param mode: mode at the save (for the log).
    :param boots: starts of the FSW on this store (this one included, once loaded).
    :param transitions: mode transitions, summed over boots.
    :param nav_resets: navigation-filter resets, summed over boots.
    :param leader_losses: lockstep leader losses, summed over boots.
    :param saves: writes of the store, summed over boots.
    :param epoch_utc: the run epoch the state was flown with (ISO 8601; "" unknown): a
        store of another run epoch is not restored (its integral belongs to another
        mission phase).
    """

    orbit_integral_ms: float = 0.0
    a_target_m: float | None = None
    e_target: float | None = None
    thruster_enabled: bool | None = None
    manual_voltage_V: float | None = None
    t_ns: int = 0
    mode: str = "BOOT"
    boots: int = 0
    transitions: int = 0
    nav_resets: int = 0
    leader_losses: int = 0
    saves: int = 0
    epoch_utc: str = ""

    def __post_init__(self) -> None:
        for name in ("orbit_integral_ms", "a_target_m", "e_target", "manual_voltage_V"):
            v = getattr(self, name)
            if v is None and name != "orbit_integral_ms":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"PersistedState.{name}: a finite number, got {v!r}")
        # ranges: what the FSW itself could have saved (a valid CRC over absurd values
        # must not steer the orbit controller)
        if self.a_target_m is not None and not A_TARGET_MIN_M < self.a_target_m <= A_TARGET_MAX_M:
            raise ValueError(f"PersistedState.a_target_m: must lie in ({A_TARGET_MIN_M:g}, "
                             f"{A_TARGET_MAX_M:g}] m, got {self.a_target_m!r}")
        if self.e_target is not None and not 0.0 <= self.e_target < E_TARGET_MAX:
            raise ValueError(f"PersistedState.e_target: must lie in [0, {E_TARGET_MAX:g}), "
                             f"got {self.e_target!r}")
        if self.manual_voltage_V is not None and not self.manual_voltage_V >= 0.0:
            raise ValueError(f"PersistedState.manual_voltage_V: must be >= 0, got "
                             f"{self.manual_voltage_V!r}")
        if abs(self.orbit_integral_ms) > MAX_ORBIT_INTEGRAL_MS:
            raise ValueError(f"PersistedState.orbit_integral_ms: |value| above "
                             f"{MAX_ORBIT_INTEGRAL_MS:g} m s, got {self.orbit_integral_ms!r}")
        if self.thruster_enabled is not None and not isinstance(self.thruster_enabled, bool):
            raise ValueError(f"PersistedState.thruster_enabled: a bool or None, got "
                             f"{self.thruster_enabled!r}")
        for name in ("t_ns", "boots", "transitions", "nav_resets", "leader_losses", "saves"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"PersistedState.{name}: a non-negative integer, got {v!r}")
        if not isinstance(self.epoch_utc, str):
            raise ValueError(f"PersistedState.epoch_utc: a string, got {self.epoch_utc!r}")
        if self.mode not in Mode.__members__:
            raise ValueError(f"PersistedState.mode: one of {', '.join(Mode.__members__)}, "
                             f"got {self.mode!r}")

    @classmethod
    def from_gnc(cls, state: GncState, t_ns: int, previous: PersistedState | None = None,
                 leader_losses: int = 0, saves: int = 0,
                 epoch_utc: datetime | None = None) -> PersistedState:
        """The persisted part of a GNC state; counters added to those of earlier boots
        (``previous``: what this boot started from)."""
        prev = previous or cls()
        return cls(orbit_integral_ms=float(state.orbit.integral_ms),
                   a_target_m=state.a_target_m, e_target=state.e_target,
                   thruster_enabled=state.thruster_enabled,
                   manual_voltage_V=state.manual_voltage_V, t_ns=max(int(t_ns), 0),
                   mode=state.mode.mode.name, boots=prev.boots,
                   transitions=prev.transitions + state.transitions,
                   nav_resets=prev.nav_resets + state.resets,
                   leader_losses=prev.leader_losses + leader_losses,
                   saves=prev.saves + saves,
                   epoch_utc=epoch_iso(epoch_utc) if epoch_utc is not None else prev.epoch_utc)

    def boot_state(self) -> GncState:
        """The GNC state of a restart: SAFE (the filter restarts, so the mode logic must
        reacquire: SAFE -> ACQUIRE -> NOMINAL), with the orbit controller's integral,
        targets, thruster enable and manual voltage restored."""
        return GncState(mode=modes.ModeState(Mode.SAFE), ever_navigated=True,
                        orbit=OrbitLawState(self.orbit_integral_ms),
                        a_target_m=self.a_target_m, e_target=self.e_target,
                        thruster_enabled=self.thruster_enabled,
                        manual_voltage_V=self.manual_voltage_V)

    def control_part(self) -> tuple[float, float | None, float | None, bool | None,
                                    float | None]:
        """The controller state (what a restart restores), for comparisons."""
        return (self.orbit_integral_ms, self.a_target_m, self.e_target, self.thruster_enabled,
                self.manual_voltage_V)


def epoch_iso(epoch: datetime) -> str:
    """The store's spelling of a run epoch (UTC, ISO 8601, ``Z``)."""
    return epoch.astimezone(UTC).isoformat().replace("+00:00", "Z")


def _canonical(payload: Mapping[str, Any]) -> bytes:
    return json.dumps(payload, sort_keys=True, separators=(",", ":"),
                      allow_nan=False).encode("ascii")


def encode_state(state: PersistedState) -> bytes:
    """The file's bytes: one JSON object with format, version, CRC-32 and payload."""
    payload = dataclasses.asdict(state)
    crc = zlib.crc32(_canonical(payload))
    doc = {"format": STORE_FORMAT, "version": STORE_VERSION, "crc32": f"{crc:08x}",
           "payload": payload}
    return json.dumps(doc, sort_keys=True, separators=(",", ":"),
                      allow_nan=False).encode("ascii") + b"\n"


class StoreError(ValueError):
    """A store file that cannot be used (the message says why)."""


def decode_state(raw: bytes, voltage_range_V: tuple[float, float] | None = None
                 ) -> PersistedState:
    """Parse and verify a store file (StoreError on any damage or value out of range;
    ``voltage_range_V``: the configuration's voltage envelope for the manual set-point)."""
    try:
        doc = loads_json(raw.decode("ascii"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise StoreError(f"not a store file (truncated or damaged: {exc})") from None
    if not isinstance(doc, dict):
        raise StoreError("not a store file (no JSON object)")
    if doc.get("format") != STORE_FORMAT:
        raise StoreError(f"not a store file (format {doc.get('format')!r})")
    if doc.get("version") != STORE_VERSION:
        raise StoreError(f"format version {doc.get('version')!r}, this FSW reads "
                         f"{STORE_VERSION}")
    payload = doc.get("payload")
    crc = doc.get("crc32")
    if not isinstance(payload, dict) or not isinstance(crc, str):
        raise StoreError("damaged (no payload or CRC)")
    try:
        ok = zlib.crc32(_canonical(payload)) == int(crc, 16)
    except ValueError:
        ok = False
    if not ok:
        raise StoreError("CRC mismatch (damaged)")
    names = {f.name for f in dataclasses.fields(PersistedState)}
    if set(payload) != names:
        raise StoreError(f"fields {sorted(set(payload) ^ names)} missing or unknown")
    try:
        state = PersistedState(**payload)
    except (TypeError, ValueError) as exc:
        raise StoreError(f"bad value: {exc}") from None
    v = state.manual_voltage_V
    if v is not None and voltage_range_V is not None and not (
            voltage_range_V[0] <= v <= voltage_range_V[1]):
        raise StoreError(f"bad value: PersistedState.manual_voltage_V: {v!r} V outside the "
                         f"configured envelope [{voltage_range_V[0]:g}, {voltage_range_V[1]:g}] V")
    return state


class Store:
    """The on-board store in a directory (created if missing).

    :param directory: where ``orbit_state.json`` lives.
    :param log: where messages go (a corrupt file is reported here, never raised).
    :param voltage_range_V: the configuration's voltage envelope (a stored manual
        voltage outside it is refused).

    A file that cannot be used is moved aside to ``orbit_state.json.corrupt-N`` (the
    first free N) before the next save, so the evidence is kept, never overwritten.
    """

    def __init__(self, directory: str | Path, log: typing.Callable[[str], None] = print,
                 voltage_range_V: tuple[float, float] | None = None) -> None:
        self.dir = Path(directory)
        self.path = self.dir / STORE_FILE
        self._log = log
        self._voltage_range_V = voltage_range_V
        self.saves = 0
        self.backup: Path | None = None

    def _keep_corrupt(self) -> str:
        """Move the unusable file aside; what happened, for the log line."""
        for n in range(1, 1000):
            dst = self.path.with_name(f"{self.path.name}.corrupt-{n}")
            try:
                os.link(self.path, dst)  # never replaces an existing backup
            except FileExistsError:
                continue
            except OSError as exc:
                return f"; could not keep a backup ({exc.strerror or exc})"
            os.unlink(self.path)
            self.backup = dst
            return f"; kept as {dst.name}"
        return "; 999 backups already, this one is not kept"

    def load(self) -> PersistedState | None:
        """The persisted state, or None (message logged) if missing or unusable."""
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            self._log(f"fsw: store {self.path}: no saved state, starting from the "
                      "configuration's defaults")
            return None
        except OSError as exc:
            self._log(f"fsw: store {self.path}: cannot read ({exc.strerror or exc}), starting "
                      "from the configuration's defaults")
            return None
        try:
            return decode_state(raw, self._voltage_range_V)
        except StoreError as exc:
            kept = self._keep_corrupt()
            self._log(f"fsw: store {self.path}: {exc}; starting from the configuration's "
                      f"defaults{kept}")
            return None

    def save(self, state: PersistedState) -> None:
        """Write atomically: temporary file, fsync, rename over the old one, fsync the
        directory. Raises OSError if the medium fails (the caller logs it)."""
        self.dir.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        data = encode_state(state)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            view = memoryview(data)
            while view:
                n = os.write(fd, view)
                view = view[n:]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, self.path)
        try:
            dfd = os.open(self.dir, os.O_RDONLY)
        except OSError:  # pragma: no cover - platforms without directory fds
            return
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
        self.saves += 1


__all__ = ["HARNESS_FIELDS", "STORE_FILE", "STORE_FORMAT", "STORE_VERSION", "ConfigError",
           "FswConfigFile", "PersistedState", "Store", "StoreError", "decode_state",
           "encode_state", "epoch_iso", "gnc_config", "load_config", "parse_config", "parse_epoch"]
