"""The flight software's device I/O: links, drivers, latest samples, actuator commands.

:class:`DeviceIO` is the only part of the FSW that touches buses. It opens the
harness's links on the ``"fsw"`` side, makes one driver per device, and gives
the GNC a snapshot of the latest sample of every sensor
(:class:`SensorSnapshot`) and one method per actuator kind. The lockstep
barrier uses its frame counts.

Sensor frames: the snapshot keeps every sample as the device sent it, in its
sensor frame S (``q_ECI2S``, ``sun_S``, ``B_S_T``). The FSW undoes the mounting
``q_B2S`` of the harness with the snapshot's body-frame accessors
(:meth:`SensorSnapshot.star_q_ECI2B`, :meth:`SensorSnapshot.sun_B`,
:meth:`SensorSnapshot.mag_B_T`); the simulator's emulators applied it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers.devices import (
    DeviceDriver,
    MagnetorquerDriver,
    PpuDriver,
    WheelDriver,
    make_driver,
)
from drivers.errors import RejectCounters
from drivers.links import Link, open_links
from vleo_hil.devices import GST600_DIPOLE_MAX_Am2, wheel_column
from vleo_hil.gnc import quat
from vleo_hil.harness import Harness
from vleo_hil.messages import (
    GpsSample,
    GyroSample,
    MagnetometerSample,
    MagnetorquerCommand,
    MagnetorquerStatus,
    Message,
    PpuCommand,
    PpuTelemetry,
    StarTrackerSample,
    SunSensorSample,
    WheelCommand,
    WheelMode,
    WheelSample,
    encode,
)
from vleo_hil.zenoh_session import ZenohSettings

Quat = tuple[float, float, float, float]
IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)
#: Device kinds whose real part puts its own time on a sample (the Twinkle's solution
#: time, the OEM7's GPS time): their samples keep it. The others (rparam tables) are
#: time-tagged by the FSW with the cycle that received them (real time; docs/fsw.md).
DEVICE_TIME_KINDS = ("twinkle", "oem719")


@dataclass
class RxTiming:
    """Real time: per device, when the FSW read its frames (FSW clock) and how old they
    were by the device's time field, for the real-time quality figures."""

    MAX = 200_000
    periods_ns: dict[str, list[int]] = field(default_factory=dict)
    ages_ns: dict[str, list[int]] = field(default_factory=dict)
    last_ns: dict[str, int] = field(default_factory=dict)
    late: dict[str, int] = field(default_factory=dict)

    def record(self, name: str, read_ns: int, device_ns: int, period_ns: int,
               bound_ns: int) -> None:
        prev = self.last_ns.get(name)
        self.last_ns[name] = read_ns
        if prev is not None:
            lst = self.periods_ns.setdefault(name, [])
            if len(lst) < self.MAX:
                lst.append(read_ns - prev)
        age = read_ns - device_ns
        ages = self.ages_ns.setdefault(name, [])
        if len(ages) < self.MAX:
            ages.append(age)
        if age > bound_ns:
            self.late[name] = self.late.get(name, 0) + 1

    def reset_reads(self) -> None:
        """A new time base: intervals across it mean nothing."""
        self.last_ns.clear()

    def summary(self, nominal_ns: dict[str, int]) -> dict[str, dict[str, float]]:
        """Per device: frame period p50 [ms] and its jitter (|period - nominal|) p50/p99/
        max [ms], age at read p50/p99/max [ms], frames later than the bound."""
        import numpy as np

        out: dict[str, dict[str, float]] = {}
        for name, nom in nominal_ns.items():
            per = np.asarray(self.periods_ns.get(name, []), dtype=float)
            age = np.asarray(self.ages_ns.get(name, []), dtype=float)
            d: dict[str, float] = {"nominal_ms": nom / 1e6, "late": self.late.get(name, 0)}
            if per.size:
                jit = np.abs(per - nom) / 1e6
                d.update(period_p50_ms=float(np.percentile(per, 50)) / 1e6,
                         jitter_p50_ms=float(np.percentile(jit, 50)),
                         jitter_p99_ms=float(np.percentile(jit, 99)),
                         jitter_max_ms=float(jit.max()))
            if age.size:
                d.update(age_p50_ms=float(np.percentile(age, 50)) / 1e6,
                         age_p99_ms=float(np.percentile(age, 99)) / 1e6,
                         age_max_ms=float(age.max()) / 1e6)
            out[name] = d
        return out


@dataclass
class SensorSnapshot:
    """The latest accepted sample of each sensor and actuator status (None until the first).

    Samples are in their sensor frames; ``*_q_B2S`` hold the mountings (by
    tracker / sensor id) so the body-frame accessors can undo them.
    """

    gyro: GyroSample | None = None
    star: dict[int, StarTrackerSample] = field(default_factory=dict)
    sun: dict[int, SunSensorSample] = field(default_factory=dict)
    mag: MagnetometerSample | None = None
    gps: GpsSample | None = None
    wheels: dict[int, WheelSample] = field(default_factory=dict)
    magnetorquer: MagnetorquerStatus | None = None
    ppu: PpuTelemetry | None = None
    star_q_B2S: dict[int, Quat] = field(default_factory=dict)
    sun_q_B2S: dict[int, Quat] = field(default_factory=dict)
    mag_q_B2S: Quat = IDENTITY

    def ingest(self, msg: Message) -> None:
        if isinstance(msg, GyroSample):
            self.gyro = msg
        elif isinstance(msg, StarTrackerSample):
            self.star[msg.tracker_id] = msg
        elif isinstance(msg, SunSensorSample):
            self.sun[msg.sensor_id] = msg
        elif isinstance(msg, MagnetometerSample):
            self.mag = msg
        elif isinstance(msg, GpsSample):
            self.gps = msg
        elif isinstance(msg, WheelSample):
            self.wheels[msg.wheel_id] = msg
        elif isinstance(msg, MagnetorquerStatus):
            self.magnetorquer = msg
        elif isinstance(msg, PpuTelemetry):
            self.ppu = msg

    def star_q_ECI2B(self, tracker_id: int) -> np.ndarray | None:
        """Body attitude from one tracker's latest valid solution (None if none):
        q_ECI2B = q_ECI2S ∘ q_B2S* (quat.py composition rule)."""
        s = self.star.get(tracker_id)
        if s is None or not s.valid:
            return None
        q_B2S = np.asarray(self.star_q_B2S.get(tracker_id, IDENTITY))
        return quat.normalize(quat.multiply(np.asarray(s.q_ECI2S), quat.conjugate(q_B2S)))

    def sun_B(self, sensor_id: int) -> np.ndarray | None:
        """Unit Sun vector in body axes from one sun sensor's latest valid sample."""
        s = self.sun.get(sensor_id)
        if s is None or not s.valid:
            return None
        q_B2S = np.asarray(self.sun_q_B2S.get(sensor_id, IDENTITY))
        return quat.rotate(quat.conjugate(q_B2S), np.asarray(s.sun_S))

    def mag_B_T(self) -> np.ndarray | None:
        """Magnetic field in body axes [T] from the latest magnetometer sample."""
        if self.mag is None:
            return None
        return quat.rotate(quat.conjugate(np.asarray(self.mag_q_B2S)), np.asarray(self.mag.B_S_T))


class DeviceIO:
    """Links + drivers of the FSW side (see module docstring).

    :param record: if given, every actuator command is appended to this file
        as one JSON line (the determinism check compares these).
    :param can_log_dir: if given, every CAN frame the FSW sends and receives is
        logged to ``<dir>/<bus>.asc`` with flight-time stamps (the FSW side of
        the end-of-run reconciliation, :mod:`testbed.reconcile`).
    """

    def __init__(self, harness: Harness, settings: ZenohSettings,
                 record: Path | None = None, can_log_dir: Path | None = None) -> None:
        self.harness = harness
        self.rejects = RejectCounters()
        self.links: dict[str, Link] = open_links(harness, "fsw", settings, self.rejects,
                                                 can_log_dir=can_log_dir)
        self.drivers: list[DeviceDriver] = []
        for dev in harness.devices.values():
            self.drivers.append(make_driver(dev.kind, self.links[dev.bus].port(dev),
                                            self.rejects, dev.index, harness.epoch_utc))
        self.wheels = [d for d in self.drivers if isinstance(d, WheelDriver)]
        self.magnetorquer = next((d for d in self.drivers
                                  if isinstance(d, MagnetorquerDriver)), None)
        self.ppu = next((d for d in self.drivers if isinstance(d, PpuDriver)), None)
        self.sensors = SensorSnapshot()
        for d in self.drivers:
            q = d.port.device.q_B2S
            if d.kind == "twinkle":
                self.sensors.star_q_B2S[d.index] = q
            elif d.kind == "fss":
                self.sensors.sun_q_B2S[d.index] = q
            elif d.kind == "m315":
                self.sensors.mag_q_B2S = q
        self.commands_sent = 0
        self.rx_timing = RxTiming()
        #: real time: a read took two samples of one device since the flag was cleared
        self.burst = False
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
    def receive(self, t_ns: int, read_ns: int | None = None) -> None:
        """Read every link and decode every device into the snapshot.

        :param read_ns: real time: the FSW clock at the read. Samples of the kinds
            without a device time (not in :data:`DEVICE_TIME_KINDS`) are then time-tagged
            with the cycle ``t_ns`` that received them (the FSW's time, not the
            simulator's), and :attr:`rx_timing` records period and age. None (lockstep):
            samples as decoded (the receiving cycle's time by construction).
        """
        for link in self.links.values():
            link.pump(t_ns)
        for d in self.drivers:
            kinds: set[type] = set()
            for msg in d.poll():
                if read_ns is not None:
                    if type(msg) in kinds:
                        # two samples of a device in one read (a sender catching up
                        # after a stall): the stamp is not the latest one's time
                        self.burst = True
                    kinds.add(type(msg))
                    msg = self._stamp(d, msg, t_ns, read_ns)
                self.sensors.ingest(msg)

    def _stamp(self, d: DeviceDriver, msg: Message, t_ns: int, read_ns: int) -> Message:
        period = d.port.device.period_ns
        # a frame older than one period and one FSW tick at the read is late
        self.rx_timing.record(d.name, read_ns, msg.t_ns, period,
                              period + round(1e9 / self.harness.fsw_rate_Hz))
        if d.port.device.kind in DEVICE_TIME_KINDS:
            return msg
        d.last_rx_ns = t_ns
        return dataclasses.replace(msg, t_ns=t_ns)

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
        """Torque-mode command to each wheel (``hdot_Nm`` by wheel column)."""
        for w in self.wheels:
            cmd = WheelCommand(t_ns=t_ns, wheel_id=w.index, mode=WheelMode.TORQUE,
                               torque_Nm=float(hdot_Nm[wheel_column(w.index)]), speed_rpm=0.0)
            if w.command(cmd):
                self._log(cmd)

    def command_dipole(self, t_ns: int, m_B_Am2: list[float] | np.ndarray) -> bool:
        """Dipole command to the magnetorquer [A m² per body axis], each axis clipped to
        the ±0.3 A m² saturation (49). False if there is none or the command was refused."""
        if self.magnetorquer is None:
            return False
        m = [float(x) for x in m_B_Am2]
        if len(m) != 3 or not all(math.isfinite(x) for x in m):
            self.rejects.count(f"{self.magnetorquer.name}.tx", "nonfinite")
            return False
        m = [min(max(x, -GST600_DIPOLE_MAX_Am2), GST600_DIPOLE_MAX_Am2) for x in m]
        cmd = MagnetorquerCommand(t_ns=t_ns, dipole_B_Am2=(m[0], m[1], m[2]))
        if self.magnetorquer.command(cmd):
            self._log(cmd)
            return True
        return False

    def command_ppu(self, t_ns: int, voltage_V: float, enable: bool) -> bool:
        """Screen-voltage set-point [V] and enable to the thruster PPU. False if there is
        none or the set-point is outside what the PPU accepts (counted)."""
        if self.ppu is None:
            return False
        if not math.isfinite(voltage_V):
            self.rejects.count(f"{self.ppu.name}.tx", "nonfinite")
            return False
        cmd = PpuCommand(t_ns=t_ns, voltage_setpoint_V=float(voltage_V), enable=bool(enable))
        if self.ppu.command(cmd):
            self._log(cmd)
            return True
        return False

    # ------------------------------------------------------------------ status
    def health(self, t_ns: int, tick_ns: int) -> tuple[tuple[str, bool], ...]:
        """A device is healthy when it answered within three of its periods."""
        out = []
        for d in self.drivers:
            limit = 3 * d.port.device.period_ns + tick_ns
            ok = d.last_rx_ns is not None and t_ns - d.last_rx_ns <= limit
            out.append((d.name, ok))
        return tuple(out)

    def rejected(self) -> dict[str, int]:
        """Rejects so far, ``{"decoder/reason": count}`` (bad frames, CRCs, ranges, ...)."""
        return dict(self.rejects.as_pairs())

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
