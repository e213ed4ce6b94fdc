"""The detector's crop (``_candidate_box``) cannot change a detection.

1. Exhaustively, on all 2^24 RGB colours: every pixel OpenCV's HSV threshold accepts satisfies the
   crop's cheap RGB condition (R >= val_min, G <= g_max), for the default thresholds and extreme ones.
2. The detector with the crop against the same detector on the whole image (the crop forced to the
   full frame: the code as it was), on synthetic scenes built to stress it (blobs at the image
   border and at the crop's edge, speckle, the scene's orange tarp and dark red car colours, noise).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import localization.detection as det
from localization.detection import DetectorConfig, detect_target, red_mask


@pytest.fixture(scope="module")
def all_colours() -> np.ndarray:
    v = np.arange(1 << 24, dtype=np.uint32)
    rgb = np.stack([(v >> 16) & 255, (v >> 8) & 255, v & 255], axis=-1).astype(np.uint8)
    return rgb.reshape(4096, 4096, 3)


@pytest.mark.parametrize(
    "kw",
    [
        {},
        dict(sat_min=0),
        dict(sat_min=255),
        dict(val_min=0),
        dict(val_min=255),
        dict(hue_low_max=0),
        dict(hue_low_max=25),
        dict(hue_high_min=155),
        dict(hue_high_min=179),
        dict(sat_min=60, val_min=40, hue_low_max=20),
    ],
)
def test_every_red_pixel_passes_the_crop_condition(all_colours, kw):
    cfg = DetectorConfig(**kw)
    mask = red_mask(all_colours, cfg) > 0
    lo, hi = det.candidate_rgb_box(cfg)  # what the crop and the rendered camera's partial frames rely on
    cand = cv2.inRange(all_colours, lo, hi) > 0
    assert mask.any()
    assert not np.any(mask & ~cand)
    if not kw:
        assert cand.mean() < 0.3  # and, with the default thresholds, it excludes three quarters of them


def _scene(rng, h=240, w=320) -> np.ndarray:
    img = np.empty((h, w, 3), np.uint8)
    img[:] = (52, 74, 30)  # grass
    img[: h // 5] = (150, 190, 235)  # sky
    cloth, tarp, car = (217, 13, 11), (200, 92, 46), (115, 28, 22)
    for colour in (cloth, cloth, tarp, car):
        for _ in range(rng.integers(0, 3)):
            cx, cy = rng.integers(-5, w + 5), rng.integers(-5, h + 5)
            half = rng.integers(1, 14)
            poly = np.array(
                [[cx - half, cy - half], [cx + half, cy - half // 2], [cx + half // 2, cy + half], [cx - half, cy + half]], np.int32
            )
            cv2.fillPoly(img, [poly], colour)
    for _ in range(rng.integers(0, 20)):  # speckle of cloth colour: opened away
        img[rng.integers(0, h), rng.integers(0, w)] = cloth
    if rng.random() < 0.5:
        noise = rng.normal(0, rng.uniform(2, 25), img.shape)
        img = np.clip(img + noise + 0.5, 0, 255).astype(np.uint8)
    return img


def _same_detection(a, b) -> bool:
    """Both None, or the same detection in every field; whether there was one."""
    assert (a is None) == (b is None)
    if a is None:
        return False
    np.testing.assert_array_equal(a.pixel_xy, b.pixel_xy)
    assert (a.area_px, a.confidence, a.bbox, a.aspect_ratio, a.fill_ratio, a.touches_border) == (
        b.area_px, b.confidence, b.bbox, b.aspect_ratio, b.fill_ratio, b.touches_border,
    )  # aligned by hand # fmt: skip
    return True


def _detect_whole(img, cfg, prior):
    orig = det._candidate_box
    det._candidate_box = lambda image, config: (0, 0, image.shape[1], image.shape[0])
    try:
        return detect_target(img, cfg, prior)
    finally:
        det._candidate_box = orig


@pytest.mark.parametrize("kw", [{}, dict(kernel_px=1), dict(kernel_px=4), dict(min_area_px=4, min_compactness=0.3)])
def test_crop_gives_the_whole_image_detection(kw):
    cfg = DetectorConfig(**kw)
    rng = np.random.default_rng(42)
    found = cropped_any = 0
    for i in range(300):
        img = _scene(rng)
        prior = None if i % 3 == 0 else rng.uniform(0, 320, 2)
        found += _same_detection(detect_target(img, cfg, prior), _detect_whole(img, cfg, prior))
        box = det._candidate_box(img, cfg)
        cropped_any += box is None or box != (0, 0, 320, 240)
    assert found > 100 and cropped_any > 100  # the cases do find blobs, and do crop


@pytest.mark.parametrize("kw", [{}, dict(kernel_px=4), dict(val_min=0, sat_min=200)])
def test_a_black_outside_hint_gives_the_same_detection(kw):
    """``detect_target(..., black_outside=rect)`` on an image that is black outside ``rect`` (a rendered
    partial frame) searches only the rectangle; the detection is the one without the hint (with
    val_min = 0 black is a candidate colour, and the hint is not used)."""
    cfg = DetectorConfig(**kw)
    rng = np.random.default_rng(8)
    found = 0
    for i in range(200):
        img = _scene(rng)
        x0, y0 = int(rng.integers(0, 160)), int(rng.integers(0, 120))
        x1, y1 = min(x0 + int(rng.integers(0, 240)), 320), min(y0 + int(rng.integers(0, 180)), 240)
        outside = np.ones(img.shape[:2], bool)
        outside[y0:y1, x0:x1] = False
        img[outside] = 0
        prior = None if i % 3 == 0 else rng.uniform(0, 320, 2)
        a = detect_target(img, cfg, prior, black_outside=(x0, y0, x1, y1))
        b = detect_target(img, cfg, prior)
        assert (a is None) == (b is None)
        if a is not None:
            found += 1
            np.testing.assert_array_equal(a.pixel_xy, b.pixel_xy)
            assert (a.area_px, a.confidence, a.bbox, a.touches_border) == (b.area_px, b.confidence, b.bbox, b.touches_border)
    assert found > 20


@pytest.mark.parametrize("kw", [{}, dict(kernel_px=4), dict(val_min=0, sat_min=200)])
def test_a_within_bound_gives_the_same_detection(kw):
    """``detect_target(..., within=rect)``: no pixel outside ``rect`` passes the colour threshold (a whole
    rendered frame with its partial rectangle), the rest of the image as it is (grass, sky, the tarp's
    and the car's near-red colours): only the rectangle is searched, and the detection is the one
    without the bound. The rectangles are every mask pixel's bounding box widened by 0-30 px."""
    from localization.detection import red_mask

    cfg = DetectorConfig(**kw)
    rng = np.random.default_rng(9)
    found = narrowed = 0
    for i in range(300):
        img = _scene(rng)
        ys, xs = np.nonzero(red_mask(img, cfg))
        if xs.size:
            m = rng.integers(0, 31, 4)
            x0, y0 = max(int(xs.min()) - m[0], 0), max(int(ys.min()) - m[1], 0)
            rect = (x0, y0, min(int(xs.max()) + 1 + m[2], 320), min(int(ys.max()) + 1 + m[3], 240))
        else:
            rect = (0, 0, 0, 0)  # nothing passes anywhere
        prior = None if i % 3 == 0 else rng.uniform(0, 320, 2)
        found += _same_detection(detect_target(img, cfg, prior, within=rect), detect_target(img, cfg, prior))
        whole, bounded = det._candidate_box(img, cfg), det._candidate_box(img, cfg, within=rect)
        narrowed += whole != bounded  # candidates outside the bound (that never pass) were left out
    assert found > 50 and narrowed > 20
