"""The one message schema of vleo-hil.

Every sensor frame, actuator command, truth sample, clock message and telemetry
item exchanged between the simulator, the drivers, the flight software and the
ground segment is one of the frozen, slotted dataclasses below. Each carries
``t_ns``: its *sample time* in integer nanoseconds of simulation time since the
run epoch (not the time it was sent or received).

Names carry frame and unit: ``omega_BN_B_radps`` is the body rate w.r.t. the
inertial frame N (= ECI), in body axes, in rad/s. Quaternions follow
:mod:`vleo_hil.gnc.quat` (scalar first, Hamilton, ``q_A2B``).

Construction validates: non-finite numbers, wrong vector lengths and wrong
types raise :class:`MessageError`, so a bad value is caught where it is made.

:func:`encode` / :func:`decode` give a compact, self-describing wire form used
on Zenoh topics (the device codecs in :mod:`drivers.codecs` give the
device-specific byte layouts on CAN and UART).
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, get_args, get_origin, get_type_hints

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]
Quat = tuple[float, float, float, float]


class MessageError(ValueError):
    """A message could not be built or decoded; the text says which field and why."""


class WheelMode(enum.IntEnum):
    """Control mode of a reaction wheel."""

    IDLE = 0
    TORQUE = 1
    SPEED = 2


class Mode(enum.IntEnum):
    """Flight-software operating mode."""

    BOOT = 0
    SAFE = 1
    ACQUIRE = 2
    NOMINAL = 3


REGISTRY: dict[str, type[Message]] = {}


def _check_value(cls_name: str, name: str, hint: Any, value: Any) -> Any:
    """Validate one field against its annotation; return the normalised value."""
    origin = get_origin(hint)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise MessageError(f"{cls_name}.{name}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise MessageError(f"{cls_name}.{name}: non-finite value {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise MessageError(f"{cls_name}.{name}: expected a bool, got {value!r}")
        return value
    if hint is int or (isinstance(hint, type) and issubclass(hint, enum.IntEnum)):
        if isinstance(value, bool) or not isinstance(value, int):
            raise MessageError(f"{cls_name}.{name}: expected an integer, got {value!r}")
        if isinstance(hint, type) and issubclass(hint, enum.IntEnum):
            try:
                return hint(value)
            except ValueError as exc:
                raise MessageError(f"{cls_name}.{name}: {exc}") from None
        return value
    if hint is str:
        if not isinstance(value, str):
            raise MessageError(f"{cls_name}.{name}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        args = get_args(hint)
        if not isinstance(value, (tuple, list)):
            raise MessageError(f"{cls_name}.{name}: expected a sequence, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_check_value(cls_name, name, args[0], v) for v in value)
        if len(value) != len(args):
            raise MessageError(
                f"{cls_name}.{name}: expected {len(args)} elements, got {len(value)}"
            )
        return tuple(_check_value(cls_name, name, a, v) for a, v in zip(args, value, strict=True))
    raise MessageError(f"{cls_name}.{name}: unsupported field type {hint!r}")  # pragma: no cover


@dataclass(frozen=True, slots=True)
class Message:
    """Base of every message: ``t_ns`` is the sample time in simulation nanoseconds."""

    t_ns: int

    def __post_init__(self) -> None:
        cls = type(self)
        for name, hint, fast in _checkers_of(cls):
            value = getattr(self, name)
            if fast(value):
                continue  # already of the exact type and finite: nothing to normalise
            checked = _check_value(cls.__name__, name, hint, value)
            if checked is not value:
                object.__setattr__(self, name, checked)
        if self.t_ns < 0:
            raise MessageError(f"{cls.__name__}.t_ns: negative sample time {self.t_ns}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (tuples become lists, enums ints) with a ``type`` tag."""
        d: dict[str, Any] = {"type": type(self).__name__}
        for name, _, _ in _checkers_of(type(self)):
            d[name] = _plain(getattr(self, name))
        return d


_HINT_CACHE: dict[type, dict[str, Any]] = {}
#: per field: name, type hint, fast predicate
_Checker = tuple[str, object, Callable[[object], bool]]
_CHECKERS: dict[type, tuple[_Checker, ...]] = {}


def _is_float(v: object) -> bool:
    return type(v) is float and math.isfinite(v)


def _fast_check(hint: object) -> Callable[[object], bool]:
    """A predicate true for the values :func:`_check_value` would return unchanged (the
    common case on hot paths); anything else takes the full check, which normalises
    or raises. Only a speed-up: the accepted values and the errors are the same."""
    if hint is float:
        return _is_float
    if hint is bool or hint is str or hint is int or (
            isinstance(hint, type) and issubclass(hint, enum.IntEnum)):
        exact = hint

        def is_exact(v: object) -> bool:
            return type(v) is exact

        return is_exact
    if get_origin(hint) is tuple:
        args = get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            each = _fast_check(args[0])
            return lambda v: type(v) is tuple and all(each(x) for x in v)
        parts = tuple(_fast_check(a) for a in args)
        n = len(parts)
        return lambda v: type(v) is tuple and len(v) == n and all(
            p(x) for p, x in zip(parts, v))  # noqa: B905 - lengths checked just before
    return lambda v: False


def _checkers_of(cls: type) -> tuple[_Checker, ...]:
    """Per field of ``cls``: name, type hint, fast predicate (built once per class)."""
    checkers = _CHECKERS.get(cls)
    if checkers is None:
        hints = _hints_of(cls)
        checkers = tuple((f.name, hints[f.name], _fast_check(hints[f.name]))
                         for f in dataclasses.fields(cls))
        _CHECKERS[cls] = checkers
    return checkers


def _hints_of(cls: type) -> dict[str, Any]:
    hints = _HINT_CACHE.get(cls)
    if hints is None:
        hints = get_type_hints(cls, globalns=globals())
        _HINT_CACHE[cls] = hints
    return hints


def _plain(v: Any) -> Any:
    if isinstance(v, enum.IntEnum):
        return int(v)
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def encode(msg: Message) -> bytes:
    """Wire form for Zenoh topics (UTF-8 JSON; readable with any tool)."""
    # the fields as they are: json writes tuples as lists and an IntEnum as its int, so
    # the bytes are those of to_dict() without building the plain copy first
    d: dict[str, Any] = {"type": type(msg).__name__}
    for name, _, _ in _checkers_of(type(msg)):
        d[name] = getattr(msg, name)
    return _ENCODER.encode(d).encode()


_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False)


def from_dict(d: dict[str, Any]) -> Message:
    """Inverse of :meth:`Message.to_dict`; raises :class:`MessageError` on any problem."""
    if not isinstance(d, dict):
        raise MessageError(f"expected an object, got {type(d).__name__}")
    name = d.get("type")
    cls = REGISTRY.get(name) if isinstance(name, str) else None
    if cls is None:
        raise MessageError(f"unknown message type {name!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    extra = set(d) - names - {"type"}
    missing = names - set(d)
    if extra or missing:
        raise MessageError(
            f"{name}: fields do not match the schema (missing {sorted(missing)}, "
            f"unexpected {sorted(extra)})"
        )
    try:
        # JSON arrays back to tuples first, so that the fast check takes the usual value
        return cls(**{k: _tuples(v) if k in _tuple_fields(cls) else v
                      for k, v in d.items() if k != "type"})
    except TypeError as exc:  # pragma: no cover - guarded by the name check above
        raise MessageError(f"{name}: {exc}") from None


_TUPLE_FIELDS: dict[type, frozenset[str]] = {}


def _tuple_fields(cls: type) -> frozenset[str]:
    names = _TUPLE_FIELDS.get(cls)
    if names is None:
        names = frozenset(n for n, h, _ in _checkers_of(cls) if get_origin(h) is tuple)
        _TUPLE_FIELDS[cls] = names
    return names


def _tuples(v: Any) -> Any:
    return tuple(_tuples(x) for x in v) if type(v) is list else v


def decode(data: bytes) -> Message:
    """Parse :func:`encode` output; raises :class:`MessageError`, never anything else."""
    try:
        d = json.loads(data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise MessageError(f"not a message: {exc}") from None
    return from_dict(d)


def message_types() -> list[type[Message]]:
    """Every concrete message class, for tests and tools."""
    return [c for c in REGISTRY.values() if c is not Message]


# --------------------------------------------------------------------------- sensors


@dataclass(frozen=True, slots=True)
class GyroSample(Message):
    """MPU-3300 rate sample in body axes (rate + bias + noise)."""

    omega_B_radps: Vec3
    temperature_C: float
    counter: int


@dataclass(frozen=True, slots=True)
class StarTrackerSample(Message):
    """arcsec Twinkle solution: attitude of the sensor frame S w.r.t. ECI."""

    tracker_id: int
    q_ECI2S: Quat
    valid: bool
    star_count: int


@dataclass(frozen=True, slots=True)
class SunSensorSample(Message):
    """NanoSense FSS: unit Sun vector in the sensor frame, validity flag."""

    sensor_id: int
    sun_S: Vec3
    valid: bool


@dataclass(frozen=True, slots=True)
class MagnetometerSample(Message):
    """NanoSense M315: magnetic field in the sensor frame [T]."""

    B_S_T: Vec3
    temperature_C: float
    status: int


@dataclass(frozen=True, slots=True)
class GpsSample(Message):
    """NovAtel OEM719 BESTXYZ solution in ECEF (ITRF) with GPS time of the fix."""

    r_ECEF_m: Vec3
    v_ECEF_mps: Vec3
    gps_week: int
    gps_ms: int
    valid: bool
    sigma_r_m: float


@dataclass(frozen=True, slots=True)
class WheelSample(Message):
    """GSW-600 telemetry: speed, current and status of one wheel."""

    wheel_id: int
    speed_rpm: float
    torque_Nm: float
    current_A: float
    status: int


@dataclass(frozen=True, slots=True)
class PpuTelemetry(Message):
    """Thruster power processing unit telemetry."""

    voltage_V: float
    beam_current_A: float
    power_W: float
    enabled: bool
    fault_flags: int


# --------------------------------------------------------------------------- actuators


@dataclass(frozen=True, slots=True)
class WheelCommand(Message):
    """Torque or speed command to one wheel (the sign follows the spin axis)."""

    wheel_id: int
    mode: WheelMode
    torque_Nm: float
    speed_rpm: float


@dataclass(frozen=True, slots=True)
class MagnetorquerCommand(Message):
    """GST-600 dipole command per body axis [A m²]."""

    dipole_B_Am2: Vec3


@dataclass(frozen=True, slots=True)
class PpuCommand(Message):
    """Thruster screen-voltage set-point and enable."""

    voltage_setpoint_V: float
    enable: bool


# --------------------------------------------------------------------------- truth


@dataclass(frozen=True, slots=True)
class TruthState(Message):
    """Truth state of the simulator. Published on ``vleo/sim/truth/...`` only."""

    r_ECI_m: Vec3
    v_ECI_mps: Vec3
    q_ECI2B: Quat
    omega_BN_B_radps: Vec3
    wheel_speed_rpm: tuple[float, ...]


# --------------------------------------------------------------------------- clock


@dataclass(frozen=True, slots=True)
class ClockTick(Message):
    """Lockstep: simulation time is now ``t_ns``; all frames for it have been sent.

    ``tx_counts`` holds, per link name, the cumulative number of frames the
    simulator has sent on that link, so the FSW can wait until it has them all.
    ``final`` marks the last tick of a run.
    """

    seq: int
    tx_counts: tuple[tuple[str, int], ...] = field(default=())
    final: bool = False


@dataclass(frozen=True, slots=True)
class ClockAck(Message):
    """Lockstep: the FSW has finished its cycle for ``t_ns``.

    ``tx_counts`` holds the FSW's cumulative frames sent per link, so the
    simulator applies every command of this cycle before it steps on.
    """

    seq: int
    tx_counts: tuple[tuple[str, int], ...] = field(default=())
    cycle_ns: int = 0


# --------------------------------------------------------------------------- device status


@dataclass(frozen=True, slots=True)
class MagnetorquerStatus(Message):
    """GST-600 telemetry: dipole being produced per body axis [A m²] and status bits."""

    dipole_B_Am2: Vec3
    status: int


# --------------------------------------------------------------------------- telemetry


@dataclass(frozen=True, slots=True)
class AttitudeEstimate(Message):
    """FSW attitude estimate and its error w.r.t. the VNB frame."""

    q_ECI2B: Quat
    omega_BN_B_radps: Vec3
    q_VNB2B: Quat


@dataclass(frozen=True, slots=True)
class OrbitEstimate(Message):
    """FSW orbit estimate (ECI) and osculating elements."""

    r_ECI_m: Vec3
    v_ECI_mps: Vec3
    a_m: float
    e: float


@dataclass(frozen=True, slots=True)
class FswStatus(Message):
    """FSW health: mode, cycle timing and per-device health bits."""

    mode: Mode
    cycle_count: int
    cycle_time_ns: int
    overruns: int
    device_ok: tuple[tuple[str, bool], ...]
    rejected_frames: int


@dataclass(frozen=True, slots=True)
class TelemetryPoint(Message):
    """One value of one telemetry-dictionary channel."""

    channel: str
    value: float
    seq: int


@dataclass(frozen=True, slots=True)
class SimStatus(Message):
    """Simulator progress for the supervisor and the console."""

    sim_time_s: float
    wall_time_s: float
    real_time_factor: float
    overruns: int
    frames_tx: tuple[tuple[str, int], ...]
    frames_rx: tuple[tuple[str, int], ...]
    rejected: tuple[tuple[str, int], ...]


@dataclass(frozen=True, slots=True)
class SimTime(Message):
    """Real time: the simulator's time announcement, as a bench's time message + PPS.

    Published once per simulated second, the moment the simulator's clock reaches the
    second; ``t_ns`` is the simulator clock's reading at the sending instant (the PPS
    second plus the sender's wake-up lateness); the FSW's disciplined clock takes the
    receive instant on its own oscillator as the edge (docs/fsw.md "Time base").
    ``epoch`` changes when the simulator's time restarts (a new simulator run);
    ``speed`` is simulated seconds per wall second; ``seq`` counts edges; ``final``
    marks the run-ending notice (the last edge of a run of fixed duration).
    ``host_clock`` and ``host_sent_ns`` (the sender's host clock identity and its
    monotonic reading at the send) are a measurement aid only: an FSW on the same host
    clock computes its exact offset from them; the discipline never uses them.
    """

    seq: int
    epoch: int
    speed: float
    final: bool = False
    host_clock: str = ""
    host_sent_ns: int = 0


@dataclass(frozen=True, slots=True)
class TimeSyncRequest(Message):
    """Real time: the FSW asks the time master for its time (a two-way exchange as
    IEEE 1588's delay request / NTP's client request; docs/fsw.md "Time base").

    ``t_ns`` is the FSW clock at the send; ``seq`` counts requests; ``origin_ns`` is the
    FSW oscillator's reading at the send (t1), echoed in the answer so the FSW matches
    it to its request (an answer echoing no pending request is rejected)."""

    seq: int
    origin_ns: int


@dataclass(frozen=True, slots=True)
class TimeSyncReply(Message):
    """Real time: the time master's answer to a :class:`TimeSyncRequest`.

    ``t_ns`` is the simulator clock's reading when it handled the request (t2 = t3);
    ``seq`` and ``origin_ns`` are the request's; ``epoch`` the simulator's time base
    (as in :class:`SimTime`). ``host_clock`` / ``host_rx_ns`` (the simulator's host
    clock identity and its monotonic reading at the handling) are a measurement aid
    only: on one host they split the round trip into its two legs."""

    seq: int
    origin_ns: int
    epoch: int
    host_clock: str = ""
    host_rx_ns: int = 0


__all__ = [
    "REGISTRY", "AttitudeEstimate", "ClockAck", "ClockTick", "FswStatus", "GpsSample",
    "GyroSample", "MagnetometerSample", "MagnetorquerCommand", "MagnetorquerStatus", "Message",
    "MessageError", "Mode", "OrbitEstimate", "PpuCommand", "PpuTelemetry", "Quat", "SimStatus",
    "SimTime",
    "StarTrackerSample", "SunSensorSample", "TelemetryPoint", "TimeSyncReply",
    "TimeSyncRequest", "TruthState", "Vec3",
    "WheelCommand", "WheelMode", "WheelSample", "decode", "encode", "from_dict",
    "message_types",
]



def _register(cls: type[Message]) -> None:
    for sub in cls.__subclasses__():
        REGISTRY[sub.__name__] = sub
        _register(sub)


_register(Message)
