"""Types and small helpers shared by the GNC stages (fsw.gnc)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from vleo_hil.gnc import quat
from vleo_hil.gnc.orbit import norm3

FloatArray = NDArray[np.float64]
Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]
IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)
NS = 1_000_000_000
RPM_TO_RADPS = 2.0 * math.pi / 60.0
DEG = math.pi / 180.0


def wheel_key(wheel_id: int) -> str:
    """The FSW's key of a wheel (watchdogs, events): ``wheel<id>`` with the harness's
    1-based wheel id (GncConfig.wheel_ids); arrays over the wheels are in that order."""
    return f"wheel{wheel_id}"


def vec(x: Sequence[float]) -> FloatArray:
    return np.asarray(x, dtype=float)


def t3(a: FloatArray) -> Vec3:
    return (float(a[0]), float(a[1]), float(a[2]))


def t4(a: FloatArray) -> tuple[float, float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]), float(a[3]))


def exp_q(phi: FloatArray) -> FloatArray:
    n = norm3(phi)
    return quat.from_axis_angle(phi, n) if n > 1e-15 else quat.IDENTITY.copy()

