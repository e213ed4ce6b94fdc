"""Autopilot: rate checks, sampling, anti-windup, and closed-loop step responses of each loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config.errors import UavlocInputError
from sim.vehicle.autopilot import _PI, Autopilot, AutopilotCommands, AutopilotGains
from sim.vehicle.fdm import ZagiFDM
from sim.vehicle.flight import fly

HOME = (40.2338, -111.6585, 0.0)


class Hold:
    """Constant commands (optionally switching to `after` at t_switch_s)."""

    def __init__(self, cmd: AutopilotCommands, after: AutopilotCommands | None = None, t_switch_s: float = 0.0):
        self.cmd, self.after, self.t_switch_s = cmd, after, t_switch_s

    def command(self, state):
        return self.after if self.after is not None and state.t_s >= self.t_switch_s else self.cmd


def _setup(**kwargs):
    fdm = ZagiFDM(*HOME, altitude_m=60.0, **kwargs)
    return fdm, Autopilot(fdm.trim, fdm_rate_hz=fdm.rate_hz)


def test_rate_must_divide_the_fdm_rate():
    fdm = ZagiFDM(*HOME)
    with pytest.raises(UavlocInputError, match="does not divide the FDM rate 100 Hz"):
        Autopilot(fdm.trim, rate_hz=30, fdm_rate_hz=100)
    assert Autopilot(fdm.trim, rate_hz=25, fdm_rate_hz=100).decimation == 4
    with pytest.raises(UavlocInputError):
        AutopilotGains(kp_roll=float("nan"))


def test_update_samples_at_the_autopilot_rate():
    fdm, ap = _setup()
    assert ap.decimation == 2
    cmd = AutopilotCommands(math.radians(90), 70.0, 14.0)
    recomputed = []
    for _ in range(10):
        before = ap.controls
        c = ap.update(cmd, fdm.state)
        recomputed.append(c is not before)
        fdm.step(c)
    assert recomputed == [True, False] * 5


def test_pi_anti_windup_leaves_saturation_as_soon_as_the_error_reverses():
    loop = _PI(kp=1.0, ki=1.0, lo=-1.0, hi=1.0, dt=0.1)
    for _ in range(200):
        assert loop(5.0) == 1.0
    assert loop.integral == pytest.approx(0.0)  # nothing integrated while saturated
    assert loop(-0.5) == pytest.approx(-0.5)  # out of saturation on the first reversed sample
    # unsaturated, it integrates normally: 10 samples of 0.2 -> integral 0.2
    loop = _PI(kp=0.0, ki=1.0, lo=-1.0, hi=1.0, dt=0.1)
    for _ in range(10):
        loop(0.2)
    assert loop.integral == pytest.approx(0.2)


def test_course_step_banks_to_the_limit_and_settles():
    fdm, ap = _setup()
    g = ap.gains
    h = fly(fdm, ap, Hold(AutopilotCommands(math.radians(120), 60.0, 13.0)), 40.0)
    roll = h.euler_rad[:, 0]
    assert roll.max() == pytest.approx(g.roll_limit_rad, abs=math.radians(4))  # turns right at the limit
    err = np.degrees(np.angle(np.exp(1j * (h.course_rad - math.radians(120)))))
    assert np.all(err < 8.0)  # overshoot below 8 deg
    late = h.after(25.0)
    assert np.abs(err[late]).max() < 0.5
    assert np.abs(h.altitude_m - 60.0).max() < 3.0
    assert np.abs(np.degrees(h.beta_rad)).max() < 12.0  # rolling at alpha ~ 8 deg makes sideslip


def test_altitude_step_follows_the_climb_rate_limit_without_overshoot():
    fdm, ap = _setup()
    g = ap.gains
    h = fly(fdm, ap, Hold(AutopilotCommands(0.0, 60.0, 13.0), AutopilotCommands(0.0, 90.0, 13.0), 2.0), 40.0)
    climb = np.gradient(h.altitude_m, h.t_s)
    mid = (h.t_s > 6.0) & (h.t_s < 15.0)
    assert np.mean(climb[mid]) == pytest.approx(g.climb_rate_mps, abs=0.2)
    assert h.altitude_m.max() < 91.5
    assert abs(h.altitude_m[-1] - 90.0) < 0.3
    assert np.abs(h.airspeed_mps - 13.0).max() < 1.5


def test_descent_and_airspeed_changes_hold_the_other_loops():
    fdm, ap = _setup()
    g = ap.gains
    h = fly(fdm, ap, Hold(AutopilotCommands(0.0, 60.0, 13.0), AutopilotCommands(0.0, 40.0, 16.0), 2.0), 40.0)
    sink = -np.gradient(h.altitude_m, h.t_s)
    # the simultaneous 3 m/s speed-up costs a transient 0.6 m/s extra sink, then the limit holds
    assert np.max(sink[h.after(3.0)]) < g.sink_rate_mps + 0.75
    assert np.mean(sink[(h.t_s > 7.0) & (h.t_s < 11.5)]) == pytest.approx(g.sink_rate_mps, abs=0.15)
    late = h.after(25.0)
    assert np.abs(h.altitude_m[late] - 40.0).max() < 0.5
    assert np.abs(h.airspeed_mps[late] - 16.0).max() < 0.3
    assert np.all((h.controls[:, 2] >= 0.0) & (h.controls[:, 2] <= 1.0))
    assert np.all(np.abs(h.controls[:, 0]) <= g.elevator_limit_rad + 1e-12)
    assert np.all(np.abs(h.controls[:, 1]) <= g.aileron_limit_rad + 1e-12)


def test_crabs_into_a_crosswind_on_a_straight_leg():
    """Course over ground is held; heading is turned into the wind by asin(w_perp / Va)."""
    from sim.vehicle.guidance import StraightLine
    from sim.vehicle.wind import SteadyWind, WindConfig

    fdm, ap = _setup(wind=WindConfig(steady=SteadyWind(speed_mps=2.24, from_deg=270.0)))
    line = StraightLine((0.0, 0.0), 0.0, 60.0, 13.0)  # northbound, wind from the west
    h = fly(fdm, ap, line, 60.0)
    late = h.after(30.0)
    crab = np.degrees(np.angle(np.exp(1j * (h.euler_rad[late, 2] - h.course_rad[late]))))
    expected = -math.degrees(math.asin(2.24 / 13.0))  # nose left, into the westerly
    assert np.abs(crab - expected).max() < 1.5
    assert np.abs(np.degrees(h.course_rad[late])).max() < 0.5
    assert np.abs(h.pos_ned_m[late, 1]).max() < 1.0  # on the line
