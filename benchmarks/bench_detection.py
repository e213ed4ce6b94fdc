"""Red-cloth detector cost per 640 x 480 frame (median over repeated calls)."""

from __future__ import annotations

import time

import cv2
import numpy as np

from localization.detection import detect_target

H, W = 480, 640


def _frames(seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    patches = cv2.resize(rng.normal(size=(H // 24 + 1, W // 24 + 1)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC)
    t = (1.0 / (1.0 + np.exp(-2.0 * patches)))[..., None]
    grass = np.array([70, 115, 45], np.float32) * (1 - t) + np.array([115, 90, 55], np.float32) * t
    grass = grass + rng.normal(0.0, 8.0, grass.shape)
    empty = np.clip(grass, 0, 255).astype(np.uint8)
    target = empty.copy()
    quad = np.array([[300, 220], [338, 226], [334, 262], [296, 255]], np.int32)
    cv2.fillPoly(target, [quad], (217, 15, 13))  # the rendered cloth colour
    clutter = target.copy()
    for i in range(12):  # small red specks and blobs elsewhere
        x, y = int(rng.integers(20, W - 20)), int(rng.integers(20, H - 20))
        r = int(rng.integers(1, 5))
        cv2.circle(clutter, (x, y), r, (217, 15, 13), thickness=-1)
    noisy = np.clip(target.astype(np.float32) + rng.normal(0.0, 12.0, target.shape), 0, 255).astype(np.uint8)
    return {"target": target, "no target": empty, "target + 12 red distractors": clutter, "target, noise sigma 12": noisy}


def _ms_per_call(fn, repeats: int = 200) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def run() -> list[tuple[str, float, str]]:
    rows = []
    for name, img in _frames().items():
        rows.append((f"detect_target 640x480, {name}", _ms_per_call(lambda img=img: detect_target(img)), "ms/frame"))
    img = _frames()["target"]
    rows.append(("detect_target 640x480 with prior", _ms_per_call(lambda: detect_target(img, prior_xy=(320, 240))), "ms/frame"))
    return rows
