"""Spacecraft side of the MAVLink 2 link: telemetry downlink, verified command uplink.

:class:`SpacecraftLink` is called by the FSW process once per cycle:

* :meth:`SpacecraftLink.publish` maps a :mod:`vleo_hil.messages` message to
  MAVLink (:mod:`fsw.comms.tm_map`) and sends it to the ground,
* :meth:`SpacecraftLink.heartbeat` sends HEARTBEAT and the VLEO_LINK counters,
* :meth:`SpacecraftLink.poll_commands` returns the verified commands
  (non-blocking): every uplink frame must carry a valid MAVLink 2 signature
  with the shared key, a timestamp newer than the last one of its stream, and
  commands must pass the dictionary's range check. Rejections are counted,
  answered with STATUSTEXT security events (and COMMAND_ACK DENIED for range
  failures) and never reach the FSW,
* :meth:`SpacecraftLink.ack` sends COMMAND_ACK.

Link emulation (:class:`LinkEmulation`): station visibility from the latest
OrbitEstimate, downlink loss and latency. During loss of signal frames go to a
store and are downlinked at the next contact, oldest first.

No clock is read: the link's time is the newest ``t_ns`` it has been given.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from fsw.comms.downlink_log import DownlinkLog
from fsw.comms.store import FrameStore
from fsw.comms.tm_map import TelemetryMapper
from icd import dialect, signing
from icd import teledict as td
from icd.events import FswEvent, mav_values
from vleo_hil import messages as m
from vleo_hil.gnc.visibility import DEFAULT_EPOCH, Station

MAV_COMP_ID_AUTOPILOT1 = 1
#: uplink receive buffer: a burst of junk between two polls must not push a command out
#: (the kernel doubles it and caps it at net.core.rmem_max; drops are counted anyway)
UPLINK_RCVBUF_BYTES = 1 << 21
#: datagrams read per poll at most, so that a flood cannot hold the FSW cycle
UPLINK_DATAGRAMS_PER_POLL = 4096
_SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)  # Linux: drop count as ancillary data


@dataclass(frozen=True)
class LinkEmulation:
    """Optional link emulation.

    ``station`` None = always in contact. ``loss_prob`` is the probability that
    a downlink frame is lost (seeded, reproducible); ``uplink_loss_prob`` the same
    for uplink frames. ``latency_ns`` delays downlink frames in simulation time.
    """

    station: Station | None = field(default_factory=Station)
    latency_ns: int = 0
    loss_prob: float = 0.0
    uplink_loss_prob: float = 0.0
    seed: int = 0
    store_capacity: int = 1_000_000
    backlog_per_call: int = 200

    def __post_init__(self) -> None:
        for name in ("loss_prob", "uplink_loss_prob"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"LinkEmulation.{name} {p} outside [0, 1]")
        if self.latency_ns < 0:
            raise ValueError(f"LinkEmulation.latency_ns {self.latency_ns} is negative")
        if self.backlog_per_call < 1:
            raise ValueError("LinkEmulation.backlog_per_call must be >= 1")


@dataclass(frozen=True)
class LinkConfig:
    """Addresses, signing key and identity of the spacecraft side of the link."""

    ground_addr: tuple[str, int] = ("127.0.0.1", 14550)  # where the FSW sends telemetry
    listen_addr: tuple[str, int] = ("127.0.0.1", 14551)  # where the FSW receives commands
    key_file: Path | None = None  # signing key (32 bytes hex or raw); None = signing off
    #: persisted replay floor (fsw.comms.signing.ReplayFloor); None = beside the key file
    replay_floor_file: Path | None = None
    system_id: int = 1
    component_id: int = MAV_COMP_ID_AUTOPILOT1
    epoch_utc: datetime = DEFAULT_EPOCH  # run epoch: t_ns = 0 (for ECEF/geodetic output)
    emulation: LinkEmulation | None = None
    # Downlink log (fsw.comms.downlink_log): every frame made, with its fate; None = off.
    sent_log: Path | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.system_id <= 255:
            raise ValueError(f"LinkConfig.system_id {self.system_id} outside 1..255")


@dataclass(frozen=True)
class GroundCommand:
    """A verified, range-checked command from the ground.

    ``name`` is the dictionary name (``SET_MODE``, ``THRUSTER_ENABLE``,
    ``SET_VOLTAGE``, ``SET_ORBIT_TARGET``, ``PING``); ``args`` its parameters by
    name in their units (``args["voltage_V"]``); ``params`` the raw
    COMMAND_LONG param1..7. For SET_MODE, :attr:`mode` gives the target
    :class:`vleo_hil.messages.Mode`.
    """

    name: str  # or "PARAM_SET" with args {param_name: new value}
    mav_cmd: int
    args: dict[str, float]
    params: tuple[float, ...]
    hazardous: bool
    source_system: int
    source_component: int
    confirmation: int = 0
    signed: bool = True

    @property
    def mode(self) -> m.Mode:
        """Target mode of a SET_MODE command."""
        if self.name != "SET_MODE":
            raise ValueError(f"{self.name} is not a SET_MODE command")
        return m.Mode(int(self.args["mode"]))


class SpacecraftLink:
    """The FSW's end of the MAVLink link (see the module docstring).

    Not thread-safe: call it from the FSW's cycle only. Raises ``OSError`` if
    ``listen_addr`` is taken, :class:`fsw.comms.signing.SigningKeyError` for a bad key file.
    """

    def __init__(self, cfg: LinkConfig) -> None:
        self.cfg = cfg
        self._ml = dialect.load()
        self._mav = self._ml.MAVLink(None, srcSystem=cfg.system_id,
                                     srcComponent=cfg.component_id)
        self._map = TelemetryMapper(self._ml, self._mav, cfg.epoch_utc)
        key = signing.read_key(cfg.key_file) if cfg.key_file is not None else None
        self._verifier: signing.SignatureVerifier | None = None
        if key is not None:
            assert cfg.key_file is not None
            floor = signing.ReplayFloor(cfg.replay_floor_file
                                        or signing.floor_path(cfg.key_file))
            self._verifier = signing.SignatureVerifier(key, floor)
        self._emu = cfg.emulation
        self._rng = np.random.default_rng(self._emu.seed if self._emu else 0)
        self._store: FrameStore[tuple[int, bytes]] = FrameStore(
            self._emu.store_capacity if self._emu else 1)
        self._delayed: list[tuple[int, int, bytes]] = []  # (release t_ns, n, frame)
        self._t_ns = 0
        self._r_ECI_m: np.ndarray | None = None
        self._r_t_ns = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 21)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UPLINK_RCVBUF_BYTES)
        self.rcvbuf_bytes = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        try:  # the kernel then tells, with every datagram, how many it dropped so far
            self._sock.setsockopt(socket.SOL_SOCKET, _SO_RXQ_OVFL, 1)
            self._ovfl = True
        except OSError:
            self._ovfl = False
        self._sock.bind(cfg.listen_addr)
        self._sock.setblocking(False)
        self._closed = False
        self._log: DownlinkLog | None = None
        if cfg.sent_log is not None:
            self._log = DownlinkLog(cfg.sent_log, cfg.system_id, cfg.component_id)
        self._params: dict[str, list[float]] = {}  # name -> [value, lo, hi]
        self._stats: dict[str, int] = {
            "sent": 0, "sent_bytes": 0, "lost_emulated": 0, "stored": 0,
            "backlog_sent": 0, "commands_accepted": 0, "rejected_unsigned": 0,
            "rejected_badsig": 0, "rejected_replay": 0, "rejected_range": 0,
            "rejected_unknown": 0, "uplink_frames": 0, "uplink_errors": 0,
            "uplink_dropped_los": 0, "acks_sent": 0, "security_events": 0, "send_errors": 0,
            "made": 0, "uplink_dropped": 0, "floor_write_errors": 0,
        }

    # ------------------------------------------------------------------ status
    @property
    def stats(self) -> dict[str, int]:
        """Counters (copy): sent, commands_accepted, rejected_* and link emulation."""
        s = dict(self._stats)
        s["backlog"] = len(self._store)
        s["dropped_overflow"] = self._store.dropped_overflow
        if self._verifier is not None:
            s["floor_write_errors"] = self._verifier.floor_write_errors
        return s

    @property
    def signing(self) -> bool:
        """True when uplink frames must carry a valid signature."""
        return self._verifier is not None

    @property
    def key_id(self) -> str:
        """Id of the signing key in use ("" when unsigned)."""
        return self._verifier.key_id if self._verifier is not None else ""

    @property
    def local_addr(self) -> tuple[str, int]:
        """Address the command socket is bound to (resolves port 0)."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    @property
    def in_contact(self) -> bool:
        """True when the emulated station sees the spacecraft (always without emulation)."""
        if self._emu is None or self._emu.station is None:
            return True
        if self._r_ECI_m is None:
            return False
        return self._emu.station.visible(self._r_ECI_m, self._r_t_ns, self.cfg.epoch_utc)

    # ------------------------------------------------------------------ downlink
    def publish(self, msg: m.Message) -> None:
        """Map ``msg`` to MAVLink and downlink it (or store it during LOS)."""
        if not isinstance(msg, m.Message):
            raise TypeError(f"publish expects a vleo_hil.messages.Message, got {msg!r}")
        self._advance(msg.t_ns)
        if isinstance(msg, m.OrbitEstimate):
            self._r_ECI_m = np.asarray(msg.r_ECI_m, dtype=float)
            self._r_t_ns = msg.t_ns
        for mm in self._map.map(msg):
            self._downlink(mm)

    def heartbeat(self, t_ns: int, mode: m.Mode) -> None:
        """HEARTBEAT (custom_mode = FSW mode) and the VLEO_LINK counters at ``t_ns``."""
        if isinstance(t_ns, bool) or not isinstance(t_ns, int) or t_ns < 0:
            raise ValueError(f"heartbeat t_ns must be a non-negative int, got {t_ns!r}")
        self._advance(t_ns)
        self._downlink(self._map.heartbeat(m.Mode(mode)))
        self._send_link_status()

    def _send_link_status(self) -> None:
        s = self._stats
        rej = (s["rejected_unsigned"] + s["rejected_badsig"] + s["rejected_replay"]
               + s["rejected_range"] + s["rejected_unknown"])
        u32 = 0xFFFFFFFF
        self._downlink(self._map.custom(
            "VLEO_LINK", self._t_ns, tx_count=(s["made"] + 1) & u32,
            backlog=len(self._store), dropped_overflow=self._store.dropped_overflow & u32,
            accepted=s["commands_accepted"] & u32,
            rejected_unsigned=s["rejected_unsigned"] & u32,
            rejected_badsig=s["rejected_badsig"] & u32,
            rejected_replay=s["rejected_replay"] & u32,
            rejected_range=(s["rejected_range"] + s["rejected_unknown"]) & u32,
            rejected_total=rej & u32, uplink_dropped=s["uplink_dropped"] & u32,
            uplink_errors=s["uplink_errors"] & u32, signing=int(self.signing),
            key_id=int(self.key_id or "0", 16)))

    def _advance(self, t_ns: int) -> None:
        if t_ns > self._t_ns:
            self._t_ns = t_ns
        if self._delayed:
            due = [(n, f) for (tr, n, f) in self._delayed if tr <= self._t_ns]
            self._delayed = [d for d in self._delayed if d[0] > self._t_ns]
            for n, f in due:
                self._emit(n, f)
        if self._emu is not None and len(self._store) and self.in_contact:
            for n, f in self._store.take(self._emu.backlog_per_call):
                self._stats["backlog_sent"] += 1
                if self._log is not None:
                    self._log.event("backlog", n, self._t_ns)
                self._transmit(n, f)

    def _downlink(self, mm: Any) -> None:
        frame = bytes(mm.pack(self._mav))
        self._mav.seq = (self._mav.seq + 1) & 0xFF  # pymavlink only advances it in send()
        n = self._stats["made"]
        self._stats["made"] += 1
        # Stored during LOS, and behind a backlog (to keep the order: backlog first).
        stored = self._emu is not None and (len(self._store) > 0 or not self.in_contact)
        if self._log is not None:
            self._log.made(n, frame, self._t_ns, stored)
        if stored:
            dropped = self._store.put((n, frame))
            self._stats["stored"] += 1
            if dropped is not None and self._log is not None:
                self._log.event("overflow", dropped[0], self._t_ns)
            return
        self._transmit(n, frame)

    def _transmit(self, n: int, frame: bytes) -> None:
        if self._emu is not None and self._emu.latency_ns > 0:
            self._delayed.append((self._t_ns + self._emu.latency_ns, n, frame))
            return
        self._emit(n, frame)

    def _emit(self, n: int, frame: bytes) -> None:
        if self._emu is not None and self._emu.loss_prob > 0.0 and \
                self._rng.random() < self._emu.loss_prob:
            self._stats["lost_emulated"] += 1
            if self._log is not None:
                self._log.event("lost_emulated", n, self._t_ns)
            return
        try:
            self._sock.sendto(frame, self.cfg.ground_addr)
        except (BlockingIOError, ConnectionRefusedError):
            self._stats["send_errors"] += 1  # nobody listening / buffer full: frame lost
            if self._log is not None:
                self._log.event("send_error", n, self._t_ns)
            return
        self._stats["sent"] += 1
        self._stats["sent_bytes"] += len(frame)

    # ------------------------------------------------------------------ parameters
    def define_params(self, table: dict[str, tuple[float, float, float]]) -> None:
        """Declare on-board parameters ``name -> (value, lo, hi)`` for the PARAM_* protocol.

        The ground reads them with PARAM_REQUEST_LIST/READ; a signed PARAM_SET inside
        [lo, hi] updates the value, is answered with PARAM_VALUE and is returned by
        :meth:`poll_commands` as ``GroundCommand(name="PARAM_SET", args={name: value})``
        for the FSW to apply. Names are at most 16 characters.
        """
        for name, (v, lo, hi) in table.items():
            if not name or len(name) > 16 or not name.isascii():
                raise ValueError(f"parameter name {name!r}: 1-16 ASCII characters")
            if not (lo <= v <= hi):
                raise ValueError(f"parameter {name}: value {v} outside [{lo}, {hi}]")
            self._params[name] = [float(v), float(lo), float(hi)]

    @property
    def params(self) -> dict[str, float]:
        """Current parameter values."""
        return {k: v[0] for k, v in self._params.items()}

    def _param_value(self, name: str) -> None:
        names = list(self._params)
        self._downlink(self._mav.param_value_encode(
            name.encode("ascii"), self._params[name][0], self._ml.MAV_PARAM_TYPE_REAL32,
            len(names), names.index(name)))

    @staticmethod
    def _param_id(raw: Any) -> str:
        return raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)

    def _handle_param(self, mm: Any, mtype: str) -> GroundCommand | None:
        if mtype == "PARAM_REQUEST_LIST":
            for name in self._params:
                self._param_value(name)
            return None
        if mtype == "PARAM_REQUEST_READ":
            name = self._param_id(mm.param_id)
            names = list(self._params)
            if mm.param_index >= 0 and mm.param_index < len(names):
                name = names[mm.param_index]
            if name in self._params:
                self._param_value(name)
            return None
        # PARAM_SET
        name = self._param_id(mm.param_id)
        if name not in self._params:
            self._stats["rejected_unknown"] += 1
            self._downlink(self._map.statustext(self._ml.MAV_SEVERITY_WARNING,
                                                f"unknown parameter {name}"))
            return None
        _, lo, hi = self._params[name]
        new = float(mm.param_value)
        if not (lo <= new <= hi):  # also false for NaN
            self._stats["rejected_range"] += 1
            self._security_event(f"range PARAM_SET {name}")
            self._downlink(self._map.statustext(
                self._ml.MAV_SEVERITY_WARNING, f"{name} {new:g} outside [{lo:g}, {hi:g}]"))
            self._param_value(name)  # the protocol answers with the unchanged value
            return None
        self._params[name][0] = new
        self._param_value(name)
        self._stats["commands_accepted"] += 1
        return GroundCommand("PARAM_SET", self._ml.MAVLINK_MSG_ID_PARAM_SET, {name: new},
                             (new,), False, mm.get_srcSystem(), mm.get_srcComponent(), 0,
                             self._verifier is not None)

    # ------------------------------------------------------------------ uplink
    def _security_event(self, text: str) -> None:
        self._stats["security_events"] += 1
        self._downlink(self._map.statustext(self._ml.MAV_SEVERITY_ALERT, f"SEC {text}"))

    def _recv(self) -> bytes | None:
        """One datagram (None: nothing waiting); updates the kernel drop count."""
        while True:
            try:
                if not self._ovfl:
                    return self._sock.recv(65535)
                data, anc, _flags, _addr = self._sock.recvmsg(65535, socket.CMSG_SPACE(4))
            except (BlockingIOError, InterruptedError):
                return None
            except ConnectionRefusedError:
                continue
            for level, typ, payload in anc:
                if level == socket.SOL_SOCKET and typ == _SO_RXQ_OVFL and len(payload) >= 4:
                    # cumulative for the socket's life (uint32)
                    self._stats["uplink_dropped"] = int.from_bytes(payload[:4], "little")
            return data

    def _parse(self, data: bytes) -> list[Any] | None:
        """Frames of one datagram, by a parser of its own (None: no valid frame).

        A new parser per datagram: the bytes a datagram leaves (a truncated frame, junk)
        never reach the next one, so no datagram can spoil the commands that follow."""
        rx = self._ml.MAVLink(None, srcSystem=self.cfg.system_id,
                              srcComponent=self.cfg.component_id)
        rx.robust_parsing = True
        try:
            msgs = rx.parse_buffer(data) or []
        except Exception:  # pymavlink raises bare MAVError/struct errors on junk
            return None
        good = [mm for mm in msgs if mm.get_type() != "BAD_DATA"]
        if not good:
            return None
        if len(good) < len(msgs) or rx.buf_len() > 0:
            self._stats["uplink_errors"] += 1  # valid frames with junk around them
        return good

    def poll_commands(self) -> list[GroundCommand]:
        """Read the pending uplink datagrams (at most ``UPLINK_DATAGRAMS_PER_POLL``);
        return the verified commands (non-blocking)."""
        out: list[GroundCommand] = []
        for _ in range(UPLINK_DATAGRAMS_PER_POLL):
            data = self._recv()
            if data is None:
                break
            if self._emu is not None:
                if not self.in_contact:
                    self._stats["uplink_dropped_los"] += 1
                    continue
                if self._emu.uplink_loss_prob > 0 and \
                        self._rng.random() < self._emu.uplink_loss_prob:
                    self._stats["uplink_dropped_los"] += 1
                    continue
            msgs = self._parse(data)
            if msgs is None:
                # No MAVLink frame in the datagram (no start byte, a truncated frame, a
                # bad CRC): counted, so that no bad input goes unseen.
                self._stats["uplink_errors"] += 1
                continue
            for mm in msgs:
                cmd = self._handle_uplink(mm)
                if cmd is not None:
                    out.append(cmd)
        return out

    def _handle_uplink(self, mm: Any) -> GroundCommand | None:
        mtype = mm.get_type()
        self._stats["uplink_frames"] += 1
        src = f"{mm.get_srcSystem()}/{mm.get_srcComponent()}"
        if self._verifier is not None:
            verdict = self._verifier.check(bytes(mm.get_msgbuf()))
            if verdict is not signing.Verdict.OK:
                self._stats[f"rejected_{verdict.value}"] += 1
                self._security_event(f"{verdict.value} {mtype} from {src}")
                return None
        if mtype in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            if mm.target_system not in (0, self.cfg.system_id):
                return None
            return self._handle_param(mm, mtype)
        if mtype != "COMMAND_LONG":
            return None  # ground HEARTBEAT etc.: authenticated, nothing to do
        if mm.target_system not in (0, self.cfg.system_id):
            return None
        cdef = td.COMMAND_BY_ID.get(mm.command)
        params = (mm.param1, mm.param2, mm.param3, mm.param4, mm.param5, mm.param6,
                  mm.param7)
        if cdef is None:
            self._stats["rejected_unknown"] += 1
            self._send_ack(mm.command, self._ml.MAV_RESULT_UNSUPPORTED, mm.get_srcSystem(),
                           mm.get_srcComponent())
            return None
        try:
            args = cdef.check(params)
        except td.DictionaryError as exc:
            self._stats["rejected_range"] += 1
            self._security_event(f"range {cdef.name}")
            self._downlink(self._map.statustext(self._ml.MAV_SEVERITY_WARNING,
                                                str(exc)[:50]))
            self._send_ack(mm.command, self._ml.MAV_RESULT_DENIED, mm.get_srcSystem(),
                           mm.get_srcComponent())
            return None
        self._stats["commands_accepted"] += 1
        # verified and range-checked: IN_PROGRESS now, the outcome with ack() after the step
        self._send_ack(mm.command, self._ml.MAV_RESULT_IN_PROGRESS, mm.get_srcSystem(),
                       mm.get_srcComponent())
        return GroundCommand(cdef.name, cdef.mav_cmd, args, tuple(float(p) for p in params),
                             cdef.hazardous, mm.get_srcSystem(), mm.get_srcComponent(),
                             mm.confirmation, self._verifier is not None)

    def _send_ack(self, command: int, result: int, sys_id: int, comp_id: int,
                  result_param2: int = 0) -> None:
        self._stats["acks_sent"] += 1
        self._downlink(self._mav.command_ack_encode(command, result, 100, result_param2,
                                                    sys_id, comp_id))

    def ack(self, cmd: GroundCommand, result: int, reason: str = "",
            mode: m.Mode | None = None) -> None:
        """Final COMMAND_ACK for ``cmd`` with a MAV_RESULT (0 accepted, 2 denied, 4 failed...).

        ``reason`` (why, or what came of it) goes down first as STATUSTEXT
        ``CMD <mav_cmd> <reason>``; ``mode`` (the mode after the command, for SET_MODE)
        rides in the ack's ``result_param2``. The ground joins both to the command.
        """
        if isinstance(result, bool) or not isinstance(result, int) or not 0 <= result <= 255:
            raise ValueError(f"ack result must be a MAV_RESULT integer, got {result!r}")
        if cmd.name == "PARAM_SET":
            return  # answered with PARAM_VALUE already (PARAM protocol has no ACK)
        if reason:
            sev = self._ml.MAV_SEVERITY_INFO if result == 0 else self._ml.MAV_SEVERITY_WARNING
            self._downlink(self._map.statustext(sev, f"CMD {cmd.mav_cmd} {reason}"))
        self._send_ack(cmd.mav_cmd, result, cmd.source_system, cmd.source_component,
                       -1 if mode is None else int(mode))

    def event(self, text: str, warning: bool = False) -> None:
        """A flight-software event as STATUSTEXT: MAVLink 2 chunks of 50 characters that
        share an ``id`` (1-65535, per event) and count up ``chunk_seq`` (the standard's
        long-text form; a ground that does not join them archives each chunk in order)."""
        sev = self._ml.MAV_SEVERITY_WARNING if warning else self._ml.MAV_SEVERITY_NOTICE
        raw = text.encode("ascii", "replace")
        self._event_id = getattr(self, "_event_id", 0) % 65535 + 1
        chunks = [raw[i:i + 50] for i in range(0, len(raw), 50)] or [b""]
        for k, chunk in enumerate(chunks[:255]):
            self._downlink(self._mav.statustext_encode(
                sev, chunk, self._event_id if len(chunks) > 1 else 0, k))

    def fsw_event(self, ev: FswEvent) -> None:
        """A typed FSW event: its text as STATUSTEXT (:meth:`event`, what any MAVLink
        ground shows), then VLEO_EVENT with its id, severity and field values."""
        self.event(ev.text, warning=ev.warning)
        self._downlink(self._mav.vleo_event_encode(
            self._t_ns, ev.id, int(ev.severity), mav_values(ev).encode()))

    def close(self) -> None:
        """Close the socket and the downlink log (idempotent). Frames still on board
        (store, latency line) are logged as ``unsent``."""
        if not self._closed:
            self._closed = True
            self._sock.close()
            if self._log is not None:
                for n, _f in self._store.drain():
                    self._log.event("unsent", n, self._t_ns)
                for _tr, n, _f in self._delayed:
                    self._log.event("unsent", n, self._t_ns)
                self._log.close()

    def __enter__(self) -> SpacecraftLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["GroundCommand", "LinkConfig", "LinkEmulation", "SpacecraftLink", "Station"]
