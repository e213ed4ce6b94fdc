"""Crashed flights are not results, the analytic camera sees only what the rendered one can,
and the error-world options (telemetry models, faults) run from a scenario's keys."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim.cli import main as cli_main
from sim.config.scenario import load_scenario
from sim.loop import envelope_failure, run_scenario
from sim.output.run_folder import compute_metrics


@pytest.mark.parametrize("seed", [1, 2])
def test_a_flight_into_the_hills_ends_in_ground_contact_before_any_sample_below_the_terrain(seed):
    from sim.world import build_scene

    scn = load_scenario(
        "hilly", [f"seed={seed}", "duration_s=120", "mission.altitude_m=6", "mission.orbit.radius_m=120"]
    )  # starts at 60 m, descends into the hills
    res = run_scenario(scn, render=False)
    assert res.termination.startswith("ground_contact"), res.termination
    assert envelope_failure(res.termination) and res.sim_time_s < 120
    scene = build_scene(scn)
    assert res.samples, "it saw the target before it hit the hill"
    for row in res.samples:  # every sample was taken above the terrain under the aircraft
        ground = scene.height_m(row["true_uav_north_m"], row["true_uav_east_m"])
        assert row["true_altitude_m"] - ground > scn.envelope.min_height_above_terrain_m - 1.0
    m = compute_metrics(res)
    assert m["flight_failed"] is True and m["termination"] == res.termination


def test_an_orbit_in_a_wind_stronger_than_the_airspeed_is_not_held(tmp_path):
    out = tmp_path / "run"
    rc = cli_main(
        [
            "run",
            "thesis_orbit",
            "--no-render",
            "--duration",
            "120",
            "--quiet",
            "--no-plots",
            "--no-recording",
            "--out",
            str(out),
            "--set",
            "wind.steady.speed_mps=16",
        ]
    )
    m = json.loads((out / "metrics.json").read_text())
    assert rc == 3, m["termination"]
    assert m["termination"].split(":")[0] in ("orbit_not_held", "left_scene")
    assert m["flight_failed"] is True


def test_a_normal_thesis_flight_is_not_stopped():
    res = run_scenario(load_scenario("thesis_orbit", ["duration_s=60"]), render=False)
    assert res.termination == "duration"


def test_the_analytic_camera_does_not_see_a_cloth_too_small_to_detect():
    from localization.geometry import look_at_gimbal
    from sim.sensors.analytic_camera import AnalyticCamera
    from sim.world import build_scene, detector_config_of, intrinsics_of, mount_of

    scn = load_scenario("thesis_orbit")
    scene = build_scene(scn)
    target = np.asarray(scene.target.center_ned_m, float)
    cam = AnalyticCamera(
        target,
        scn.scene.target.size_m,
        intrinsics_of(scn),
        mount_of(scn),
        0.0,
        np.random.default_rng(0),
        corners_ned_m=scene.target.corners_ned_m,
        detector_config=detector_config_of(scn).detection,
    )

    class S:
        def __init__(self, pos):
            self.pos_ned_m, self.euler_rad = np.asarray(pos, float), np.zeros(3)

    seen = {}
    for range_m in (80.0, 200.0, 300.0, 1000.0, 5000.0):
        st = S(target + [-range_m * 0.8, 0.0, -0.6 * range_m])
        gim = look_at_gimbal(target, st.pos_ned_m, st.euler_rad)[0]
        seen[range_m] = cam.capture(0.0, st, gim).pixel_xy is not None
    # fx 500 px, a 2 m cloth seen at sin(depression) 0.6: (1000 px m / range)^2 x 0.6 px of area, against
    # min_area_px 12: 94 px at 80 m, 15 px at 200 m (detected), 6.7 px at 300 m, 0.6 px at 1 km (not;
    # the rendered camera + detector: 91, 15, 6 red pixels at 80, 200, 300 m, detected at 80 and 200)
    assert seen == {80.0: True, 200.0: True, 300.0: False, 1000.0: False, 5000.0: False}, seen
    assert cam.dropped["detector_limits"] == 3  # 300 m, 1 km, 5 km


def test_a_cloth_behind_a_building_is_occluded_for_the_analytic_camera():
    from sim.scene.raycast import SceneRaycaster
    from sim.world import build_scene

    scene = build_scene(load_scenario("thesis_orbit"))
    rc = SceneRaycaster(scene)
    objs = [m for m in scene.object_meshes() if "building" in m.name]
    assert objs, [m.name for m in scene.object_meshes()]
    b = objs[0].positions_ned_m
    centre = b.mean(axis=0)
    top = b[:, 2].min()
    behind = centre + [0.0, (b[:, 1].max() - b[:, 1].min()) * 0.5 + 3.0, -top * 0]  # just east of it, on the ground
    behind[2] = -scene.height_m(behind[0], behind[1])
    cam_low = centre - [0.0, 60.0, 0.0]
    cam_low[2] = top + 0.5 * (behind[2] - top)  # below the roof, west of the building: looks through it
    cam_high = behind + [0.0, 0.0, -200.0]  # straight above the point
    assert not rc.visible(cam_low, behind[None])[0]
    assert rc.visible(cam_high, behind[None])[0]


@pytest.mark.parametrize("model", ["process", "sensors"])
def test_telemetry_models_run_from_the_scenario(model):
    res = run_scenario(load_scenario("thesis_orbit", ["duration_s=40", f"telemetry.model={model}"]), render=False)
    m = compute_metrics(res)
    assert res.termination == "duration" and m["detections"] > 100
    assert m["estimators"]["true_average"]["final_error_m"] < 40


def test_faults_from_the_scenario_are_counted_in_the_metrics():
    over = [
        "duration_s=40",
        "faults.detection.drop_probability_per_frame=0.3",
        "faults.video_link.frame_drop_probability_per_frame=0.2",
        "faults.gps.outage_windows_s=[{start_s: 10, duration_s: 5}]",
    ]
    res = run_scenario(load_scenario("thesis_orbit", over), render=False)
    m = compute_metrics(res)
    c = m["faults"]["counts"]
    assert c["frames_dropped_out"] > 0 and c["frames_dropped"] > 0 and c["gps_fixes_lost"] == 5
    assert 0.1 < c["frames_dropped"] / m["frames"] < 0.3
    assert any(e["text"].startswith("fault") for e in m["events"])
    assert np.isfinite(m["estimators"]["true_average"]["final_error_m"])


def test_occlusion_is_counted_and_logged_by_the_analytic_camera():
    from localization.geometry import look_at_gimbal
    from sim.scene.raycast import SceneRaycaster
    from sim.sensors.analytic_camera import AnalyticCamera
    from sim.world import build_scene, intrinsics_of, mount_of

    scn = load_scenario("thesis_orbit")
    scene = build_scene(scn)
    b = next(m for m in scene.object_meshes() if "building" in m.name).positions_ned_m
    target = b.mean(axis=0) + [0.0, (b[:, 1].max() - b[:, 1].min()) * 0.5 + 3.0, 0.0]
    target[2] = -scene.height_m(target[0], target[1]) - 0.02
    cam = AnalyticCamera(target, 2.0, intrinsics_of(scn), mount_of(scn), 0.0, np.random.default_rng(0), raycaster=SceneRaycaster(scene))

    class S:
        def __init__(self, pos):
            self.pos_ned_m, self.euler_rad = np.asarray(pos, float), np.zeros(3)

    low = S(target + [0.0, -70.0, -0.5 * float(-b[:, 2].max())])  # west of the building, below its roof
    high = S(target + [-40.0, 0.0, -60.0])  # north-west and high: over the roof
    seen = [
        cam.capture(t, st, look_at_gimbal(target, st.pos_ned_m, st.euler_rad)[0]).pixel_xy is not None
        for t, st in ((1.0, high), (2.0, low), (3.0, low), (4.0, high))
    ]
    assert seen == [True, False, False, True]
    assert cam.dropped["occluded"] == 2
    assert [e[0] for e in cam.drain_events()] == [2.0, 4.0] and cam.drain_events() == []
