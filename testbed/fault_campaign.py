"""Fault campaign: every fault of the vocabulary once against the closed loop, one table.

One lockstep run of ``vleo-hil up`` in which the faults of
:func:`sim_server.faults.campaign_plan` follow each other: a settling period, then for
every fault ``fault_s`` seconds active and ``recover_s`` seconds of quiet (the fault's
*window* is onset to the next onset). The faults reach the simulator either as the
``[[faults]]`` array of a scenario file (``up --scenario FILE``, when ``up`` offers it)
or, live, through the fault injector on ``vleo/sim/fault/inject`` at the simulated onset
(:class:`icd.fault_injection.FaultClient`; the ack carries the tick at which the fault
really started, and the window is measured from there).

The verdicts use only what an operator and the truth give:

* the FSW's output lines ``fsw: t = X s: <event>`` (watchdogs ``<key> failed (silent)``,
  ``navigation reset``, ``mode A -> B (reason)``),
* the run's ground archive ``ground.sqlite`` (mode, device health mask, failed-wheel
  mask, NIS of every sensor, attitude source, PPU fault flags, rejected frames, the
  orbit estimate),
* the truth topic ``vleo/sim/truth/state`` (true pointing error w.r.t. VNB and the mean
  semi-major axis, :func:`testbed.scenarios.hil.truth_rows`).

See docs/fault_campaign.md for how to read the table and the measured table.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import re
import sys
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from icd import events as fsw_events
from icd.events import FswEvent
from sim_server.faults import KINDS, TARGET_DEVICE_KINDS, Fault, FaultError, campaign_plan
from testbed.scenarios.setup import dumps_toml
from vleo_hil.messages import Mode

NS_PER_S = 1_000_000_000
_EVENT_RE = re.compile(r"fsw: t = (-?[0-9.]+) s: (.*)$")

#: archive channels the verdicts read.
ARCHIVE_CHANNELS = (
    "fsw.mode", "fsw.device_ok_mask", "fsw.wheels_failed_mask", "fsw.rejected_frames",
    "nav.attitude_source", "nav.nis_gyro", "nav.nis_star_tracker", "nav.nis_sun",
    "nav.nis_gps", "abep.fault_flags", "orbit.rx_m", "orbit.ry_m", "orbit.rz_m",
)
#: nav.attitude_source codes (icd/teledict.py).
ATTITUDE_SOURCES = {0: "none", 1: "star_tracker", 2: "sun"}
#: the FSW's watchdog key of each harness device kind (fsw.gnc.GncConfig.from_harness).
class CampaignError(RuntimeError):
    """The campaign could not be run (bad settings, the run failed, a fault not injected)."""


# --------------------------------------------------------------------------- the plan


@dataclass(frozen=True, slots=True)
class CampaignItem:
    """One row of the campaign: one fault kind, applied as one or more faults at once.

    :param kind: fault kind (a key of :data:`sim_server.faults.KINDS`).
    :param faults: the faults of the row (``st_blind`` blinds every star tracker so
        that the attitude source has to change; every other kind is one fault).
    :param onset_s: onset [s of simulation time].
    :param end_s: first instant without the fault [s].
    :param window_end_s: end of the row's observation window (the next onset) [s].
    """

    kind: str
    faults: tuple[Fault, ...]
    onset_s: float
    end_s: float
    window_end_s: float

    @property
    def target(self) -> str:
        return "+".join(f.target for f in self.faults)

    @property
    def params(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.faults[0].params}


def plan_campaign(harness: Any, kinds: Sequence[str] | None = None, fault_s: float = 30.0,
                  recover_s: float = 90.0, settle_s: float = 240.0) -> list[CampaignItem]:
    """The campaign's rows: the faults of ``campaign_plan(harness)`` one after another.

    Row ``i`` starts at ``settle_s + i (fault_s + recover_s)`` and lasts ``fault_s``.

    :param kinds: fault kinds to run, in this order (None: the whole vocabulary in the
        order of :data:`~sim_server.faults.KINDS`); an unknown kind or one without a
        target in the harness raises :class:`CampaignError`.
    :param fault_s, recover_s, settle_s: [s], positive.
    """
    for name, v in (("fault_s", fault_s), ("recover_s", recover_s), ("settle_s", settle_s)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise CampaignError(f"{name}: must be a positive number of seconds, got {v!r}")
    base = {f.kind: f for f in campaign_plan(harness, settle_s, fault_s)}
    if kinds is None:
        kinds = list(base)
    seen: set[str] = set()
    for k in kinds:
        if k not in KINDS:
            raise CampaignError(f"--kinds: unknown fault kind {k!r} (one of {', '.join(KINDS)})")
        if k not in base:
            raise CampaignError(f"--kinds: {k} has no fitting target in the harness")
        if k in seen:
            raise CampaignError(f"--kinds: {k} given twice")
        seen.add(k)
    period = fault_s + recover_s
    items = []
    for i, k in enumerate(kinds):
        onset = settle_s + i * period
        f0 = base[k]
        targets = [f0.target]
        if k == "st_blind":  # one blinded tracker of two changes nothing: blind them all
            targets = [d.name for d in harness.devices.values()
                       if d.kind in TARGET_DEVICE_KINDS["star_tracker"]]
        faults = tuple(
            Fault.make(k, t, onset, fault_s, f"c_{k}" + (f"_{j}" if len(targets) > 1 else ""),
                       **dict(f0.params))
            for j, t in enumerate(targets))
        items.append(CampaignItem(k, faults, onset, onset + fault_s, onset + period))
    return items


def scenario_toml(items: Sequence[CampaignItem], duration_s: float, seed: int = 1,
                  attitude0: str = "vnb", fidelity: str = "fast") -> str:
    """The campaign as a scenario file for ``vleo-hil up --scenario`` (docs/faults.md
    "Scenario files"): VNB-aligned start, orbit held (thruster on, no raise), and the
    ``[[faults]]`` schedule. ``fidelity="fast"``: J2 gravity and the analytic Sun (the
    scenario's environment wins over ``up --fidelity``); "full": the scenario defaults."""
    if fidelity not in ("fast", "full"):
        raise CampaignError(f"fidelity: fast or full, got {fidelity!r}")
    doc: dict[str, Any] = {
        "scenario": {
            "id": "fault_campaign",
            "description": "every fault of the vocabulary once, one after another",
            "kind": "attitude", "fidelity": "hil", "duration_s": float(duration_s),
            "output_dt_s": 1.0, "seed": int(seed),
        },
        "orbit": {"attitude0": attitude0},
        "control": {"thruster_enable": True, "delta_a_target_m": 0.0},
    }
    if fidelity == "fast":
        doc["environment"] = {"gravity_kind": "j2", "sun_model": "analytic"}
    faults: list[dict[str, Any]] = []
    for it in items:
        for f in it.faults:
            row: dict[str, Any] = {"id": f.fault_id, "kind": f.kind, "target": f.target,
                                   "start_s": f.start_ns / NS_PER_S}
            if f.duration_ns is not None:
                row["duration_s"] = f.duration_ns / NS_PER_S
            if f.params:
                row["params"] = dict(f.params)
            faults.append(row)
    if faults:
        doc["faults"] = faults
    return "# vleo-hil fault campaign (written by testbed.fault_campaign)\n" + dumps_toml(doc)


def watchdog_devices(harness: Any) -> dict[str, str]:
    """FSW watchdog key -> harness device name (``gyro``, ``star1``, ``wheel3``, ...), as
    :meth:`fsw.gnc.GncConfig.from_harness` numbers them."""
    from fsw.gnc.common import watchdog_key

    out = {}
    for dev in harness.devices.values():
        key = watchdog_key(dev.kind, dev.index)
        if key is not None:
            out[key] = dev.name
    return out


# --------------------------------------------------------------------------- observations


@dataclass
class Observations:
    """What the campaign saw of one run.

    :param events: the FSW's typed events (icd.events) as (t [s], event), in order.
    :param archive: channel -> (t [s], value) arrays from the ground archive.
    :param truth: :func:`testbed.scenarios.hil.truth_rows` of the truth samples
        (1 s apart), plus ``a_mean_m`` and ``r_ECI_m`` per row.
    :param device_names: harness device names in the order of the FSW's device mask.
    :param watchdog_keys: FSW watchdog key -> device name.
    """

    events: list[tuple[float, FswEvent]]
    archive: dict[str, tuple[np.ndarray, np.ndarray]]
    truth: list[dict[str, float]]
    device_names: tuple[str, ...]
    watchdog_keys: dict[str, str] = field(default_factory=dict)

    def channel(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        return self.archive.get(name, (np.zeros(0), np.zeros(0)))

    def mode_at(self, t_s: float) -> Mode:
        """The FSW's mode at ``t_s`` from its ``mode_change`` events (BOOT before the
        first): the FSW's own word, immune to time stamps garbled on the way down."""
        mode = Mode.BOOT
        for t, ev in self.events:
            if t > t_s:
                break
            if ev.name == "mode_change" and ev.get("to_mode") in Mode.__members__:
                mode = Mode[str(ev.get("to_mode"))]
        return mode

    def value_at(self, name: str, t_s: float) -> float:
        """The latest archived value at or before ``t_s`` (nan: none yet)."""
        t, v = self.channel(name)
        i = int(np.searchsorted(t, t_s, side="right")) - 1
        return float(v[i]) if i >= 0 else math.nan


def parse_event_lines(lines: Iterable[str]) -> list[tuple[float, str]]:
    """(t [s], text) of every ``fsw: t = X s: <event>`` line (supervisor prefixes such as
    ``[fsw]`` allowed): the human rendering, for logs; the campaign reads the typed
    events (:attr:`RunOutput.events`)."""
    out = []
    for line in lines:
        m = _EVENT_RE.search(line)
        if m:
            out.append((float(m.group(1)), m.group(2).strip()))
    return out


def read_archive(path: Path, channels: Sequence[str] = ARCHIVE_CHANNELS
                 ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Channel -> (t [s], value) of the run's ground archive (sorted by time)."""
    from ground.archive import Archive

    if not Path(path).exists():
        raise CampaignError(f"no ground archive at {path}")
    arch = Archive(f"sqlite:///{Path(path).resolve()}")
    try:
        rows = arch.samples(channels=channels)
    finally:
        arch.close()
    acc: dict[str, list[tuple[float, float]]] = {c: [] for c in channels}
    for s in rows:
        acc[s.channel].append((s.t_ns / NS_PER_S, s.value))
    return {c: (np.array([a for a, _ in v]), np.array([b for _, b in v]))
            for c, v in acc.items()}


# --------------------------------------------------------------------------- verdicts


@dataclass(frozen=True, slots=True)
class Verdicts:
    """Thresholds of the verdicts.

    :param pointing_ok_deg: true pointing error below which the loop counts as pointing
        (the FSW's NOMINAL entry threshold, fsw.modes.ModeLimits.nominal_enter_deg).
    :param hold_s: shortest good stretch at the end of a window that counts as
        recovered [s].
    :param nis_gate: NIS above which the FSW's filter rejects a 3-dof measurement
        (chi-square at the FSW's gate probability, fsw.nav.params.NavParams).
    :param nis_min_samples: archived NIS samples above the gate that make a detection
        (one sample a run is chance at p = 1e-4 per update).
    """

    pointing_ok_deg: float = 1.0
    hold_s: float = 10.0
    nis_gate: float = 21.1
    nis_min_samples: int = 2

    @classmethod
    def from_fsw(cls) -> Verdicts:
        """Thresholds from the FSW's own parameters (read only)."""
        from fsw.modes import ModeLimits
        from fsw.nav.ekf import gate_threshold
        from fsw.nav.params import NavParams

        p = NavParams().gate_probability
        gate = gate_threshold(p, 3) if p is not None else math.inf
        return cls(pointing_ok_deg=ModeLimits().nominal_enter_deg, nis_gate=gate)


@dataclass(frozen=True, slots=True)
class Detection:
    """One FSW check that reacted: ``check`` (what), ``t_s`` (when) [s]."""

    check: str
    t_s: float


_NIS_SENSOR = {"nav.nis_gyro": "gyro", "nav.nis_star_tracker": "star tracker",
               "nav.nis_sun": "sun", "nav.nis_gps": "GPS"}


def detections(obs: Observations, t0_s: float, t1_s: float, v: Verdicts) -> list[Detection]:
    """Every FSW check that reacted in ``[t0_s, t1_s)``, earliest first."""
    found: dict[str, float] = {}

    def add(check: str, t: float) -> None:
        if check not in found or t < found[check]:
            found[check] = t

    watched: set[str] = set()
    for te, ev in obs.events:
        if not t0_s <= te < t1_s:
            continue
        if ev.name == "device_silent":
            key = str(ev.get("device"))
            dev = obs.watchdog_keys.get(key, key)
            watched.add(dev)
            add(f"wheel failure ({key} watchdog)" if key.startswith("wheel")
                else f"watchdog {key}", te)
        elif ev.name == "nav_reset":
            add("navigation reset", te)
        elif ev.name == "wheel_off_track":
            add(f"wheel tracking ({ev.get('device')})", te)
        elif ev.name == "mtq_axis_failed":
            add(f"dipole tracking (mtq {ev.get('axis')})", te)
        elif ev.name == "gps_no_fix":
            add("GPS no-fix monitor", te)
        elif ev.name == "ppu_fault_flags" and ev.get("flags") != 0:
            add("PPU fault monitor", te)
        elif ev.name == "mode_change":
            add(f"mode {ev.get('from_mode')}->{ev.get('to_mode')}", te)
    for ch, sensor in _NIS_SENSOR.items():
        t, val = obs.channel(ch)
        sel = (t >= t0_s) & (t < t1_s) & (val > v.nis_gate)
        if int(np.count_nonzero(sel)) >= v.nis_min_samples:
            add(f"NIS gate {sensor}", float(t[sel][0]))
    t, val = obs.channel("nav.attitude_source")
    sel = (t >= t0_s) & (t < t1_s) & (val != 1.0)
    for code in sorted(set(val[sel].tolist())):
        name = ATTITUDE_SOURCES.get(int(code), str(code))
        add(f"attitude source -> {name}", float(t[sel & (val == code)][0]))
    t, val = obs.channel("abep.fault_flags")
    sel = (t >= t0_s) & (t < t1_s) & (val != 0.0)
    for flags in sorted(set(val[sel].astype(int).tolist())):
        add(f"PPU fault flag 0x{flags:02x}", float(t[sel & (val == flags)][0]))
    t, val = obs.channel("fsw.rejected_frames")
    before = obs.value_at("fsw.rejected_frames", t0_s - 1e-9)
    sel = (t >= t0_s) & (t < t1_s)
    if np.any(sel):
        ref = before if math.isfinite(before) else float(val[sel][0])
        grown = sel & (val > ref)
        if np.any(grown):
            n = int(np.max(val[sel]) - ref)
            add(f"frame checks ({n} rejected)", float(t[grown][0]))
    t, val = obs.channel("fsw.device_ok_mask")
    full = (1 << len(obs.device_names)) - 1
    sel = (t >= t0_s) & (t < t1_s)
    for i, dev in enumerate(obs.device_names):
        if dev in watched:
            continue  # the watchdog already names it
        bad = sel & ((val.astype(np.int64) & (1 << i)) == 0) & (val.astype(np.int64) <= full)
        if np.any(bad):
            add(f"device health {dev}", float(t[bad][0]))
    return sorted((Detection(c, tt) for c, tt in found.items()),
                  key=lambda d: (d.t_s, _rank(d.check), d.check))


#: order of the checks at equal times: the specific check before its consequences.
_RANKS = ("watchdog", "wheel failure", "PPU fault flag", "attitude source", "NIS gate",
          "frame checks", "device health", "navigation reset", "mode")


def _rank(check: str) -> int:
    return next((i for i, r in enumerate(_RANKS) if check.startswith(r)), len(_RANKS))


def primary(dets: Sequence[Detection]) -> Detection | None:
    """The detection of a row: the first specific check; a mode change only when no
    other check reacted (a mode change is the reaction to a check)."""
    specific = [d for d in dets if not d.check.startswith("mode ")]
    return specific[0] if specific else (dets[0] if dets else None)


def _healthy_at(obs: Observations, t_s: float, q_err_deg: float, v: Verdicts) -> bool:
    full = (1 << len(obs.device_names)) - 1
    return (obs.mode_at(t_s) == Mode.NOMINAL
            and obs.value_at("fsw.device_ok_mask", t_s) == float(full)
            and obs.value_at("nav.attitude_source", t_s) == 1.0
            and q_err_deg < v.pointing_ok_deg)


def recovery_s(obs: Observations, end_s: float, window_end_s: float, v: Verdicts
               ) -> float | None:
    """Seconds after ``end_s`` from which the loop is back *and stays back* to the end of
    the window (at least ``hold_s``): mode NOMINAL, every device healthy, attitude from
    the star trackers and true pointing error below ``pointing_ok_deg``; None if the
    window ends before that (or the last good stretch is shorter than ``hold_s``)."""
    start: float | None = None
    t_last: float | None = None
    for r in obs.truth:
        t = r["t_s"]
        if t < end_s or t >= window_end_s:
            continue
        t_last = t
        if _healthy_at(obs, t, r["q_err_deg"], v):
            if start is None:
                start = t
        else:
            start = None
    if start is None or t_last is None or t_last - start < v.hold_s:
        return None
    return max(0.0, start - end_s)


def mode_reaction(obs: Observations, t0_s: float, t1_s: float) -> str:
    """The mode sequence of the FSW's transitions in the window (``-`` if none)."""
    seq: list[str] = []
    for t, ev in obs.events:
        if ev.name == "mode_change" and t0_s <= t < t1_s:
            if not seq:
                seq.append(str(ev.get("from_mode")))
            seq.append(str(ev.get("to_mode")))
    return "->".join(seq) if seq else "-"


def excursions(obs: Observations, t0_s: float, t1_s: float) -> dict[str, float]:
    """Max true pointing error [deg], max |Δ mean a| from the value at ``t0_s`` [m] and
    max position error of the FSW's orbit estimate [m] over ``[t0_s, t1_s)``."""
    rows = [r for r in obs.truth if t0_s <= r["t_s"] < t1_s]
    out = {"max_pointing_deg": math.nan, "max_da_mean_m": math.nan,
           "max_nav_pos_err_m": math.nan}
    if not rows:
        return out
    out["max_pointing_deg"] = max(r["q_err_deg"] for r in rows)
    a0 = rows[0]["a_mean_km"]
    out["max_da_mean_m"] = max(abs(r["a_mean_km"] - a0) for r in rows) * 1e3
    tx, x = obs.channel("orbit.rx_m")
    _, y = obs.channel("orbit.ry_m")
    _, z = obs.channel("orbit.rz_m")
    if len(tx) and len(tx) == len(y) == len(z):
        idx = {round(t, 3): i for i, t in enumerate(tx.tolist())}
        errs = []
        for r in rows:
            i = idx.get(round(r["t_s"], 3))
            if i is not None:
                errs.append(math.dist((x[i], y[i], z[i]),
                                      (r["r_ECI_m_x"], r["r_ECI_m_y"], r["r_ECI_m_z"])))
        if errs:
            out["max_nav_pos_err_m"] = max(errs)
    return out


def analyse(items: Sequence[CampaignItem], obs: Observations, v: Verdicts,
            baseline: tuple[float, float] | None = None) -> list[dict[str, Any]]:
    """One table row per item (and a first ``baseline`` row over ``baseline`` (t0, t1)
    [s], the quiet settled stretch before the first fault, if given)."""
    rows: list[dict[str, Any]] = []
    if baseline is not None:
        b0, b1 = baseline
        det = detections(obs, b0, b1, v)
        first = primary(det)
        rows.append({"fault": "baseline", "target": "-", "params": {},
                     "onset_s": b0, "end_s": b1, "window_end_s": b1,
                     "start_mode": obs.mode_at(b0).name,
                     "detected": _fmt_det(first, b0) if first else "none",
                     "detected_by": first.check if first else None,
                     "delay_s": None,
                     "checks": [{"check": d.check, "delay_s": d.t_s - b0} for d in det],
                     "mode_reaction": mode_reaction(obs, b0, b1),
                     "recovered": None, "recovery_s": None, **excursions(obs, b0, b1)})
    for it in items:
        det = detections(obs, it.onset_s, it.window_end_s, v)
        first = primary(det)
        rec = recovery_s(obs, it.end_s, it.window_end_s, v)
        rows.append({
            "fault": it.kind, "target": it.target, "params": it.params,
            "onset_s": it.onset_s, "end_s": it.end_s, "window_end_s": it.window_end_s,
            "start_mode": obs.mode_at(it.onset_s - 1e-6).name,
            "detected": _fmt_det(first, it.onset_s) if first else "none",
            "detected_by": first.check if first else None,
            "delay_s": first.t_s - it.onset_s if first else None,
            "checks": [{"check": d.check, "delay_s": d.t_s - it.onset_s} for d in det],
            "mode_reaction": mode_reaction(obs, it.onset_s, it.window_end_s),
            "recovered": rec is not None, "recovery_s": rec,
            **excursions(obs, it.onset_s, it.window_end_s)})
    return rows


def _fmt_det(d: Detection, t0_s: float) -> str:
    return f"{d.check} after {d.t_s - t0_s:.1f} s"


# --------------------------------------------------------------------------- output

_COLS = ("fault", "target", "start", "detected", "mode reaction", "recovered", "pointing",
         "da_mean", "nav |dr|")


def format_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The campaign table as fixed-width text."""
    cells = []
    for r in rows:
        rec = ("-" if r["recovered"] is None else
               f"yes, {r['recovery_s']:.0f} s" if r["recovered"] else "no")
        cells.append((r["fault"], r["target"], r["start_mode"], r["detected"],
                      r["mode_reaction"], rec,
                      _num(r["max_pointing_deg"], "deg", 2), _num(r["max_da_mean_m"], "m", 1),
                      _num(r["max_nav_pos_err_m"], "m", 1)))
    widths = [max(len(c[i]) for c in [_COLS, *cells]) for i in range(len(_COLS))]
    out = ["  ".join(h.ljust(w) for h, w in zip(_COLS, widths, strict=True))]
    out.append("  ".join("-" * w for w in widths))
    out += ["  ".join(c.ljust(w) for c, w in zip(cell, widths, strict=True)) for cell in cells]
    return "\n".join(out)


def format_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The campaign table as a Markdown table (docs/fault_campaign.md)."""
    head = ("fault", "target", "start mode", "detected (check, delay after onset)",
            "other checks", "mode reaction", "recovered (after fault end)", "max pointing [deg]",
            "max Δa_mean [m]", "max nav position error [m]")
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        rec = ("-" if r["recovered"] is None else
               f"yes, {r['recovery_s']:.0f} s" if r["recovered"] else "no")
        others = "; ".join(f"{c['check']} ({c['delay_s']:.1f} s)" for c in r["checks"][1:])
        out.append("| " + " | ".join((
            f"`{r['fault']}`", r["target"], r["start_mode"], r["detected"], others or "-",
            r["mode_reaction"],
            rec, _num(r["max_pointing_deg"], "", 2), _num(r["max_da_mean_m"], "", 1),
            _num(r["max_nav_pos_err_m"], "", 1))) + " |")
    return "\n".join(out)


def _num(x: Any, unit: str, nd: int) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:.{nd}f}" + (f" {unit}" if unit else "")


def write_outputs(rows: Sequence[Mapping[str, Any]], out: Path, meta: Mapping[str, Any]
                  ) -> tuple[Path, Path]:
    """``campaign.json`` (meta + rows), ``campaign.csv`` (one line per row) and
    ``campaign.md`` (the Markdown table) in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    pj, pc = out / "campaign.json", out / "campaign.csv"
    pj.write_text(json.dumps({**meta, "rows": list(rows)}, indent=2, default=_jsonable))
    (out / "campaign.md").write_text(format_markdown(rows) + "\n")
    cols = ("fault", "target", "params", "onset_s", "end_s", "window_end_s", "start_mode",
            "detected_by", "delay_s", "checks", "mode_reaction", "recovered", "recovery_s",
            "max_pointing_deg", "max_da_mean_m", "max_nav_pos_err_m")
    with pc.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([json.dumps(r[c]) if c == "params" else
                        "; ".join(f"{d['check']} @{d['delay_s']:.1f}s" for d in r[c])
                        if c == "checks" else "" if r[c] is None else r[c] for c in cols])
    return pj, pc


def _jsonable(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return str(x)


# --------------------------------------------------------------------------- the run


@dataclass
class RunOutput:
    """What :func:`run_closed_loop` collected."""

    returncode: int
    lines: list[str]
    truth: list[dict[str, Any]]
    injected: dict[str, dict[str, Any]]
    errors: list[str]
    wall_time_s: float
    #: the FSW's typed events from Zenoh (icd.events.EVENT_KEY) as (t [s], event)
    events: list[tuple[float, FswEvent]] = field(default_factory=list)


def run_closed_loop(duration_s: float, run_dir: Path, extra_args: Sequence[str] = (),
                    inject: Sequence[CampaignItem] = (), timeout_s: float | None = None,
                    on_line: Callable[[str], None] | None = None,
                    python: str = sys.executable) -> RunOutput:
    """``vleo-hil up --lockstep`` for ``duration_s`` [s]; truth kept every 1 s
    (:func:`testbed.scenarios.hil.run_hil`).

    :param inject: rows whose faults are injected live (``vleo/sim/fault/inject``) when
        the simulation reaches their onset; the acks' start times land in ``injected``
        (fault id -> ack). Empty: the faults come from a scenario file in ``extra_args``.
    :param timeout_s: wall-clock limit [s] (None: none).
    """
    from icd.fault_injection import FaultClient
    from testbed.scenarios.hil import run_hil

    lines: list[str] = []
    injected: dict[str, dict[str, Any]] = {}
    errors: list[str] = []
    now = {"t_ns": -1}
    tick = threading.Condition()
    stop = threading.Event()

    def seen_line(line: str) -> None:
        lines.append(line)
        if on_line is not None:
            on_line(line)

    def on_truth(msg: Any) -> None:
        with tick:
            now["t_ns"] = max(now["t_ns"], msg.t_ns)
            tick.notify_all()

    def injector(client: Any) -> None:
        for it in inject:
            onset_ns = round(it.onset_s * NS_PER_S)
            with tick:
                while now["t_ns"] < onset_ns - NS_PER_S // 10 and not stop.is_set():
                    tick.wait(0.2)
            if stop.is_set():
                return
            for f in it.faults:
                req = {"op": "inject", "kind": f.kind, "target": f.target,
                       "duration_s": (f.duration_ns or 0) / NS_PER_S,
                       "params": {k: list(v) if isinstance(v, tuple) else v
                                  for k, v in f.params}, "fault_id": f.fault_id}
                try:
                    ans = client.request(req, timeout_s=10.0)
                except FaultError as exc:
                    ans = {"ok": False, "error": str(exc)}
                if ans is None or not ans.get("ok"):
                    errors.append(f"{f.fault_id}: not injected: "
                                  + ("no answer from the simulator's fault injector"
                                     if ans is None else str(ans.get("error"))))
                else:
                    injected[f.fault_id] = ans

    events: list[tuple[float, FswEvent]] = []
    bad_events: list[str] = []

    def on_event(sample: Any) -> None:
        try:
            t_ns, ev = fsw_events.decode(bytes(sample.payload.to_bytes()))
        except fsw_events.EventError as exc:  # counted and reported, the run goes on
            bad_events.append(str(exc))
            return
        with tick:
            events.append((t_ns / NS_PER_S, ev))

    def on_session(session: Any) -> Callable[[], None] | None:
        sub = session.declare_subscriber(fsw_events.EVENT_KEY, on_event)
        if not inject:
            return sub.undeclare
        client = FaultClient(session)
        worker = threading.Thread(target=injector, args=(client,), daemon=True)
        worker.start()

        def cleanup() -> None:
            stop.set()
            worker.join(timeout=15)
            client.close()
            sub.undeclare()

        return cleanup

    res = run_hil(duration_s, run_dir, extra_args, sample_dt_s=1.0, timeout_s=timeout_s,
                  python=python, on_line=seen_line, on_truth=on_truth,
                  on_session=on_session, raise_on_timeout=False)
    if res.timed_out:
        errors.append(f"the run exceeded {timeout_s:g} s of wall time")
    if bad_events:
        errors.append(f"{len(bad_events)} FSW events not understood: {bad_events[0]}")
    return RunOutput(res.returncode, lines, res.truth, injected, errors, res.wall_time_s,
                     sorted(events, key=lambda e: e[0]))


#: kinds whose damage outlasts the fault, so they get a run of their own (measured,
#: docs/fault_campaign.md): ``bus_corrupt`` - a corrupted CAN frame that passes the
#: drivers' checks can carry a wrong sample time (the sequence check now resynchronises
#: after three frames, the time stamp is not checked); ``wheel_stuck`` - the FSW's wheel
#: tracking check latches the seized wheel as failed until the FSW restarts (by
#: design), so later faults on that wheel would act on a wheel it no longer uses.
ISOLATED_KINDS: tuple[str, ...] = ("bus_corrupt", "wheel_stuck")


@dataclass(frozen=True, slots=True)
class CampaignSettings:
    """Settings of :func:`run_campaign` (times in simulated seconds)."""

    out: Path
    kinds: tuple[str, ...] | None = None
    fault_s: float = 30.0
    recover_s: float = 90.0
    fidelity: str = "fast"
    harness: str | None = None
    #: "auto" or "scenario" (a scenario file: faults at exact simulation times), or
    #: "inject" (live injection when the simulation reaches each onset).
    via: str = "auto"
    #: settling before the first fault [s]. From a VNB start the FSW's filter resets once
    #: at ~39 s and re-enters NOMINAL at ~103 s, pointing < 0.1 deg from ~180 s; from the
    #: ECI-aligned spine default (live injection) NOMINAL comes at ~165 s.
    settle_s: float = 240.0
    timeout_s: float | None = None
    #: kinds that get a closed-loop run of their own (lasting damage, see
    #: :data:`ISOLATED_KINDS`).
    isolate: tuple[str, ...] = ISOLATED_KINDS
    #: longest run [s]: from a VNB start the wheels near saturation after ~2600 s (the
    #: unloading does not keep up with the aero torque), so the campaign is cut into runs
    #: that end well before (each starts afresh and settles).
    max_run_s: float = 1500.0


@dataclass
class CampaignResult:
    rows: list[dict[str, Any]]
    items: list[CampaignItem]
    meta: dict[str, Any]
    run: RunOutput
    errors: list[str]


def run_campaign(s: CampaignSettings, on_line: Callable[[str], None] | None = None
                 ) -> CampaignResult:
    """Plan, run, analyse; raises :class:`CampaignError` on bad settings.

    The kinds of ``s.isolate`` (faults that leave lasting damage) each get a run of their
    own after the shared run of all the others; the rows come back in the order of
    ``s.kinds`` (a ``baseline`` row per run first).
    """
    from vleo_hil.harness import HarnessError, load_harness

    if s.fidelity not in ("fast", "full"):
        raise CampaignError(f"--fidelity: fast or full, got {s.fidelity!r}")
    if s.via not in ("auto", "scenario", "inject"):
        raise CampaignError(f"--via: auto, scenario or inject, got {s.via!r}")
    try:
        harness = load_harness(s.harness)
    except HarnessError as exc:
        raise CampaignError(str(exc)) from None
    via = "scenario" if s.via == "auto" else s.via
    plan = campaign_runs(harness, s)
    order = [it.kind for it in plan_campaign(harness, s.kinds, s.fault_s, s.recover_s,
                                             s.settle_s)]
    rows: list[dict[str, Any]] = []
    items: list[CampaignItem] = []
    runs: list[dict[str, Any]] = []
    errors: list[str] = []
    last: RunOutput | None = None
    v = Verdicts.from_fsw()
    for name, g_items in plan:
        g_rows, g_items, g_meta, last = _run_group(harness, g_items, s, via, s.out / name,
                                                   v, on_line)
        for r in g_rows:
            r["run"] = name
            if r["fault"] == "baseline":
                r["target"] = name
        rows += g_rows
        items += g_items
        runs.append(g_meta)
        errors += [f"{name}: {e}" for e in g_meta["errors"]]
    rank = {k: i for i, k in enumerate(order)}
    faults = sorted((r for r in rows if r["fault"] != "baseline"), key=lambda r: rank[r["fault"]])
    rows = [r for r in rows if r["fault"] == "baseline"] + faults
    items.sort(key=lambda it: rank[it.kind])
    assert last is not None
    meta = {"via": via, "fidelity": s.fidelity, "fault_s": s.fault_s,
            "recover_s": s.recover_s, "settle_s": s.settle_s, "isolated": list(s.isolate),
            "duration_s": sum(r["duration_s"] for r in runs),
            "wall_time_s": sum(r["wall_time_s"] for r in runs),
            "t_nominal_s": runs[0]["t_nominal_s"], "runs": runs, "errors": errors,
            "verdicts": dataclasses.asdict(v)}
    return CampaignResult(rows, items, meta, last, errors)


def campaign_runs(harness: Any, s: CampaignSettings) -> list[tuple[str, list[CampaignItem]]]:
    """The closed-loop runs of the campaign: (run directory name, its rows). The kinds
    not isolated share runs of at most ``s.max_run_s``; each kind of ``s.isolate`` has
    a run of its own. Raises :class:`CampaignError` on bad kinds or times."""
    order = [it.kind for it in plan_campaign(harness, s.kinds, s.fault_s, s.recover_s,
                                             s.settle_s)]
    bad = [k for k in s.isolate if k not in KINDS]
    if bad:
        raise CampaignError(f"--isolate: unknown fault kind {bad[0]!r}")
    shared = [k for k in order if k not in s.isolate]
    chunks = split_runs(shared, s.settle_s, s.fault_s + s.recover_s, s.max_run_s)
    groups = [(f"run{i + 1}" if len(chunks) > 1 else "run", c) for i, c in enumerate(chunks)]
    groups += [(f"run_{k}", [k]) for k in order if k in s.isolate]
    return [(name, plan_campaign(harness, kinds, s.fault_s, s.recover_s, s.settle_s))
            for name, kinds in groups]


def split_runs(kinds: Sequence[str], settle_s: float, period_s: float, max_run_s: float
               ) -> list[list[str]]:
    """``kinds`` cut into as few runs as keep each run (settle plus one period per
    fault) within ``max_run_s``, of near-equal sizes, order kept; at least one fault
    per run."""
    if not kinds:
        return []
    per_run = max(1, int((max_run_s - settle_s) // period_s))
    n = -(-len(kinds) // per_run)
    size, extra = divmod(len(kinds), n)
    out, i = [], 0
    for j in range(n):
        k = size + (1 if j < extra else 0)
        out.append(list(kinds[i:i + k]))
        i += k
    return out


def _run_group(harness: Any, items: list[CampaignItem], s: CampaignSettings, via: str,
               run_dir: Path, v: Verdicts, on_line: Callable[[str], None] | None
               ) -> tuple[list[dict[str, Any]], list[CampaignItem], dict[str, Any], RunOutput]:
    """One closed-loop run of ``items`` in ``run_dir`` and its rows."""
    from testbed.scenarios.hil import truth_rows

    duration = items[-1].window_end_s
    extra = ["--fidelity", s.fidelity]
    if s.harness:
        extra += ["--harness", s.harness]
    run_dir.mkdir(parents=True, exist_ok=True)
    if via == "scenario":
        scen = run_dir / "campaign_scenario.toml"
        scen.write_text(scenario_toml(items, duration, seed=int(harness.seed),
                                      fidelity=s.fidelity))
        extra += ["--scenario", str(scen)]
        run = run_closed_loop(duration, run_dir, extra, (), s.timeout_s, on_line)
    else:
        run = run_closed_loop(duration, run_dir, extra, items, s.timeout_s, on_line)
        items = [_shift_to_ack(it, run.injected) for it in items]
    (run_dir / "up.log").write_text("\n".join(run.lines) + "\n")
    errors = list(run.errors)
    if run.returncode != 0:
        errors.append(f"vleo-hil up exited with {run.returncode}: "
                      + " | ".join(run.lines[-5:]))
    if not run.truth:
        errors.append("no truth samples received from the simulator")
    archive: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    bad_time = 0
    if (run_dir / "ground.sqlite").exists():
        archive, bad_time = _in_run(read_archive(run_dir / "ground.sqlite"), duration)
    else:
        errors.append(f"no ground archive in {run_dir}")
    rows_t = truth_rows(run.truth) if run.truth else []
    _write_truth(run_dir / "truth.csv", rows_t)
    obs = Observations(list(run.events), archive, rows_t,
                       tuple(harness.devices), watchdog_devices(harness))
    # the quiet stretch before the first fault: its last 60 s, from 30 s after NOMINAL
    t0 = items[0].onset_s
    t_nom = max((t for t, e in obs.events if t < t0 and e.name == "mode_change"
                 and e.get("to_mode") == "NOMINAL"), default=None)
    baseline = None
    if t_nom is not None and t_nom + 30.0 < t0 - 10.0:
        baseline = (max(t_nom + 30.0, t0 - 60.0), t0)
    rows = analyse(items, obs, v, baseline)
    meta = {"run_dir": str(run_dir), "kinds": [it.kind for it in items],
            "duration_s": duration, "t_nominal_s": t_nom, "baseline_s": baseline,
            "wall_time_s": run.wall_time_s, "returncode": run.returncode,
            "archive_samples_outside_run": bad_time, "errors": errors}
    return rows, items, meta, run


def _in_run(archive: dict[str, tuple[np.ndarray, np.ndarray]], duration_s: float
            ) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], int]:
    """The archive without samples stamped outside ``[0, duration_s]`` (+1 s), and how
    many were left out (a bad time stamp reached the ground)."""
    out, bad = {}, 0
    for ch, (t, val) in archive.items():
        ok = (t >= 0.0) & (t <= duration_s + 1.0)
        bad += int(np.count_nonzero(~ok))
        out[ch] = (t[ok], val[ok])
    return out, bad


def _write_truth(path: Path, rows: Sequence[Mapping[str, float]]) -> None:
    """The truth rows the verdicts used (t, pointing error, mean a, position)."""
    cols = ("t_s", "q_err_deg", "omega_err_dps", "a_mean_km", "r_ECI_m_x", "r_ECI_m_y",
            "r_ECI_m_z")
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([r[c] for c in cols])


def _shift_to_ack(it: CampaignItem, acks: Mapping[str, dict[str, Any]]) -> CampaignItem:
    """The row with its onset at the tick the simulator really started its first fault."""
    ack = acks.get(it.faults[0].fault_id)
    if ack is None or "t_ns" not in ack:
        return it
    onset = int(ack["t_ns"]) / NS_PER_S
    d = onset - it.onset_s
    return dataclasses.replace(it, onset_s=onset, end_s=it.end_s + d)


__all__ = [
    "ARCHIVE_CHANNELS", "ISOLATED_KINDS", "CampaignError", "CampaignItem", "CampaignResult",
    "CampaignSettings", "Detection", "Observations", "RunOutput", "Verdicts", "analyse",
    "detections", "excursions", "format_markdown", "format_table", "mode_reaction",
    "parse_event_lines", "plan_campaign", "primary", "read_archive", "recovery_s",
    "run_campaign", "run_closed_loop", "scenario_toml", "split_runs",
    "watchdog_devices", "write_outputs",
]
