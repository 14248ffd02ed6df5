"""GNC stage 7, the orbit law: the screen-voltage law (57) on the mean elements of the
estimate (cfg.orbit_law.elements), its integral held while GPS is stale; the thruster fires
only in NOMINAL and when enabled; a ground SET_VOLTAGE overrides the law. Pure."""

from __future__ import annotations

from dataclasses import dataclass

from fsw.control.orbit_law import OrbitLawState, law_elements, voltage_step
from fsw.gnc.common import NS
from fsw.gnc.config import GncConfig
from fsw.nav import DerivedNav
from vleo_hil.messages import Mode


@dataclass(frozen=True, slots=True)
class OrbitCommand:
    """Stage 7's PPU command and the law's state for the next cycle."""

    orbit: OrbitLawState
    voltage_V: float
    unclipped_V: float
    enable: bool


def orbit_law_step(orbit_state: OrbitLawState, d: DerivedNav | None, mode: Mode,
                   thruster_enabled: bool, manual_V: float | None, voltage_prev_V: float,
                   a_tgt: float, e_tgt: float, gps_used_ns: int | None, t_ns: int, dt: float,
                   cfg: GncConfig) -> OrbitCommand:
    """Stage 7: voltage and enable of this cycle (the previous voltage holds without an
    estimate)."""
    thr = thruster_enabled
    # voltage law (57) on the elements of cfg.orbit_law.elements; thruster only in NOMINAL
    volt = manual_V if manual_V is not None else voltage_prev_V
    unclipped = volt
    enable = bool(thr and mode == Mode.NOMINAL)
    if d is not None and manual_V is None:
        fresh_gps = gps_used_ns is not None and (t_ns - gps_used_ns) / NS <= cfg.gps_stale_s
        orbit_state, vc = voltage_step(orbit_state, *law_elements(d, cfg.orbit_law),
                                       a_tgt, e_tgt, dt, cfg.orbit_law,
                                       integrate=enable and fresh_gps)
        volt, unclipped = vc.voltage_V, vc.unclipped_V
    return OrbitCommand(orbit=orbit_state, voltage_V=volt, unclipped_V=unclipped, enable=enable)
