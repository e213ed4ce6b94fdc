"""The landscape of a scene file (sim/scene/landscape.py, docs/scenes.md): seeded layout, what it holds,
the texture's georeference, and nothing in it the red-cloth detector could take for the cloth."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from localization.detection import DetectorConfig, colours_can_pass, red_mask
from sim.config.errors import UavlocInputError
from sim.scene import load_scene
from sim.scene.config import LandscapeConfig
from sim.scene.landscape import CROPS, PAVED, WATER, build_layout, crop_look, texture_shape

BOUNDS = (-300.0, 300.0, -250.0, 250.0)


@pytest.fixture(scope="module")
def farmland():
    return load_scene("farmland")


def _texel(scene, north_m, east_m) -> np.ndarray:
    """The landscape image's texel over (north, east): row 0 is the north edge, column 0 the west edge."""
    tex = scene.landscape_texture()
    n0, n1, e0, e1 = scene.terrain.bounds_ne_m
    r = int((n1 - north_m) / (n1 - n0) * tex.shape[0])
    c = int((east_m - e0) / (e1 - e0) * tex.shape[1])
    return tex[r, c].astype(int)


def test_layout_is_seeded_and_the_seed_matters():
    cfg = LandscapeConfig(seed=5)
    a, b = build_layout(cfg, BOUNDS, (0.0, 0.0)), build_layout(cfg, BOUNDS, (0.0, 0.0))
    assert len(a.fields) == len(b.fields) > 5
    assert all(np.array_equal(f.polygon_ne_m, g.polygon_ne_m) and f.crop == g.crop for f, g in zip(a.fields, b.fields))
    assert [o.model_dump() for o in a.objects] == [o.model_dump() for o in b.objects]
    c = build_layout(LandscapeConfig(seed=6), BOUNDS, (0.0, 0.0))
    assert [o.model_dump() for o in c.objects] != [o.model_dump() for o in a.objects]


def test_fields_tile_the_grid_within_their_sizes():
    cfg = LandscapeConfig(seed=2)
    lay = build_layout(cfg, BOUNDS, (0.0, 0.0))
    from sim.scene.landscape import _area

    area = sum(_area(f.polygon_ne_m) for f in lay.fields)
    assert area == pytest.approx((BOUNDS[1] - BOUNDS[0]) * (BOUNDS[3] - BOUNDS[2]), rel=1e-9)  # a partition
    lo, hi = cfg.fields.size_m
    for f in lay.fields:
        side = np.sqrt(_area(f.polygon_ne_m))
        assert 0.3 * lo < side < 1.5 * hi
    assert {f.crop for f in lay.fields} <= set(CROPS) and len({f.crop for f in lay.fields}) >= 4


def test_farmland_holds_the_rural_structure(farmland):
    lay = farmland.layout
    kinds = [r.kind for r in lay.roads]
    assert kinds.count("paved") == 1 and kinds.count("track") >= 3
    assert len(lay.yards) == 1 and len(lay.ponds) == 1 and len(lay.hedges) >= 10
    counts = {k: sum(o.kind == k for o in farmland.objects) for k in ("building", "hedge", "tree", "cylinder", "box", "tarp")}
    assert counts["building"] == 3 and counts["cylinder"] == 1 and counts["hedge"] > 100 and counts["tree"] > 100
    assert counts["box"] == 1 and counts["tarp"] == 1  # flat_field's car and tarp stay
    yard = lay.yards[0]
    from sim.scene.landscape import _inside

    for o in farmland.objects:
        if o.kind == "building":
            assert _inside(np.array([o.north_m, o.east_m]), yard)
    t = farmland.config.target
    keep = farmland.config.landscape.keep_clear_m
    for o in lay.objects:
        assert np.hypot(o.north_m - t.north_m, o.east_m - t.east_m) >= keep + 0.5 * max(o.size_m[:2]) - 1e-9


def test_moving_the_cloth_keeps_the_layout_and_clears_objects_around_it():
    a = load_scene("farmland")
    b = load_scene("farmland", {"target": {"north_m": 120.0, "east_m": -60.0}})
    assert all(np.array_equal(f.polygon_ne_m, g.polygon_ne_m) for f, g in zip(a.layout.fields, b.layout.fields))
    assert [r.line_ne_m.tolist() for r in a.layout.roads] == [r.line_ne_m.tolist() for r in b.layout.roads]
    near = [o for o in b.layout.objects if np.hypot(o.north_m - 120.0, o.east_m + 60.0) < 30.0]
    assert not near


def test_the_texture_is_where_the_layout_is(farmland):
    lay = farmland.layout
    assert farmland.landscape_texture().shape[:2] == texture_shape(farmland.config.landscape, farmland.terrain.bounds_ne_m)
    road = next(r for r in lay.roads if r.kind == "paved")
    mid = road.line_ne_m.mean(axis=0)
    d = road.line_ne_m[1] - road.line_ne_m[0]
    side = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    asphalt = _texel(farmland, *(mid + 1.5 * side))  # beside the centre line's dashes
    assert np.ptp(asphalt) < 20 and 40 < asphalt.mean() < 120  # grey
    pond = _texel(farmland, *lay.ponds[0].mean(axis=0))
    assert pond.max() < 80 and pond[2] >= pond[0]  # dark water
    from sim.scene.landscape import CLASS_RGB

    assert CLASS_RGB[PAVED].std() < 0.01 and CLASS_RGB[WATER][2] > CLASS_RGB[WATER][0]


def test_nothing_in_the_landscape_passes_the_detectors_colour_test(farmland):
    cfg = DetectorConfig()
    hilly = load_scene("hilly")
    for scene in (farmland, hilly):
        tex = scene.landscape_texture()
        assert not red_mask(tex, cfg).any()
        t = tex.reshape(-1, 3).astype(np.int16)
        assert (5 * t[:, 1] >= 3 * t[:, 0]).all()  # G >= 0.6 R: never much redder than green
        assert not colours_can_pass(tex.reshape(-1, 3).min(0), tex.reshape(-1, 3).max(0), cfg, 0.6)
        # the landscape's objects neither (the scene file's car and tarp are its own)
        own = {id(o) for o in scene.layout.objects}
        meshes = [m for m, o in zip(scene.object_meshes(), scene.objects) if id(o) in own]
        rgb = np.concatenate([m.face_rgb for m in meshes])
        assert not red_mask(np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)[None], cfg).any()


def test_the_season_changes_the_crops():
    for name, crop in CROPS.items():
        looks = [crop_look(crop, s) for s in (0.0, 0.5, 1.0)]
        colour = max(np.abs(a[0] - b[0]).max() for a in looks for b in looks)
        rows = max(abs(a[1] - b[1]) for a in looks for b in looks)
        if name != "ploughed":  # bare soil all year
            assert colour > 0.1 or rows > 0.3, name
    a = load_scene("farmland", {"landscape": {"fields": {"size_m": [120.0, 300.0]}, "texture_px_m": 0.6}})
    b = load_scene("farmland", {"landscape": {"fields": {"size_m": [120.0, 300.0]}, "texture_px_m": 0.6, "season": 0.1}})
    diff = np.abs(a.landscape_texture().astype(int) - b.landscape_texture().astype(int)).mean()
    assert diff > 8.0


def test_bad_landscape_values_name_the_key(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump({"landscape": {"fields": {"size_m": [200.0, 50.0]}}}))
    with pytest.raises(UavlocInputError, match=r"landscape\.fields\.size_m"):
        load_scene(p)
    p.write_text(yaml.safe_dump({"landscape": {"fields": {"crops": {"rice": 1.0}}}}))
    with pytest.raises(UavlocInputError, match=r"landscape\.fields\.crops"):
        load_scene(p)


def test_flat_field_has_no_landscape():
    s = load_scene("flat_field")
    assert s.layout is None and s.terrain_mesh().texture_repeats


@pytest.mark.render
def test_partial_frames_stay_on_and_the_top_view_shows_the_layout(farmland):
    from sim.sensors.camera import CameraRenderer

    cfg = DetectorConfig()
    with CameraRenderer(farmland) as cam:
        assert cam.enable_partial(lambda lo, hi, q: colours_can_pass(lo, hi, cfg, q), cfg.kernel_px)
        assert sorted(p.name for p in cam._red_parts) == ["target"]  # not the terrain, hedges, roofs
        c = farmland.layout.ponds[0].mean(axis=0)
        top, (nc, ec, mpp) = cam.render_top_view(64, 8.0, (float(c[0]), float(c[1])))
    # the pond, drawn where the layout has it (the texture's rows run north to south, unsheared)
    assert top[24:40, 24:40].astype(int).max() < 60
