"""The vehicle role: an aircraft flown by its autopilot, advanced one FDM step at a time.

:class:`AutopilotedAircraft` is JSBSim's Zagi (:mod:`sim.vehicle.fdm`) under the
Kestrel-style autopilot (:mod:`sim.vehicle.autopilot`); :class:`StaticVehicle` is
the template (a vehicle that holds one state, for tests of the other parts).
"""

from __future__ import annotations

from typing import Callable, Protocol, runtime_checkable

import numpy as np

from localization.geometry import R_body_from_vehicle


@runtime_checkable
class Vehicle(Protocol):
    """``state`` is the true state now (``t_s, pos_ned_m, vel_ned_mps, euler_rad, omega_body_rps,
    accel_body_mps2, airspeed_mps, course_rad, wind_ned_mps, altitude_m``); ``step(guidance)``
    advances by ``dt_s``, asking ``guidance(state)`` for a command whenever its autopilot ticks."""

    dt_s: float

    @property
    def state(self): ...

    def step(self, guidance: Callable): ...

    def close(self) -> None: ...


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
