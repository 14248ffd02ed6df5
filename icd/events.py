"""Typed flight-software events: the vocabulary shared by the FSW, the ground and the test
campaigns (docs/fsw.md section 12).

Every event has a numeric ``id`` and a ``name`` (one :class:`EventKind` each, below), a
severity (MAVLink ``MAV_SEVERITY`` values) and typed fields; its human text (stdout, the
STATUSTEXT downlink, the console) is rendered from the fields, never parsed back. The FSW
publishes each event on Zenoh (:data:`EVENT_KEY`, :func:`encode`) and downlinks it as
STATUSTEXT text plus a ``VLEO_EVENT`` message carrying id and fields (icd/vleo_hil.xml);
the ground archive keeps id, name and fields. :func:`decode` checks everything it reads
(JSON, id, field names and types, finite numbers) and raises :class:`EventError`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import cast

#: Zenoh key of the FSW's events (published by the FSW only: vleo_hil/zenoh_session.py)
EVENT_KEY = "vleo/fsw/event"

FieldValue = int | float | str | bool


class Severity(IntEnum):
    """MAVLink MAV_SEVERITY (the STATUSTEXT severity of the downlinked event)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class EventError(ValueError):
    """An event that does not match the vocabulary (unknown id, wrong fields)."""


@dataclass(frozen=True, slots=True)
class EventKind:
    """One entry of the vocabulary: its fields (name, type) and how it reads."""

    id: int
    name: str
    severity: Severity
    fields: tuple[tuple[str, type], ...]
    render: Callable[[Mapping[str, FieldValue]], str]


def _g(fmt: str) -> Callable[[Mapping[str, FieldValue]], str]:
    return lambda f: fmt.format(**f)


def _mode_change(f: Mapping[str, FieldValue]) -> str:
    return f"mode {f['from_mode']} -> {f['to_mode']}" + (f" ({f['reason']})" if f["reason"]
                                                        else "")


def _safe_phase(f: Mapping[str, FieldValue]) -> str:
    what = "rate damping (B-dot)" if f["phase"] == "damping" else "sun pointing (wings to the Sun)"
    return f"safe: {what}" + (", wheels spinning down" if f["entry"] else "")


def _forecast_clear(f: Mapping[str, FieldValue]) -> str:
    m = float(f["minutes"])
    return "wheel saturation no longer predicted" + (f" ({m:.0f} min)" if math.isfinite(m)
                                                     else "")


def _orbit(f: Mapping[str, FieldValue]) -> str:
    tau = ", ".join(f"{float(f[k]):.2e}" for k in ("tau_res_x_Nm", "tau_res_y_Nm",
                                                     "tau_res_z_Nm"))
    mean = ", ".join(f"{float(f[f'rpm_mean_{i}']):.0f}" for i in range(1, 5))
    return (f"orbit {f['number']} ({float(f['t0_s']):.0f}-{float(f['t1_s']):.0f} s): "
            f"residual torque [{tau}] N m, wheel |rpm| max {float(f['rpm_max']):.0f} (mean "
            f"{mean}), dipole use {100 * float(f['dipole_use']):.1f} %")


_W, _N = Severity.WARNING, Severity.NOTICE

#: the vocabulary; ids are stable (new kinds take new ids, a removed id is not reused)
KINDS: tuple[EventKind, ...] = (
    EventKind(1, "device_silent", _W, (("device", str),), _g("{device} failed (silent)")),
    EventKind(2, "device_recovered", _N, (("device", str),), _g("{device} recovered")),
    EventKind(3, "wheel_off_track", _W,
              (("device", str), ("dh_Nms", float), ("expected_Nms", float), ("dt_s", float)),
              _g("{device} failed (not following its torque command: dh {dh_Nms:.3g} N m s, "
                 "commanded {expected_Nms:.3g} N m s over {dt_s:.2f} s)")),
    EventKind(4, "wheel_sample_rejected", _N, (("device", str),),
              _g("{device} sample rejected (momentum jump without a body-rate jump)")),
    EventKind(5, "mtq_axis_failed", _W,
              (("axis", str), ("reported_Am2", float), ("commanded_Am2", float)),
              _g("mtq axis {axis} failed (not producing its dipole: reports "
                 "{reported_Am2:.3g} A m2, commanded {commanded_Am2:.3g} A m2)")),
    EventKind(6, "gps_fix", _N, (), _g("gps fix")),
    EventKind(7, "gps_no_fix", _N, (),
              _g("gps no fix (receiver reports no solution: orbit estimate propagated)")),
    EventKind(8, "ppu_fault_flags", _N, (("flags", int), ("description", str)),
              _g("ppu fault flags {description}")),
    EventKind(9, "thruster_by_ground", _N, (("enabled", bool),),
              lambda f: f"thruster {'enabled' if f['enabled'] else 'disabled'} by ground"),
    EventKind(10, "orbit_target", _N, (("a_target_m", float), ("e_target", float)),
              lambda f: f"orbit target a={float(f['a_target_m']) / 1e3:.1f} km "
                        f"e={float(f['e_target']):.4g}"),
    EventKind(11, "nav_started", _N, (("filter", str), ("attitude_source", str)),
              _g("navigation started ({filter}, attitude from {attitude_source})")),
    EventKind(12, "nav_reset", _W, (),
              _g("navigation reset (covariance or innovations out of bounds)")),
    EventKind(13, "nav_holdoff", _W, (("holdoff_s", float),),
              lambda f: f"navigation off for {float(f['holdoff_s']) / 60:.0f} min "
                        "(reset in SAFE)"),
    EventKind(14, "saturation_predicted", _W,
              (("minutes", float), ("device", str), ("trend_min", float)),
              _g("wheel saturation predicted in {minutes:.1f} min ({device}, momentum trend "
                 "over {trend_min:.0f} min)")),
    EventKind(15, "saturation_cleared", _N, (("minutes", float),), _forecast_clear),
    EventKind(16, "ground_set_mode", _N, (("mode", str), ("result", int)),
              _g("ground SET_MODE {mode}: result {result}")),
    EventKind(17, "mode_change", _N,
              (("from_mode", str), ("to_mode", str), ("reason", str)), _mode_change),
    EventKind(18, "safe_phase", _N, (("phase", str), ("entry", bool)), _safe_phase),
    EventKind(19, "orbit_figures", _N,
              (("number", int), ("t0_s", float), ("t1_s", float), ("tau_res_x_Nm", float),
               ("tau_res_y_Nm", float), ("tau_res_z_Nm", float), ("rpm_max", float),
               ("rpm_mean_1", float), ("rpm_mean_2", float), ("rpm_mean_3", float),
               ("rpm_mean_4", float), ("dipole_use", float)), _orbit),
    #: what the FSW's time keeping reports (vleo_hil.clock: lock, holdover, steps)
    EventKind(20, "clock", _N, (("text", str),), _g("{text}")),
)
BY_NAME: dict[str, EventKind] = {k.name: k for k in KINDS}
BY_ID: dict[int, EventKind] = {k.id: k for k in KINDS}
#: mode changes to these are warnings (a fault took the pointing away)
_WARN_MODES = ("SAFE", "BOOT")


def _check(kind: EventKind, fields: Mapping[str, object]) -> tuple[tuple[str, FieldValue], ...]:
    names = [n for n, _ in kind.fields]
    if set(fields) != set(names):
        raise EventError(f"event {kind.name}: fields {sorted(fields)}, expected {names}")
    out: list[tuple[str, FieldValue]] = []
    for name, typ in kind.fields:
        v = fields[name]
        if typ is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if (typ is int and isinstance(v, bool)) or not isinstance(v, typ):
            raise EventError(f"event {kind.name}.{name}: expected {typ.__name__}, got {v!r}")
        if isinstance(v, float) and math.isnan(v):
            raise EventError(f"event {kind.name}.{name}: not a number")
        if typ is str and len(str(v)) > 200:
            raise EventError(f"event {kind.name}.{name}: longer than 200 characters")
        out.append((name, cast(FieldValue, v)))
    return tuple(out)


@dataclass(frozen=True, slots=True)
class FswEvent:
    """One event: its kind's name and its field values (in the kind's order)."""

    name: str
    fields: tuple[tuple[str, FieldValue], ...] = ()

    def __post_init__(self) -> None:
        kind = BY_NAME.get(self.name)
        if kind is None:
            raise EventError(f"unknown event {self.name!r}")
        object.__setattr__(self, "fields", _check(kind, dict(self.fields)))

    @property
    def kind(self) -> EventKind:
        return BY_NAME[self.name]

    @property
    def id(self) -> int:
        return self.kind.id

    @property
    def severity(self) -> Severity:
        if self.name == "mode_change" and self.get("to_mode") in _WARN_MODES:
            return Severity.WARNING
        return self.kind.severity

    @property
    def warning(self) -> bool:
        return self.severity <= Severity.WARNING

    def get(self, name: str) -> FieldValue:
        for k, v in self.fields:
            if k == name:
                return v
        raise KeyError(f"event {self.name} has no field {name!r}")

    @property
    def text(self) -> str:
        """The human rendering (stdout, STATUSTEXT, console)."""
        return self.kind.render(dict(self.fields))

    def __str__(self) -> str:
        return self.text


def event(name: str, **fields: FieldValue) -> FswEvent:
    """``event("device_silent", device="gyro")``: checked against the vocabulary."""
    return FswEvent(name, tuple(fields.items()))


def to_dict(ev: FswEvent, t_ns: int) -> dict[str, object]:
    """The wire form (Zenoh, archive): id, name, severity, time, fields, text."""
    return {"id": ev.id, "name": ev.name, "severity": int(ev.severity), "t_ns": int(t_ns),
            "fields": {k: v for k, v in ev.fields}, "text": ev.text}


def encode(ev: FswEvent, t_ns: int) -> bytes:
    """JSON bytes for :data:`EVENT_KEY` (non-finite floats as JSON's Infinity)."""
    return json.dumps(to_dict(ev, t_ns), separators=(",", ":")).encode()


MAX_EVENT_BYTES = 4096


def from_dict(d: object) -> tuple[int, FswEvent]:
    """(t_ns, event) of a wire-form dict; the id decides the kind (the name must agree)."""
    if not isinstance(d, dict):
        raise EventError("event: expected a JSON object")
    eid, t_ns, fields = d.get("id"), d.get("t_ns"), d.get("fields")
    if not isinstance(eid, int) or isinstance(eid, bool) or eid not in BY_ID:
        raise EventError(f"event: unknown id {eid!r}")
    kind = BY_ID[eid]
    if d.get("name", kind.name) != kind.name:
        raise EventError(f"event {eid}: name {d.get('name')!r}, expected {kind.name!r}")
    if not isinstance(t_ns, int) or isinstance(t_ns, bool) or t_ns < 0:
        raise EventError(f"event {kind.name}: bad t_ns {t_ns!r}")
    if not isinstance(fields, dict):
        raise EventError(f"event {kind.name}: fields must be an object")
    return t_ns, FswEvent(kind.name, tuple(fields.items()))


def decode(data: bytes | str) -> tuple[int, FswEvent]:
    """(t_ns, event) of :func:`encode`'s bytes; :class:`EventError` on anything else."""
    if len(data) > MAX_EVENT_BYTES:
        raise EventError(f"event: {len(data)} bytes, at most {MAX_EVENT_BYTES}")
    try:
        d = json.loads(data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise EventError(f"event: not JSON ({exc})") from None
    return from_dict(d)


#: room for the values in the VLEO_EVENT message (icd/teledict.py)
MAV_VALUES_LEN = 230


def mav_values(ev: FswEvent) -> str:
    """The field values for VLEO_EVENT: a JSON array in the kind's order, floats to 9
    significant digits (float32 and better); fewer digits if it would not fit."""
    for digits in (9, 6, 3):
        vals = [float(f"{v:.{digits}g}") if isinstance(v, float) else v for _, v in ev.fields]
        text = json.dumps(vals, separators=(",", ":"))
        if len(text) <= MAV_VALUES_LEN:
            return text
    raise EventError(f"event {ev.name}: values do not fit VLEO_EVENT ({len(text)} chars)")


def from_mav(event_id: int, values: str | bytes) -> FswEvent:
    """The event of a VLEO_EVENT message (:func:`mav_values`); :class:`EventError` on a
    message that does not match the vocabulary."""
    kind = BY_ID.get(event_id)
    if kind is None:
        raise EventError(f"event: unknown id {event_id!r}")
    try:
        vals = json.loads(values)
    except (ValueError, UnicodeDecodeError) as exc:
        raise EventError(f"event {kind.name}: values not JSON ({exc})") from None
    if not isinstance(vals, list) or len(vals) != len(kind.fields):
        raise EventError(f"event {kind.name}: expected {len(kind.fields)} values")
    return FswEvent(kind.name, tuple((n, v) for (n, _), v in zip(kind.fields, vals,
                                                                   strict=True)))


__all__ = ["BY_ID", "BY_NAME", "EVENT_KEY", "KINDS", "EventError", "EventKind", "FswEvent",
           "Severity", "decode", "encode", "event", "from_dict", "from_mav", "mav_values",
           "to_dict"]
