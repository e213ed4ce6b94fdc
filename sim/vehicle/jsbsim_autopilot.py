"""The Zagi flown by the autopilot and guidance inside JSBSim's XML (``aircraft/zagi/systems/ap_*.xml``).

:class:`JSBSimAutopilotAircraft` is a vehicle with the interface of
:class:`sim.vehicle.base.AutopilotedAircraft` (``dt_s``, ``state``, ``step(guidance)``, ``close()``)
whose autopilot (:mod:`sim.vehicle.autopilot`'s loops) and guidance (course hold,
:class:`~sim.vehicle.guidance.Orbit`, :class:`~sim.vehicle.guidance.Waypoints`,
:class:`~sim.vehicle.guidance.Lawnmower`) run in JSBSim's systems: Python only sets the mode and
its parameters (``set_orbit``, ``set_orbit_center``, ``reverse_orbit``, ``set_waypoints``,
``set_lawnmower``, ``set_course_hold`` or ``set_guidance`` from a Python guidance object), and
reads back the outputs and the waypoint / search-line counters (``poll_events``).

The gains come from :class:`~sim.vehicle.autopilot.AutopilotGains` through an
:class:`~sim.vehicle.autopilot.Autopilot` built here (its own derived limits, so the numbers are
the same doubles), the trim from ``ZagiFDM.trim``. The XML reproduces the Python reference's
timing and arithmetic: the same flight flown by :class:`~sim.vehicle.base.AutopilotedAircraft`
and by this class agrees to rounding (docs/aircraft.md, "The autopilot in JSBSim XML";
tests/test_jsbsim_autopilot.py measures it).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sim.config.errors import UavlocInputError
from sim.vehicle.autopilot import DEFAULT_AUTOPILOT_RATE_HZ, Autopilot, AutopilotGains
from sim.vehicle.fdm import SURFACE_NORM_RAD, AircraftState, ControlInputs, ZagiFDM
from sim.vehicle.guidance import DEFAULT_AIRSPEED_MPS, Lawnmower, Orbit, Waypoints

MODE_COURSE, MODE_ORBIT, MODE_WAYPOINTS, MODE_LAWNMOWER = 0, 1, 2, 3
MODE_NAMES = {MODE_COURSE: "course", MODE_ORBIT: "orbit", MODE_WAYPOINTS: "waypoints", MODE_LAWNMOWER: "lawnmower"}
MAX_WAYPOINTS = 32  # aircraft/zagi/tools/make_autopilot.py MAX_WAYPOINTS


def autopilot_parameters(ap: Autopilot) -> dict[str, float]:
    """The XML autopilot's parameter properties for a Python Autopilot: its loops' gains, limits and
    integrator clamps, compute()'s precomputed constants, the trim feed-forwards, dt and decimation
    (each the very double the Python autopilot uses)."""
    out: dict[str, float] = {}
    for name, loop in (("roll", ap._roll), ("course", ap._course), ("altitude", ap._altitude), ("airspeed", ap._airspeed)):
        if loop.dt != ap.dt_s:
            raise AssertionError("the XML autopilot has one dt for every loop")
        for key, value in (("kp", loop.kp), ("ki", loop.ki), ("lo", loop.lo), ("hi", loop.hi), ("i-limit", loop.i_limit)):
            out[f"ap/gain/{name}/{key}"] = float(value)
    roll_step, kd_roll, dh_lo, dh_hi, kp_pitch, kd_pitch, e_lo, e_hi, trim_pitch, trim_throttle = ap._k
    out.update({
        "ap/gain/roll-step-rad": roll_step, "ap/gain/kd-roll": kd_roll, "ap/gain/dh-lo-m": dh_lo,
        "ap/gain/dh-hi-m": dh_hi, "ap/gain/kp-pitch": kp_pitch, "ap/gain/kd-pitch": kd_pitch,
        "ap/gain/elevator-lo-rad": e_lo, "ap/gain/elevator-hi-rad": e_hi,
        "ap/trim/pitch-rad": trim_pitch, "ap/trim/throttle": trim_throttle, "ap/trim/elevator-rad": ap._e_trim,
        "ap/dt-s": ap.dt_s, "ap/decimation": float(ap.decimation),
    })  # aligned by hand # fmt: skip
    return {k: float(v) for k, v in out.items()}


def _flag(value: float) -> bool:
    return value != 0.0


class _Output:
    """A read-only attribute that reads one of the XML autopilot's output properties, as ``convert`` of
    its double (float, int for an index or a count, :func:`_flag` for a 0/1 flag)."""

    def __init__(self, prop: str, doc: str, convert=float) -> None:
        self.prop, self.convert, self.__doc__ = prop, convert, f"{doc} (``{prop}``)"

    def __get__(self, obj, owner=None):
        return self if obj is None else self.convert(obj._j[self.prop])


class JSBSimAutopilotAircraft:
    """A :class:`ZagiFDM` flown by the XML autopilot (``ap/engaged`` = 1) from construction on.

    fdm: a freshly built ZagiFDM (its state is the start). gains, rate_hz: as for
    :class:`~sim.vehicle.autopilot.Autopilot` (rate_hz must divide the FDM rate). guidance: an
    optional Orbit / Waypoints / Lawnmower to mirror (``set_guidance``); without it the aircraft holds
    its initial course at its altitude and trim airspeed until a mode is set.
    """

    def __init__(
        self,
        fdm: ZagiFDM,
        *,
        gains: AutopilotGains | None = None,
        rate_hz: int = DEFAULT_AUTOPILOT_RATE_HZ,
        guidance=None,
    ) -> None:
        self.fdm = fdm
        self.dt_s = float(fdm.dt_s)
        self.autopilot = Autopilot(fdm.trim, gains=gains, rate_hz=rate_hz, fdm_rate_hz=fdm.rate_hz)
        self._j = j = fdm._fdm
        pm = j.get_property_manager()
        self._node = lambda name: pm.get_node(name, False)
        for name, value in autopilot_parameters(self.autopilot).items():
            j[name] = value
        j["ap/surface-norm-rad"] = SURFACE_NORM_RAD
        frame = fdm._jsb_frame
        j["ap/home-lat-deg"], j["ap/home-lon-deg"], j["ap/home-height-m"] = frame.lat_deg, frame.lon_deg, frame.height_m
        self._wp_passed = self._node("ap/wp/passed-count")
        self._wp_last = self._node("ap/wp/last-passed")
        self._wp_done = self._node("ap/wp/done")
        self._lm_line = self._node("ap/lm/line")
        self._lm_done = self._node("ap/lm/done")
        self._events: list[tuple[float, str]] = []
        self.waypoints_passed: list[tuple[float, int]] = []  # (t_s, waypoint index), as Waypoints.passed
        self._seen = (0.0, 0.0, 0.0, 0.0)
        s = fdm.state
        self.set_course_hold(s.course_rad, s.altitude_m, fdm.trim.airspeed_mps)
        if guidance is not None:
            self.set_guidance(guidance)
        self.engage()

    # -- the vehicle interface ------------------------------------------------------------------
    @property
    def state(self) -> AircraftState:
        return self.fdm.state

    def step(self, guidance=None) -> AircraftState:
        """One FDM step. ``guidance`` is ignored (the guidance is in the XML; set it with the set_* methods)."""
        state = self.fdm.step(self.fdm.controls)  # the Python control inputs are not used while engaged
        self._check_counters()
        return state

    def advance(self, n_steps: int) -> AircraftState:
        """n_steps FDM steps under the XML autopilot, no Python guidance; the state after the last one."""
        fdm = self.fdm
        run = fdm._run_one
        check = self._check_counters
        for _ in range(int(n_steps)):
            run()
            check()
        fdm.state = fdm._build_state()
        return fdm.state

    def close(self) -> None:
        close = getattr(self.fdm, "close", None)
        if close is not None:
            close()

    # -- engagement ----------------------------------------------------------------------------
    def engage(self) -> None:
        """Engage from the current state: integrators cleared, the altitude reference restarted at
        the aircraft's altitude, roll command 0, the first tick on the next FDM step (a fresh
        Python Autopilot's start)."""
        j, s = self._j, self.fdm.state
        for pre in ("ap/course", "ap/roll", "ap/alt", "ap/speed"):
            j[f"{pre}/integral"] = 0.0
        j["ap/alt/ref-valid"] = 0.0
        j["ap/roll-cmd-rad"] = 0.0
        j["ap/pitch-cmd-rad"] = self.autopilot.trim.pitch_rad
        j["ap/frame"] = 0.0
        # the sample the first tick uses: the state ZagiFDM built after the last run()
        (pn, pe), vel, (p, q, r) = s.north_east_m, s.vel_ned_mps, s.body_rates_rps
        for name, value in (
            ("north-m", pn),
            ("east-m", pe),
            ("down-m", -s.altitude_m),
            ("altitude-m", s.altitude_m),
            ("vn-mps", float(vel[0])),
            ("ve-mps", float(vel[1])),
            ("course-rad", s.course_rad),
            ("phi-rad", s.roll_rad),
            ("theta-rad", s.pitch_rad),
            ("psi-rad", j["attitude/psi-rad"]),
            ("p-rps", p),
            ("q-rps", q),
            ("r-rps", r),
        ):
            j[f"ap/s/{name}"] = value
        j["ap/sampling"] = 1.0
        j["ap/engaged"] = 1.0

    def disengage(self) -> None:
        """Hand the surfaces and throttle back to the Python control inputs (fdm.controls); the XML
        autopilot's channels stop (tick flags cleared), ``engage()`` restarts it from the state then."""
        j = self._j
        j["ap/engaged"] = 0.0
        j["ap/sampling"] = 0.0
        for name in ("ap/tick", "ap/tick-course", "ap/tick-orbit", "ap/tick-wp", "ap/tick-lm"):
            j[name] = 0.0

    @property
    def engaged(self) -> bool:
        return self._j["ap/engaged"] != 0.0

    # -- modes ---------------------------------------------------------------------------------
    @property
    def mode(self) -> str:
        return MODE_NAMES[int(self._j["ap/mode"])]

    def _setpoints(self, altitude_m, airspeed_mps) -> None:
        if altitude_m is not None:
            self._j["ap/altitude-setpoint-m"] = float(altitude_m)
        if airspeed_mps is not None:
            self._j["ap/airspeed-setpoint-mps"] = float(airspeed_mps)

    def _switch(self, mode: int, reason: str) -> None:
        old = int(self._j["ap/mode"])
        self._j["ap/mode"] = float(mode)
        if old != mode:
            self._events.append((self.fdm.t_s, f"mode {MODE_NAMES[old]} -> {MODE_NAMES[mode]}: {reason}"))

    def set_course_hold(self, course_rad: float, altitude_m: float | None = None, airspeed_mps: float | None = None) -> None:
        """Mode 0: hold a course over ground (rad), altitude (m above home), airspeed (m/s)."""
        self._j["ap/course-setpoint-rad"] = float(course_rad)
        self._setpoints(altitude_m, airspeed_mps)
        self._switch(MODE_COURSE, "course hold")

    def set_orbit(
        self,
        center_ne_m: Sequence[float],
        radius_m: float,
        direction: int = 1,
        altitude_m: float | None = None,
        airspeed_mps: float | None = None,
        *,
        k_orbit: float = 2.0,
        roll_ff: bool = True,
        reason: str = "orbit",
    ) -> None:
        """Mode 1: Orbit(center_ne_m, radius_m, direction, altitude_m, airspeed_mps, k_orbit=, roll_ff=)."""
        o = Orbit(
            center_ne_m,
            radius_m,
            direction,
            60.0 if altitude_m is None else altitude_m,
            DEFAULT_AIRSPEED_MPS if airspeed_mps is None else airspeed_mps,
            k_orbit=k_orbit,
            roll_ff=roll_ff,
        )
        j = self._j
        j["ap/orbit-center-north-m"], j["ap/orbit-center-east-m"] = o._cn, o._ce
        j["ap/orbit-radius-m"], j["ap/orbit-direction"] = o.radius_m, float(o.direction)
        j["ap/orbit-k"], j["ap/orbit-roll-ff"] = o.k_orbit, float(o.roll_ff)
        self._setpoints(altitude_m, airspeed_mps)
        self._switch(MODE_ORBIT, reason)

    def set_orbit_center(self, center_ne_m: Sequence[float]) -> None:
        """Move the orbit centre (north, east m) while flying (Orbit.center_ne_m = ...)."""
        o = Orbit(center_ne_m, 1.0)  # the same validation and float conversion
        self._j["ap/orbit-center-north-m"], self._j["ap/orbit-center-east-m"] = o._cn, o._ce

    @property
    def orbit_center_ne_m(self) -> np.ndarray:
        return np.array([self._j["ap/orbit-center-north-m"], self._j["ap/orbit-center-east-m"]])

    @property
    def orbit_direction(self) -> int:
        return int(self._j["ap/orbit-direction"])

    def reverse_orbit(self) -> int:
        """Fly the orbit the other way from now on; the new direction (+1 clockwise, -1 counter-clockwise)."""
        d = -self.orbit_direction
        self._j["ap/orbit-direction"] = float(d)
        self._events.append((self.fdm.t_s, f"orbit direction reversed: {'cw' if d < 0 else 'ccw'} -> {'cw' if d > 0 else 'ccw'}"))
        return d

    def set_waypoints(
        self,
        waypoints_ne_m,
        altitude_m: float | None = None,
        airspeed_mps: float | None = None,
        *,
        loop: bool = False,
        chi_inf_deg: float = 60.0,
        k_path: float = 0.04,
        target: int = 1,
        reason: str = "waypoints",
    ) -> None:
        """Mode 2: Waypoints(waypoints_ne_m, ..., loop=, chi_inf_deg=, k_path=), from leg target-1 -> target."""
        w = Waypoints(waypoints_ne_m, 60.0, loop=loop, chi_inf_deg=chi_inf_deg, k_path=k_path)
        self._load_waypoints(w, target, False)
        self._setpoints(altitude_m, airspeed_mps)
        self._switch(MODE_WAYPOINTS, reason)

    def _load_waypoints(self, w: Waypoints, target: int, done: bool) -> None:
        n = len(w.waypoints_ne_m)
        if n > MAX_WAYPOINTS:
            raise UavlocInputError(f"the XML autopilot holds at most {MAX_WAYPOINTS} waypoints, got {n}")
        j = self._j
        for i, (north, east) in enumerate(w.waypoints_ne_m):
            j[f"ap/wp/north-m[{i}]"], j[f"ap/wp/east-m[{i}]"] = float(north), float(east)
        j["ap/wp/count"], j["ap/wp/loop"] = float(n), float(w.loop)
        j["ap/wp/chi-inf-rad"], j["ap/wp/k-path"] = w.chi_inf_rad, w.k_path
        j["ap/wp/target"], j["ap/wp/done"] = float(target), float(done)

    def set_lawnmower(
        self,
        center_ne_m: Sequence[float],
        length_m: float,
        width_m: float,
        line_spacing_m: float,
        altitude_m: float | None = None,
        *,
        line_course_deg: float = 0.0,
        airspeed_mps: float | None = None,
        run_out_m: float = 80.0,
        repeat: bool = True,
        chi_inf_deg: float = 60.0,
        k_path: float = 0.04,
        reason: str = "search",
    ) -> None:
        """Mode 3: Lawnmower(center_ne_m, length_m, width_m, line_spacing_m, ...), from its first line."""
        lm = Lawnmower(
            center_ne_m,
            length_m,
            width_m,
            line_spacing_m,
            60.0,
            line_course_deg=line_course_deg,
            run_out_m=run_out_m,
            repeat=repeat,
            chi_inf_deg=chi_inf_deg,
            k_path=k_path,
        )
        self._load_lawnmower(lm)
        self._setpoints(altitude_m, airspeed_mps)
        self._switch(MODE_LAWNMOWER, reason)

    def _load_lawnmower(self, lm: Lawnmower) -> None:
        j = self._j
        j["ap/lm/center-north-m"], j["ap/lm/center-east-m"] = float(lm.center_ne_m[0]), float(lm.center_ne_m[1])
        j["ap/lm/length-m"], j["ap/lm/width-m"], j["ap/lm/spacing-m"] = lm.length_m, lm.width_m, lm.line_spacing_m
        j["ap/lm/course-rad"], j["ap/lm/run-out-m"], j["ap/lm/repeat"] = lm.line_course_rad, lm.run_out_m, float(lm.repeat)
        j["ap/lm/chi-inf-rad"], j["ap/lm/k-path"] = lm.chi_inf_rad, lm.k_path
        j["ap/lm/line"], j["ap/lm/sweep"], j["ap/lm/done"] = float(lm.line), float(lm.sweep), float(lm.done)

    def set_guidance(self, guidance, reason: str | None = None) -> None:
        """Fly what a Python Orbit, Waypoints or Lawnmower object describes (its parameters, setpoints
        and progress: waypoint target, search line); the object itself is not used afterwards."""
        if isinstance(guidance, Orbit):
            self.set_orbit(
                guidance.center_ne_m,
                guidance.radius_m,
                guidance.direction,
                guidance.altitude_m,
                guidance.airspeed_mps,
                k_orbit=guidance.k_orbit,
                roll_ff=guidance.roll_ff,
                reason=reason or "orbit",
            )
        elif isinstance(guidance, Waypoints):
            self._load_waypoints(guidance, guidance.target, guidance.done)
            self._setpoints(guidance.altitude_m, guidance.airspeed_mps)
            self._switch(MODE_WAYPOINTS, reason or "waypoints")
        elif isinstance(guidance, Lawnmower):
            self._load_lawnmower(guidance)
            self._setpoints(guidance.altitude_m, guidance.airspeed_mps)
            self._switch(MODE_LAWNMOWER, reason or "search")
        else:
            raise UavlocInputError(f"the XML autopilot flies Orbit, Waypoints or Lawnmower guidance, got {type(guidance).__name__}")
        self._seen = self._counters()

    # -- read-outs -----------------------------------------------------------------------------
    roll_cmd_rad = _Output("ap/roll-cmd-rad", "the roll command, rad")
    pitch_cmd_rad = _Output("ap/pitch-cmd-rad", "the pitch command, rad")
    altitude_ref_m = _Output("ap/altitude-ref-m", "the rate-limited altitude reference, m above home")
    course_cmd_rad = _Output("ap/course-cmd-rad", "the course command of the guidance, rad")

    @property
    def controls(self) -> ControlInputs:
        """The XML autopilot's held commands (rad, rad, 0..1), as Python's Autopilot would return them."""
        j = self._j
        return ControlInputs(j["ap/elevator-cmd-rad"], j["ap/aileron-cmd-rad"], j["ap/throttle-cmd-norm"])

    waypoint_target = _Output("ap/wp/target", "index of the waypoint the current leg ends at", int)
    waypoints_done = _Output("ap/wp/done", "the route's last waypoint passed (no loop)", _flag)
    lawnmower_line = _Output("ap/lm/line", "index into the search pattern's sweep order", int)
    lawnmower_sweep = _Output("ap/lm/sweep", "completed passes over the search area", int)
    lawnmower_done = _Output("ap/lm/done", "the search pattern's last line flown (no repeat)", _flag)

    def _counters(self) -> tuple[float, float, float, float]:
        return (
            self._wp_passed.get_double_value(),
            self._wp_done.get_double_value(),
            self._lm_line.get_double_value(),
            self._lm_done.get_double_value(),
        )

    def _check_counters(self) -> None:
        c = self._counters()
        if c != self._seen:
            # the tick that changed them ran in the step just taken, on the state before it
            t = (self.fdm.steps - 1) * self.dt_s
            if c[0] != self._seen[0]:
                idx = int(self._wp_last.get_double_value())
                self.waypoints_passed.append((t, idx))
                self._events.append((t, f"waypoint {idx} passed"))
            if c[1] and not self._seen[1]:
                self._events.append((t, "waypoints complete"))
            if c[2] != self._seen[2]:
                self._events.append((t, f"search line {int(c[2])}"))
            if c[3] and not self._seen[3]:
                self._events.append((t, "search complete"))
            self._seen = c

    def poll_events(self) -> list[tuple[float, str]]:
        """(t_s, text) events since the previous call: mode changes, waypoints passed, search lines begun."""
        events, self._events = self._events, []
        return events


__all__ = ["JSBSimAutopilotAircraft", "autopilot_parameters", "MODE_COURSE", "MODE_ORBIT", "MODE_WAYPOINTS", "MODE_LAWNMOWER"]
