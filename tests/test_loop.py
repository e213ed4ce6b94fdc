"""The closed loop end to end: filters converge, outputs are consistent, recordings read back."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from localization.geometry import geolocate
from sim.cli import main as cli_main
from sim.config.scenario import load_scenario
from sim.loop import run_scenario
from sim.harness.sample import SAMPLE_COLUMNS
from sim.output.run_folder import compute_metrics, write_outputs

FILTERS = ["true_average", "moving_average", "rls", "kalman"]


@pytest.fixture(scope="module")
def ideal_rendered_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ideal")
    rc = cli_main(["run", "ideal", "--duration", "45", "--out", str(out), "--quiet"])
    assert rc == 0
    return out


def test_ideal_rendered_every_filter_within_half_a_metre(ideal_rendered_run):
    m = json.loads((ideal_rendered_run / "metrics.json").read_text())
    assert m["detections"] > 0.9 * m["frames"] - 5
    for name in FILTERS:
        assert m["estimators"][name]["final_error_m"] < 0.5, (name, m["estimators"][name])


def test_run_folder_has_plots(ideal_rendered_run):
    for name in ("estimates.png", "convergence.png"):
        png = (ideal_rendered_run / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_metrics_and_samples_have_the_documented_shape(ideal_rendered_run):
    m = json.loads((ideal_rendered_run / "metrics.json").read_text())
    for key in (
        "scenario",
        "seed",
        "sim_time_s",
        "wall_time_s",
        "real_time_factor",
        "frames",
        "detections",
        "samples_used",
        "raw",
        "estimators",
        "orbit",
        "termination",
    ):
        assert key in m
    assert set(m["raw"]) == {"rms_error_m", "median_error_m", "p95_error_m"}
    assert set(m["estimators"]) == set(FILTERS)
    assert set(m["estimators"]["kalman"]["error_m_after"]) == {"10", "50"}
    assert m["sim_time_s"] == pytest.approx(45.0, abs=0.01)
    assert m["termination"] == "duration"
    assert m["camera"] == "rendered"  # how it saw: scenario.yaml reproduces it only with the same choice
    df = pd.read_csv(ideal_rendered_run / "samples.csv")
    assert list(df.columns[: len(SAMPLE_COLUMNS)]) == SAMPLE_COLUMNS
    for name in FILTERS:
        assert {f"{name}_north_m", f"{name}_east_m", f"{name}_err_m"} <= set(df.columns)
    assert len(df) == m["detections"]


def test_raw_estimates_recompute_from_the_csv_columns(ideal_rendered_run):
    """Anyone can recompute the raw estimates from samples.csv with the thesis chain."""
    df = pd.read_csv(ideal_rendered_run / "samples.csv")
    scn = load_scenario("ideal")
    from sim.world import intrinsics_of

    g = geolocate(
        df[["pixel_x", "pixel_y"]].to_numpy(),
        np.c_[df.north_m, df.east_m, -df.altitude_m],
        np.radians(df[["roll_deg", "pitch_deg", "yaw_deg"]].to_numpy()),
        np.radians(df[["gimbal_az_deg", "gimbal_el_deg"]].to_numpy()),
        intrinsics_of(scn),
    )
    np.testing.assert_allclose(g.target_ned_m[:, 0], df.est_north_m, atol=1e-4)
    np.testing.assert_allclose(g.target_ned_m[:, 1], df.est_east_m, atol=1e-4)
    err = np.hypot(df.est_north_m - df.true_north_m, df.est_east_m - df.true_east_m)
    np.testing.assert_allclose(err, df.err_m, atol=1e-5)


def test_recording_reads_back_with_expected_entities(ideal_rendered_run):
    from sim.output.recording import read_recording

    rrd = ideal_rendered_run / "recording.rrd"
    counts = read_recording(rrd)
    timed = read_recording(rrd, static=False)  # static style rows left out
    df = pd.read_csv(ideal_rendered_run / "samples.csv")
    m = json.loads((ideal_rendered_run / "metrics.json").read_text())
    for entity in [
        "world/uav",
        "world/uav/camera",
        "world/localization/truth",
        "world/raw/used",
        "world/orbit",
        "plots/lambda_m",
        "plots/altitude_m",
        "plots/airspeed_mps",
        "events",
    ]:
        assert entity in counts, entity
    for name in FILTERS:
        assert f"world/localization/estimators/{name}" in counts and f"plots/error_m/{name}" in counts
    # one raw point and one lambda value per localised sample
    used = df.used.astype(bool)
    assert timed["world/raw/used"] == (df.est_north_m.notna() & used).sum()  # used samples
    assert timed.get("world/raw/rejected", 0) == (df.est_north_m.notna() & ~used).sum()
    assert timed["plots/lambda_m"] == df.lambda_m.notna().sum()
    # one camera pose per frame processed by the ground station
    assert timed["world/uav/camera"] >= m["detections"]
    rerun = Path(sys.executable).with_name("rerun")
    assert subprocess.run([str(rerun), "rrd", "verify", str(rrd)], capture_output=True).returncode == 0


def test_same_seed_same_numbers_other_seed_differs():
    scn = load_scenario("thesis_orbit", ["duration_s=25"])
    a = pd.DataFrame(run_scenario(scn, render=False).samples)
    b = pd.DataFrame(run_scenario(scn, render=False).samples)
    c = pd.DataFrame(run_scenario(scn.model_copy(update={"seed": scn.seed + 1}), render=False).samples)
    pd.testing.assert_frame_equal(a, b)
    assert len(a) > 50
    assert not np.allclose(a.est_north_m.to_numpy()[:20], c.est_north_m.to_numpy()[:20])


def test_crosswind_rejection_drops_exactly_the_perpendicular_legs():
    scn = load_scenario(
        "thesis_orbit", ["duration_s=40", "mission.reject_crosswind_deg=30", "operator.wind_forecast={speed_mps: 2.24, from_deg: 270}"]
    )
    df = pd.DataFrame(run_scenario(scn, render=False).samples)
    wind_to = math.radians(scn.operator.wind_forecast.from_deg + 180)  # the wind the station knows
    # course from the reported GPS course is not in the table; use the heading reported (gps_course source)
    rel = np.abs((np.radians(df.yaw_deg) - wind_to + np.pi) % (2 * np.pi) - np.pi)
    near_perp = np.abs(rel - np.pi / 2) <= math.radians(30)
    assert df.crosswind_rejected.any() and (~df.crosswind_rejected).any()
    np.testing.assert_array_equal(df.crosswind_rejected.to_numpy(), near_perp)
    assert not (df.used & df.crosswind_rejected).any()


def test_failure_midway_keeps_the_data(tmp_path):
    class Boom(RuntimeError):
        pass

    class FailingRenderer:
        def __init__(self):
            self.n = 0

        def render(self, *a):
            self.n += 1
            if self.n > 60:
                raise Boom("renderer died")
            return np.zeros((480, 640, 3), np.uint8)

        def close(self):
            pass

    scn = load_scenario("ideal", ["duration_s=30"])
    with pytest.raises(Boom) as e:
        run_scenario(scn, render=True, renderer=FailingRenderer())
    res = e.value.uavloc_result
    assert res.frames == 61 and res.sim_time_s > 10
    m = write_outputs(res, tmp_path)
    assert m["termination"].startswith("error: Boom")
    assert (tmp_path / "samples.csv").exists()


def test_cli_bad_input_exit_code_2(tmp_path, capsys):
    assert cli_main(["run", "thesis_orbit", "--set", "mission.orbit.radius_m=-3", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "mission.orbit.radius_m" in err and "thesis_orbit.yaml" in err
    assert cli_main(["run", str(tmp_path / "missing.yaml")]) == 2
    assert cli_main(["run", "thesis_orbit", "--duration", "-5"]) == 2


def test_metrics_of_empty_run_are_null_not_nan():
    scn = load_scenario("ideal", ["duration_s=0.5"])
    m = compute_metrics(run_scenario(scn, render=False))
    json.dumps(m, allow_nan=False)


def test_max_orbits_ends_the_run_after_one_orbit():
    scn = load_scenario("ideal", ["duration_s=200", "mission.max_orbits=1"])
    res = run_scenario(scn, render=False)
    assert res.termination == "max_orbits"
    period = 2 * math.pi * scn.mission.orbit.radius_m / scn.mission.airspeed_mps
    assert 0.8 * period < res.sim_time_s < 1.5 * period


def test_search_then_orbit_on_first_detection():
    scn = load_scenario("search_and_orbit", ["duration_s=200"])
    res = run_scenario(scn, render=False)
    texts = [t for _, t in res.events]
    assert any("search -> orbit" in t and "first detection" in t for t in texts), texts
    m = compute_metrics(res)
    # the orbit centre followed the estimate: the UAV ends circling near the truth
    assert m["estimators"]["kalman"]["final_error_m"] < 10.0
    assert m["orbit"]["radius_rms_error_m"] < 3.0


def test_hilly_terrain_breaks_the_flat_ground_assumption():
    """Raw estimates overshoot radially when the cloth sits above the datum; a full orbit averages it out."""
    scn = load_scenario("ideal", ["duration_s=80", "scene.file=hilly"])  # perfect telemetry over the hills
    df = pd.DataFrame(run_scenario(scn, render=False).samples)
    height = -df.true_down_m.iloc[0]
    assert height > 10.0
    # closed form for the radial overshoot of a flat-ground fix: range * height / altitude above the cloth
    rng = np.hypot(df.north_m - df.true_north_m, df.east_m - df.true_east_m)
    expected = rng * height / (df.altitude_m - height)
    assert np.median(df.err_m[df.used]) == pytest.approx(np.median(expected[df.used]), rel=0.02)
    # ... and it points away from the UAV, so the orbit-averaged estimate is far better than any sample
    res = compute_metrics(run_scenario(scn, render=False))
    assert res["estimators"]["true_average"]["final_error_m"] < 0.25 * res["raw"]["median_error_m"]


def test_latency_compensation_pairs_images_with_their_own_telemetry():
    base = ["duration_s=60", "telemetry.latency_s=0.5"]
    lagged = pd.DataFrame(run_scenario(load_scenario("thesis_orbit", base), render=False).samples)
    fixed = pd.DataFrame(run_scenario(load_scenario("thesis_orbit", base + ["telemetry.compensate_latency=true"]), render=False).samples)
    # newest telemetry is 0.5 s younger than the image; compensated, it is the capture-time record
    assert (lagged.telemetry_t_s - lagged.capture_t_s).median() == pytest.approx(0.5, abs=0.06)
    assert (fixed.telemetry_t_s - fixed.capture_t_s).abs().max() <= 0.05 + 1e-9
    assert fixed.err_m.median() < 0.5 * lagged.err_m.median()


@pytest.mark.parametrize("wind_mps", [2.24, 5.0])
def test_gps_course_heading_bias_matches_the_crab_closed_form(wind_mps):
    """With the ground course reported as heading, the crab angle c = asin(w_perp / Va) rotates each
    estimate by c about the UAV; over a circle that leaves the bias -(r / 2pi) * integral c(theta) t(theta),
    across the wind, while every constant error averages out. Perfect telemetry otherwise."""
    scn = load_scenario("ideal", ["duration_s=150", f"wind.steady.speed_mps={wind_mps}", "telemetry.heading_source=gps_course"])
    d = pd.DataFrame(run_scenario(scn, render=False).samples)
    u = d[d.used]
    bias = np.array([u.est_north_m.mean() - u.true_north_m.iloc[0], u.est_east_m.mean() - u.true_east_m.iloc[0]])
    th = np.linspace(0, 2 * np.pi, 3600, endpoint=False)  # UAV bearing from the target, clockwise orbit
    tangent = np.stack([-np.sin(th), np.cos(th)], 1)
    inward = -np.stack([np.cos(th), np.sin(th)], 1)  # the right-hand normal of a clockwise orbit
    to_deg = math.radians(scn.wind.steady.from_deg + 180)
    w = wind_mps * np.array([math.cos(to_deg), math.sin(to_deg)])
    crab = np.arcsin(inward @ w / scn.mission.airspeed_mps)
    expected = (-scn.mission.orbit.radius_m * crab[:, None] * tangent).mean(0)
    np.testing.assert_allclose(bias, expected, atol=0.1 * np.linalg.norm(expected))


@pytest.mark.parametrize("seed", [2, 4, 7])
def test_constant_biases_average_out_over_an_orbit(seed):
    """Per-run attitude and baro biases displace each estimate in a direction that turns with the orbit."""
    scn = load_scenario(
        "ideal",
        [
            "duration_s=100",
            "telemetry.heading_source=ahrs",
            "telemetry.attitude.static_deg.bias_sigma=4",
            "telemetry.baro_altitude_m.bias_sigma=6",
            f"seed={seed}",
        ],
    )
    m = compute_metrics(run_scenario(scn, render=False))
    assert m["raw"]["median_error_m"] > 5.0  # the biases are real ...
    assert m["estimators"]["true_average"]["final_error_m"] < 0.2 * m["raw"]["median_error_m"]  # ... and cancel
