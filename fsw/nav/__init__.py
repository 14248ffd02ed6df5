"""Flight-software navigation: the paper's 16-state additive EKF and a multiplicative
(error-state) alternative, as pure functions (see docs/fsw_algorithms.md)."""

from fsw.nav.ekf import Update
from fsw.nav.filter import (
    DerivedNav,
    NavInputs,
    NavOutput,
    NavState,
    derived_outputs,
    error_covariance,
    init_state,
    nav_step,
)
from fsw.nav.params import MEAS_NAMES, NavParams

__all__ = [
    "MEAS_NAMES",
    "DerivedNav",
    "NavInputs",
    "NavOutput",
    "NavParams",
    "NavState",
    "Update",
    "derived_outputs",
    "error_covariance",
    "init_state",
    "nav_step",
]
