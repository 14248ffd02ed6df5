"""GNC stage 1, FDIR on the inputs: which samples are new, the device watchdogs, the wheel
and magnetorquer tracking checks, and (after the navigation stage, on the wheel momenta)
the wheel-saturation forecast. Pure functions: no I/O, no clock.

A device whose last sample is older than its timeout (GncConfig.timeouts_ns) is failed;
it recovers when it speaks again. A wheel or magnetorquer axis that does not follow its
command is failed and latched until the FSW restarts (docs/fsw.md section 2).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from fsw import fdir
from fsw.control.actuators import H_MAX_WHEEL_Nms
from fsw.control.attitude import C_RW
from fsw.gnc.common import NS, RPM_TO_RADPS, FloatArray, star_key, sun_key, vec, wheel_key
from fsw.gnc.config import GncConfig
from fsw.gnc.state import GncInputs, GncState
from fsw.nav import models as nm
from icd.events import FswEvent, event
from icd.faults import describe_fault_flags
from vleo_hil.gnc.orbit import norm3
from vleo_hil.messages import GpsSample, GyroSample, StarTrackerSample, SunSensorSample


@dataclass(frozen=True, slots=True)
class Health:
    """What stage 1 found: this cycle's fresh samples and every device's health."""

    #: last sample time used per device key (sorted), for the next cycle
    last_ns: tuple[tuple[str, int], ...]
    #: fresh samples (None / empty: nothing new this cycle)
    gyro: GyroSample | None
    stars: Mapping[int, StarTrackerSample]
    suns: tuple[SunSensorSample, ...]
    gps: GpsSample | None
    #: whether the last GPS log had a fix, and the last PPU fault flags (events on change)
    gps_fix: bool | None
    ppu_flags: int
    #: device keys the watchdogs hold failed (sorted)
    failed: tuple[str, ...]
    gyro_ok: bool
    mag_ok: bool
    mtq_ok: bool
    #: wheel tracking check: per wheel (t_ns, h) of the last sample used, cycles off the
    #: command, latched wheel keys, the momentum a failing wheel dumped [N m s, wheel axes]
    #: and the ids of the wheels whose sample was rejected as corrupted
    wheel_h_prev: tuple[tuple[int, float], ...] | None
    wheel_off_track: tuple[int, ...]
    wheels_latched: tuple[str, ...]
    dh_unexpected_Nms: FloatArray
    wheels_rejected: tuple[int, ...]
    #: magnetorquer tracking check: cycles off per axis, failed axes, and 1/0 per axis
    #: (an open rod produces no dipole)
    mtq_off_track: tuple[int, int, int]
    mtq_axes_failed: tuple[bool, bool, bool]
    mtq_live: FloatArray
    #: per wheel of GncConfig.wheel_ids: silent or latched
    wheels_failed: tuple[bool, ...]
    events: tuple[FswEvent, ...]

    @property
    def failed_set(self) -> frozenset[str]:
        return frozenset(self.failed)


def _fresh(last: dict[str, int], key: str, t_ns: int) -> bool:
    if t_ns > last.get(key, -1):
        last[key] = t_ns
        return True
    return False


def mtq_tracking(state: GncState, inputs: GncInputs, cfg: GncConfig, silent: set[str],
                  events: list[FswEvent]) -> tuple[tuple[int, int, int], tuple[bool, bool, bool]]:
    """The magnetorquer tracking check (GncConfig.mtq_track_*): does each axis produce the
    dipole commanded to it? Compares a fresh GST-600 status with the last two commands
    (the status may precede the newest one being applied)."""
    off = list(state.mtq_off_track)
    failed = list(state.mtq_axes_failed)
    m = inputs.magnetorquer
    cmd = state.dipole_cmd_prev
    fresh = m is not None and m.t_ns > dict(state.last_ns).get("mtq", -1)
    if m is None or cmd is None or not fresh or "mtq" in silent:
        return state.mtq_off_track, state.mtq_axes_failed
    for i, ax in enumerate("xyz"):
        if failed[i]:
            continue
        rep, c0, c1 = float(m.dipole_B_Am2[i]), cmd[0][i], cmd[1][i]
        tol = cfg.mtq_track_tol_Am2 + 0.05 * max(abs(c0), abs(c1))
        off[i] = off[i] + 1 if min(abs(rep - c0), abs(rep - c1)) > tol else 0
        if off[i] >= cfg.mtq_track_cycles:
            failed[i] = True
            events.append(event("mtq_axis_failed", axis=ax, reported_Am2=rep,
                                commanded_Am2=c0))
    return (off[0], off[1], off[2]), (failed[0], failed[1], failed[2])


def rate_jump_supports_dump(state: GncState, inputs: GncInputs, cfg: GncConfig, j: int,
                             dh_Nms: float, dt: float) -> bool:
    """Does the gyro see the body-rate jump a wheel's momentum jump ``dh_Nms`` implies?

    A seizing bearing dumps the wheel's momentum into the body within a step,
    Δω = −I⁻¹ c_j Δh (0.03 rad/s from 4000 rpm, 35 σ of the gyro); a corrupted speed
    sample (a flipped bit that passes the frame checks) moves nothing. The measured rate
    (gyro minus the estimated bias) is compared with the filter's prediction without and
    with the jump; without a usable gyro or filter the jump is believed."""
    nav = state.nav
    gyro = inputs.gyro
    if nav is None or gyro is None:
        return True
    w_prev = nav.x[nm.IW]
    inertia = cfg.nav.inertia_kgm2
    w_pred = w_prev + vec(state.tau_applied_B_Nm) / np.asarray(inertia) * dt
    w_meas = vec(gyro.omega_B_radps) - nav.x[nm.IB]
    w_dump = w_pred - C_RW[:, j] * dh_Nms / np.asarray(inertia)
    return bool(norm3(w_meas - w_dump) < norm3(w_meas - w_pred))


def wheel_tracking(state: GncState, inputs: GncInputs, cfg: GncConfig, silent: set[str],
                    events: list[FswEvent]
                    ) -> tuple[tuple[tuple[int, float], ...] | None, tuple[int, ...],
                               tuple[str, ...], FloatArray, tuple[int, ...]]:
    """The wheel tracking check (GncConfig.wheel_track_*): does each wheel's momentum
    follow the ḣ commanded to it? Compares h(t_k) − h(t_{k−1}) of its two latest samples
    with ḣ_cmd (t_k − t_{k−1}). Skipped for a silent wheel, across a gap in its samples
    (the commands of the gap are not the last one: after a bus outage the first sample
    is compared with nothing), and near full speed (a saturated wheel stops accelerating
    by design). A jump far beyond any command fails the wheel at once only if the gyro
    sees the body-rate jump it implies; otherwise the sample is rejected as corrupted
    (its wheel id is returned, and its previous sample is kept). Skipped for samples read
    late (``inputs.samples_late``) and for the next interval."""
    if inputs.samples_late:
        # a stall is not a wheel fault: nothing is compared now, nor against these
        # samples next step (their stamps are not their times); the counts stand
        return (tuple((-1, math.nan) for _ in cfg.wheel_ids), state.wheel_off_track,
                state.wheels_latched, np.zeros(len(cfg.wheel_ids)), ())
    samples = {w.wheel_id: w for w in inputs.wheels if w.wheel_id in cfg.wheel_ids}
    prev, cmd = state.wheel_h_prev, state.wheel_hdot_cmd
    now = [(samples[i].t_ns, cfg.wheel_inertia_kgm2 * samples[i].speed_rpm * RPM_TO_RADPS)
           if i in samples else (prev[j] if prev is not None else (-1, math.nan))
           for j, i in enumerate(cfg.wheel_ids)]
    off = list(state.wheel_off_track)
    latched = list(state.wheels_latched)
    rejected: list[int] = []
    #: momentum a wheel took unexpectedly over the last interval, for the failing cycle
    #: (a seizing bearing dumps its momentum into the body) [N m s, wheel axes]
    dh_unexpected = np.zeros(len(cfg.wheel_ids))
    gap_ns = 1.5 * cfg.dt_s * NS
    if prev is not None and cmd is not None:
        for j, wid in enumerate(cfg.wheel_ids):
            key = wheel_key(wid)
            (t1, h1), (t0, h0) = now[j], prev[j]
            if key in latched or key in silent or t1 <= t0 or t0 < 0:
                continue
            if max(abs(h0), abs(h1)) > 0.97 * H_MAX_WHEEL_Nms or t1 - t0 > gap_ns:
                off[j] = 0
                continue
            dt = (t1 - t0) / NS
            expected = cmd[0][j] * dt
            tol = (cfg.wheel_track_tol_Nms + 0.1 * abs(cmd[0][j]) * dt
                   + 0.25 * abs(cmd[0][j] - cmd[1][j]) * dt)
            resid = abs((h1 - h0) - expected)
            if resid > 50.0 * tol:
                # a bearing seizing dumps the wheel's momentum within a step: fail at once,
                # if the body felt it
                if not rate_jump_supports_dump(state, inputs, cfg, j, (h1 - h0) - expected,
                                                dt):
                    rejected.append(wid)
                    now[j] = prev[j]
                    continue
                off[j] = cfg.wheel_track_cycles
            elif resid > tol:
                off[j] += 1
            else:
                off[j] = 0
            if off[j] >= cfg.wheel_track_cycles:
                latched.append(key)
                dh_unexpected[j] = (h1 - h0) - expected
                events.append(event("wheel_off_track", device=key, dh_Nms=h1 - h0,
                                    expected_Nms=expected, dt_s=dt))
    return (tuple(now), tuple(off), tuple(sorted(latched)), dh_unexpected,
            tuple(rejected))


def health_step(state: GncState, inputs: GncInputs, t_ns: int, t_start_ns: int,
                cfg: GncConfig) -> Health:
    """Stage 1: fresh samples, watchdogs (a device is silent when its last sample is
    older than its timeout, counted from ``t_start_ns`` before its first one) and the
    tracking checks."""
    events: list[FswEvent] = []
    last = dict(state.last_ns)

    gyro = inputs.gyro if inputs.gyro is not None and _fresh(last, "gyro", inputs.gyro.t_ns) \
        else None
    stars = {s.tracker_id: s for s in inputs.star
             if _fresh(last, star_key(s.tracker_id), s.t_ns)}
    suns = [s for s in inputs.sun if _fresh(last, sun_key(s.sensor_id), s.t_ns)]
    if inputs.mag is not None:
        _fresh(last, "mag", inputs.mag.t_ns)
    gps = inputs.gps if inputs.gps is not None and _fresh(last, "gps", inputs.gps.t_ns) \
        else None
    gps_fix = state.gps_fix
    if gps is not None and bool(gps.valid) != gps_fix:
        if gps_fix is not None or not gps.valid:
            events.append(event("gps_fix" if gps.valid else "gps_no_fix"))
        gps_fix = bool(gps.valid)
    for w in inputs.wheels:
        _fresh(last, wheel_key(w.wheel_id), w.t_ns)
    if inputs.magnetorquer is not None:
        _fresh(last, "mtq", inputs.magnetorquer.t_ns)
    ppu_flags = state.ppu_flags
    if inputs.ppu is not None:
        _fresh(last, "ppu", inputs.ppu.t_ns)
        ppu_flags = int(inputs.ppu.fault_flags)
        if ppu_flags != state.ppu_flags:
            events.append(event("ppu_fault_flags", flags=ppu_flags,
                                description=describe_fault_flags(ppu_flags)))
    failed = tuple(sorted(k for k, tmo in cfg.timeouts_ns
                          if t_ns - max(last.get(k, -1), t_start_ns) > tmo))
    for k in sorted(set(failed) - set(state.failed)):
        events.append(event("device_silent", device=k))
    for k in sorted(set(state.failed) - set(failed)):
        events.append(event("device_recovered", device=k))
    fset = set(failed)
    gyro_ok = "gyro" not in fset
    mag_ok = "mag" not in fset and inputs.mag is not None
    mtq_ok = "mtq" not in fset
    wheel_h_prev, off_track, latched, dh_unexp, wheel_bad = wheel_tracking(
        state, inputs, cfg, fset, events)
    for wid in wheel_bad:
        events.append(event("wheel_sample_rejected", device=wheel_key(wid)))
    mtq_off, mtq_failed = mtq_tracking(state, inputs, cfg, fset, events)
    mtq_live = np.array([0.0 if f else 1.0 for f in mtq_failed])  # open rods: no dipole
    wheels_failed = tuple(wheel_key(i) in fset or wheel_key(i) in latched
                          for i in cfg.wheel_ids)
    return Health(
        last_ns=tuple(sorted(last.items())), gyro=gyro, stars=stars, suns=tuple(suns),
        gps=gps, gps_fix=gps_fix, ppu_flags=ppu_flags, failed=failed, gyro_ok=gyro_ok,
        mag_ok=mag_ok, mtq_ok=mtq_ok, wheel_h_prev=wheel_h_prev, wheel_off_track=off_track,
        wheels_latched=latched, dh_unexpected_Nms=dh_unexp, wheels_rejected=wheel_bad,
        mtq_off_track=mtq_off, mtq_axes_failed=mtq_failed, mtq_live=mtq_live,
        wheels_failed=wheels_failed, events=tuple(events))


def _forecast_params(cfg: GncConfig) -> fdir.ForecastParams:
    return _forecast_params_of(cfg.limits.saturation_fraction * H_MAX_WHEEL_Nms,
                               cfg.forecast_sample_s, cfg.forecast_window,
                               cfg.forecast_warn_min)


@functools.lru_cache(maxsize=8)
def _forecast_params_of(h_limit: float, sample_s: float, window: int, warn_min: float
                        ) -> fdir.ForecastParams:
    return fdir.ForecastParams(h_limit, sample_s, window, warn_min)



def saturation_forecast(forecast: fdir.ForecastState, t_ns: int, h_Nms: FloatArray,
                        wheels_failed: tuple[bool, ...], cfg: GncConfig
                        ) -> tuple[fdir.ForecastState, float, tuple[FswEvent, ...]]:
    """The wheel-saturation forecast from the momentum trend (fsw.fdir.forecast_step):
    the new forecast state, minutes to saturation, events."""
    fc_params = _forecast_params(cfg)
    forecast, min_to_sat, _, fc_events = fdir.forecast_step(
        forecast, t_ns / NS, tuple(float(x) for x in h_Nms), wheels_failed, fc_params,
        tuple(wheel_key(i) for i in cfg.wheel_ids))
    return forecast, min_to_sat, tuple(fc_events)
