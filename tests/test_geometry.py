"""Thesis chapter 3 geometry: round trips, the literal HTM chain, closed forms, bad inputs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from localization.geometry import (
    CameraIntrinsics,
    MountGeometry,
    R_body_from_vehicle,
    R_cam_from_ned,
    R_gimbal_from_body,
    RayStatus,
    geolocate,
    geolocate_htm,
    look_at_gimbal,
    point_in_camera,
    project,
)

MOUNT = MountGeometry(gimbal_offset_b_m=(0.12, -0.05, 0.08), camera_offset_g_m=(0.03, 0.02, -0.04))


def random_poses(rng: np.random.Generator, n: int):
    """Random pixels and poses looking roughly down at the ground from 30-150 m."""
    pix = np.c_[rng.uniform(0, 640, n), rng.uniform(0, 480, n)]
    pos = np.c_[rng.uniform(-200, 200, (n, 2)), -rng.uniform(30, 150, n)]
    att = np.deg2rad(np.c_[rng.uniform(-35, 35, n), rng.uniform(-15, 15, n), rng.uniform(-180, 180, n)])
    gim = np.deg2rad(np.c_[rng.uniform(-180, 180, n), rng.uniform(10, 90, n)])
    return pix, pos, att, gim


@pytest.fixture
def poses():
    return random_poses(np.random.default_rng(11), 20_000)


def well_conditioned(g, max_range_m=2_000.0):
    """Valid samples that meet the ground within max_range_m (grazing rays lose digits in any form)."""
    return g.valid & (g.lam_m < max_range_m)


# --- rotations --------------------------------------------------------------------------


def test_R_body_from_vehicle_is_the_321_euler_rotation():
    rng = np.random.default_rng(0)
    eul = rng.uniform(-np.pi, np.pi, (100, 3)) * [1, 0.5, 1]
    R = R_body_from_vehicle(eul[:, 0], eul[:, 1], eul[:, 2])
    # scipy's intrinsic Z-Y'-X'' (yaw, pitch, roll) rotation maps body to NED; ours is its transpose.
    ref = Rotation.from_euler("ZYX", eul[:, ::-1]).as_matrix().transpose(0, 2, 1)
    np.testing.assert_allclose(R, ref, atol=1e-14)


def test_R_gimbal_from_body_is_the_corrected_thesis_product():
    rng = np.random.default_rng(1)
    az, el = rng.uniform(-np.pi, np.pi, 50), rng.uniform(-np.pi / 2, np.pi / 2, 50)
    ca, sa, ce, se = np.cos(az), np.sin(az), np.cos(el), np.sin(el)
    # Thesis 3.2.3 multiplied out, with row 2 corrected ([-s_az, c_az, 0]; the thesis prints -s_el).
    ref = np.stack(
        [
            np.stack([ce * ca, ce * sa, se], -1),
            np.stack([-sa, ca, np.zeros_like(az)], -1),
            np.stack([-se * ca, -se * sa, ce], -1),
        ],
        axis=1,
    )
    np.testing.assert_allclose(R_gimbal_from_body(az, el), ref, atol=1e-15)


def test_optical_axis_directions():
    # Level flight north, az = 90, el = 30: the optical axis (z_c) points east and 30 deg down.
    R = R_cam_from_ned([0, 0, 0], np.deg2rad([90, 30]))[0]
    np.testing.assert_allclose(R[2], [0, np.cos(np.pi / 6), 0.5], atol=1e-15)
    # Image x (y_c) and image "up" (x_c) at az = el = 0: right wing and up.
    R0 = R_cam_from_ned([0, 0, 0], [0, 0])[0]
    np.testing.assert_allclose(R0, [[0, 0, -1], [0, 1, 0], [1, 0, 0]], atol=1e-15)


# --- round trips and the two implementations ------------------------------------------


@pytest.mark.parametrize("mount", [MountGeometry(), MOUNT], ids=["no-offset", "offsets"])
def test_pixel_world_pixel_round_trip(poses, mount):
    pix, pos, att, gim = poses
    g = geolocate(pix, pos, att, gim, mount=mount)
    ok = well_conditioned(g)
    assert ok.mean() > 0.5
    back = project(g.target_ned_m[ok], pos[ok], att[ok], gim[ok], mount=mount)
    assert back.in_front.all()
    np.testing.assert_allclose(back.pixel_xy, pix[ok], rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.depth_m, g.lam_m[ok], rtol=1e-12)
    np.testing.assert_allclose(g.target_ned_m[ok, 2], 0.0, atol=1e-9)


@pytest.mark.parametrize("mount", [MountGeometry(), MOUNT], ids=["no-offset", "offsets"])
def test_world_pixel_world_round_trip(mount):
    rng = np.random.default_rng(5)
    n = 5_000
    pos = np.c_[rng.uniform(-100, 100, (n, 2)), -rng.uniform(40, 120, n)]
    att = np.deg2rad(np.c_[rng.uniform(-30, 30, n), rng.uniform(-10, 10, n), rng.uniform(-180, 180, n)])
    target = np.c_[pos[:, :2] + rng.uniform(-80, 80, (n, 2)), np.zeros(n)]
    gim = look_at_gimbal(target, pos, att) + np.deg2rad(rng.uniform(-5, 5, (n, 2)))
    proj = project(target, pos, att, gim, mount=mount)
    assert proj.in_front.all()
    g = geolocate(proj.pixel_xy, pos, att, gim, mount=mount)
    assert g.valid.all()
    np.testing.assert_allclose(g.target_ned_m, target, rtol=0, atol=1e-9)


@pytest.mark.parametrize("mount", [MountGeometry(), MOUNT], ids=["no-offset", "offsets"])
def test_geolocate_equals_the_literal_htm_chain(poses, mount):
    pix, pos, att, gim = poses
    k = CameraIntrinsics(fx_px=620.0, fy_px=580.0, ox_px=310.0, oy_px=250.0)
    a = geolocate(pix, pos, att, gim, intrinsics=k, mount=mount)
    b = geolocate_htm(pix, pos, att, gim, intrinsics=k, mount=mount)
    np.testing.assert_array_equal(a.status, b.status)
    ok = a.valid
    assert ok.mean() > 0.5
    # Equal to 1e-9 of the range: the literal chain inverts C T (entries ~f and ~|d|), which costs
    # it digits (its own pixel round trip is ~4e-9 px against ~1e-11 px for geolocate).
    diff = np.abs(a.target_ned_m[ok] - b.target_ned_m[ok]).max(axis=1)
    assert (diff <= 1e-9 * a.lam_m[ok]).all(), np.max(diff / a.lam_m[ok])
    near = ok & (a.lam_m < 100.0)
    np.testing.assert_allclose(a.target_ned_m[near], b.target_ned_m[near], rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.camera_ned_m, b.camera_ned_m, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.lam_m[ok], b.lam_m[ok], rtol=1e-9)


def test_mount_offsets_move_the_camera_centre():
    # Level, yaw 0, az = 0, el = 0: gimbal axes = body axes = NED axes.
    m = MountGeometry(gimbal_offset_b_m=(0.5, 0.0, 0.2), camera_offset_g_m=(0.1, -0.3, 0.0))
    g = geolocate([320, 240], [0, 0, -50], [0, 0, 0], [0, np.pi / 2], mount=m)
    # el = 90: gimbal x is body down, so the camera offset x_g = 0.1 points down; y_g stays y_b.
    np.testing.assert_allclose(g.camera_ned_m[0], [0.5, -0.3, -50 + 0.2 + 0.1], atol=1e-12)
    np.testing.assert_allclose(g.target_ned_m[0], [0.5, -0.3, 0.0], atol=1e-12)


# --- closed forms ---------------------------------------------------------------------


def test_camera_straight_down_sees_the_point_below():
    g = geolocate([320, 240], [12.0, -7.0, -80.0], [0, 0, 0.7], [0.3, np.pi / 2])
    np.testing.assert_allclose(g.target_ned_m[0], [12.0, -7.0, 0.0], atol=1e-12)
    assert g.lam_m[0] == pytest.approx(80.0, rel=1e-12)


@pytest.mark.parametrize("yaw_deg", [0.0, 30.0, -120.0, 180.0])
def test_level_flight_el_90_footprint_is_the_scaled_rotated_image(yaw_deg):
    # Straight down, az = 0: image right = right wing, image up = nose. Offsets scale by h / f.
    h, f = 60.0, 500.0
    rng = np.random.default_rng(2)
    d = rng.uniform(-300, 300, (200, 2))
    yaw = np.deg2rad(yaw_deg)
    g = geolocate(np.array([320.0, 240.0]) + d, [0, 0, -h], [0, 0, yaw], [0, np.pi / 2])
    fwd = np.array([np.cos(yaw), np.sin(yaw)])
    right = np.array([-np.sin(yaw), np.cos(yaw)])
    expect = np.outer(-h * d[:, 1] / f, fwd) + np.outer(h * d[:, 0] / f, right)
    np.testing.assert_allclose(g.target_ned_m[:, :2], expect, atol=1e-10)
    # the depth is the optical-axis distance, h for every pixel of a level nadir camera
    np.testing.assert_allclose(g.lam_m, h, rtol=1e-12)


def test_ground_plane_offset():
    g = geolocate([400, 100], [0, 0, -50], [0.1, 0.05, 0.2], [0.4, 1.0], ground_down_m=-8.0)
    assert g.valid[0] and g.target_ned_m[0, 2] == pytest.approx(-8.0, abs=1e-12)
    g2 = geolocate([400, 100], [0, 0, -42], [0.1, 0.05, 0.2], [0.4, 1.0])
    np.testing.assert_allclose(g.target_ned_m[0, :2], g2.target_ned_m[0, :2], atol=1e-12)


def test_look_at_gimbal_centres_the_target():
    rng = np.random.default_rng(8)
    pos = np.c_[rng.uniform(-50, 50, (100, 2)), -rng.uniform(40, 100, 100)]
    att = np.deg2rad(rng.uniform(-20, 20, (100, 3)))
    tgt = np.c_[rng.uniform(-100, 100, (100, 2)), np.zeros(100)]
    proj = project(tgt, pos, att, look_at_gimbal(tgt, pos, att))
    np.testing.assert_allclose(proj.pixel_xy, np.broadcast_to([320.0, 240.0], (100, 2)), atol=1e-9)
    # ... and the camera-frame point is on the optical axis at the range
    p_c = point_in_camera(tgt, pos, att, look_at_gimbal(tgt, pos, att))
    np.testing.assert_allclose(p_c[:, 2], np.linalg.norm(tgt - pos, axis=1), rtol=1e-12)


# --- bad inputs -----------------------------------------------------------------------


def test_shape_mismatches_raise():
    with pytest.raises(ValueError, match="disagree"):
        geolocate(np.zeros((3, 2)), np.zeros((2, 3)), np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="pixel_xy"):
        geolocate(np.zeros((3, 3)), [0, 0, -10], [0, 0, 0], [0, 1])
    with pytest.raises(ValueError, match="gimbal_rad"):
        geolocate([320, 240], [0, 0, -10], [0, 0, 0], [0, 1, 2])
    with pytest.raises(ValueError, match="disagree"):
        geolocate_htm(np.zeros((3, 2)), np.zeros((2, 3)), np.zeros(3), np.zeros(2))


def _statuses(fn):
    down = [0.0, np.pi / 2]
    pix = np.array([[320, 240], [np.nan, 240], [320, 240], [320, 240], [320, 240], [320, 240], [320, 240]], float)
    pos = np.array([[0, 0, -50], [0, 0, -50], [0, 0, -50], [0, 0, 5], [0, 0, 0], [0, 0, -50], [0, 0, -50]], float)
    att = np.zeros((7, 3))
    att[5, 0] = np.inf
    gim = np.array([down, down, [0, -0.2], down, down, down, [0.0, 0.0]])
    return fn(pix, pos, att, gim)


@pytest.mark.parametrize("fn", [geolocate, geolocate_htm])
def test_bad_samples_are_flagged_and_never_points(fn):
    g = _statuses(fn)
    S = RayStatus
    expected = [S.OK, S.NON_FINITE, S.SKY, S.BELOW_GROUND, S.BELOW_GROUND, S.NON_FINITE, S.SKY]
    np.testing.assert_array_equal(g.status, expected)
    np.testing.assert_array_equal(g.valid, [True] + [False] * 6)
    assert np.isnan(g.target_ned_m[~g.valid]).all() and np.isnan(g.lam_m[~g.valid]).all()
    assert np.isfinite(g.target_ned_m[g.valid]).all()
    assert len(g) == 7


def test_valid_samples_are_always_in_front_of_the_camera(poses):
    pix, pos, att, gim = poses
    pos = pos.copy()
    pos[::3, 2] *= -1  # a third of the cameras below the ground
    g = geolocate(pix, pos, att, gim)
    assert (g.status == RayStatus.BELOW_GROUND).any() and (g.status == RayStatus.SKY).any()
    assert (g.lam_m[g.valid] > 0).all()
    assert (point_in_camera(g.target_ned_m[g.valid], pos[g.valid], att[g.valid], gim[g.valid])[:, 2] > 0).all()
    assert not g.valid[::3].any()


def test_project_flags_points_behind_the_camera():
    p = project([[0, 0, 0], [0, 0, -100]], [0, 0, -50], [0, 0, 0], [0, np.pi / 2])
    np.testing.assert_array_equal(p.in_front, [True, False])
    assert np.isnan(p.pixel_xy[1]).all() and not p.in_image[1]
    np.testing.assert_allclose(p.pixel_xy[0], [320, 240], atol=1e-12)


def test_project_agrees_with_opencv_after_the_documented_axis_change():
    # docs/frames.md: x_cv = y_c, y_cv = -x_c, z_cv = z_c; then C = K R_c^cv with OpenCV's K.
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(4)
    pos, att, gim = np.array([3.0, -4.0, -70.0]), np.deg2rad([12.0, -4.0, 33.0]), np.deg2rad([80.0, 40.0])
    R_c_cv = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    k = CameraIntrinsics(fx_px=510.0, fy_px=490.0, ox_px=318.0, oy_px=243.0)
    K = np.array([[k.fx_px, 0, k.ox_px], [0, k.fy_px, k.oy_px], [0, 0, 1.0]])
    np.testing.assert_allclose(K @ R_c_cv, k.C, atol=0)
    R_I_cv = R_c_cv @ R_cam_from_ned(att, gim)[0]
    tvec = -R_I_cv @ pos
    tgt = geolocate(rng.uniform([0, 0], [640, 480], (50, 2)), pos, att, gim, intrinsics=k).target_ned_m
    pix_cv, _ = cv2.projectPoints(tgt, cv2.Rodrigues(R_I_cv)[0], tvec, K, np.zeros(5))
    np.testing.assert_allclose(project(tgt, pos, att, gim, intrinsics=k).pixel_xy, pix_cv[:, 0], atol=1e-6)
