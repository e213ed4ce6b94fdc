"""Guidance: vector-field path following and a small mode manager (Beard & McLain ch. 10, 11).

Every guidance object follows the :class:`Guidance` protocol: ``command(state)
-> AutopilotCommands`` (course over ground, altitude, airspeed, roll
feed-forward). Positions are local NED metres; only north/east are used for
paths, the altitude is commanded directly.

- :class:`StraightLine`: chi_c = chi_q - chi_inf (2/pi) atan(k_path e_py).
- :class:`Waypoints`: straight lines between waypoints, switched when the
  aircraft crosses the half-plane through the next waypoint whose normal
  bisects the two legs (B&M algorithm 5, so corners are flown at the waypoint).
- :class:`Orbit`: chi_c = gamma + lambda (pi/2 + atan(k_orbit (d - rho) / rho)),
  lambda = +1 clockwise, -1 counter-clockwise seen from above; centre movable
  while flying (``orbit.center_ne_m = ...``). Near the circle it adds the
  coordinated-turn bank phi_ff = lambda atan(Vg^2 / (g rho cos(chi - psi))) as
  a feed-forward, which removes the course loop's steady-state lag.
- :class:`Lawnmower`: back-and-forth straight lines over a rectangle, spaced
  line_spacing_m, extended by a run-out so each line is tracked before it
  enters the area; the U-turns come out of the line-following vector field.
- :class:`ModeManager`: named guidance modes (e.g. "search" -> "orbit") whose
  transitions are returned and logged as :class:`ModeEvent`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from sim.config.errors import UavlocInputError
from sim.vehicle.autopilot import AutopilotCommands
from sim.vehicle.fdm import AircraftState, wrap_pi

_WRAP_PI, _WRAP_TWO_PI = math.pi, 2.0 * math.pi  # wrap_pi's formula, inlined on floats in Orbit.command


def north_east_m(state) -> tuple[float, float]:
    """(north, east) of ``state.pos_ned_m`` as floats: AircraftState.north_east_m (no array for the
    FDM's lazy state), or from pos_ned_m for a state-like object without it."""
    ne = getattr(state, "north_east_m", None)
    if ne is None:
        pos = state.pos_ned_m
        return float(pos[0]), float(pos[1])
    return ne


def groundspeed_mps(state) -> float:
    """Horizontal speed over ground as sqrt(vn^2 + ve^2), the arithmetic JSBSim's XML can repeat
    (``state.groundspeed_mps`` is math.hypot, a different algorithm). A state-like object without
    ``vel_ned_mps`` answers with its ``groundspeed_mps``."""
    v = getattr(state, "vel_ned_mps", None)
    if v is None:
        return float(state.groundspeed_mps)
    vn, ve = float(v[0]), float(v[1])
    return math.sqrt(vn * vn + ve * ve)


GRAVITY_MPS2 = 9.80665
DEFAULT_AIRSPEED_MPS = 13.0


@runtime_checkable
class Guidance(Protocol):
    def command(self, state: AircraftState) -> AutopilotCommands: ...


def _ne(v, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise UavlocInputError(f"{name} must be a finite (north, east) pair in metres, got {v!r}")
    return a


def line_course_rad(
    north_m: float, east_m: float, origin_ne: np.ndarray, course_line_rad: float, chi_inf_rad: float, k_path: float
) -> tuple[float, float]:
    """Vector-field course for a straight line; returns (course command, signed cross-track error e_py m, + right)."""
    s, c = math.sin(course_line_rad), math.cos(course_line_rad)
    e_py = -s * (north_m - origin_ne[0]) + c * (east_m - origin_ne[1])
    return course_line_rad - chi_inf_rad * (2.0 / math.pi) * math.atan(k_path * e_py), e_py


class StraightLine:
    """Follow the infinite line through origin_ne_m along course_deg (clockwise from north)."""

    def __init__(
        self,
        origin_ne_m: Sequence[float],
        course_deg: float,
        altitude_m: float,
        airspeed_mps: float = DEFAULT_AIRSPEED_MPS,
        *,
        chi_inf_deg: float = 60.0,
        k_path: float = 0.04,
    ) -> None:
        self.origin_ne_m = _ne(origin_ne_m, "StraightLine origin_ne_m")
        self.course_rad = math.radians(course_deg)
        self.altitude_m, self.airspeed_mps = float(altitude_m), float(airspeed_mps)
        self.chi_inf_rad, self.k_path = math.radians(chi_inf_deg), float(k_path)

    def cross_track_m(self, state: AircraftState) -> float:
        n, e = state.pos_ned_m[0], state.pos_ned_m[1]
        return -math.sin(self.course_rad) * (n - self.origin_ne_m[0]) + math.cos(self.course_rad) * (e - self.origin_ne_m[1])

    def command(self, state: AircraftState) -> AutopilotCommands:
        chi, _ = line_course_rad(
            float(state.pos_ned_m[0]), float(state.pos_ned_m[1]), self.origin_ne_m, self.course_rad, self.chi_inf_rad, self.k_path
        )
        return AutopilotCommands(chi, self.altitude_m, self.airspeed_mps)


class Waypoints:
    """Straight-line waypoint following with half-plane switching.

    waypoints_ne_m (N, 2), N >= 2. The aircraft first follows the leg w0 -> w1. With loop=True
    the route repeats (w_{N-1} -> w0 -> w1 ...); otherwise ``done`` becomes True after the last
    waypoint is passed and the last leg is held. ``passed`` lists (t_s, waypoint index).
    """

    def __init__(
        self,
        waypoints_ne_m,
        altitude_m: float,
        airspeed_mps: float = DEFAULT_AIRSPEED_MPS,
        *,
        loop: bool = False,
        chi_inf_deg: float = 60.0,
        k_path: float = 0.04,
    ) -> None:
        w = np.asarray(waypoints_ne_m, dtype=float)
        if w.ndim != 2 or w.shape[1] != 2 or len(w) < 2 or not np.all(np.isfinite(w)):
            raise UavlocInputError(f"waypoints_ne_m must be an (N>=2, 2) array of finite (north, east) m, got shape {w.shape}")
        if np.any(np.linalg.norm(np.diff(w, axis=0), axis=1) < 1.0) or (loop and np.linalg.norm(w[0] - w[-1]) < 1.0):
            raise UavlocInputError("waypoints_ne_m: consecutive waypoints must be at least 1 m apart (drop repeated points)")
        self.waypoints_ne_m = w
        self.altitude_m, self.airspeed_mps, self.loop = float(altitude_m), float(airspeed_mps), bool(loop)
        self.chi_inf_rad, self.k_path = math.radians(chi_inf_deg), float(k_path)
        self.target = 1  # index of the waypoint the current leg ends at
        self.done = False
        self.passed: list[tuple[float, int]] = []

    def _wp(self, i: int) -> np.ndarray:
        return self.waypoints_ne_m[i % len(self.waypoints_ne_m)]

    def _has_next(self) -> bool:
        return self.loop or self.target < len(self.waypoints_ne_m) - 1

    def _unit(self, i: int, j: int) -> tuple[float, float]:
        """Unit vector from waypoint i to waypoint j (scalar arithmetic, as the XML autopilot's)."""
        a, b = self._wp(i), self._wp(j)
        dn, de = float(b[0]) - float(a[0]), float(b[1]) - float(a[1])
        length = math.sqrt(dn * dn + de * de)
        return dn / length, de / length

    def command(self, state: AircraftState) -> AutopilotCommands:
        # Scalar floats throughout (no np.dot / np.linalg.norm, whose BLAS kernels may fuse multiply-adds):
        # aircraft/zagi/systems/ap_guidance.xml repeats every operation in this order.
        pn, pe = north_east_m(state)
        if not self.done:
            qn, qe = self._unit(self.target - 1, self.target)
            if self._has_next():
                on, oe = self._unit(self.target, self.target + 1)
                nn, ne = qn + on, qe + oe
                length = math.sqrt(nn * nn + ne * ne)
                nn, ne = (nn / length, ne / length) if length > 1e-9 else (qn, qe)
            else:
                nn, ne = qn, qe
            b = self._wp(self.target)
            if (pn - float(b[0])) * nn + (pe - float(b[1])) * ne >= 0.0:
                self.passed.append((state.t_s, int(self.target % len(self.waypoints_ne_m))))
                if self._has_next():
                    self.target += 1
                else:
                    self.done = True
        a = self._wp(self.target - 1)
        qn, qe = self._unit(self.target - 1, self.target)
        chi, _ = line_course_rad(pn, pe, a, math.atan2(qe, qn), self.chi_inf_rad, self.k_path)
        return AutopilotCommands(chi, self.altitude_m, self.airspeed_mps)


class Orbit:
    """Circle of radius_m about center_ne_m, direction +1 clockwise / -1 counter-clockwise (from above)."""

    def __init__(
        self,
        center_ne_m: Sequence[float],
        radius_m: float,
        direction: int = 1,
        altitude_m: float = 60.0,
        airspeed_mps: float = DEFAULT_AIRSPEED_MPS,
        *,
        k_orbit: float = 2.0,
        roll_ff: bool = True,
    ) -> None:
        if direction not in (1, -1):
            raise UavlocInputError(f"Orbit direction must be +1 (clockwise) or -1 (counter-clockwise), got {direction}")
        if not radius_m > 0:
            raise UavlocInputError(f"Orbit radius_m must be > 0, got {radius_m}")
        self.center_ne_m = center_ne_m
        self.radius_m, self.direction = float(radius_m), int(direction)
        self.altitude_m, self.airspeed_mps = float(altitude_m), float(airspeed_mps)
        self.k_orbit, self.roll_ff = float(k_orbit), bool(roll_ff)

    @property
    def center_ne_m(self) -> np.ndarray:
        return self._center

    @center_ne_m.setter
    def center_ne_m(self, value: Sequence[float]) -> None:
        c = _ne(value, "Orbit center_ne_m").copy()  # a private read-only copy: the float cache below stays true
        c.flags.writeable = False
        self._center = c
        self._cn, self._ce = float(c[0]), float(c[1])

    def set_center(self, center_ne_m: Sequence[float]) -> None:
        self.center_ne_m = center_ne_m

    def reverse(self) -> int:
        """Fly the circle the other way from now on (the vector field turns the aircraft round); the new direction."""
        self.direction = -self.direction
        return self.direction

    def radius_error_m(self, state: AircraftState) -> float:
        """Distance from the centre minus the radius (+ outside)."""
        return math.hypot(state.pos_ned_m[0] - self._center[0], state.pos_ned_m[1] - self._center[1]) - self.radius_m

    def command(self, state: AircraftState) -> AutopilotCommands:
        pn, pe = north_east_m(state)
        dn, de = pn - self._cn, pe - self._ce  # as float(pos[i] - center[i])
        d = math.sqrt(dn * dn + de * de)  # not math.hypot: the XML autopilot (systems/ap_guidance.xml) has no hypot
        gamma = math.atan2(de, dn)
        lam, rho = self.direction, self.radius_m
        chi_c = gamma + lam * (0.5 * math.pi + math.atan(self.k_orbit * (d - rho) / rho))
        phi_ff = 0.0
        if self.roll_ff:
            weight = max(0.0, 1.0 - abs(d - rho) / (0.5 * rho))  # only near the circle
            if weight > 0.0:
                vg = groundspeed_mps(state)
                crab = math.cos((state.course_rad - state.yaw_rad + _WRAP_PI) % _WRAP_TWO_PI - _WRAP_PI)  # wrap_pi, inlined
                phi_ff = weight * lam * math.atan(vg * vg / (GRAVITY_MPS2 * rho * max(crab, 0.5)))
        chi_c = (chi_c + _WRAP_PI) % _WRAP_TWO_PI - _WRAP_PI  # wrap_pi, inlined
        return AutopilotCommands(chi_c, self.altitude_m, self.airspeed_mps, phi_ff)


class Lawnmower:
    """Back-and-forth search lines over a rectangle.

    The rectangle is centred on center_ne_m, length_m along line_course_deg (the line direction,
    clockwise from north) and width_m across it. Lines are line_spacing_m apart and centred
    across the width: n = ceil(width / spacing) lines at cross offsets (i - (n - 1) / 2) spacing,
    so swaths of width line_spacing_m cover the rectangle. Each line runs run_out_m beyond both
    ends. With repeat=True the pattern sweeps back and forth indefinitely (line order 0, 1, ..,
    n-1, n-2, .., 0, 1, ..; ``sweep`` counts completed passes), otherwise ``done`` becomes True at
    the end of the last line.
    """

    def __init__(
        self,
        center_ne_m: Sequence[float],
        length_m: float,
        width_m: float,
        line_spacing_m: float,
        altitude_m: float,
        *,
        line_course_deg: float = 0.0,
        airspeed_mps: float = DEFAULT_AIRSPEED_MPS,
        run_out_m: float = 80.0,
        repeat: bool = True,
        chi_inf_deg: float = 60.0,
        k_path: float = 0.04,
    ) -> None:
        if not (length_m > 0 and width_m > 0 and line_spacing_m > 0):
            raise UavlocInputError(
                f"Lawnmower length_m, width_m and line_spacing_m must be > 0, got {length_m}, {width_m}, {line_spacing_m}"
            )
        self.center_ne_m = _ne(center_ne_m, "Lawnmower center_ne_m")
        self.length_m, self.width_m, self.line_spacing_m = float(length_m), float(width_m), float(line_spacing_m)
        self.altitude_m, self.airspeed_mps = float(altitude_m), float(airspeed_mps)
        self.line_course_rad = math.radians(line_course_deg)
        self.run_out_m, self.repeat = float(run_out_m), bool(repeat)
        self.chi_inf_rad, self.k_path = math.radians(chi_inf_deg), float(k_path)
        n = max(1, math.ceil(self.width_m / self.line_spacing_m - 1e-9))
        self.cross_offsets_m = (np.arange(n) - (n - 1) / 2.0) * self.line_spacing_m
        self.along_unit = np.array([math.cos(self.line_course_rad), math.sin(self.line_course_rad)])
        self.cross_unit = np.array([-self.along_unit[1], self.along_unit[0]])  # to the right of the line direction
        self.line = 0  # index into the sweep order
        self.sweep = 0  # number of completed passes over the area
        self.done = False

    @classmethod
    def from_corners(cls, corners_ne_m, line_spacing_m: float, altitude_m: float, **kwargs) -> Lawnmower:
        """Rectangle given by its 4 corners in order; lines run along the longer side."""
        c = np.asarray(corners_ne_m, dtype=float)
        if c.shape != (4, 2):
            raise UavlocInputError(f"Lawnmower corners_ne_m must be 4 (north, east) corners in order, got shape {c.shape}")
        s1, s2 = c[1] - c[0], c[2] - c[1]
        if abs(float(np.dot(s1, s2))) > 1e-6 * np.linalg.norm(s1) * np.linalg.norm(s2) + 1e-9:
            raise UavlocInputError("Lawnmower corners_ne_m must form a rectangle (adjacent sides perpendicular)")
        along, across = (s1, s2) if np.linalg.norm(s1) >= np.linalg.norm(s2) else (s2, s1)
        return cls(
            c.mean(axis=0),
            float(np.linalg.norm(along)),
            float(np.linalg.norm(across)),
            line_spacing_m,
            altitude_m,
            line_course_deg=math.degrees(math.atan2(along[1], along[0])),
            **kwargs,
        )

    @property
    def n_lines(self) -> int:
        return len(self.cross_offsets_m)

    def _line_geometry(self, k: int) -> tuple[np.ndarray, float, float]:
        """(origin on the centre line, course rad, along-track end coordinate) of sweep line k."""
        n = self.n_lines
        if n == 1:
            idx = 0
        else:  # back and forth across the area: 0, 1, .., n-1, n-2, .., 0, 1, ..
            m = k % (2 * (n - 1))
            idx = m if m < n else 2 * (n - 1) - m
        origin = self.center_ne_m + self.cross_offsets_m[idx] * self.cross_unit
        forward = k % 2 == 0
        course = self.line_course_rad if forward else self.line_course_rad + math.pi
        return origin, course, 0.5 * self.length_m + self.run_out_m

    def lines_ne_m(self) -> np.ndarray:
        """(n, 2, 2) start and end (north, east) of each line inside the area, in cross-offset order."""
        half = 0.5 * self.length_m * self.along_unit
        centres = self.center_ne_m + self.cross_offsets_m[:, None] * self.cross_unit
        return np.stack([centres - half, centres + half], axis=1)

    def command(self, state: AircraftState) -> AutopilotCommands:
        pn, pe = north_east_m(state)
        origin, course, end = self._line_geometry(self.line)
        # scalar floats (not np.dot), as aircraft/zagi/systems/ap_guidance.xml
        along = (pn - float(origin[0])) * math.cos(course) + (pe - float(origin[1])) * math.sin(course)
        if along >= end and not self.done:
            if self.repeat or self.line < self.n_lines - 1:
                self.line += 1
                if self.line % max(1, self.n_lines - 1) == 0:
                    self.sweep += 1
                origin, course, end = self._line_geometry(self.line)
            else:
                self.done = True
        chi, _ = line_course_rad(pn, pe, origin, course, self.chi_inf_rad, self.k_path)
        return AutopilotCommands(wrap_pi(chi), self.altitude_m, self.airspeed_mps)


@dataclass(frozen=True, slots=True)
class ModeEvent:
    """A guidance mode transition at t_s."""

    t_s: float
    from_mode: str
    to_mode: str
    reason: str


class ModeManager:
    """Named guidance modes with logged transitions; itself a :class:`Guidance`.

    modes: name -> guidance; initial: starting mode; on_done: name -> mode entered automatically
    when that mode's guidance reports ``done`` (e.g. {"search": "orbit"}). Transitions are
    appended to ``events`` and returned by :meth:`switch` / :meth:`pop_events`.
    """

    def __init__(self, modes: Mapping[str, Guidance], initial: str, *, on_done: Mapping[str, str] | None = None) -> None:
        if not modes:
            raise UavlocInputError("ModeManager needs at least one mode")
        self.modes = dict(modes)
        self.on_done = dict(on_done or {})
        for name in [initial, *self.on_done, *self.on_done.values()]:
            self._check(name)
        self.mode = initial
        self.events: list[ModeEvent] = []
        self._unread = 0

    def _check(self, name: str) -> None:
        if name not in self.modes:
            raise UavlocInputError(f"unknown guidance mode {name!r}; known modes: {sorted(self.modes)}")

    @property
    def guidance(self) -> Guidance:
        return self.modes[self.mode]

    def switch(self, to_mode: str, t_s: float, reason: str) -> ModeEvent | None:
        """Enter to_mode (no event if already in it)."""
        self._check(to_mode)
        if to_mode == self.mode:
            return None
        event = ModeEvent(float(t_s), self.mode, to_mode, reason)
        self.events.append(event)
        self.mode = to_mode
        return event

    def orbit_at(self, center_ne_m: Sequence[float], t_s: float, reason: str = "target detected", mode: str = "orbit"):
        """Move the orbit mode's centre to center_ne_m and switch to it; returns the event or None."""
        self._check(mode)
        orbit = self.modes[mode]
        if not isinstance(orbit, Orbit):
            raise UavlocInputError(f"mode {mode!r} is not an Orbit")
        orbit.center_ne_m = center_ne_m
        return self.switch(mode, t_s, reason)

    @property
    def has_events(self) -> bool:
        """Whether :meth:`pop_events` has any."""
        return self._unread < len(self.events)

    def pop_events(self) -> list[ModeEvent]:
        """Events since the previous call."""
        new = self.events[self._unread :]
        self._unread = len(self.events)
        return new

    def active(self, state: AircraftState) -> Guidance:
        """The guidance to follow now: the current mode's, after the switch its ``done`` asks for."""
        guidance = self.modes[self.mode]  # self.guidance, looked up once
        if getattr(guidance, "done", False) and self.mode in self.on_done:
            self.switch(self.on_done[self.mode], state.t_s, f"{self.mode} complete")
            guidance = self.modes[self.mode]
        return guidance

    def command(self, state: AircraftState) -> AutopilotCommands:
        return self.active(state).command(state)
