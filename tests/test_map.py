"""The georeferenced map of a scene (sim/scene/map.py, docs/scenes.md): not the world (a nadir frame and
the map differ, yet features match), its ground sample distance, its georeferencing error, its cache."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from sim.scene import load_scene
from sim.scene.config import MapConfig
from sim.scene.map import draw_georef_error, make_map, map_key, with_georef_error

# A small flat scene: a blue 12 m x 6 m tarp (a known size) on plain ground, nothing that moves.
SMALL = {
    "name": "small",
    "terrain": {"kind": "flat", "size_m": [200.0, 200.0], "grid_n": 21, "texture": {"kind": "plain", "shading": False}},
    "target": {"north_m": 0.0, "east_m": 0.0},
    "objects": [{"kind": "tarp", "north_m": 30.0, "east_m": -20.0, "size_m": [12.0, 6.0, 0.1], "color_rgb": [0.1, 0.2, 0.9]}],
    "map": {"move_kinds": [], "blur_sigma_px": 0.0, "gain_rgb": [1.0, 1.0, 1.0], "contrast": 1.0, "brightness": 0.0, "saturation": 1.0},
}


def _small(tmp_path, **over):
    doc = {**SMALL, **over}
    p = tmp_path / "small.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def test_a_known_objects_size_and_place_in_map_pixels(tmp_path):
    scene = load_scene(_small(tmp_path))
    m = make_map(scene, cache=tmp_path / "cache")
    assert m.gsd_m == 0.3 and m.shape == (667, 667)
    img = m.image_rgb.astype(int)
    blue = (img[..., 2] > 150) & (img[..., 0] < 80)
    ys, xs = np.nonzero(blue)
    # 12 m north-south is 40 rows, 6 m east-west 20 columns (edge pixels partly covered: +-1)
    assert abs((ys.max() - ys.min() + 1) - 12.0 / 0.3) <= 1 and abs((xs.max() - xs.min() + 1) - 6.0 / 0.3) <= 1
    w = blue.astype(float)
    cx, cy = (xs * w[ys, xs]).sum() / w.sum(), (ys * w[ys, xs]).sum() / w.sum()
    np.testing.assert_allclose(m.ne_to_pixel(30.0, -20.0, true=True), [cx, cy], atol=0.3)
    np.testing.assert_allclose(m.pixel_to_ne(cx, cy), [30.0, -20.0], atol=0.1)  # no error drawn: claim = truth
    assert not (img[..., 0] > 150).any()  # the red cloth is not on the map


def test_the_georeferencing_error_is_the_claim_not_the_pixels(tmp_path):
    scene = load_scene(_small(tmp_path))
    cache = tmp_path / "cache"
    truth = make_map(scene, cache=cache)
    a = make_map(scene, rng=np.random.default_rng(7), cache=cache)
    b = make_map(scene, rng=np.random.default_rng(7), cache=cache)
    c = make_map(scene, rng=np.random.default_rng(8), cache=cache)
    off, rot = draw_georef_error(scene.config.map, np.random.default_rng(7))
    assert a.origin_ne_m == b.origin_ne_m and a.rotation_rad == b.rotation_rad  # same seed, same error
    assert a.origin_ne_m != c.origin_ne_m
    np.testing.assert_array_equal(a.offset_ne_m, off)
    assert a.rotation_rad == a.error_rotation_rad == rot != 0.0
    np.testing.assert_array_equal(a.image_rgb, truth.image_rgb)  # the pixels stay
    assert a.truth == truth.truth
    # the map's centre is claimed exactly the drawn offset away from where it is
    cx, cy = a.center_px
    np.testing.assert_allclose(a.pixel_to_ne(cx, cy) - a.pixel_to_ne(cx, cy, true=True), off, atol=1e-9)
    # elsewhere the rotation adds: the corners move by offset + rot x (corner - centre)
    d = a.pixel_to_ne(0, 0) - a.pixel_to_ne(0, 0, true=True)
    r = truth.pixel_to_ne(0, 0) - truth.pixel_to_ne(cx, cy)
    R = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])  # clockwise seen from above
    np.testing.assert_allclose(d, off + R @ r - r, atol=1e-9)
    # the claim's two directions are inverses; the DEM carries the offset
    xy = np.array([[10.0, 20.0], [500.5, 3.25]])
    ne = a.pixel_to_ne(xy[:, 0], xy[:, 1])
    np.testing.assert_allclose(a.ne_to_pixel(ne[:, 0], ne[:, 1]), xy, atol=1e-9)
    np.testing.assert_allclose(a.dem.north_m - truth.dem.north_m, off[0], atol=1e-9)
    np.testing.assert_allclose(a.dem.east_m - truth.dem.east_m, off[1], atol=1e-9)
    # a known error, as a run with a set offset would use; and applied twice it does not add up
    k = with_georef_error(a, (1.0, -2.0))
    np.testing.assert_allclose(k.pixel_to_ne(cx, cy) - k.pixel_to_ne(cx, cy, true=True), [1.0, -2.0], atol=1e-9)
    assert k.rotation_rad == 0.0
    np.testing.assert_allclose(k.dem.north_m - truth.dem.north_m, 1.0, atol=1e-9)


def test_the_georeferencing_error_has_its_sigmas():
    cfg = MapConfig()
    rng = np.random.default_rng(0)
    draws = [draw_georef_error(cfg, rng) for _ in range(4000)]
    off = np.array([d[0] for d in draws])
    rot = np.degrees([d[1] for d in draws])
    np.testing.assert_allclose(off.std(axis=0), cfg.georef_sigma_m, rtol=0.06)
    assert abs(rot.std() - cfg.georef_rotation_sigma_deg) < 0.06 * cfg.georef_rotation_sigma_deg
    zero = draw_georef_error(MapConfig(georef_sigma_m=0.0, georef_rotation_sigma_deg=0.0), rng)
    assert not zero[0].any() and zero[1] == 0.0


def test_the_map_is_made_once_and_a_changed_scene_makes_it_again(tmp_path, monkeypatch):
    import sim.scene.map as map_mod

    calls = []
    real = map_mod.render_orthophoto
    monkeypatch.setattr(map_mod, "render_orthophoto", lambda s, c: calls.append(1) or real(s, c))
    cache = tmp_path / "cache"
    path = _small(tmp_path)
    first = make_map(load_scene(path), cache=cache)
    again = make_map(load_scene(path), rng=np.random.default_rng(1), cache=cache)
    assert len(calls) == 1  # the second call read the cache
    np.testing.assert_array_equal(first.image_rgb, again.image_rgb)
    assert len(list(cache.glob("*.png"))) == 1 and not list(cache.glob(".*"))  # no temporary files left
    # per-run settings are not part of the image: same key
    s = load_scene(path)
    assert map_key(s, MapConfig(georef_sigma_m=2.0)) == map_key(s, MapConfig())
    assert map_key(s, MapConfig(gsd_m=0.5)) != map_key(s, MapConfig())
    # the scene file changes: the tarp is green now
    doc = yaml.safe_load(path.read_text())
    doc["objects"][0]["color_rgb"] = [0.1, 0.8, 0.2]
    path.write_text(yaml.safe_dump(doc))
    changed = make_map(load_scene(path), cache=cache)
    assert len(calls) == 2 and first.key != changed.key
    assert not np.array_equal(first.image_rgb, changed.image_rgb)


@pytest.fixture(scope="module")
def farmland_window(tmp_path_factory):
    """farmland, its map over 240 m around the cloth, and a nadir frame from 100 m over (15, 10) m
    resampled onto the map's grid (by the true georeference)."""
    import cv2

    from localization.geometry import CameraIntrinsics, look_at_gimbal, project
    from sim.sensors.camera import CameraRenderer

    scene = load_scene("farmland")
    cfg = scene.config.map.model_copy(update={"center_ne_m": (0.0, 0.0), "size_m": (240.0, 240.0)})
    m = make_map(scene, cfg, cache=tmp_path_factory.mktemp("maps"))
    k = CameraIntrinsics()
    pos, att = np.array([15.0, 10.0, -100.0]), np.radians([0.0, 0.0, 30.0])
    gim = look_at_gimbal(np.array([15.001, 10.0, 0.0]), pos, att)[0]
    with CameraRenderer(scene, k) as cam:
        frame = cam.render(pos, att, gim)
        day, _ = cam.render_top_view(m.shape[0], m.shape[0] * m.gsd_m, (0.0, 0.0))  # the flight day, the map's grid
    ys, xs = np.mgrid[0 : m.shape[0], 0 : m.shape[1]]
    ne = m.pixel_to_ne(xs, ys, true=True)
    pr = project(np.concatenate([ne.reshape(-1, 2), np.zeros((ne[..., 0].size, 1))], 1), pos, att, gim, k)
    px = pr.pixel_xy.reshape(*m.shape, 2).astype(np.float32)
    inside = (px[..., 0] > 1) & (px[..., 0] < k.width_px - 2) & (px[..., 1] > 1) & (px[..., 1] < k.height_px - 2)
    warped = cv2.remap(frame, px[..., 0], px[..., 1], cv2.INTER_LINEAR)
    return scene, m, frame, warped, inside, day, pos, k


@pytest.mark.render
def test_a_nadir_frame_and_the_map_differ(farmland_window):
    scene, m, frame, warped, inside, day, pos, k = farmland_window
    assert inside.sum() > 100_000
    mad_map = np.abs(warped.astype(float) - m.image_rgb.astype(float))[inside].mean()
    mad_day = np.abs(warped.astype(float) - day.astype(float))[inside].mean()
    print(f"mean |frame - map| {mad_map:.1f}, |frame - flight-day orthophoto| {mad_day:.1f} (0-255)")
    assert mad_day < 4.0  # the resampling itself is faithful: the same day's view agrees
    assert mad_map > 12.0 and mad_map > 5 * mad_day  # the map is not the world: registration is no copy test


@pytest.mark.render
def test_the_frame_still_registers_to_the_map(farmland_window):
    import cv2

    scene, m, frame, warped, inside, day, pos, k = farmland_window
    sift = cv2.SIFT_create()
    ka, da = sift.detectAndCompute(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY), None)
    kb, db = sift.detectAndCompute(cv2.cvtColor(np.ascontiguousarray(m.image_rgb), cv2.COLOR_RGB2GRAY), None)
    pairs = cv2.BFMatcher().knnMatch(da, db, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < 0.8 * p[1].distance]
    A = np.float32([ka[g.queryIdx].pt for g in good])
    B = np.float32([kb[g.trainIdx].pt for g in good])
    H, inl = cv2.findHomography(A, B, cv2.RANSAC, 3.0)
    assert H is not None and int(inl.sum()) >= 20, (len(good), None if inl is None else int(inl.sum()))
    # the frame's centre (the nadir point, 15 m north and 10 m east of the cloth) lands where the map has it
    got = cv2.perspectiveTransform(np.float32([[[k.ox_px, k.oy_px]]]), H)[0, 0]
    want = m.ne_to_pixel(pos[0], pos[1], true=True)
    print(f"{len(good)} matches, {int(inl.sum())} RANSAC inliers, centre {np.linalg.norm(got - want):.2f} px off")
    assert np.linalg.norm(got - want) < 2.0
