"""Keys the flown telemetry model ignores are refused when the user sets them (#23): a sweep over them
would give identical rows that "show" an error source has no effect. And the station follows the
heading and prediction of the model that is flown, not the Table 4.1 keys it may have inherited."""

from __future__ import annotations

import numpy as np
import pytest

from sim.config.errors import UavlocInputError
from sim.config.scenario import Scenario, apply_override, keys_the_model_ignores, load_raw, load_scenario, resolve_scenario_path
from sim.loop import simulate
from sim.output.run_folder import samples_frame
from sim.world import build, station_config_of


@pytest.mark.parametrize(
    "scenario, overrides, key",
    [
        ("kestrel_2005", ["telemetry.gps.horizontal_m.noise_sigma=3"], "telemetry.gps.horizontal_m.noise_sigma"),
        ("kestrel_2005", ["telemetry.heading_source=true"], "telemetry.heading_source"),
        ("thesis_orbit", ["telemetry.process.gps.rate_hz=2"], "telemetry.process.gps.rate_hz"),
        ("thesis_orbit", ["telemetry.sensors.heading=gps_course"], "telemetry.sensors.heading"),
        ("thesis_orbit", ["telemetry.model=process", "telemetry.sensors.heading=gps_course"], "telemetry.sensors.heading"),
    ],
)
def test_a_key_the_flown_model_ignores_is_refused_with_the_reason(scenario, overrides, key):
    with pytest.raises(UavlocInputError, match=f"key '{key}.*the flown model ignores it"):
        load_scenario(scenario, overrides)


def test_setting_an_ignored_key_to_its_default_is_harmless():
    load_scenario("kestrel_2005", ["telemetry.process=null", "telemetry.gps={}"])
    load_scenario("thesis_orbit", ["telemetry.model=sensors"])  # the file's own Table 4.1 keys: switched away from


def test_a_sweep_over_an_ignored_key_is_refused_before_anything_flies(tmp_path):
    from sim.experiments.sweep import run_sweep

    out = tmp_path / "sw"
    with pytest.raises(UavlocInputError, match="telemetry.gps.horizontal_m.noise_sigma"):
        run_sweep("kestrel_2005", [("telemetry.gps.horizontal_m.noise_sigma", ["1", "2"])], [1], out, fixed=("duration_s=5",))
    assert not out.exists() or not any(out.iterdir())


def _unchecked(name: str, overrides: list[str]) -> Scenario:
    """The scenario with overrides, validated but not through the ignored-key check (to fly what it would be)."""
    data = load_raw(resolve_scenario_path(name))
    for a in overrides:
        data = apply_override(data, a)
    return Scenario.model_validate(data)


def _samples(scn: Scenario):
    return samples_frame(simulate(build(scn, render=False))).to_numpy(float)


@pytest.mark.parametrize(
    "name, model, ignored, read",
    [
        ("kestrel_2005", [], "telemetry.gps.horizontal_m.noise_sigma=4", "telemetry.sensors.sensors.gps.horizontal_error_m.white_sigma=4"),
        ("thesis_orbit", [], "telemetry.process.gps.north_error_m.white_sigma=4", "telemetry.gps.horizontal_m.noise_sigma=4"),
        ("thesis_orbit", ["telemetry.model=process"], "telemetry.sensors.heading=gps_course", "telemetry.gps.horizontal_m.noise_sigma=4"),
    ],
)
def test_what_is_called_ignored_changes_nothing_and_what_is_read_does(name, model, ignored, read):
    """The list is right: flying with the ignored key changed gives the same samples, bit for bit; the key
    that model does read changes them."""
    base = ["duration_s=12", *model]
    scn = _unchecked(name, base)
    key = ignored.partition("=")[0]
    assert any(key == p or key.startswith(p + ".") for p, _ in keys_the_model_ignores(scn))
    ref = _samples(scn)
    np.testing.assert_array_equal(_samples(_unchecked(name, [*base, ignored])), ref)
    other = _samples(_unchecked(name, [*base, read]))
    assert other.shape != ref.shape or not np.array_equal(other, ref, equal_nan=True)


def test_a_sensor_faster_than_the_fdm_is_refused():
    with pytest.raises(UavlocInputError, match="gyro at 500 Hz is faster than aircraft.fdm_rate_hz"):
        load_scenario("kestrel_2005", ["telemetry.sensors.sensors.gyro.rate_hz=500"])
    load_scenario("kestrel_2005", ["telemetry.sensors.sensors.gyro.rate_hz=100"])


def test_the_station_follows_the_flown_heading_and_prediction():
    # thesis_orbit says heading_source gps_course; kestrel's sensors fly their own heading
    est = load_scenario("kestrel_2005", ["telemetry.sensors.heading=estimator", "telemetry.sensors.gps_predict=false"])
    assert est.telemetry.heading_source == "gps_course"  # inherited, and not what is flown
    cfg = station_config_of(est)
    assert not cfg.heading_from_gps_course and not cfg.gps_predicts_between_fixes
    assert station_config_of(load_scenario("kestrel_2005")).heading_from_gps_course  # sensors.heading gps_course
    proc = load_scenario("thesis_orbit", ["telemetry.model=process", "telemetry.process={heading_source: ahrs}"])
    assert not station_config_of(proc).heading_from_gps_course
