"""The analytic camera's per-frame chain in floats (``_pose_1``, ``_project_1``) against the vectorised
chain of :mod:`localization.geometry` (the oracle): the same values to rounding, and the same frames
(pixel, drops) from :meth:`AnalyticCamera.capture` as from its array path (``_capture_arrays``)."""

from types import SimpleNamespace

import numpy as np
import pytest

import localization.geometry as g
from localization.detection import DetectorConfig
from sim.sensors.analytic_camera import AnalyticCamera, _pose_1, _project_1

MOUNTS = [g.MountGeometry(), g.MountGeometry(gimbal_offset_b_m=(0.12, -0.03, 0.08), camera_offset_g_m=(0.05, 0.0, -0.02))]


@pytest.mark.parametrize("mount", MOUNTS, ids=["zero mount", "lever arms"])
def test_one_pose_in_floats_equals_the_vectorised_chain(mount):
    rng = np.random.default_rng(11)
    intr = g.CameraIntrinsics()
    for _ in range(500):
        att, gim = rng.uniform(-3.2, 3.2, 3), rng.uniform(-3.2, 3.2, 2)
        pos = rng.uniform(-300, 300, 3)
        R, c = _pose_1(att.tolist(), gim.tolist(), tuple(pos.tolist()), mount)
        R_ref = g.R_cam_from_ned(att, gim)[0]
        c_ref = g.camera_center_ned(pos, att, gim, mount)[0]
        np.testing.assert_allclose(np.array(R), R_ref, rtol=0, atol=1e-15)
        np.testing.assert_allclose(np.array(c), c_ref, rtol=0, atol=1e-12)
        pts = rng.uniform(-400, 400, (5, 3))
        ref = g.project_pose(pts, R_ref[None], c_ref[None], intr)
        got = _project_1(pts.tolist(), R, c, intr)
        z = np.array([p[2] for p in got])
        np.testing.assert_allclose(z, ref.depth_m, rtol=1e-13, atol=1e-12)
        front = z > 0
        assert (front == ref.in_front).all()
        xy = np.array([p[:2] for p in got])
        assert np.isnan(xy[~front]).all() and np.isnan(ref.pixel_xy[~front]).all()
        # a pixel is a ratio: its rounding grows as the depth shrinks (relative to the camera's span)
        np.testing.assert_allclose(xy[front], ref.pixel_xy[front], rtol=1e-9, atol=1e-9)


def _camera(rng, **kw):
    corners = np.array([[1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]])
    return AnalyticCamera(
        np.zeros(3), 2.0, g.CameraIntrinsics(), MOUNTS[1], 0.5, rng, corners_ned_m=corners, detector_config=DetectorConfig(), **kw
    )


def test_capture_in_floats_gives_the_array_paths_frames():
    """Poses around the cloth, some pointing away and some so far that the cloth is too small: the float
    capture and the array capture give the same pixels (noise drawn from twin generators) and drops."""
    rng = np.random.default_rng(3)
    a, b = _camera(np.random.default_rng(7)), _camera(np.random.default_rng(7))
    outcomes = set()
    for k in range(400):
        pos = np.array([*rng.uniform(-250, 250, 2), -rng.uniform(30, 400)])
        att = np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(-3.1, 3.1)])
        state = SimpleNamespace(pos_ned_m=pos, euler_rad=att)
        gim = g.look_at_gimbal(rng.normal(0, 8, 3) * (1, 1, 0), pos, att, a.mount)[0]
        fa = a.capture(float(k), state, gim)
        fb = b._capture_arrays(float(k), state, b._att(state), gim)
        assert (fa.pixel_xy is None) == (fb.pixel_xy is None)
        if fa.pixel_xy is not None:
            np.testing.assert_allclose(fa.pixel_xy, fb.pixel_xy, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fa.camera_ned_m, fb.camera_ned_m, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fa.R_ned_from_cam, fb.R_ned_from_cam, rtol=0, atol=1e-15)
        assert a.dropped == b.dropped
        outcomes.add(fa.pixel_xy is not None)
    assert outcomes == {True, False} and a.dropped["detector_limits"] > 0  # both branches were exercised


def test_few_points_over_flat_terrain_equal_the_vectorised_ray_casts():
    """``SceneRaycaster._visible_few_flat`` (floats, taken for <= 8 points) against the vectorised
    casts of the same points (9 at once: the same rows with a far point appended): identical answers,
    with points under the ground, behind objects and far from both."""
    from sim.scene import load_scene
    from sim.scene.raycast import SceneRaycaster

    rc = SceneRaycaster(load_scene("flat_field"))
    assert rc._flat_height_m is not None and len(rc._boxes) > 0
    rng = np.random.default_rng(21)
    fast_taken, hidden = 0, 0
    for i in range(300):
        if i % 3 == 0:  # near an object: the fast path declines (None), the vectorised one answers
            m = rng.integers(len(rc._boxes))
            c = 0.5 * (rc._lo[m] + rc._hi[m])
            cam = c + rng.normal(0, 15, 3)
            cam[2] = -rng.uniform(1, 60)
            pts = c + rng.normal(0, 6, (5, 3))
        else:
            ground = rng.uniform(-300, 300, 2)  # a cloth's corners somewhere, seen from 5-120 m up
            cam = np.array([*(ground + rng.normal(0, 40, 2)), -rng.uniform(5, 120)])
            pts = np.column_stack([ground + rng.normal(0, 2, (5, 2)), rng.uniform(-3, 0.3, 5)])  # some below ground
        got = rc.visible(cam, pts)
        far = np.vstack([pts, [[1e6, 1e6, -1e3]]])  # 9 > 8 rows: the vectorised path
        ref = rc.visible(cam, np.vstack([far, far[:3]]))[: len(pts)]
        assert got.tolist() == ref.tolist()
        fast_taken += rc._visible_few_flat(cam.tolist(), pts.tolist()) is not None
        hidden += int((~got).sum())
    assert 100 < fast_taken < 300 and hidden > 20
