"""Ground-station visibility and pass prediction (link emulation).

A station is a WGS84 location with an elevation mask; the link is up while the
spacecraft's elevation above the station's horizon is at least the mask.
Pass prediction propagates the latest orbit estimate (RK4, two-body + J2, see
:func:`vleo_hil.gnc.geo.propagate_two_body`) and finds AOS/LOS by linear interpolation
of the sampled elevation. Times are simulation ``t_ns``; no clock is read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
from numpy.typing import NDArray

from vleo_hil.gnc import geo

FloatArray = NDArray[np.float64]
DEFAULT_EPOCH = datetime(2012, 4, 18, tzinfo=UTC)  # docs/model.md §9 initial epoch


@dataclass(frozen=True, slots=True)
class Station:
    """Ground station: geodetic latitude/longitude [deg], height [m], elevation mask [deg].

    Default: Fucino (Italy), 41.978 N, 13.604 E, 5 deg mask.
    """

    lat_deg: float = 41.978
    lon_deg: float = 13.604
    alt_m: float = 680.0
    mask_deg: float = 5.0

    def __post_init__(self) -> None:
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"Station.lat_deg {self.lat_deg} outside [-90, 90]")
        if not -180.0 <= self.lon_deg <= 360.0:
            raise ValueError(f"Station.lon_deg {self.lon_deg} outside [-180, 360]")
        if not -5.0 <= self.mask_deg < 90.0:
            raise ValueError(f"Station.mask_deg {self.mask_deg} outside [-5, 90)")

    def elevation_deg(self, r_ECI_m: FloatArray, t_ns: int, epoch_utc: datetime) -> float:
        """Elevation of a spacecraft at ``r_ECI_m`` at sample time ``t_ns`` [deg]."""
        era = geo.earth_rotation_angle_rad(geo.julian_date(epoch_utc, t_ns))
        r_ECEF = geo.eci_to_ecef(np.asarray(r_ECI_m, dtype=float), era)
        return math.degrees(geo.elevation_rad(r_ECEF, math.radians(self.lat_deg),
                                              math.radians(self.lon_deg), self.alt_m))

    def visible(self, r_ECI_m: FloatArray, t_ns: int, epoch_utc: datetime) -> bool:
        """True while the elevation is at or above the mask."""
        return self.elevation_deg(r_ECI_m, t_ns, epoch_utc) >= self.mask_deg


@dataclass(frozen=True, slots=True)
class Pass:
    """One predicted contact: AOS and LOS sample times [ns] and maximum elevation [deg]."""

    aos_t_ns: int
    los_t_ns: int
    max_elevation_deg: float


def predict_passes(station: Station, r_ECI_m: FloatArray, v_ECI_mps: FloatArray, t_ns: int,
                   epoch_utc: datetime, horizon_s: float = 86400.0 / 2,
                   step_s: float = 20.0) -> list[Pass]:
    """Passes within ``horizon_s`` after ``t_ns`` from the state (r, v) at ``t_ns``.

    A pass in progress at ``t_ns`` starts at ``t_ns``; the AOS/LOS are located to
    within ``step_s`` by linear interpolation of the elevation between samples.
    """
    n = max(1, int(horizon_s / step_s))
    rs = geo.propagate_two_body(np.asarray(r_ECI_m), np.asarray(v_ECI_mps), step_s, n)
    ts = [t_ns + round(i * step_s * 1e9) for i in range(n + 1)]
    el = [station.elevation_deg(rs[i], ts[i], epoch_utc) - station.mask_deg
          for i in range(n + 1)]
    passes: list[Pass] = []
    aos: int | None = ts[0] if el[0] >= 0 else None
    peak = el[0] if el[0] >= 0 else -90.0
    for i in range(1, n + 1):
        if aos is None and el[i] >= 0 > el[i - 1]:
            f = el[i - 1] / (el[i - 1] - el[i])
            aos = ts[i - 1] + int(f * (ts[i] - ts[i - 1]))
            peak = el[i]
        elif aos is not None:
            peak = max(peak, el[i])
            if el[i] < 0 <= el[i - 1]:
                f = el[i - 1] / (el[i - 1] - el[i])
                los = ts[i - 1] + int(f * (ts[i] - ts[i - 1]))
                passes.append(Pass(aos, los, peak + station.mask_deg))
                aos = None
    if aos is not None:
        passes.append(Pass(aos, ts[-1], peak + station.mask_deg))
    return passes
