"""One ``samples.csv`` row per detection: the :class:`Sample` dataclass defines the columns.

The scoring (:mod:`sim.harness.scoring`) fills it from the ground station's FrameReport and the
truth; :mod:`sim.output.run_folder` writes it. Fixed
columns first (in field order), then the extra columns of the ``localization``
options, then ``<estimator>_north_m``, ``_east_m``, ``_err_m`` and ``_down_m`` per estimator
(``_err_m``: horizontal, against the target's truth at ``t_s``, when the estimate was made).
Units are in the names; telemetry columns are what
the ground station received, ``true_*`` the simulator's truth.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

ESTIMATOR_COLUMNS = ("north_m", "east_m", "err_m", "down_m")


@dataclass(frozen=True)
class Sample:
    t_s: float  # ground-station time the frame was processed
    capture_t_s: float
    telemetry_t_s: float
    pixel_x: float
    pixel_y: float
    north_m: float  # reported UAV position / attitude / gimbal (telemetry)
    east_m: float
    altitude_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    gimbal_az_deg: float
    gimbal_el_deg: float
    true_north_m: float  # target truth
    true_east_m: float
    true_down_m: float
    est_north_m: float  # this frame's raw geolocation (NaN if the ray missed the ground)
    est_east_m: float
    lambda_m: float
    err_m: float
    ray_status: int
    used: bool
    crosswind_rejected: bool
    gimbal_settling: bool
    true_uav_north_m: float = math.nan  # the UAV's true pose at capture: every telemetry error is reported
    true_uav_east_m: float = math.nan  # minus these (the scenario knows them; the ground station does not)
    true_altitude_m: float = math.nan
    true_roll_deg: float = math.nan
    true_pitch_deg: float = math.nan
    true_yaw_deg: float = math.nan
    estimates: dict = field(default_factory=dict)  # name -> (north_m, east_m, err_m[, down_m])
    extra: dict = field(default_factory=dict)  # columns of options (wind estimate, terrain down), after the fixed

    def as_row(self) -> dict:
        row = {f.name: getattr(self, f.name) for f in FIXED_FIELDS}
        row.update(self.extra)
        for name, vals in self.estimates.items():
            row[f"{name}_north_m"], row[f"{name}_east_m"], row[f"{name}_err_m"] = vals[:3]
            row[f"{name}_down_m"] = vals[3] if len(vals) > 3 else math.nan
        return row


FIXED_FIELDS = tuple(f for f in dataclasses.fields(Sample) if f.name not in ("estimates", "extra"))
SAMPLE_COLUMNS = [f.name for f in FIXED_FIELDS]


# Columns the ground station's options add to a row (Sample.extra): the wind estimate, the orbit
# thinning flag, a moving target's truth now, the terrain map's down of the raw estimate.
EXTRA_COLUMNS = (
    "wind_north_mps",
    "wind_east_mps",
    "airspeed_scale",
    "orbit_thinned",
    "true_now_north_m",
    "true_now_east_m",
    "true_now_down_m",
    "est_down_m",
)


def estimator_name_problem(name: str) -> str | None:
    """Why ``name`` cannot name an estimator (its columns would overwrite samples.csv's own), or None."""
    own = set(SAMPLE_COLUMNS) | set(EXTRA_COLUMNS)
    clash = [c for c in (f"{name}_{s}" for s in ESTIMATOR_COLUMNS) if c in own]
    if clash:
        return (
            f"{name!r} would write the columns {', '.join(clash)}, which samples.csv already has for the "
            f"truth or the raw estimate; choose another name (e.g. {name}_est)"
        )
    return None


def columns(estimator_names) -> list[str]:
    """Every samples.csv column, in order, for these estimators."""
    return SAMPLE_COLUMNS + [f"{n}_{c}" for n in estimator_names for c in ESTIMATOR_COLUMNS]
