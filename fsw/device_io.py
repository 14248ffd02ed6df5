"""The flight software's device I/O: links, drivers, latest samples, actuator commands.

:class:`DeviceIO` is the only part of the FSW that touches buses. It opens the
harness's links on the ``"fsw"`` side, makes one driver per device, and gives
the GNC a snapshot of the latest sample of every sensor
(:class:`SensorSnapshot`) and one method per actuator kind. The lockstep
barrier uses its frame counts.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

from drivers.devices import DeviceDriver, WheelDriver, make_driver
from drivers.errors import RejectCounters
from drivers.links import Link, open_links
from vleo_hil.harness import Harness
from vleo_hil.messages import (
    GpsSample,
    GyroSample,
    Message,
    StarTrackerSample,
    WheelCommand,
    WheelMode,
    WheelSample,
    encode,
)
from vleo_hil.zenoh_session import ZenohSettings


@dataclass
class SensorSnapshot:
    """The latest accepted sample of each sensor (None until the first one)."""

    gyro: GyroSample | None = None
    star: dict[int, StarTrackerSample] = field(default_factory=dict)
    gps: GpsSample | None = None
    wheels: dict[int, WheelSample] = field(default_factory=dict)

    def ingest(self, msg: Message) -> None:
        if isinstance(msg, GyroSample):
            self.gyro = msg
        elif isinstance(msg, StarTrackerSample):
            self.star[msg.tracker_id] = msg
        elif isinstance(msg, GpsSample):
            self.gps = msg
        elif isinstance(msg, WheelSample):
            self.wheels[msg.wheel_id] = msg


class DeviceIO:
    """Links + drivers of the FSW side (see module docstring).

    :param record: if given, every actuator command is appended to this file
        as one JSON line (the determinism check compares these).
    """

    def __init__(self, harness: Harness, settings: ZenohSettings,
                 record: Path | None = None) -> None:
        self.harness = harness
        self.rejects = RejectCounters()
        self.links: dict[str, Link] = open_links(harness, "fsw", settings, self.rejects)
        self.drivers: list[DeviceDriver] = []
        kinds_seen: dict[str, int] = {}
        for dev in harness.devices.values():
            kinds_seen[dev.kind] = kinds_seen.get(dev.kind, 0) + 1
            self.drivers.append(make_driver(dev.kind, self.links[dev.bus].port(dev),
                                            self.rejects, kinds_seen[dev.kind],
                                            harness.epoch_utc))
        self.wheels = [d for d in self.drivers if isinstance(d, WheelDriver)]
        self.sensors = SensorSnapshot()
        self.commands_sent = 0
        self._digest = hashlib.sha256()
        self._record = record.open("w") if record is not None else None

    # ------------------------------------------------------------------ lockstep
    def tx_counts(self) -> dict[str, int]:
        """Frames sent per link, after putting every pending frame on the wire."""
        self.flush()
        return {n: link.tx_count for n, link in self.links.items()}

    def flush(self) -> None:
        for link in self.links.values():
            link.flush()

    def rx_counts(self) -> dict[str, int]:
        return {n: link.rx_count for n, link in self.links.items()}

    def wait_rx(self, counts: dict[str, int], now_ns: int, timeout_s: float) -> None:
        """Lockstep barrier: pump every link until it has the frames the simulator sent."""
        for name, n in counts.items():
            link = self.links.get(name)
            if link is not None:
                link.wait_rx(n, now_ns, timeout_s)

    # ------------------------------------------------------------------ cycle
    def receive(self, t_ns: int) -> None:
        """Read every link and decode every device into the snapshot."""
        for link in self.links.values():
            link.pump(t_ns)
        for d in self.drivers:
            for msg in d.poll():
                self.sensors.ingest(msg)

    def poll_due(self, t_ns: int) -> None:
        """Send the requests of the devices whose period is due at ``t_ns``."""
        for d in self.drivers:
            if t_ns % d.port.device.period_ns == 0:
                d.request(t_ns)

    def _log(self, cmd: Message) -> None:
        self.commands_sent += 1
        raw = encode(cmd)
        self._digest.update(raw)
        if self._record is not None:
            self._record.write(raw.decode() + "\n")

    def command_wheel_torques(self, t_ns: int, hdot_Nm: list[float]) -> None:
        """Torque-mode command to each wheel (``hdot_Nm[i]`` for wheel ``i + 1``)."""
        for w in self.wheels:
            cmd = WheelCommand(t_ns=t_ns, wheel_id=w.index, mode=WheelMode.TORQUE,
                               torque_Nm=float(hdot_Nm[w.index - 1]), speed_rpm=0.0)
            if w.command(cmd):
                self._log(cmd)

    # ------------------------------------------------------------------ status
    def health(self, t_ns: int, tick_ns: int) -> tuple[tuple[str, bool], ...]:
        """A device is healthy when it answered within three of its periods."""
        out = []
        for d in self.drivers:
            limit = 3 * d.port.device.period_ns + tick_ns
            ok = d.last_rx_ns is not None and t_ns - d.last_rx_ns <= limit
            out.append((d.name, ok))
        return tuple(out)

    @property
    def command_digest(self) -> str:
        return self._digest.hexdigest()

    def accepted(self) -> dict[str, int]:
        return {d.name: d.accepted for d in self.drivers}

    def close(self) -> None:
        if self._record is not None:
            self._record.close()
        for link in self.links.values():
            link.close()
