"""Determinism of the map registration (docs/registration.md, "Determinism"): the same seed
gives the same bytes whatever the tile store held, whatever OpenCV's thread count, wherever in memory
the arrays happen to lie, and whether the flight is flown alone or next to another one.

The non-determinism once seen (hilly_map seed 1 differing from t = 9 s when flown next to another
flight) was cv2.magnitude in the dense matcher's gradient structure: its SIMD path rounds some
pixels differently by where its arrays lie in memory (numpy's allocator aligns to 16 bytes; the
rest is the process's allocation history, which a flight's timing changes)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import localization.registration as R
from benchmarks.ortho_synth import render_frame, synthetic_orthophoto
from localization.geometry import CameraIntrinsics
from localization.registration import (
    OrthoMap,
    _structure,
    ground_homography,
    predict_window,
    prepare_features,
    register,
    set_tile_store,
    tile_key,
)
from sim.harness.tolerance import TIMING_KEYS
from sim.scene.map import TileFeatureStore

ROOT = Path(__file__).resolve().parents[1]
K = CameraIntrinsics()
POS, ATT, GIM = np.array([12.0, -25.0, -100.0]), np.deg2rad([12.0, 3.0, 35.0]), np.deg2rad([80.0, 50.0])
ORIGIN = (749.5 * 0.3, -749.5 * 0.3)


def _image():
    return synthetic_orthophoto(np.random.default_rng(7), (1500, 1500))


def _frame_and_window(img):
    o = OrthoMap(img, 0.3, ORIGIN)
    H = o.H_px_from_ne @ ground_homography(POS, ATT, GIM, K)
    frame = render_frame(o.image_rgb, H, (K.width_px, K.height_px), rng=np.random.default_rng(1), gain=0.85, offset=12.0, noise_sigma=2.0)
    pred = predict_window(
        o, POS + [4.0, 3.0, -2.0], ATT + np.deg2rad([1.0, 2.0, -2.0]), GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=math.radians(2.0)
    )
    return frame, pred.window


def _tiles(o: OrthoMap, kind: str = "sift", level: int = 0) -> dict:
    return o.__dict__["_cache"][("features", kind, level)]


def _assert_same_tiles(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for t in a:
        for x, y in zip(a[t], b[t]):
            assert x.dtype == y.dtype, t
            np.testing.assert_array_equal(x, y, err_msg=f"tile {t}")


def test_a_store_never_gives_the_features_of_other_code(tmp_path, monkeypatch):
    """The tile store is keyed by the code that detects and selects the features as well as the image:
    a run whose detector differs (an edit, another checkout flying next to this one) gets its own
    features, never the ones the other code put on disk (with those a warm store's run and a cold
    one's differ)."""
    img = _image()
    first = OrthoMap(img, 0.3, ORIGIN)
    key = tile_key(first)
    set_tile_store(first, TileFeatureStore(key, tmp_path))
    prepare_features(first, "sift", (1,))
    assert any(tmp_path.glob("features-*/sift-l1-*.npz"))
    detect = R._detect

    def other_detect(gray, kind, n_features, mask=None):  # another version of the detector: fewer keypoints
        return detect(gray, kind, n_features // 16, mask)

    monkeypatch.setattr(R, "_detect", other_detect)
    fresh = OrthoMap(img, 0.3, ORIGIN)  # no store: what this code computes
    prepare_features(fresh, "sift", (1,))
    warm = OrthoMap(img, 0.3, (ORIGIN[0] + 2.0, ORIGIN[1]))
    set_tile_store(warm, TileFeatureStore(tile_key(warm), tmp_path))
    prepare_features(warm, "sift", (1,))
    assert sum(len(f[0]) for f in _tiles(fresh, level=1).values()) < sum(len(f[0]) for f in _tiles(first, level=1).values())
    _assert_same_tiles(_tiles(warm, level=1), _tiles(fresh, level=1))
    assert tile_key(warm) != key


def test_the_tile_key_is_the_same_for_the_same_code_and_image():
    img = _image()
    assert tile_key(OrthoMap(img, 0.3, ORIGIN)) == tile_key(OrthoMap(img.copy(), 0.5, (0.0, 0.0), rotation_rad=0.2))


def test_a_store_entry_of_another_shape_or_type_is_detected_again(tmp_path):
    store = TileFeatureStore("k", tmp_path)
    good = (np.zeros((3, 2)), np.zeros(3), np.zeros((3, 128), np.float32))
    store.put("sift", 0, 0, 0, good)
    assert all(np.array_equal(a, b) and a.dtype == b.dtype for a, b in zip(store.get("sift", 0, 0, 0), good))
    for bad in (
        (good[0].astype(np.float32), good[1], good[2]),
        (good[0], good[1][:2], good[2]),
        (good[0], good[1], good[2].astype(np.uint8)),
        (good[0][:, :1], good[1], good[2]),
    ):
        store.put("sift", 0, 1, 0, bad)
        assert store.get("sift", 0, 1, 0) is None
    store.put("orb", 0, 0, 0, (good[0], good[1], np.zeros((3, 32), np.uint8)))
    assert store.get("orb", 0, 0, 0) is not None


def test_tile_features_are_the_same_prepared_lazily_and_read_back(tmp_path):
    """Every tile prepared at once, detected lazily by a registration, and read back from the store:
    the same arrays, dtypes and order."""
    img = _image()
    frame, window = _frame_and_window(img)
    lazy = OrthoMap(img, 0.3, ORIGIN)
    set_tile_store(lazy, TileFeatureStore(tile_key(lazy), tmp_path))
    assert register(frame, lazy, window).ok
    prepared = OrthoMap(img, 0.3, ORIGIN)
    prepare_features(prepared, "sift", (0, 1, 2))
    read = OrthoMap(img, 0.3, ORIGIN)
    set_tile_store(read, TileFeatureStore(tile_key(read), tmp_path))
    for level in (0, 1, 2):
        if ("features", "sift", level) not in lazy.__dict__["_cache"]:
            continue
        got = _tiles(lazy, level=level)
        assert got
        R._tile_features(read, "sift", level, sorted(got))
        _assert_same_tiles(_tiles(read, level=level), got)
        _assert_same_tiles({t: _tiles(prepared, level=level)[t] for t in got}, got)


def _elsewhere(a: np.ndarray, offset: int) -> np.ndarray:
    """A copy of ``a`` whose data start ``offset`` bytes past a 64-byte boundary."""
    buf = np.empty(a.nbytes + 128, np.uint8)
    start = (-buf.ctypes.data) % 64 + offset
    out = buf[start : start + a.nbytes].view(a.dtype).reshape(a.shape)
    out[...] = a
    return out


def test_the_gradient_structure_does_not_depend_on_where_the_arrays_lie():
    """The dense matcher's structure image, of an input at every 4-byte offset from a 64-byte
    boundary and after allocations that move its intermediate arrays, is the same to the bit (with
    cv2.magnitude it was not: a few pixels a float32 ulp apart, which moved registered poses by
    nanometres and a closed-loop flight's samples from the first such registration on)."""
    gray = cv2.cvtColor(synthetic_orthophoto(np.random.default_rng(7), (300, 300)), cv2.COLOR_RGB2GRAY)
    ref = _structure(gray)
    assert ref.dtype == np.float32
    for k in range(32):
        junk = [np.empty(1 + (7 * k + j) % 23) for j in range(k % 5 + 1)]  # another allocation history
        got = _structure(_elsewhere(gray, 4 * (k % 16)))
        del junk
        np.testing.assert_array_equal(got, ref, err_msg=f"case {k}")


def test_dense_registration_does_not_depend_on_where_the_arrays_lie():
    """A guard over the whole dense path (this synthetic case passed with cv2.magnitude too: its few
    differing pixels fell outside the patches; the test above is the one that caught it)."""
    img = _image()
    frame, window = _frame_and_window(img)
    ref = register(frame, OrthoMap(img, 0.3, ORIGIN), window, features="dense")
    assert ref.ok
    for k in range(6):
        junk = [np.empty(1 + (5 * k + j) % 17) for j in range(k + 1)]
        r = register(_elsewhere(frame, 4 * k), OrthoMap(_elsewhere(img, 8 * k), 0.3, ORIGIN), window, features="dense")
        del junk
        np.testing.assert_array_equal(r.H_map_from_image, ref.H_map_from_image)
        np.testing.assert_array_equal(r.map_px, ref.map_px)


@pytest.mark.parametrize("features", ["sift", "dense"])
def test_registration_does_not_depend_on_opencv_threads(features):
    """SIFT (its extrema are gathered per thread, then sorted), the matcher, MAGSAC, the warps and the
    dense matcher's correlations give the same bits with 1, 2 or 4 OpenCV threads."""
    img = _image()
    frame, window = _frame_and_window(img)
    n0 = cv2.getNumThreads()
    out = []
    try:
        for n in (1, 2, 4):
            cv2.setNumThreads(n)
            o = OrthoMap(img, 0.3, ORIGIN)
            out.append((register(frame, o, window, features=features), o))
    finally:
        cv2.setNumThreads(n0)
    ref, ref_map = out[0]
    assert ref.ok
    for r, o in out[1:]:
        assert (r.status, r.n_matches, r.n_inliers) == (ref.status, ref.n_matches, ref.n_inliers)
        np.testing.assert_array_equal(r.H_map_from_image, ref.H_map_from_image)
        np.testing.assert_array_equal(r.image_px, ref.image_px)
        np.testing.assert_array_equal(r.map_px, ref.map_px)
        levels = [k for k in ref_map.__dict__["_cache"] if k[0] == "features"]
        assert levels or features == "dense"
        for k in levels:
            _assert_same_tiles(o.__dict__["_cache"][k], ref_map.__dict__["_cache"][k])


# --- flights: concurrent, cold and warm stores --------------------------------------------------------


# the registered pose (on the DEM) flies the loop: a registration's last bit reaches the samples
FEEDBACK = ("localization.registered_pose=true", "localization.ground=terrain")


def _fly(out: Path, cache: Path, duration_s: float, env_extra: dict | None = None) -> subprocess.Popen:
    env = dict(os.environ, UAVLOC_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT), **(env_extra or {}))
    cmd = [sys.executable, "-c", "import sys; from sim.cli import main; sys.argv[0] = 'uavloc'; sys.exit(main())"]
    cmd += ["run", "hilly_map", "--seed", "1", "--duration", str(duration_s), "--no-recording", "--no-plots", "--quiet", "--force"]
    for o in FEEDBACK:
        cmd += ["--set", o]
    return subprocess.Popen([*cmd, "--out", str(out)], cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _results(out: Path) -> tuple[bytes, dict]:
    def strip(v):
        if isinstance(v, dict):
            return {k: strip(x) for k, x in v.items() if k not in TIMING_KEYS and k != "wall_s"}
        return v

    return (out / "samples.csv").read_bytes(), strip(json.loads((out / "metrics.json").read_text()))


def _wait(*procs: subprocess.Popen) -> None:
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err.decode()[-2000:]


@pytest.mark.slow
def test_hilly_map_flown_alone_and_concurrently_with_cold_and_warm_stores_gives_the_same_bytes(tmp_path):
    """hilly_map seed 1 with the registered pose flying the loop (rendered, registered at 1 Hz, the
    dense fallback from t = 0.7 s and at t = 9 s): alone into a fresh cache (map and tile features made
    in-process), then two at once, one over that warm cache (read from disk) and one over another
    fresh cache (made again while the other flies, Mesa on one thread), each with another malloc
    configuration (another allocation history, as another flight's timing gives): samples.csv to the
    byte, metrics.json but for the timings. (With cv2.magnitude both differed from t = 9.11 s.)"""
    warm = tmp_path / "warm"
    _wait(_fly(tmp_path / "alone", warm, 12.0))
    assert any(warm.glob("maps/features-*/sift-*.npz"))
    a = _fly(tmp_path / "warm_run", warm, 12.0, {"GLIBC_TUNABLES": "glibc.malloc.tcache_count=0"})
    b = _fly(tmp_path / "cold_run", tmp_path / "cold", 12.0, {"LP_NUM_THREADS": "1", "GLIBC_TUNABLES": "glibc.malloc.mmap_threshold=65536"})
    _wait(a, b)
    ref = _results(tmp_path / "alone")
    assert ref[1]["registration"]["ok"] > 0 and ref[1]["registration"]["ok_by_fallback"] > 0
    for run in ("warm_run", "cold_run"):
        got = _results(tmp_path / run)
        assert got[0] == ref[0], f"{run}: samples.csv differs from the flight flown alone"
        assert got[1] == ref[1], f"{run}: metrics.json differs from the flight flown alone"
