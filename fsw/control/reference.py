"""Attitude reference frames for the control law (pure functions).

* ``"vnb"`` (docs/model.md (5)-(7), the default): x along the inertial velocity, y along the
  orbit normal ``r × v``, z = x × y (zenith on a circular orbit).
* ``"wind"`` (named option, docs/fsw_algorithms.md section 4.2): x along the velocity
  relative to the co-rotating atmosphere ``u = v − ω⊕ × r`` (docs/model.md section 4 [fix], no
  wind model on board), y along ``r × u``, z = x × y. It is VNB turned in yaw by the
  crosswind angle (|β| ≤ 3.5° on the reference orbit) and in pitch by well under 0.01°:
  the wings are then edge-on to the flow, which minimises the aerodynamic pitch torque.

Both return the frame quaternion ``q_ECI2R`` and the frame's angular velocity w.r.t.
ECI in ECI axes ``omega_RN_ECI_radps``, exact for the given inertial acceleration.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from vleo_hil.gnc import orbit, quat
from vleo_hil.gnc.orbit import cross3, norm3

FloatArray = NDArray[np.float64]

REFERENCES = ("vnb", "wind")
#: Earth rotation rate [rad/s] (IERS; the same value as NavParams.omega_earth_radps).
OMEGA_EARTH_radps = 7.292115e-5


def _frame_rate(x: FloatArray, y: FloatArray, z: FloatArray, xd: FloatArray,
                yd: FloatArray, zd: FloatArray) -> FloatArray:
    """ω of an orthonormal frame from its axes and their derivatives (ė_i = ω × e_i)."""
    return x * float(yd @ z) + y * float(zd @ x) + z * float(xd @ y)


def wind_frame(r_ECI_m: FloatArray, v_ECI_mps: FloatArray, a_ECI_mps2: FloatArray,
               omega_earth_radps: float = OMEGA_EARTH_radps
               ) -> tuple[FloatArray, FloatArray]:
    """Wind-aligned frame W: ``(q_ECI2W, omega_WN_ECI_radps)``.

    ``u = v − ω⊕ × r``, ``u̇ = a − ω⊕ × v``; x = u/|u|, y = (r × u)/|r × u|, z = x × y;
    ẋ = (u̇ − x (x·u̇))/|u|, ḣ = v × u + r × u̇ for h = r × u, ẏ = (ḣ − y (y·ḣ))/|h|,
    ż = ẋ × y + x × ẏ, and ω = x (ẏ·z) + y (ż·x) + z (ẋ·y).
    """
    r = np.asarray(r_ECI_m, dtype=float)
    v = np.asarray(v_ECI_mps, dtype=float)
    a = np.asarray(a_ECI_mps2, dtype=float)
    if r.shape != (3,) or v.shape != (3,) or a.shape != (3,):
        raise ValueError("wind_frame: r_ECI_m, v_ECI_mps and a_ECI_mps2 must be 3-vectors")
    if not math.isfinite(omega_earth_radps):
        raise ValueError(f"wind_frame: omega_earth_radps must be finite, got "
                         f"{omega_earth_radps!r}")
    w_e = np.array([0.0, 0.0, omega_earth_radps])
    u = v - cross3(w_e, r)
    ud = a - cross3(w_e, v)
    un = norm3(u)
    h = cross3(r, u)
    hn = norm3(h)
    if not (un > 0.0 and hn > 1e-9 * un * norm3(r)):
        raise ValueError("wind_frame: the relative velocity is zero or radial")
    x = u / un
    y = h / hn
    z = cross3(x, y)
    xd = (ud - x * float(x @ ud)) / un
    hd = cross3(v, u) + cross3(r, ud)
    yd = (hd - y * float(y @ hd)) / hn
    zd = cross3(xd, y) + cross3(x, yd)
    C = np.vstack((x, y, z))  # rows: W axes in ECI, v_W = C v_ECI
    return quat.normalize(quat.from_dcm(C)), _frame_rate(x, y, z, xd, yd, zd)


def reference_frame(kind: str, r_ECI_m: FloatArray, v_ECI_mps: FloatArray,
                    a_ECI_mps2: FloatArray, mu_m3ps2: float = orbit.MU_EARTH_m3ps2,
                    omega_earth_radps: float = OMEGA_EARTH_radps
                    ) -> tuple[FloatArray, FloatArray]:
    """``(q_ECI2R, omega_RN_ECI_radps)`` of the reference ``kind`` ("vnb" or "wind")."""
    if kind == "vnb":
        return (orbit.q_ECI2VNB(r_ECI_m, v_ECI_mps),
                orbit.omega_VN_ECI(r_ECI_m, v_ECI_mps, a_ECI_mps2, mu_m3ps2))
    if kind == "wind":
        return wind_frame(r_ECI_m, v_ECI_mps, a_ECI_mps2, omega_earth_radps)
    raise ValueError(f"reference: one of {REFERENCES}, got {kind!r}")


def reference_error(q_ECI2B: FloatArray, omega_BN_B_radps: FloatArray, q_ECI2R: FloatArray,
                    omega_RN_ECI_radps: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Attitude and rate of the body relative to the reference R (as docs/model.md (36)-(37)):
    ``q_R2B = q_ECI2R* ∘ q_ECI2B`` and ``omega_BR_B = omega_BN_B − C_BN omega_RN_N``."""
    q = quat.normalize(np.asarray(q_ECI2B, dtype=float))
    q_err = quat.normalize(quat.multiply(quat.conjugate(np.asarray(q_ECI2R, dtype=float)), q))
    w = np.asarray(omega_BN_B_radps, dtype=float) - quat.to_dcm(q) @ np.asarray(
        omega_RN_ECI_radps, dtype=float)
    return q_err, w


__all__ = [
    "REFERENCES",
    "OMEGA_EARTH_radps",
    "reference_error",
    "reference_frame",
    "wind_frame",
]
