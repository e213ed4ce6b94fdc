"""Moving targets: the truth at t, what the cameras see, cv_kalman in the closed loop, the
orbit following its prediction, the per-estimator metrics, and stationary runs untouched."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from localization.geometry import CameraIntrinsics, MountGeometry, geolocate, look_at_gimbal, project
from sim.config.errors import UavlocInputError
from sim.config.motion_spec import TargetMotionSpec
from sim.config.scenario import load_scenario
from sim.scene import load_scene
from sim.scene.motion import TargetMotion, TargetMotionConfig
from sim.world import frozen_config

REPO = Path(__file__).resolve().parents[1]
PLAIN = {"terrain": {"texture": {"kind": "plain", "shading": False}}, "objects": [], "scatter": [], "landscape": None}


def _motion(scene_name="flat_field", target=None, **spec):
    scene = load_scene(scene_name, {**PLAIN, "target": target or {"north_m": 10.0, "east_m": -20.0}})
    return TargetMotion(scene, frozen_config(TargetMotionConfig, TargetMotionSpec(**spec)), np.random.default_rng(3)), scene


# --- the truth as a function of time -----------------------------------------------------------


def test_constant_velocity_truth_is_analytic():
    m, scene = _motion(kind="constant_velocity", speed_mps=2.0, heading_deg=30.0)
    v = 2.0 * np.array([math.cos(math.radians(30.0)), math.sin(math.radians(30.0))])
    lift = scene.target.config.lift_m
    for t in (0.0, 1.7, 60.0, 239.9):
        want = np.array([10.0 + v[0] * t, -20.0 + v[1] * t, -lift])  # flat field: ground at 0
        np.testing.assert_allclose(m.position_ned_m(t), want, atol=1e-12)
        np.testing.assert_allclose(m.corners_ned_m(t)[:, :2], scene.target.corners_ned_m[:, :2] + v * t, atol=1e-12)
        np.testing.assert_allclose(m.translation_ned_m(t), [v[0] * t, v[1] * t, 0.0], atol=1e-12)
    np.testing.assert_allclose(m.velocity_ne_mps(50.0), v, atol=1e-9)


def test_moving_target_stays_on_the_terrain():
    m, scene = _motion("hilly", target={"north_m": 0.0, "east_m": 0.0}, kind="constant_velocity", speed_mps=5.0, heading_deg=100.0)
    for t in (0.0, 20.0, 45.0):
        p = m.position_ned_m(t)
        assert p[2] == pytest.approx(-float(scene.height_m(p[0], p[1])) - scene.target.config.lift_m, abs=1e-9)
        c = m.corners_ned_m(t)
        np.testing.assert_allclose(c[:, 2], -scene.height_m(c[:, 0], c[:, 1]) - scene.target.config.lift_m, atol=1e-9)


def test_waypoints_loop_and_stop():
    loop, _ = _motion(kind="waypoints", speed_mps=5.0, waypoints_ne_m=[(110.0, -20.0)], at_end="loop")
    np.testing.assert_allclose(loop.ne_m(10.0), [60.0, -20.0])  # 50 m along the first leg
    np.testing.assert_allclose(loop.ne_m(30.0), [60.0, -20.0])  # 150 m: 50 m back down the return leg
    np.testing.assert_allclose(loop.ne_m(40.0), [10.0, -20.0])  # back at the start, and round again
    np.testing.assert_allclose(loop.ne_m(50.0), [60.0, -20.0])
    stop, _ = _motion(kind="waypoints", speed_mps=5.0, waypoints_ne_m=[(110.0, -20.0), (110.0, 30.0)], at_end="stop")
    np.testing.assert_allclose(stop.ne_m(25.0), [110.0, 5.0])
    np.testing.assert_allclose(stop.ne_m(500.0), [110.0, 30.0])


def test_random_walk_is_seeded_capped_and_query_order_free():
    spec = dict(kind="random_walk", speed_mps=3.0, accel_sigma_mps2=1.0, radius_m=40.0)
    a, _ = _motion(**spec)
    b, _ = _motion(**spec)
    ts = np.arange(0.0, 300.0, 0.7)
    pa = np.array([a.ne_m(t) for t in ts])
    pb = np.array([b.ne_m(t) for t in ts[::-1]])[::-1]  # asked backwards: the same path
    np.testing.assert_array_equal(pa, pb)
    speed = np.linalg.norm(np.diff(np.array([a.ne_m(t) for t in np.arange(0, 300, 0.1)]), axis=0), axis=1) / 0.1
    assert speed.max() <= 3.0 + 1e-9 and speed.mean() > 0.5
    assert np.linalg.norm(pa - [10.0, -20.0], axis=1).max() < 40.0 + 3.0 * 2  # turned back beyond radius_m


def test_speed_limit_and_leaving_the_scene_are_input_errors():
    with pytest.raises(UavlocInputError, match="speed_mps"):
        load_scenario("moving_target", ["scene.target.motion.speed_mps=6"])
    from sim.world import build

    scn = load_scenario("moving_target", ["scene.target.motion.heading_deg=180"])  # south, off the field
    with pytest.raises(UavlocInputError, match="leaves the scene"):
        build(scn, render=False)


# --- the cameras see it where it is -------------------------------------------------------------


def test_analytic_camera_sees_the_target_where_it_is_at_capture():
    from sim.sensors.analytic_camera import AnalyticCamera

    m, scene = _motion(kind="constant_velocity", speed_mps=2.0, heading_deg=0.0)
    intr, mount = CameraIntrinsics(), MountGeometry()
    cam = AnalyticCamera(
        scene.target.center_ned_m, 2.0, intr, mount, 0.0, np.random.default_rng(0), corners_ned_m=scene.target.corners_ned_m, motion=m
    )
    t = 30.0
    where = m.position_ned_m(t)  # 60 m north of the start
    state = SimpleNamespace(pos_ned_m=where + np.array([-40.0, 30.0, -60.0]), euler_rad=np.radians([10.0, 3.0, 80.0]))
    gim = look_at_gimbal(where, state.pos_ned_m, state.euler_rad, mount)[0]
    frame = cam.capture(t, state, gim)
    assert frame.pixel_xy is not None
    np.testing.assert_allclose(frame.pixel_xy, [intr.ox_px, intr.oy_px], atol=1e-6)
    g = geolocate(frame.pixel_xy, state.pos_ned_m, state.euler_rad, gim, intr, mount, ground_down_m=where[2])
    np.testing.assert_allclose(g.target_ned_m[0], where, atol=1e-6)
    # at time 0 the same pointing misses the cloth by 60 m: it is not in the image centre any more
    start = cam.capture(0.0, state, gim)
    assert start.pixel_xy is None or np.linalg.norm(start.pixel_xy - [intr.ox_px, intr.oy_px]) > 50


@pytest.mark.render
def test_rendered_cloth_moves_with_the_target():
    from sim.sensors.camera import CameraRenderer
    from sim.sensors.rendered_camera import RenderedCamera

    m, scene = _motion(kind="constant_velocity", speed_mps=2.0, heading_deg=45.0)
    intr = CameraIntrinsics()
    with CameraRenderer(scene, intr) as r:
        cam = RenderedCamera(r, MountGeometry(), owns_renderer=False, motion=m)
        for t in (0.0, 40.0):
            where = m.position_ned_m(t)
            state = SimpleNamespace(pos_ned_m=where + np.array([-30.0, 20.0, -60.0]), euler_rad=np.radians([5.0, 2.0, 30.0]))
            gim = look_at_gimbal(where, state.pos_ned_m, state.euler_rad)[0]
            img = cam.capture(t, state, gim).image
            rr, gg, bb = (img[..., k].astype(int) for k in range(3))
            ys, xs = np.nonzero((rr > 150) & (gg < 80) & (bb < 80))
            assert len(xs) > 20
            want = project(where, state.pos_ned_m, state.euler_rad, gim, intr).pixel_xy[0]
            np.testing.assert_allclose([xs.mean(), ys.mean()], want, atol=1.0)
        RenderedCamera(r, MountGeometry(), owns_renderer=False)  # a stationary run: the cloth goes back
        assert r.target_offset_ned_m is None


def test_moved_cloth_mesh_is_draped_on_the_terrain():
    """Scene.target_mesh(offset): world vertices (vertex + offset) lie lift_m above the terrain under
    them, at the static vertices' north/east moved by the offset's; offset 0 is the static mesh."""
    scene = load_scene("hilly", {**PLAIN, "target": {"north_m": 40.0, "east_m": -60.0}})
    static = scene.target_mesh()
    lift = scene.target.config.lift_m
    np.testing.assert_array_equal(scene.target_mesh(np.zeros(3)).positions_ned_m, static.positions_ned_m)
    off = np.array([17.0, -23.0, -1.7])
    world = scene.target_mesh(off).positions_ned_m.astype(float) + off
    np.testing.assert_allclose(world[:, :2], static.positions_ned_m[:, :2].astype(float) + off[:2], atol=1e-4)
    ground = np.asarray(scene.terrain.height_m(world[:, 0], world[:, 1]), float)
    np.testing.assert_allclose(world[:, 2], -ground - lift, atol=1e-4)
    # on a slope a rigid translation would not lie on it: the test's offset is one that shows it
    rigid = static.positions_ned_m.astype(float) + off
    assert np.abs(rigid[:, 2] - (-ground - lift)).max() > 0.1


@pytest.mark.render
def test_rendered_moving_cloth_on_a_slope_is_the_cloth_placed_there():
    """A cloth moved on the hills renders as the scene's own cloth placed at the moved centre (a second
    scene, draped by the scene builder): the same depth on the cloth, the same red pixels."""
    from sim.sensors.camera import CameraRenderer

    start, moved = {"north_m": 40.0, "east_m": -60.0}, {"north_m": 57.0, "east_m": -83.0}
    a, b = (load_scene("hilly", {**PLAIN, "target": t}) for t in (start, moved))
    off = b.target.center_ned_m - a.target.center_ned_m  # (what TargetMotion.translation_ned_m gives)
    assert abs(off[2]) > 0.5  # the hills: the centre's ground moved
    intr = CameraIntrinsics(320, 240, 900.0, 900.0, 160.0, 120.0)  # zoomed in: the cloth ~40 px across
    where = b.target.center_ned_m
    pos = where + np.array([-25.0, 15.0, -45.0])
    att = np.radians([4.0, 2.0, 20.0])
    gim = look_at_gimbal(where, pos, att)[0]
    with CameraRenderer(a, intr) as ra, CameraRenderer(b, intr) as rb:
        ra.set_target_offset(off)
        img_a, depth_a = ra.render_depth(pos, att, gim)
        img_b, depth_b = rb.render_depth(pos, att, gim)
    red_a, red_b = ((i[..., 0] > 150) & (i[..., 1] < 80) for i in (img_a, img_b))
    assert red_b.sum() > 300
    assert (red_a != red_b).sum() <= 0.02 * red_b.sum()  # float32 vertices: at most a rim of pixels
    both = red_a & red_b
    np.testing.assert_allclose(depth_a[both], depth_b[both], rtol=1e-4)


# --- the closed loop ---------------------------------------------------------------------------


DURATION_S = 80.0


@pytest.fixture(scope="module")
def moving_run(tmp_path_factory):
    """moving_target (2 m/s north) for 80 s, analytic camera, with triangulation beside the filters."""
    from sim.loop import simulate
    from sim.output.run_folder import write_outputs
    from sim.world import build

    d = tmp_path_factory.mktemp("moving")
    (d / "s.yaml").write_text(
        f"base: {REPO / 'scenarios' / 'moving_target.yaml'}\nname: moving_test\n"
        "estimators:\n  - {name: true_average, kind: true_average}\n"
        "  - {name: cv_kalman, kind: cv_kalman, params: {q_mps2: 0.01}}\n"
        "  - {name: triangulation, kind: triangulation}\n"
    )
    scn = load_scenario(d / "s.yaml", [f"duration_s={DURATION_S}", "seed=2"])
    c = build(scn, render=False)
    res = simulate(c)
    metrics = write_outputs(res, d)
    return SimpleNamespace(c=c, res=res, metrics=metrics, df=pd.read_csv(d / "samples.csv"), dir=d)


def test_cv_kalman_tracks_and_the_true_average_lags(moving_run):
    r, df, m = moving_run.res, moving_run.df, moving_run.metrics
    assert r.termination == "duration"
    motion = moving_run.c.target_motion
    # samples.csv: the truth at each row's capture time, and at t_s (when the estimates were made)
    for col, t in (("true_", "capture_t_s"), ("true_now_", "t_s")):
        want = np.array([motion.position_ned_m(x) for x in df[t]])
        np.testing.assert_allclose(df[[f"{col}north_m", f"{col}east_m", f"{col}down_m"]], want, atol=2e-6)
    assert m["estimators"]["cv_kalman"]["final_error_m"] < 6.0
    # the average of a target moving at v since the first used sample is about v * elapsed / 2 behind
    used = df[df.used.astype(bool)]
    lag_expected = 2.0 * (df.t_s.iloc[-1] - used.t_s.iloc[0]) / 2.0
    last = df.iloc[-1]
    lag_north = last.true_now_north_m - last.true_average_north_m
    assert lag_north == pytest.approx(lag_expected, rel=0.15)
    assert m["estimators"]["true_average"]["final_error_m"] > 5 * m["estimators"]["cv_kalman"]["final_error_m"]


def test_orbit_centre_and_gimbal_guess_follow_the_prediction(moving_run):
    c, r = moving_run.c, moving_run.res
    t_end = r.sim_time_s
    centre = c.mission.orbit_center_ne_m
    truth = c.target_motion.ne_m(t_end)
    assert np.linalg.norm(centre - truth) < 8.0  # moved with the target ...
    assert np.linalg.norm(centre - c.target_motion.start_ned_m[:2]) > 2.0 * t_end - 30.0  # ... ~160 m from its start
    est = c.station.estimators["cv_kalman"]
    for t in (t_end, t_end + 5.0):  # the tracker's guess when the target is lost: the same prediction, at t
        np.testing.assert_allclose(c.station._predicted_center(t)[:2], est.estimate(t)[:2])
    assert c.station._predicted_center(t_end + 5.0)[0] > c.station._predicted_center(t_end)[0] + 5.0


def test_thesis_centre_estimators_do_not_predict(moving_run):
    from sim.ground.station import GroundStation

    st = moving_run.c.station
    fake = SimpleNamespace(estimators=st.estimators, center_estimator="true_average")
    assert GroundStation._predicted_center(fake, 10.0) is None


def test_metrics_blocks_have_the_new_keys_and_rms_recomputes(moving_run):
    m, df, r = moving_run.metrics, moving_run.df, moving_run.res
    assert json.loads((moving_run.dir / "metrics.json").read_text()) == m
    for name, block in m["estimators"].items():
        assert {"final_error_m", "error_m_after", "rms_error_m", "estimate_ned_m", "error_3d_m"} <= set(block)
        late = df.loc[df.t_s >= r.sim_time_s / 2, f"{name}_err_m"].dropna()
        assert block["rms_error_m"] == pytest.approx(float(np.sqrt(np.mean(late**2))), abs=1e-5)
        last = df.dropna(subset=[f"{name}_north_m"]).iloc[-1]
        np.testing.assert_allclose(block["estimate_ned_m"][:2], [last[f"{name}_north_m"], last[f"{name}_east_m"]], atol=1e-6)
        assert block["final_error_m"] == pytest.approx(df[f"{name}_err_m"].dropna().iloc[-1], abs=1e-6)
    assert m["estimators"]["true_average"]["error_3d_m"] is None  # flat-ground estimators: no height
    tri = m["estimators"]["triangulation"]
    last = df.iloc[-1]
    p = np.array(tri["estimate_ned_m"])
    truth = np.array([last.true_now_north_m, last.true_now_east_m, last.true_now_down_m])
    assert tri["error_3d_m"] == pytest.approx(float(np.linalg.norm(p - truth)), abs=1e-5)
    assert tri["error_3d_m"] >= tri["final_error_m"] - 1e-9


def test_stationary_scenarios_are_untouched():
    from sim.loop import simulate
    from sim.output.run_folder import samples_frame
    from sim.world import build

    c = build(load_scenario("thesis_orbit", ["duration_s=15"]), render=False)
    assert not c.target_motion.moving and c.scoring.motion is None and c.camera.motion is None
    df = samples_frame(simulate(c))
    assert len(df) and "true_now_north_m" not in df
    np.testing.assert_array_equal(
        df[["true_north_m", "true_east_m", "true_down_m"]].to_numpy(), np.tile(c.scene.target.center_ned_m, (len(df), 1))
    )
