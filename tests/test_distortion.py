"""Brown-Conrady lens distortion: closed form vs OpenCV, round trip, image remap."""

import cv2
import numpy as np
import pytest

from localization.distortion import (
    distort_image,
    distort_pixels,
    distortion_maps,
    opencv_K,
    undistort_pixels,
)
from localization.geometry import CameraIntrinsics

CAM = CameraIntrinsics()
K = opencv_K(CAM)
DIST = np.array([-0.25, 0.1, 1e-3, 1e-3, 0.0])


def _grid(step=8):
    u, v = np.meshgrid(np.arange(0, CAM.width_px, step, dtype=float), np.arange(0, CAM.height_px, step, dtype=float))
    return np.stack([u.ravel(), v.ravel()], axis=1)


def test_opencv_K_layout_and_same_pixel_as_thesis_C():
    np.testing.assert_array_equal(K, [[500.0, 0, 320.0], [0, 500.0, 240.0], [0, 0, 1]])
    # a thesis camera-frame point: x_c up in the image, y_c right, z_c forward
    p_c = np.array([0.3, 0.5, 2.0])
    q = CAM.C @ p_c
    p_cv = np.array([p_c[1], -p_c[0], p_c[2]])  # x_cv = y_c, y_cv = -x_c
    q_cv = K @ p_cv
    np.testing.assert_allclose(q[:2] / q[2], q_cv[:2] / q_cv[2])


def test_distort_matches_cv2_projectPoints():
    px = _grid(40)
    x = (px - K[:2, 2]) / [K[0, 0], K[1, 1]]
    obj = np.column_stack([x, np.ones(len(x))])
    ref, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), K, DIST)
    np.testing.assert_allclose(distort_pixels(px, K, DIST), ref.reshape(-1, 2), atol=1e-9)
    # principal point is fixed; barrel distortion (k1 < 0) pulls the corner inwards
    np.testing.assert_allclose(distort_pixels([[320.0, 240.0]], K, DIST), [[320.0, 240.0]] + np.array([[0.0, 0.0]]), atol=1e-12)
    corner = distort_pixels([[0.0, 0.0]], K, np.array([-0.25, 0.1, 0, 0, 0]))[0]
    assert corner[0] > 10.0 and corner[1] > 5.0


def test_round_trip_within_0p05_px_over_the_image():
    px = _grid(4)
    back = undistort_pixels(distort_pixels(px, K, DIST), K, DIST)
    assert np.max(np.linalg.norm(back - px, axis=1)) < 0.05
    # and the other way round: undistort then distort
    d = distort_pixels(undistort_pixels(px, K, DIST), K, DIST)
    assert np.max(np.linalg.norm(d - px, axis=1)) < 0.05


def test_red_square_moves_where_distort_pixels_says():
    W, H = CAM.width_px, CAM.height_px
    maps = distortion_maps(W, H, K, DIST)
    for centre in [(80.0, 60.0), (560.0, 400.0), (320.0, 240.0), (500.0, 90.0)]:
        img = np.zeros((H, W, 3), np.uint8)
        cx, cy = int(centre[0]), int(centre[1])
        img[cy - 3 : cy + 4, cx - 3 : cx + 4] = (0, 0, 255)  # 7 x 7 px red square (BGR) centred on (cx, cy)
        out = distort_image(img, maps)
        w = out[:, :, 2].astype(float)
        vv, uu = np.nonzero(w)
        got = np.array([np.sum(uu * w[vv, uu]), np.sum(vv * w[vv, uu])]) / w[vv, uu].sum()
        expect = distort_pixels([centre], K, DIST)[0]
        assert np.linalg.norm(got - expect) < 0.5, (centre, got, expect)
        if centre != (320.0, 240.0):
            assert np.linalg.norm(expect - centre) > 5.0  # the test is not trivial: the square did move


def test_errors_name_the_fix():
    with pytest.raises(ValueError, match="opencv_K"):
        distort_pixels([[0.0, 0.0]], CAM.C, DIST)
    with pytest.raises(ValueError, match="5 values"):
        distort_pixels([[0.0, 0.0]], K, DIST[:4])
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        undistort_pixels(np.zeros((3, 3)), K, DIST)
    with pytest.raises(ValueError, match="not invertible"):
        undistort_pixels([[0.0, 0.0]], K, np.array([-1.0, 0, 0, 0, 0]))  # r (1 - r^2) <= 0.385: the corner (r = 0.8) has no preimage
    maps = distortion_maps(64, 48, K, np.zeros(5))
    with pytest.raises(ValueError, match="distortion_maps"):
        distort_image(np.zeros((10, 10), np.uint8), maps)


def test_zero_distortion_is_identity():
    maps = distortion_maps(64, 48, K, np.zeros(5))
    img = np.random.default_rng(0).integers(0, 255, (48, 64), dtype=np.uint8)
    np.testing.assert_array_equal(distort_image(img, maps), img)
