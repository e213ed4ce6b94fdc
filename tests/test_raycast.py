"""Occlusion ray casts against an independent expectation and the rendered depth; analytic detectability
against the rendered camera + detect_target."""

import time

import numpy as np
import pytest

from sim.scene import load_scene
from sim.scene.raycast import SceneRaycaster, analytic_detectable

FLAT = {"terrain": {"texture": {"kind": "plain", "shading": False}}, "scatter": []}


@pytest.fixture(scope="module")
def building_scene():
    return load_scene(
        "flat_field",
        {**FLAT, "objects": [{"kind": "building", "north_m": 30.0, "east_m": 0.0, "size_m": [10.0, 10.0, 8.0], "yaw_deg": 0.0}]},
    )


@pytest.fixture(scope="module")
def hilly():
    return load_scene("hilly")


def test_point_behind_a_building_is_occluded_in_the_open_visible(building_scene):
    rc = SceneRaycaster(building_scene)
    cam = np.array([0.0, 0.0, -5.0])  # 5 m up, looking north at a building 25..35 m north, 8 m tall
    pts = np.array(
        [
            [50.0, 0.0, 0.0],  # behind the building, on the ground
            [50.0, 0.0, -5.0],  # behind, at camera height
            [50.0, 20.0, 0.0],  # off to the side, in the open
            [20.0, 0.0, 0.0],  # in front of the building
            [50.0, 0.0, -40.0],  # high above the roof's line
            [25.0, 0.0, -3.0],  # on the near wall (the end tolerance keeps the wall from hiding it)
        ]
    )
    assert rc.visible(cam, pts).tolist() == [False, False, True, True, True, True]
    # the building is taller than the eye: every ground point past it along the axis is hidden
    n = np.linspace(36, 200, 50)
    assert not rc.visible(cam, np.stack([n, np.zeros_like(n), np.zeros_like(n)], 1)).any()
    # a point at height h, 60 m north, is visible iff above the line from the eye over the near roof edge
    h = np.linspace(0, 40, 81)
    pts = np.stack([np.full_like(h, 60.0), np.zeros_like(h), -h], 1)
    expected = h > 5.0 + (8.25 - 5.0) * 60.0 / 24.8  # the roof slab is 0.25 m, 4 % wider (to 24.8 m)
    got = rc.visible(cam, pts)
    assert (got == expected).mean() >= 0.97 and got[-1] and not got[0]


def test_terrain_occlusion_matches_a_fine_march(hilly):
    rc = SceneRaycaster(hilly)
    rng = np.random.default_rng(3)
    cam = np.array([-150.0, 120.0, -float(hilly.height_m(-150.0, 120.0)) - 15.0])  # low: many hidden points
    n, e = rng.uniform(-500, 500, 400), rng.uniform(-500, 500, 400)  # also beyond the grid (edge extension)
    pts = np.stack([n, e, -hilly.height_m(n, e) - 0.3], 1)
    clear = rc.terrain_clearance_m(cam, pts)
    s = np.linspace(0, 1, 20001)[None, :]  # 5 cm steps on 1 km
    q = cam + s[..., None] * (pts - cam)[:, None, :]
    march = (-q[..., 2] - hilly.height_m(q[..., 0], q[..., 1])).min(axis=1)
    assert np.all(clear <= march + 1e-9)  # the exact minimum is never above a sampled one
    assert np.abs(clear - march).max() < 0.05
    assert 0.2 < (clear < 0).mean() < 0.9


def test_cost_per_ray(hilly):
    rc = SceneRaycaster(hilly)
    rng = np.random.default_rng(0)
    n, e = rng.uniform(-400, 400, 2000), rng.uniform(-400, 400, 2000)
    pts = np.stack([n, e, -hilly.height_m(n, e)], 1)
    t0 = time.perf_counter()
    rc.visible(np.array([0.0, 0.0, -80.0]), pts)
    per_ray_ms = (time.perf_counter() - t0) / len(pts) * 1e3
    print(f"ray cast cost: {per_ray_ms:.3f} ms per ray (hilly, 257^2 grid, {len(rc._objects)} objects)")
    assert per_ray_ms < 2.0


@pytest.mark.render
def test_visibility_agrees_with_the_rendered_depth(hilly):
    from localization.geometry import CameraIntrinsics, R_cam_from_ned, camera_center_ned, look_at_gimbal
    from sim.sensors.camera import CameraRenderer

    k = CameraIntrinsics()
    rc = SceneRaycaster(hilly)
    rng = np.random.default_rng(11)
    tgt = hilly.target.center_ned_m
    views = [
        (tgt + np.array([-120.0, -150.0, -30.0]), np.radians([0.0, 0.0, 45.0])),
        (tgt + np.array([60.0, 200.0, -25.0]), np.radians([10.0, 3.0, 250.0])),
        (tgt + np.array([-50.0, 0.0, -45.0]), np.radians([20.0, 2.0, 270.0])),
    ]
    agree, total = 0, 0
    with CameraRenderer(hilly, k) as cam:
        for pos, att in views:
            gim = look_at_gimbal(tgt, pos, att)[0]
            _, depth = cam.render_depth(pos, att, gim)
            x, y = rng.integers(0, k.width_px, 150), rng.integers(0, k.height_px, 150)
            z = depth[y, x]
            ok = np.isfinite(z) & (z < 2000.0)
            x, y, z = x[ok], y[ok], z[ok]
            ray_c = np.stack([-(y - k.oy_px) / k.fy_px, (x - k.ox_px) / k.fx_px, np.ones_like(z)], -1)
            c = camera_center_ned(pos, att, gim)[0]
            ray = ray_c @ R_cam_from_ned(att, gim)[0]
            near = rc.visible(c, c + 0.97 * z[:, None] * ray)  # in front of the first surface: visible
            far = rc.visible(c, c + 1.03 * z[:, None] * ray + 0.3 * ray / np.linalg.norm(ray, axis=1)[:, None])
            agree += near.sum() + (~far).sum()
            total += 2 * len(z)
    print(f"ray cast vs rendered depth: {agree}/{total} = {100 * agree / total:.1f} % agree")
    assert total > 600 and agree / total >= 0.98


# --- analytic detectability -----------------------------------------------------------------------


def test_analytic_detectable_rules():
    sq = lambda cx, cy, h: np.array([[cx - h, cy - h], [cx + h, cy - h], [cx + h, cy + h], [cx - h, cy + h]])  # noqa: E731 (a local shorthand)
    assert analytic_detectable(sq(320, 240, 10), 640, 480)  # 400 px square in the middle
    assert not analytic_detectable(sq(320, 240, 1.5), 640, 480)  # 9 px < 12
    assert analytic_detectable(sq(320, 240, 1.8), 640, 480)  # 13 px, 3.6 px wide
    assert not analytic_detectable(sq(320, 240, 10), 640, 480, max_area_px=300)
    assert not analytic_detectable(sq(5, 240, 10), 640, 480)  # reaches column 0: touches the border
    assert analytic_detectable(sq(5, 240, 10), 640, 480, reject_border=False)  # 15.5 x 20 visible
    assert not analytic_detectable(sq(-15, 240, 10), 640, 480, reject_border=False)  # all outside
    thin = np.array([[300, 240], [340, 240], [340, 242], [300, 242]], float)  # 80 px but 2 px wide
    assert not analytic_detectable(thin, 640, 480)
    long = np.array([[300, 240], [350, 240], [350, 250], [300, 250]], float)  # aspect 5
    assert not analytic_detectable(long, 640, 480)
    assert not analytic_detectable(sq(320, 240, 10), 640, 480, in_front=np.array([True, True, False, True]))


@pytest.mark.render
def test_analytic_detectable_agrees_with_render_and_detector():
    from localization.detection import DetectorConfig, detect_target
    from localization.geometry import CameraIntrinsics, look_at_gimbal, project
    from sim.sensors.camera import CameraRenderer

    scene = load_scene("flat_field", {**FLAT, "objects": []})
    k = CameraIntrinsics()
    cfg = DetectorConfig()
    rng = np.random.default_rng(2024)
    tgt = scene.target.center_ned_m
    corners = scene.target.corners_ned_m
    results = []
    with CameraRenderer(scene, k) as cam:
        for _ in range(400):
            rng_m = np.exp(rng.uniform(np.log(25.0), np.log(5000.0)))  # 25 m .. 5 km
            az = rng.uniform(0, 2 * np.pi)
            alt = rng.uniform(20.0, 250.0)
            pos = tgt + np.array([rng_m * np.cos(az), rng_m * np.sin(az), -alt])
            att = np.radians([rng.uniform(-30, 30), rng.uniform(-5, 10), rng.uniform(0, 360)])
            gim = look_at_gimbal(tgt, pos, att)[0]
            # off-axis by up to the half field of view, so many clothes land near or across the borders
            gim = gim + np.radians(rng.uniform(-40, 40, 2)) * np.array([1.0, 0.8])
            proj = project(corners, pos, att, gim, k)
            analytic = analytic_detectable(
                proj.pixel_xy,
                k.width_px,
                k.height_px,
                min_area_px=cfg.min_area_px,
                max_area_px=cfg.max_area_px,
                reject_border=True,
                in_front=proj.in_front,
            )
            det = detect_target(cam.render(pos, att, gim), cfg)
            rendered = det is not None and not det.touches_border
            px = proj.pixel_xy
            near_border = np.all(proj.in_front) and (px.min() < 15 or px[:, 0].max() > k.width_px - 15 or px[:, 1].max() > k.height_px - 15)
            results.append((analytic, rendered, rng_m, near_border))
    a = np.array([r[0] for r in results])
    r = np.array([r[1] for r in results])
    far = np.array([r[2] for r in results]) > 1000
    border = np.array([r[3] for r in results])
    agree = (a == r).mean()
    print(
        f"analytic vs rendered detectability: {100 * agree:.1f} % agree over {len(a)} poses "
        f"({r.sum()} detected, {border.sum()} near a border, {far.sum()} beyond 1 km)"
    )
    assert r.sum() >= 60 and (~r).sum() >= 60 and border.sum() >= 30 and far.sum() >= 80
    assert agree >= 0.98
    assert not r[far].any() and not a[far].any()  # a 2 m cloth is far below 12 px beyond 1 km


def test_scenes_of_one_geometry_share_a_raycaster_and_others_do_not():
    from sim.scene import load_scene
    from sim.scene.raycast import SceneRaycaster, raycaster_for

    a = load_scene("flat_field")
    b = load_scene("flat_field", overrides={"target": {"size_m": 3.0, "color_rgb": [0.9, 0.1, 0.1]}})
    assert raycaster_for(a) is raycaster_for(b)  # the cloth is not what the rays test against
    moved = load_scene("flat_field", overrides={"target": {"north_m": 10.0, "east_m": 5.0}})
    assert raycaster_for(moved) is not raycaster_for(a)  # the scattered trees keep clear of the cloth: they move
    assert raycaster_for(load_scene("hilly")) is not raycaster_for(a)
    assert raycaster_for(load_scene("flat_field", overrides={"objects": []})) is not raycaster_for(a)
    cam = np.array([0.0, 0.0, -60.0])
    pts = np.array([[30.0, 40.0, 0.0], [-50.0, 20.0, 0.0], [5.0, -70.0, -1.0]])
    for scene in (b, moved):  # a shared raycaster answers as a fresh one of that scene does
        np.testing.assert_array_equal(raycaster_for(scene).visible(cam, pts), SceneRaycaster(scene).visible(cam, pts))
