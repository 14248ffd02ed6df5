"""Wheel torque allocation (44)-(46), magnetorquer unloading (47)-(49), SAFE-mode rate
damping laws (pure functions)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fsw.control.attitude import C_RW
from vleo_hil.devices import GST600_DIPOLE_MAX_Am2, GSW600_H_MAX_Nms, GSW600_TORQUE_MAX_Nm
from vleo_hil.gnc.orbit import cross3

FloatArray = NDArray[np.float64]

#: Per-wheel torque limit [N m] (45) and momentum limit I_RW·ω_max [N m s] (46): the
#: GSW-600's datasheet (vleo_hil/devices.py).
TAU_MAX_WHEEL_Nm = GSW600_TORQUE_MAX_Nm
H_MAX_WHEEL_Nms = GSW600_H_MAX_Nms
#: Magnetorquer dipole limit per axis [A m²] (the GST-600's) and unloading gain k_MT
#: (47) [1/s].
M_MAX_Am2 = GST600_DIPOLE_MAX_Am2
K_MT = 8.7e-4


def clip_dipole(m_B_Am2: FloatArray, m_max_Am2: float = M_MAX_Am2) -> FloatArray:
    """Each axis to the dipole limit (49): the one clip of every dipole law (it keeps
    each component's sign, so a damping or unloading torque stays one)."""
    return np.clip(m_B_Am2, -m_max_Am2, m_max_Am2)


def _v(x: FloatArray, n: int, name: str) -> FloatArray:
    a = np.asarray(x, dtype=float)
    if a.shape != (n,) or not math.isfinite(a.sum()):
        raise ValueError(f"{name}: expected {n} finite values, got {a!r}")
    return a


@functools.lru_cache(maxsize=32)
def _pinv_default(avail: tuple[bool, ...]) -> FloatArray:
    return np.asarray(np.linalg.pinv(C_RW[:, np.array(avail)]), dtype=float)


def _pinv(C: FloatArray, avail: tuple[bool, ...]) -> FloatArray:
    """C_a⁺ over the available columns (cached for the default pyramid)."""
    if C is C_RW:
        return _pinv_default(avail)
    return np.asarray(np.linalg.pinv(C[:, np.array(avail)]), dtype=float)


@dataclass(frozen=True, slots=True)
class Allocation:
    """Wheel commands: ``hdot_Nm`` momentum rates (= wheel torques) [N m], the body torque
    ``tau_B_Nm`` they deliver (−C ḣ), the common ``scale`` ≤ 1 applied for saturation and
    the wheels ``used``."""

    hdot_Nm: FloatArray
    tau_B_Nm: FloatArray
    scale: float
    used: tuple[bool, ...]


def allocate_wheels(
    tau_B_Nm: FloatArray,
    failed: tuple[bool, ...] = (False, False, False, False),
    h_RW_Nms: FloatArray | None = None,
    C: FloatArray = C_RW,
    tau_max_Nm: float = TAU_MAX_WHEEL_Nm,
    h_max_Nms: float = H_MAX_WHEEL_Nms,
) -> Allocation:
    """Pseudo-inverse allocation ḣ = −C_a⁺ τ (44) over the available wheels.

    Failed wheels get zero and the pseudo-inverse is taken over the remaining columns
    (three pyramid wheels still span the body). If ``h_RW_Nms`` is given, a wheel at its
    momentum limit that would be driven further is dropped for this cycle (46). If any
    |ḣ_i| exceeds ``tau_max_Nm`` the whole vector is scaled down (45), keeping the torque
    direction.
    """
    tau = _v(tau_B_Nm, 3, "tau_B_Nm")
    nw = C.shape[1]
    if len(failed) != nw:
        raise ValueError(f"failed: expected {nw} flags, got {len(failed)}")
    avail = np.array([not f for f in failed])
    h = None if h_RW_Nms is None else _v(h_RW_Nms, nw, "h_RW_Nms")
    hdot = np.zeros(nw)
    for _ in range(nw + 1):  # each pass drops at least one speed-limited wheel
        hdot = np.zeros(nw)
        if not avail.any():
            break
        hdot[avail] = -_pinv(C, tuple(bool(a) for a in avail)) @ tau  # (44)
        if h is None:
            break
        stuck = avail & (np.abs(h) >= h_max_Nms) & (np.sign(hdot) == np.sign(h)) & (hdot != 0)
        if not stuck.any():
            break
        avail = avail & ~stuck
    peak = float(np.max(np.abs(hdot)))
    scale = 1.0 if peak <= tau_max_Nm else tau_max_Nm / peak  # (45), direction kept
    hdot = hdot * scale
    return Allocation(hdot, -C @ hdot, scale, tuple(bool(a) for a in avail))


def unloading_dipole(
    B_B_T: FloatArray,
    h_RW_Nms: FloatArray,
    k_MT: float = K_MT,
    m_max_Am2: float = M_MAX_Am2,
    C: FloatArray = C_RW,
) -> FloatArray:
    """Momentum-unloading dipole (47)-(49): m = (B/|B|²) × (−k_MT C h), clipped per axis.

    The resulting torque m × B = −k_MT (C h)_⊥B opposes the wheel momentum
    ((m × B)·(C h) ≤ 0, also after clipping, since clipping keeps each component's sign).
    """
    B = _v(B_B_T, 3, "B_B_T")
    h = _v(h_RW_Nms, C.shape[1], "h_RW_Nms")
    b2 = float(B @ B)
    if b2 == 0.0:
        raise ValueError("B_B_T: zero magnetic field; no unloading dipole defined")
    m = cross3(B / b2, -k_MT * (C @ h))  # (47)
    return clip_dipole(m, m_max_Am2)  # (48)-(49)


def gyro_damping_dipole(
    omega_BN_B_radps: FloatArray, B_B_T: FloatArray, k_Nms: float = 2e-4,
    m_max_Am2: float = M_MAX_Am2,
) -> FloatArray:
    """SAFE-mode magnetic rate damping from the gyro: m = k (ω × B)/|B|², clipped.

    The torque m × B = −k ω_⊥B removes rotational energy (ω·τ ≤ 0).
    """
    w = _v(omega_BN_B_radps, 3, "omega_BN_B_radps")
    B = _v(B_B_T, 3, "B_B_T")
    b2 = float(B @ B)
    if b2 == 0.0:
        raise ValueError("B_B_T: zero magnetic field")
    return clip_dipole(k_Nms * cross3(w, B) / b2, m_max_Am2)


def bdot_dipole(
    B_B_T: FloatArray, B_B_prev_T: FloatArray, dt_s: float, k_Am2sT: float = 2e5,
    m_max_Am2: float = M_MAX_Am2,
) -> FloatArray:
    """B-dot detumbling without a gyro: m = −k Ḃ_B with Ḃ_B ≈ (B − B_prev)/Δt, clipped.

    For a field fixed in inertial space Ḃ_B = −ω × B, so m × B = −k |B|² ω_⊥B (dissipative).
    """
    B = _v(B_B_T, 3, "B_B_T")
    Bp = _v(B_B_prev_T, 3, "B_B_prev_T")
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s: must be positive, got {dt_s!r}")
    return clip_dipole(-k_Am2sT * (B - Bp) / dt_s, m_max_Am2)


def rate_damping_torque(omega_BN_B_radps: FloatArray, k_Nms: float = 0.02) -> FloatArray:
    """SAFE-mode wheel rate damping τ = −k ω_BN [N m] (allocate with :func:`allocate_wheels`)."""
    return -k_Nms * _v(omega_BN_B_radps, 3, "omega_BN_B_radps")
