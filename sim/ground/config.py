"""What the ground station and the mission are configured with: small frozen configs.

:func:`sim.world.build` makes them from the scenario's sections (``tracker``, ``mission``,
``localization``, the station's belief of the ``gimbal`` servos); nothing in ``sim/ground``
reads the scenario itself. Units are in the field names.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Optional


@dataclass(frozen=True)
class TrackerConfig:
    """The gimbal servo tracker (:class:`sim.ground.tracker.GimbalTracker`)."""

    gain: float = 0.7  # fraction of the pixel error corrected per image
    lost_timeout_s: float = 10.0
    search_az_deg: float = 0.0
    search_el_deg: float = 60.0
    reject_while_slewing: bool = True
    slew_tolerance_deg: float = 0.5  # predicted servo residual above which a frame counts as slewing
    scan_az_deg: float = 15.0  # azimuth scan around a known estimate while searching
    scan_period_s: float = 6.0


@dataclass(frozen=True)
class SearchConfig:
    """The lawnmower search pattern."""

    center_ne_m: tuple[float, float] = (0.0, 0.0)
    width_m: float = 200.0
    height_m: float = 200.0
    line_spacing_m: float = 60.0
    heading_deg: float = 0.0


@dataclass(frozen=True)
class OrbitConfig:
    """The orbit around the estimate (its first centre is the operator's guess, not a config)."""

    radius_m: float = 50.0
    direction: Literal["cw", "ccw"] = "cw"
    settle_s: float = 30.0  # orbit metrics (and the cw -> ccw count) ignore this long after each entry


@dataclass(frozen=True)
class MissionConfig:
    """:class:`sim.ground.mission.Mission`: modes, the orbit and when its centre follows the estimate."""

    start_mode: Literal["search", "orbit"] = "orbit"
    altitude_m: float = 60.0
    airspeed_mps: float = 13.0
    orbit: OrbitConfig = field(default_factory=OrbitConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    center_update_period_s: float = 1.0
    min_samples_to_move: int = 5
    max_orbits: Optional[float] = None
    orbit_pattern: Literal["one_way", "cw_then_ccw"] = "one_way"


@dataclass(frozen=True)
class StationConfig:
    """:class:`sim.ground.station.GroundStation`'s options.

    ``servo_rate_limit_dps`` and ``servo_time_constant_s`` are the servo *specification* the
    station predicts settling from (thesis 4.1: it has no servo feedback). ``heading_from_gps_course``
    and ``gps_predicts_between_fixes`` say what the telemetry it receives is made of; the
    crab-angle options apply only when a wind estimator is given."""

    center_estimator: str = "true_average"  # the estimators entry the orbit centre follows, or "none"
    reject_crosswind_deg: Optional[float] = None
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    servo_rate_limit_dps: float = 200.0
    servo_time_constant_s: float = 0.05
    heading_from_gps_course: bool = False
    gps_predicts_between_fixes: bool = True
    yaw_from_bank: bool = False
    arc_prediction: bool = False
    orbit_weighting: Literal["time", "angle"] = "time"
