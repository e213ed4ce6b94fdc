"""What a ground station received in a real flight, frame by frame: for tests that feed the same inputs
to stations built from other scenarios (the station must decide the same from the same inputs)."""

from __future__ import annotations

from sim.config.scenario import load_scenario
from sim.loop import simulate
from sim.world import build


def station_inputs(overrides: list[str], n: int, scenario: str = "thesis_orbit") -> list:
    """(t, frame, telemetry) of the first ``n`` frames the station of ``scenario`` with ``overrides`` processed."""
    c = build(load_scenario(scenario, overrides), render=False)
    seen = []
    real = c.station.process

    def spy(t, frame, tel):
        seen.append((t, frame, tel))
        return real(t, frame, tel)

    c.station.process = spy
    simulate(c)
    return seen[:n]
