"""The target's truth as a function of time: :class:`TargetMotion` (built once in :func:`sim.world.build`).

``position_ned_m(t_s)`` is the cloth's centre at time ``t_s`` (s): its north/east from the motion
of ``scene.target.motion`` (as a :class:`TargetMotionConfig`), its down on the
terrain there (``-height - lift_m``, as :class:`sim.scene.scene.Target` puts the static cloth).
``corners_ned_m(t_s)`` are the static cloth's corners moved by the same north/east, each on the
terrain under it; the cloth keeps its yaw (it does not turn with its course).
``translation_ned_m(t_s)`` is what the renderer moves the cloth's mesh node by (north/east and the
change of the centre's ground height); the renderer drapes the mesh's vertices on the terrain there
again (:meth:`sim.scene.scene.Scene.target_mesh` with the offset), so on a slope the moving cloth lies
on the same surface as the corners above, which the analytic camera projects.

A stationary target returns the static :class:`Target` values exactly (``moving`` is False), so
scenarios without motion are untouched. The random walk draws from its own Generator, in
chunks of a fixed size, so its path does not depend on when or how often it is asked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Optional

import numpy as np

from sim.config.limits import MAX_TARGET_SPEED_MPS


@dataclass(frozen=True)
class TargetMotionConfig:
    """What :class:`TargetMotion` reads of the scenario's ``scene.target.motion`` (made by
    :func:`sim.world.build`; the schema validates it and says what each key means)."""

    kind: Literal["stationary", "constant_velocity", "waypoints", "random_walk"]
    speed_mps: float  # constant_velocity, waypoints: the ground speed; random_walk: the speed cap
    heading_deg: float  # constant_velocity: course, clockwise from north
    waypoints_ne_m: tuple[tuple[float, float], ...]  # waypoints: north/east points after the start
    at_end: Literal["loop", "stop"]  # waypoints: round again, or stay at the last point
    accel_sigma_mps2: float  # random_walk: 1 sigma of the acceleration per axis
    step_s: float  # random_walk: time step of the walk
    radius_m: float  # random_walk: beyond this distance from the start the target turns back


class TargetMotion:
    """Truth of a (possibly moving) target on ``scene``'s terrain; see the module docstring."""

    CHUNK = 1024  # random-walk steps drawn at a time

    def __init__(self, scene, config: TargetMotionConfig, rng: Optional[np.random.Generator] = None):
        self.scene = scene
        self.config = c = config
        tgt = scene.target
        self.lift_m = float(tgt.config.lift_m)
        self.start_ned_m = np.asarray(tgt.center_ned_m, float).copy()
        self._corners0 = np.asarray(tgt.corners_ned_m, float).copy()
        self.moving = c.kind != "stationary" and (c.kind != "constant_velocity" or c.speed_mps > 0)
        p0 = self.start_ned_m[:2]
        if c.kind == "waypoints":
            pts = [p0] + [np.asarray(w, float) for w in c.waypoints_ne_m]
            if c.at_end == "loop":
                pts.append(p0)
            self._pts = np.array(pts)
            seg = np.linalg.norm(np.diff(self._pts, axis=0), axis=1)
            self._cum = np.concatenate([[0.0], np.cumsum(seg)])
            if self._cum[-1] <= 0:
                self.moving = False
        elif c.kind == "random_walk":
            if rng is None:
                raise ValueError("a random_walk target needs its Generator (sim.world.build: child 10)")
            self._rng = rng
            self._walk_p = [p0.copy()]  # positions at k * step_s
            self._walk_v = np.zeros(2)

    # --- north/east -------------------------------------------------------------------------
    def ne_m(self, t_s: float) -> np.ndarray:
        """(2,) north/east of the centre at ``t_s`` (s); times before 0 give the start."""
        s = self.config
        p0 = self.start_ned_m[:2]
        t = max(float(t_s), 0.0)
        if not self.moving:
            return p0.copy()
        if s.kind == "constant_velocity":
            h = math.radians(s.heading_deg)
            return p0 + s.speed_mps * t * np.array([math.cos(h), math.sin(h)])
        if s.kind == "waypoints":
            total = self._cum[-1]
            d = s.speed_mps * t
            d = d % total if s.at_end == "loop" else min(d, total)
            i = min(int(np.searchsorted(self._cum, d, side="right")) - 1, len(self._cum) - 2)
            f = (d - self._cum[i]) / max(self._cum[i + 1] - self._cum[i], 1e-12)
            return self._pts[i] + f * (self._pts[i + 1] - self._pts[i])
        return self._walk(t)

    def _walk(self, t: float) -> np.ndarray:
        s = self.config
        k = t / s.step_s
        i = int(math.floor(k))
        while len(self._walk_p) <= i + 1:
            self._extend()
        p = self._walk_p
        return p[i] + (k - i) * (p[i + 1] - p[i])

    def _extend(self) -> None:
        """CHUNK more steps: v += sigma sqrt(dt) N(0, I), |v| capped, turned back beyond radius_m."""
        s = self.config
        dt = s.step_s
        dv = self._rng.normal(0.0, s.accel_sigma_mps2 * math.sqrt(dt), (self.CHUNK, 2))
        p, v, p0 = self._walk_p[-1].copy(), self._walk_v, self.start_ned_m[:2]
        cap = min(s.speed_mps, MAX_TARGET_SPEED_MPS)
        for k in range(self.CHUNK):
            v = v + dv[k]
            sp = math.hypot(v[0], v[1])
            if sp > cap:
                v = v * (cap / sp)
            r = p - p0
            dist = math.hypot(r[0], r[1])
            if dist > s.radius_m:
                u = r / dist
                out = float(v @ u)
                if out > 0:  # reflect the outward part: back towards the start
                    v = v - 2.0 * out * u
            p = p + v * dt
            self._walk_p.append(p.copy())
        self._walk_v = v

    # --- on the terrain -------------------------------------------------------------------------
    def position_ned_m(self, t_s: float) -> np.ndarray:
        """(3,) NED centre of the cloth at ``t_s`` (the static centre for a stationary target)."""
        if not self.moving:
            return self.start_ned_m.copy()
        ne = self.ne_m(t_s)
        return np.array([ne[0], ne[1], -float(self.scene.height_m(ne[0], ne[1])) - self.lift_m])

    def corners_ned_m(self, t_s: float) -> np.ndarray:
        """(4, 3) NED corners at ``t_s``: the static ones moved by the centre's north/east, on the terrain."""
        if not self.moving:
            return self._corners0.copy()
        c = self._corners0.copy()
        c[:, :2] += self.ne_m(t_s) - self.start_ned_m[:2]
        c[:, 2] = -np.asarray(self.scene.height_m(c[:, 0], c[:, 1]), float) - self.lift_m
        return c

    def translation_ned_m(self, t_s: float) -> np.ndarray:
        """(3,) translation of the cloth's mesh node from its static place at ``t_s`` (its vertices re-draped there)."""
        return self.position_ned_m(t_s) - self.start_ned_m

    def velocity_ne_mps(self, t_s: float, dt_s: float = 0.05) -> np.ndarray:
        """(2,) north/east velocity at ``t_s`` (central difference; for tests and plots)."""
        return (self.ne_m(t_s + dt_s) - self.ne_m(max(t_s - dt_s, 0.0))) / (t_s + dt_s - max(t_s - dt_s, 0.0))

    def check_inside(self, bounds_ne_m, duration_s: float, margin_m: float = 0.0, every_s: float = 1.0) -> Optional[str]:
        """None if the path stays ``margin_m`` inside ``bounds_ne_m`` (n0, n1, e0, e1) for ``duration_s``,
        else a sentence naming where and when it leaves."""
        if not self.moving:
            return None
        n0, n1, e0, e1 = bounds_ne_m
        for t in np.arange(0.0, duration_s + every_s, every_s):
            n, e = self.ne_m(min(float(t), duration_s))
            if not (n0 + margin_m <= n <= n1 - margin_m and e0 + margin_m <= e <= e1 - margin_m):
                return (
                    f"the target leaves the scene ({n0:.0f}..{n1:.0f} m north, {e0:.0f}..{e1:.0f} m east"
                    f"{f', less {margin_m:.0f} m' if margin_m else ''}) at t = {t:.0f} s, at ({n:.0f}, {e:.0f}) m"
                )
        return None
