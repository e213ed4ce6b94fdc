"""Fly the FDM under autopilot and guidance for a while and record the history (tests, benchmarks).

The closed-loop simulation owns its own clock and calls ``fdm.step`` /
``autopilot.update`` directly; this helper is the minimal version of that loop:
guidance and autopilot run at the autopilot rate, the FDM at its own rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.vehicle.autopilot import Autopilot
from sim.vehicle.fdm import AircraftState, ZagiFDM
from sim.vehicle.guidance import Guidance


@dataclass(frozen=True)
class FlightHistory:
    """Arrays sampled every ``record_every`` FDM steps (N samples, the initial state first).

    t_s (N,); pos_ned_m, vel_ned_mps, euler_rad, omega_body_rps, wind_ned_mps (N, 3);
    airspeed_mps, alpha_rad, beta_rad, course_rad, altitude_m (N,);
    controls (N, 3) elevator_rad, aileron_rad, throttle applied during the step that ends at t;
    cmd_course_rad, cmd_altitude_m, cmd_airspeed_mps, roll_cmd_rad (N,) the autopilot's inputs.
    """

    t_s: np.ndarray
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    euler_rad: np.ndarray
    omega_body_rps: np.ndarray
    wind_ned_mps: np.ndarray
    airspeed_mps: np.ndarray
    alpha_rad: np.ndarray
    beta_rad: np.ndarray
    course_rad: np.ndarray
    altitude_m: np.ndarray
    controls: np.ndarray
    cmd_course_rad: np.ndarray
    cmd_altitude_m: np.ndarray
    cmd_airspeed_mps: np.ndarray
    roll_cmd_rad: np.ndarray

    def after(self, t_s: float) -> np.ndarray:
        """Boolean mask of samples at or after t_s."""
        return self.t_s >= t_s


def fly(
    fdm: ZagiFDM,
    autopilot: Autopilot,
    guidance: Guidance,
    duration_s: float,
    *,
    record_every: int = 1,
) -> FlightHistory:
    """Run guidance + autopilot + FDM for duration_s (rounded down to whole FDM steps)."""
    n_steps = int(round(duration_s * fdm.rate_hz))
    n_rec = n_steps // record_every + 1
    t = np.empty(n_rec)
    vec = {k: np.empty((n_rec, 3)) for k in ("pos", "vel", "euler", "omega", "wind", "controls")}
    sca = {k: np.empty(n_rec) for k in ("va", "alpha", "beta", "course", "alt", "cc", "ca", "cv", "phic")}
    state: AircraftState = fdm.state
    cmd = guidance.command(state)
    controls = fdm.controls

    def record(i: int) -> None:
        t[i] = state.t_s
        vec["pos"][i], vec["vel"][i], vec["euler"][i] = state.pos_ned_m, state.vel_ned_mps, state.euler_rad
        vec["omega"][i], vec["wind"][i] = state.omega_body_rps, state.wind_ned_mps
        vec["controls"][i] = (controls.elevator_rad, controls.aileron_rad, controls.throttle)
        sca["va"][i], sca["alpha"][i], sca["beta"][i] = state.airspeed_mps, state.alpha_rad, state.beta_rad
        sca["course"][i], sca["alt"][i] = state.course_rad, state.altitude_m
        sca["cc"][i], sca["ca"][i], sca["cv"][i] = cmd.course_rad, cmd.altitude_m, cmd.airspeed_mps
        sca["phic"][i] = autopilot.roll_cmd_rad

    record(0)
    decimation = autopilot.decimation
    for k in range(n_steps):
        if k % decimation == 0:
            cmd = guidance.command(state)
            controls = autopilot.compute(cmd, state)
        state = fdm.step(controls)
        if (k + 1) % record_every == 0:
            record((k + 1) // record_every)
    return FlightHistory(
        t_s=t,
        pos_ned_m=vec["pos"],
        vel_ned_mps=vec["vel"],
        euler_rad=vec["euler"],
        omega_body_rps=vec["omega"],
        wind_ned_mps=vec["wind"],
        airspeed_mps=sca["va"],
        alpha_rad=sca["alpha"],
        beta_rad=sca["beta"],
        course_rad=sca["course"],
        altitude_m=sca["alt"],
        controls=vec["controls"],
        cmd_course_rad=sca["cc"],
        cmd_altitude_m=sca["ca"],
        cmd_airspeed_mps=sca["cv"],
        roll_cmd_rad=sca["phic"],
    )


# --- the aircraft acceptance flights (tests and `uavloc flight-check` fly the same ones) ----------

HOME = (40.2338, -111.6585, 0.0)  # BYU's field at sea-level height (JSBSim turbulence uses height above MSL)
SQUARE_ROUTE_NE_M = np.array([[0.0, 0.0], [300.0, 0.0], [300.0, 300.0], [0.0, 300.0]])


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def fly_orbit(wind=None, seconds: float = 180.0, direction: int = 1, seed: int = 0, home=HOME):
    """The thesis orbit (50 m about the origin, 60 m, 13 m/s) from a start on the circle: (history, orbit)."""
    from sim.vehicle.guidance import Orbit

    fdm = ZagiFDM(*home, pos_ne_m=(0.0, -50.0 * direction), altitude_m=60.0, heading_deg=0.0, wind=wind, seed=seed)
    ap = Autopilot(fdm.trim, fdm_rate_hz=fdm.rate_hz)
    orbit = Orbit((0.0, 0.0), 50.0, direction, 60.0, 13.0)
    return fly(fdm, ap, orbit, seconds), orbit


def orbit_errors(h: FlightHistory, settle_s: float = 60.0) -> dict[str, float]:
    """RMS radius, altitude and airspeed errors of a ``fly_orbit`` history after ``settle_s``."""
    m = h.after(settle_s)
    return {
        "radius_m": rms(np.hypot(h.pos_ned_m[m, 0], h.pos_ned_m[m, 1]) - 50.0),
        "altitude_m": rms(h.altitude_m[m] - 60.0),
        "airspeed_mps": rms(h.airspeed_mps[m] - 13.0),
    }


def throttle_for_climb(rate_mps: float, airspeed_mps: float = 13.0, home=HOME) -> float:
    """Trim throttle for a steady climb at ``rate_mps`` (1.5 when more than full throttle is needed)."""
    from sim.config.errors import UavlocInputError

    try:
        fdm = ZagiFDM(*home, altitude_m=60.0, airspeed_mps=airspeed_mps, flight_path_deg=math.degrees(math.asin(rate_mps / airspeed_mps)))
    except UavlocInputError:
        return 1.5
    return fdm.trim.controls.throttle


def best_climb_mps(airspeed_mps: float = 13.0, home=HOME) -> float:
    """Steady climb rate at full throttle (m/s), to 0.02 m/s."""
    from scipy.optimize import brentq

    return float(brentq(lambda r: throttle_for_climb(r, airspeed_mps, home) - 1.0, 0.5, 8.0, xtol=0.02))


def fly_square_route(seconds: float = 220.0):
    """Two laps of the 300 m square from an off-route start: (history, route)."""
    from sim.vehicle.guidance import Waypoints

    fdm = ZagiFDM(*HOME, pos_ne_m=(-100.0, 30.0), altitude_m=60.0)
    ap = Autopilot(fdm.trim, fdm_rate_hz=fdm.rate_hz)
    route = Waypoints(SQUARE_ROUTE_NE_M, 60.0, loop=True)
    return fly(fdm, ap, route, seconds), route


def waypoint_misses_m(h: FlightHistory, settle_s: float = 30.0) -> np.ndarray:
    """(4,) closest approach to each square-route waypoint after ``settle_s``."""
    m = h.after(settle_s)
    return np.array([np.linalg.norm(h.pos_ned_m[m, :2] - w, axis=1).min() for w in SQUARE_ROUTE_NE_M])


def flight_check() -> list[tuple[str, float, str]]:
    """The aircraft's acceptance figures as (figure, value, unit) rows."""
    from sim.vehicle.wind import SteadyWind, Turbulence, WindConfig

    rows: list[tuple[str, float, str]] = []
    for label, home in (("sea level", HOME), ("1387 m", HOME[:2] + (1387.0,))):
        t = ZagiFDM(*home, altitude_m=60.0, airspeed_mps=13.0).trim
        rows += [
            (f"trim 13 m/s, {label}: throttle", 100 * t.controls.throttle, "%"),
            (f"trim 13 m/s, {label}: alpha", math.degrees(t.alpha_rad), "deg"),
            (f"trim 13 m/s, {label}: elevator", math.degrees(t.controls.elevator_rad), "deg"),
            (f"best climb at 13 m/s, full throttle, {label}", best_climb_mps(13.0, home), "m/s"),
        ]
    flights = (
        ("calm orbit", None, 180.0, 0),
        ("orbit in 2.24 m/s wind", WindConfig(steady=SteadyWind(speed_mps=2.24, from_deg=270.0)), 200.0, 0),
        ("orbit in moderate turbulence", WindConfig(turbulence=Turbulence.preset("moderate")), 240.0, 7),
    )
    for label, wind, seconds, seed in flights:
        e = orbit_errors(fly_orbit(wind, seconds=seconds, seed=seed)[0])
        rows += [
            (f"{label}: RMS radius error", e["radius_m"], "m"),
            (f"{label}: RMS altitude error", e["altitude_m"], "m"),
            (f"{label}: RMS airspeed error", e["airspeed_mps"], "m/s"),
        ]
    miss = waypoint_misses_m(fly_square_route()[0])
    rows += [
        ("square route: closest approach, best waypoint", float(miss.min()), "m"),
        ("square route: closest approach, worst waypoint", float(miss.max()), "m"),
    ]
    return rows
