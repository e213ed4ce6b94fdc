"""mission.orbit_pattern: cw_then_ccw flies one orbit one way, then the other (for bias_ls)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config.errors import UavlocInputError
from sim.config.scenario import load_scenario
from sim.loop import simulate
from sim.world import build


def _fly(overrides):
    # the Python autopilot: its guidance_command is what the spy sees (tests/test_autopilot_xml_loop.py holds
    # the XML autopilot, the default, to the same flight, the reversal included)
    scn = load_scenario("ideal", [*overrides, "aircraft.autopilot=python"])
    c = build(scn, render=False)
    log = []
    inner = c.mission.guidance_command

    def spy(state):  # the true course at every autopilot tick
        log.append((float(state.t_s), float(state.course_rad)))
        return inner(state)

    c.mission.guidance_command = spy
    res = simulate(c)
    return scn, res, np.array(log)


def _course_rate(log, t0, t1):
    sel = (log[:, 0] >= t0) & (log[:, 0] < t1)
    chi = np.unwrap(log[sel, 1])
    return np.polyfit(log[sel, 0], chi, 1)[0]  # rad/s, + clockwise seen from above


def test_cw_then_ccw_reverses_after_one_orbit_and_logs_it():
    settle = 5.0
    scn, res, log = _fly(["duration_s=75", "mission.orbit_pattern=cw_then_ccw", f"mission.orbit.settle_s={settle}"])
    rev = [(t, txt) for t, txt in res.events if "reversed" in txt]
    assert len(rev) == 1 and "cw -> ccw" in rev[0][1]
    t_rev = rev[0][0]
    period = 2 * math.pi * scn.mission.orbit.radius_m / scn.mission.airspeed_mps  # 24.2 s
    # one orbit counted from settle_s (the start is on the circle, so about one period later)
    assert settle + 0.9 * period < t_rev < settle + 1.1 * period
    omega = scn.mission.airspeed_mps / scn.mission.orbit.radius_m  # 0.26 rad/s on the circle
    before = _course_rate(log, settle, t_rev - 1.0)
    after = _course_rate(log, t_rev + 25.0, 75.0)  # after the turn-round, back on the circle
    assert before == pytest.approx(omega, rel=0.1)
    assert after == pytest.approx(-omega, rel=0.1)


def test_one_way_never_reverses():
    _, res, log = _fly(["duration_s=60", "mission.orbit.settle_s=5"])
    assert not [e for e in res.events if "reversed" in e[1]]
    assert _course_rate(log, 35.0, 60.0) > 0.2


def test_unknown_pattern_names_the_key():
    with pytest.raises(UavlocInputError, match="orbit_pattern"):
        load_scenario("ideal", ["mission.orbit_pattern=figure_eight"])
