"""scenarios/kestrel_2005.yaml flies; `uavloc budget` writes its table and chart and its runs make sense."""

from __future__ import annotations

import math

import pandas as pd

from sim.config.scenario import load_scenario
from sim.experiments.budget import SOURCES, budget_cases, run_budget, sources_for, write_outputs
from sim.loop import run_scenario
from sim.output.run_folder import compute_metrics


def test_kestrel_2005_validates_and_a_30_s_run_has_finite_figures():
    scn = load_scenario("kestrel_2005", ["duration_s=30"])
    assert scn.telemetry.model == "sensors" and scn.telemetry.sensors.heading == "gps_course"
    assert any(scn.gimbal.mount_misalignment_deg) and scn.camera.calibration_error.any
    assert scn.camera.distortion.lens_distorts and not scn.camera.distortion.station_undistorts
    assert scn.telemetry.latency_s > 0 and scn.telemetry.clock.any
    m = compute_metrics(run_scenario(scn, render=False))
    # few samples are used: with 0.2 s latency (one frame at 5 Hz) the tracker rings and most frames are
    # flagged gimbal_settling (docs/sensors.md, kestrel_2005 budget notes)
    assert m["termination"] == "duration" and m["samples_used"] > 15
    for name, f in m["estimators"].items():
        assert math.isfinite(f["final_error_m"]), name
    assert math.isfinite(m["raw"]["median_error_m"])


def test_every_source_row_validates_on_kestrel():
    scn = load_scenario("kestrel_2005")
    table = sources_for(scn)
    assert {
        "gps",
        "baro",
        "gyro",
        "accel",
        "pitot",
        "wind_crab",
        "latency",
        "calibration",
        "distortion",
        "mount",
        "clock",
        "gimbal_bias",
        "pixel_noise",
    } <= set(table)
    for case in budget_cases(table):
        load_scenario("kestrel_2005", list(case.overrides))  # raises on a bad key
    for row in SOURCES["table_4_1"].values():
        load_scenario("thesis_orbit", list(row))


def test_budget_tiny_case_writes_files_and_only_and_all_but_go_the_expected_way(tmp_path):
    # 5 m/s crosswind with GPS course as heading: the crab angle is a large source; pixel noise a small one
    table = {"wind_crab": SOURCES["common"]["wind_crab"], "pixel_noise": SOURCES["common"]["pixel_noise"]}
    res = run_budget("thesis_orbit", seeds=1, duration_s=20.0, fixed=("wind.steady.speed_mps=5",), table=table)
    paths = write_outputs(res, tmp_path, "tiny")
    for p in paths.values():
        assert p.is_file() and p.stat().st_size > 0
    df = pd.read_csv(paths["csv"]).set_index("source")
    assert list(df.index) == ["(all)", "(none)", "wind_crab", "pixel_noise"]
    assert df.loc["wind_crab", "only_mean_m"] > df.loc["pixel_noise", "only_mean_m"] + 2.0
    assert df.loc["wind_crab", "all_but_mean_m"] + 2.0 < df.loc["pixel_noise", "all_but_mean_m"]
    assert df.loc["wind_crab", "only_mean_m"] > df.loc["wind_crab", "all_but_mean_m"]
    assert "only this source on" in paths["md"].read_text()
