"""Flight-envelope monitor: end a run when the aircraft leaves the envelope, and say why.

A run that flew into a hill, stalled, or was blown off its orbit must not look
like a result. :class:`EnvelopeMonitor` is called once per tick (or per
autopilot step) with the true aircraft state; the first time a limit is
broken it returns a termination reason, a string whose first word is the
class of failure:

- ``"ground_contact: ..."``: height above the terrain below ``min_height_above_terrain_m``
  (immediately, no persistence);
- ``"loss_of_control: ..."``: airspeed outside [min, max], |bank| or |pitch| above the
  limit, or a non-finite state, for longer than ``loss_of_control_s``;
- ``"orbit_not_held: ..."``: |orbit radius error| above ``orbit_radius_error_m`` for longer
  than ``orbit_error_s`` (the caller passes the error only while it should be held, e.g.
  after the orbit's settle time; ``None`` pauses the clock and resets it);
- ``"left_scene: ..."``: the horizontal position more than ``scene_margin_m`` outside
  the scene bounds.

After the first reason the monitor is latched: later calls return the same reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional


@dataclass(frozen=True)
class EnvelopeLimits:
    """Limits of the monitored envelope (defaults: the scenario's ``envelope`` section's; :func:`sim.world.build`
    makes them from that section)."""

    min_airspeed_mps: float = 6.0
    max_airspeed_mps: float = 35.0
    max_bank_deg: float = 75.0
    max_pitch_deg: float = 50.0
    loss_of_control_s: float = 0.5  # a limit must be broken this long (turbulence spikes are not a loss)
    min_height_above_terrain_m: float = 2.0
    orbit_radius_error_m: float = 25.0
    orbit_error_s: float = 20.0
    scene_margin_m: float = 0.0  # allowed distance beyond the scene bounds

    def __post_init__(self) -> None:
        checks = {
            "min_airspeed_mps >= 0": self.min_airspeed_mps >= 0,
            "max_airspeed_mps > min_airspeed_mps": self.max_airspeed_mps > self.min_airspeed_mps,
            "0 < max_bank_deg <= 180": 0 < self.max_bank_deg <= 180,
            "0 < max_pitch_deg <= 90": 0 < self.max_pitch_deg <= 90,
            "loss_of_control_s >= 0": self.loss_of_control_s >= 0,
            "orbit_radius_error_m > 0": self.orbit_radius_error_m > 0,
            "orbit_error_s >= 0": self.orbit_error_s >= 0,
            "scene_margin_m >= 0": self.scene_margin_m >= 0,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if not all(math.isfinite(getattr(self, f)) for f in self.__dataclass_fields__):
            bad = ["finite values"]
        if bad:
            raise ValueError(f"EnvelopeLimits: need {', '.join(bad)}; got {self}")


class EnvelopeMonitor:
    """Checks states against ``limits``.

    ``height_above_terrain_fn(north_m, east_m) -> terrain altitude (m, up)`` in the NED frame of the
    state (e.g. ``scene.height_m``; ``None``: flat ground at altitude 0); ``bounds_ne_m``:
    (north_min, north_max, east_min, east_max) or None (no scene bounds).
    """

    def __init__(
        self,
        limits: EnvelopeLimits = EnvelopeLimits(),
        height_above_terrain_fn: Optional[Callable] = None,
        bounds_ne_m: Optional[tuple[float, float, float, float]] = None,
    ):
        self.limits = limits
        self._terrain = height_above_terrain_fn
        self.bounds_ne_m = None if bounds_ne_m is None else tuple(float(b) for b in bounds_ne_m)
        if self.bounds_ne_m is not None and not (self.bounds_ne_m[0] < self.bounds_ne_m[1] and self.bounds_ne_m[2] < self.bounds_ne_m[3]):
            raise ValueError(f"bounds_ne_m must be (north_min, north_max, east_min, east_max), got {bounds_ne_m}")
        self.reason: Optional[str] = None
        self.t_s: Optional[float] = None  # time of the termination
        self._loc_since: Optional[float] = None
        self._orbit_since: Optional[float] = None

    def height_above_terrain_m(self, state) -> float:
        n, e, d = (float(x) for x in state.pos_ned_m)
        return self._height(n, e, d)

    def _height(self, n: float, e: float, d: float) -> float:
        ground = 0.0 if self._terrain is None else float(self._terrain(n, e))
        return -d - ground

    def _loss_of_control(self, state, pos: Optional[tuple] = None) -> Optional[str]:
        lim = self.limits
        va = float(state.airspeed_mps)
        roll, pitch = math.degrees(state.roll_rad), math.degrees(state.pitch_rad)
        if pos is None:
            pos = state.pos_ned_floats
        if not (math.isfinite(va) and math.isfinite(roll) and math.isfinite(pitch) and all(map(math.isfinite, pos))):
            return "non-finite state (the FDM diverged)"
        if va < lim.min_airspeed_mps:
            return f"airspeed {va:.1f} m/s below {lim.min_airspeed_mps:.1f}"
        if va > lim.max_airspeed_mps:
            return f"airspeed {va:.1f} m/s above {lim.max_airspeed_mps:.1f}"
        if abs(roll) > lim.max_bank_deg:
            return f"bank {roll:.0f} deg beyond +-{lim.max_bank_deg:.0f}"
        if abs(pitch) > lim.max_pitch_deg:
            return f"pitch {pitch:.0f} deg beyond +-{lim.max_pitch_deg:.0f}"
        return None

    def _stop(self, t_s: float, reason: str) -> str:
        self.reason, self.t_s = reason, float(t_s)
        return reason

    def check(self, t_s: float, state, orbit_radius_error_m: Optional[float] = None) -> Optional[str]:
        """The termination reason the first time a limit is broken (then latched), else None."""
        if self.reason is not None:
            return self.reason
        lim = self.limits
        pos = state.pos_ned_floats
        n, e = pos[0], pos[1]
        loc = self._loss_of_control(state, pos)
        if loc is not None and loc.startswith("non-finite"):
            return self._stop(t_s, f"loss_of_control: {loc}")
        h = self._height(n, e, pos[2])
        if h < lim.min_height_above_terrain_m:
            return self._stop(
                t_s, f"ground_contact: {h:.1f} m above the terrain at N {n:.0f} E {e:.0f} m, below {lim.min_height_above_terrain_m:.1f}"
            )
        if loc is None:
            self._loc_since = None
        else:
            self._loc_since = t_s if self._loc_since is None else self._loc_since
            if t_s - self._loc_since >= lim.loss_of_control_s:
                return self._stop(t_s, f"loss_of_control: {loc}")
        if self.bounds_ne_m is not None:
            n0, n1, e0, e1 = self.bounds_ne_m
            m = lim.scene_margin_m
            if not (n0 - m <= n <= n1 + m and e0 - m <= e <= e1 + m):
                return self._stop(
                    t_s,
                    f"left_scene: at N {n:.0f} E {e:.0f} m, outside N [{n0:.0f}, {n1:.0f}] "
                    f"E [{e0:.0f}, {e1:.0f}]" + (f" + {m:.0f} m" if m else ""),
                )
        if orbit_radius_error_m is None or not math.isfinite(orbit_radius_error_m):
            self._orbit_since = None
        elif abs(orbit_radius_error_m) > lim.orbit_radius_error_m:
            self._orbit_since = t_s if self._orbit_since is None else self._orbit_since
            if t_s - self._orbit_since >= lim.orbit_error_s:
                return self._stop(
                    t_s,
                    f"orbit_not_held: radius error {orbit_radius_error_m:+.0f} m beyond "
                    f"+-{lim.orbit_radius_error_m:.0f} m for {t_s - self._orbit_since:.0f} s",
                )
        else:
            self._orbit_since = None
        return None
