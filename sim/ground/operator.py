"""What the operator knows: the one way knowledge of the world, other than the aircraft's telemetry
and video, reaches the ground station. Built by :func:`sim.world.build` from the scenario's
``operator:`` section; the station never sees the scenario's true wind."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class OperatorKnowledge:
    """``wind_forecast_to_rad``: the direction the forecast wind blows TO (rad, clockwise from north),
    ``wind_forecast_mps`` its speed (m/s); both None without a forecast."""

    wind_forecast_to_rad: float | None = None
    wind_forecast_mps: float | None = None

    @classmethod
    def with_forecast(cls, speed_mps: float, from_deg: float) -> OperatorKnowledge:
        """A forecast of ``speed_mps`` from ``from_deg`` (deg true)."""
        return cls(math.radians(from_deg + 180.0), float(speed_mps))

    @property
    def has_wind(self) -> bool:
        return self.wind_forecast_mps is not None
