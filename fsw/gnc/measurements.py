"""GNC stage 3, measurements: this cycle's fresh samples in body axes and at the step time,
ready for the filter and the controllers. Pure: no I/O, no clock.

Star trackers (their sample times brought to the step time, or to the latest tracker
sample with ``tracker_time = "update_at_sample"``, with the filtered body rate), the mean
Sun direction of the sun sensors, the magnetometer field, the GPS fix propagated from its
fix time to the step time (J2), the wheel momenta from the encoders (34)-(35), and the
references of the sun-sensor fallback (TRIAD from Sun + field against fsw.refmodels).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np

from fsw import refmodels
from fsw.control.actuators import H_MAX_WHEEL_Nms
from fsw.gnc.common import IDENTITY, NS, RPM_TO_RADPS, FloatArray, exp_q, star_key, sun_key, vec
from fsw.gnc.config import GncConfig
from fsw.gnc.health import Health
from fsw.gnc.state import GncInputs, GncState
from fsw.nav import models as nm
from vleo_hil.gnc import frames, quat
from vleo_hil.gnc.orbit import cross3, norm3


@dataclass(frozen=True, slots=True)
class Measurements:
    """Stage 3's output (None: no usable measurement this cycle)."""

    #: gyro rate [rad/s, body]
    w_meas_B_radps: FloatArray | None
    #: per tracker of GncConfig.star_ids: q_ECI2S at ``t_star_ns`` when ``split`` else at
    #: the step time
    q_ECI2S_st: tuple[FloatArray | None, ...]
    t_star_ns: int
    #: a tracker sample from inside the last cycle gets its own filter update at its time
    split: bool
    #: mean Sun direction of the valid sun sensors (unit, body)
    s_B: FloatArray | None
    B_B_T: FloatArray | None
    r_gps_ECI_m: FloatArray | None
    v_gps_ECI_mps: FloatArray | None
    r_gps_ECEF_m: FloatArray | None
    C_ECI2ECEF: FloatArray
    #: wheel momenta of GncConfig.wheel_ids [N m s] and the largest healthy one's
    #: fraction of the wheel limit
    h_wheels_Nms: FloatArray
    h_fraction: float


def triad_q_ECI2B(s_B: FloatArray, B_B: FloatArray, s_ECI: FloatArray, B_ECI: FloatArray
                  ) -> FloatArray:
    """TRIAD attitude q_ECI2B: Sun exact (primary), field fixes the roll about it."""
    def frame(a: FloatArray, b: FloatArray) -> FloatArray:
        t1 = a / norm3(a)
        t2 = cross3(a, b)
        n2 = norm3(t2)
        if n2 < 1e-6 * norm3(a) * norm3(b):
            raise ValueError("TRIAD: Sun and field directions are parallel")
        t2 = t2 / n2
        return np.column_stack((t1, t2, cross3(t1, t2)))

    C = frame(s_B, B_B) @ frame(s_ECI, B_ECI).T  # v_B = C v_ECI
    return quat.normalize(quat.from_dcm(C))


def _year(epoch: datetime, t_ns: int) -> float:
    return refmodels.decimal_year(epoch.astimezone(UTC)) + t_ns / NS / (365.25 * 86400.0)


_TS_CACHE: dict[datetime, frames.TimeScales] = {}


def time_scales(epoch: datetime) -> frames.TimeScales:
    ts = _TS_CACHE.get(epoch)
    if ts is None:
        ts = frames.TimeScales(epoch)
        _TS_CACHE[epoch] = ts
    return ts


def sun_and_field_ECI(ts: frames.TimeScales, cfg: GncConfig, t_ns: int, C_now: FloatArray,
                      r_ECI: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The on-board references of the sun-sensor fallback at ``r_ECI``: the Sun direction
    and the geomagnetic field (fsw.refmodels), both in ECI."""
    s_N = refmodels.sun_direction_ECI(ts.tt_days_since_j2000(t_ns), r_ECI)
    B_N = refmodels.field_ECI_T(r_ECI, C_now, _year(cfg.epoch_utc, t_ns))
    return s_N, B_N


def measurements_step(state: GncState, hl: Health, inputs: GncInputs, t_ns: int,
                      cfg: GncConfig, ts: frames.TimeScales) -> Measurements:
    """Stage 3: the fresh samples of ``hl`` (stage 1) as measurements at ``t_ns``."""
    p = cfg.nav
    gyro, stars, suns, gps = hl.gyro, hl.stars, hl.suns, hl.gps
    fset = hl.failed_set
    nav = state.nav
    w_meas = None if gyro is None or not hl.gyro_ok else vec(gyro.omega_B_radps)
    # body rate for bringing a tracker sample to another time: the filtered estimate
    # (the raw gyro's 0.05 deg/s noise times a 0.5 s lag would be twice the tracker σ)
    w_for_prop = nav.x[nm.IW] if nav is not None else w_meas
    C_now = ts.C_ECI2ECEF(t_ns)
    valid_st = {sid: s for sid, s in stars.items()
                if s.valid and star_key(sid) not in fset and sid in cfg.star_ids}
    t_star = max((s.t_ns for s in valid_st.values()), default=t_ns)
    # a tracker sample from inside the last cycle gets its own filter update at its time
    split = (cfg.tracker_time == "update_at_sample" and nav is not None
             and state.t_last_ns is not None and state.t_last_ns < t_star < t_ns)
    t_ref = t_star if split else t_ns
    q_st: list[FloatArray | None] = []
    for sid, mount in zip(cfg.star_ids, p.q_B2S_st, strict=True):
        s = valid_st.get(sid)
        if s is None:
            q_st.append(None)
            continue
        q = quat.normalize(vec(s.q_ECI2S))
        lag = (t_ref - s.t_ns) / NS
        if w_for_prop is not None and lag != 0.0:
            m = vec(mount)
            dq = quat.multiply(quat.multiply(quat.conjugate(m), exp_q(w_for_prop * lag)), m)
            q = quat.normalize(quat.multiply(q, dq))
        q_st.append(q)
    s_B = None
    sun_vecs = []
    for ss in suns:
        if ss.valid and sun_key(ss.sensor_id) not in fset:
            mount_s = dict(cfg.sun_q_B2S).get(ss.sensor_id, IDENTITY)
            vs = quat.rotate(quat.conjugate(vec(mount_s)), vec(ss.sun_S))
            if norm3(vs) > 0.5:
                sun_vecs.append(vs / norm3(vs))
    if sun_vecs:
        sv = np.sum(sun_vecs, axis=0)
        s_B = sv / norm3(sv)
    B_B = None
    if inputs.mag is not None and hl.mag_ok:
        B_B = quat.rotate(quat.conjugate(vec(cfg.mag_q_B2S)), vec(inputs.mag.B_S_T))
        if norm3(B_B) < 1e-7:
            B_B = None
    r_gps_ECEF = None
    r_gps_ECI = v_gps_ECI = None
    if gps is not None and gps.valid and "gps" not in fset:
        C_fix = ts.C_ECI2ECEF(gps.t_ns)
        r_fix = frames.r_ECEF_to_ECI(vec(gps.r_ECEF_m), C_fix)
        v_fix = frames.v_ECEF_to_ECI(vec(gps.r_ECEF_m), vec(gps.v_ECEF_mps), C_fix)
        lag = (t_ns - gps.t_ns) / NS
        acc = refmodels.gravity_J2_mps2(r_fix, p.mu_m3ps2, p.J2, p.R_E_m)
        r_gps_ECI = r_fix + v_fix * lag + 0.5 * acc * lag * lag
        v_gps_ECI = v_fix + acc * lag
        r_gps_ECEF = C_now @ r_gps_ECI

    # wheel momenta from the encoders (34)-(35)
    h = np.zeros(len(cfg.wheel_ids))
    for wsmp in inputs.wheels:
        if wsmp.wheel_id in cfg.wheel_ids:
            h[cfg.wheel_ids.index(wsmp.wheel_id)] = (cfg.wheel_inertia_kgm2 * wsmp.speed_rpm
                                                     * RPM_TO_RADPS)
    wheel_h_prev = hl.wheel_h_prev
    for wid in hl.wheels_rejected:  # a rejected sample: the wheel's previous momentum stands
        k_w = cfg.wheel_ids.index(wid)
        h[k_w] = wheel_h_prev[k_w][1] if wheel_h_prev is not None else 0.0
    h_frac = max((abs(float(x)) for x, f in zip(h, hl.wheels_failed, strict=True) if not f),
                 default=0.0) / H_MAX_WHEEL_Nms
    return Measurements(
        w_meas_B_radps=w_meas, q_ECI2S_st=tuple(q_st), t_star_ns=t_star, split=split, s_B=s_B,
        B_B_T=B_B, r_gps_ECI_m=r_gps_ECI, v_gps_ECI_mps=v_gps_ECI, r_gps_ECEF_m=r_gps_ECEF,
        C_ECI2ECEF=C_now, h_wheels_Nms=h, h_fraction=h_frac)
