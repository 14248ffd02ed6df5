"""Quaternion algebra used everywhere in vleo-hil.

Convention (stated once, used everywhere): scalar first, Hamilton product,
``q = [q0, q1, q2, q3]`` with ``q0`` the scalar part. ``q_A2B`` is the
quaternion of the rotation that takes frame A onto frame B, so that a vector's
components transform as ``v_B = rotate(q_A2B, v_A)`` with
``rotate(q, v) = vec(q* ∘ [0, v] ∘ q)`` (passive, "frame rotation" form, as in
docs/model.md eq. (3): ``q̇_ECI2B = ½ q_ECI2B ∘ [0, ω_B]``).
Composition: ``q_A2C = q_A2B ∘ q_B2C``.

All functions take and return numpy float arrays and never mutate inputs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

IDENTITY: FloatArray = np.array([1.0, 0.0, 0.0, 0.0])


def multiply(p: FloatArray, q: FloatArray) -> FloatArray:
    """Hamilton product ``p ∘ q`` (scalar first)."""
    p0, p1, p2, p3 = p
    q0, q1, q2, q3 = q
    return np.array(
        [
            p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
            p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
            p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
            p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
        ]
    )


def conjugate(q: FloatArray) -> FloatArray:
    """Conjugate ``q*`` (the inverse of a unit quaternion)."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def normalize(q: FloatArray) -> FloatArray:
    """Unit quaternion with non-negative scalar part (the two signs are one rotation)."""
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n == 0.0:
        raise ValueError(f"cannot normalise quaternion {q!r}")
    out = np.asarray(q, dtype=float) / n
    return -out if out[0] < 0.0 else out


def to_dcm(q_A2B: FloatArray) -> FloatArray:
    """Direction cosine matrix ``C_BA`` with ``v_B = C_BA @ v_A``."""
    q0, q1, q2, q3 = q_A2B
    s0, s1, s2, s3 = q0 * q0, q1 * q1, q2 * q2, q3 * q3
    return np.array(
        [
            [s0 + s1 - s2 - s3, 2 * (q1 * q2 + q0 * q3), 2 * (q1 * q3 - q0 * q2)],
            [2 * (q1 * q2 - q0 * q3), s0 - s1 + s2 - s3, 2 * (q2 * q3 + q0 * q1)],
            [2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), s0 - s1 - s2 + s3],
        ]
    )


def from_dcm(C_BA: FloatArray) -> FloatArray:
    """Quaternion ``q_A2B`` of a DCM ``C_BA`` (Shepperd's method, robust near 180 deg)."""
    C = np.asarray(C_BA, dtype=float)
    tr = C[0, 0] + C[1, 1] + C[2, 2]
    cands = np.array([tr, C[0, 0], C[1, 1], C[2, 2]])
    i = int(np.argmax(cands))
    if i == 0:
        q0 = 0.5 * np.sqrt(1.0 + tr)
        q = [q0, (C[1, 2] - C[2, 1]) / (4 * q0), (C[2, 0] - C[0, 2]) / (4 * q0),
             (C[0, 1] - C[1, 0]) / (4 * q0)]
    elif i == 1:
        q1 = 0.5 * np.sqrt(1.0 + 2 * C[0, 0] - tr)
        q = [(C[1, 2] - C[2, 1]) / (4 * q1), q1, (C[0, 1] + C[1, 0]) / (4 * q1),
             (C[0, 2] + C[2, 0]) / (4 * q1)]
    elif i == 2:
        q2 = 0.5 * np.sqrt(1.0 + 2 * C[1, 1] - tr)
        q = [(C[2, 0] - C[0, 2]) / (4 * q2), (C[0, 1] + C[1, 0]) / (4 * q2), q2,
             (C[1, 2] + C[2, 1]) / (4 * q2)]
    else:
        q3 = 0.5 * np.sqrt(1.0 + 2 * C[2, 2] - tr)
        q = [(C[0, 1] - C[1, 0]) / (4 * q3), (C[0, 2] + C[2, 0]) / (4 * q3),
             (C[1, 2] + C[2, 1]) / (4 * q3), q3]
    return normalize(np.array(q))


def rotate(q_A2B: FloatArray, v_A: FloatArray) -> FloatArray:
    """Components in B of a vector given in A: ``v_B = C_BA v_A``."""
    return to_dcm(q_A2B) @ np.asarray(v_A, dtype=float)


def from_axis_angle(axis: FloatArray, angle_rad: float) -> FloatArray:
    """Quaternion of a frame rotation by ``angle_rad`` about unit ``axis``."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    h = 0.5 * angle_rad
    return np.concatenate(([np.cos(h)], np.sin(h) * a))


def angle_rad(q: FloatArray) -> float:
    """Rotation angle of ``q`` in [0, pi] (the principal angle of an attitude error)."""
    return float(2.0 * np.arctan2(np.linalg.norm(q[1:]), abs(q[0])))


def kinematics(q_A2B: FloatArray, omega_BA_B: FloatArray) -> FloatArray:
    """Quaternion rate ``q̇ = ½ q ∘ [0, ω]`` (docs/model.md eq. (3))."""
    return 0.5 * multiply(q_A2B, np.concatenate(([0.0], omega_BA_B)))


def propagate(q_A2B: FloatArray, omega_BA_B: FloatArray, dt_s: float) -> FloatArray:
    """Exact propagation over ``dt_s`` at constant body rate (exponential map)."""
    w = np.asarray(omega_BA_B, dtype=float)
    n = float(np.linalg.norm(w))
    if n * dt_s < 1e-12:
        dq = np.concatenate(([1.0], 0.5 * w * dt_s))
    else:
        h = 0.5 * n * dt_s
        dq = np.concatenate(([np.cos(h)], np.sin(h) * w / n))
    return normalize(multiply(q_A2B, dq))
