"""The scenario's ``localization`` section: wind estimation with crab correction, the terrain
ground model, and that neither changes anything when off (tests/test_golden.py holds the
default results to the digit)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from localization.terrain import HeightGrid, TerrainStatus
from localization.wind import wind_from_meteo
from sim.config.scenario import ErrorSourceSpec, TelemetrySpec, load_scenario
from sim.ground.geolocator import TerrainGeolocator, terrain_geolocation
from sim.loop import run_scenario, simulate
from sim.output.run_folder import compute_metrics, samples_frame
from sim.sensors.telemetry import TelemetryConfig, TelemetryModel
from sim.world import build, frozen_config


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def test_new_streams_leave_the_old_ones_alone():
    for seed in (0, 1, 12345):
        old = np.random.SeedSequence(seed).spawn(5)
        new = np.random.SeedSequence(seed).spawn(8)[:5]
        for a, b in zip(old, new):
            assert np.array_equal(np.random.default_rng(a).random(4), np.random.default_rng(b).random(4))


def test_air_data_errors_do_not_disturb_the_telemetry_stream():
    base = load_scenario("thesis_orbit").telemetry
    noisy = base.model_copy(update={
        "airspeed_mps": base.airspeed_mps.model_copy(update={"noise_sigma": 0.5, "bias_sigma": 0.3, "scale_error": 0.05}),
        "gps": base.gps.model_copy(update={"velocity_mps": ErrorSourceSpec(noise_sigma=0.2, bias_sigma=0.1)}),
    })  # aligned by hand # fmt: skip
    noisy = TelemetrySpec.model_validate(noisy.model_dump())

    class S:
        def __init__(self, t):
            self.t_s, self.pos_ned_m, self.vel_ned_mps = t, np.array([13.0 * t, 0, -60]), np.array([13.0, 1.0, 0])
            self.euler_rad, self.omega_body_rps, self.airspeed_mps = np.array([0.1, 0.02, 0.3]), np.zeros(3), 13.0

    a = TelemetryModel(frozen_config(TelemetryConfig, base), np.random.default_rng(4), np.random.default_rng(9))
    b = TelemetryModel(frozen_config(TelemetryConfig, noisy), np.random.default_rng(4), np.random.default_rng(9))
    for k in range(30):
        ra, rb = a.sample(S(0.1 * k), [0, 0]), b.sample(S(0.1 * k), [0, 0])
        # the telemetry Generator's draws (baro, roll, pitch; GPS position noise) are the same
        assert ra.pos_ned_m[2] == rb.pos_ned_m[2] and np.array_equal(ra.att_rad[:2], rb.att_rad[:2])
        assert np.array_equal(ra.gps_fix_ne_m, rb.gps_fix_ne_m)
        assert ra.airspeed_mps == 13.0 and np.array_equal(ra.gps_vel_ne_mps, [13.0, 1.0])
        assert rb.airspeed_mps != 13.0 and not np.array_equal(rb.gps_vel_ne_mps, [13.0, 1.0])


def test_known_wind_is_recovered_in_closed_loop():
    scn = load_scenario("crosswind", [
        "seed=2", "duration_s=60", "localization.wind=estimate",
        "telemetry.airspeed_mps.noise_sigma=0.3", "telemetry.airspeed_mps.bias_sigma=0.2",
        "telemetry.airspeed_mps.scale_error=0.04", "telemetry.gps.velocity_mps.noise_sigma=0.15",
    ])  # aligned by hand # fmt: skip
    res = run_scenario(scn, render=False)
    m = compute_metrics(res)
    w = m["wind"]
    assert w["true_ne_mps"] == pytest.approx(list(wind_from_meteo(5.0, 270.0)), abs=1e-6)
    assert w["error_mps"] is not None and w["error_mps"] < 0.35, w
    assert w["determined_t_s"] < 35.0
    # k absorbs the pitot scale error (and its bias, roughly): |v_g - w| = k Va_measured
    assert w["airspeed_scale"] == pytest.approx(1 / 1.04, abs=0.03)
    df = samples_frame(res)
    assert {"wind_north_mps", "wind_east_mps", "airspeed_scale"} <= set(df.columns)


def _heading_errors(overrides):
    """|reported heading - true yaw| (rad) per frame the station handled after 30 s."""
    c = build(load_scenario("crosswind", ["seed=1", "duration_s=70", *overrides]), render=False)
    true_yaw = {}
    sample = c.telemetry.sample

    def spy(state, gimbal_cmd):
        rec = sample(state, gimbal_cmd)
        true_yaw[rec.t_s] = float(state.euler_rad[2])
        return rec

    object.__setattr__(c.telemetry, "sample", spy)
    simulate(c)
    log = [(t, used) for t, _, used in c.station.heading_log if t > 30.0]
    return np.abs(_wrap(np.array([h - true_yaw[t] for t, h in log])))


def test_crab_correction_removes_most_of_the_gps_course_heading_error():
    without = _heading_errors([])
    with_est = _heading_errors(["localization.wind=estimate"])
    # 5 m/s across 13 m/s: the crab angle reaches asin(5/13) = 22.6 deg
    assert math.degrees(np.sqrt(np.mean(without**2))) > 8.0
    assert np.sqrt(np.mean(with_est**2)) < 0.25 * np.sqrt(np.mean(without**2))
    # what is left is mostly the nose's yaw off the air velocity in the banked turn (about
    # pitch x tan(bank) = 3 deg; localization.yaw_from_bank adds it) and the prediction between fixes
    assert math.degrees(np.median(with_est)) < 4.0


def test_terrain_ground_model_over_hills():
    flat = compute_metrics(run_scenario(load_scenario("hilly", ["seed=1", "duration_s=60"]), render=False))
    terr_res = run_scenario(load_scenario("hilly", ["seed=1", "duration_s=60", "localization.ground=terrain"]), render=False)
    terr = compute_metrics(terr_res)
    assert terr["raw"]["median_error_m"] < 0.5 * flat["raw"]["median_error_m"]
    df = samples_frame(terr_res)
    assert "est_down_m" in df.columns
    ok = df["ray_status"] == 0
    # the terrain points lie on the hills (the target's ground is well above the home datum)
    assert np.nanmedian(np.abs(df.loc[ok, "est_down_m"] - df.loc[ok, "true_down_m"])) < 3.0
    assert (df.loc[ok, "lambda_m"] > 0).all()


def test_ray_that_leaves_the_map_is_flagged_not_guessed():
    from localization.geometry import geolocate

    grid = HeightGrid.from_flat((0.0, 100.0, 0.0, 100.0), 5.0, height_m=-10.0)
    # camera at 60 m over the map's middle looking 60 deg below the horizon (hits at ~40 m, inside)
    # and 10 deg below (would hit ~400 m away, beyond the map's edge)
    inside = geolocate([320, 240], [50.0, 50.0, -60.0], [0, 0, 0], [0, math.radians(60)])
    outside = geolocate([320, 240], [50.0, 50.0, -60.0], [0, 0, 0], [0, math.radians(10)])
    g_in, g_out = terrain_geolocation(inside, grid), terrain_geolocation(outside, grid)
    assert g_in.status[0] == TerrainStatus.OK and g_in.target_ned_m[0, 2] == pytest.approx(10.0)
    assert g_in.lam_m[0] == pytest.approx(70.0 / math.sin(math.radians(60)))  # depth = range on the axis
    assert g_out.status[0] == TerrainStatus.LEFT_MAP
    assert np.isnan(g_out.target_ned_m).all() and np.isnan(g_out.lam_m).all()


def test_frames_beyond_the_map_are_never_used_in_closed_loop():
    c = build(load_scenario("hilly", ["seed=1", "duration_s=25", "localization.ground=terrain"]), render=False)
    # a map that covers only a patch far from the orbit: every ray starts off the map
    st = c.station
    st.geolocator = TerrainGeolocator(st.intr, st.mount, HeightGrid.from_flat((300.0, 350.0, 300.0, 350.0), 5.0))
    res = simulate(c)
    df = samples_frame(res)
    assert len(df) > 20
    assert (df["ray_status"] == int(TerrainStatus.LEFT_MAP)).all()
    assert not df["used"].any() and df["est_north_m"].isna().all()
    assert all(v["final_error_m"] is None for v in compute_metrics(res)["estimators"].values())


def test_defaults_add_no_columns_and_no_wind_block():
    res = run_scenario(load_scenario("thesis_orbit", ["seed=1", "duration_s=15"]), render=False)
    assert "wind" not in compute_metrics(res)
    assert not {"wind_north_mps", "est_down_m"} & set(samples_frame(res).columns)
