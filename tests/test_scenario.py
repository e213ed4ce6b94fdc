"""Scenario files: shipped files validate, base chains merge, errors name file and key."""

from pathlib import Path

import pytest

from sim.config.errors import UavlocInputError
from sim.config.scenario import SCENARIO_DIR, load_scenario, reference_markdown

SHIPPED = sorted(SCENARIO_DIR.glob("*.yaml"))
REQUIRED = {"thesis_orbit", "ideal", "search_and_orbit", "crosswind", "turbulence", "hilly"}


def test_required_scenarios_are_shipped():
    assert REQUIRED <= {p.stem for p in SHIPPED}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenarios_validate(path):
    s = load_scenario(path)
    assert s.name == path.stem


def test_thesis_orbit_matches_the_thesis_flight():
    s = load_scenario("thesis_orbit")
    assert (s.mission.altitude_m, s.mission.orbit.radius_m, s.mission.airspeed_mps) == (60.0, 50.0, 13.0)
    assert s.wind.steady.speed_mps == pytest.approx(5 * 0.44704, abs=0.01)  # 5 mph
    assert s.telemetry.heading_source == "gps_course"
    # Table 4.1 read as 95 %: total 1-sigma = U / 2.
    total = lambda e: (e.noise_sigma**2 + e.bias_sigma**2) ** 0.5  # noqa: E731 (a local shorthand)
    assert total(s.telemetry.attitude.static_deg) == pytest.approx(2.5, rel=0.01)
    assert total(s.telemetry.baro_altitude_m) == pytest.approx(4.0, rel=0.01)
    assert total(s.telemetry.gps.horizontal_m) == pytest.approx(2.5, rel=0.01)
    assert s.camera.pixel_noise_px == pytest.approx(2.5)
    assert s.camera.rate_hz == 5.0


def test_base_chain_child_overrides_parent():
    parent = load_scenario("thesis_orbit")
    child = load_scenario("ideal")
    assert child.wind.steady.speed_mps == 0.0
    assert child.telemetry.heading_source == "true"
    # keys the child does not mention come from the parent
    assert child.mission.orbit.radius_m == parent.mission.orbit.radius_m
    assert child.wind.steady.from_deg == parent.wind.steady.from_deg


def test_overrides_apply_and_parse_yaml_values():
    s = load_scenario(
        "thesis_orbit",
        [
            "wind.steady.speed_mps=4.5",
            "mission.reject_crosswind_deg=30",
            "seed=7",
            "operator.wind_forecast={speed_mps: 4.5, from_deg: 270}",
        ],
    )
    assert (s.wind.steady.speed_mps, s.mission.reject_crosswind_deg, s.seed) == (4.5, 30.0, 7)


def test_typo_names_file_key_and_suggestion(tmp_path):
    f = tmp_path / "typo.yaml"
    f.write_text("base: thesis_orbit\nmission:\n  orbit:\n    radus_m: 40\n")
    with pytest.raises(UavlocInputError) as e:
        load_scenario(f)
    msg = str(e.value)
    assert str(f) in msg and "mission.orbit.radus_m" in msg and "radius_m" in msg


def test_negative_radius_and_wrong_type(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("mission:\n  orbit: {radius_m: -5}\nwind:\n  steady: {speed_mps: fast}\n")
    with pytest.raises(UavlocInputError) as e:
        load_scenario(f)
    msg = str(e.value)
    assert "mission.orbit.radius_m" in msg and "wind.steady.speed_mps" in msg and "2 problem" in msg


def test_missing_file_and_missing_base(tmp_path):
    with pytest.raises(FileNotFoundError, match="thesis_orbit"):
        load_scenario(tmp_path / "nope.yaml")
    f = tmp_path / "child.yaml"
    f.write_text("base: does_not_exist.yaml\n")
    with pytest.raises(UavlocInputError, match="'base'"):
        load_scenario(f)


def test_base_loop_is_an_error(tmp_path):
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    with pytest.raises(UavlocInputError, match="loops"):
        load_scenario(tmp_path / "a.yaml")


def test_rates_must_divide():
    with pytest.raises(UavlocInputError, match="autopilot_rate_hz"):
        load_scenario("thesis_orbit", ["aircraft.autopilot_rate_hz=7"])


def test_docs_reference_is_current():
    doc = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"
    assert doc.read_text() == reference_markdown(), "regenerate docs/scenarios.md from sim.config.scenario.reference_markdown()"


def test_typo_inside_a_list_still_gets_a_hint():
    with pytest.raises(UavlocInputError) as e:
        load_scenario("thesis_orbit", ["wind.gusts=[{stat_s: 10, duration_s: 2, amplitude_ned_mps: [0, 3, 0]}]"])
    assert "wind.gusts.0.stat_s" in str(e.value) and "did you mean 'start_s'" in str(e.value)
