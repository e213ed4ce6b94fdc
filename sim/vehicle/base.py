"""The vehicle role (:class:`sim.roles.Vehicle`): an aircraft flown by its autopilot, advanced one FDM step at a time.

:class:`AutopilotedAircraft` is JSBSim's Zagi (:mod:`sim.vehicle.fdm`) under the
Kestrel-style autopilot (:mod:`sim.vehicle.autopilot`); :class:`StaticVehicle` is
the template (a vehicle that holds one state, for tests of the other parts).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from localization.geometry import R_body_from_vehicle


def R_ned_from_body(state) -> np.ndarray:
    """(3, 3) body -> NED rotation of a state's Euler angles."""
    e = state.euler_rad
    return R_body_from_vehicle(e[0], e[1], e[2])[0].T


class AutopilotedAircraft:
    """The FDM and its autopilot: the autopilot ticks every ``autopilot_every`` FDM steps, first."""

    def __init__(self, fdm, autopilot, autopilot_every: int):
        self.fdm = fdm
        self.autopilot = autopilot
        self.autopilot_every = int(autopilot_every)
        self.dt_s = float(fdm.dt_s)
        self._state = fdm.state
        self._controls = None
        self._k = 0

    @property
    def state(self):
        return self._state

    def step(self, guidance: Callable):
        if self._k % self.autopilot_every == 0:
            self._controls = self.autopilot.compute(guidance(self._state), self._state)
        self._k += 1
        self._state = self.fdm.step(self._controls)
        return self._state

    def close(self) -> None:
        close = getattr(self.fdm, "close", None)
        if close is not None:
            close()


class StaticVehicle:
    """Template vehicle: holds ``state`` (its clock advances); ignores guidance."""

    def __init__(self, state, dt_s: float = 0.01):
        self._state = state
        self.dt_s = float(dt_s)

    @property
    def state(self):
        return self._state

    def step(self, guidance: Callable):
        import dataclasses

        self._state = dataclasses.replace(self._state, t_s=float(self._state.t_s) + self.dt_s)
        return self._state

    def close(self) -> None:
        pass


class XmlAutopilotedAircraft:
    """The Zagi under the autopilot and guidance inside JSBSim (``aircraft.autopilot: jsbsim``).

    ``aircraft``: a :class:`sim.vehicle.jsbsim_autopilot.JSBSimAutopilotAircraft` (engaged).
    ``guidance_source(state)``: the Python guidance object to follow at an autopilot tick (an
    :class:`~sim.vehicle.guidance.Orbit`, :class:`~sim.vehicle.guidance.Lawnmower` or
    :class:`~sim.vehicle.guidance.Waypoints`; :meth:`sim.ground.mission.Mission.active_guidance`).
    At each tick (every ``autopilot_every`` steps, the first included, as
    :class:`AutopilotedAircraft`) the object's parameters are written to JSBSim's ``ap/``
    properties when they changed since the last tick (an orbit's centre, direction; a new mode);
    the XML computes the command in the same run() with the same timing and arithmetic as the
    Python autopilot (docs/aircraft.md). Between ticks a step is JSBSim's run() alone: the state's
    properties are read only when something looks at the state (:meth:`ZagiFDM.run_step`).

    The XML owns the progress of a search pattern or a route while it is flown (the Python object
    is not commanded); when the mission leaves that mode, the progress is copied back into the object.
    """

    def __init__(self, aircraft, autopilot_every: int, guidance_source: Callable, guidance_token: Callable[[], object] | None = None):
        self.aircraft = aircraft
        # guidance_token(): a value that changes whenever the guidance may have (None: ask at every tick);
        # between changes a tick costs one call and a compare (Mission.guidance_token)
        self._token_of = guidance_token
        self._token: object = object()
        self.fdm = aircraft.fdm
        self.autopilot_every = int(autopilot_every)
        self.dt_s = float(self.fdm.dt_s)
        self._source = guidance_source
        self._state = self.fdm.state
        self._k = 0
        self._guidance = None  # the object mirrored now
        self._key: tuple | None = None

    @property
    def state(self):
        return self._state

    def step(self, guidance: Callable | None = None):
        """One FDM step; ``guidance`` (the Python command function) is not used: the guidance source is."""
        if self._k % self.autopilot_every == 0:
            token = None if self._token_of is None else self._token_of()
            if token is None or token != self._token:
                self._mirror(self._source(self._state))
                self._token = token if token is not None else object()
        self._k += 1
        self._state = self.fdm.run_step()
        return self._state

    def _mirror(self, g) -> None:
        from sim.config.errors import UavlocInputError
        from sim.vehicle.guidance import Lawnmower, Orbit, Waypoints

        if type(g) is Orbit:
            key = (id(g), g._cn, g._ce, g.radius_m, g.direction, g.altitude_m, g.airspeed_mps, g.k_orbit, g.roll_ff)
        elif type(g) in (Lawnmower, Waypoints):
            key = (id(g),)  # its progress is the XML's from here on
        else:
            raise UavlocInputError(
                f"aircraft.autopilot: jsbsim flies Orbit, Lawnmower and Waypoints guidance, not "
                f"{type(g).__name__}; set aircraft.autopilot: python for it"
            )
        if key == self._key:
            return
        if g is not self._guidance:
            self._hand_back()
        self.aircraft.set_guidance(g)
        self._guidance, self._key = g, key

    def _hand_back(self) -> None:
        """The progress the XML made on the pattern or route being left, into its Python object."""
        from sim.vehicle.guidance import Lawnmower, Waypoints

        g, a = self._guidance, self.aircraft
        if type(g) is Lawnmower:
            g.line, g.sweep, g.done = a.lawnmower_line, a.lawnmower_sweep, a.lawnmower_done
        elif type(g) is Waypoints:
            g.target, g.done = a.waypoint_target, a.waypoints_done

    def close(self) -> None:
        self.fdm.close() if hasattr(self.fdm, "close") else None
