"""Envelope monitor: synthetic states, then real JSBSim flights (into a hill, blown off an orbit, a normal orbit)."""

import math
import time

import numpy as np
import pytest

from sim.vehicle.envelope import EnvelopeLimits, EnvelopeMonitor
from sim.vehicle.fdm import AircraftState


def state(t=0.0, n=0.0, e=0.0, alt=60.0, va=13.0, roll_deg=0.0, pitch_deg=0.0):
    z = np.zeros(3)
    return AircraftState(
        t_s=t,
        pos_ned_m=np.array([n, e, -alt]),
        vel_ned_mps=np.array([va, 0.0, 0.0]),
        euler_rad=np.radians([roll_deg, pitch_deg, 0.0]),
        omega_body_rps=z,
        accel_body_mps2=z,
        airspeed_mps=va,
        alpha_rad=0.0,
        beta_rad=0.0,
        course_rad=0.0,
        wind_ned_mps=z,
        altitude_m=alt,
    )


def test_nominal_state_passes_and_each_limit_is_named():
    lim = EnvelopeLimits(loss_of_control_s=0.0)
    assert EnvelopeMonitor(lim).check(0.0, state()) is None
    assert EnvelopeMonitor(lim).check(0.0, state(va=3.1)) == "loss_of_control: airspeed 3.1 m/s below 6.0"
    assert EnvelopeMonitor(lim).check(0.0, state(va=40.0)) == "loss_of_control: airspeed 40.0 m/s above 35.0"
    assert EnvelopeMonitor(lim).check(0.0, state(roll_deg=-80)) == "loss_of_control: bank -80 deg beyond +-75"
    assert EnvelopeMonitor(lim).check(0.0, state(pitch_deg=55)) == "loss_of_control: pitch 55 deg beyond +-50"
    assert EnvelopeMonitor(lim).check(0.0, state(alt=1.5)).startswith("ground_contact: 1.5 m above the terrain")
    assert EnvelopeMonitor(lim).check(0.0, state(alt=2.5)) is None
    left = EnvelopeMonitor(lim, bounds_ne_m=(-100, 100, -50, 50)).check(0.0, state(e=60))
    assert left.startswith("left_scene: at N 0 E 60 m, outside N [-100, 100] E [-50, 50]")
    nan = state()
    object.__setattr__(nan, "airspeed_mps", math.nan)
    assert EnvelopeMonitor(lim).check(0.0, nan) == "loss_of_control: non-finite state (the FDM diverged)"


def test_height_is_above_the_terrain_function():
    hill = lambda n, e: 50.0 if n > 100 else 0.0  # noqa: E731  a 50 m cliff north of n = 100
    mon = EnvelopeMonitor(height_above_terrain_fn=hill)
    assert mon.height_above_terrain_m(state(n=0, alt=30)) == pytest.approx(30.0)
    assert mon.check(0.0, state(n=0, alt=30)) is None
    assert mon.check(1.0, state(n=150, alt=30)).startswith("ground_contact: -20.0 m above the terrain at N 150")


def test_persistence_latching_and_reset():
    mon = EnvelopeMonitor(EnvelopeLimits(loss_of_control_s=0.5, orbit_radius_error_m=10, orbit_error_s=5))
    assert mon.check(0.0, state(va=5.0)) is None  # a short dip below the stall limit is tolerated
    assert mon.check(0.4, state(va=5.0)) is None
    assert mon.check(0.5, state(va=13.0)) is None  # recovered: clock reset
    assert mon.check(0.6, state(va=5.0)) is None
    assert mon.check(1.1, state(va=5.0)) == "loss_of_control: airspeed 5.0 m/s below 6.0"
    assert mon.check(2.0, state()) == "loss_of_control: airspeed 5.0 m/s below 6.0" and mon.t_s == 1.1  # latched
    orb = EnvelopeMonitor(EnvelopeLimits(orbit_radius_error_m=10, orbit_error_s=5))
    assert orb.check(0.0, state(), orbit_radius_error_m=12.0) is None
    assert orb.check(4.9, state(), orbit_radius_error_m=-15.0) is None
    assert orb.check(5.0, state(), orbit_radius_error_m=None) is None  # not orbiting: the clock stops
    assert orb.check(6.0, state(), orbit_radius_error_m=12.0) is None
    assert orb.check(11.0, state(), orbit_radius_error_m=12.0) == "orbit_not_held: radius error +12 m beyond +-10 m for 5 s"


def test_limits_are_checked():
    with pytest.raises(ValueError, match="max_airspeed_mps > min_airspeed_mps"):
        EnvelopeLimits(min_airspeed_mps=20, max_airspeed_mps=10)
    with pytest.raises(ValueError, match="finite"):
        EnvelopeLimits(orbit_error_s=math.nan)
    with pytest.raises(ValueError, match="bounds_ne_m"):
        EnvelopeMonitor(bounds_ne_m=(10, -10, 0, 5))


def test_default_limits_are_the_scenario_sections():
    """The runtime limits and the scenario's envelope section default alike (the schema holds them)."""
    from sim.config.scenario import EnvelopeSpec
    from sim.world import frozen_config

    assert frozen_config(EnvelopeLimits, EnvelopeSpec()) == EnvelopeLimits()
    spec = EnvelopeSpec(max_bank_deg=30.0, scene_margin_m=5.0)
    assert frozen_config(EnvelopeLimits, spec) == EnvelopeLimits(max_bank_deg=30.0, scene_margin_m=5.0)


# --- real flights -------------------------------------------------------------------------------


def _fly(fdm, guidance, monitor, seconds, orbit=None, settle_s=0.0):
    """Guidance + autopilot + FDM, checking the monitor every autopilot step: (reason, t, states)."""
    from sim.vehicle.autopilot import Autopilot

    ap = Autopilot(fdm.trim, fdm_rate_hz=fdm.rate_hz)
    st = fdm.state
    controls = fdm.controls
    for k in range(int(round(seconds * fdm.rate_hz))):
        if k % ap.decimation == 0:
            err = None
            if orbit is not None and st.t_s >= settle_s:
                err = math.hypot(st.pos_ned_m[0] - orbit[0][0], st.pos_ned_m[1] - orbit[0][1]) - orbit[1]
            reason = monitor.check(st.t_s, st, orbit_radius_error_m=err)
            if reason is not None:
                return reason, st.t_s, st
            controls = ap.compute(guidance.command(st), st)
        st = fdm.step(controls)
    return None, st.t_s, st


def test_flight_into_the_hills_is_ground_contact():
    from sim.scene.scene import load_scene
    from sim.vehicle.fdm import ZagiFDM
    from sim.vehicle.flight import HOME
    from sim.vehicle.guidance import Waypoints

    scene = load_scene("hilly")  # along N -84 the ground rises from 6 m at E 210 to 37 m at E -300
    t0 = time.perf_counter()
    start_ground = float(scene.height_m(-84.0, 200.0))
    assert start_ground < 10.0
    fdm = ZagiFDM(*HOME, pos_ne_m=(-84.0, 200.0), altitude_m=20.0, heading_deg=270.0)
    route = Waypoints(np.array([[-84.0, 200.0], [-84.0, -316.0], [-84.0, -390.0]]), 20.0, loop=False)
    mon = EnvelopeMonitor(EnvelopeLimits(), scene.height_m, scene.terrain.bounds_ne_m)
    reason, t, st = _fly(fdm, route, mon, 40.0)
    assert reason is not None and reason.startswith("ground_contact"), reason
    # independent check: at that moment the aircraft is within 2 m of (or under) the mesh surface
    ground = float(scene.height_m(st.pos_ned_m[0], st.pos_ned_m[1]))
    assert -st.pos_ned_m[2] - ground < 2.0 and ground > 16.0  # on the rising ground, not the valley floor
    assert abs(-st.pos_ned_m[2] - 20.0) < 5.0  # still holding about 20 m: it flew INTO the hill
    assert -330 < st.pos_ned_m[1] < 190 and 1.0 < t < 40.0
    assert time.perf_counter() - t0 < 10.0


def test_orbit_in_a_wind_stronger_than_the_airspeed_is_not_held():
    from sim.vehicle.fdm import ZagiFDM
    from sim.vehicle.flight import HOME
    from sim.vehicle.guidance import Orbit
    from sim.vehicle.wind import SteadyWind, WindConfig

    t0 = time.perf_counter()
    wind = WindConfig(steady=SteadyWind(speed_mps=18.0, from_deg=270.0))  # 18 m/s against 13 m/s airspeed
    fdm = ZagiFDM(*HOME, pos_ne_m=(0.0, -50.0), altitude_m=60.0, heading_deg=0.0, wind=wind)
    orbit = Orbit((0.0, 0.0), 50.0, 1, 60.0, 13.0)
    mon = EnvelopeMonitor(EnvelopeLimits(orbit_radius_error_m=25.0, orbit_error_s=15.0))
    reason, t, st = _fly(fdm, orbit, mon, 120.0, orbit=((0.0, 0.0), 50.0))
    assert reason is not None and reason.startswith("orbit_not_held"), reason
    assert math.hypot(*st.pos_ned_m[:2]) - 50.0 > 25.0  # blown downwind (east), outside the circle
    assert st.pos_ned_m[1] > 50.0
    assert time.perf_counter() - t0 < 10.0


def test_normal_thesis_orbit_never_triggers():
    from sim.vehicle.fdm import ZagiFDM
    from sim.vehicle.flight import HOME
    from sim.vehicle.guidance import Orbit
    from sim.vehicle.wind import SteadyWind, WindConfig

    t0 = time.perf_counter()
    wind = WindConfig(steady=SteadyWind(speed_mps=2.24, from_deg=270.0))  # the thesis's 5 mph
    fdm = ZagiFDM(*HOME, pos_ne_m=(0.0, -50.0), altitude_m=60.0, heading_deg=0.0, wind=wind)
    orbit = Orbit((0.0, 0.0), 50.0, 1, 60.0, 13.0)
    mon = EnvelopeMonitor(EnvelopeLimits(orbit_radius_error_m=10.0, orbit_error_s=2.0), bounds_ne_m=(-400, 400, -400, 400))
    reason, t, st = _fly(fdm, orbit, mon, 60.0, orbit=((0.0, 0.0), 50.0), settle_s=20.0)
    assert reason is None and t == pytest.approx(60.0, abs=0.02)
    assert abs(math.hypot(*st.pos_ned_m[:2]) - 50.0) < 10.0
    assert time.perf_counter() - t0 < 10.0
