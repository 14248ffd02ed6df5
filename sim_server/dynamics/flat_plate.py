"""Flat-plate aerodynamics placeholder behind :class:`~sim_server.dynamics.interfaces.AeroModel`.

Until the panel-method table of ``sim_server.aero`` is used, the drag is that of a set of
flat plates (box faces and the two wings), each seen by the flow with its projected area:

    F_B = −½ ρ |u| u C_D Σ_k A_k |û·n_k|,   τ_B = Σ_k (r_cp,k − Δr_CoG) × F_k

with u the body-frame velocity relative to the air. It is a drag-only model (no lift),
good to the tens of percent against a free-molecular panel method for the nominal
attitude and meant only to exercise the interfaces.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sim_server.aero.layouts import DEFAULT_LAYOUT

FloatArray = NDArray[np.float64]

# 6U body 0.34 (x) x 0.2263 (y) x 0.1 (z) m is approximated by docs/model.md's A_f for the
# front face; wings 0.262 x 0.6 m normal to y_B, placed as the named layout says
# (sim_server.aero.layouts): symmetric, one on each z_B face, or wings_up, both above +z_B.
Plate = tuple[float, tuple[float, float, float], tuple[float, float, float]]
_BODY_PLATES: tuple[Plate, ...] = (
    (0.03, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    (0.034, (0.0, 1.0, 0.0), (0.0, 0.0, 0.0)),
    (0.077, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)),
)
_WING_AREA_M2 = 0.262 * 0.6
_WING_CENTRE_Z_M = 0.05 + 0.3
LAYOUT_PLATES: dict[str, tuple[Plate, ...]] = {
    "symmetric": (
        *_BODY_PLATES,
        (_WING_AREA_M2, (0.0, 1.0, 0.0), (0.0, 0.0, _WING_CENTRE_Z_M)),
        (_WING_AREA_M2, (0.0, 1.0, 0.0), (0.0, 0.0, -_WING_CENTRE_Z_M)),
    ),
    "wings_up": (
        *_BODY_PLATES,
        (2 * _WING_AREA_M2, (0.0, 1.0, 0.0), (0.0, 0.0, _WING_CENTRE_Z_M)),
    ),
}
_DEFAULT_PLATES = LAYOUT_PLATES[DEFAULT_LAYOUT]


class FlatPlateAero:
    """Drag-only flat-plate model (placeholder for the panel-method table).

    Args:
        Cd: drag coefficient of every plate (2.2, the classic free-molecular value).
        plates: (area_m2, unit normal in B, centre of pressure in B [m]) per plate
            (default: the plates of ``layout``).
        layout: named wing layout (``sim_server.aero.layouts``) when ``plates`` is None.
    """

    def __init__(
        self,
        Cd: float = 2.2,
        plates: tuple[Plate, ...] | None = None,
        layout: str = DEFAULT_LAYOUT,
    ) -> None:
        if plates is None:
            if layout not in LAYOUT_PLATES:
                raise ValueError(f"layout: unknown {layout!r} (layouts: "
                                 f"{', '.join(LAYOUT_PLATES)})")
            plates = LAYOUT_PLATES[layout]
        if not Cd > 0.0:
            raise ValueError(f"Cd: must be > 0, got {Cd}")
        self.Cd = float(Cd)
        self.area_m2 = np.array([p[0] for p in plates], dtype=float)
        self.normal_B = np.array([p[1] for p in plates], dtype=float)
        self.r_cp_B_m = np.array([p[2] for p in plates], dtype=float)
        if np.any(self.area_m2 < 0.0):
            raise ValueError("plates: negative area")

    def force_torque(
        self, u_rel_B_mps: FloatArray, rho_kgm3: float, dr_cog_B_m: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Drag force [N] and torque about the CoG [N m] in body axes (38)-(39)."""
        u = np.asarray(u_rel_B_mps, dtype=float)
        if u.shape != (3,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u_rel_B_mps: expected 3 finite numbers, got {u_rel_B_mps!r}")
        if not rho_kgm3 >= 0.0:
            raise ValueError(f"rho_kgm3: must be >= 0, got {rho_kgm3}")
        un = float(np.linalg.norm(u))
        if un == 0.0 or rho_kgm3 == 0.0:
            return np.zeros(3), np.zeros(3)
        proj = self.area_m2 * np.abs(self.normal_B @ (u / un))
        F_k = -0.5 * rho_kgm3 * un * self.Cd * proj[:, None] * u[None, :]
        arm = self.r_cp_B_m - np.asarray(dr_cog_B_m, dtype=float)[None, :]
        return F_k.sum(axis=0), np.cross(arm, F_k).sum(axis=0)
