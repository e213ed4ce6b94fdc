"""The closed loop with the autopilot and guidance in JSBSim's XML (``aircraft.autopilot: jsbsim``,
the default) against the Python reference (``aircraft.autopilot: python``): the same run, within the
tolerance rule of sim/harness/tolerance.py (metrics 1e-6 m, samples 1e-5, discrete outcomes
identical). Each case exercises a part of the mission the XML must follow: the lawnmower search and
the switch to the orbit, the orbit centre moves, the cw -> ccw reversal, a moving target's predicted
centre, turbulence, gusts, sensor-level telemetry (which looks at every state)."""

from __future__ import annotations

import pytest

from sim.config.scenario import load_scenario
from sim.harness.tolerance import compare_records, run_record
from sim.loop import run_scenario

CASES = {
    "search_and_orbit": ("search_and_orbit", ["duration_s=90"]),
    "orbit_reversal": ("thesis_orbit", ["duration_s=120", "mission.orbit_pattern=cw_then_ccw"]),
    "moving_target": ("moving_target", ["duration_s=60"]),
    "turbulence": ("turbulence", ["duration_s=40"]),
    "gusts": ("crosswind", ["duration_s=40", "wind.gusts=[{start_s: 10, duration_s: 5, amplitude_ned_mps: [2, -3, 1]}]"]),
    "kestrel_2005": ("kestrel_2005", ["duration_s=40"]),
}


def _fly(name: str, overrides: list[str], autopilot: str):
    return run_record(run_scenario(load_scenario(name, [*overrides, f"aircraft.autopilot={autopilot}"]), render=False))


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_xml_autopilot_flies_the_python_references_run(case):
    name, overrides = CASES[case]
    ref, xml = _fly(name, overrides, "python"), _fly(name, overrides, "jsbsim")
    assert len(ref["samples"]) > 50  # a run that localised something
    c = compare_records(ref, xml)
    assert c.ok, f"{case}: {c.summary()}\n" + "\n".join(c.problems)


def test_the_default_is_the_xml_autopilot():
    from sim.vehicle.base import XmlAutopilotedAircraft
    from sim.world import build

    c = build(load_scenario("thesis_orbit", ["duration_s=1"]), render=False)
    try:
        assert isinstance(c.vehicle, XmlAutopilotedAircraft) and c.vehicle.aircraft.engaged
    finally:
        c.close()


def test_a_state_read_after_the_next_step_is_refused():
    from sim.vehicle.fdm import ZagiFDM

    fdm = ZagiFDM(40.2338, -111.6585, 0.0)
    s = fdm.run_step()
    fdm.run_step()
    with pytest.raises(RuntimeError, match="first read after step"):
        s.pos_ned_m  # noqa: B018 (the read is the test)
    assert fdm.state.altitude_m > 50.0  # the newest state reads fine
