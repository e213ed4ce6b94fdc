"""The autopilot and guidance in JSBSim's XML (aircraft/zagi/systems/ap_*.xml) against the Python reference.

The XML repeats the Python reference's timing and arithmetic, so the comparisons ask for agreement to
1e-6 m (they come out bit-identical: the largest differences are printed with ``-s``).
docs/aircraft.md, "The autopilot in JSBSim XML".
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from sim.config.paths import REPO_ROOT
from sim.vehicle import fdm as fdm_module
from sim.vehicle.autopilot import Autopilot, AutopilotCommands, AutopilotGains
from sim.vehicle.base import AutopilotedAircraft
from sim.vehicle.fdm import ZagiFDM
from sim.vehicle.flight import HOME, SQUARE_ROUTE_NE_M
from sim.vehicle.guidance import Lawnmower, Orbit, Waypoints
from sim.vehicle.jsbsim_autopilot import JSBSimAutopilotAircraft, autopilot_parameters
from sim.vehicle.wind import SteadyWind, Turbulence, WindConfig

TOL_M = 1e-6


class _CourseHold:
    def __init__(self, course_rad: float, altitude_m: float, airspeed_mps: float) -> None:
        self.course_rad, self.altitude_m, self.airspeed_mps = course_rad, altitude_m, airspeed_mps

    def command(self, state) -> AutopilotCommands:
        return AutopilotCommands(self.course_rad, self.altitude_m, self.airspeed_mps)


def _fly_pair(fdm_kwargs: dict, guidance, seconds: float, schedule=None, *, seed: int = 0, wind=None, mirror: bool = True):
    """Fly the Python reference (AutopilotedAircraft + guidance) and the XML autopilot side by side.

    schedule: {step: (python_action(ref_guidance_holder), xml_action(vehicle))}, applied before that step.
    Returns the largest differences and the two vehicles."""
    schedule = schedule or {}
    f_py = ZagiFDM(*HOME, seed=seed, wind=wind, **fdm_kwargs)
    f_xml = ZagiFDM(*HOME, seed=seed, wind=wind, **fdm_kwargs)
    ap = Autopilot(f_py.trim, fdm_rate_hz=f_py.rate_hz)
    py = AutopilotedAircraft(f_py, ap, ap.decimation)
    xml = JSBSimAutopilotAircraft(f_xml, guidance=guidance() if mirror else None)
    holder = {"g": guidance()}
    worst = {"pos_m": 0.0, "radius_m": 0.0, "roll_cmd_rad": 0.0, "pitch_cmd_rad": 0.0, "controls": 0.0}
    n = int(round(seconds * f_py.rate_hz))
    for k in range(n):
        if k in schedule:
            py_action, xml_action = schedule[k]
            py_action(holder)
            xml_action(xml)
        s_py = py.step(lambda s: holder["g"].command(s))
        s_xml = xml.step()
        if k % ap.decimation == 0:  # every autopilot tick: its outputs, and the 50 Hz samples
            worst["roll_cmd_rad"] = max(worst["roll_cmd_rad"], abs(ap.roll_cmd_rad - xml.roll_cmd_rad))
            worst["pitch_cmd_rad"] = max(worst["pitch_cmd_rad"], abs(ap.pitch_cmd_rad - xml.pitch_cmd_rad))
            c_py, c_xml = py._controls, xml.controls
            worst["controls"] = max(
                worst["controls"],
                abs(c_py.elevator_rad - c_xml.elevator_rad),
                abs(c_py.aileron_rad - c_xml.aileron_rad),
                abs(c_py.throttle - c_xml.throttle),
            )
            worst["pos_m"] = max(worst["pos_m"], float(np.abs(s_py.pos_ned_m - s_xml.pos_ned_m).max()))
            g = holder["g"]
            if isinstance(g, Orbit):
                c = g.center_ne_m
                r_py = math.sqrt((s_py.pos_ned_m[0] - c[0]) ** 2 + (s_py.pos_ned_m[1] - c[1]) ** 2) - g.radius_m
                r_xml = math.sqrt((s_xml.pos_ned_m[0] - c[0]) ** 2 + (s_xml.pos_ned_m[1] - c[1]) ** 2) - g.radius_m
                worst["radius_m"] = max(worst["radius_m"], abs(r_py - r_xml))
    print(f"largest Python - XML differences over {seconds:g} s: {worst}")
    return worst, holder["g"], xml, f_py


def _assert_close(worst: dict) -> None:
    assert worst["pos_m"] <= TOL_M and worst["radius_m"] <= TOL_M, worst
    assert worst["roll_cmd_rad"] <= 1e-9 and worst["pitch_cmd_rad"] <= 1e-9 and worst["controls"] <= 1e-9, worst


def _orbit_moves(steps_per_s: int = 100):
    """The orbit centre moves by 10 m at 60 s and again at 150 s, identically in both flights."""

    def move(c):
        return (lambda h: h["g"].set_center(c)), (lambda v: v.set_orbit_center(c))

    return {60 * steps_per_s: move((10.0, 0.0)), 150 * steps_per_s: move((10.0, 10.0))}


# --- a. the script, with JSBSim alone -------------------------------------------------------------
_SCRIPT_FLIGHT = r"""
import json, math, sys
import jsbsim
import pymap3d
fdm = jsbsim.FGFDMExec(sys.argv[1], None)
fdm.load_script("aircraft/zagi/scripts/orbit.xml")
fdm.run_ic()
rad, alt, t = [], [], []
while fdm.run():
    if fdm["simulation/sim-time-sec"] >= 60.0:
        n, e, d = pymap3d.geodetic2ned(fdm["position/lat-geod-deg"], fdm["position/long-gc-deg"],
                                       fdm["position/geod-alt-ft"] * 0.3048, 40.2338, -111.6585, 0.0)
        rad.append(math.sqrt((n - 100.0) ** 2 + e ** 2) - 50.0)
        alt.append(-d - 60.0)
    t.append(fdm["simulation/sim-time-sec"])
rms = lambda x: math.sqrt(sum(v * v for v in x) / len(x))
print(json.dumps({"radius_rms_m": rms(rad), "altitude_rms_m": rms(alt), "end_s": t[-1], "n": len(rad),
                  "engaged": fdm["ap/engaged"], "sim_imported": "sim" in sys.modules}))
"""


def test_script_flies_the_orbit_with_jsbsim_alone():
    out = subprocess.run(
        [sys.executable, "-c", _SCRIPT_FLIGHT, str(REPO_ROOT)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=str(REPO_ROOT),
        env={"JSBSIM_DEBUG": "0", "PATH": ""},
    )
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    print(r)
    assert not r["sim_imported"] and r["engaged"] == 1.0
    assert r["end_s"] == pytest.approx(120.0, abs=0.02) and r["n"] > 5000
    assert r["radius_rms_m"] < 1.0
    assert r["altitude_rms_m"] < 0.2


# --- b. Python reference vs XML -------------------------------------------------------------------
def _orbit():
    return Orbit((0.0, 0.0), 50.0, 1, 60.0, 13.0)


@pytest.mark.parametrize("case", ["calm", "crosswind", "turbulence"])
def test_orbit_matches_python_reference(case):
    wind, seed = {
        "calm": (None, 0),
        "crosswind": (WindConfig(steady=SteadyWind(speed_mps=2.24, from_deg=270.0)), 0),
        "turbulence": (WindConfig(turbulence=Turbulence.preset("moderate")), 7),
    }[case]
    worst, _, xml, _ = _fly_pair(dict(pos_ne_m=(0.0, -50.0), altitude_m=60.0), _orbit, 240.0, _orbit_moves(), seed=seed, wind=wind)
    _assert_close(worst)
    s = xml.state  # and it is a real orbit flight: on the (twice moved) circle at the end, in that wind
    assert xml.mode == "orbit" and abs(math.dist(s.north_east_m, (10.0, 10.0)) - 50.0) < 2.0
    assert abs(s.altitude_m - 60.0) < 2.0
    if case != "calm":
        assert float(np.linalg.norm(s.wind_ned_mps)) > 0.1


def test_orbit_altitude_step_and_reversal_match():
    """A climb (rate-limited reference, gamma feed-forward, saturated loops) and a reversed orbit."""

    def climb():
        def py(h):
            h["g"].altitude_m = 90.0  # noqa: E704 (a one-line step of the case)

        return py, (lambda v: v._j.__setitem__("ap/altitude-setpoint-m", 90.0))

    def rev():  # noqa: E306 (a helper of the case, defined beside its use)
        return (lambda h: h["g"].reverse()), (lambda v: v.reverse_orbit())

    worst, g, xml, _ = _fly_pair(dict(pos_ne_m=(0.0, -50.0), altitude_m=60.0), _orbit, 120.0, {2000: climb(), 6001: rev()})
    _assert_close(worst)
    assert xml.orbit_direction == g.direction == -1


def test_course_hold_matches():
    worst, *_ = _fly_pair(
        dict(altitude_m=60.0, heading_deg=10.0),
        lambda: _CourseHold(math.radians(-100.0), 50.0, 14.0),
        60.0,
        {0: ((lambda h: None), (lambda v: v.set_course_hold(math.radians(-100.0), 50.0, 14.0)))},
        mirror=False,
    )
    _assert_close(worst)


def test_waypoints_match_python_reference():
    route = lambda: Waypoints(SQUARE_ROUTE_NE_M, 60.0, loop=True)  # noqa: E731 (a local shorthand)
    worst, g, xml, _ = _fly_pair(dict(pos_ne_m=(-100.0, 30.0), altitude_m=60.0), route, 220.0)
    _assert_close(worst)
    assert len(g.passed) >= 6 and xml.waypoints_passed == g.passed
    assert xml.waypoint_target == g.target


def test_waypoints_end_of_route_matches():
    route = lambda: Waypoints([[0.0, 0.0], [150.0, 0.0], [150.0, 150.0]], 60.0)  # noqa: E731 (a local shorthand)
    worst, g, xml, _ = _fly_pair(dict(pos_ne_m=(-30.0, 10.0), altitude_m=60.0), route, 60.0)
    _assert_close(worst)
    assert g.done and xml.waypoints_done and xml.waypoints_passed == g.passed


def test_lawnmower_then_orbit_matches():
    lm = lambda: Lawnmower((150.0, 50.0), 300.0, 200.0, 60.0, 60.0, line_course_deg=30.0)  # noqa: E731 (a local shorthand)

    def to_orbit():  # the search finds the target at 150 s: orbit it
        def py(h):
            h["g"] = Orbit((200.0, 80.0), 60.0, -1, 60.0, 13.0)  # noqa: E704 (a one-line step of the case)

        return py, (lambda v: v.set_orbit((200.0, 80.0), 60.0, -1, 60.0, 13.0))

    worst, g, xml, _ = _fly_pair(dict(altitude_m=60.0), lm, 200.0, {15000: to_orbit()})
    _assert_close(worst)
    assert xml.mode == "orbit" and xml.lawnmower_line >= 3
    assert any("search line" in text for _, text in xml.poll_events())


def test_lawnmower_lines_match():
    lm = lambda: Lawnmower((100.0, 0.0), 250.0, 150.0, 50.0, 60.0, line_course_deg=-20.0, repeat=False)  # noqa: E731 (a local shorthand)
    worst, g, xml, _ = _fly_pair(dict(altitude_m=60.0, heading_deg=-20.0), lm, 150.0)
    _assert_close(worst)
    assert xml.lawnmower_line == g.line and xml.lawnmower_sweep == g.sweep and xml.lawnmower_done == g.done
    assert g.line >= 2


def test_advance_equals_steps():
    """advance(n) runs JSBSim alone (no per-step Python guidance): the same flight as n step() calls."""
    a = JSBSimAutopilotAircraft(ZagiFDM(*HOME, pos_ne_m=(0.0, -50.0)), guidance=_orbit())
    b = JSBSimAutopilotAircraft(ZagiFDM(*HOME, pos_ne_m=(0.0, -50.0)), guidance=_orbit())
    for _ in range(1000):
        a.step()
    s = b.advance(1000)
    np.testing.assert_array_equal(s.pos_ned_m, a.state.pos_ned_m)
    assert s.t_s == a.state.t_s == pytest.approx(10.0)
    assert b.roll_cmd_rad == a.roll_cmd_rad and b.pitch_cmd_rad == a.pitch_cmd_rad


def test_home_frame_and_sample_are_python_exact():
    f = ZagiFDM(40.0, -105.0, 1500.0, pos_ne_m=(30.0, -20.0))
    v = JSBSimAutopilotAircraft(f, guidance=_orbit())
    v.advance(3)
    j, frame = f._fdm, f._jsb_frame
    names = ("o0", "o1", "o2", "r00", "r01", "r02", "r10", "r11", "r20", "r21", "r22")
    assert tuple(j[f"ap/home/{k}"] for k in names) == frame._flat
    s = f.state
    assert (j["ap/s/north-m"], j["ap/s/east-m"], j["ap/s/altitude-m"]) == (*s.north_east_m, s.altitude_m)
    assert j["ap/s/course-rad"] == s.course_rad


def test_gains_come_from_autopilot_gains():
    gains = AutopilotGains(kp_roll=0.5, ki_course=0.1, climb_rate_mps=1.5)
    f = ZagiFDM(*HOME)
    v = JSBSimAutopilotAircraft(f, gains=gains)
    params = autopilot_parameters(Autopilot(f.trim, gains=gains, fdm_rate_hz=f.rate_hz))
    assert all(f._fdm[k] == val for k, val in params.items())
    assert f._fdm["ap/gain/roll/kp"] == 0.5 and f._fdm["ap/trim/elevator-rad"] == f.trim.controls.elevator_rad
    assert v.engaged


def test_generated_xml_is_current_and_defaults_are_the_default_gains():
    out = subprocess.run(
        [sys.executable, "aircraft/zagi/tools/make_autopilot.py", "--check"], cwd=str(REPO_ROOT), capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stdout + out.stderr
    f = ZagiFDM(*HOME)  # not engaged: the XML defaults
    params = autopilot_parameters(Autopilot(f.trim, fdm_rate_hz=f.rate_hz))
    for k, val in params.items():
        if not k.startswith("ap/trim/"):
            assert f._fdm[k] == val, k
    from sim.vehicle import guidance

    sys.path.insert(0, str(REPO_ROOT / "aircraft" / "zagi" / "tools"))
    try:
        import make_autopilot
    finally:
        sys.path.pop(0)
    assert make_autopilot.GRAVITY_MPS2 == guidance.GRAVITY_MPS2


# --- c. ap/engaged = 0 leaves the flight unchanged -------------------------------------------------
def _python_flight(seconds: float = 20.0) -> np.ndarray:
    wind = WindConfig(steady=SteadyWind(speed_mps=2.0, from_deg=250.0), turbulence=Turbulence.preset("light"))
    f = ZagiFDM(*HOME, pos_ne_m=(0.0, -50.0), wind=wind, seed=3)
    ap = Autopilot(f.trim, fdm_rate_hz=f.rate_hz)
    v = AutopilotedAircraft(f, ap, ap.decimation)
    orbit = _orbit()
    rows = []
    for _ in range(int(seconds * f.rate_hz)):
        s = v.step(orbit.command)
        rows.append(np.concatenate([s.pos_ned_m, s.vel_ned_mps, s.euler_rad, [s.airspeed_mps, s.alpha_rad]]))
    return np.array(rows)


def test_disengaged_flight_is_unchanged_by_the_autopilot_systems(tmp_path, monkeypatch):
    with_ap = _python_flight()
    # the same aircraft without the autopilot systems and switches: zagi.xml as it was before them
    shutil.copytree(REPO_ROOT / "aircraft" / "zagi", tmp_path / "aircraft" / "zagi")
    path = tmp_path / "aircraft" / "zagi" / "zagi.xml"
    text = path.read_text()
    text, n_sys = re.subn(r'\s*<system file="systems/ap_[a-z]+"/>', "", text)
    text, n_sw = re.subn(r'\s*<switch name="fcs/zagi/(elevator|aileron)-in-norm">.*?</switch>', "", text, flags=re.S)
    text = text.replace("-in-norm </input>", "-sum-norm </input>")
    assert n_sys == 4 and n_sw == 2 and "ap/" not in re.sub(r"<!--.*?-->", "", text, flags=re.S)
    path.write_text(text)
    shutil.rmtree(tmp_path / "aircraft" / "zagi" / "systems")
    monkeypatch.setattr(fdm_module, "REPO_ROOT", tmp_path)
    without_ap = _python_flight()
    np.testing.assert_array_equal(with_ap, without_ap)


def test_disengage_hands_back_and_engage_restarts():
    f = ZagiFDM(*HOME, pos_ne_m=(0.0, -50.0))
    v = JSBSimAutopilotAircraft(f, guidance=_orbit())
    v.advance(1000)
    v.disengage()
    assert not v.engaged and f._fdm["ap/tick"] == 0.0
    ap = Autopilot(f.trim, fdm_rate_hz=f.rate_hz)  # Python flies again, through fdm.controls
    py = AutopilotedAircraft(f, ap, ap.decimation)
    orbit, before = _orbit(), f._fdm["ap/roll-cmd-rad"]
    for _ in range(500):
        py.step(orbit.command)
    assert f._fdm["ap/roll-cmd-rad"] == before  # the XML autopilot's channels did not run
    assert f.controls is py._controls
    v.engage()
    s = v.advance(2000)
    assert abs(math.hypot(*s.north_east_m) - 50.0) < 3.0 and abs(s.altitude_m - 60.0) < 2.0
