"""The fault-injection interface: the vocabulary, a fault, and the request on Zenoh.

What the simulator's injector (``sim_server.faults.FaultInjector``), the ``vleo-hil
fault`` commands and the console's engineering page (``ground.engineering``) all speak:
the fault kinds with their parameters (:data:`KINDS`), one :class:`Fault`, the request
and its validation (:func:`parse_request`, published on :data:`INJECT_KEY`, answered on
:data:`ACK_KEY`) and the client side of that exchange (:class:`FaultClient`). The
simulator applies faults (``sim_server.faults``); nothing here does. docs/faults.md.
"""

from __future__ import annotations

import json
import math
import threading
import uuid
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from vleo_hil.clock import host_monotonic_s

NS_PER_S = 1_000_000_000

INJECT_KEY = "vleo/sim/fault/inject"
ACK_KEY = "vleo/sim/fault/ack"

#: Target names that are not harness devices or buses.
SPACECRAFT = "spacecraft"
ATMOSPHERE = "atmosphere"


class FaultError(ValueError):
    """A fault, schedule or injection request is invalid; the text names the key."""


# --------------------------------------------------------------------------- vocabulary


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter of a fault kind.

    :param type: ``"float"``, ``"int"``, ``"vec3"`` (3 numbers) or ``"axis"``
        (``"x"``/``"y"``/``"z"`` or 0..2).
    :param default: value when omitted (``None``: required).
    :param lo, hi: inclusive bounds of a float/int (``None``: unbounded).
    """

    type: str
    default: Any
    doc: str
    lo: float | None = None
    hi: float | None = None


@dataclass(frozen=True, slots=True)
class KindSpec:
    """A fault kind: which layer applies it, what it targets, its parameters."""

    layer: str
    targets: str  # "sensor", "star_tracker", "gps", "wheel", "magnetorquer", "ppu",
    #               "can", "uart", "spacecraft", "atmosphere"
    doc: str
    params: Mapping[str, ParamSpec] = field(default_factory=dict)


_P = ParamSpec
_RATE = _P("float", 1.0, "probability per frame", 0.0, 1.0)

#: Harness device kinds each target class accepts.
TARGET_DEVICE_KINDS: dict[str, tuple[str, ...]] = {
    "sensor": ("mpu3300", "twinkle", "fss", "m315", "oem719", "gsw600", "ppu", "gst600"),
    "star_tracker": ("twinkle",),
    "gps": ("oem719",),
    "wheel": ("gsw600",),
    "magnetorquer": ("gst600",),
    "ppu": ("ppu",),
}

KINDS: dict[str, KindSpec] = {
    # sensors (device emulators)
    "sensor_off": KindSpec("sensor", "sensor", "device silent: no reply, no stream"),
    "sensor_stuck": KindSpec("sensor", "sensor",
                             "measurement frozen at its value at fault onset "
                             "(time stamp and counters still advance)"),
    "sensor_bias": KindSpec("sensor", "sensor", "constant offset added to the measurement", {
        "bias": _P("vec3", None, "offset in the measurement's unit (rad/s, T, m, rpm, V; "
                   "star tracker: rotation vector [rad]; scalars use the first element)"),
    }),
    "sensor_noise_scale": KindSpec("sensor", "sensor",
                                   "the emulator's noise σ multiplied by k", {
        "k": _P("float", None, "noise σ factor", 0.0, 1e6),
    }),
    "sensor_invalid_frames": KindSpec("sensor", "sensor",
                                      "frames on the wire damaged so the driver's check fails", {
        "rate": _RATE,
    }),
    "st_blind": KindSpec("sensor", "star_tracker",
                         "star tracker blinded (Sun/Earth/Moon in the field): no solution"),
    "gps_outage": KindSpec("sensor", "gps", "GPS without fix: solution status "
                           "INSUFFICIENT_OBS, no position"),
    # actuators (truth model and emulators)
    "wheel_off": KindSpec("actuator", "wheel",
                          "wheel unpowered: no torque, no telemetry, coasts on friction"),
    "wheel_stuck": KindSpec("actuator", "wheel",
                            "bearing seized: wheel speed forced to zero over ramp_s", {
        "ramp_s": _P("float", 0.1, "time to stop [s]", 0.0, 3600.0),
    }),
    "wheel_torque_limit": KindSpec("actuator", "wheel", "motor torque limited", {
        "max_torque_Nm": _P("float", None, "largest |torque| [N m]", 0.0, 1.0),
    }),
    "wheel_friction": KindSpec("actuator", "wheel", "bearing friction increased", {
        "k": _P("float", 5.0, "factor on the friction torque", 0.0, 1e6),
    }),
    "mtq_axis_off": KindSpec("actuator", "magnetorquer", "one magnetorquer rod open", {
        "axis": _P("axis", None, "body axis x, y or z"),
    }),
    "ppu_trip": KindSpec("actuator", "ppu", "PPU tripped: thruster off, fault flag set, "
                         "re-enable ignored while active"),
    "ppu_voltage_limit": KindSpec("actuator", "ppu", "screen voltage limited", {
        "max_voltage_V": _P("float", None, "largest screen voltage [V]", 0.0, 1e5),
    }),
    "ppu_flameout": KindSpec("actuator", "ppu", "discharge extinguished: enabled but no "
                             "beam current, no thrust"),
    # buses
    "bus_drop": KindSpec("bus", "can", "frames lost at random", {"rate": _RATE}),
    "bus_corrupt": KindSpec("bus", "can", "frames with flipped bits at random", {
        "rate": _RATE,
        "bits": _P("int", 1, "bits flipped per corrupted frame", 1, 64),
    }),
    "bus_delay": KindSpec("bus", "can", "frames delayed by delay_s ± jitter_s (uniform)", {
        "delay_s": _P("float", 0.01, "mean delay [s]", 0.0, 60.0),
        "jitter_s": _P("float", 0.0, "half-width of the uniform jitter [s]", 0.0, 60.0),
    }),
    "bus_babble": KindSpec("bus", "can", "babbling node: floods the bus with junk frames", {
        "arbitration_id": _P("int", 0, "CAN id of the junk frames (0: highest priority)",
                             0, (1 << 29) - 1),
        "frames_per_s": _P("float", 1000.0, "junk frame rate [1/s]", 0.0, 1e6),
        "extended": _P("int", 1, "1: 29-bit id, 0: 11-bit id", 0, 1),
    }),
    "bus_off": KindSpec("bus", "can", "controller bus-off: nothing passes (node: only that "
                        "CSP node's frames)", {
        "node": _P("int", -1, "CSP address of the node gone bus-off (-1: the whole bus)",
                   -1, 31),
    }),
    "uart_byte_errors": KindSpec("uart", "uart", "byte errors on a UART line", {
        "rate": _P("float", 1e-3, "probability per byte", 0.0, 1.0),
        "mode": _P("str", "flip", "flip (one bit), drop (byte lost) or insert (junk byte)"),
    }),
    # truth model
    "cog_shift": KindSpec("truth", "spacecraft", "centre of gravity moved (e.g. propellant, "
                          "a deployable)", {
        "dr_B_m": _P("vec3", None, "shift added to params.dr_cog_B_m [m, body axes]"),
    }),
    "density_scale": KindSpec("truth", "atmosphere", "space weather: density times k", {
        "k": _P("float", None, "factor on every species density", 1e-3, 1e3),
    }),
}

_UART_MODES = ("flip", "drop", "insert")
_AXES = {"x": 0, "y": 1, "z": 2}


def _check_param(kind: str, name: str, spec: ParamSpec, v: Any, where: str) -> Any:
    """Validate and normalise one parameter value."""
    key = f"{where}.{name}"
    if spec.type == "vec3":
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            v = [v, 0.0, 0.0]
        if (not isinstance(v, (list, tuple)) or len(v) != 3
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v)):
            raise FaultError(f"{key}: expected 3 numbers, got {v!r}")
        if not all(math.isfinite(float(x)) for x in v):
            raise FaultError(f"{key}: non-finite value in {v!r}")
        return tuple(float(x) for x in v)
    if spec.type == "axis":
        if isinstance(v, str) and v.lower() in _AXES:
            return _AXES[v.lower()]
        if isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 2:
            return v
        raise FaultError(f"{key}: expected an axis x, y or z, got {v!r}")
    if spec.type == "str":
        if not isinstance(v, str):
            raise FaultError(f"{key}: expected a string, got {v!r}")
        if kind == "uart_byte_errors" and v not in _UART_MODES:
            raise FaultError(f"{key}: unknown mode {v!r} (one of {', '.join(_UART_MODES)})")
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise FaultError(f"{key}: expected a number, got {v!r}")
    if spec.type == "int":
        if isinstance(v, float):
            if not v.is_integer():
                raise FaultError(f"{key}: expected an integer, got {v!r}")
            v = int(v)
    else:
        v = float(v)
        if not math.isfinite(v):
            raise FaultError(f"{key}: non-finite value {v!r}")
    if (spec.lo is not None and v < spec.lo) or (spec.hi is not None and v > spec.hi):
        raise FaultError(f"{key}: {v!r} outside [{spec.lo}, {spec.hi}]")
    return v


def check_params(kind: str, params: Mapping[str, Any] | None,
                 where: str = "params") -> dict[str, Any]:
    """Validated parameters of ``kind`` with defaults filled in."""
    spec = KINDS.get(kind) if isinstance(kind, str) else None
    if spec is None:
        raise FaultError(f"unknown fault kind {kind!r} (one of {', '.join(KINDS)})")
    params = dict(params or {})
    out: dict[str, Any] = {}
    for name in params:
        if name not in spec.params:
            allowed = ", ".join(spec.params) or "none"
            raise FaultError(f"{where}.{name}: unknown parameter of {kind} (allowed: {allowed})")
    for name, ps in spec.params.items():
        if name in params:
            out[name] = _check_param(kind, name, ps, params[name], where)
        elif ps.default is None:
            raise FaultError(f"{where}.{name}: missing required parameter of {kind}")
        else:
            out[name] = ps.default
    return out


@dataclass(frozen=True, slots=True)
class Fault:
    """One fault over ``[start_ns, start_ns + duration_ns)`` of simulation time.

    :param kind: a key of :data:`KINDS`.
    :param target: device name, bus name, ``"spacecraft"`` or ``"atmosphere"``.
    :param start_ns: onset [ns of simulation time], >= 0.
    :param duration_ns: length [ns] > 0, or ``None`` until cleared.
    :param params: validated parameters (defaults filled in), as sorted pairs.
    :param fault_id: name for ``fault clear`` and the logs ("" : assigned on add).
    """

    kind: str
    target: str
    start_ns: int
    duration_ns: int | None = None
    params: tuple[tuple[str, Any], ...] = ()
    fault_id: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.target, str) or not self.target:
            raise FaultError(f"target: expected a non-empty name, got {self.target!r}")
        if isinstance(self.start_ns, bool) or not isinstance(self.start_ns, int):
            raise FaultError(f"start_ns: expected an integer, got {self.start_ns!r}")
        if self.start_ns < 0:
            raise FaultError(f"start_ns: negative onset {self.start_ns}")
        if self.duration_ns is not None and (
                isinstance(self.duration_ns, bool) or not isinstance(self.duration_ns, int)
                or self.duration_ns <= 0):
            raise FaultError(f"duration_ns: expected a positive integer or None, "
                             f"got {self.duration_ns!r}")
        checked = check_params(self.kind, dict(self.params))
        object.__setattr__(self, "params", tuple(sorted(checked.items())))

    @classmethod
    def make(cls, kind: str, target: str, start_s: float = 0.0,
             duration_s: float | None = None, fault_id: str = "", **params: Any) -> Fault:
        """Convenience constructor in seconds."""
        return cls(kind, target, seconds_to_ns(start_s, "start_s"),
                   None if duration_s is None else seconds_to_ns(duration_s, "duration_s"),
                   tuple(params.items()), fault_id)

    @property
    def end_ns(self) -> int | None:
        """First instant the fault is no longer active (None: never expires)."""
        return None if self.duration_ns is None else self.start_ns + self.duration_ns

    def active_at(self, t_ns: int) -> bool:
        """True on ``start_ns <= t_ns < end_ns`` (expiry in simulated time)."""
        end = self.end_ns
        return self.start_ns <= t_ns and (end is None or t_ns < end)

    def param(self, name: str) -> Any:
        return dict(self.params)[name]

    @property
    def layer(self) -> str:
        return KINDS[self.kind].layer

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able form (the ack payload and ``fault list``)."""
        return {"fault_id": self.fault_id, "kind": self.kind, "target": self.target,
                "start_ns": self.start_ns, "duration_ns": self.duration_ns,
                "params": {k: list(v) if isinstance(v, tuple) else v for k, v in self.params}}


def seconds_to_ns(s: Any, key: str) -> int:
    """Seconds to integer nanoseconds; raises :class:`FaultError` naming ``key``."""
    if isinstance(s, bool) or not isinstance(s, (int, float)):
        raise FaultError(f"{key}: expected a number of seconds, got {s!r}")
    if not math.isfinite(s) or s < 0 or s > 1e9:
        raise FaultError(f"{key}: expected 0 <= seconds <= 1e9, got {s!r}")
    return round(s * NS_PER_S)


def parse_request(data: bytes | str) -> dict[str, Any]:
    """Validate one injection request (JSON); raises :class:`FaultError` naming the key.

    Forms (``request_id`` lets the sender match the ack and resend safely)::

        {"op": "inject", "request_id": "...", "kind": "...", "target": "...",
         "duration_s": 5.0 | null, "params": {...}, "fault_id": "..." (optional)}
        {"op": "clear", "request_id": "...", "fault_id": "..." | null}
        {"op": "list", "request_id": "..."}
    """
    try:
        req = json.loads(data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise FaultError(f"request: not JSON: {exc}") from None
    if not isinstance(req, dict):
        raise FaultError(f"request: expected a JSON object, got {type(req).__name__}")
    rid = req.get("request_id")
    if not isinstance(rid, str) or not 0 < len(rid) <= 64:
        raise FaultError(f"request_id: expected a string of 1..64 characters, got {rid!r}")
    op = req.get("op", "inject")
    allowed = {"inject": {"op", "request_id", "kind", "target", "duration_s", "params",
                          "fault_id"},
               "clear": {"op", "request_id", "fault_id"},
               "list": {"op", "request_id"}}
    if not isinstance(op, str) or op not in allowed:
        raise FaultError(f"op: unknown operation {op!r} (inject, clear or list)")
    for k in req:
        if k not in allowed[op]:
            raise FaultError(f"{k}: unknown key for op {op} "
                             f"(allowed: {', '.join(sorted(allowed[op]))})")
    out: dict[str, Any] = {"op": op, "request_id": rid}
    if op == "clear":
        fid = req.get("fault_id")
        if fid is not None and (not isinstance(fid, str) or not fid):
            raise FaultError(f"fault_id: expected a fault id or null, got {fid!r}")
        out["fault_id"] = fid
    elif op == "inject":
        for k in ("kind", "target"):
            if not isinstance(req.get(k), str) or not req[k]:
                raise FaultError(f"{k}: expected a non-empty string, got {req.get(k)!r}")
        if req["kind"] not in KINDS:
            raise FaultError(f"kind: unknown fault kind {req['kind']!r} "
                             f"(one of {', '.join(KINDS)})")
        dur = req.get("duration_s")
        out["duration_ns"] = None if dur is None else seconds_to_ns(dur, "duration_s")
        if out["duration_ns"] == 0:
            raise FaultError("duration_s: must be > 0 (null: until cleared)")
        params = req.get("params", {})
        if not isinstance(params, dict):
            raise FaultError(f"params: expected an object, got {type(params).__name__}")
        out["params"] = check_params(req["kind"], params)
        fid = req.get("fault_id", "")
        if not isinstance(fid, str) or len(fid) > 64:
            raise FaultError(f"fault_id: expected a string of up to 64 characters, got {fid!r}")
        out.update(kind=req["kind"], target=req["target"], fault_id=fid)
    return out


def describe_kinds() -> list[tuple[str, str, str, str]]:
    """(kind, layer, target class, parameters) rows for ``fault list --kinds``."""
    rows = []
    for kind, spec in KINDS.items():
        ps = ", ".join(f"{n}={'<required>' if p.default is None else p.default}"
                       for n, p in spec.params.items())
        rows.append((kind, spec.layer, spec.targets, ps or "-"))
    return rows


class FaultClient:
    """One request/answer exchange with a running simulator's ``FaultInjector``.

    :param session: an open ``zenoh.Session`` connected to the testbed.
    """

    def __init__(self, session: Any) -> None:
        self._session = session
        self._answers: dict[str, dict[str, Any]] = {}
        self._cv = threading.Condition()
        self._sub = session.declare_subscriber(ACK_KEY, self._on_ack)
        self._pub = session.declare_publisher(INJECT_KEY)

    def _on_ack(self, sample: Any) -> None:
        try:
            ans = json.loads(bytes(sample.payload))
        except ValueError:
            return
        if isinstance(ans, dict) and isinstance(ans.get("request_id"), str):
            with self._cv:
                self._answers[ans["request_id"]] = ans
                self._cv.notify_all()

    def request(self, req: dict[str, Any], timeout_s: float = 10.0,
                resend_s: float = 0.25) -> dict[str, Any] | None:
        """Send ``req`` (a ``request_id`` is added) until answered; None on timeout."""
        req = {"request_id": uuid.uuid4().hex, **req}
        parse_request(json.dumps(req))  # refuse locally what the simulator would refuse
        raw = json.dumps(req).encode()
        rid = req["request_id"]
        deadline = host_monotonic_s() + timeout_s
        with self._cv:
            while True:
                self._pub.put(raw)
                left = deadline - host_monotonic_s()
                if left <= 0:
                    return None
                self._cv.wait_for(lambda: rid in self._answers, min(resend_s, left))
                if rid in self._answers:
                    return self._answers.pop(rid)

    def close(self) -> None:
        self._sub.undeclare()
        self._pub.undeclare()
