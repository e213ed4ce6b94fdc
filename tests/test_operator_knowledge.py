"""The ground station knows the world only through the telemetry, the video and the operator
(``operator:``): crosswind rejection uses the operator's wind forecast, never the true wind."""

from __future__ import annotations

import pytest

from sim.config.errors import UavlocInputError
from sim.config.scenario import load_scenario
from sim.world import build
from station_inputs import station_inputs

FORECAST = "operator.wind_forecast={speed_mps: 3.0, from_deg: 270}"


def _decisions(true_wind: str, frames: list) -> list:
    """The station of a scenario with this true wind, fed the same frames and telemetry."""
    scn = load_scenario(
        "thesis_orbit", ["duration_s=30", "mission.reject_crosswind_deg=30", FORECAST, f"wind.steady.speed_mps={true_wind}"]
    )
    c = build(scn, render=False)
    try:
        out = []
        for t, frame, tel in frames:
            r = c.station.process(t, frame, tel)
            out.append(None if not r.detected else (r.used, r.crosswind_rejected, *r.geo.target_ned_m[0, :2]))
        return out
    finally:
        c.close()


def _frames(n: int = 120) -> list:
    """(t, frame, telemetry) of a real flight: the analytic camera's frames with their telemetry."""
    return station_inputs(["duration_s=30"], n)


def test_the_station_decides_the_same_whatever_the_true_wind():
    frames = _frames()
    calm, windy = _decisions("0", frames), _decisions("6", frames)
    assert sum(d is not None and d[1] for d in calm) > 5  # the forecast does reject crosswind legs
    assert calm == windy


def test_rejection_without_a_known_wind_is_an_input_error():
    with pytest.raises(UavlocInputError, match="operator.wind_forecast"):
        load_scenario("thesis_orbit", ["mission.reject_crosswind_deg=30"])
    load_scenario("thesis_orbit", ["mission.reject_crosswind_deg=30", "localization.wind=estimate"])  # estimated


def test_the_ground_package_never_reads_the_true_wind():
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1] / "sim" / "ground"
    for p in root.glob("*.py"):
        assert "wind.steady" not in p.read_text(), p.name
