"""What the operator knows: the one way knowledge of the world, other than the aircraft's telemetry
and video, reaches the flight system. Built by :func:`sim.world.build` from the scenario's
``operator:`` section (and, for scenarios written before it, ``mission.orbit.initial_guess_error_m``,
converted there); the station and the mission never see the scenario's true wind or target."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from localization.registration import OrthoMap
from localization.terrain import HeightGrid


@dataclass(frozen=True)
class OperatorKnowledge:
    """``wind_forecast_to_rad``: the direction the forecast wind blows TO (rad, clockwise from north),
    ``wind_forecast_mps`` its speed (m/s); both None without a forecast. ``target_guess_ne_m``: (2,)
    where the operator believes the target is (north, east m; the first orbit's centre), or None.
    ``ground_map``: the height map the operator carries, with its own errors (``localization.map``),
    or None (flat ground). ``ortho_map``: the georeferenced orthophoto the operator carries (its claimed
    georeference, with its error; never the true one), or None (``localization.registration``)."""

    wind_forecast_to_rad: Optional[float] = None
    wind_forecast_mps: Optional[float] = None
    target_guess_ne_m: Optional[np.ndarray] = None
    ground_map: Optional[HeightGrid] = None
    ortho_map: Optional[OrthoMap] = None

    @classmethod
    def with_forecast(cls, speed_mps: float, from_deg: float, **rest) -> OperatorKnowledge:
        """A forecast of ``speed_mps`` from ``from_deg`` (deg true); ``rest``: the other fields."""
        return cls(math.radians(from_deg + 180.0), float(speed_mps), **rest)

    @property
    def has_wind(self) -> bool:
        return self.wind_forecast_mps is not None
