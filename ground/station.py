"""Ground station logic: MAVLink ingest, gap accounting, alarms, commanding.

:class:`GroundStation` owns the MAVLink UDP socket. :meth:`GroundStation.poll`
reads pending datagrams, decodes them with the vleo-hil dialect, turns fields
into dictionary samples (:mod:`ground.teledict`), checks limits, accounts
sequence gaps and stores everything in the :class:`ground.archive.Archive`.
:meth:`GroundStation.send_command` validates, signs and uplinks COMMAND_LONG;
COMMAND_ACKs update the command history. :meth:`GroundStation.snapshot` gives
the console its view (thread-safe).

Time: samples carry the simulation time of their message (``t_ns`` of custom
messages, ``time_boot_ms``/``time_usec`` of standard ones, unwrapped against the
newest sample time); frames without a time take the newest sample time. The
receive stamp is the receive index. Wall time (ground.wallclock) is used only
for link staleness, command time-outs and the signing timestamp.
"""

from __future__ import annotations

import json
import math
import socket
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import numpy as np

from ground import wallclock
from ground.alarms import AlarmTable
from ground.archive import Archive
from icd import dialect, events
from icd import teledict as td
from icd.signing import key_id as signing_key_id
from vleo_hil.gnc import geo
from vleo_hil.gnc.visibility import DEFAULT_EPOCH, Pass, Station, predict_passes
from vleo_hil.messages import Mode

MAV_COMP_ID_MISSIONPLANNER = 190
_MS32 = 1 << 32
MAV_RESULT_IN_PROGRESS = 5
_MODE_NAMES = tuple(x.name for x in sorted(Mode, key=int))
#: downlink time checks: a time beyond this is no simulation time of a run
T_MAX_NS = 100 * 365 * 86_400 * 10**9
#: and a frame may not be further ahead of the newest sample than this (one LOS gap
#: of the emulated link is ~1.5 h; a day keeps far-future re-stamping out)
T_AHEAD_MAX_NS = 86_400 * 10**9
_MAV_STATE_MAX = 8  # MAV_STATE_FLIGHT_TERMINATION
_MAV_SEVERITY_MAX = 7  # MAV_SEVERITY_DEBUG
_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
                 4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}


class CommandRejectedError(ValueError):
    """A command failed ground-side validation (range, unknown, missing confirmation)."""


@dataclass
class GroundStats:
    """Counters returned by :func:`ground.app.run_ground`."""

    heartbeats: int = 0
    attitude_messages: int = 0
    messages_total: int = 0
    gaps: int = 0
    frames_missing: int = 0
    bad_frames: int = 0
    commands_sent: int = 0
    commands_acked: int = 0  # IN_PROGRESS: verified on board
    commands_executed: int = 0  # final ACCEPTED
    commands_failed: int = 0
    security_events: int = 0
    samples: int = 0
    #: datagrams from an address other than the FSW's, frames from another
    #: system/component, frames with a field out of range (time, enum, non-finite)
    rejected_source: int = 0
    rejected_sender: int = 0
    rejected_fields: int = 0
    rejected_acks: int = 0
    by_type: dict[str, int] = field(default_factory=dict)


@dataclass
class _Stream:
    last_seq: int
    received: int = 0
    tx_offset: int | None = None


class GroundStation:
    """Ingest and command logic of the ground (see module docstring)."""

    def __init__(self, archive: Archive, listen: tuple[str, int] | None,
                 fsw_addr: tuple[str, int], key: bytes | None,
                 on_event: Callable[[str], None] | None = None, fsw_system_id: int = 1,
                 station: Station | None = None, epoch_utc: datetime = DEFAULT_EPOCH,
                 command_timeout_s: float = 10.0, fsw_component_id: int = 1,
                 accept_any_source: bool = False) -> None:
        self.archive = archive
        self.fsw_addr = fsw_addr
        self.fsw_system_id = fsw_system_id
        self.fsw_component_id = fsw_component_id
        # Downlink only from the FSW's own socket (it sends from its command port);
        # accept_any_source only for relays in tests and for replay.
        self.accept_any_source = accept_any_source
        self.station = station
        self.epoch_utc = epoch_utc
        self.command_timeout_s = command_timeout_s
        self._on_event = on_event
        self._event_last: dict[str, tuple[float, int]] = {}
        self._ml = dialect.load()
        self._rx = self._ml.MAVLink(None, srcSystem=255, srcComponent=MAV_COMP_ID_MISSIONPLANNER)
        self._rx.robust_parsing = True
        self._tx = self._ml.MAVLink(None, srcSystem=255, srcComponent=MAV_COMP_ID_MISSIONPLANNER)
        self.signing = key is not None
        self.key_id = signing_key_id(key) if key is not None else ""
        if key is not None:
            self._tx.signing.secret_key = key
            self._tx.signing.link_id = 0
            self._tx.signing.sign_outgoing = True
            self._tx.signing.timestamp = wallclock.signing_timestamp_10us()
        self.sock: socket.socket | None = None
        if listen is not None:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:  # beyond net.core.rmem_max needs CAP_NET_ADMIN; fall back silently
                self.sock.setsockopt(socket.SOL_SOCKET, 33, 1 << 24)  # SO_RCVBUFFORCE
            except OSError:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 24)
            self.sock.bind(listen)
            self.sock.settimeout(0.02)
        # receiver thread: moves datagrams from the kernel into user space at once, so a
        # busy ingest (archive commit, CPU contention) delays frames but never drops them
        self._rxq: deque[bytes] = deque()
        self._rx_ready = threading.Event()
        self._rx_stop = threading.Event()
        self._rx_thread: threading.Thread | None = None
        self.rx_queue_max = 0
        self.lock = threading.RLock()
        self._tx_lock = threading.Lock()
        self.stats = GroundStats()
        self.rx_index = archive.rx_base
        self.t_ns = 0  # newest sample time seen
        self._streams: dict[tuple[int, int], _Stream] = {}
        self._fields: dict[str, list[tuple[int, td.Channel]]] = {}
        for i, c in enumerate(td.CHANNELS):
            if c.mav_msg != "VLEO_TM_POINT":
                self._fields.setdefault(c.mav_msg, []).append((i, c))
        # console state
        self.latest: dict[int, tuple[float, int, int]] = {}
        self.sample_seq = 0
        self.recent: deque[tuple[int, int, int, float]] = deque(maxlen=200_000)
        self.alarms = AlarmTable()
        self.events: deque[dict[str, Any]] = deque(maxlen=500)
        self.event_seq = 0
        self.commands: deque[dict[str, Any]] = deque(maxlen=200)
        self._pending: dict[int, list[dict[str, Any]]] = {}
        self._ack_reason: dict[int, str] = {}  # mav_cmd -> reason text of the coming ack
        self._tool_sources: set[tuple[int, int]] = set()  # --mavlink-out commanders
        self.track: deque[tuple[int, float, float, float]] = deque(maxlen=20_000)
        self.link: dict[str, Any] = {"sc_counters": {}, "lost_total": 0}
        self.last_rx_wall: float | None = None
        self.passes: list[Pass] = []
        self.predicted_track: list[tuple[int, float, float, bool]] = []
        self._orbit: tuple[int, np.ndarray, np.ndarray] | None = None
        self._pass_t_ns: int | None = None
        self.params: dict[str, dict[str, Any]] = {}  # PARAM_VALUE: name -> value, index
        self._param_pending: dict[str, list[dict[str, Any]]] = {}
        self.mode: int | None = None
        self.sc_system_status: int | None = None
        #: stock-tool port (ground.mavlink_out.MavlinkOut.mirror): every received frame
        self.mirror: Callable[[bytes, Any, int], None] | None = None
        self._reject_last = -1e9

    # ------------------------------------------------------------------ events
    def event(self, kind: str, severity: int, text: str) -> None:
        """Record an event (archive + console log + on_event callback)."""
        with self.lock:
            self.event_seq += 1
            self.events.append({"i": self.event_seq, "t_ns": self.t_ns, "kind": kind,
                                "severity": severity, "text": text})
            self.archive.add_event(self.t_ns, self.rx_index, kind, severity, text)
        if self._on_event is not None and kind in ("security", "gap", "link"):
            # at most one callback per kind per second (a lossy link makes many gaps)
            now = wallclock.monotonic_s()
            last, muted = self._event_last.get(kind, (-1e9, 0))
            if now - last >= 1.0:
                more = f" (+{muted} more)" if muted else ""
                self._event_last[kind] = (now, 0)
                self._on_event(f"ground {kind}: {text}{more}")
            else:
                self._event_last[kind] = (last, muted + 1)

    # ------------------------------------------------------------------ ingest
    def start_receiver(self) -> None:
        """Start the receiver thread (then :meth:`poll` ingests from its queue)."""
        if self.sock is None or self._rx_thread is not None:
            return
        self._rx_thread = threading.Thread(target=self._receive_loop, name="mavlink-rx",
                                           daemon=True)
        self._rx_thread.start()

    def _receive_loop(self) -> None:
        sock = self.sock
        assert sock is not None
        sock.settimeout(0.05)
        while not self._rx_stop.is_set():
            try:
                data, addr = sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                if self._rx_stop.is_set():
                    return
                continue
            if not self._from_fsw(addr):
                continue
            self._rxq.append(data)
            self._rx_ready.set()

    def poll(self) -> int:
        """Ingest pending datagrams (waits up to 20 ms for the first); returns frames."""
        if self.sock is None:
            return 0
        if self._rx_thread is None:
            return self._poll_direct()
        n = 0
        if not self._rxq:
            self._rx_ready.wait(0.02)
        self._rx_ready.clear()
        self.rx_queue_max = max(self.rx_queue_max, len(self._rxq))
        while self._rxq and n < 20_000:
            n += self.ingest(self._rxq.popleft())
        self._check_timeouts()
        return n

    def drain(self, quiet_s: float = 0.2, limit_s: float = 10.0) -> int:
        """Ingest until nothing has arrived for ``quiet_s`` (at most ``limit_s``) [s].

        Called once at shutdown, so that the frames still in the socket buffer and the
        receiver's queue reach the archive (the supervisor stops the ground last).
        Returns the frames ingested.
        """
        n = 0
        start = last = wallclock.monotonic_s()
        while True:
            got = self.poll()
            now = wallclock.monotonic_s()
            if got:
                n += got
                last = now
            elif now - last >= quiet_s or now - start >= limit_s:
                return n

    def _poll_direct(self) -> int:
        assert self.sock is not None
        n = 0
        try:
            data, addr = self.sock.recvfrom(65535)
        except (TimeoutError, BlockingIOError):
            self._check_timeouts()
            return 0
        self.sock.setblocking(False)
        try:
            while True:
                if self._from_fsw(addr):
                    n += self.ingest(data)
                try:
                    data, addr = self.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                if n > 20_000:
                    break
        finally:
            self.sock.settimeout(0.02)
        self._check_timeouts()
        return n

    def _from_fsw(self, addr: Any) -> bool:
        """True for a datagram from the FSW's address; others are counted and dropped."""
        if self.accept_any_source or (str(addr[0]), int(addr[1])) == tuple(self.fsw_addr):
            return True
        with self.lock:
            self.stats.rejected_source += 1
            n = self.stats.rejected_source
        self._reject_event(f"downlink datagram from {addr[0]}:{addr[1]}, not the FSW "
                           f"{self.fsw_addr[0]}:{self.fsw_addr[1]}: dropped ({n} so far)")
        return False

    def _reject_event(self, text: str) -> None:
        # at most one event a second: a flood must not flood the archive's event table
        now = wallclock.monotonic_s()
        if now - self._reject_last >= 1.0:
            self._reject_last = now
            self.event("security", 4, text)

    def ingest(self, data: bytes) -> int:
        """Decode one datagram (one or more frames); returns the frames taken.

        Each datagram is parsed on its own (no bytes carried to the next). A frame
        from another system/component, or with a field out of range, is counted and
        dropped; nothing in one datagram can stop the ground."""
        rx = self._ml.MAVLink(None, srcSystem=255, srcComponent=MAV_COMP_ID_MISSIONPLANNER)
        rx.robust_parsing = True
        try:
            msgs = rx.parse_buffer(data) or []
        except Exception:  # pymavlink raises bare errors on junk
            msgs = []
        if not msgs:  # no frame at all in the datagram: counted as one bad frame
            with self.lock:
                self.stats.bad_frames += 1
        self.last_rx_wall = wallclock.monotonic_s()
        n = 0
        with self.lock:
            for mm in msgs:
                try:
                    n += self._ingest_msg(mm)
                except Exception as exc:  # a decoder gap must not end the run: counted
                    self.stats.rejected_fields += 1
                    self._reject_event(f"downlink {mm.get_type()} not ingested: "
                                       f"{type(exc).__name__}: {exc}"[:200])
        return n

    def _invalid(self, mm: Any, mtype: str, t: int) -> str | None:
        """Why a frame's fields cannot be stored (None: they can)."""
        if not 0 <= t <= T_MAX_NS:
            return f"time {t} ns out of range"
        if self.t_ns and t > self.t_ns + T_AHEAD_MAX_NS:
            return f"time {t} ns more than {T_AHEAD_MAX_NS // 10**9} s ahead of {self.t_ns}"
        if mtype == "HEARTBEAT":
            if mm.custom_mode not in td.MODE_NAMES or not 0 <= mm.system_status <= \
                    _MAV_STATE_MAX:
                return f"mode {mm.custom_mode} / state {mm.system_status} unknown"
        elif mtype == "STATUSTEXT":
            if not 0 <= mm.severity <= _MAV_SEVERITY_MAX:
                return f"severity {mm.severity} unknown"
        elif mtype == "COMMAND_ACK":
            if mm.result not in _RESULT_NAMES:
                return f"result {mm.result} unknown"
        elif mtype == "VLEO_TM_POINT" and not 0 <= mm.channel_id < len(td.CHANNELS):
            return f"channel {mm.channel_id} unknown"
        for name in mm.get_fieldnames():
            v = getattr(mm, name)
            if isinstance(v, float) and math.isinf(v):
                return f"{name} infinite"
        return None

    def _msg_time(self, mm: Any, mtype: str) -> int:
        t = getattr(mm, "t_ns", None)
        if t is None:
            tb = getattr(mm, "time_boot_ms", None)
            if tb is not None:
                k = round((self.t_ns // 1_000_000 - tb) / _MS32)
                t = (tb + k * _MS32) * 1_000_000
            else:
                tu = getattr(mm, "time_usec", None)
                t = tu * 1000 if tu is not None else self.t_ns
        return int(t)

    def _ingest_msg(self, mm: Any) -> int:
        mtype = mm.get_type()
        st = self.stats
        if mtype == "BAD_DATA":
            st.bad_frames += 1
            return 0
        key = (mm.get_srcSystem(), mm.get_srcComponent())
        if key != (self.fsw_system_id, self.fsw_component_id):
            st.rejected_sender += 1
            self._reject_event(f"downlink {mtype} from system {key[0]}/{key[1]}, not the "
                               f"FSW {self.fsw_system_id}/{self.fsw_component_id}: dropped")
            return 0
        t = self._msg_time(mm, mtype)
        why = self._invalid(mm, mtype, t)
        if why is not None:
            st.rejected_fields += 1
            self._reject_event(f"downlink {mtype} rejected: {why}")
            return 0
        st.messages_total += 1
        st.by_type[mtype] = st.by_type.get(mtype, 0) + 1
        rx = self.rx_index
        self.rx_index += 1
        seq = mm.get_seq()
        s = self._streams.get(key)
        if s is None:
            s = self._streams[key] = _Stream(seq)
        else:
            expected = (s.last_seq + 1) & 0xFF
            if seq != expected:
                missing = (seq - expected) & 0xFF
                st.gaps += 1
                st.frames_missing += missing
                self.archive.add_gap(self.t_ns, rx, key[0], key[1], expected, seq, missing)
                self.event("gap", 4, f"sys {key[0]}/{key[1]}: {missing} frame(s) missing "
                           f"(seq {expected}..{(seq - 1) & 0xFF})")
            s.last_seq = seq
        s.received += 1
        if t > self.t_ns:
            self.t_ns = t
        buf = bytes(mm.get_msgbuf())
        self.archive.add_frame(rx, t, key[0], key[1], seq, mm.get_msgId(), buf)
        if self.mirror is not None:
            self.mirror(buf, mm, t)
        if mtype == "VLEO_TM_POINT":
            self._sample(mm.channel_id, td.CHANNELS[mm.channel_id], t, mm.value, rx)
            return 1
        for cid, ch in self._fields.get(mtype, ()):
            self._sample(cid, ch, t, getattr(mm, ch.mav_field) * ch.scale, rx)
        if mtype == "HEARTBEAT":
            if key[0] == self.fsw_system_id:
                st.heartbeats += 1
                self.mode = mm.custom_mode
                self.sc_system_status = mm.system_status
        elif mtype == "ATTITUDE_QUATERNION":
            st.attitude_messages += 1
        elif mtype == "GLOBAL_POSITION_INT":
            self.track.append((t, mm.lat * 1e-7, mm.lon * 1e-7, mm.alt * 1e-6))
        elif mtype == "VLEO_ORBIT":
            self._orbit = (t, np.array([mm.r_ECI_x_m, mm.r_ECI_y_m, mm.r_ECI_z_m]),
                           np.array([mm.v_ECI_x_mps, mm.v_ECI_y_mps, mm.v_ECI_z_mps]))
        elif mtype == "VLEO_LINK":
            self._link_counters(mm, s)
        elif mtype == "STATUSTEXT":
            text = mm.text if isinstance(mm.text, str) else mm.text.decode("ascii", "replace")
            if text.startswith("SEC "):
                st.security_events += 1
                self.event("security", mm.severity, text[4:])
            elif text.startswith("CMD "):
                self._on_cmd_text(text)
            else:
                self.event("statustext", mm.severity, text)
        elif mtype == "VLEO_EVENT":
            self._on_fsw_event(mm, t)
        elif mtype == "COMMAND_ACK":
            self._on_ack(mm)
        elif mtype == "PARAM_VALUE":
            self._on_param_value(mm)
        return 1

    def _on_fsw_event(self, mm: Any, t_ns: int) -> None:
        """A typed FSW event (icd.events): archived as kind ``fsw_event`` with its wire
        form (id, name, severity, fields, text), and on the console with its fields (its
        text came as STATUSTEXT too, for stock MAVLink tools)."""
        raw = mm.values if isinstance(mm.values, str) else mm.values.decode("ascii", "replace")
        try:
            ev = events.from_mav(int(mm.event_id), raw)
        except events.EventError as exc:  # counted, the run goes on
            self.stats.rejected_fields += 1
            self._reject_event(f"downlink VLEO_EVENT not ingested: {exc}"[:200])
            return
        wire = events.to_dict(ev, t_ns)
        with self.lock:
            self.event_seq += 1
            self.events.append({"i": self.event_seq, "t_ns": t_ns, "kind": "fsw_event",
                                "severity": int(ev.severity), "text": ev.text,
                                "id": ev.id, "name": ev.name, "fields": wire["fields"]})
            self.archive.add_event(t_ns, self.rx_index, "fsw_event", int(ev.severity),
                                   json.dumps(wire))

    def _link_counters(self, mm: Any, s: _Stream) -> None:
        names = ("tx_count", "backlog", "dropped_overflow", "accepted", "rejected_unsigned",
                 "rejected_badsig", "rejected_replay", "rejected_range", "rejected_total",
                 "uplink_dropped", "uplink_errors", "key_id", "signing")
        prev = self.link["sc_counters"].get("tx_count")
        self.link["sc_counters"] = {n: int(getattr(mm, n)) for n in names}
        if s.tx_offset is None or (prev is not None and mm.tx_count < prev):
            if s.tx_offset is not None:
                self.event("link", 4, "spacecraft frame counter restarted")
            s.tx_offset = mm.tx_count - s.received
        lost = mm.tx_count - s.received - s.tx_offset
        if lost > self.link["lost_total"]:
            self.event("gap", 4, f"spacecraft sent {mm.tx_count - s.tx_offset} frames, "
                       f"ground received {s.received}: {lost} lost")
        self.link["lost_total"] = lost

    def _sample(self, cid: int, ch: td.Channel, t: int, value: float, rx: int) -> None:
        value = float(value)
        if math.isnan(value):
            return  # never-set field of a group message: nothing to store
        level = 0
        if ch.yellow or ch.red:
            level, ev = self.alarms.update(cid, ch, value, t)
            if ev is not None:
                self.event("alarm", ev[0], ev[1])
        self.latest[cid] = (value, t, level)
        self.sample_seq += 1
        self.recent.append((self.sample_seq, cid, t, value))
        self.archive.add_sample(t, cid, value, rx)
        self.stats.samples += 1

    def ack_alarm(self, name: str) -> bool:
        """Operator acknowledgement of the alarm on channel ``name``."""
        cid = td.CHANNEL_ID.get(name)
        with self.lock:
            if cid is None or not self.alarms.ack(cid):
                return False
            self.event("operator", 6, f"alarm on {name} acknowledged")
        return True

    # ------------------------------------------------------------------ commands
    def _send(self, mm: Any) -> None:
        with self._tx_lock:
            if self.signing:
                self._tx.signing.timestamp = max(self._tx.signing.timestamp,
                                                 wallclock.signing_timestamp_10us())
            frame = mm.pack(self._tx)
            self._tx.seq = (self._tx.seq + 1) & 0xFF  # pymavlink only advances it in send()
            if self.sock is not None:
                self.sock.sendto(frame, self.fsw_addr)

    def send_heartbeat(self) -> None:
        """Ground HEARTBEAT (MAV_TYPE_GCS), signed like every uplink frame."""
        ml = self._ml
        self._send(self._tx.heartbeat_encode(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0,
                                             ml.MAV_STATE_ACTIVE))

    def send_command(self, name: str, params: dict[str, float] | list[float],
                     confirmed: bool = False) -> int:
        """Validate and uplink a command; returns its history id.

        Hazardous commands need ``confirmed=True``. Raises :class:`CommandRejectedError`.
        """
        try:
            cdef = td.command(name)
            if isinstance(params, dict):
                unknown = set(params) - {p.name for p in cdef.params}
                if unknown:
                    raise CommandRejectedError(f"{name}: unknown parameter(s) {sorted(unknown)}")
                missing = [p.name for p in cdef.params if p.name not in params]
                if missing:
                    raise CommandRejectedError(f"{name}: missing parameter(s) {missing}")
                values = tuple(float(params[p.name]) for p in cdef.params)
            else:
                values = tuple(float(v) for v in params)
            args = cdef.check(values)
        except (td.DictionaryError, TypeError) as exc:
            raise CommandRejectedError(str(exc)) from None
        if cdef.hazardous and not confirmed:
            raise CommandRejectedError(f"{name} is hazardous: operator confirmation required")
        if self.sock is None:
            raise CommandRejectedError("ground station has no link (replay mode)")
        p7 = list(values) + [0.0] * (7 - len(values))
        with self.lock:
            cid = self.archive.add_command(self.t_ns, name, args, "sent")
            entry = {"id": cid, "name": name, "params": args, "status": "sent",
                     "result": None, "t_ns": self.t_ns, "sent_wall": wallclock.monotonic_s(),
                     "mav_cmd": cdef.mav_cmd}
            self.commands.append(entry)
            self._pending.setdefault(cdef.mav_cmd, []).append(entry)
            self.stats.commands_sent += 1
            self.event("command", 6, f"sent #{cid} {name} {json.dumps(args)}")
        self._send(self._tx.command_long_encode(self.fsw_system_id, 1, cdef.mav_cmd, 0, *p7))
        return cid

    def fields_of(self, mtype: str) -> list[tuple[int, td.Channel]]:
        """(channel id, channel) of the dictionary fields carried by message ``mtype``."""
        return self._fields.get(mtype, [])

    def forward_uplink(self, frame: bytes, mm: Any) -> None:
        """Send a stock tool's frame to the FSW unchanged (it verifies it as any uplink);
        a COMMAND_LONG of the dictionary enters the command history."""
        if self.sock is None:
            return
        if mm.get_type() == "COMMAND_LONG":
            cdef = td.COMMAND_BY_ID.get(int(mm.command))
            name = cdef.name if cdef is not None else f"MAV_CMD {int(mm.command)}"
            raw = (mm.param1, mm.param2, mm.param3, mm.param4, mm.param5, mm.param6,
                   mm.param7)
            args = ({p.name: float(v) for p, v in zip(cdef.params, raw, strict=False)}
                    if cdef is not None else {})
            src = f"{mm.get_srcSystem()}/{mm.get_srcComponent()}"
            with self.lock:
                # the FSW's acks to this tool update the history too
                self._tool_sources.add((mm.get_srcSystem(), mm.get_srcComponent()))
                cid = self.archive.add_command(self.t_ns, name, args, "sent",
                                               f"via mavlink-out from {src}")
                entry = {"id": cid, "name": name, "params": args, "status": "sent",
                         "result": None, "t_ns": self.t_ns,
                         "sent_wall": wallclock.monotonic_s(), "mav_cmd": int(mm.command),
                         "source": f"mavlink-out {src}"}
                self.commands.append(entry)
                self._pending.setdefault(int(mm.command), []).append(entry)
                self.stats.commands_sent += 1
                self.event("command", 6, f"sent #{cid} {name} {json.dumps(args)} "
                           f"(mavlink-out, {src}, {'signed' if frame[2] & 1 else 'UNSIGNED'})")
        with self._tx_lock:
            self.sock.sendto(frame, self.fsw_addr)

    def request_params(self) -> None:
        """Ask the FSW for its parameter list (PARAM_REQUEST_LIST, signed)."""
        self._send(self._tx.param_request_list_encode(self.fsw_system_id, 1))

    def set_param(self, name: str, value: float) -> int:
        """Uplink PARAM_SET; the echoed PARAM_VALUE marks it acked (or failed if unchanged)."""
        if not name or len(name) > 16 or not name.isascii():
            raise CommandRejectedError(f"parameter name {name!r}: 1-16 ASCII characters")
        value = float(value)
        if not math.isfinite(value):
            raise CommandRejectedError(f"parameter {name}: non-finite value")
        if self.sock is None:
            raise CommandRejectedError("ground station has no link (replay mode)")
        with self.lock:
            cid = self.archive.add_command(self.t_ns, "PARAM_SET", {name: value}, "sent")
            entry = {"id": cid, "name": "PARAM_SET", "params": {name: value},
                     "status": "sent", "result": None, "t_ns": self.t_ns,
                     "sent_wall": wallclock.monotonic_s(), "mav_cmd": -1}
            self.commands.append(entry)
            self._param_pending.setdefault(name, []).append(entry)
            self.stats.commands_sent += 1
            self.event("command", 6, f"sent #{cid} PARAM_SET {name} = {value:g}")
        self._send(self._tx.param_set_encode(self.fsw_system_id, 1, name.encode("ascii"),
                                             value, self._ml.MAV_PARAM_TYPE_REAL32))
        return cid

    def _on_param_value(self, mm: Any) -> None:
        name = mm.param_id if isinstance(mm.param_id, str) else mm.param_id.decode("ascii",
                                                                                  "replace")
        self.params[name] = {"value": float(mm.param_value), "index": int(mm.param_index),
                             "count": int(mm.param_count)}
        pend = self._param_pending.get(name)
        if not pend:
            return
        entry = pend.pop(0)
        want = entry["params"][name]
        ok = math.isclose(float(mm.param_value), want, rel_tol=1e-6, abs_tol=1e-12)
        entry["status"] = "acked" if ok else "failed"
        entry["result"] = "PARAM_VALUE" if ok else "REJECTED"
        if ok:
            self.stats.commands_acked += 1
        else:
            self.stats.commands_failed += 1
        self.archive.update_command(entry["id"], entry["status"], None, entry["result"])
        self.event("command", 6 if ok else 4,
                   f"#{entry['id']} PARAM_SET {name} {entry['status']} "
                   f"(on board {float(mm.param_value):g})")

    def _on_cmd_text(self, text: str) -> None:
        """``CMD <mav_cmd> <reason>``: the FSW's reason, sent just before its final ack."""
        head, _, reason = text[4:].partition(" ")
        try:
            self._ack_reason[int(head)] = reason
        except ValueError:
            self.event("statustext", 6, text)

    def _on_ack(self, mm: Any) -> None:
        target = (mm.target_system, mm.target_component)
        if target != (255, MAV_COMP_ID_MISSIONPLANNER) and target not in self._tool_sources:
            return  # the answer to another ground's command (e.g. a test stream)
        pend = self._pending.get(mm.command)
        if not pend:  # no command of ours waits for it: never marks anything acked
            self.stats.rejected_acks += 1
            self.event("command", 4, f"unexpected COMMAND_ACK for {mm.command}")
            return
        result = int(mm.result)
        rname = _RESULT_NAMES.get(result, str(result))
        entry = pend[0]
        if result == MAV_RESULT_IN_PROGRESS:
            # verified and range-checked on board; the outcome follows after the FSW's step
            if entry["status"] == "sent":
                entry["status"] = "acked"
                entry["result"] = rname
                entry["sent_wall"] = wallclock.monotonic_s()  # time-out restarts
                self.stats.commands_acked += 1
                self.archive.update_command(entry["id"], "acked", result, rname)
            return
        pend.pop(0)
        reason = self._ack_reason.pop(int(mm.command), "")
        mode = getattr(mm, "result_param2", -1)
        if entry["name"] == "SET_MODE" and 0 <= mode < len(_MODE_NAMES):
            entry["mode"] = _MODE_NAMES[mode]
        if result == 0:
            entry["status"] = "executed"
            self.stats.commands_executed += 1
        else:
            entry["status"] = "failed"
            self.stats.commands_failed += 1
        entry["result"] = rname
        entry["reason"] = reason
        text = rname + (f": {reason}" if reason else "")
        self.archive.update_command(entry["id"], entry["status"], result, text)
        self.event("command", 6 if result == 0 else 4,
                   f"#{entry['id']} {entry['name']} {entry['status']} ({text})")

    def _check_timeouts(self) -> None:
        now = wallclock.monotonic_s()
        with self.lock:
            for ppend in self._param_pending.values():
                while ppend and now - ppend[0]["sent_wall"] > self.command_timeout_s:
                    entry = ppend.pop(0)
                    entry["status"] = "failed"
                    entry["result"] = "NO_ACK"
                    self.stats.commands_failed += 1
                    self.archive.update_command(entry["id"], "failed", None, "NO_ACK")
            for pend in self._pending.values():
                while pend and now - pend[0]["sent_wall"] > self.command_timeout_s:
                    entry = pend.pop(0)
                    entry["status"] = "failed"
                    entry["result"] = "NO_ACK"
                    self.stats.commands_failed += 1
                    self.archive.update_command(entry["id"], "failed", None, "NO_ACK")
                    self.event("command", 4, f"#{entry['id']} {entry['name']}: no ack")

    # ------------------------------------------------------------------ passes
    def update_passes(self, horizon_s: float = 6 * 3600.0) -> None:
        """Re-predict passes from the latest orbit (at most every 120 s of sim time)."""
        if self.station is None or self._orbit is None:
            return
        t, r, v = self._orbit
        if self._pass_t_ns is not None and t - self._pass_t_ns < 120_000_000_000:
            return
        self._pass_t_ns = t
        passes = predict_passes(self.station, r, v, t, self.epoch_utc, horizon_s, 30.0)
        # predicted ground track for the map: 3 h at 60 s, flagged inside a pass
        step_s, n = 60.0, 180
        rs = geo.propagate_two_body(r, v, step_s, n)
        track = []
        for i in range(n + 1):
            ti = t + round(i * step_s * 1e9)
            era = geo.earth_rotation_angle_rad(geo.julian_date(self.epoch_utc, ti))
            lat, lon, _h = geo.ecef_to_geodetic(geo.eci_to_ecef(rs[i], era))
            inside = any(p.aos_t_ns <= ti <= p.los_t_ns for p in passes)
            track.append((ti, round(math.degrees(lat), 3), round(math.degrees(lon), 3),
                          inside))
        with self.lock:
            self.passes = passes
            self.predicted_track = track

    # ------------------------------------------------------------------ console view
    def snapshot(self, sample_cursor: int, event_cursor: int, track_cursor: int,
                 max_per_channel: int = 200) -> dict[str, Any]:
        """State for the console since the client's cursors (thread-safe)."""
        now = wallclock.monotonic_s()
        with self.lock:
            new: dict[int, list[tuple[int, float]]] = {}
            if self.recent and self.recent[-1][0] > sample_cursor:
                start = max(sample_cursor, self.recent[0][0] - 1)
                first = self.recent[0][0]
                idx = start + 1 - first
                items = list(self.recent)[idx:] if idx > 0 else list(self.recent)
                for _, cid, t, v in items:
                    new.setdefault(cid, []).append((t, v))
                for cid, pts in new.items():
                    if len(pts) > max_per_channel:
                        k = math.ceil(len(pts) / max_per_channel)
                        new[cid] = pts[::k] + ([pts[-1]] if (len(pts) - 1) % k else [])
            track = [x for x in self.track if x[0] > track_cursor][-2000:]
            snap = {
                "t_ns": self.t_ns,
                "sample_cursor": self.sample_seq,
                "values": {str(c): [v, t, lvl] for c, (v, t, lvl) in self.latest.items()},
                "new": {str(c): pts for c, pts in new.items()},
                "alarms": self.alarms.as_json(),
                "events": [e for e in self.events if e["i"] > event_cursor][-200:],
                "commands": [{k: v for k, v in c.items() if k != "sent_wall"}
                             for c in list(self.commands)[-50:]],
                "track": track,
                "params": dict(self.params),
                "link": {
                    "messages_total": self.stats.messages_total,
                    "heartbeats": self.stats.heartbeats,
                    "gaps": self.stats.gaps, "frames_missing": self.stats.frames_missing,
                    "lost_total": self.link["lost_total"],
                    "security_events": self.stats.security_events,
                    "age_s": None if self.last_rx_wall is None else now - self.last_rx_wall,
                    "mode": self.mode,
                    # the FSW's own word (VLEO_LINK), None until it has said it
                    "signing": None if "signing" not in self.link["sc_counters"]
                    else bool(self.link["sc_counters"]["signing"]),
                    "key_id": None if "key_id" not in self.link["sc_counters"]
                    else f'{self.link["sc_counters"]["key_id"]:08x}',
                    "ground_signing": self.signing, "ground_key_id": self.key_id,
                    "rejected": {"source": self.stats.rejected_source,
                                 "sender": self.stats.rejected_sender,
                                 "fields": self.stats.rejected_fields,
                                 "acks": self.stats.rejected_acks,
                                 "bad_frames": self.stats.bad_frames},
                    "rx_queue": len(self._rxq), "rx_queue_max": self.rx_queue_max,
                    "sc": self.link["sc_counters"],
                },
                "epoch_unix_s": self.epoch_utc.timestamp(),
                "predicted_track": self.predicted_track,
                "passes": [{"aos_t_ns": p.aos_t_ns, "los_t_ns": p.los_t_ns,
                            "max_el_deg": p.max_elevation_deg} for p in self.passes[:6]],
                "station": None if self.station is None else {
                    "lat_deg": self.station.lat_deg, "lon_deg": self.station.lon_deg,
                    "mask_deg": self.station.mask_deg},
            }
        return snap

    def close(self) -> None:
        """Stop the receiver thread and close the socket."""
        self._rx_stop.set()
        if self._rx_thread is not None:
            self._rx_thread.join(timeout=2.0)
            self._rx_thread = None
        if self.sock is not None:
            self.sock.close()
            self.sock = None
