"""Rerun recording cost: per logged tick, per logged 640 x 480 image (raw vs JPEG), file bytes per image."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from sim.output.recording import Recorder

FILTERS = ("true_average", "moving_average", "rls", "kalman")
INTRINSICS = (500.0, 500.0, 320.0, 240.0, 640, 480)


def _tick_us(path: Path, n: int = 2000) -> float:
    with Recorder(path) as rec:
        rec.log_static_scene(np.zeros(3))
        R = np.eye(3)
        t0 = time.perf_counter()
        for k in range(n):
            t = 0.02 * k
            pos = np.array([50.0 * np.cos(0.26 * t), 50.0 * np.sin(0.26 * t), -60.0])
            rec.log_uav(t, pos, R, 13.0, 60.0, (2.0, 0.0, 0.0))
            rec.log_camera(t, pos, R, INTRINSICS, None, (320.0, 240.0))
            rec.log_gimbal(t, (1.4, 0.6), (1.41, 0.61))
            rec.log_estimates(t, (1.0, 2.0, 0.0), 80.0, {f: (1.0, 2.0) for f in FILTERS}, {"raw": 2.2, **{f: 1.0 for f in FILTERS}})
        elapsed = time.perf_counter() - t0
    return elapsed / n * 1e6


def _frames(n: int, seed: int = 0) -> list[np.ndarray]:
    """Distinct frames (identical ones would let the file's LZ4 compression hide their size):
    a smooth gradient, like a rendered ground, plus sensor noise sigma 4."""
    rng = np.random.default_rng(seed)
    base = np.linspace(0, 255, 640, dtype=np.float32)[None, :, None] * np.linspace(0.3, 1.0, 480, dtype=np.float32)[:, None, None]
    base = base * np.array([0.3, 0.6, 0.25], np.float32)
    return [np.clip(base + rng.normal(0, 4, base.shape).astype(np.float32), 0, 255).astype(np.uint8) for _ in range(n)]


def _image_ms(path: Path, jpeg_quality: int | None, frames: list[np.ndarray]) -> tuple[float, float]:
    n = len(frames)
    with Recorder(path, jpeg_quality=jpeg_quality) as rec:
        R = np.eye(3)
        rec.log_camera(0.0, np.zeros(3), R, INTRINSICS, None, None)  # pinhole, warm-up
        t0 = time.perf_counter()
        for k in range(n):
            rec.log_camera(0.2 * (k + 1), np.zeros(3), R, INTRINSICS, frames[k], None)
        elapsed = time.perf_counter() - t0
    empty = Path(str(path) + ".empty.rrd")
    with Recorder(empty, jpeg_quality=jpeg_quality) as rec:
        rec.log_camera(0.0, np.zeros(3), np.eye(3), INTRINSICS, None, None)
        for k in range(n):
            rec.log_camera(0.2 * (k + 1), np.zeros(3), np.eye(3), INTRINSICS, None, None)
    bytes_per_image = (path.stat().st_size - empty.stat().st_size) / n
    return elapsed / n * 1e3, bytes_per_image / 1e3


def run() -> list[tuple[str, float, str]]:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rows = [("tick: uav + camera (no image) + gimbal + 4 filters", _tick_us(tmp / "ticks.rrd"), "us/tick")]
        frames = _frames(30)
        for label, q in (("raw RGB", None), ("JPEG q80", 80), ("JPEG q60", 60)):
            ms, kb = _image_ms(tmp / f"img_{q}.rrd", q, frames)
            rows.append((f"640x480 image, {label} (incl. camera pose + detection)", ms, "ms/image"))
            rows.append((f"640x480 image, {label}, file size", kb, "kB/image"))
    return rows
