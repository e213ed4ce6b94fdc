"""Fly the FDM under autopilot and guidance for a while and record the history (tests, benchmarks).

The closed-loop simulation owns its own clock and calls ``fdm.step`` /
``autopilot.update`` directly; this helper is the minimal version of that loop:
guidance and autopilot run at the autopilot rate, the FDM at its own rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.autopilot import Autopilot
from sim.fdm import AircraftState, ZagiFDM
from sim.guidance import Guidance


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
