"""Types and small helpers shared by the GNC stages (fsw.gnc)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from vleo_hil.devices import RPM_TO_RADPS as RPM_TO_RADPS  # re-exported for the stages
from vleo_hil.gnc import quat
from vleo_hil.gnc.orbit import norm3

FloatArray = NDArray[np.float64]
Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]
IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)
NS = 1_000_000_000
DEG = math.pi / 180.0


#: the FSW's watchdog name of each device kind; kinds with several instances carry the
#: harness device index (``star1``, ``wheel3``)
WATCHDOG_BASE: dict[str, str] = {"mpu3300": "gyro", "twinkle": "star", "fss": "sun",
                                 "m315": "mag", "oem719": "gps", "gsw600": "wheel",
                                 "gst600": "mtq", "ppu": "ppu"}
_NUMBERED = ("star", "sun", "wheel")


def watchdog_key(kind: str, index: int) -> str | None:
    """The watchdog key of the device of ``kind`` with harness index ``index`` (None:
    a kind the FSW does not watch)."""
    base = WATCHDOG_BASE.get(kind)
    if base is None:
        return None
    return base + (str(index) if base in _NUMBERED else "")


def wheel_key(wheel_id: int) -> str:
    """The FSW's key of a wheel (watchdogs, events): ``wheel<id>`` with the harness's
    1-based wheel id (GncConfig.wheel_ids); arrays over the wheels are in that order."""
    return f"{WATCHDOG_BASE['gsw600']}{wheel_id}"


def star_key(tracker_id: int) -> str:
    """The FSW's key of a star tracker (harness index ``tracker_id``)."""
    return f"{WATCHDOG_BASE['twinkle']}{tracker_id}"


def sun_key(sensor_id: int) -> str:
    """The FSW's key of a fine sun sensor (harness index ``sensor_id``)."""
    return f"{WATCHDOG_BASE['fss']}{sensor_id}"


def vec(x: Sequence[float]) -> FloatArray:
    return np.asarray(x, dtype=float)


def t3(a: FloatArray) -> Vec3:
    return (float(a[0]), float(a[1]), float(a[2]))


def t4(a: FloatArray) -> tuple[float, float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]), float(a[3]))


def exp_q(phi: FloatArray) -> FloatArray:
    n = norm3(phi)
    return quat.from_axis_angle(phi, n) if n > 1e-15 else quat.IDENTITY.copy()

