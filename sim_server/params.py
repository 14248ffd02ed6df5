"""Spacecraft parameters of the truth model (docs/model.md section 1, 5, 6, 7).

:class:`SpacecraftParams` is a frozen dataclass whose defaults are the 6U reference
platform of docs/model.md. It can be built from a TOML table (``[spacecraft]`` by default)
and overridden key by key; every bad key or value raises :class:`ParamsError` naming
the key.

Example TOML::

    [spacecraft]
    mass_kg = 14.0
    dr_cog_B_m = [0.0, 0.02, 0.0]
    dissociation = true
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vleo_hil.devices import C_RW_PYRAMID as _C_RW_PYRAMID
from vleo_hil.devices import (
    GST600_DIPOLE_MAX_Am2,
    GSW600_INERTIA_kgm2,
    GSW600_SPEED_MAX_rpm,
    GSW600_TORQUE_MAX_Nm,
    PLATFORM_INERTIA_kgm2,
)

FloatArray = NDArray[np.float64]

#: Wheel configuration matrix C_RW (43): columns are the wheel spin axes in body axes
#: (the reference pyramid of vleo_hil/devices.py, re-exported for the simulator's users).
C_RW_PYRAMID = _C_RW_PYRAMID


class ParamsError(ValueError):
    """A spacecraft parameter is missing, unknown or invalid; the text names the key."""


def _vec(name: str, value: Any, n: int) -> tuple[float, ...]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParamsError(f"{name}: expected {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise ParamsError(f"{name}: expected {n} numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParamsError(f"{name}: non-finite value in {value!r}")
    return tuple(float(v) for v in arr)


def _mat(name: str, value: Any, rows: int, cols: int) -> tuple[tuple[float, ...], ...]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParamsError(f"{name}: expected a {rows}x{cols} matrix, got {value!r}") from None
    if arr.shape != (rows, cols):
        raise ParamsError(f"{name}: expected a {rows}x{cols} matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParamsError(f"{name}: non-finite value")
    return tuple(tuple(float(v) for v in row) for row in arr)


@dataclass(frozen=True, slots=True)
class SpacecraftParams:
    """Physical parameters of the spacecraft and its actuators (SI units).

    Attributes mirror docs/model.md tables; the name of each carries its unit.
    """

    # platform (section 1)
    mass_kg: float = 14.0
    inertia_B_kgm2: tuple[tuple[float, ...], ...] = (
        (PLATFORM_INERTIA_kgm2[0], 0.0, 0.0),
        (0.0, PLATFORM_INERTIA_kgm2[1], 0.0),
        (0.0, 0.0, PLATFORM_INERTIA_kgm2[2]),
    )
    dr_cog_B_m: tuple[float, ...] = (0.0, 0.0, 0.0)
    P_max_W: float = 100.0
    n_SA_B: tuple[float, ...] = (0.0, -1.0, 0.0)
    A_itk_m2: float = 0.01
    A_ref_m2: float = 0.03
    L_ref_m: float = 0.2
    # reaction wheels (43)-(46): the GSW-600's datasheet by default (vleo_hil/devices.py)
    C_RW: tuple[tuple[float, ...], ...] = C_RW_PYRAMID
    I_RW_kgm2: float = GSW600_INERTIA_kgm2
    wheel_torque_max_Nm: float = GSW600_TORQUE_MAX_Nm
    wheel_speed_max_rpm: float = GSW600_SPEED_MAX_rpm
    wheel_speed_loop_time_s: float = 0.1
    # magnetorquers (47)-(49): the GST-600's
    dipole_max_Am2: float = GST600_DIPOLE_MAX_Am2
    # ABEP (51)-(56)
    eta_c: float = 0.33
    eta_T: float = 0.33
    gamma: float = 0.9
    voltage_min_V: float = 1000.0
    voltage_max_V: float = 3000.0
    voltage_nominal_V: float = 1500.0
    dissociation: bool = False
    #: False (default): Δr_CoG is the CoG position w.r.t. the geometric centre and the
    #: thrust, acting through the geometric centre, gives τ_T = −Δr_CoG × T about the CoG
    #: (consistent with sim_server.aero's default for (39)). True: the sign printed in (55).
    printed_eq55_sign: bool = False
    # flat-plate aero placeholder
    Cd_flat: float = 2.2
    # Earth constants used by the dynamics core (EGM2008 header values)
    mu_m3ps2: float = 3.986004415e14
    R_earth_m: float = 6378136.3
    J2: float = 1.0826358191967e-3
    omega_earth_radps: float = 7.292115e-5

    def __post_init__(self) -> None:
        setter = object.__setattr__
        setter(self, "inertia_B_kgm2", _mat("inertia_B_kgm2", self.inertia_B_kgm2, 3, 3))
        setter(self, "C_RW", _mat("C_RW", self.C_RW, 3, 4))
        setter(self, "dr_cog_B_m", _vec("dr_cog_B_m", self.dr_cog_B_m, 3))
        setter(self, "n_SA_B", _vec("n_SA_B", self.n_SA_B, 3))
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.type in ("float", float):
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ParamsError(f"{f.name}: expected a number, got {v!r}")
                if not math.isfinite(float(v)):
                    raise ParamsError(f"{f.name}: non-finite value {v!r}")
                setter(self, f.name, float(v))
            elif f.type in ("bool", bool) and not isinstance(v, bool):
                raise ParamsError(f"{f.name}: expected true/false, got {v!r}")
        positive = (
            "mass_kg", "P_max_W", "A_itk_m2", "A_ref_m2", "L_ref_m", "I_RW_kgm2",
            "wheel_torque_max_Nm", "wheel_speed_max_rpm", "wheel_speed_loop_time_s",
            "dipole_max_Am2", "eta_c", "eta_T", "gamma", "voltage_min_V", "mu_m3ps2",
            "R_earth_m",
        )
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ParamsError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("eta_c", "eta_T"):
            if getattr(self, name) > 1.0:
                raise ParamsError(f"{name}: an efficiency must be <= 1, got {getattr(self, name)}")
        if not self.voltage_min_V <= self.voltage_nominal_V <= self.voltage_max_V:
            raise ParamsError(
                "voltage_nominal_V: must lie in [voltage_min_V, voltage_max_V], got "
                f"{self.voltage_nominal_V} not in [{self.voltage_min_V}, {self.voltage_max_V}]"
            )
        I = np.array(self.inertia_B_kgm2)
        if not np.allclose(I, I.T, rtol=0, atol=1e-12 * np.abs(I).max()):
            raise ParamsError("inertia_B_kgm2: must be symmetric")
        ev = np.linalg.eigvalsh(I)
        if ev.min() <= 0.0:
            raise ParamsError(f"inertia_B_kgm2: must be positive definite, eigenvalues {ev}")
        if ev.max() > ev.sum() - ev.max() + 1e-12:
            raise ParamsError(f"inertia_B_kgm2: violates the triangle inequality, {ev}")
        if abs(np.linalg.norm(self.n_SA_B) - 1.0) > 1e-9:
            raise ParamsError(f"n_SA_B: must be a unit vector, got {self.n_SA_B}")
        C = np.array(self.C_RW)
        if np.linalg.matrix_rank(C) < 3:
            raise ParamsError("C_RW: wheel axes must span 3 dimensions")
        if np.any(np.abs(np.linalg.norm(C, axis=0) - 1.0) > 1e-9):
            raise ParamsError("C_RW: columns must be unit spin axes")

    # ------------------------------------------------------------------ helpers
    @property
    def inertia(self) -> FloatArray:
        """Inertia matrix about the CoG in body axes [kg m²] as an array."""
        return np.array(self.inertia_B_kgm2)

    @property
    def C_RW_array(self) -> FloatArray:
        """Wheel configuration matrix (43) as a (3, 4) array."""
        return np.array(self.C_RW)

    @property
    def wheel_speed_max_radps(self) -> float:
        """Wheel speed limit (46) [rad/s]."""
        return self.wheel_speed_max_rpm * 2.0 * math.pi / 60.0

    @property
    def wheel_h_max_Nms(self) -> float:
        """Wheel momentum at the speed limit [N m s]."""
        return self.I_RW_kgm2 * self.wheel_speed_max_radps

    def replace(self, **overrides: Any) -> SpacecraftParams:
        """A copy with some fields replaced; unknown names raise :class:`ParamsError`."""
        names = {f.name for f in dataclasses.fields(self)}
        for key in overrides:
            if key not in names:
                raise ParamsError(f"{key}: unknown spacecraft parameter")
        return dataclasses.replace(self, **overrides)

    @classmethod
    def from_mapping(cls, table: dict[str, Any]) -> SpacecraftParams:
        """Defaults overridden by the entries of ``table`` (e.g. a parsed TOML table)."""
        if not isinstance(table, dict):
            raise ParamsError(f"spacecraft table: expected a table, got {type(table).__name__}")
        return cls().replace(**table)

    @classmethod
    def from_toml(
        cls, path: str | Path, table: str = "spacecraft", **overrides: Any
    ) -> SpacecraftParams:
        """Load ``[table]`` of a TOML file (missing table: all defaults) plus overrides."""
        p = Path(path)
        try:
            with p.open("rb") as fh:
                doc = tomllib.load(fh)
        except FileNotFoundError:
            raise ParamsError(f"{p}: parameter file not found") from None
        except tomllib.TOMLDecodeError as exc:
            raise ParamsError(f"{p}: invalid TOML ({exc})") from None
        except UnicodeDecodeError as exc:
            raise ParamsError(f"{p}: not a UTF-8 text file (byte {exc.start})") from None
        except OSError as exc:
            raise ParamsError(f"{p}: cannot read: {exc.strerror or exc}") from None
        node: Any = doc
        for part in table.split("."):
            if not isinstance(node, dict):
                raise ParamsError(f"{table}: not a table in {p}")
            node = node.get(part, {})
        merged = dict(node)
        merged.update(overrides)
        return cls.from_mapping(merged)
