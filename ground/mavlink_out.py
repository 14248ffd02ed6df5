"""A MAVLink port for stock tools: ``up --mavlink-out URL`` (pymavlink URL syntax).

MAVProxy, QGroundControl or a pymavlink script attach to a running testbed here:

* **Downlink mirror.** Every frame the ground receives from the spacecraft is written
  to the port unchanged (same system/component ids and sequence numbers, so the tool's
  loss counters stay right). Standard messages (HEARTBEAT, ATTITUDE_QUATERNION,
  GLOBAL_POSITION_INT, HIGHRES_IMU, GPS_RAW_INT, SYS_STATUS, STATUSTEXT, COMMAND_ACK...)
  are readable as they are; the vleo-hil dialect's messages reach a tool without the
  dialect as valid unknown frames.
* **Named channels.** So that a tool without the dialect can read the dictionary's
  channels carried by custom messages, the port also gets one ``NAMED_VALUE_FLOAT``
  per channel and at most every :data:`NAMED_PERIOD_NS` of sim time, named by
  :func:`short_name` (NAMED_VALUE_FLOAT's name has 10 characters). They come from
  component :data:`NAMED_COMPONENT` of the spacecraft's system id: the ground's
  translation, not frames the spacecraft made.
* **Uplink.** Frames the tool sends (except its HEARTBEATs) are forwarded to the FSW
  as they are: the FSW verifies the signature, the replay window and the ranges as for
  the ground's own commands, so a tool commands only with the link key (a MAVProxy
  ``signing key PASSPHRASE`` with the passphrase of the key file, see
  :func:`fsw.comms.signing.key_from_passphrase`). COMMAND_LONGs are entered in the
  command history, and the FSW's acks update them.

URLs: ``udpout:HOST:PORT`` (send to a tool listening there), ``udpin:HOST:PORT``
(listen; replies go to the last sender), ``tcpin:``/``tcp:`` as pymavlink opens them.
"""

from __future__ import annotations

import contextlib
import select
import threading
from typing import TYPE_CHECKING, Any

from icd import dialect
from icd import teledict as td

if TYPE_CHECKING:
    from ground.station import GroundStation

#: Component id of the NAMED_VALUE_FLOAT translation (MAV_COMP_ID_USER1).
NAMED_COMPONENT = 25
#: At most one NAMED_VALUE_FLOAT per channel per this much sim time (2 Hz).
NAMED_PERIOD_NS = 500_000_000
_UNITS = {"km", "m", "W", "N", "V", "A", "Nm", "kgps", "radps", "mps", "rad", "deg", "rpm",
          "s", "Am2", "T", "C", "ms", "dps"}


def short_name(channel: str) -> str:
    """A NAMED_VALUE_FLOAT name (<= 10 characters) for a dictionary channel.

    ``group.word_word_unit_axis`` -> 2 letters of the group, a dot, 3 letters of each
    word (units dropped) cut to fit, and the axis letter kept last:
    ``nav.sigma_omega_radps_x`` -> ``nv.sigomex``... (unique: tested over the dictionary).
    """
    group, _, field = channel.partition(".")
    words = field.split("_")
    axis = words.pop() if len(words) > 1 and words[-1] in ("x", "y", "z") else ""
    core = [w for w in words if w not in _UNITS] or words
    digits = group[len(group.rstrip("0123456789")):]  # rw0, st1, fss0: keep the index
    g = {"nav": "nv", "power": "pw", "orbit": "or", "abep": "ab", "fsw": "fs",
         "sim": "sm"}.get(group, group[:2] + digits)
    room = 10 - len(g) - 1 - len(axis)
    return f"{g}.{''.join(w[:3] for w in core)[:room]}{axis}"


#: channel id -> NAMED_VALUE_FLOAT name, for the channels of custom messages.
NAMED: dict[int, str] = {i: short_name(c.name) for i, c in enumerate(td.CHANNELS)
                         if c.mav_msg.startswith("VLEO_")}


class MavlinkOut:
    """The stock-tool port (see the module docstring). Thread-safe :meth:`mirror`."""

    def __init__(self, url: str, station: GroundStation) -> None:
        from pymavlink import mavutil

        self.url = url
        self.station = station
        self._ml = dialect.load()
        try:
            self.conn: Any = mavutil.mavlink_connection(url, source_system=255,
                                                        source_component=190)
        except Exception as exc:  # pymavlink raises bare errors for a bad URL
            raise ValueError(f"--mavlink-out {url!r}: {exc}") from None
        self._named = self._ml.MAVLink(None, srcSystem=station.fsw_system_id,
                                       srcComponent=NAMED_COMPONENT)
        self._parser = self._ml.MAVLink(None)
        self._parser.robust_parsing = True
        self._last_named: dict[int, int] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.stats = {"mirrored": 0, "named": 0, "write_errors": 0, "uplink_forwarded": 0,
                      "uplink_bad": 0}
        self._thread = threading.Thread(target=self._uplink_loop, name="mavlink-out",
                                        daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ downlink
    def _write(self, frame: bytes) -> None:
        try:
            self.conn.write(frame)
        except OSError:
            self.stats["write_errors"] += 1  # nobody listening (udpout) or buffer full

    def mirror(self, frame: bytes, mm: Any, t_ns: int) -> None:
        """One received downlink frame (called by the station's ingest)."""
        with self._lock:
            self._write(frame)
            self.stats["mirrored"] += 1
            mtype = mm.get_type()
            if mtype == "VLEO_TM_POINT":
                items = [(int(mm.channel_id), float(mm.value))]
            elif mtype.startswith("VLEO_"):
                items = [(cid, float(getattr(mm, ch.mav_field)) * ch.scale)
                         for cid, ch in self.station.fields_of(mtype)]
            else:
                return
            tb = (t_ns // 1_000_000) & 0xFFFFFFFF
            for cid, value in items:
                name = NAMED.get(cid)
                if name is None or value != value:  # unknown channel or NaN (never set)
                    continue
                last = self._last_named.get(cid)
                if last is not None and 0 <= t_ns - last < NAMED_PERIOD_NS:
                    continue
                self._last_named[cid] = t_ns
                nv = self._named.named_value_float_encode(tb, name.encode("ascii"), value)
                self._write(bytes(nv.pack(self._named)))
                self._named.seq = (self._named.seq + 1) & 0xFF
                self.stats["named"] += 1

    # ------------------------------------------------------------------ uplink
    def _uplink_loop(self) -> None:
        while not self._stop.is_set():
            fd = getattr(self.conn, "fd", None)
            if fd is None:
                self._stop.wait(0.1)
                continue
            try:
                ready, _, _ = select.select([fd], [], [], 0.1)
            except (OSError, ValueError):
                return  # closed
            if not ready:
                continue
            try:
                data = self.conn.recv()
            except OSError:
                continue
            if not data:
                continue
            try:
                msgs = self._parser.parse_buffer(bytes(data)) or []
            except Exception:  # pymavlink raises bare errors on junk
                self.stats["uplink_bad"] += 1
                continue
            for mm in msgs:
                if mm.get_type() in ("BAD_DATA", "HEARTBEAT"):
                    # the tool's heartbeat keeps its own link alive; the FSW's peer is
                    # the ground, which sends its own (signed) heartbeat
                    continue
                self.station.forward_uplink(bytes(mm.get_msgbuf()), mm)
                self.stats["uplink_forwarded"] += 1

    def close(self) -> None:
        """Stop the uplink thread and close the port."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        with contextlib.suppress(OSError):
            self.conn.close()


__all__ = ["NAMED", "NAMED_COMPONENT", "NAMED_PERIOD_NS", "MavlinkOut", "short_name"]
