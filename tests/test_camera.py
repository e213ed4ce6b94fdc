"""Rendered camera vs the localization geometry: the renderer must agree with geometry.project.

Red pixels are found by colour on an untextured, unshaded ground. Pixel
coordinates are pixel centres (OpenCV convention), as in sim/camera.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from localization.geometry import (
    CameraIntrinsics,
    MountGeometry,
    R_cam_from_ned,
    camera_center_ned,
    look_at_gimbal,
    project,
)
from sim.scene import load_scene
from sim.sensors.camera import CameraRenderer, ImageEffects, pyrender_camera_pose

PLAIN = {"terrain": {"texture": {"kind": "plain", "shading": False}}, "objects": [], "scatter": [], "landscape": None}


def _red_mask(img: np.ndarray) -> np.ndarray:
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return (r > 150) & (g < 80) & (b < 80)


def _centroid(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


def _polygon_area_centroid(p: np.ndarray) -> tuple[float, np.ndarray]:
    """Shoelace area (px^2) and area centroid of a simple polygon (K, 2)."""
    x, y = p[:, 0], p[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    A = 0.5 * cross.sum()
    c = np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6.0 * A)
    return abs(A), c


@pytest.fixture(scope="module")
def flat_scene():
    # A non-square, rotated cloth: a swapped or mirrored axis moves its centroid.
    return load_scene("flat_field", {**PLAIN, "target": {"north_m": 3.0, "east_m": -2.0, "size_m": [2.0, 1.4], "yaw_deg": 25.0}})


@pytest.fixture(scope="module")
def flat_cam(flat_scene):
    with CameraRenderer(flat_scene) as cam:
        yield cam


def _random_views(rng, scene, k: CameraIntrinsics, mount, n: int, margin_px=3.0, min_area_px=40.0):
    """UAV poses and gimbal angles (aimed near the target) with the whole cloth in the image."""
    tgt = scene.target.center_ned_m
    out = []
    while len(out) < n:
        r, bearing = rng.uniform(0, 130), rng.uniform(0, 2 * np.pi)
        pos = tgt + np.array([r * np.cos(bearing), r * np.sin(bearing), -rng.uniform(35, 150)])
        att = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.26, 0.26), rng.uniform(-np.pi, np.pi)])
        gim = look_at_gimbal(tgt, pos, att, mount)[0] + rng.uniform(-1, 1, 2) * 0.4 * np.array([k.hfov_rad / 2, k.vfov_rad / 2])
        px = project(scene.target.corners_ned_m, pos, att, gim, k, mount)
        if not px.in_front.all():
            continue
        p = px.pixel_xy
        inside = (p[:, 0] > margin_px) & (p[:, 0] < k.width_px - 1 - margin_px)
        inside &= (p[:, 1] > margin_px) & (p[:, 1] < k.height_px - 1 - margin_px)
        if inside.all() and _polygon_area_centroid(p)[0] >= min_area_px:
            out.append((pos, att, gim))
    return out


def _check_views(cam, scene, views, k, mount):
    """Per view: |centroid - polygon centroid|, |centroid - project(centre)|, area error; mean offset."""
    err_poly, err_center, area_err, offsets = [], [], [], []
    for pos, att, gim in views:
        mask = _red_mask(cam.render(pos, att, gim))
        got = _centroid(mask)
        corners = project(scene.target.corners_ned_m, pos, att, gim, k, mount).pixel_xy
        A, c_poly = _polygon_area_centroid(corners)
        c_center = project(scene.target.center_ned_m, pos, att, gim, k, mount).pixel_xy[0]
        offsets.append(got - c_poly)
        err_poly.append(np.linalg.norm(got - c_poly))
        err_center.append(np.linalg.norm(got - c_center))
        perim = np.linalg.norm(np.diff(np.vstack([corners, corners[:1]]), axis=0), axis=1).sum()
        area_err.append(abs(mask.sum() - A) / (0.5 * perim + 2.0))
    return np.array(err_poly), np.array(err_center), np.array(area_err), np.mean(offsets, axis=0)


def test_red_centroid_equals_projection_random_poses(flat_cam, flat_scene):
    """The crucial consistency test: 200 random UAV poses and gimbal angles, default intrinsics."""
    k = flat_cam.intrinsics
    views = _random_views(np.random.default_rng(42), flat_scene, k, flat_cam.mount, 200)
    err_poly, err_center, area_err, offset = _check_views(flat_cam, flat_scene, views, k, flat_cam.mount)
    # The criterion: the projected centre within 1 px (perspective moves the area
    # centroid off the projected centre by a little, so this one is loose by nature).
    assert err_center.max() < 1.0, err_center.max()
    # The exact expectation is the area centroid of the projected quadrilateral. What is
    # left is sampling the polygon at pixel centres: zero-mean, ~0.07 px per axis for
    # these 40-400 px cloths, up to ~0.35 px for a small thin one. A convention error
    # (half a pixel, a flipped axis, a wrong focal length) shows in the mean offset.
    assert np.linalg.norm(offset) < 0.03, offset
    assert np.sqrt(np.mean(err_poly**2)) < 0.13
    assert err_poly.max() < 0.5, err_poly.max()
    assert area_err.max() < 1.0  # the pixel count is the polygon area up to boundary pixels


def test_red_centroid_equals_projection_odd_intrinsics_and_mount(flat_scene):
    """Non-square pixels, an off-centre principal point, an odd size and lever arms."""
    k = CameraIntrinsics(width_px=601, height_px=437, fx_px=540.0, fy_px=470.0, ox_px=287.3, oy_px=251.8)
    mount = MountGeometry(gimbal_offset_b_m=(0.4, -0.15, 0.25), camera_offset_g_m=(0.08, 0.03, -0.05))
    views = _random_views(np.random.default_rng(7), flat_scene, k, mount, 100)
    with CameraRenderer(flat_scene, k, mount) as cam:
        err_poly, err_center, area_err, offset = _check_views(cam, flat_scene, views, k, mount)
    assert err_center.max() < 1.0, err_center.max()
    assert np.linalg.norm(offset) < 0.04, offset
    assert err_poly.max() < 0.5, err_poly.max()
    assert area_err.max() < 1.0


def _sampled_centroid(corners_px: np.ndarray, shape) -> tuple[np.ndarray, int]:
    """Centroid and count of the pixel centres inside a polygon: a rasteriser in numpy."""
    from matplotlib.path import Path

    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]]
    pts = np.column_stack([xs.ravel(), ys.ravel()]).astype(float)
    inside = Path(corners_px).contains_points(pts)
    return pts[inside].mean(axis=0), int(inside.sum())


def test_nadir_target_at_principal_point_and_azimuth_rotates_image():
    """Level UAV, gimbal straight down (el = 90 deg): closed forms, no geometry.py involved.

    Looking straight down, image up (x_c) points along the horizontal heading
    phi = yaw + az and image right (y_c) 90 deg clockwise of it. A ground offset
    (dn, de) from the nadir point, h below the camera, shows at
    x = Ox + f (-dn sin phi + de cos phi) / h, y = Oy - f (dn cos phi + de sin phi) / h.
    The expected mask is those corners' polygon sampled at pixel centres.
    """
    k = CameraIntrinsics()
    h = 61.3  # not a round number: no pixel centre sits exactly on a cloth edge
    for north_m in (0.0, 10.0):
        scene = load_scene("flat_field", {**PLAIN, "target": {"north_m": north_m, "east_m": 0.0}})
        tgt = scene.target.center_ned_m
        corners = scene.target.corners_ned_m
        pos = np.array([0.0, 0.0, tgt[2] - h])  # above the origin, h above the cloth
        with CameraRenderer(scene, k) as cam:
            for yaw_deg in (0.0, 40.0):
                for az_deg in (-90.0, -30.0, 0.0, 45.0, 90.0, 180.0):
                    phi = np.radians(yaw_deg + az_deg)
                    dn, de = corners[:, 0] - pos[0], corners[:, 1] - pos[1]
                    want_px = np.column_stack(
                        [
                            k.ox_px + k.fx_px * (-dn * np.sin(phi) + de * np.cos(phi)) / h,
                            k.oy_px - k.fy_px * (dn * np.cos(phi) + de * np.sin(phi)) / h,
                        ]
                    )
                    want, want_n = _sampled_centroid(want_px, (k.height_px, k.width_px))
                    mask = _red_mask(cam.render(pos, np.radians([0.0, 0.0, yaw_deg]), np.radians([az_deg, 90.0])))
                    msg = f"target north {north_m}, yaw {yaw_deg}, az {az_deg}"
                    assert abs(int(mask.sum()) - want_n) <= 2, msg
                    np.testing.assert_allclose(_centroid(mask), want, atol=0.03, err_msg=msg)
                    if north_m == 0.0:  # straight below: the principal point
                        np.testing.assert_allclose(_centroid(mask), [k.ox_px, k.oy_px], atol=0.35, err_msg=msg)


def test_oblique_azimuth_moves_target_left_as_gimbal_turns_right(flat_cam, flat_scene):
    tgt = flat_scene.target.center_ned_m
    att = np.radians([0.0, 0.0, 10.0])
    pos = tgt + np.array([-40.0 * np.cos(np.radians(40.0)), -40.0 * np.sin(np.radians(40.0)), -40.0])
    aim = look_at_gimbal(tgt, pos, att)[0]  # bearing 30 deg right of the nose, 45 deg down
    np.testing.assert_allclose(np.degrees(aim), [30.0, 45.0], atol=1e-9)
    xs = []
    for daz in (-10.0, -5.0, 0.0, 5.0, 10.0):
        c = _centroid(_red_mask(flat_cam.render(pos, att, aim + np.radians([daz, 0.0]))))
        xs.append(c[0])
        if daz == 0.0:
            np.testing.assert_allclose(c, [320.0, 240.0], atol=0.3)
    assert np.all(np.diff(xs) < -20)  # turning right moves the target left, ~44 px per 5 deg


def test_pose_function_is_proper_and_looks_along_optical_axis():
    rng = np.random.default_rng(3)
    for _ in range(20):
        pos, att, gim = rng.normal(size=3) * 50, rng.uniform(-1, 1, 3), rng.uniform(-1.5, 1.5, 2)
        P = pyrender_camera_pose(pos, att, gim)
        R = P[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        z_c_ned = R_cam_from_ned(att, gim)[0][2]  # optical axis in NED
        np.testing.assert_allclose(-R[:, 2], z_c_ned, atol=1e-12)  # OpenGL looks along -z
        np.testing.assert_allclose(P[:3, 3], camera_center_ned(pos, att, gim)[0])


def test_hilly_depth_readback_matches_height_query():
    """Every ground pixel, back-projected with its read-back depth, lies on height_m."""
    scene = load_scene("hilly", {"objects": [], "scatter": [], "landscape": None})
    k = CameraIntrinsics()
    tgt = scene.target.center_ned_m
    views = [
        (tgt + np.array([-50.0, 0.0, -45.0]), np.radians([20.0, 2.0, 270.0])),
        (tgt + np.array([80.0, 60.0, -70.0]), np.radians([-15.0, 5.0, 30.0])),
        (tgt + np.array([-120.0, -150.0, -30.0]), np.radians([0.0, 0.0, 45.0])),  # low, towards the hills
    ]
    n_checked, dh_all, h_seen = 0, [], []
    with CameraRenderer(scene, k) as cam:
        for pos, att in views:
            gim = look_at_gimbal(tgt, pos, att)[0]
            rgb, depth = cam.render_depth(pos, att, gim)
            ys, xs = np.mgrid[0 : k.height_px, 0 : k.width_px]
            ok = np.isfinite(depth) & (depth < 300.0) & ~_red_mask(rgb)
            x, y, z = xs[ok], ys[ok], depth[ok]
            ray_c = np.stack([-(y - k.oy_px) / k.fy_px, (x - k.ox_px) / k.fx_px, np.ones_like(z)], -1)
            p = camera_center_ned(pos, att, gim)[0] + z[:, None] * (ray_c @ R_cam_from_ned(att, gim)[0])
            dh = -p[:, 2] - scene.height_m(p[:, 0], p[:, 1])
            dh_all.append(dh)
            h_seen.append(-p[:, 2])
            n_checked += ok.sum()
    dh = np.concatenate(dh_all)
    h = np.concatenate(h_seen)
    assert n_checked > 500_000 and np.ptp(h) > 15.0  # many pixels over real relief
    # 24-bit depth at <= 300 m with znear 0.5 m resolves better than 1.1 cm
    assert np.abs(dh).max() < 0.03, np.abs(dh).max()


def test_adapter_matches_pyrender_default_path(flat_cam, flat_scene):
    """Single-sample adapter vs pyrender's 4x MSAA path: same picture but for edge pixels."""
    tgt = flat_scene.target.center_ned_m
    pos, att = tgt + np.array([-50.0, 0.0, -60.0]), np.radians([20.0, 0.0, 270.0])
    gim = look_at_gimbal(tgt, pos, att)[0]
    fast = flat_cam.render(pos, att, gim)
    with CameraRenderer(flat_scene, flat_cam.intrinsics, fast_framebuffer=False) as ref_cam:
        ref = ref_cam.render(pos, att, gim)
    differ = np.abs(fast.astype(int) - ref.astype(int)).max(axis=2)
    assert (differ > 1).sum() < 200  # only the cloth's anti-aliased boundary (the resolve rounds by 1)
    np.testing.assert_allclose(_centroid(_red_mask(fast)), _centroid(_red_mask(ref)), atol=0.3)


def test_image_effects_off_by_default_and_seeded(flat_cam, flat_scene):
    tgt = flat_scene.target.center_ned_m
    pos, att = tgt + np.array([0.0, 0.0, -60.0]), np.zeros(3)
    gim = np.radians([0.0, 90.0])
    clean = flat_cam.render(pos, att, gim)
    np.testing.assert_array_equal(clean, flat_cam.render(pos, att, gim))  # deterministic, no effects
    try:
        flat_cam.set_effects(ImageEffects(noise_sigma=4.0, seed=5))
        a = flat_cam.render(pos, att, gim).astype(float)
        flat_cam.set_effects(ImageEffects(noise_sigma=4.0, seed=5))
        b = flat_cam.render(pos, att, gim).astype(float)
        np.testing.assert_array_equal(a, b)  # same seed, same noise
        assert abs((a - clean).std() - 4.0) < 0.2 and abs((a - clean).mean()) < 0.1
        flat_cam.set_effects(ImageEffects(gain=1.5))
        g = flat_cam.render(pos, att, gim).astype(float)
        np.testing.assert_allclose(g[0, 0], np.minimum(np.round(clean[0, 0] * 1.5), 255), atol=1)
        flat_cam.set_effects(ImageEffects(blur_sigma_px=2.0))
        bl = _red_mask(flat_cam.render(pos, att, gim)).sum()
        assert bl < _red_mask(clean).sum()  # blurred edges fall out of the strict red mask
    finally:
        flat_cam.set_effects(ImageEffects())
