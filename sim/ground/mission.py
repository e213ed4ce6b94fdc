"""Mission logic of thesis 2.5: search, orbit the first estimate, follow the filtered estimate.

Modes: ``search`` (lawnmower over the target's general area) and ``orbit``
(vector-field orbit whose centre follows the chosen filter). Mode changes are
events ``(t_s, text)`` collected by :meth:`poll_events`; when the target is
lost the orbit holds the last estimate (the gimbal tracker does the looking).

``mission.orbit_pattern: cw_then_ccw`` flies ``orbit.direction`` for one full orbit,
then reverses and keeps flying the other way. The orbit is counted from
``orbit.settle_s`` after the (latest) orbit entry, as the bearing of the UAV about the
current orbit centre sweeps 2 pi (the same sweep :meth:`Mission.orbit_radius_error`
uses for ``max_orbits``); the reversal is logged as a mission event. It happens once.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from localization.geometry import wrap_pi
from sim.ground.config import MissionConfig
from sim.vehicle.guidance import Lawnmower, ModeManager, Orbit, north_east_m


class Mission:
    """Search / orbit modes on a :class:`sim.vehicle.guidance.ModeManager`; the orbit centre follows the estimate."""

    def __init__(self, cfg: MissionConfig, target_guess_ne_m=None):
        """``target_guess_ne_m``: (2,) the operator's guess of the target (north, east m), where
        ``start_mode: orbit`` orbits first (thesis 2.5); required then, unused in search."""
        self.cfg = m = cfg
        self._orbit_entry_t_s = 0.0
        self._guidance_changes = 0  # counts centre moves and reversals (guidance_token)
        self._last_move_t_s = -math.inf
        self._angle_rad: Optional[float] = None
        self._swept_rad = 0.0
        self.finished: Optional[str] = None
        self._events: list[tuple[float, str]] = []  # mission events other than mode changes
        self._reverse_pending = m.orbit_pattern == "cw_then_ccw"
        self._rev_angle_rad: float | None = None
        self._rev_swept_rad = 0.0
        search = Lawnmower(
            center_ne_m=m.search.center_ne_m,
            length_m=m.search.height_m,
            width_m=m.search.width_m,
            line_spacing_m=m.search.line_spacing_m,
            altitude_m=m.altitude_m,
            line_course_deg=m.search.heading_deg,
            airspeed_mps=m.airspeed_mps,
        )
        self._orbit = Orbit(
            center_ne_m=tuple(m.search.center_ne_m),  # placeholder until an estimate exists
            radius_m=m.orbit.radius_m,
            direction=1 if m.orbit.direction == "cw" else -1,
            altitude_m=m.altitude_m,
            airspeed_mps=m.airspeed_mps,
        )
        if m.start_mode == "orbit":  # the operator's first guess of the target (thesis 2.5)
            if target_guess_ne_m is None:
                raise ValueError("mission start_mode orbit needs the operator's target_guess_ne_m (its first centre)")
            self._orbit.center_ne_m = np.asarray(target_guess_ne_m, float)
        self.modes = ModeManager({"search": search, "orbit": self._orbit}, initial=m.start_mode)

    @property
    def mode(self) -> str:
        return self.modes.mode

    # --- guidance -------------------------------------------------------------------
    @property
    def orbit_center_ne_m(self) -> Optional[np.ndarray]:
        return np.asarray(self._orbit.center_ne_m, float) if self.mode == "orbit" else None

    def guidance_command(self, state):
        return self.active_guidance(state).command(state)

    def guidance_token(self):
        """What identifies the guidance's parameters now (changes whenever the orbit centre moves, the
        direction reverses or the mode changes), or None while :meth:`active_guidance` must run at every
        tick (the cw -> ccw count looks at each tick's state). An autopilot that flies the guidance itself
        asks :meth:`active_guidance` only when this changed."""
        if self._reverse_pending and self.mode == "orbit":
            return None
        return self._guidance_changes, len(self.modes.events), self.mode

    def active_guidance(self, state):
        """The guidance object to follow at this autopilot tick (the orbit reversal counted, the mode
        manager's switches made), for an autopilot that flies it itself (``aircraft.autopilot: jsbsim``):
        what :meth:`guidance_command` would compute the command of."""
        if self._reverse_pending and self.mode == "orbit":
            self._count_for_reversal(state)
        return self.modes.active(state)

    def _count_for_reversal(self, state) -> None:
        """cw_then_ccw: sweep the bearing about the orbit centre from settle_s after entry; reverse at 2 pi."""
        if state.t_s - self._orbit_entry_t_s < self.cfg.orbit.settle_s:
            return
        c = self._orbit.center_ne_m
        ang = math.atan2(float(state.pos_ned_m[1]) - float(c[1]), float(state.pos_ned_m[0]) - float(c[0]))
        if self._rev_angle_rad is not None:
            self._rev_swept_rad += abs(wrap_pi(ang - self._rev_angle_rad))
        self._rev_angle_rad = ang
        if self._rev_swept_rad >= 2 * math.pi:
            old = self._orbit.direction
            self._orbit.reverse()
            self._guidance_changes += 1
            self._reverse_pending = False
            names = {1: "cw", -1: "ccw"}
            text = f"orbit direction reversed: {names[old]} -> {names[-old]} after one full orbit"
            self._events.append((float(state.t_s), text))

    def _enter_orbit(self, t_s: float, center_ne_m, why: str) -> None:
        c = np.asarray(center_ne_m, float)
        self.modes.orbit_at(c, t_s, f"{why}: orbit around ({c[0]:.1f}, {c[1]:.1f}) m")
        self._guidance_changes += 1  # the centre moves even when the mode stays orbit
        self._orbit_entry_t_s = t_s
        self._last_move_t_s = t_s
        self._rev_angle_rad, self._rev_swept_rad = None, 0.0  # count the orbit from this entry

    # --- ground-station inputs ------------------------------------------------------
    def on_estimate(self, t_s: float, raw_ned_m, filtered_ne_m, used: bool, n_used: int) -> None:
        m = self.cfg
        if self.mode == "search":
            if raw_ned_m is not None:
                self._enter_orbit(t_s, raw_ned_m[:2], "first detection")
            return
        if filtered_ne_m is not None and n_used >= m.min_samples_to_move and t_s - self._last_move_t_s >= m.center_update_period_s:
            self._orbit.center_ne_m = tuple(float(v) for v in filtered_ne_m)
            self._last_move_t_s = t_s
            self._guidance_changes += 1

    def poll_events(self) -> list[tuple[float, str]]:
        if not self._events and not self.modes.has_events:  # (asked 50 times a second: mostly nothing)
            return []
        events = [(e.t_s, f"mode {e.from_mode} -> {e.to_mode}: {e.reason}") for e in self.modes.pop_events()]
        if self._events:
            events, self._events = sorted(events + self._events), []
        return events

    @property
    def orbit_direction(self) -> int:
        """+1 clockwise, -1 counter-clockwise: the direction the orbit is flown now."""
        return self._orbit.direction

    # --- bookkeeping ----------------------------------------------------------------
    def orbit_radius_error(self, state) -> Optional[float]:
        """Distance to the current orbit centre minus the radius (m), once settled; also counts orbits."""
        if self.mode != "orbit":
            return None
        (pn, pe), c = north_east_m(state), self._orbit.center_ne_m
        rel0, rel1 = pn - float(c[0]), pe - float(c[1])  # floats, same values as the arrays'
        ang = math.atan2(rel1, rel0)
        if self._angle_rad is not None:
            self._swept_rad += abs((ang - self._angle_rad + math.pi) % (2.0 * math.pi) - math.pi)  # wrap_pi
        self._angle_rad = ang
        if self.cfg.max_orbits is not None and self._swept_rad >= 2 * math.pi * self.cfg.max_orbits:
            self.finished = "max_orbits"
        if state.t_s - self._orbit_entry_t_s < self.cfg.orbit.settle_s:
            return None
        return math.hypot(rel0, rel1) - self.cfg.orbit.radius_m  # (np.hypot's value to the last bit or two)
