"""Synthetic orthophotos and frames for the registration benchmark and tests (not a benchmark).

:func:`synthetic_orthophoto` paints a rural-looking texture (fields with crop rows in their own
directions, roads, hedges, trees, buildings, multi-scale noise) deterministically from a
``numpy.random.Generator``: registration needs texture at the map's resolution, which a flat
colour or a repetitive tile would not give. :func:`render_frame` views such a map through a
flat-ground camera homography, with a photometric change, as a crude stand-in for a frame
rendered on another day.
"""

from __future__ import annotations

import cv2
import numpy as np


def _noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: float) -> np.ndarray:
    """Smooth noise of unit-ish amplitude with features about ``cell_px`` across: (H, W) float32."""
    h, w = shape
    small = rng.standard_normal((max(2, int(h / cell_px) + 2), max(2, int(w / cell_px) + 2))).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def synthetic_orthophoto(
    rng: np.random.Generator,
    shape_px: tuple[int, int] = (1024, 1024),
    n_fields: int = 30,
    *,
    appearance: np.random.Generator | None = None,
) -> np.ndarray:
    """A textured synthetic orthophoto: (H, W, 3) uint8 RGB, ``shape_px`` = (H, W).

    The layout (fields, crop-row directions, roads, buildings, trees) comes from ``rng``; the
    appearance (field colours, row contrast, soil noise) from ``appearance`` if given, else
    from ``rng`` too: the same layout with another ``appearance`` is the same place in
    another season.
    """
    h, w = shape_px
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    # layout, all from rng: fields are Voronoi cells with their own crop-row direction and period
    seeds = rng.uniform([0, 0], [w, h], (n_fields, 2)).astype(np.float32)
    theta = rng.uniform(0, np.pi, n_fields).astype(np.float32)
    period = rng.uniform(3.0, 9.0, n_fields).astype(np.float32)
    road_pts = [np.cumsum(rng.normal(0, 1, (6, 2)) * [w / 4, h / 4], axis=0) + rng.uniform([0, 0], [w, h]) for _ in range(4)]
    road_style = [(rng.random() < 0.5, int(rng.integers(4, 9))) for _ in range(4)]
    n_build = max(1, (h * w) // 60000)
    build = [
        (rng.uniform([0, 0], [w, h]), rng.uniform(10, 40, 2), float(rng.uniform(0, 90)), int(rng.integers(0, 3))) for _ in range(n_build)
    ]
    n_tree = (h * w) // 2500
    trees = [
        ((int(rng.uniform(0, w)), int(rng.uniform(0, h))), int(rng.integers(2, 7)), int(rng.integers(30, 60)), int(rng.integers(70, 100)))
        for _ in range(n_tree)
    ]
    look = rng if appearance is None else appearance
    best = np.full((h, w), np.inf, np.float32)
    label = np.zeros((h, w), np.int32)
    for k, (sx, sy) in enumerate(seeds):
        d = (xx - sx) ** 2 + (yy - sy) ** 2
        closer = d < best
        best[closer] = d[closer]
        label[closer] = k
    palette = np.array([[70, 110, 40], [110, 140, 50], [160, 150, 80], [120, 90, 60], [90, 120, 70], [180, 170, 110]], np.float32)
    colour = palette[look.integers(0, len(palette), n_fields)] * look.uniform(0.8, 1.2, (n_fields, 1)).astype(np.float32)
    contrast = look.uniform(0.05, 0.25, n_fields).astype(np.float32)
    phase = (xx * np.cos(theta)[label] + yy * np.sin(theta)[label]) * (2 * np.pi / period[label])
    rows = 1.0 + contrast[label] * np.sin(phase)
    texture = 1.0 + 0.12 * _noise(look, shape_px, 40.0) + 0.08 * _noise(look, shape_px, 8.0) + 0.05 * _noise(look, shape_px, 2.0)
    img = colour[label] * (rows * texture)[..., None]
    img = np.clip(img, 0, 255).astype(np.uint8)
    # field boundaries: thin darker lines where the label changes (hedges, furrows)
    edge = (np.diff(label, axis=0, prepend=label[:1]) != 0) | (np.diff(label, axis=1, prepend=label[:, :1]) != 0)
    img[cv2.dilate(edge.astype(np.uint8), np.ones((2, 2), np.uint8)) > 0] = (50, 70, 35)
    # roads: a few polylines, paved (grey) or dirt (brown)
    for pts, (paved, width) in zip(road_pts, road_style):
        cv2.polylines(img, [pts.astype(np.int32)], False, (120, 120, 125) if paved else (150, 120, 90), width, cv2.LINE_AA)
    # buildings: rectangles with roof colours and a shadow
    for (cx, cy), (bw, bh), angle, roof in build:
        box = cv2.boxPoints(((float(cx), float(cy)), (float(bw), float(bh)), angle)).astype(np.int32)
        cv2.fillConvexPoly(img, box + 3, (40, 45, 35), cv2.LINE_AA)
        cv2.fillConvexPoly(img, box, [(150, 60, 50), (90, 90, 100), (170, 170, 160)][roof], cv2.LINE_AA)
    # trees and bushes, with a shadow
    for c, r, g0, g1 in trees:
        cv2.circle(img, (c[0] + 2, c[1] + 2), r, (30, 40, 25), -1, cv2.LINE_AA)
        cv2.circle(img, c, r, (g0, g1, 30), -1, cv2.LINE_AA)
    return cv2.GaussianBlur(img, (0, 0), 0.6)


def render_frame(
    ortho_rgb: np.ndarray,
    H_map_from_image: np.ndarray,
    size_px: tuple[int, int] = (640, 480),
    *,
    rng: np.random.Generator | None = None,
    gain: float = 1.0,
    offset: float = 0.0,
    noise_sigma: float = 0.0,
) -> np.ndarray:
    """The frame (H, W, 3) uint8 whose pixel x shows the map at ``H_map_from_image`` x.

    ``size_px`` = (W, H). A photometric change ``gain * value + offset`` and Gaussian noise
    (``noise_sigma`` grey levels, drawn from ``rng``) make it differ from the map.
    """
    frame = cv2.warpPerspective(ortho_rgb, H_map_from_image, size_px, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    out = frame.astype(np.float32) * gain + offset
    if noise_sigma > 0:
        if rng is None:
            raise ValueError("noise_sigma > 0 needs an rng")
        out += rng.normal(0.0, noise_sigma, out.shape).astype(np.float32)
    return np.clip(out, 0, 255).astype(np.uint8)
