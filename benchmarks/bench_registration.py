"""Map registration (localization/registration.py): ms per registration on one core, inlier ratio, accuracy.

A synthetic case (benchmarks/ortho_synth.py): a 450 m x 450 m procedural orthophoto at 0.3 m/px,
640 x 480 frames of it seen from 60-120 m (gimbal 45-90 deg below the body's horizon, banks to
25 deg, any heading) with a photometric change and noise; the telemetry is off by GPS
sigma 4 m, altitude 2 m and attitude 2 deg. "Same day": the frames show the map's own
pixels; "other season": the same layout with other field colours, crop contrast and soil
texture (the map is not the world). OpenCV runs on one thread. The map's features are
detected once per tile and cached: the warm-up is reported on its own row.
"""

from __future__ import annotations

import math
import time

import cv2
import numpy as np

from benchmarks.ortho_synth import render_frame, synthetic_orthophoto
from localization.geometry import CameraIntrinsics, geolocate
from localization.registration import MapWindow, OrthoMap, ground_homography, map_point, predict_window, prepare_features, register

K = CameraIntrinsics()
GSD_M = 0.3
N_POSES = 12


def _poses(rng: np.random.Generator, n: int):
    for _ in range(n):
        alt = rng.uniform(60.0, 120.0)
        pos = np.array([rng.uniform(-40, 40), rng.uniform(-40, 40), -alt])
        att = np.deg2rad([rng.uniform(-25, 25), rng.uniform(-5, 8), rng.uniform(-180, 180)])
        gim = np.deg2rad([rng.uniform(-180, 180), rng.uniform(45, 90)])
        yield pos, att, gim


def _case(ortho: OrthoMap, world_rgb: np.ndarray, rng: np.random.Generator):
    out = []
    for pos, att, gim in _poses(rng, N_POSES):
        H = ortho.H_px_from_ne @ ground_homography(pos, att, gim, K)
        frame = render_frame(world_rgb, H, (K.width_px, K.height_px), rng=rng, gain=0.85, offset=12.0, noise_sigma=2.0)
        pix = rng.uniform([100, 100], [540, 380], (1, 2))
        target = geolocate(pix, pos, att, gim, K).target_ned_m[0, :2]
        pos_t = pos + np.r_[rng.normal(0, 4.0, 2), rng.normal(0, 2.0)]
        att_t = att + np.deg2rad(rng.normal(0, 2.0, 3))
        pred = predict_window(
            ortho, pos_t, att_t, gim, K, horizontal_sigma_m=4.0, attitude_sigma_rad=math.radians(2.0), altitude_sigma_m=2.0
        )
        if pred.window is not None:
            out.append((frame, pred.window, pix, target))
    return out


def _run(ortho: OrthoMap, cases, features: str) -> tuple[float, float, float, float, int]:
    """(median ms, worst ms, median inlier ratio, median target error m, failures) over the cases, warm cache."""
    for frame, window, _, _ in cases:  # warm the map's tile features
        register(frame, ortho, window, features=features)
    ms, ratio, err, fails = [], [], [], 0
    for frame, window, pix, target in cases:
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            reg = register(frame, ortho, window, features=features)
            best = min(best, time.perf_counter() - t0)
        ms.append(best * 1e3)
        if not reg.ok:
            fails += 1
            continue
        ratio.append(reg.inlier_ratio)
        err.append(float(np.linalg.norm(map_point(reg, ortho, pix).ne_m[0] - target)))
    nan = float("nan")
    return float(np.median(ms)), float(np.max(ms)), float(np.median(ratio)) if ratio else nan, float(np.median(err)) if err else nan, fails


def run() -> list[tuple[str, float, str]]:
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # the figure is per core
    try:
        img = synthetic_orthophoto(np.random.default_rng(2024), (1500, 1500))
        rows: list[tuple[str, float, str]] = []
        ortho = OrthoMap(img, GSD_M, (749.5 * GSD_M, -749.5 * GSD_M))
        t0 = time.perf_counter()
        n_tiles = prepare_features(ortho, "sift")
        rows.append((f"sift: map features, {n_tiles} tiles of 512 px at levels 0-2 (once per map)", (time.perf_counter() - t0) * 1e3, "ms"))
        season = synthetic_orthophoto(np.random.default_rng(2024), (1500, 1500), appearance=np.random.default_rng(99))
        for day, world in (("same day", img), ("other season", season)):
            cases = _case(ortho, world, np.random.default_rng(7))
            for features in ("sift", "orb", "dense"):
                med, worst, ratio, err, fails = _run(ortho, cases, features)
                rows.append((f"{day}, {features}: ms per registration (prior), median", med, "ms"))
                rows.append((f"{day}, {features}: ... slowest pose", worst, "ms"))
                rows.append((f"{day}, {features}: inlier ratio, median", ratio, ""))
                rows.append((f"{day}, {features}: target error, median", err * 100.0, "cm"))
                rows.append((f"{day}, {features}: registered", len(cases) - fails, f"of {len(cases)} poses"))
        # blind (no prior): a known warp of a window, as the synthetic-warp test
        a, s = math.radians(25.0), 0.7
        H_true = np.array([[s * math.cos(a), -s * math.sin(a), 500.0], [s * math.sin(a), s * math.cos(a), 450.0], [2e-5, -1e-5, 1.0]])
        frame = render_frame(img, H_true, (640, 480))
        window = MapWindow(400, 350, 600, 600)
        reg = register(frame, ortho, window)
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            reg = register(frame, ortho, window)
            best = min(best, time.perf_counter() - t0)
        gx, gy = np.meshgrid(np.linspace(0, 639, 9), np.linspace(0, 479, 7))
        g = np.c_[gx.ravel(), gy.ravel(), np.ones(gx.size)]
        p_est, p_true = g @ reg.H_map_from_image.T, g @ H_true.T
        e = p_est[:, :2] / p_est[:, 2:] - p_true[:, :2] / p_true[:, 2:]
        rows.append(("sift: blind registration (no prior) of a known warp", best * 1e3, "ms"))
        rows.append(("sift: ... warp recovered, RMS over a 9 x 7 grid", float(np.sqrt(np.mean(np.sum(e**2, axis=1)))), "map px"))
        rows.append(("sift: ... inlier ratio", reg.inlier_ratio, ""))
        return rows
    finally:
        cv2.setNumThreads(threads)
