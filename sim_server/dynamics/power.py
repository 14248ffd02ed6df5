"""Solar-array power (docs/model.md (58)-(59))."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sim_server.params import SpacecraftParams
from vleo_hil.gnc import quat

FloatArray = NDArray[np.float64]


def sun_direction_B(
    q_ECI2B: FloatArray, r_ECI_m: FloatArray, r_sun_ECI_m: FloatArray
) -> FloatArray:
    """Unit vector from the spacecraft to the Sun in body axes (59)."""
    d = np.asarray(r_sun_ECI_m, dtype=float) - np.asarray(r_ECI_m, dtype=float)
    n = float(np.linalg.norm(d))
    if not np.isfinite(n) or n == 0.0:
        raise ValueError(f"r_sun_ECI_m: no Sun direction from {r_sun_ECI_m!r}")
    return quat.rotate(np.asarray(q_ECI2B, dtype=float), d / n)


def solar_array_power_W(
    q_ECI2B: FloatArray,
    r_ECI_m: FloatArray,
    r_sun_ECI_m: FloatArray,
    eclipse_factor: float,
    params: SpacecraftParams,
) -> float:
    """P_SA = c_ecl P_max max(0, n_SA,B · n_⊙,B) (58) [W].

    Args:
        q_ECI2B: attitude quaternion (scalar first).
        r_ECI_m: spacecraft position [m].
        r_sun_ECI_m: Earth→Sun vector [m].
        eclipse_factor: c_ecl in [0, 1] (1 = full Sun).
        params: P_max and the array normal n_SA,B.
    """
    if not 0.0 <= eclipse_factor <= 1.0:
        raise ValueError(f"eclipse_factor: must lie in [0, 1], got {eclipse_factor}")
    n_sun_B = sun_direction_B(q_ECI2B, r_ECI_m, r_sun_ECI_m)
    return float(eclipse_factor * params.P_max_W * max(0.0, float(np.dot(params.n_SA_B, n_sun_B))))
