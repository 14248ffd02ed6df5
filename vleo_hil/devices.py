"""Datasheet facts of the spacecraft's devices and the one wheel numbering.

Each number here is a property of the device (docs/model.md Table 1), defined once on
the floor every program may import: the codecs take their command limits from it, the
FSW its allocation and momentum limits, the simulator its spacecraft defaults and the
telemetry dictionary its red limits. A scenario may fly a different spacecraft
(``SpacecraftParams``), but the devices of the harness stay these.

Wheel numbering: a wheel is named by its harness device index ``wheel_id`` (1..4, the
order of the ``gsw600`` devices in the harness, :attr:`vleo_hil.harness.DeviceSpec.index`)
everywhere a message or a log names it; arrays over the wheels (columns of C_RW,
momentum vectors, the downlink's ``rw0..rw3`` channels) are indexed by
:func:`wheel_column`, the one place that turns one into the other.
"""

from __future__ import annotations

import math

#: rpm -> rad/s
RPM_TO_RADPS = 2.0 * math.pi / 60.0

# --- GomSpace NanoTorque GSW-600 reaction wheel
#: rotor inertia about the spin axis [kg m²]
GSW600_INERTIA_kgm2 = 3e-5
#: speed limit of a command [rpm] (46)
GSW600_SPEED_MAX_rpm = 6000.0
#: torque limit of a command [N m] (45)
GSW600_TORQUE_MAX_Nm = 1.5e-3
#: momentum at the speed limit, I_RW·ω_max [N m s] (46)
GSW600_H_MAX_Nms = GSW600_INERTIA_kgm2 * GSW600_SPEED_MAX_rpm * 2.0 * math.pi / 60.0

# --- GomSpace NanoTorque GST-600 magnetorquer
#: dipole saturation per axis [A m²] (49)
GST600_DIPOLE_MAX_Am2 = 0.3

#: wheels of the pyramid (the columns of C_RW, (43))
N_WHEELS = 4

# --- the reference platform (docs/model.md section 1)
_S3 = math.sqrt(3.0) / 2.0
#: wheel configuration matrix C_RW (43), rows x, y, z of the body; column j is the spin
#: axis of wheel column j (wheel id j + 1)
C_RW_PYRAMID: tuple[tuple[float, ...], ...] = (
    (-_S3, _S3, 0.0, 0.0),
    (0.0, 0.0, -_S3, _S3),
    (0.5, 0.5, 0.5, 0.5),
)
#: principal inertia of the platform [kg m²] (the simulator's default, the FSW's model)
PLATFORM_INERTIA_kgm2: tuple[float, float, float] = (0.466, 0.432, 0.139)

# --- sensor noise (docs/model.md section 1: datasheet 3σ figures, here as 1σ). The
# emulators draw it, the FSW's filter is tuned to it, the campaign generator draws it.
_DEG = math.pi / 180.0
#: MPU-3300 gyro: rate white noise [rad/s], bias drift [rad/s²] of a first-order
#: Gauss-Markov bias with correlation time [s]
MPU3300_SIGMA_RATE_radps = 0.15 / 3 * _DEG
MPU3300_SIGMA_BIAS_DRIFT_radps2 = 0.015 / 3 * _DEG
MPU3300_BIAS_TAU_s = 600.0
#: Twinkle star tracker: attitude error per axis [rad]
TWINKLE_SIGMA_rad = 0.03 / 3 * _DEG
#: NanoSense FSS fine sun sensor: error across the line of sight [rad]
FSS_SIGMA_rad = 2.0 / 3 * _DEG
#: OEM719 GPS: position error per ECEF axis [m]
OEM719_SIGMA_R_m = 4.5 / 3
#: NanoSense M315 magnetometer: field error per axis [T]
M315_SIGMA_T = 5e-9 / 3


def wheel_column(wheel_id: int) -> int:
    """Column (0-based, of C_RW and of every per-wheel array) of wheel ``wheel_id`` (the
    1-based harness device index); ValueError outside 1..:data:`N_WHEELS`."""
    if isinstance(wheel_id, bool) or not isinstance(wheel_id, int) \
            or not 1 <= wheel_id <= N_WHEELS:
        raise ValueError(f"wheel_id: must be 1..{N_WHEELS}, got {wheel_id!r}")
    return wheel_id - 1


def wheel_id_of_column(column: int) -> int:
    """The wheel id (1-based) of array column ``column`` (inverse of :func:`wheel_column`)."""
    if isinstance(column, bool) or not isinstance(column, int) \
            or not 0 <= column < N_WHEELS:
        raise ValueError(f"wheel column: must be 0..{N_WHEELS - 1}, got {column!r}")
    return column + 1
