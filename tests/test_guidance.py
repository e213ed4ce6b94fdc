"""Guidance: vector fields against their closed forms, and the closed-loop acceptance flights
(orbits in calm air, steady wind and turbulence; a square waypoint route; a lawnmower search)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config.errors import UavlocInputError
from sim.vehicle.autopilot import Autopilot, AutopilotCommands
from sim.vehicle.fdm import ZagiFDM
from sim.vehicle.flight import fly, fly_orbit, fly_square_route, rms, waypoint_misses_m
from sim.vehicle.guidance import (
    Guidance,
    Lawnmower,
    ModeEvent,
    ModeManager,
    Orbit,
    StraightLine,
    Waypoints,
    line_course_rad,
)
from sim.vehicle.wind import SteadyWind, Turbulence, WindConfig

HOME = (40.2338, -111.6585, 0.0)


def _wrap_deg(a):
    return np.degrees(np.angle(np.exp(1j * np.asarray(a))))


class _FakeState:
    """Just enough of AircraftState for the vector fields."""

    def __init__(self, n, e, course=0.0, yaw=0.0, vg=13.0, t_s=0.0):
        self.pos_ned_m = np.array([n, e, -60.0])
        self.course_rad, self.yaw_rad, self.groundspeed_mps, self.t_s = course, yaw, vg, t_s


_fly_orbit = fly_orbit  # the acceptance flights are shared with `uavloc flight-check`
_rms = rms


# --- vector fields ---------------------------------------------------------------------------


def test_straight_line_field_limits():
    origin = np.zeros(2)
    chi_inf = math.radians(60)
    on_line = 100.0 * np.array([math.cos(0.3), math.sin(0.3)])
    assert line_course_rad(*on_line, origin, 0.3, chi_inf, 0.05)[0] == pytest.approx(0.3)
    far_right, e = line_course_rad(0.0, 1e6, origin, 0.0, chi_inf, 0.05)
    assert e == pytest.approx(1e6) and far_right == pytest.approx(-chi_inf, abs=1e-4)
    far_left, e = line_course_rad(0.0, -1e6, origin, 0.0, chi_inf, 0.05)
    assert far_left == pytest.approx(chi_inf, abs=1e-4)
    # k e = 1 gives half of chi_inf
    assert line_course_rad(0.0, 20.0, origin, 0.0, chi_inf, 0.05)[0] == pytest.approx(-chi_inf / 2)


def test_orbit_field_is_tangent_on_the_circle_and_points_in_from_far_away():
    cw = Orbit((10.0, 20.0), 50.0, +1, 60.0, roll_ff=False)
    ccw = Orbit((10.0, 20.0), 50.0, -1, 60.0, roll_ff=False)
    on_north = _FakeState(60.0, 20.0)  # due north of the centre, on the circle
    assert math.degrees(cw.command(on_north).course_rad) == pytest.approx(90.0)  # clockwise: heading east
    assert math.degrees(ccw.command(on_north).course_rad) == pytest.approx(-90.0)
    far_north = _FakeState(1e7, 20.0)
    assert abs(_wrap_deg(cw.command(far_north).course_rad - math.pi)) < 0.01  # straight at the centre
    assert cw.command(on_north).roll_ff_rad == 0.0
    ff = Orbit((10.0, 20.0), 50.0, -1, 60.0).command(on_north).roll_ff_rad
    assert ff == pytest.approx(-math.atan(13.0**2 / (9.80665 * 50.0)))  # coordinated-turn bank, left
    cw.center_ne_m = (0.0, 0.0)
    cw.set_center([1.0, 2.0])
    np.testing.assert_allclose(cw.center_ne_m, [1.0, 2.0])
    with pytest.raises(UavlocInputError):
        Orbit((0, 0), 50.0, 0, 60.0)
    with pytest.raises(UavlocInputError):
        cw.center_ne_m = (1.0, float("nan"))


def test_guidance_objects_follow_the_protocol():
    for g in (
        StraightLine((0, 0), 0.0, 60.0),
        Waypoints([[0, 0], [100, 0]], 60.0),
        Orbit((0, 0), 50.0),
        Lawnmower((0, 0), 100.0, 100.0, 40.0, 60.0),
        ModeManager({"a": Orbit((0, 0), 50.0)}, "a"),
    ):
        assert isinstance(g, Guidance)
        assert isinstance(g.command(_FakeState(5.0, 5.0)), AutopilotCommands)


# --- acceptance flights ----------------------------------------------------------------------


def test_calm_orbit_60m_50m_13mps():
    h, orbit = _fly_orbit()
    m = h.after(60.0)
    radius_err = np.hypot(h.pos_ned_m[m, 0], h.pos_ned_m[m, 1]) - 50.0
    assert _rms(radius_err) < 2.0
    assert _rms(h.altitude_m[m] - 60.0) < 2.0
    assert _rms(h.airspeed_mps[m] - 13.0) < 0.5
    # steady coordinated turn: bank = atan(V^2 / (g R)), course rate V / R (clockwise: increasing)
    assert np.mean(h.euler_rad[m, 0]) == pytest.approx(math.atan(13.0**2 / (9.80665 * 50.0)), abs=math.radians(1.0))
    rate = np.gradient(np.unwrap(h.course_rad[m]), h.t_s[m])
    assert np.mean(rate) == pytest.approx(13.0 / 50.0, rel=0.02)


def test_counter_clockwise_orbit():
    h, _ = _fly_orbit(direction=-1, seconds=120.0)
    m = h.after(60.0)
    assert _rms(np.hypot(h.pos_ned_m[m, 0], h.pos_ned_m[m, 1]) - 50.0) < 2.0
    assert np.mean(np.gradient(np.unwrap(h.course_rad[m]), h.t_s[m])) == pytest.approx(-13.0 / 50.0, rel=0.02)


def test_orbit_in_steady_wind_holds_radius_and_crabs_on_crosswind_legs():
    w = 2.24  # 5 mph from the west
    h, _ = _fly_orbit(WindConfig(steady=SteadyWind(speed_mps=w, from_deg=270.0)), seconds=200.0)
    m = h.after(60.0)
    assert _rms(np.hypot(h.pos_ned_m[m, 0], h.pos_ned_m[m, 1]) - 50.0) < 4.0
    assert _rms(h.altitude_m[m] - 60.0) < 2.0

    chi, psi = h.course_rad[m], h.euler_rad[m, 2]
    phi, theta, alpha, va = h.euler_rad[m, 0], h.euler_rad[m, 1], h.alpha_rad[m], h.airspeed_mps[m]
    wind = h.wind_ned_mps[m]
    np.testing.assert_allclose(wind[:, :2], np.tile([0.0, w], (len(chi), 1)), atol=1e-9)
    w_right = -np.sin(chi) * wind[:, 0] + np.cos(chi) * wind[:, 1]  # crosswind component, + from the left
    crosswind = np.abs(w_right) > 0.99 * w  # the northbound and southbound legs
    assert crosswind.sum() > 500
    crab_expected = -np.arcsin(w_right / va)  # air velocity must cancel the crosswind: nose into the wind
    # In a banked turn at angle of attack the air velocity is not along the body x axis's
    # horizontal projection: it lies atan(sin(alpha) sin(phi) / (cos(theta) cos(alpha) + ...))
    # to the outside of the turn (beta = 0). Heading = air-velocity azimuth + that offset.
    offset = np.arctan2(
        np.sin(alpha) * np.sin(phi),
        np.cos(theta) * np.cos(alpha) + np.sin(theta) * np.sin(alpha) * np.cos(phi),
    )
    heading_minus_course = np.radians(_wrap_deg(psi - chi))
    err_deg = np.degrees(heading_minus_course - crab_expected - offset)[crosswind]
    assert np.abs(err_deg).max() < 1.5
    # the crab itself is large (~9.9 deg) and has opposite signs on the two legs
    north, south = crosswind & (np.cos(chi) > 0), crosswind & (np.cos(chi) < 0)
    assert np.degrees(np.mean(heading_minus_course[north] - offset[north])) == pytest.approx(-9.92, abs=0.5)
    assert np.degrees(np.mean(heading_minus_course[south] - offset[south])) == pytest.approx(9.92, abs=0.5)


@pytest.mark.parametrize("seed", [3, 7])
def test_orbit_in_moderate_turbulence_holds_and_nothing_diverges(seed):
    h, _ = _fly_orbit(WindConfig(turbulence=Turbulence.preset("moderate")), seconds=240.0, seed=seed)
    m = h.after(60.0)
    for name in ("pos_ned_m", "euler_rad", "omega_body_rps", "airspeed_mps", "controls"):
        assert np.all(np.isfinite(getattr(h, name)))
    assert _rms(np.hypot(h.pos_ned_m[m, 0], h.pos_ned_m[m, 1]) - 50.0) < 8.0
    assert np.abs(h.altitude_m[m] - 60.0).max() < 20.0
    assert np.abs(h.euler_rad[:, 0]).max() < math.radians(60.0)
    assert 8.0 < h.airspeed_mps.min() and h.airspeed_mps.max() < 20.0
    assert np.std(h.wind_ned_mps[m, 2]) > 0.5  # it really was turbulent


def test_orbit_centre_moved_in_flight():
    fdm = ZagiFDM(*HOME, pos_ne_m=(0.0, -50.0), altitude_m=60.0)
    ap = Autopilot(fdm.trim, fdm_rate_hz=fdm.rate_hz)
    orbit = Orbit((0.0, 0.0), 50.0, 1, 60.0)
    fly(fdm, ap, orbit, 30.0)
    orbit.center_ne_m = (80.0, 60.0)
    h = fly(fdm, ap, orbit, 120.0)
    m = h.after(90.0)
    assert _rms(np.hypot(h.pos_ned_m[m, 0] - 80.0, h.pos_ned_m[m, 1] - 60.0) - 50.0) < 2.0


def test_square_waypoint_route_passes_every_waypoint():
    h, route = fly_square_route(220.0)
    assert [i for _, i in route.passed] == [1, 2, 3, 0, 1, 2, 3, 0]
    # after acquiring the first leg from the off-route start (30 s)
    assert np.all(waypoint_misses_m(h, settle_s=30.0) < 5.0)


def test_waypoints_finish_and_mode_manager_logs_the_transition():
    fdm = ZagiFDM(*HOME, altitude_m=60.0)
    ap = Autopilot(fdm.trim, fdm_rate_hz=fdm.rate_hz)
    route = Waypoints([[0.0, 0.0], [200.0, 0.0], [200.0, 200.0]], 60.0)
    manager = ModeManager({"route": route, "orbit": Orbit((200.0, 200.0), 50.0)}, "route", on_done={"route": "orbit"})
    fly(fdm, ap, manager, 60.0)
    assert route.done and manager.mode == "orbit"
    (event,) = manager.pop_events()
    assert (event.from_mode, event.to_mode, event.reason) == ("route", "orbit", "route complete")
    t_last_wp = route.passed[-1][0]
    assert t_last_wp <= event.t_s <= t_last_wp + 0.05
    assert manager.pop_events() == []


def test_mode_manager_switching():
    search = Lawnmower((0, 0), 200.0, 100.0, 40.0, 60.0)
    manager = ModeManager({"search": search, "orbit": Orbit((0, 0), 50.0)}, "search")
    assert manager.switch("search", 1.0, "again") is None
    ev = manager.orbit_at((30.0, 40.0), 12.5, "target detected")
    assert ev == ModeEvent(12.5, "search", "orbit", "target detected")
    np.testing.assert_allclose(manager.modes["orbit"].center_ne_m, [30.0, 40.0])
    assert manager.guidance is manager.modes["orbit"]
    assert manager.switch("search", 20.0, "lost") == ModeEvent(20.0, "orbit", "search", "lost")
    assert [e.to_mode for e in manager.pop_events()] == ["orbit", "search"]
    with pytest.raises(UavlocInputError, match="unknown guidance mode"):
        manager.switch("land", 21.0, "?")
    with pytest.raises(UavlocInputError):
        manager.orbit_at((0, 0), 1.0, mode="search")


def test_lawnmower_geometry():
    lm = Lawnmower((100.0, -50.0), 300.0, 200.0, 40.0, 60.0, line_course_deg=30.0)
    assert lm.n_lines == 5  # ceil(200 / 40)
    np.testing.assert_allclose(np.diff(lm.cross_offsets_m), 40.0)
    np.testing.assert_allclose(lm.cross_offsets_m.mean(), 0.0)
    assert lm.n_lines * lm.line_spacing_m >= lm.width_m  # swaths cover the width
    lines = lm.lines_ne_m()
    np.testing.assert_allclose(np.linalg.norm(lines[:, 1] - lines[:, 0], axis=1), 300.0)
    d = lines[:, 1] - lines[:, 0]
    np.testing.assert_allclose(np.degrees(np.arctan2(d[:, 1], d[:, 0])), 30.0)
    corners = [[0, 0], [0, 120], [300, 120], [300, 0]]
    lc = Lawnmower.from_corners(corners, 50.0, 60.0)
    assert (lc.length_m, lc.width_m, lc.n_lines) == (300.0, 120.0, 3)
    np.testing.assert_allclose(lc.center_ne_m, [150.0, 60.0])
    with pytest.raises(UavlocInputError):
        Lawnmower.from_corners([[0, 0], [0, 100], [300, 130], [300, 0]], 50.0, 60.0)


def test_lawnmower_covers_its_area_at_the_stated_spacing():
    length, width, spacing = 300.0, 200.0, 40.0
    lm = Lawnmower((0.0, 0.0), length, width, spacing, 60.0, line_course_deg=0.0, repeat=False)
    first = lm.cross_offsets_m[0]
    fdm = ZagiFDM(*HOME, pos_ne_m=(-length / 2 - 120.0, first), altitude_m=60.0, heading_deg=0.0)
    ap = Autopilot(fdm.trim, fdm_rate_hz=fdm.rate_hz)
    h = fly(fdm, ap, lm, 240.0)
    assert lm.done
    p = h.pos_ned_m[:, :2]
    inside = (np.abs(p[:, 0]) <= length / 2) & (np.abs(p[:, 1]) <= width / 2)
    e = p[inside, 1]
    # inside the area the track is always on one of the lines...
    assert np.min(np.abs(e[:, None] - lm.cross_offsets_m[None, :]), axis=1).max() < 2.0
    # ...and every line was flown over the full length of the area
    for off in lm.cross_offsets_m:
        on = inside & (np.abs(p[:, 1] - off) < 2.0)
        assert p[on, 0].min() < -length / 2 + 2.0 and p[on, 0].max() > length / 2 - 2.0
    # so swaths of the line spacing (plus the 2 m tracking tolerance) cover the whole rectangle
    gn, ge = np.meshgrid(np.linspace(-length / 2, length / 2, 31), np.linspace(-width / 2, width / 2, 41))
    grid = np.c_[gn.ravel(), ge.ravel()]
    track = p[inside][::10]
    covered = np.zeros(len(grid), bool)
    for q in track:
        covered |= (np.abs(grid[:, 1] - q[1]) <= spacing / 2 + 2.0) & (np.abs(grid[:, 0] - q[0]) <= 1.5)
    assert covered.all()


def test_flight_check_command_reports_the_acceptance_figures(capsys):
    from sim.cli import main as cli_main

    assert cli_main(["flight-check"]) == 0
    out = capsys.readouterr().out
    rows = {line.split("│")[1].strip(): float(line.split("│")[2]) for line in out.splitlines() if line.count("│") == 4}
    assert 30.0 <= rows["trim 13 m/s, sea level: throttle"] <= 80.0
    assert rows["best climb at 13 m/s, full throttle, sea level"] >= 1.5
    assert rows["calm orbit: RMS radius error"] < 2.0 and rows["orbit in 2.24 m/s wind: RMS radius error"] < 4.0
    assert rows["orbit in moderate turbulence: RMS radius error"] < 8.0
    assert rows["square route: closest approach, worst waypoint"] < 5.0
