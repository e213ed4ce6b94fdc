"""Scene files: schema errors, terrain heights vs the mesh, heightmap orientation, target placement."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from matplotlib.tri import LinearTriInterpolator, Triangulation

from sim.config.errors import UavlocInputError
from sim.scene import SCENE_DIR, load_scene


@pytest.fixture(scope="module")
def hilly():
    return load_scene("hilly")


def _write(tmp_path, doc, name="s.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc))
    return p


def test_shipped_scenes_load():
    names = sorted(p.stem for p in SCENE_DIR.glob("*.yaml"))
    assert {"flat_field", "hilly", "ridge_png"} <= set(names)
    for n in names:
        s = load_scene(n)
        b = s.terrain.bounds_ne_m
        assert b[1] - b[0] >= 300 and b[3] - b[2] >= 300, n  # a few hundred metres or more


def test_unknown_key_names_file_and_path(tmp_path):
    p = _write(tmp_path, {"terrain": {"kind": "flat", "texture": {"kind": "grass", "tile_mm": 3}}})
    with pytest.raises(UavlocInputError) as e:
        load_scene(p)
    msg = str(e.value)
    assert str(p) in msg and "terrain.texture.tile_mm" in msg and "unknown key" in msg
    assert "did you mean 'tile_m'" in msg  # the fix


def test_bad_values_are_rejected(tmp_path):
    with pytest.raises(UavlocInputError, match=r"target\.color_rgb"):
        load_scene(_write(tmp_path, {"target": {"color_rgb": [255, 0, 0]}}))  # 0-255 colours render black
    with pytest.raises(UavlocInputError, match="heightmap"):
        load_scene(_write(tmp_path, {"terrain": {"kind": "heightmap"}}))
    with pytest.raises(UavlocInputError, match="not found"):
        load_scene("no_such_scene")


def test_overrides_and_scalar_size():
    s = load_scene("flat_field", {"target": {"north_m": 12.0, "east_m": -7.0, "size_m": 3.0, "yaw_deg": 30.0}})
    assert s.target.size_m == (3.0, 3.0)
    np.testing.assert_allclose(s.target.center_ned_m[:2], [12.0, -7.0])
    c = s.target.corners_ned_m
    # corners: a 3 m square rotated 30 deg, centred on the target
    np.testing.assert_allclose(c[:, :2].mean(0), [12.0, -7.0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(c[0, :2] - c[1, :2]), 3.0, atol=1e-12)
    d = c[0, :2] - c[3, :2]  # along the length axis
    np.testing.assert_allclose(np.degrees(np.arctan2(d[1], d[0])), 30.0, atol=1e-9)


def test_height_matches_an_independent_triangle_interpolator(hilly):
    T = hilly.terrain
    N, E = np.meshgrid(T.north_m, T.east_m, indexing="ij")
    n_n, n_e = T.shape
    idx = np.arange(n_n * n_e).reshape(n_n, n_e)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
    # The documented split: diagonal from (i, j) to (i+1, j+1).
    tri = Triangulation(E.ravel(), N.ravel(), np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]))
    interp = LinearTriInterpolator(tri, T.heights_m.ravel())
    rng = np.random.default_rng(1)
    b0 = T.bounds_ne_m
    n = rng.uniform(b0[0], b0[1], 5000)
    e = rng.uniform(b0[2], b0[3], 5000)
    ref = np.asarray(interp(e, n))
    np.testing.assert_allclose(hilly.height_m(n, e), ref, atol=1e-9)
    np.testing.assert_array_equal(hilly.ground_down_m(n, e), -hilly.height_m(n, e))
    # The other diagonal would differ: the test can tell triangulations apart.
    tri2 = Triangulation(E.ravel(), N.ravel(), np.concatenate([np.stack([a, b, c], 1), np.stack([b, d, c], 1)]))
    other = np.asarray(LinearTriInterpolator(tri2, T.heights_m.ravel())(e, n))
    assert np.abs(other - ref).max() > 0.05


def test_mesh_surface_equals_height_query_including_skirt(hilly):
    m = hilly.terrain_mesh()
    p, f = m.positions_ned_m.astype(float), m.faces
    rng = np.random.default_rng(2)
    k = rng.integers(0, len(f), 20000)
    w = rng.dirichlet([1, 1, 1], len(k))
    pts = np.einsum("nk,nkj->nj", w, p[f[k]])  # random points on random triangles
    # float32 vertex positions: agreement to float32 precision of ~100 m coordinates
    np.testing.assert_allclose(-pts[:, 2], hilly.height_m(pts[:, 0], pts[:, 1]), atol=2e-4)
    assert np.abs(pts[:, :2]).max() > 1000  # the skirt was sampled too
    nz = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])[:, 2]
    assert np.all(nz < 0)  # every face's normal points up (-down): visible from above


def test_outside_grid_extends_edge_heights(hilly):
    T = hilly.terrain
    n0, n1, e0, e1 = T.bounds_ne_m
    e = np.linspace(e0, e1, 17)
    np.testing.assert_allclose(hilly.height_m(n1 + 500.0, e), hilly.height_m(n1, e))
    np.testing.assert_allclose(hilly.height_m(n0 - 1.0, e0 - 1.0), T.heights_m[0, 0])


def test_procedural_relief_and_seed(hilly):
    cfg = hilly.config.terrain
    np.testing.assert_allclose(np.ptp(hilly.terrain.heights_m), cfg.relief_m, rtol=1e-12)
    again = load_scene("hilly")
    np.testing.assert_array_equal(again.terrain.heights_m, hilly.terrain.heights_m)
    other = load_scene("hilly", {"terrain": {"seed": cfg.seed + 1}})
    assert np.abs(other.terrain.heights_m - hilly.terrain.heights_m).max() > 1.0


def test_heightmap_png_and_npy_orientation(tmp_path):
    import cv2

    img = np.zeros((5, 7), np.uint8)
    img[0, 0] = 255  # top-left of the map image: north-west corner
    cv2.imwrite(str(tmp_path / "h.png"), img)
    arr = np.zeros((5, 7))
    arr[-1, -1] = 2.0  # bottom-right: south-east corner
    np.save(tmp_path / "h.npy", arr)
    base = {"kind": "heightmap", "size_m": [400.0, 600.0], "center_ne_m": [10.0, 20.0]}
    s = load_scene(_write(tmp_path, {"terrain": {**base, "file": "h.png", "height_scale_m": 12.0}}))
    assert s.terrain.shape == (5, 7)
    assert s.height_m(10 + 200, 20 - 300) == pytest.approx(12.0)  # north-west
    assert s.height_m(10 - 200, 20 + 300) == pytest.approx(0.0)
    assert s.height_m(10 + 150, 20 - 300) == pytest.approx(6.0)  # half a cell (100 m) south: linear
    s = load_scene(_write(tmp_path, {"terrain": {**base, "file": "h.npy", "height_scale_m": 3.0}}, "t.yaml"))
    assert s.height_m(10 - 200, 20 + 300) == pytest.approx(6.0)  # south-east
    assert s.height_m(10 + 200, 20 - 300) == pytest.approx(0.0)


def test_target_follows_terrain_and_cloth_drapes(hilly):
    t = hilly.target
    g = float(hilly.height_m(*t.center_ned_m[:2]))
    lift = hilly.config.target.lift_m
    np.testing.assert_allclose(t.center_ned_m[2], -g - lift)
    np.testing.assert_allclose(t.corners_ned_m[:, 2], -hilly.height_m(t.corners_ned_m[:, 0], t.corners_ned_m[:, 1]) - lift)
    m = hilly.target_mesh()
    p = m.positions_ned_m.astype(float)
    np.testing.assert_allclose(-p[:, 2] - lift, hilly.height_m(p[:, 0], p[:, 1]), atol=1e-4)
    assert np.ptp(p[:, 2]) > 0.05  # on the slope the cloth is not level


def test_scatter_is_seeded_and_keeps_clear():
    a = load_scene("flat_field").objects
    b = load_scene("flat_field").objects
    assert a == b and len(a) > 10
    s = load_scene("flat_field")
    trees = [o for o in s.objects if o.kind == "tree"]
    d = np.array([np.hypot(o.north_m, o.east_m) for o in trees])
    keep = s.config.scatter[0].keep_clear_m
    assert d.min() >= keep and d.max() <= s.config.scatter[0].radius_m
    for m in s.object_meshes():
        rgb = m.face_rgb if m.face_rgb is not None else m.vertex_rgb
        assert rgb is not None and rgb.min() >= 0 and rgb.max() <= 1


def test_grass_texture_has_variation_and_plain_does_not():
    g = load_scene("flat_field").terrain_mesh()
    assert g.texture_rgb is not None and g.texture_rgb.std() > 5
    assert g.vertex_rgb.std(axis=0).max() > 0.01  # large-scale patches
    p = load_scene("flat_field", {"terrain": {"texture": {"kind": "plain", "shading": False}}}).terrain_mesh()
    assert p.texture_rgb is None
    np.testing.assert_allclose(p.vertex_rgb, np.broadcast_to(np.float32((0.30, 0.48, 0.20)), p.vertex_rgb.shape))


def test_grass_texture_is_built_once_per_texture_and_equals_a_fresh_tile():
    """The renderer and the recording both ask for the terrain mesh, and a sweep's rendered runs build
    their scenes anew: the grass tile is cached once per texture in the process, read-only, identical
    to the tile built from the texture config alone; another texture seed gives another tile."""
    import numpy as np

    from sim.scene.scene import _grass_tile, load_scene

    scene = load_scene("flat_field")
    tex = scene.terrain.config.texture
    if tex.kind != "grass":
        import pytest

        pytest.skip("flat_field has no grass texture")
    a = scene.terrain_mesh().texture_rgb
    b = scene.terrain_mesh(with_skirt=False).texture_rgb
    assert a is b and not a.flags.writeable
    assert np.array_equal(a, _grass_tile(tex))
    assert load_scene("flat_field").terrain_mesh().texture_rgb is a  # another scene, the same texture
    other = tex.model_copy(update={"seed": tex.seed + 1})
    assert not np.array_equal(scene._grass_texture(other), a)


def test_the_scene_doc_holds_the_key_reference():
    from pathlib import Path

    from sim.scene.config import reference_markdown

    doc = Path(__file__).resolve().parents[1] / "docs" / "scenes.md"
    assert doc.read_text().endswith(reference_markdown()), (
        "regenerate the key reference of docs/scenes.md from sim.scene.config.reference_markdown()"
    )


@pytest.mark.parametrize("h0", [0.0, -0.0, 12.5, -3.25])
def test_height_at_of_a_flat_grid_is_the_interpolations_value(h0):
    """A grid whose nodes are all one height answers height_at without interpolating: the same double
    as the interpolation (h0 + u 0 + v 0: +0.0 for a height of -0.0), inside, on the edges, outside
    (clamped) and for non-finite points (NaN, through height_m). One node off: interpolated again."""
    from sim.scene.config import TerrainConfig
    from sim.scene.terrain import Terrain

    n, e = np.linspace(-100.0, 100.0, 11), np.linspace(-80.0, 120.0, 9)
    flat = Terrain(n, e, np.full((11, 9), h0), TerrainConfig())
    bumped = np.full((11, 9), h0)
    bumped[3, 4] += 1.0
    bump = Terrain(n, e, bumped, TerrainConfig())
    rng = np.random.default_rng(5)
    pts = [*rng.uniform(-150, 150, (200, 2)), (-100.0, -80.0), (100.0, 120.0), (0.0, 1e9)]
    for pn, pe in pts:
        h = flat.height_at(pn, pe)
        assert type(h) is float and np.array(h).tobytes() == np.array(float(flat.height_m(pn, pe))).tobytes()
    with np.errstate(invalid="ignore"):  # (height_m's cell index of a NaN)
        assert np.isnan(flat.height_at(np.nan, 0.0)) == np.isnan(float(flat.height_m(np.nan, 0.0)))
    assert flat._flat_height_m is not None and bump._flat_height_m is None
    near = [bump.height_at(pn, pe) for pn, pe in pts]
    assert any(h != h0 for h in near)  # the bump's neighbourhood is interpolated
