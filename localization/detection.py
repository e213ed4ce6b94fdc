"""Colour segmentation of the red target cloth (thesis 2.5: the bright red cloth).

Pipeline of :func:`detect_target`: HSV threshold (two red hue bands) ->
morphological opening then closing -> connected components (outer contours) ->
area and shape limits -> choice of one component (nearest a prior pixel if
given, else the largest confident one).

Pixel convention: OpenCV's. Pixel (column i, row j) has its centre at
(x, y) = (i, j), x to the right and y down, the same convention as
``cv2.fillPoly`` and image moments. A renderer that puts pixel centres at
(i + 0.5, j + 0.5) needs 0.5 px added to ``pixel_xy``.

Pure numpy/OpenCV; never imports the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# Affine-invariant compactness area / (4 pi sqrt(det Sigma)) of a solid square
# (and of any parallelogram, hence of a square seen under weak perspective):
# 3 / pi. A solid ellipse scores 1, rings, L shapes and scattered blobs less.
SQUARE_COMPACTNESS = 3.0 / np.pi


@dataclass(frozen=True)
class DetectorConfig:
    """Thresholds of the red-cloth detector.

    Hue is OpenCV's 0-179 scale (degrees / 2); red wraps around 0, so a pixel
    is red when ``hue <= hue_low_max`` or ``hue >= hue_high_min``. Saturation
    and value are 0-255.

    Shape limits, computed on each connected component:
    - ``fill_ratio`` = area / bounding-box area (a square at 45 deg: 0.5);
    - ``aspect_ratio`` = major / minor axis from the second central moments,
      sqrt(lambda_max / lambda_min): rotation invariant, 1 for a square,
      large for lines; ``max_aspect_ratio`` 4 admits a square seen 15 deg
      above the horizon;
    - ``compactness`` = area / (4 pi sqrt(det Sigma)), Sigma the pixel
      covariance: affine invariant, 0.955 for any parallelogram, 1 for an
      ellipse, low for rings, L shapes and ragged clutter.

    The colour defaults are set on frames rendered from scenes/flat_field.yaml
    and hilly.yaml (flat shading), HSV medians: cloth (0, 240, 217); reddish
    car (2, 209, 105-122), rejected by value; orange-red tarp (8-9, 196, 200),
    rejected by hue. Lit shading gives the cloth (1, 184, 147), still
    accepted at gain 1. Scenes with other colours need their own thresholds.
    """

    hue_low_max: int = 5  # red band 1: hue in [0, hue_low_max] (10 deg)
    hue_high_min: int = 175  # red band 2: hue in [hue_high_min, 179]
    sat_min: int = 170
    val_min: int = 135  # "bright" red: rejects dark red (the scene's car) at any hue
    kernel_px: int = 3  # square structuring element; <= 1 disables morphology
    min_area_px: int = 12
    max_area_px: int = 60_000
    min_fill_ratio: float = 0.3
    max_aspect_ratio: float = 4.0
    min_compactness: float = 0.6

    def __post_init__(self) -> None:
        if not (0 <= self.hue_low_max < self.hue_high_min <= 179):
            raise ValueError(f"need 0 <= hue_low_max < hue_high_min <= 179 (OpenCV hue), got {self.hue_low_max}, {self.hue_high_min}")
        if not (0 <= self.sat_min <= 255 and 0 <= self.val_min <= 255):
            raise ValueError(f"sat_min and val_min must be in 0..255, got {self.sat_min}, {self.val_min}")
        if not (0 < self.min_area_px <= self.max_area_px):
            raise ValueError(f"need 0 < min_area_px <= max_area_px, got {self.min_area_px}, {self.max_area_px}")
        if self.max_aspect_ratio < 1.0:
            raise ValueError(f"max_aspect_ratio must be >= 1, got {self.max_aspect_ratio}")


@dataclass(frozen=True)
class Detection:
    """One detected target blob.

    ``pixel_xy`` (2,) float: sub-pixel centroid (first image moments of the
    chosen component, after morphology). ``area_px``: pixel count. ``bbox``:
    (x, y, w, h) in pixels. ``touches_border``: the blob reaches the image
    edge, so the centroid is that of the visible part only.

    ``confidence`` in [0, 1] = colour purity x shape score, where colour
    purity is the component's mean saturation / 255 and shape score is
    min(1, compactness / SQUARE_COMPACTNESS) (1 for a solid square or any
    quadrilateral close to a parallelogram).
    """

    pixel_xy: np.ndarray
    area_px: int
    confidence: float
    bbox: tuple[int, int, int, int]
    aspect_ratio: float = 1.0
    fill_ratio: float = 1.0
    touches_border: bool = False


def red_mask(image_rgb: np.ndarray, config: DetectorConfig = DetectorConfig()) -> np.ndarray:
    """(H, W) uint8 mask (255 = red) of ``image_rgb`` (H, W, 3) uint8, before morphology."""
    hsv = _hsv(image_rgb)
    return _threshold(hsv, config)


def _hsv(image_rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image_rgb, cv2.COLOR_RGB2HSV)


def _threshold(hsv: np.ndarray, config: DetectorConfig) -> np.ndarray:
    # Two bands, not one band on a red/blue-swapped image: the swap reflects
    # the hue circle exactly, but OpenCV's rounding of hue then moves the band
    # edges by one unit for ~0.5% of red pixels.
    low = cv2.inRange(hsv, (0, config.sat_min, config.val_min), (config.hue_low_max, 255, 255))
    high = cv2.inRange(hsv, (config.hue_high_min, config.sat_min, config.val_min), (179, 255, 255))
    return cv2.bitwise_or(low, high, dst=low)


def _validate(image_rgb: np.ndarray) -> None:
    if not isinstance(image_rgb, np.ndarray) or image_rgb.ndim != 3 or image_rgb.shape[2] != 3:
        raise ValueError(f"image_rgb must be an (H, W, 3) array, got shape {getattr(image_rgb, 'shape', None)}")
    if image_rgb.dtype != np.uint8:
        raise ValueError(f"image_rgb must be uint8, got {image_rgb.dtype}")


_KERNELS: dict[int, np.ndarray] = {}


def _kernel(size: int) -> np.ndarray:
    k = _KERNELS.get(size)
    if k is None:  # one read-only kernel per size (built once, not per frame)
        k = _KERNELS[size] = np.ones((size, size), np.uint8)
        k.flags.writeable = False
    return k


def candidate_rgb_box(config: DetectorConfig) -> tuple[tuple[int, int, int], tuple[int, int, int]] | None:
    """(lo, hi) inclusive 8-bit RGB bounds holding every colour the colour threshold can accept
    (R >= val_min, G <= g_max: see :func:`_candidate_box`), or None when the red bands reach
    outside hue [0, 25] and [155, 179], where that bound is not proven. A colour outside the box
    is never part of the mask, so a renderer may skip pixels that can only show such colours."""
    if config.hue_low_max > 25 or config.hue_high_min < 155:
        return None
    g_max = min(255, 256 - config.sat_min + (255 * (config.hue_low_max + 1) + 29) // 30)
    return (config.val_min, 0, 0), (255, g_max, 255)


_EXACT_COLOURS = 1 << 21  # colour boxes up to this many colours are tried one by one (about 20 ms)


def colours_can_pass(lo, hi, config: DetectorConfig = DetectorConfig(), g_over_r_min: float = 0.0) -> bool:
    """Can any 8-bit RGB colour in the box ``lo`` .. ``hi`` ((3,) each, inclusive) pass the colour
    threshold? Only the part of the box inside :func:`candidate_rgb_box` can hold one.

    ``g_over_r_min``: the colours are known to have G >= g_over_r_min R before their rounding to
    8 bits (a textured surface's channels are correlated: grass is never much redder than green), so
    a colour with G8 < g_over_r_min (R8 - 2) - 5 is left out (the pixel's 8-bit rounding and a GPU's
    fixed-point texture filtering move each channel by a few units; this allows five). Every remaining
    colour is thresholded (:func:`red_mask`) when there are at most 2^21 of them; more give True
    (not ruled out). A renderer may leave black every pixel that can only show colours for which
    this is False."""
    lo = np.clip(np.asarray(lo, int).reshape(3), 0, 255)
    hi = np.clip(np.asarray(hi, int).reshape(3), 0, 255)
    if np.any(hi < lo):
        return False
    box = candidate_rgb_box(config)
    if box is not None:  # every passing colour is inside the candidate box: only its part of ours counts
        lo, hi = np.maximum(lo, box[0]), np.minimum(hi, box[1])
        if np.any(hi < lo):
            return False
    if g_over_r_min > 0.0:  # every colour kept below has G >= g_over_r_min (R - 2) - 5 >= that at R = lo
        lo[1] = max(lo[1], int(np.ceil(g_over_r_min * (lo[0] - 2.0) - 5.0)))
        if hi[1] < lo[1]:
            return False
    n = int(np.prod(hi - lo + 1))
    if n > _EXACT_COLOURS:
        return True
    axes = [np.arange(a, b + 1, dtype=np.uint8) for a, b in zip(lo, hi)]
    rgb = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if g_over_r_min > 0.0:
        rgb = rgb[rgb[:, 1] >= g_over_r_min * (rgb[:, 0] - 2.0) - 5.0]
    return bool(len(rgb)) and bool(red_mask(rgb.reshape(1, -1, 3), config).any())


def _candidate_box(image_rgb: np.ndarray, config: DetectorConfig, black_outside=None, within=None) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) crop holding every pixel that can pass the colour threshold, with a margin
    wider than the morphology reaches; None when no pixel can; the whole image when unsure.

    OpenCV's 8-bit RGB -> HSV gives a hue in [30, 150] (of 0-179) whenever red is not the largest
    channel, so with both red bands inside [0, 25] and [155, 179] a red pixel has V = R; its
    saturation round(255 (V - min) / V) >= sat_min bounds min(G, B) <= 256 - sat_min, and for
    hue <= hue_low_max (G >= B) G - B <= (V - min) (hue_low_max + 1) / 30. So every mask pixel has
    R >= val_min and G <= 256 - sat_min + 255 (hue_low_max + 1) / 30 (one cheap cv2.inRange on the
    RGB image; tests/test_detection_crop.py checks it on all 2^24 colours). Opening cannot grow the
    mask and closing grows it by less than ``kernel_px``: outside the crop the mask stays zero,
    and inside it every morphology and contour result is that of the whole image.

    ``black_outside`` (x0, y0, x1, y1): the image is black outside it (a partial frame); black is no
    candidate when val_min > 0, so only that part is searched, for the same box. ``within`` (x0, y0,
    x1, y1): no pixel outside it passes the colour threshold (the caller knows: a whole rendered frame
    with its partial rectangle); only there is searched. The box may then be smaller than the whole
    image's (candidates outside that never pass are left out), but it still holds every mask pixel
    with the morphology's margin, so the detection is the same."""
    h, w = image_rgb.shape[:2]
    box = candidate_rgb_box(config)
    if box is None:
        return 0, 0, w, h
    region = within if within is not None else black_outside if box[0][0] > 0 else None
    if region is not None:
        rx0, ry0, rx1, ry1 = region
        if rx1 <= rx0 or ry1 <= ry0:
            return None  # all black
        bx, by, bw, bh = cv2.boundingRect(cv2.inRange(image_rgb[ry0:ry1, rx0:rx1], box[0], box[1]))
        bx, by = bx + rx0, by + ry0
    else:
        bx, by, bw, bh = cv2.boundingRect(cv2.inRange(image_rgb, box[0], box[1]))
    if bw == 0 or bh == 0:
        return None
    pad = 2 * max(config.kernel_px, 1) + 2
    return max(bx - pad, 0), max(by - pad, 0), min(bx + bw + pad, w), min(by + bh + pad, h)


def detect_target(
    image_rgb: np.ndarray,
    config: DetectorConfig = DetectorConfig(),
    prior_xy=None,
    black_outside=None,
    within=None,
) -> Detection | None:
    """Find the red target in ``image_rgb`` (H, W, 3) uint8 RGB; None if nothing passes.

    ``prior_xy`` (2,) pixels: if given, the accepted component whose centroid
    is nearest to it wins (tracking); otherwise the one with the largest
    area x confidence. ``black_outside`` (x0, y0, x1, y1) px: the image is black
    outside that rectangle (a rendered partial frame), so the search for red
    pixels can skip the rest; the result is the same. ``within`` (x0, y0, x1, y1)
    px: no pixel outside that rectangle passes the colour threshold (a whole
    rendered frame whose partial rectangle is known): the same, for any image.
    """
    _validate(image_rgb)
    if black_outside is None and within is None:
        box = _candidate_box(image_rgb, config)
    else:
        box = _candidate_box(image_rgb, config, black_outside, within)
    if box is None:
        return None  # no pixel can pass the colour threshold: the mask is empty
    x0, y0, x1, y1 = box
    # The threshold, morphology and contours of the crop are those of the whole image (_candidate_box)
    hsv = _hsv(image_rgb[y0:y1, x0:x1])
    return detect_in_mask(_threshold(hsv, config), config, hsv[:, :, 1], prior_xy, offset_xy=(x0, y0), image_hw=image_rgb.shape[:2])


def detect_in_mask(
    mask: np.ndarray, config: DetectorConfig = DetectorConfig(), saturation=None, prior_xy=None, *, offset_xy=(0, 0), image_hw=None
) -> Detection | None:
    """:func:`detect_target` from its colour mask on: ``mask`` (H, W) uint8 (255 = red, before
    morphology), ``saturation`` (H, W) the HSV saturation channel for the colour purity (None: a
    pure-colour mask: purity 1). Acceptance never depends on the purity (it only ranks blobs).
    ``mask`` may be a crop of the image at ``offset_xy`` (x0, y0) px of an image of ``image_hw``
    (height, width) px (default: the mask is the whole image); results are in image pixels."""
    height, width = mask.shape[:2] if image_hw is None else image_hw
    x0, y0 = offset_xy
    best: Detection | None = None
    best_key = np.inf
    prior = None if prior_xy is None else np.asarray(prior_xy, dtype=float).reshape(2)
    for (gx, gy, cw, ch), comp, m, area, fill, aspect, compactness in _accepted_blobs(mask, config, offset_xy):
        purity = 1.0 if saturation is None else cv2.mean(saturation[gy - y0 : gy - y0 + ch, gx - x0 : gx - x0 + cw], mask=comp)[0] / 255.0
        # min/max: np.clip's value for a finite scalar, without its ~5 us of overhead
        confidence = float(min(max(purity * min(1.0, compactness / SQUARE_COMPACTNESS), 0.0), 1.0))
        xy = np.array([m["m10"] / m["m00"] + gx, m["m01"] / m["m00"] + gy])
        det = Detection(
            pixel_xy=xy,
            area_px=area,
            confidence=confidence,
            bbox=(gx, gy, cw, ch),
            aspect_ratio=aspect,
            fill_ratio=fill,
            touches_border=gx == 0 or gy == 0 or gx + cw == width or gy + ch == height,
        )
        key = float(np.hypot(*(xy - prior))) if prior is not None else -area * confidence
        if key < best_key:
            best, best_key = det, key
    return best


def mask_accepted(mask: np.ndarray, config: DetectorConfig = DetectorConfig()) -> bool:
    """Whether :func:`detect_in_mask` of ``mask`` finds anything (the same acceptance, without
    building the detection: the analytic camera asks only this)."""
    return next(_accepted_blobs(mask, config, (0, 0)), None) is not None


def _accepted_blobs(mask: np.ndarray, config: DetectorConfig, offset_xy):
    """The blobs of ``mask`` (before morphology) that pass the area and shape limits, in contour
    order: ((x, y, w, h) bbox in image px, the blob's mask over its bbox, its moments, area px,
    fill ratio, aspect ratio, compactness)."""
    x0, y0 = offset_xy
    if config.kernel_px > 1:
        k = _kernel(config.kernel_px)
        # Opening removes isolated speckle and thin lines; closing then fills
        # pinholes that noise punches into the cloth.
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k)

    # Outer contours cost ~0.07 ms on a 640 x 480 frame, connected-component
    # labelling ~1 ms. Components are 8-connected (findContours' foreground);
    # a component's pixels are its filled outer contour AND the mask, so
    # holes stay out of its moments. Contours come in whole-image pixels (offset).
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(x0, y0))
    for contour in contours:
        gx, gy, cw, ch = cv2.boundingRect(contour)
        if cw * ch < config.min_area_px:
            continue  # area <= bounding-box area
        roi = mask[gy - y0 : gy - y0 + ch, gx - x0 : gx - x0 + cw]
        if len(contours) == 1:
            # the only outer contour: every red pixel lies inside it and every pixel of its box inside
            # it is red or a hole's, so "filled contour AND mask" is the box's mask itself
            comp = roi
        else:
            comp = np.zeros((ch, cw), np.uint8)
            cv2.drawContours(comp, [contour], -1, 255, thickness=cv2.FILLED, offset=(-gx, -gy))
            cv2.bitwise_and(comp, roi, dst=comp)
        m = cv2.moments(comp, binaryImage=True)
        area = int(round(m["m00"]))
        if area < config.min_area_px or area > config.max_area_px:
            continue
        fill = area / float(cw * ch)
        if fill < config.min_fill_ratio:
            continue
        a, b, c = m["mu20"] / area, m["mu11"] / area, m["mu02"] / area
        half_diff = np.hypot(0.5 * (a - c), b)
        lam_max = 0.5 * (a + c) + half_diff
        lam_min = 0.5 * (a + c) - half_diff
        if lam_min <= 0.0:
            continue  # a single row or column of pixels
        aspect = float(np.sqrt(lam_max / lam_min))
        if aspect > config.max_aspect_ratio:
            continue
        compactness = area / (4.0 * np.pi * np.sqrt(lam_max * lam_min))
        if compactness < config.min_compactness:
            continue
        yield (gx, gy, cw, ch), comp, m, area, fill, aspect, compactness
