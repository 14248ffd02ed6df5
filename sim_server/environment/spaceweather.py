"""CelesTrak space-weather file (SW-All.csv, CSSI format v1.2) -> NRLMSISE-00 indices.

Indices for an instant t (UTC), the NRLMSISE-00 convention (Picone et al. 2002), identical
to the one pymsis.utils uses:

* ``f107``  – observed F10.7 (column F10.7_OBS) of the *previous* UTC day [sfu];
* ``f107a`` – 81-day centred average of observed F10.7 (F10.7_OBS_CENTER81) of the day [sfu];
* ``ap[0]`` – daily Ap of the day (AP_AVG);
* ``ap[1]`` – 3-hourly ap of the interval containing t; ``ap[2..4]`` – 3, 6, 9 h before;
* ``ap[5]`` – mean of the eight 3-hourly ap from 12 to 33 h before; ``ap[6]`` – 36 to 57 h.

Only observed rows are used by default (F10.7 type OBS or INT, never the predicted PRD/PRM
rows). Nothing is downloaded; the file ships in ``data/``.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from datetime import date, datetime, timedelta
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from vleo_hil.gnc.frames import as_utc

FloatArray = NDArray[np.float64]

SW_FILE = Path(__file__).resolve().parent / "data" / "SW-All.csv"

#: Days of history needed before an instant (57 h of ap, previous-day F10.7).
_HISTORY_DAYS = 3


class SpaceWeatherRangeError(ValueError):
    """The requested instant is not covered by the space-weather file."""


@dataclass(frozen=True, slots=True)
class MsisIndices:
    """Indices driving NRLMSISE-00 at one instant (see module docstring)."""

    f107_sfu: float
    f107a_sfu: float
    ap: tuple[float, float, float, float, float, float, float]


class IndexSource(Protocol):
    """What the atmosphere reads indices from: the table, or the table scaled."""

    def check_range(self, start_utc: datetime, end_utc: datetime) -> None: ...

    def indices(self, utc: datetime) -> MsisIndices: ...


class SpaceWeather:
    """Daily table parsed once from a CelesTrak CSV file.

    Parameters
    ----------
    path : Path
        CSV file in CelesTrak SW-All.csv layout.
    allow_predicted : bool
        Also accept PRD (daily predicted) rows; monthly PRM rows are never used.
    """

    def __init__(self, path: Path = SW_FILE, allow_predicted: bool = False) -> None:
        self.path = Path(path)
        days: list[date] = []
        ap3: list[list[float]] = []
        ap_day: list[float] = []
        f107: list[float] = []
        f107a: list[float] = []
        ftype: list[str] = []
        with open(self.path, newline="", encoding="ascii") as fh:
            rows = csv.DictReader(fh)
            for row in rows:
                kind = row["F10.7_DATA_TYPE"]
                if kind.startswith("PRM") or (kind.startswith("PRD") and not allow_predicted):
                    continue
                aps = [row[f"AP{i}"] for i in range(1, 9)]
                if any(a == "" for a in aps) or row["AP_AVG"] == "" or \
                        row["F10.7_OBS"] == "" or row["F10.7_OBS_CENTER81"] == "":
                    continue
                days.append(date.fromisoformat(row["DATE"]))
                ap3.append([float(a) for a in aps])
                ap_day.append(float(row["AP_AVG"]))
                f107.append(float(row["F10.7_OBS"]))
                f107a.append(float(row["F10.7_OBS_CENTER81"]))
                ftype.append(kind)
        if not days:
            raise ValueError(f"{self.path}: no usable rows")
        d0 = days[0]
        offs = np.array([(d - d0).days for d in days])
        if not np.array_equal(offs, np.arange(len(days))):
            gap = int(np.argmax(offs != np.arange(len(days))))
            raise ValueError(f"{self.path}: daily rows not contiguous near {days[gap]}")
        self.first_day: date = d0
        self.last_day: date = days[-1]
        self.ap3 = np.array(ap3)  # (ndays, 8)
        self.ap_flat = self.ap3.reshape(-1)
        self.ap_daily = np.array(ap_day)
        self.f107_obs = np.array(f107)
        self.f107a_obs = np.array(f107a)
        self.f107_type = tuple(ftype)
        self._last_i = -1
        self._last: MsisIndices | None = None

    @property
    def valid_start_utc(self) -> datetime:
        """First instant with the full index history (3 days after the first row)."""
        return as_utc(datetime.combine(self.first_day + timedelta(days=_HISTORY_DAYS),
                                       datetime.min.time()))

    @property
    def valid_end_utc(self) -> datetime:
        """End (exclusive) of the covered span: midnight after the last usable row."""
        return as_utc(datetime.combine(self.last_day + timedelta(days=1),
                                       datetime.min.time()))

    def check_range(self, start_utc: datetime, end_utc: datetime) -> None:
        """Raise :class:`SpaceWeatherRangeError` naming the dates if not covered."""
        s, e = as_utc(start_utc), as_utc(end_utc)
        if s < self.valid_start_utc or e >= self.valid_end_utc:
            raise SpaceWeatherRangeError(
                f"run span {s.isoformat()} .. {e.isoformat()} is not covered by the "
                f"space-weather file {self.path.name}: usable span is "
                f"{self.valid_start_utc.isoformat()} .. {self.valid_end_utc.isoformat()}"
            )

    def indices(self, utc: datetime) -> MsisIndices:
        """NRLMSISE-00 indices at the UTC instant ``utc`` (the last result is cached: the
        indices only change at 3-hour boundaries)."""
        t = as_utc(utc)
        day = (t.date() - self.first_day).days
        i = day * 8 + t.hour // 3
        if i == self._last_i and self._last is not None:
            return self._last
        self.check_range(t, t)
        a = self.ap_flat
        ap = (
            float(self.ap_daily[day]),
            float(a[i]), float(a[i - 1]), float(a[i - 2]), float(a[i - 3]),
            float(np.mean(a[i - 11: i - 3])),
            float(np.mean(a[i - 19: i - 11])),
        )
        out = MsisIndices(float(self.f107_obs[day - 1]), float(self.f107a_obs[day]), ap)
        self._last_i, self._last = i, out
        return out


class ScaledSpaceWeather:
    """Space-weather indices with F10.7 (daily and 81-day) and Ap scaled (Monte Carlo)."""

    def __init__(self, base: IndexSource, f107_scale: float = 1.0, ap_scale: float = 1.0
                 ) -> None:
        self.base = base
        self.f107_scale = float(f107_scale)
        self.ap_scale = float(ap_scale)

    def check_range(self, start_utc: datetime, end_utc: datetime) -> None:
        """As :meth:`SpaceWeather.check_range`."""
        self.base.check_range(start_utc, end_utc)

    def indices(self, utc: datetime) -> MsisIndices:
        """Scaled indices at ``utc``."""
        i = self.base.indices(utc)
        if self.f107_scale == 1.0 and self.ap_scale == 1.0:
            return i
        ap = tuple(a * self.ap_scale for a in i.ap)
        return MsisIndices(i.f107_sfu * self.f107_scale, i.f107a_sfu * self.f107_scale,
                           (ap[0], ap[1], ap[2], ap[3], ap[4], ap[5], ap[6]))
