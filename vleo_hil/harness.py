"""The harness: one TOML file that says which device sits on which bus.

Both the simulator and the flight software load the same harness, so moving a
device from one bus to another is a configuration change, not a code change.
The loader checks everything it can at load time and reports the problem with
the file, line and key, e.g.::

    harness.toml:42: devices.wheel_3.bus: unknown bus 'can1' (buses: can0, zenoh)

A default harness ships in the package (``vleo_hil/data/harness_default.toml``).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from datetime import datetime
from importlib import resources
from pathlib import Path
from typing import Any

import can

from vleo_hil.clock import NS_PER_S, parse_utc, seconds_to_ns
from vleo_hil.textload import NestingError, loads_toml

DEVICE_KINDS: dict[str, str] = {
    "mpu3300": "gyro (InvenSense MPU-3300 on an IMU node)",
    "twinkle": "star tracker (arcsec Twinkle)",
    "gsw600": "reaction wheel (GomSpace NanoTorque GSW-600)",
    "gst600": "magnetorquer (GomSpace NanoTorque GST-600)",
    "fss": "fine sun sensor (GomSpace NanoSense FSS)",
    "m315": "magnetometer (GomSpace NanoSense M315)",
    "ppu": "thruster power processing unit",
    "oem719": "GPS receiver (NovAtel OEM719)",
}
BUS_TYPES = ("can", "zenoh", "uart")
#: CAN interfaces: python-can's own list (socketcan, pcan, kvaser, slcan, gs_usb, virtual,
#: ... and "zenoh", the Zenoh-carried bus this package registers as a python-can plugin)
CAN_INTERFACES: tuple[str, ...] = tuple(sorted(can.interfaces.VALID_INTERFACES | {"zenoh"}))
UART_INTERFACES = ("pty", "serial", "zenoh")
#: Bus types each device kind can sit on: CSP/rparam devices need packets (CAN or
#: Zenoh); the UART devices have a byte-stream framing (SLIP, OEM7) and also run
#: on packet links.
KIND_BUS_TYPES: dict[str, tuple[str, ...]] = {
    "mpu3300": ("can", "zenoh"), "gsw600": ("can", "zenoh"), "gst600": ("can", "zenoh"),
    "fss": ("can", "zenoh"), "m315": ("can", "zenoh"), "ppu": ("can", "zenoh"),
    "twinkle": ("uart", "can", "zenoh"), "oem719": ("uart", "zenoh"),
}
#: Real-time time sources of the FSW clock: the simulator's SimTime edges (a bench's time
#: message + PPS) or the GPS receiver's time (the OBC case: OEM7 log time).
TIME_SOURCES = ("sim", "gps")
#: Kinds whose samples are in a sensor frame S mounted on the body by ``q_B2S``.
MOUNTED_KINDS = ("twinkle", "fss", "m315")


#: Named wing layouts of the reference platform (docs/model.md section 1); their geometry
#: and aerodynamic table files are listed in sim_server/aero/layouts.py.
WING_LAYOUTS = ("symmetric", "wings_up")
DEFAULT_WING_LAYOUT = "symmetric"


class HarnessError(ValueError):
    """A harness file is invalid; the message names file, line, key and problem."""


@dataclass(frozen=True, slots=True)
class BusSpec:
    name: str
    type: str
    interface: str = ""
    channel: str = ""
    bitrate_bps: int = 1_000_000
    device_path: str = ""
    baud: int = 115200


@dataclass(frozen=True, slots=True)
class DeviceSpec:
    name: str
    kind: str
    bus: str
    rate_Hz: float
    address: int | None = None
    period_ns: int = 0
    #: mounting of the sensor frame: ``v_S = rotate(q_B2S, v_B)`` (scalar first)
    q_B2S: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    #: instance number among the devices of its kind, 1-based in harness order (wheel
    #: 1..4, star tracker 1..2, ...): assigned here once, used by the drivers, the
    #: emulators, the FSW's watchdog keys and the messages' ``wheel_id``/``tracker_id``
    index: int = 1


@dataclass(frozen=True, slots=True)
class Harness:
    path: str
    epoch_utc: datetime
    step_ns: int
    seed: int
    zenoh_endpoint: str
    fsw_address: int
    fsw_rate_Hz: float
    control_rate_Hz: float
    mavlink_port: int
    fsw_command_port: int
    http_port: int
    buses: dict[str, BusSpec] = field(default_factory=dict)
    devices: dict[str, DeviceSpec] = field(default_factory=dict)
    #: wing layout of the spacecraft the simulator flies (one of WING_LAYOUTS)
    layout: str = DEFAULT_WING_LAYOUT
    #: real time: what the FSW's clock is disciplined to (:data:`TIME_SOURCES`)
    time_source: str = "sim"
    #: MAVLink addresses: the ground station's (telemetry goes there) and the FSW's
    #: (commands go there); loopback unless the two run on different hosts
    ground_host: str = "127.0.0.1"
    fsw_host: str = "127.0.0.1"

    def devices_on(self, bus: str) -> list[DeviceSpec]:
        return [d for d in self.devices.values() if d.bus == bus]

    def devices_of(self, kind: str) -> list[DeviceSpec]:
        return [d for d in self.devices.values() if d.kind == kind]

    def with_overrides(self, **changes: Any) -> Harness:
        import dataclasses

        return dataclasses.replace(self, **changes)


def default_harness_path() -> Path:
    return Path(str(resources.files("vleo_hil") / "data" / "harness_default.toml"))


class _Locator:
    """Finds the line of ``table.key`` in the TOML text for error messages."""

    _header = re.compile(r"^\s*\[+\s*([^\]]+?)\s*\]+\s*(#.*)?$")
    _key = re.compile(r"^\s*([A-Za-z0-9_\-\"']+)\s*=")

    def __init__(self, text: str, path: str) -> None:
        self.path = path
        self.lines: dict[str, int] = {}
        table = ""
        for no, line in enumerate(text.splitlines(), start=1):
            if m := self._header.match(line):
                table = m.group(1).replace('"', "").replace("'", "")
                self.lines.setdefault(table, no)
            elif m := self._key.match(line):
                key = m.group(1).strip("\"'")
                self.lines.setdefault(f"{table}.{key}" if table else key, no)

    def error(self, dotted: str, problem: str) -> HarnessError:
        parts = dotted.split(".")
        line = None
        while parts and line is None:
            line = self.lines.get(".".join(parts))
            parts.pop()
        where = f"{self.path}:{line}" if line is not None else self.path
        return HarnessError(f"{where}: {dotted}: {problem}")


def _get(
    loc: _Locator, table: dict[str, Any], prefix: str, key: str, typ: type | tuple[type, ...],
    default: Any = ..., check: Any = None,
) -> Any:
    dotted = f"{prefix}.{key}" if prefix else key
    if key not in table:
        if default is ...:
            raise loc.error(dotted, "missing required key")
        return default
    v = table[key]
    types = typ if isinstance(typ, tuple) else (typ,)
    if isinstance(v, bool) and bool not in types:
        raise loc.error(dotted, f"expected {'/'.join(t.__name__ for t in types)}, got {v!r}")
    if not isinstance(v, types):
        raise loc.error(dotted, f"expected {'/'.join(t.__name__ for t in types)}, got {v!r}")
    if isinstance(v, float) and not math.isfinite(v):
        raise loc.error(dotted, f"non-finite value {v!r}")
    if check is not None:
        problem = check(v)
        if problem:
            raise loc.error(dotted, problem)
    return v


def _no_extra(loc: _Locator, table: dict[str, Any], prefix: str, allowed: set[str]) -> None:
    for k in table:
        if k not in allowed:
            raise loc.error(
                f"{prefix}.{k}" if prefix else k,
                f"unknown key (allowed: {', '.join(sorted(allowed))})",
            )


def _positive(v: float) -> str | None:
    return None if v > 0 else f"must be positive, got {v}"


MIN_RATE_HZ = 1.0 / 86400.0  # one sample a day: slower is a typo, and would overflow


def _rate(v: float) -> str | None:
    if not v >= MIN_RATE_HZ:
        return f"must be at least {MIN_RATE_HZ:.3g} Hz (one a day), got {v}"
    if v > 1e6:
        return f"must be at most 1 MHz, got {v}"
    return None


def _period_ns(loc: _Locator, dotted: str, rate: float, step_ns: int, step_s: float) -> int:
    period_ns = round(NS_PER_S / rate)
    if period_ns % step_ns:
        raise loc.error(dotted, f"period {1 / rate:g} s is not a multiple of "
                        f"run.step_s = {step_s} s")
    return period_ns


def _port(v: int) -> str | None:
    return None if 0 <= v <= 65535 else f"not a port number: {v}"


def _mounting(loc: _Locator, d: dict[str, Any], pre: str,
              kind: str) -> tuple[float, float, float, float]:
    """``q_B2S`` of a mounted sensor: 4 finite numbers of unit norm (±1e-6), normalised."""
    if "q_B2S" not in d:
        return (1.0, 0.0, 0.0, 0.0)
    dotted = f"{pre}.q_B2S"
    if kind not in MOUNTED_KINDS:
        raise loc.error(dotted, f"a {kind} has no sensor frame to mount "
                        f"(only {', '.join(MOUNTED_KINDS)})")
    q = d["q_B2S"]
    if (not isinstance(q, list) or len(q) != 4
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in q)):
        raise loc.error(dotted, f"expected 4 numbers [w, x, y, z], got {q!r}")
    if not all(math.isfinite(x) for x in q):
        raise loc.error(dotted, f"non-finite component in {q!r}")
    n = math.sqrt(sum(x * x for x in q))
    if abs(n - 1.0) > 1e-6:
        raise loc.error(dotted, f"not a unit quaternion (norm {n:.9g})")
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def uart_device_path(spec: BusSpec, zenoh_endpoint: str) -> str:
    """Where the FSW opens a UART bus: ``device`` of the harness, or for an emulated
    pty without one, a symlink ``<base>/vleo-hil-<uid>/<endpoint>-<bus>`` the simulator
    creates (the endpoint's port is unique per run). ``<base>`` is the user's private
    ``$XDG_RUNTIME_DIR`` when there is one, else the temporary directory; either way
    the ``vleo-hil-<uid>`` directory must be ours and mode 0700, or the run stops
    (:func:`drivers.uart.pty_link.private_dir`)."""
    if spec.device_path:
        return spec.device_path
    import os
    import tempfile

    tag = re.sub(r"[^A-Za-z0-9]+", "_", zenoh_endpoint).strip("_")
    run = os.environ.get("XDG_RUNTIME_DIR", "")
    base = Path(run) if run and Path(run).is_dir() and Path(run).stat().st_uid == os.getuid() \
        else Path(tempfile.gettempdir())
    return str(base / f"vleo-hil-{os.getuid()}" / f"{tag}-{spec.name}")


def _ipv4(v: str) -> str | None:
    import ipaddress

    try:
        ipaddress.IPv4Address(v)
    except ValueError:
        return f"not an IPv4 address: {v!r}"
    return None


def load_harness(path: str | Path | None = None) -> Harness:
    """Load and check a harness file (the packaged default when ``path`` is None)."""
    p = Path(path) if path is not None else default_harness_path()
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise HarnessError(f"{p}: cannot read harness: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise HarnessError(f"{p}: not a UTF-8 text file (byte {exc.start}): "
                           f"{exc.reason}") from None
    return parse_harness(text, str(p))


def parse_harness(text: str, path: str = "<harness>") -> Harness:
    """Parse harness TOML text; raises :class:`HarnessError` with file:line."""
    try:
        doc = loads_toml(text)
    except tomllib.TOMLDecodeError as exc:
        raise HarnessError(f"{path}: invalid TOML: {exc}") from None
    except NestingError as exc:
        raise HarnessError(f"{path}: {exc}") from None
    loc = _Locator(text, path)
    _no_extra(loc, doc, "", {"run", "spacecraft", "zenoh", "fsw", "ground", "buses",
                             "devices"})
    for section in ("run", "buses", "devices"):
        if section not in doc:
            raise loc.error(section, "missing required table")
        if not isinstance(doc[section], dict):
            raise loc.error(section, "must be a table")

    run = doc["run"]
    _no_extra(loc, run, "run", {"epoch_utc", "step_s", "seed"})
    epoch_raw = _get(loc, run, "run", "epoch_utc", (str, datetime))
    try:
        epoch = parse_utc(epoch_raw)
    except ValueError as exc:
        raise loc.error("run.epoch_utc", str(exc)) from None
    step_s = _get(loc, run, "run", "step_s", (int, float),
                  check=lambda v: None if 0 < v <= 60 else f"must be in (0, 60] s, got {v}")
    step_ns = seconds_to_ns(float(step_s))
    if step_ns < 1_000_000:
        raise loc.error("run.step_s", f"step below 1 ms is not supported: {step_s}")
    seed = _get(loc, run, "run", "seed", int, default=0,
                check=lambda v: None if 0 <= v < 2**63 else f"must be in [0, 2**63), got {v}")

    sc = doc.get("spacecraft", {})
    if not isinstance(sc, dict):
        raise loc.error("spacecraft", "must be a table")
    _no_extra(loc, sc, "spacecraft", {"layout"})
    layout = _get(loc, sc, "spacecraft", "layout", str, default=DEFAULT_WING_LAYOUT,
                  check=lambda v: None if v in WING_LAYOUTS
                  else f"unknown layout {v!r} (layouts: {', '.join(WING_LAYOUTS)})")

    zen = doc.get("zenoh", {})
    _no_extra(loc, zen, "zenoh", {"endpoint"})
    endpoint = _get(loc, zen, "zenoh", "endpoint", str, default="tcp/127.0.0.1:7447",
                    check=lambda v: None if re.fullmatch(r"(tcp|udp|tls|quic)/[^\s]+:\d+", v)
                    else f"not a Zenoh endpoint like tcp/127.0.0.1:7447: {v!r}")

    fsw = doc.get("fsw", {})
    _no_extra(loc, fsw, "fsw", {"csp_address", "rate_Hz", "control_rate_Hz", "time_source"})
    time_source = _get(loc, fsw, "fsw", "time_source", str, default="sim",
                       check=lambda v: None if v in TIME_SOURCES else
                       f"one of {', '.join(TIME_SOURCES)}, got {v!r}")
    fsw_address = _get(loc, fsw, "fsw", "csp_address", int, default=1,
                       check=lambda v: None if 0 <= v <= 31 else f"CSP address 0..31, got {v}")
    fsw_rate = float(_get(loc, fsw, "fsw", "rate_Hz", (int, float), default=10.0,
                          check=_rate))
    ctrl_rate = float(_get(loc, fsw, "fsw", "control_rate_Hz", (int, float), default=1.0,
                           check=_rate))
    fsw_period = _period_ns(loc, "fsw.rate_Hz", fsw_rate, step_ns, step_s)
    if round(NS_PER_S / ctrl_rate) % fsw_period:
        raise loc.error("fsw.control_rate_Hz", f"period {1 / ctrl_rate:g} s is not a multiple "
                        f"of the FSW base period {1 / fsw_rate:g} s")

    gnd = doc.get("ground", {})
    _no_extra(loc, gnd, "ground", {"mavlink_port", "fsw_command_port", "http_port", "host",
                                   "fsw_host"})
    mav_port = _get(loc, gnd, "ground", "mavlink_port", int, default=14550, check=_port)
    cmd_port = _get(loc, gnd, "ground", "fsw_command_port", int, default=14551, check=_port)
    http_port = _get(loc, gnd, "ground", "http_port", int, default=8080, check=_port)
    ground_host = _get(loc, gnd, "ground", "host", str, default="127.0.0.1", check=_ipv4)
    fsw_host = _get(loc, gnd, "ground", "fsw_host", str, default="127.0.0.1", check=_ipv4)

    buses: dict[str, BusSpec] = {}
    for name, b in doc["buses"].items():
        pre = f"buses.{name}"
        if not isinstance(b, dict):
            raise loc.error(pre, "must be a table")
        btype = _get(loc, b, pre, "type", str, check=lambda v: None if v in BUS_TYPES
                     else f"unknown bus type {v!r} (one of {', '.join(BUS_TYPES)})")
        if btype == "can":
            _no_extra(loc, b, pre, {"type", "interface", "channel", "bitrate_bps"})
            iface = _get(loc, b, pre, "interface", str, check=lambda v: None
                         if v in CAN_INTERFACES else
                         f"unknown CAN interface {v!r} (one of {', '.join(CAN_INTERFACES)})")
            channel = _get(loc, b, pre, "channel", str, default=name)
            bitrate = _get(loc, b, pre, "bitrate_bps", int, default=1_000_000, check=_positive)
            buses[name] = BusSpec(name, btype, iface, channel, bitrate)
        elif btype == "uart":
            _no_extra(loc, b, pre, {"type", "interface", "device", "baud"})
            iface = _get(loc, b, pre, "interface", str, default="pty",
                         check=lambda v: None if v in UART_INTERFACES
                         else f"unknown UART interface {v!r} (pty, serial or zenoh)")
            dev = _get(loc, b, pre, "device", str, default="")
            baud = _get(loc, b, pre, "baud", int, default=115200, check=_positive)
            buses[name] = BusSpec(name, btype, iface, name, 0, dev, baud)
        else:
            _no_extra(loc, b, pre, {"type"})
            buses[name] = BusSpec(name, btype)

    devices: dict[str, DeviceSpec] = {}
    seen_addr: dict[tuple[str, int], str] = {}
    per_kind: dict[str, int] = {}
    for name, d in doc["devices"].items():
        pre = f"devices.{name}"
        if not isinstance(d, dict):
            raise loc.error(pre, "must be a table")
        _no_extra(loc, d, pre, {"kind", "bus", "address", "rate_Hz", "q_B2S"})
        kind = _get(loc, d, pre, "kind", str, check=lambda v: None if v in DEVICE_KINDS
                    else f"unknown device kind {v!r} (one of {', '.join(DEVICE_KINDS)})")
        fits = [n for n, b in buses.items() if b.type in KIND_BUS_TYPES[kind]]
        bus = _get(loc, d, pre, "bus", str, check=lambda v, fits=fits: None if v in buses
                   else f"unknown bus {v!r} (buses: {', '.join(fits)})")
        if buses[bus].type not in KIND_BUS_TYPES[kind]:
            raise loc.error(f"{pre}.bus", f"a {kind} cannot sit on {buses[bus].type} bus "
                            f"{bus} (needs {' or '.join(KIND_BUS_TYPES[kind])})")
        if buses[bus].type == "uart":
            other_uart = next((o.name for o in devices.values() if o.bus == bus), None)
            if other_uart:
                raise loc.error(f"{pre}.bus", f"UART {bus} already carries {other_uart} "
                                "(a UART is point to point: one device each)")
        q_B2S = _mounting(loc, d, pre, kind)
        rate = float(_get(loc, d, pre, "rate_Hz", (int, float), check=_rate))
        period_ns = _period_ns(loc, f"{pre}.rate_Hz", rate, step_ns, step_s)
        addr = None
        if buses[bus].type == "can":
            addr = _get(loc, d, pre, "address", int,
                        check=lambda v: None if 0 <= v <= 31 else f"CSP address 0..31, got {v}")
            if addr == fsw_address:
                raise loc.error(f"{pre}.address", f"address {addr} is the flight computer's")
            other = seen_addr.get((bus, addr))
            if other:
                raise loc.error(f"{pre}.address", f"address {addr} on {bus} is already "
                                f"used by {other}")
            seen_addr[(bus, addr)] = name
        elif "address" in d:
            raise loc.error(f"{pre}.address", f"bus {bus} ({buses[bus].type}) has no addresses")
        per_kind[kind] = per_kind.get(kind, 0) + 1
        devices[name] = DeviceSpec(name, kind, bus, rate, addr, period_ns, q_B2S,
                                   per_kind[kind])

    return Harness(
        path=path, epoch_utc=epoch, step_ns=step_ns, seed=seed, zenoh_endpoint=endpoint,
        fsw_address=fsw_address, fsw_rate_Hz=fsw_rate, control_rate_Hz=ctrl_rate,
        mavlink_port=mav_port, fsw_command_port=cmd_port, http_port=http_port,
        buses=buses, devices=devices, layout=layout, time_source=time_source,
        ground_host=ground_host, fsw_host=fsw_host,
    )
