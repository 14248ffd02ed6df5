"""Fault injection: timed schedules, the injector, and the pure hooks that apply faults.

The vocabulary (kinds, parameters, :class:`Fault`) and the injection request are the
interface in :mod:`icd.fault_injection`, re-exported here for the simulator's layers.

A :class:`Fault` is one fault of one ``kind`` on one ``target`` (a device, a bus, a
UART, or the ``spacecraft`` / ``atmosphere``) over ``[start_ns, start_ns +
duration_ns)`` of *simulation* time; ``duration_ns=None`` lasts until cleared. Faults
expire in simulated time only: nothing here reads a clock.

Three ways in, one model:

* a scenario file's ``[[faults]]`` array (:meth:`FaultSchedule.from_toml`),
* ``vleo-hil fault inject`` against a running testbed, received by
  :class:`FaultInjector` on the Zenoh key ``vleo/sim/fault/inject`` and applied at
  the first tick after arrival,
* the operator console (later; it publishes the same request).

The layers that own the behaviour call the pure helpers below with the
:class:`FaultState` of the run (see ``docs/faults.md`` for where each is called):

==================  ==========================================  =======================
layer               hook                                        kinds
==================  ==========================================  =======================
device emulators    :func:`apply_sensor`, :func:`noise_factor`  sensor_*, st_blind,
                    :func:`sensor_frame_bytes`                  gps_outage
actuators (truth)   :func:`wheel_limits`, :func:`apply_dipole`  wheel_*, mtq_axis_off,
                    :func:`ppu_limits`                          ppu_*
CAN / packet links  :func:`bus_action`, :func:`babble_frames`   bus_*
UART links          :func:`uart_bytes`                          uart_byte_errors
truth model         :func:`density_scale`, :func:`cog_shift`    density_scale,
                                                                cog_shift
==================  ==========================================  =======================

Randomness (drops, corruption, jitter, byte errors) comes from generators the
state derives from the run seed and the target name (:meth:`FaultState.rng`), so a
lockstep run with the same seed and the same faults is reproducible.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import heapq
import json
import math
import queue
import threading
import tomllib
import zlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from icd.fault_injection import (
    ACK_KEY,
    ATMOSPHERE,
    INJECT_KEY,
    KINDS,
    NS_PER_S,
    SPACECRAFT,
    TARGET_DEVICE_KINDS,
    Fault,
    FaultError,
    KindSpec,
    ParamSpec,
    check_params,
    describe_kinds,
    parse_request,
    seconds_to_ns,
)
from icd.faults import PPU_FLAG_FLAMEOUT, PPU_FLAG_TRIP, PPU_FLAG_VOLTAGE_LIMIT
from vleo_hil.gnc import quat
from vleo_hil.messages import (
    GpsSample,
    GyroSample,
    MagnetometerSample,
    Message,
    PpuTelemetry,
    StarTrackerSample,
    SunSensorSample,
    WheelSample,
)

# --------------------------------------------------------------------------- targets


def check_target(kind: str, target: str, harness: Any) -> None:
    """Raise :class:`FaultError` unless ``target`` exists in ``harness`` and fits ``kind``.

    :param harness: a :class:`vleo_hil.harness.Harness` (duck-typed: ``devices``,
        ``buses``).
    """
    spec = KINDS.get(kind)
    if spec is None:
        raise FaultError(f"unknown fault kind {kind!r} (one of {', '.join(KINDS)})")
    t = spec.targets
    if t in (SPACECRAFT, ATMOSPHERE):
        if target != t:
            raise FaultError(f"target: {kind} applies to {t!r}, got {target!r}")
        return
    if t in ("can", "uart"):
        bus = harness.buses.get(target)
        # packet faults also hit the zenoh-carried device links
        fits = ("can", "zenoh") if t == "can" else ("uart",)
        names = [n for n, b in harness.buses.items() if b.type in fits]
        if bus is None or bus.type not in fits:
            raise FaultError(f"target: {kind} needs a {'/'.join(fits)} bus, got {target!r} "
                             f"(buses: {', '.join(names) or 'none'})")
        return
    dev = harness.devices.get(target)
    kinds = TARGET_DEVICE_KINDS[t]
    names = [d.name for d in harness.devices.values() if d.kind in kinds]
    if dev is None or dev.kind not in kinds:
        raise FaultError(f"target: {kind} needs a {t} device, got {target!r} "
                         f"(candidates: {', '.join(names) or 'none'})")


# --------------------------------------------------------------------------- schedule


@dataclass(frozen=True, slots=True)
class FaultSchedule:
    """The timed faults of a scenario, sorted by onset."""

    faults: tuple[Fault, ...] = ()

    @classmethod
    def from_table(cls, items: Any, where: str = "faults") -> FaultSchedule:
        """From the parsed ``[[faults]]`` array of a scenario file.

        Each entry: ``kind``, ``target``, ``start_s`` (default 0), ``duration_s``
        (omitted: until the end of the run), optional ``id`` and ``params`` table.
        """
        if not isinstance(items, list):
            raise FaultError(f"{where}: expected an array of tables ([[{where}]]), "
                             f"got {type(items).__name__}")
        faults: list[Fault] = []
        seen: set[str] = set()
        for i, item in enumerate(items):
            pre = f"{where}[{i}]"
            if not isinstance(item, dict):
                raise FaultError(f"{pre}: expected a table, got {type(item).__name__}")
            allowed = {"kind", "target", "start_s", "duration_s", "params", "id"}
            for k in item:
                if k not in allowed:
                    raise FaultError(f"{pre}.{k}: unknown key (allowed: "
                                     f"{', '.join(sorted(allowed))})")
            for k in ("kind", "target"):
                if k not in item:
                    raise FaultError(f"{pre}.{k}: missing required key")
                if not isinstance(item[k], str) or not item[k]:
                    raise FaultError(f"{pre}.{k}: expected a non-empty string, "
                                     f"got {item[k]!r}")
            if item["kind"] not in KINDS:
                raise FaultError(f"{pre}.kind: unknown fault kind {item['kind']!r} "
                                 f"(one of {', '.join(KINDS)})")
            start_ns = seconds_to_ns(item.get("start_s", 0.0), f"{pre}.start_s")
            dur = item.get("duration_s")
            dur_ns = None if dur is None else seconds_to_ns(dur, f"{pre}.duration_s")
            if dur_ns == 0:
                raise FaultError(f"{pre}.duration_s: must be > 0 (omit it for a fault "
                                 "that lasts to the end)")
            params = item.get("params", {})
            if not isinstance(params, dict):
                raise FaultError(f"{pre}.params: expected a table, got {type(params).__name__}")
            checked = check_params(item["kind"], params, f"{pre}.params")
            fid = item.get("id", f"{where}{i}")
            if not isinstance(fid, str) or not fid:
                raise FaultError(f"{pre}.id: expected a non-empty string, got {fid!r}")
            if fid in seen:
                raise FaultError(f"{pre}.id: duplicate fault id {fid!r}")
            seen.add(fid)
            faults.append(Fault(item["kind"], item["target"], start_ns, dur_ns,
                                tuple(checked.items()), fid))
        faults.sort(key=lambda f: (f.start_ns, f.fault_id))
        return cls(tuple(faults))

    @classmethod
    def from_toml(cls, text: str, path: str = "<scenario>", key: str = "faults") -> FaultSchedule:
        """From scenario TOML text (its ``[[faults]]`` array; none: an empty schedule)."""
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise FaultError(f"{path}: invalid TOML: {exc}") from None
        if key not in doc:
            return cls()
        try:
            return cls.from_table(doc[key], key)
        except FaultError as exc:
            raise FaultError(f"{path}: {exc}") from None

    def check_targets(self, harness: Any) -> None:
        """Every target exists in ``harness`` and fits its kind (error names the fault)."""
        for f in self.faults:
            try:
                check_target(f.kind, f.target, harness)
            except FaultError as exc:
                raise FaultError(f"fault {f.fault_id}: {exc}") from None


# --------------------------------------------------------------------------- state


class FaultState:
    """The faults of a run and the little memory some of them need.

    Owned by the simulator's loop thread: add faults (schedule, injector) and call
    the hooks from that thread. Memory kept: the frozen measurement of a
    ``sensor_stuck`` (taken from the first sample at or after onset) and one random
    generator per target, derived from ``seed`` and the target name.
    """

    def __init__(self, faults: Iterable[Fault] = (), seed: int = 0) -> None:
        self.seed = int(seed)
        self._faults: list[Fault] = []
        self._held: dict[str, Message] = {}
        self._rngs: dict[str, np.random.Generator] = {}
        self._n = 0
        for f in faults:
            self.add(f)

    @classmethod
    def from_schedule(cls, schedule: FaultSchedule, seed: int = 0) -> FaultState:
        return cls(schedule.faults, seed)

    @property
    def faults(self) -> tuple[Fault, ...]:
        return tuple(self._faults)

    def add(self, fault: Fault) -> Fault:
        """Add a fault (assigning ``fault_id`` when empty); returns the stored fault."""
        self._n += 1
        if not fault.fault_id:
            fault = dataclasses.replace(fault, fault_id=f"f{self._n}")
        if any(f.fault_id == fault.fault_id for f in self._faults):
            raise FaultError(f"fault_id: duplicate {fault.fault_id!r}")
        self._faults.append(fault)
        return fault

    def clear(self, fault_id: str | None = None, t_ns: int | None = None) -> list[Fault]:
        """Remove one fault (or all with ``None``); returns the removed ones.

        With ``t_ns`` a fault is ended at ``t_ns`` instead of forgotten (the log keeps
        it).
        """
        gone = [f for f in self._faults if fault_id is None or f.fault_id == fault_id]
        if fault_id is not None and not gone:
            raise FaultError(f"fault_id: no fault {fault_id!r} "
                             f"(have: {', '.join(f.fault_id for f in self._faults) or 'none'})")
        keep = [f for f in self._faults if f not in gone]
        if t_ns is not None:
            for f in gone:
                if f.start_ns < t_ns and (f.end_ns is None or f.end_ns > t_ns):
                    keep.append(dataclasses.replace(f, duration_ns=t_ns - f.start_ns))
        self._faults = keep
        for f in gone:
            self._held.pop(f.fault_id, None)
        return gone

    def active(self, target: str, kind: str | None = None, t_ns: int = 0) -> list[Fault]:
        """Faults on ``target`` (of ``kind``, if given) active at ``t_ns``."""
        return [f for f in self._faults
                if f.target == target and (kind is None or f.kind == kind) and f.active_at(t_ns)]

    def active_all(self, t_ns: int) -> list[Fault]:
        return [f for f in self._faults if f.active_at(t_ns)]

    def first(self, target: str, kind: str, t_ns: int) -> Fault | None:
        a = self.active(target, kind, t_ns)
        return a[0] if a else None

    def rng(self, target: str) -> np.random.Generator:
        """The generator of ``target``: seeded by (run seed, CRC-32 of the name)."""
        g = self._rngs.get(target)
        if g is None:
            g = np.random.default_rng(np.random.SeedSequence(
                [self.seed & 0xFFFFFFFF, zlib.crc32(target.encode())]))
            self._rngs[target] = g
        return g

    def expire(self, t_ns: int) -> list[Fault]:
        """Forget faults that ended at or before ``t_ns``; returns them."""
        gone = [f for f in self._faults if f.end_ns is not None and f.end_ns <= t_ns]
        for f in gone:
            self._faults.remove(f)
            self._held.pop(f.fault_id, None)
        return gone


# --------------------------------------------------------------------------- sensors

#: The measurement field of each sample type that bias and stuck act on.
_MEASUREMENT: dict[type[Message], tuple[str, ...]] = {
    GyroSample: ("omega_B_radps",),
    MagnetometerSample: ("B_S_T",),
    SunSensorSample: ("sun_S",),
    StarTrackerSample: ("q_ECI2S",),
    GpsSample: ("r_ECEF_m", "v_ECEF_mps"),
    WheelSample: ("speed_rpm",),
    PpuTelemetry: ("voltage_V",),
}


def _bias(sample: Message, bias: tuple[float, float, float]) -> Message:
    b = np.asarray(bias)
    changes: dict[str, Any] = {}
    if isinstance(sample, StarTrackerSample):
        # small rotation of the reported attitude: q' = δq(θ) ∘ q (sensor-frame error)
        ang = float(np.linalg.norm(b))
        axis = b / ang if ang > 0 else np.array([1.0, 0.0, 0.0])
        dq = np.concatenate([[math.cos(ang / 2)], math.sin(ang / 2) * axis])
        q = quat.normalize(quat.multiply(dq, np.asarray(sample.q_ECI2S)))
        changes["q_ECI2S"] = tuple(float(x) for x in q)
    elif isinstance(sample, SunSensorSample):
        v = np.asarray(sample.sun_S) + b
        n = float(np.linalg.norm(v))
        if n == 0.0:
            return sample
        changes["sun_S"] = tuple(float(x) for x in v / n)
    else:
        for name in _MEASUREMENT[type(sample)][:1]:
            val = getattr(sample, name)
            if isinstance(val, tuple):
                changes[name] = tuple(float(x) for x in np.asarray(val) + b)
            else:
                changes[name] = float(val) + float(b[0])
    return dataclasses.replace(sample, **changes)


def apply_sensor(state: FaultState, device: str, t_ns: int,
                 sample: Message) -> Message | None:
    """The sample device ``device`` reports at ``t_ns`` under the active faults.

    Returns ``None`` when the device stays silent (``sensor_off``); otherwise the
    (possibly changed) sample. Order: off, stuck (hold the measurement of the first
    sample seen at or after onset), bias, then the type-specific faults
    (``st_blind``: ``valid=False, star_count=0``; ``gps_outage``: ``valid=False``,
    zero position and velocity). ``sensor_noise_scale`` is not applied here: the
    emulator multiplies its σ by :func:`noise_factor`. ``sensor_invalid_frames``
    acts on bytes: :func:`sensor_frame_bytes`.
    """
    faults = state.active(device, None, t_ns)
    if not faults:
        return sample
    kinds = {f.kind for f in faults}
    if "sensor_off" in kinds:
        return None
    if "wheel_off" in kinds and isinstance(sample, WheelSample):
        return None
    fields = _MEASUREMENT.get(type(sample), ())
    for f in faults:
        if f.kind == "sensor_stuck" and fields:
            held = state._held.get(f.fault_id)
            if held is None or type(held) is not type(sample):
                state._held[f.fault_id] = sample
            else:
                sample = dataclasses.replace(sample, **{n: getattr(held, n) for n in fields})
    for f in faults:
        if f.kind == "sensor_bias" and fields:
            sample = _bias(sample, f.param("bias"))
    if "st_blind" in kinds and isinstance(sample, StarTrackerSample):
        sample = dataclasses.replace(sample, valid=False, star_count=0)
    if "gps_outage" in kinds and isinstance(sample, GpsSample):
        sample = dataclasses.replace(sample, valid=False, r_ECEF_m=(0.0, 0.0, 0.0),
                                     v_ECEF_mps=(0.0, 0.0, 0.0))
    return sample


def noise_factor(state: FaultState, device: str, t_ns: int) -> float:
    """Factor on the noise σ of ``device`` at ``t_ns`` (product of active k; 1 if none)."""
    k = 1.0
    for f in state.active(device, "sensor_noise_scale", t_ns):
        k *= f.param("k")
    return k


def _flip_bits(data: bytes, n: int, rng: np.random.Generator) -> bytes:
    if not data:
        return data
    b = bytearray(data)
    bits = rng.choice(len(b) * 8, size=min(n, len(b) * 8), replace=False)
    for bit in bits:
        b[int(bit) // 8] ^= 1 << (int(bit) % 8)
    return bytes(b)


def sensor_frame_bytes(state: FaultState, device: str, t_ns: int, raw: bytes) -> bytes:
    """The encoded reply of ``device`` as it leaves the device (``sensor_invalid_frames``).

    With probability ``rate`` one bit of the frame's first two bytes is flipped: the
    header every device codec checks (rparam action and table id; Twinkle address and
    type, under its CRC-32; the OEM7 sync bytes), so the driver rejects the frame and
    counts it, whatever the link's own CRC. Call it on the codec's output, before any
    byte-stream framing (SLIP).
    """
    for f in state.active(device, "sensor_invalid_frames", t_ns):
        rng = state.rng(device)
        if raw and rng.random() < f.param("rate"):
            b = bytearray(raw)
            bit = int(rng.integers(min(2, len(b)) * 8))
            b[bit // 8] ^= 1 << (bit % 8)
            raw = bytes(b)
    return raw


# --------------------------------------------------------------------------- actuators


@dataclass(frozen=True, slots=True)
class WheelLimits:
    """What a wheel can do at one instant.

    :param powered: False under ``wheel_off``: zero motor torque, no telemetry.
    :param stuck: True under ``wheel_stuck``: the truth drives the speed to zero
        over ``stuck_ramp_s`` (the momentum goes into the body).
    :param max_torque_Nm: motor torque limit (``inf``: the wheel's own).
    :param friction_scale: factor on the bearing friction torque.
    """

    powered: bool = True
    stuck: bool = False
    stuck_ramp_s: float = 0.0
    max_torque_Nm: float = math.inf
    friction_scale: float = 1.0

    def clip_torque(self, torque_Nm: float) -> float:
        """The motor torque actually produced for a command [N m]."""
        if not self.powered:
            return 0.0
        return max(-self.max_torque_Nm, min(self.max_torque_Nm, torque_Nm))


NOMINAL_WHEEL = WheelLimits()


def wheel_limits(state: FaultState, wheel: str, t_ns: int) -> WheelLimits:
    """Limits of wheel device ``wheel`` at ``t_ns`` (the strictest of the active faults)."""
    faults = state.active(wheel, None, t_ns)
    if not faults:
        return NOMINAL_WHEEL
    powered, stuck, ramp, tmax, fric = True, False, 0.0, math.inf, 1.0
    for f in faults:
        if f.kind == "wheel_off":
            powered = False
        elif f.kind == "wheel_stuck":
            stuck, ramp = True, f.param("ramp_s")
        elif f.kind == "wheel_torque_limit":
            tmax = min(tmax, f.param("max_torque_Nm"))
        elif f.kind == "wheel_friction":
            fric *= f.param("k")
    return WheelLimits(powered, stuck, ramp, tmax, fric)


def apply_dipole(state: FaultState, device: str, t_ns: int,
                 dipole_B_Am2: Sequence[float]) -> tuple[float, float, float]:
    """The dipole the magnetorquer produces [A m²] for a commanded one (axes off -> 0)."""
    d = [float(dipole_B_Am2[0]), float(dipole_B_Am2[1]), float(dipole_B_Am2[2])]
    for f in state.active(device, "mtq_axis_off", t_ns):
        d[f.param("axis")] = 0.0
    return (d[0], d[1], d[2])



@dataclass(frozen=True, slots=True)
class PpuState:
    """What the thruster does for a command under the PPU faults.

    :param voltage_V: screen voltage applied [V].
    :param enabled: the PPU reports itself enabled.
    :param thrusting: the discharge burns (False under trip or flame-out).
    :param fault_flags: ``PPU_FLAG_*`` bits to OR into the telemetry.
    """

    voltage_V: float
    enabled: bool
    thrusting: bool
    fault_flags: int


def ppu_limits(state: FaultState, device: str, t_ns: int, voltage_setpoint_V: float,
               enable: bool) -> PpuState:
    """The thruster state for the commanded set-point and enable at ``t_ns``."""
    v, en, burn, flags = float(voltage_setpoint_V), bool(enable), bool(enable), 0
    for f in state.active(device, None, t_ns):
        if f.kind == "ppu_trip":
            en, burn, flags = False, False, flags | PPU_FLAG_TRIP
        elif f.kind == "ppu_voltage_limit":
            if v > f.param("max_voltage_V"):
                v = f.param("max_voltage_V")
                flags |= PPU_FLAG_VOLTAGE_LIMIT
        elif f.kind == "ppu_flameout":
            burn = False
            flags |= PPU_FLAG_FLAMEOUT
    return PpuState(v, en, burn and en, flags)


# --------------------------------------------------------------------------- buses


@dataclass(frozen=True, slots=True)
class BusAction:
    """What happens to one frame on a faulted bus.

    :param verdict: ``"pass"``, ``"drop"``, ``"corrupt"`` (``data`` has flipped bits)
        or ``"delay"`` (deliver ``delay_ns`` later); a corrupted frame may also be
        delayed (``verdict`` is then ``"corrupt"`` and ``delay_ns`` > 0).
    """

    verdict: str
    data: bytes
    delay_ns: int = 0


def bus_action(state: FaultState, bus: str, t_ns: int, frame: bytes,
               node: int | None = None) -> BusAction:
    """The fate of ``frame`` (its data bytes) sent on ``bus`` at ``t_ns``.

    :param node: CSP address of the sender, if the caller knows it (``bus_off``
        with a ``node`` parameter drops only that node's frames).

    Order: bus-off, drop, corrupt, delay. Random draws come from
    ``state.rng(bus)``; the caller keeps delayed frames and delivers them at
    ``t_ns + delay_ns`` (frames keep their order only if jitter is zero).
    """
    faults = state.active(bus, None, t_ns)
    if not faults:
        return BusAction("pass", frame)
    rng = state.rng(bus)
    for f in faults:
        if f.kind == "bus_off" and (f.param("node") < 0 or f.param("node") == node):
            return BusAction("drop", frame)
    for f in faults:
        if f.kind == "bus_drop" and rng.random() < f.param("rate"):
            return BusAction("drop", frame)
    verdict, data = "pass", frame
    for f in faults:
        if f.kind == "bus_corrupt" and rng.random() < f.param("rate"):
            data, verdict = _flip_bits(data, f.param("bits"), rng), "corrupt"
    delay_ns = 0
    for f in faults:
        if f.kind == "bus_delay":
            d = f.param("delay_s")
            j = f.param("jitter_s")
            if j > 0:
                d += float(rng.uniform(-j, j))
            delay_ns += max(0, round(d * NS_PER_S))
    if delay_ns and verdict == "pass":
        verdict = "delay"
    return BusAction(verdict, data, delay_ns)


class DelayLine:
    """Frames held back by ``bus_delay``: released in order of release time (FIFO on ties).

    The bus layer pushes ``(t_ns + action.delay_ns, frame)`` and, each tick, sends what
    :meth:`due` returns. Deterministic: no clock, insertion order breaks ties.
    """

    def __init__(self) -> None:
        self._heap: list[tuple[int, int, Any]] = []
        self._n = 0

    def push(self, release_ns: int, item: Any) -> None:
        heapq.heappush(self._heap, (int(release_ns), self._n, item))
        self._n += 1

    def due(self, t_ns: int) -> list[Any]:
        """Items whose release time is <= ``t_ns``, oldest release first."""
        out = []
        while self._heap and self._heap[0][0] <= t_ns:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def __len__(self) -> int:
        return len(self._heap)


def babble_frames(state: FaultState, bus: str, t_ns: int,
                  step_ns: int) -> list[tuple[int, bool, bytes]]:
    """Junk frames a babbling node puts on ``bus`` during ``[t_ns, t_ns + step_ns)``.

    Returns ``(arbitration_id, extended, data)`` triples (8 random bytes each). The
    count per step is ``frames_per_s * step`` with the fractional part carried by
    a Bernoulli draw, so the mean rate is exact.
    """
    out: list[tuple[int, bool, bytes]] = []
    for f in state.active(bus, "bus_babble", t_ns):
        rng = state.rng(bus)
        expected = f.param("frames_per_s") * step_ns / NS_PER_S
        n = int(expected) + int(rng.random() < expected - int(expected))
        ext = bool(f.param("extended"))
        arb = f.param("arbitration_id") & ((1 << 29) - 1 if ext else (1 << 11) - 1)
        out.extend((arb, ext, rng.bytes(8)) for _ in range(n))
    return out


class BusFaults:
    """The bus faults of one CAN bus applied to the frames the simulator puts on it.

    The wiring of the bus layer in one call per tick::

        faults = BusFaults(state, "can0", harness.step_ns)
        ...
        for msg in faults.outgoing(t_ns, frames_of_this_tick):
            bus.send(msg)

    ``outgoing`` returns, in this order, the delayed frames now due, the frames of this
    tick that pass (corrupted ones with flipped data bits), and the babbling node's
    junk frames. ``counts`` keeps dropped / corrupted / delayed / babbled totals for
    the run summary.

    :param node_of: CSP source address of a frame (for ``bus_off`` of one node), e.g.
        from ``drivers.csp.cfp.cfp1_fields``; None: whole-bus faults only.
    """

    def __init__(self, state: FaultState, bus: str, step_ns: int,
                 node_of: Callable[[Any], int | None] | None = None) -> None:
        self.state = state
        self.bus = bus
        self.step_ns = int(step_ns)
        self.node_of = node_of
        self.line = DelayLine()
        self.counts = {"dropped": 0, "corrupted": 0, "delayed": 0, "babbled": 0}

    def outgoing(self, t_ns: int, frames: Iterable[Any], babble: bool = True) -> list[Any]:
        """Frames (``can.Message``) to send at ``t_ns`` for the ``frames`` sent now.

        ``babble=False`` leaves out the babbling node's junk (a second call in the same
        tick: the junk of a step is made once).
        """
        import can

        if not len(self.line) and not self.state.active(self.bus, None, t_ns):
            return list(frames)  # the usual tick: no fault on this bus, nothing held
        out: list[Any] = list(self.line.due(t_ns))
        for msg in frames:
            node = self.node_of(msg) if self.node_of is not None else None
            a = bus_action(self.state, self.bus, t_ns, bytes(msg.data), node=node)
            if a.verdict == "drop":
                self.counts["dropped"] += 1
                continue
            if a.verdict == "corrupt":
                self.counts["corrupted"] += 1
                msg = copy.copy(msg)
                msg.data = bytearray(a.data)
            if a.delay_ns > 0:
                self.counts["delayed"] += 1
                self.line.push(t_ns + a.delay_ns, msg)
                continue
            out.append(msg)
        for arb, ext, data in (babble_frames(self.state, self.bus, t_ns, self.step_ns)
                               if babble else ()):
            self.counts["babbled"] += 1
            out.append(can.Message(arbitration_id=arb, is_extended_id=ext, data=data,
                                   timestamp=t_ns / NS_PER_S))
        return out


def uart_bytes(state: FaultState, link: str, t_ns: int, data: bytes) -> bytes:
    """The bytes that arrive on UART ``link`` for ``data`` sent at ``t_ns``.

    Each byte is hit with probability ``rate``: ``flip`` one bit, ``drop`` it, or
    ``insert`` a random byte after it.
    """
    for f in state.active(link, "uart_byte_errors", t_ns):
        if not data:
            break
        rng = state.rng(link)
        hit = rng.random(len(data)) < f.param("rate")
        if not hit.any():
            continue
        mode = f.param("mode")
        out = bytearray()
        for i, b in enumerate(data):
            if not hit[i]:
                out.append(b)
            elif mode == "flip":
                out.append(b ^ (1 << int(rng.integers(8))))
            elif mode == "insert":
                out.append(b)
                out.append(int(rng.integers(256)))
            # drop: nothing
        data = bytes(out)
    return data


# --------------------------------------------------------------------------- truth


def density_scale(state: FaultState, t_ns: int) -> float:
    """Factor on the atmosphere's densities at ``t_ns`` (product of active ``k``)."""
    k = 1.0
    for f in state.active(ATMOSPHERE, "density_scale", t_ns):
        k *= f.param("k")
    return k


def cog_shift(state: FaultState, t_ns: int) -> np.ndarray:
    """Shift of the centre of gravity at ``t_ns`` [m, body axes] (sum of active shifts)."""
    d = np.zeros(3)
    for f in state.active(SPACECRAFT, "cog_shift", t_ns):
        d += np.asarray(f.param("dr_B_m"))
    return d


def changes_at(state: FaultState, t0_ns: int, t1_ns: int) -> bool:
    """True if any fault starts or ends in ``(t0_ns, t1_ns]``: truth inputs to refresh."""
    for f in state.faults:
        if t0_ns < f.start_ns <= t1_ns:
            return True
        if f.end_ns is not None and t0_ns < f.end_ns <= t1_ns:
            return True
    return False


# --------------------------------------------------------------------------- live injection


@dataclass(frozen=True, slots=True)
class InjectionRecord:
    """One injection applied by :class:`FaultInjector`: at which tick, which fault."""

    tick: int
    t_ns: int
    request_id: str
    op: str
    fault: Fault | None


class FaultInjector:
    """Simulator side of live fault injection over Zenoh.

    Subscribes to :data:`INJECT_KEY`. A request that does not validate is answered
    at once on :data:`ACK_KEY` with ``{"request_id", "ok": false, "error"}``. A valid
    one is queued and applied by :meth:`poll`, which the simulator calls once per
    tick from its loop thread: an injected fault starts at that tick's ``t_ns``
    (deterministic in lockstep: the first tick after arrival), and the ack carries
    ``{"ok": true, "tick", "t_ns", "fault"}``. A resent request (same
    ``request_id``) is acknowledged again, never applied twice.

    :param session: an open ``zenoh.Session``.
    :param state: the run's :class:`FaultState`.
    :param harness: if given, targets are checked against it.
    """

    def __init__(self, session: Any, state: FaultState, harness: Any = None) -> None:
        self.state = state
        self.harness = harness
        self.log: list[InjectionRecord] = []
        self.rejected = 0
        self._session = session
        self._queue: queue.SimpleQueue[dict[str, Any]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._acks: dict[str, bytes] = {}
        self._pending: set[str] = set()
        self._ack_pub = session.declare_publisher(ACK_KEY)
        self._sub = session.declare_subscriber(INJECT_KEY, self._on_sample)

    def _ack(self, rid: str, body: dict[str, Any]) -> None:
        raw = json.dumps({"request_id": rid, **body}, separators=(",", ":")).encode()
        with self._lock:
            self._acks[rid] = raw
            self._pending.discard(rid)
        self._ack_pub.put(raw)

    def _on_sample(self, sample: Any) -> None:
        data = bytes(sample.payload)
        try:
            req = parse_request(data)
            if req["op"] == "inject" and self.harness is not None:
                check_target(req["kind"], req["target"], self.harness)
        except FaultError as exc:
            with self._lock:
                self.rejected += 1
            rid = _request_id_of(data)
            if rid is not None:
                self._ack(rid, {"ok": False, "error": str(exc)})
            return
        rid = req["request_id"]
        with self._lock:
            done = self._acks.get(rid)
            if done is None and rid in self._pending:
                return  # resent while still queued
            if done is None:
                self._pending.add(rid)
        if done is not None:
            self._ack_pub.put(done)
            return
        self._queue.put(req)

    def poll(self, tick: int, t_ns: int) -> list[InjectionRecord]:
        """Apply every request received so far, effective at ``t_ns``; returns them."""
        applied = []
        while True:
            try:
                req = self._queue.get_nowait()
            except queue.Empty:
                break
            rid, op = req["request_id"], req["op"]
            try:
                if op == "inject":
                    f = self.state.add(Fault(req["kind"], req["target"], t_ns,
                                             req["duration_ns"],
                                             tuple(req["params"].items()), req["fault_id"]))
                    rec = InjectionRecord(tick, t_ns, rid, op, f)
                    self._ack(rid, {"ok": True, "op": op, "tick": tick, "t_ns": t_ns,
                                    "fault": f.to_dict()})
                elif op == "clear":
                    gone = self.state.clear(req["fault_id"], t_ns)
                    rec = InjectionRecord(tick, t_ns, rid, op, None)
                    self._ack(rid, {"ok": True, "op": op, "tick": tick, "t_ns": t_ns,
                                    "cleared": [g.fault_id for g in gone]})
                else:
                    rec = InjectionRecord(tick, t_ns, rid, op, None)
                    self._ack(rid, {"ok": True, "op": op, "tick": tick, "t_ns": t_ns,
                                    "faults": [f.to_dict() for f in self.state.faults]})
            except FaultError as exc:
                with self._lock:
                    self.rejected += 1
                self._ack(rid, {"ok": False, "error": str(exc)})
                continue
            self.log.append(rec)
            applied.append(rec)
        return applied

    def to_schedule(self) -> FaultSchedule:
        """The injected faults as a schedule: replays the run without the CLI."""
        return FaultSchedule(tuple(r.fault for r in self.log if r.fault is not None))

    def close(self) -> None:
        for ent in (self._sub, self._ack_pub):
            with contextlib.suppress(Exception):  # session may be closed at exit
                ent.undeclare()


def _request_id_of(data: bytes) -> str | None:
    try:
        rid = json.loads(data).get("request_id")
    except (ValueError, UnicodeDecodeError, AttributeError):
        return None
    return rid if isinstance(rid, str) and 0 < len(rid) <= 64 else None


# --------------------------------------------------------------------------- campaign


def campaign_plan(harness: Any, start_s: float = 30.0, duration_s: float = 30.0) -> list[Fault]:
    """One fault of every kind, on the first fitting target of ``harness``.

    Required parameters get representative values. Kinds with no fitting target in
    the harness are left out. Used by ``vleo-hil fault campaign``.
    """
    examples: dict[str, dict[str, Any]] = {
        "sensor_bias": {"bias": [1e-3, 0.0, 0.0]},
        "sensor_noise_scale": {"k": 10.0},
        "wheel_torque_limit": {"max_torque_Nm": 1e-4},
        "mtq_axis_off": {"axis": "x"},
        "ppu_voltage_limit": {"max_voltage_V": 500.0},
        "cog_shift": {"dr_B_m": [0.0, 0.0, 0.01]},
        "density_scale": {"k": 3.0},
        "bus_drop": {"rate": 0.1},
        "bus_corrupt": {"rate": 0.1},
        "uart_byte_errors": {"rate": 1e-3},
    }
    sensor_first = {"sensor_off": "mpu3300", "sensor_stuck": "mpu3300",
                    "sensor_bias": "mpu3300", "sensor_noise_scale": "mpu3300",
                    "sensor_invalid_frames": "m315"}
    plan = []
    for kind, spec in KINDS.items():
        target = _first_target(harness, kind, spec, sensor_first.get(kind))
        if target is None:
            continue
        plan.append(Fault.make(kind, target, start_s, duration_s, f"c_{kind}",
                               **examples.get(kind, {})))
    return plan


def _first_target(harness: Any, kind: str, spec: KindSpec, prefer: str | None) -> str | None:
    if spec.targets in (SPACECRAFT, ATMOSPHERE):
        return spec.targets
    if spec.targets in ("can", "uart"):
        fits = ("can",) if spec.targets == "can" else ("uart",)
        return next((n for n, b in harness.buses.items() if b.type in fits), None)
    kinds = TARGET_DEVICE_KINDS[spec.targets]
    devs = [d for d in harness.devices.values() if d.kind in kinds]
    if prefer is not None:
        devs.sort(key=lambda d: d.kind != prefer)
    return devs[0].name if devs else None


__all__ = [
    "ACK_KEY", "INJECT_KEY", "KINDS", "BusAction", "BusFaults", "DelayLine", "Fault", "FaultError",
    "FaultInjector",
    "FaultSchedule", "FaultState", "InjectionRecord", "KindSpec", "ParamSpec", "PpuState",
    "WheelLimits", "apply_dipole", "apply_sensor", "babble_frames", "bus_action",
    "campaign_plan", "changes_at", "check_params", "check_target", "cog_shift",
    "density_scale", "describe_kinds", "noise_factor", "parse_request", "ppu_limits",
    "sensor_frame_bytes", "uart_bytes", "wheel_limits",
]

