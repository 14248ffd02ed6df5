"""GNC stage 2, ground commands: SET_MODE (carried to the mode stage), THRUSTER_ENABLE,
SET_VOLTAGE, SET_ORBIT_TARGET, PING. Each command gets a MAV_RESULT and a reason (why,
or what came of it: downlinked with the ack, docs/ground.md). Pure: no I/O, no clock."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from fsw.control.orbit_law import OrbitLawState
from fsw.gnc.config import (
    A_TARGET_MIN_M,
    ACCEPTED,
    DENIED,
    E_TARGET_MAX,
    UNSUPPORTED,
    GncConfig,
    GroundRequest,
    orbit_target_ok,
)
from fsw.gnc.state import GncState
from icd.events import FswEvent, event
from vleo_hil.messages import Mode


@dataclass(frozen=True, slots=True)
class CommandOutcome:
    """The orbit-control settings after this cycle's ground commands, and per command
    its result and reason (a SET_MODE's result is final only after the mode stage)."""

    a_target_m: float
    e_target: float
    thruster_enabled: bool
    manual_voltage_V: float | None
    orbit: OrbitLawState
    results: tuple[int, ...]
    reasons: tuple[str, ...]
    #: SET_MODE requests: (index into ``results``, target mode)
    pending_modes: tuple[tuple[int, Mode], ...]
    events: tuple[FswEvent, ...]


def commands_step(state: GncState, cfg: GncConfig, ground: Sequence[GroundRequest]
                  ) -> CommandOutcome:
    """Stage 2: apply the verified ground commands of this cycle in order."""
    events: list[FswEvent] = []
    a_tgt = cfg.a_target_m if state.a_target_m is None else state.a_target_m
    e_tgt = cfg.e_target if state.e_target is None else state.e_target
    thr = cfg.thruster_enabled if state.thruster_enabled is None else state.thruster_enabled
    manual_V = state.manual_voltage_V
    orbit_state = state.orbit
    results: list[int] = []
    reasons: list[str] = []  # per command: why (downlinked with the ack, docs/ground.md)
    pending_modes: list[tuple[int, Mode]] = []
    for cmd in ground:
        name, args = cmd.name, cmd.args
        why = ""
        try:
            if name == "SET_MODE":
                pending_modes.append((len(results), Mode(int(args["mode"]))))
                results.append(ACCEPTED)
            elif name == "THRUSTER_ENABLE":
                thr = bool(round(float(args["enable"])))
                results.append(ACCEPTED)
                why = f"thruster {'enabled' if thr else 'disabled'}"
                events.append(event("thruster_by_ground", enabled=thr))
            elif name == "SET_VOLTAGE":
                v = float(args["voltage_V"])
                lo_V, hi_V = cfg.orbit_law.phi_min_V, cfg.orbit_law.phi_max_V
                if not (lo_V <= v <= hi_V):
                    results.append(DENIED)
                    why = f"{v:g} V outside [{lo_V:g}, {hi_V:g}] V"
                else:
                    manual_V = v
                    results.append(ACCEPTED)
                    why = f"voltage {v:g} V"
            elif name == "SET_ORBIT_TARGET":
                a_new, e_new = float(args["a_target_km"]) * 1e3, float(args["e_target"])
                if not orbit_target_ok(a_new, e_new):
                    results.append(DENIED)
                    why = (f"a <= {A_TARGET_MIN_M / 1e3:.0f} km or e outside "
                           f"[0, {E_TARGET_MAX:g})")
                else:
                    a_tgt, e_tgt, manual_V = a_new, e_new, None
                    orbit_state = OrbitLawState()
                    results.append(ACCEPTED)
                    why = f"target a={a_new / 1e3:.1f} km e={e_new:.4g}"
                    events.append(event("orbit_target", a_target_m=a_new, e_target=e_new))
            elif name == "PING":
                results.append(ACCEPTED)
            else:
                results.append(UNSUPPORTED)
                why = f"unknown command {name}"
        except (KeyError, ValueError) as exc:
            results.append(DENIED)
            why = f"bad argument {exc}"
        reasons.append(why)
    return CommandOutcome(a_target_m=a_tgt, e_target=e_tgt, thruster_enabled=thr,
                          manual_voltage_V=manual_V, orbit=orbit_state,
                          results=tuple(results), reasons=tuple(reasons),
                          pending_modes=tuple(pending_modes), events=tuple(events))
