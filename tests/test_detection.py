"""Red-cloth detector on synthetic images with known closed-form answers.

Targets are convex quadrilaterals (any convex quadrilateral is a perspective
image of a square) drawn with cv2.fillPoly at 8x supersampling and averaged
down, i.e. with exact area coverage at the edges as a multisampling renderer
gives; the expected centroid is the polygon's area centroid (shoelace). Pixel
convention: pixel (i, j) covers [i - 0.5, i + 0.5] x [j - 0.5, j + 0.5].
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from localization.detection import (
    SQUARE_COMPACTNESS,
    Detection,
    DetectorConfig,
    detect_target,
    red_mask,
)

H, W = 480, 640
RED = (217, 15, 13)  # the cloth as rendered from scenes/flat_field.yaml (HSV 0, 240, 217)
GREEN = (70, 115, 45)
BROWN = (115, 90, 55)


# ---------------------------------------------------------------- synthetic scenes


def polygon_centroid(P: np.ndarray) -> tuple[np.ndarray, float]:
    """Area centroid (2,) and area of a simple polygon (N, 2) (shoelace formulas)."""
    x, y = P[:, 0], P[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    area = cross.sum() / 2.0
    c = np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6.0 * area)
    return c, abs(area)


def clip_to_image(P: np.ndarray, w: int = W, h: int = H) -> np.ndarray:
    """Sutherland-Hodgman clip of polygon P (N, 2) to the image area [-0.5, w-0.5] x [-0.5, h-0.5]."""
    out = [tuple(p) for p in P]
    for axis, bound, keep_below in ((0, -0.5, False), (0, w - 0.5, True), (1, -0.5, False), (1, h - 0.5, True)):
        pts, out = out, []
        for i, cur in enumerate(pts):
            prev = pts[i - 1]
            cin = cur[axis] <= bound if keep_below else cur[axis] >= bound
            pin = prev[axis] <= bound if keep_below else prev[axis] >= bound
            if cin != pin:
                t = (bound - prev[axis]) / (cur[axis] - prev[axis])
                out.append(tuple(np.asarray(prev) + t * (np.asarray(cur) - np.asarray(prev))))
            if cin:
                out.append(cur)
    return np.array(out)


def coverage(P: np.ndarray, ss: int = 8, shape=(H, W)) -> np.ndarray:
    """(H, W) float32 fraction of each pixel covered by polygon P (N, 2), by ss x ss supersampling."""
    h, w = shape
    x0 = max(int(np.floor(P[:, 0].min())) - 1, 0)
    x1 = min(int(np.ceil(P[:, 0].max())) + 2, w)
    y0 = max(int(np.floor(P[:, 1].min())) - 1, 0)
    y1 = min(int(np.ceil(P[:, 1].max())) + 2, h)
    out = np.zeros((h, w), np.float32)
    if x1 <= x0 or y1 <= y0:
        return out
    fine = np.zeros(((y1 - y0) * ss, (x1 - x0) * ss), np.uint8)
    # Fine pixel u has its centre at coarse x = (u + 0.5) / ss - 0.5.
    U = (P - [x0, y0] + 0.5) * ss - 0.5
    cv2.fillPoly(fine, [np.round(U).astype(np.int32)], 255, cv2.LINE_8)
    out[y0:y1, x0:x1] = cv2.resize(fine, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA) / 255.0
    return out


def grass(rng: np.random.Generator, noise_sigma: float = 3.0) -> np.ndarray:
    """(H, W, 3) float32 textured green/brown grass."""
    patches = cv2.resize(rng.normal(size=(H // 24 + 1, W // 24 + 1)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC)
    t = (1.0 / (1.0 + np.exp(-2.0 * patches)))[..., None]
    base = np.array(GREEN, np.float32) * (1 - t) + np.array(BROWN, np.float32) * t
    blades = cv2.GaussianBlur(rng.normal(size=(H, W)).astype(np.float32), (3, 3), 0.8)[..., None]
    img = base * (1.0 + 0.12 * blades)
    return img + rng.normal(0.0, noise_sigma, img.shape).astype(np.float32)


def paint(img: np.ndarray, P: np.ndarray, rgb) -> np.ndarray:
    cov = coverage(P)[..., None]
    return img * (1.0 - cov) + np.array(rgb, np.float32) * cov


def to_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def random_quad(rng: np.random.Generator, side_px: float, center_xy) -> np.ndarray:
    """(4, 2) convex quadrilateral: a rotated, foreshortened square with jittered corners."""
    th = rng.uniform(0.0, np.pi)
    f = rng.uniform(0.45, 1.0)
    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * side_px / 2.0 * [1.0, f]
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    return sq @ R.T + rng.uniform(-0.1, 0.1, (4, 2)) * side_px + np.asarray(center_xy, float)


def hsv_of(rgb) -> np.ndarray:
    return cv2.cvtColor(np.array([[rgb]], np.uint8), cv2.COLOR_RGB2HSV)[0, 0].astype(int)


# ---------------------------------------------------------------- thresholds


def test_red_mask_is_the_documented_two_band_hsv_threshold():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (300, 400, 3), dtype=np.uint8)
    cfg = DetectorConfig(hue_low_max=6, hue_high_min=170, sat_min=90, val_min=50)
    h, s, v = np.moveaxis(cv2.cvtColor(img, cv2.COLOR_RGB2HSV).astype(int), 2, 0)
    expected = ((h <= 6) | (h >= 170)) & (s >= 90) & (v >= 50)
    got = red_mask(img, cfg) > 0
    assert expected.sum() > 1000
    np.testing.assert_array_equal(got, expected)


def test_grass_background_alone_gives_nothing():
    for seed in range(5):
        img = to_u8(grass(np.random.default_rng(seed), noise_sigma=6.0))
        assert detect_target(img) is None


# ---------------------------------------------------------------- centroid accuracy


@pytest.mark.parametrize("seed", range(4))
def test_centroid_within_half_pixel_of_polygon_area_centroid(seed):
    rng = np.random.default_rng(100 + seed)
    for _ in range(10):
        side = rng.uniform(7.0, 70.0)
        P = random_quad(rng, side, rng.uniform([60, 60], [W - 60, H - 60]))
        img = to_u8(paint(grass(rng), P, RED))
        det = detect_target(img)
        c, area = polygon_centroid(P)
        assert det is not None, f"side {side:.1f} px, area {area:.0f} px"
        assert np.hypot(*(det.pixel_xy - c)) < 0.5
        # Pixels change only along the outline (edge coverage, corners cut by the opening).
        perimeter = np.sum(np.hypot(*(P - np.roll(P, 1, axis=0)).T))
        assert abs(det.area_px - area) < 0.5 * perimeter
        x, y, w, h = det.bbox
        assert x <= c[0] <= x + w and y <= c[1] <= y + h
        assert not det.touches_border
        assert 1.0 <= det.aspect_ratio <= 4.0


def test_confidence_is_purity_times_shape_score():
    rng = np.random.default_rng(7)
    P = np.array([[300.0, 200.0], [340.0, 200.0], [340.0, 240.0], [300.0, 240.0]])  # axis-aligned 40 px square
    det = detect_target(to_u8(paint(grass(rng, noise_sigma=0.0), P, RED)))
    # Solid square: shape score 1; purity = saturation of the cloth colour, less for the
    # half-covered edge pixels (one pixel ring of 160 out of ~1680).
    assert det is not None
    assert det.confidence == pytest.approx(hsv_of(RED)[1] / 255.0, abs=0.02)
    assert 0.0 <= det.confidence <= 1.0
    assert SQUARE_COMPACTNESS == pytest.approx(0.955, abs=1e-3)


# ---------------------------------------------------------------- out of frame


@pytest.mark.parametrize(
    "center_xy",
    [(5.0, 240.0), (634.0, 200.0), (320.0, 3.0), (300.0, 476.0), (4.0, 6.0), (636.0, 474.0)],
    ids=["left", "right", "top", "bottom", "top-left", "bottom-right"],
)
def test_partially_out_of_frame_target_gives_centroid_of_visible_part(center_xy):
    rng = np.random.default_rng(11)
    P = random_quad(rng, 36.0, center_xy)
    visible = clip_to_image(P)
    c_vis, a_vis = polygon_centroid(visible)
    c_full, _ = polygon_centroid(P)
    det = detect_target(to_u8(paint(grass(rng), P, RED)))
    assert det is not None
    assert det.touches_border
    assert np.hypot(*(det.pixel_xy - c_vis)) < 0.5
    assert np.hypot(*(c_full - c_vis)) > 2.0  # the visible centroid really differs from the full one
    assert det.area_px == pytest.approx(a_vis, rel=0.15)


# ---------------------------------------------------------------- rejection


@pytest.mark.parametrize(
    "rgb, reason",
    [
        ((150, 85, 50), "hue"),  # brick brown, hue 21 deg
        ((128, 70, 27), "hue"),  # russet, hue 25 deg
        ((160, 100, 40), "hue"),  # rust/ochre, hue 30 deg
        ((140, 100, 95), "sat"),  # dusty red-brown, saturation 0.32
        ((188, 143, 143), "sat"),  # rosy brown
        ((48, 18, 14), "val"),  # very dark maroon-brown
        ((122, 29, 22), "val"),  # flat_field's reddish car as rendered (HSV 2, 209, 122)
        ((199, 92, 46), "hue"),  # flat_field's orange-red tarp as rendered (HSV 9, 196, 199)
    ],
)
def test_reddish_brown_distractors_rejected_by_thresholds(rgb, reason):
    cfg = DetectorConfig()
    h, s, v = hsv_of(rgb)
    # The test colour really is outside the band it is meant to probe, with margin.
    if reason == "hue":
        assert cfg.hue_low_max + 2 <= h <= cfg.hue_high_min - 2
    elif reason == "sat":
        assert s <= cfg.sat_min - 20
    else:
        assert v <= cfg.val_min - 10
    rng = np.random.default_rng(3)
    img = grass(rng)
    blobs = [random_quad(rng, 50.0, (150 + 170 * i, 140 + 90 * (i % 2))) for i in range(3)]
    for P in blobs:
        img = paint(img, P, rgb)
    assert detect_target(to_u8(img)) is None
    # The same image with the cloth in it: the cloth is found, not a distractor.
    T = random_quad(rng, 25.0, (320, 380))
    det = detect_target(to_u8(paint(img, T, RED)))
    assert det is not None and np.hypot(*(det.pixel_xy - polygon_centroid(T)[0])) < 0.5
    # Control: the distractor shapes painted red are detected.
    det = detect_target(to_u8(paint(grass(rng), blobs[0], RED)))
    assert det is not None and np.hypot(*(det.pixel_xy - polygon_centroid(blobs[0])[0])) < 0.5


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 45.0, 90.0, 135.0])
def test_thin_red_line_rejected_by_shape_limits(angle_deg):
    rng = np.random.default_rng(5)
    img = grass(rng)
    d = np.array([np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))])
    n = np.array([-d[1], d[0]])
    c = np.array([320.0, 240.0])
    half_len, half_width = 80.3, 2.6  # ends not on pixel boundaries: no half-covered ties
    P = np.array([c + sl * half_len * d + sw * half_width * n for sl, sw in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    img = to_u8(paint(img, P, RED))
    assert (red_mask(img) > 0).sum() > 500  # the line is red and thick enough to survive the opening
    assert detect_target(img) is None
    relaxed = DetectorConfig(min_fill_ratio=0.0, max_aspect_ratio=1e6, min_compactness=0.0)
    det = detect_target(img, relaxed)
    assert det is not None and det.aspect_ratio > 10.0
    assert np.hypot(*(det.pixel_xy - c)) < 0.5


def test_red_ring_rejected_by_compactness():
    # Annulus radii R, r: compactness = (R^2 - r^2) / (R^2 + r^2) = 0.36 for r = 0.7 R.
    img = to_u8(grass(np.random.default_rng(8)))
    cv2.circle(img, (320, 240), 30, RED, thickness=-1)
    cv2.circle(img, (320, 240), 21, GREEN, thickness=-1)
    assert detect_target(img) is None
    det = detect_target(img, DetectorConfig(min_compactness=0.2))
    assert det is not None and np.hypot(*(det.pixel_xy - [320.0, 240.0])) < 0.5


def test_too_small_blobs_rejected_by_area():
    rng = np.random.default_rng(9)
    img = to_u8(grass(rng))
    img[100:103, 200:203] = RED  # 9 px: survives a 3x3 opening, under min_area_px = 12
    img[300:302, 400:402] = RED  # 4 px: removed by the opening
    assert detect_target(img) is None
    det = detect_target(img, DetectorConfig(min_area_px=4))
    assert det is not None and det.area_px == 9
    np.testing.assert_allclose(det.pixel_xy, [201.0, 101.0])
    img[200:205, 500:505] = RED  # 25 px
    det = detect_target(img)
    assert det is not None and det.area_px == 25
    np.testing.assert_allclose(det.pixel_xy, [502.0, 202.0])


def test_too_large_blob_rejected_by_area():
    img = to_u8(grass(np.random.default_rng(10)))
    img[50:350, 50:350] = RED
    assert detect_target(img) is None
    assert detect_target(img, DetectorConfig(max_area_px=100_000)).area_px == 300 * 300


# ---------------------------------------------------------------- noise


@pytest.mark.parametrize("seed", range(3))
def test_robust_to_sensor_noise_and_impulses(seed):
    rng = np.random.default_rng(200 + seed)
    for _ in range(5):
        P = random_quad(rng, rng.uniform(12.0, 50.0), rng.uniform([80, 80], [W - 80, H - 80]))
        img = paint(grass(rng, noise_sigma=0.0), P, RED)
        img = img + rng.normal(0.0, 12.0, img.shape)  # Gaussian sensor noise, sigma 12 DN per channel
        img = to_u8(img)
        hit = rng.random((H, W)) < 0.003  # 0.3% impulse pixels of random colour
        img[hit] = rng.integers(0, 256, (int(hit.sum()), 3), dtype=np.uint8)
        det = detect_target(img)
        assert det is not None
        assert np.hypot(*(det.pixel_xy - polygon_centroid(P)[0])) < 0.5


# ---------------------------------------------------------------- choice among candidates


def test_two_blobs_prior_picks_nearer_else_larger():
    rng = np.random.default_rng(12)
    big = random_quad(rng, 40.0, (150.0, 150.0))
    small = random_quad(rng, 20.0, (480.0, 330.0))
    img = to_u8(paint(paint(grass(rng), big, RED), small, RED))
    c_big, c_small = polygon_centroid(big)[0], polygon_centroid(small)[0]
    det = detect_target(img)
    assert np.hypot(*(det.pixel_xy - c_big)) < 0.5
    det = detect_target(img, prior_xy=(450.0, 300.0))
    assert np.hypot(*(det.pixel_xy - c_small)) < 0.5
    det = detect_target(img, prior_xy=np.array([250.0, 200.0]))
    assert np.hypot(*(det.pixel_xy - c_big)) < 0.5


# ---------------------------------------------------------------- inputs


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="uint8"):
        detect_target(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        detect_target(np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="hue"):
        DetectorConfig(hue_low_max=170, hue_high_min=10)
    with pytest.raises(ValueError, match="area"):
        DetectorConfig(min_area_px=100, max_area_px=10)


def test_detection_is_frozen():
    det = Detection(pixel_xy=np.zeros(2), area_px=1, confidence=1.0, bbox=(0, 0, 1, 1))
    with pytest.raises(AttributeError):
        det.area_px = 2  # type: ignore[misc]


def test_closing_fills_pinholes_in_the_cloth():
    img = to_u8(grass(np.random.default_rng(13)))
    img[200:236, 300:336] = RED
    img[204:232:5, 304:332:5] = GREEN  # 36 isolated one-pixel holes, >= 4 px from the edge
    det = detect_target(img)
    assert det is not None and det.area_px == 36 * 36
    assert detect_target(img, DetectorConfig(kernel_px=1)).area_px == 36 * 36 - 36


def test_mask_accepted_is_whether_detect_in_mask_finds_anything():
    """The analytic camera's bool-only question against the full detector, on masks of random
    ellipses, slivers and speckle (one blob or several; both answers occur)."""
    import cv2

    from localization.detection import DetectorConfig, detect_in_mask, mask_accepted

    rng = np.random.default_rng(11)
    config = DetectorConfig()
    answers = []
    for _ in range(400):
        mask = np.zeros((60, 80), np.uint8)
        for _ in range(int(rng.integers(1, 4))):
            centre = (int(rng.integers(5, 75)), int(rng.integers(5, 55)))
            axes = (int(rng.integers(1, 12)), int(rng.integers(1, 4)))
            cv2.ellipse(mask, centre, axes, float(rng.uniform(0, 180)), 0, 360, 255, -1)
        mask[rng.random(mask.shape) < 0.02] = 255
        want = detect_in_mask(mask, config) is not None
        assert mask_accepted(mask, config) == want
        answers.append(want)
    assert 20 < sum(answers) < 380  # (355 of 400 with this seed)
