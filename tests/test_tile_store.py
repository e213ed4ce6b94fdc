"""The map's tile features on disk (sim.scene.map.TileFeatureStore): the same registrations with it."""

from __future__ import annotations

import math

import numpy as np

from benchmarks.ortho_synth import render_frame, synthetic_orthophoto
from localization.geometry import CameraIntrinsics
from localization.registration import OrthoMap, ground_homography, predict_window, register, set_tile_store, tile_key
from sim.scene.map import TileFeatureStore

K = CameraIntrinsics()
POS, ATT, GIM = np.array([12.0, -25.0, -100.0]), np.deg2rad([12.0, 3.0, 35.0]), np.deg2rad([80.0, 50.0])


def _case():
    img = synthetic_orthophoto(np.random.default_rng(7), (1500, 1500))
    o = OrthoMap(img, 0.3, (749.5 * 0.3, -749.5 * 0.3))
    H = o.H_px_from_ne @ ground_homography(POS, ATT, GIM, K)
    frame = render_frame(o.image_rgb, H, (K.width_px, K.height_px), rng=np.random.default_rng(1), gain=0.85, offset=12.0, noise_sigma=2.0)
    pred = predict_window(
        o, POS + [4.0, 3.0, -2.0], ATT + np.deg2rad([1.0, 2.0, -2.0]), GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=math.radians(2.0)
    )
    return img, frame, pred.window


def test_a_stored_map_registers_exactly_as_a_fresh_one(tmp_path):
    """The tiles a run detects are put on disk; another run over the same image (another claimed
    georeference) reads every one back and registers to the bit as a map without a store."""
    img, frame, window = _case()
    origin = (749.5 * 0.3, -749.5 * 0.3)
    plain = register(frame, OrthoMap(img, 0.3, origin), window)
    first = OrthoMap(img, 0.3, origin)
    store = TileFeatureStore(tile_key(first), tmp_path)
    set_tile_store(first, store)
    a = register(frame, first, window)  # detects the tiles and puts them on disk
    files = sorted(store.dir.glob("*.npz"))
    assert files and all(f.name.startswith("sift-l") for f in files)
    second = OrthoMap(img, 0.3, (origin[0] + 2.0, origin[1]), rotation_rad=0.01)  # the next run's claim
    assert tile_key(second) == tile_key(first)
    puts = []
    put = store.put
    store.put = lambda *args: (puts.append(args), put(*args))
    set_tile_store(second, store)
    b = register(frame, second, window)  # every tile read back from disk
    assert not puts
    for r in (a, b):
        assert r.ok and plain.ok
        np.testing.assert_array_equal(r.H_map_from_image, plain.H_map_from_image)
        np.testing.assert_array_equal(r.map_px, plain.map_px)
        np.testing.assert_array_equal(r.image_px, plain.image_px)
    for f in files:
        kind, lvl, tx, ty = f.stem.split("-")
        got = store.get(kind, int(lvl[1:]), int(tx), int(ty))
        mem = first.__dict__["_cache"][("features", kind, int(lvl[1:]))][(int(tx), int(ty))]
        for g, m in zip(got, mem):
            assert g.dtype == m.dtype
            np.testing.assert_array_equal(g, m)
    assert tile_key(OrthoMap(img[::-1].copy(), 0.3, origin)) != tile_key(first)  # another image, another key
    assert store.get("sift", 9, 0, 0) is None  # never stored
