"""The flight software's GNC cycle: :func:`fsw.gnc.step.gnc_step` (see there and docs/fsw.md)."""

from fsw.gnc.config import (
    A_TARGET_MAX_M,
    A_TARGET_MIN_M,
    ACCEPTED,
    DENIED,
    DISTURBANCE_BUDGET,
    E_TARGET_MAX,
    FAILED,
    NAV_DEFAULTS,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    GncConfig,
    GroundRequest,
    SIGMA_ALPHA_HOLD_radps2,
    Telecommand,
    nav_defaults,
    orbit_target_ok,
)
from fsw.gnc.measurements import triad_q_ECI2B
from fsw.gnc.state import GncCommands, GncInputs, GncState, GncTelemetry, initial_state
from fsw.gnc.step import gnc_step

__all__ = [
    "ACCEPTED",
    "A_TARGET_MAX_M",
    "A_TARGET_MIN_M",
    "DENIED",
    "DISTURBANCE_BUDGET",
    "E_TARGET_MAX",
    "FAILED",
    "NAV_DEFAULTS",
    "TEMPORARILY_REJECTED",
    "UNSUPPORTED",
    "GncCommands",
    "GncConfig",
    "GncInputs",
    "GncState",
    "GncTelemetry",
    "GroundRequest",
    "SIGMA_ALPHA_HOLD_radps2",
    "Telecommand",
    "gnc_step",
    "initial_state",
    "nav_defaults",
    "orbit_target_ok",
    "triad_q_ECI2B",
]
