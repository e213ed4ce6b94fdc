"""Wind configuration: steady wind, JSBSim turbulence and discrete gusts.

Plain frozen dataclasses, made from the scenario's ``wind`` section by :func:`sim.world.build`
(``wind_config_of``; the defaults are the section's: calm, no turbulence, no gusts);
:class:`sim.vehicle.fdm.ZagiFDM` applies them through JSBSim properties (the property names live
there, not here).

Conventions
- Steady wind is given by its speed and the direction it blows FROM, in
  degrees clockwise from true north (meteorological): ``from_deg = 270`` is a
  westerly, air moving east. ``wind_ned_mps`` is the velocity of the air
  mass in NED (north, east, down), m/s.
- Turbulence is JSBSim's MIL-F-8785C Dryden model ("milspec" = the
  MIL-HDBK-1797 discretisation, "tustin" = the Tustin discretisation; both from
  Yeager 1998). Below 1000 ft above sea level its intensity comes from the
  wind speed at 20 ft (sigma_w = 0.1 W20, sigma_u = sigma_v = sigma_w /
  (0.177 + 0.000823 h)^0.4, h in ft); above 2000 ft from the severity index
  (probability-of-exceedance curve of MIL-F-8785C fig. 7). A severity of 0
  switches JSBSim's Dryden models off, so every preset sets one.
- Discrete gusts are 1 - cos pulses added to the wind in NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from sim.config.errors import UavlocInputError

KNOT_MPS = 0.514444


class TurbulenceType(str, Enum):
    NONE = "none"
    MILSPEC = "milspec"
    TUSTIN = "tustin"


@dataclass(frozen=True)
class SteadyWind:
    """Steady wind: horizontal speed (m/s), direction it blows from (deg, clockwise from north), vertical (m/s, +down)."""

    speed_mps: float
    from_deg: float
    down_mps: float = 0.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.speed_mps) or self.speed_mps < 0:
            raise UavlocInputError(f"wind: speed_mps must be finite and >= 0, got {self.speed_mps}")

    @property
    def ned_mps(self) -> np.ndarray:
        """(3,) velocity of the air mass in NED, m/s."""
        to_rad = math.radians(self.from_deg + 180.0)
        return np.array([self.speed_mps * math.cos(to_rad), self.speed_mps * math.sin(to_rad), self.down_mps])


@dataclass(frozen=True)
class Turbulence:
    """JSBSim Dryden turbulence: model type, severity index (1..7) and wind speed at 20 ft (m/s)."""

    type: TurbulenceType = TurbulenceType.NONE
    severity: int = 0
    windspeed_20ft_mps: float = 0.0

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "type", TurbulenceType(self.type))
        except ValueError:
            names = ", ".join(t.value for t in TurbulenceType)
            raise UavlocInputError(f"turbulence: type must be one of {names}, got {self.type!r}") from None
        if not (0 <= int(self.severity) <= 7):
            raise UavlocInputError(f"turbulence: severity must be an integer 0..7, got {self.severity}")
        if self.windspeed_20ft_mps < 0:
            raise UavlocInputError(f"turbulence: windspeed_20ft_mps must be >= 0, got {self.windspeed_20ft_mps}")
        if self.type is not TurbulenceType.NONE and self.severity == 0:
            raise UavlocInputError("turbulence: severity 0 disables JSBSim's Dryden model; use 1..7 (4 = moderate)")

    @classmethod
    def preset(cls, level: str, type: TurbulenceType | str = TurbulenceType.MILSPEC, windspeed_20ft_mps: float | None = None) -> Turbulence:
        """MIL-F-8785C low-altitude levels: light (W20 = 15 kt), moderate (30 kt), severe (45 kt);
        ``windspeed_20ft_mps`` (not None) replaces the level's W20."""
        levels = {"light": (3, 15.0), "moderate": (4, 30.0), "severe": (6, 45.0)}
        if level == "none":
            return cls()
        if level not in levels:
            raise UavlocInputError(f"turbulence: level must be none, light, moderate or severe, got {level!r}")
        severity, w20_kt = levels[level]
        w20_mps = w20_kt * KNOT_MPS if windspeed_20ft_mps is None else windspeed_20ft_mps
        return cls(type=TurbulenceType(type), severity=severity, windspeed_20ft_mps=w20_mps)

    @property
    def enabled(self) -> bool:
        return self.type is not TurbulenceType.NONE


@dataclass(frozen=True)
class Gust:
    """Discrete 1 - cos gust: starts at start_s, lasts duration_s, peak amplitude (3,) NED m/s at mid-duration."""

    start_s: float
    duration_s: float
    amplitude_ned_mps: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise UavlocInputError(f"gust: duration_s must be > 0, got {self.duration_s}")
        amp = tuple(float(a) for a in self.amplitude_ned_mps)
        if len(amp) != 3:
            raise UavlocInputError(f"gust: amplitude_ned_mps needs 3 values (north, east, down), got {amp}")
        object.__setattr__(self, "amplitude_ned_mps", amp)

    def factor(self, t_s: float) -> float:
        """Profile value 0..1 at time t_s."""
        x = (t_s - self.start_s) / self.duration_s
        if x <= 0.0 or x >= 1.0:
            return 0.0
        return 0.5 * (1.0 - math.cos(2.0 * math.pi * x))


@dataclass(frozen=True)
class WindConfig:
    """Everything the FDM needs to know about the air: steady wind, turbulence, gusts."""

    steady: SteadyWind = field(default_factory=lambda: SteadyWind(0.0, 270.0))  # calm (from the section's default direction)
    turbulence: Turbulence = field(default_factory=Turbulence)
    gusts: tuple[Gust, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "gusts", tuple(self.gusts))

    def gust_ned_mps(self, t_s: float) -> tuple[float, float, float]:
        """Sum of the discrete gusts at t_s, NED m/s (a tuple: this runs every FDM step)."""
        n = e = d = 0.0
        for g in self.gusts:
            f = g.factor(t_s)
            if f:
                n += f * g.amplitude_ned_mps[0]
                e += f * g.amplitude_ned_mps[1]
                d += f * g.amplitude_ned_mps[2]
        return n, e, d
