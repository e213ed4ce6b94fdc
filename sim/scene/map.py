"""The georeferenced map of a scene: an orthophoto and an elevation model that are not the world.

:func:`make_map` gives a :class:`GeoMap`: an orthophoto ``image_rgb`` (H, W, 3) uint8, its ground
sample distance ``gsd_m``, the claimed north/east of pixel (0, 0)'s centre ``origin_ne_m``
(column -> east, row -> south), and an elevation model ``dem`` (a
:class:`localization.terrain.HeightGrid`). The settings are the scene file's ``map:`` section
(:class:`sim.scene.config.MapConfig`).

**Another day.** A map rendered by the flight's own renderer from the same scene under the same
light would make registration a copy test. The map is rendered from the *map day's* scene
(:func:`map_day_scene`): another sun (``map.sun``: the baked shading of slopes and objects, and
the objects' shadows in the landscape image, fall elsewhere), another season of the crops
(``season_shift``) with ``replant_fraction`` of the fields sown with another crop, the objects
of ``move_kinds`` (the car) ``move_m`` away in a seeded direction, and no red cloth (it was laid
out for the flight). It is rasterised straight from above (an orthophoto: roofs, crowns and hedges from above; no
renderer: an imaging chain of its own), in tiles, ``oversample`` times finer than ``gsd_m``,
area-averaged down to ``gsd_m``, blurred (``blur_sigma_px``: the resampling of an orthophoto),
then shifted in colour (``gain_rgb``, ``saturation``, ``contrast`` about mid grey, ``brightness``).

**Made once, cached.** The orthophoto depends only on the scene and those settings: it is cached
on disk under ``$UAVLOC_CACHE_DIR/maps`` (default ``~/.cache/uavloc/maps``; outside the
repository), keyed by a hash of the scene's validated contents (its file with any overrides, and a
heightmap file's bytes), the map settings and the generator's version. A changed scene gives a
new key; an entry is written atomically, so parallel runs may share the folder.

**The georeferencing error** (per run): the map is correct; its *claim* is not. With a numpy
``rng``, :func:`make_map` draws an offset (north, east: ``georef_sigma_m`` each) and a rotation
(``georef_rotation_sigma_deg``) and applies them, as a rigid motion about the map's centre, to
the georeference: the image pixels stay where they are, ``origin_ne_m`` and ``rotation_rad``
become the claim. With rotation phi (clockwise seen from above), the claimed position of pixel
(column x, row y) is ``origin_ne_m + R(phi) (-y gsd, x gsd)`` (:meth:`GeoMap.pixel_to_ne`; phi is
0 for a map without error, which is then north-up exactly). The map's centre is claimed exactly
``offset`` away from where it is. The DEM comes from the same survey: its axes carry the same
offset (a HeightGrid cannot turn; the rotation, a few centimetres over the map, is left out of it).
``truth`` keeps the true georeference, for evaluation only.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Union

import numpy as np

from localization.terrain import HeightGrid
from sim.scene.config import MapConfig
from sim.scene.scene import Scene

MAP_VERSION = 1  # part of the cache key: bump when the rendering of maps changes
TILE_PX = 2048  # rasterised tile side (oversampled pixels)


@dataclass(frozen=True)
class Georef:
    """A map's georeference: the north/east of pixel (0, 0)'s centre and the rotation of its axes from
    north-up (clockwise seen from above, rad)."""

    origin_ne_m: tuple[float, float]
    rotation_rad: float = 0.0


@dataclass(frozen=True, eq=False)
class GeoMap:
    """An orthophoto with its claimed georeference and an elevation model.

    ``image_rgb`` (H, W, 3) uint8; ``gsd_m`` m per pixel; ``origin_ne_m`` the claimed (north, east)
    of pixel (0, 0)'s centre, columns towards east and rows towards south, turned by the claimed
    ``rotation_rad`` (0 without a georeferencing error); ``dem`` the elevation model (its axes with
    the claimed offset). ``truth``: the true georeference (evaluation only); ``offset_ne_m`` and
    ``error_rotation_rad``: the error applied; ``key``: the cache key of the orthophoto."""

    image_rgb: np.ndarray
    gsd_m: float
    origin_ne_m: tuple[float, float]
    dem: HeightGrid
    rotation_rad: float = 0.0
    truth: Optional[Georef] = None
    offset_ne_m: tuple[float, float] = (0.0, 0.0)
    error_rotation_rad: float = 0.0
    key: str = ""

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.image_rgb.shape[0]), int(self.image_rgb.shape[1])

    @property
    def center_px(self) -> tuple[float, float]:
        """(column, row) of the image's centre."""
        return 0.5 * (self.shape[1] - 1), 0.5 * (self.shape[0] - 1)

    def pixel_to_ne(self, x, y, *, true: bool = False) -> np.ndarray:
        """(..., 2) north, east of pixel (column ``x``, row ``y``) by the claimed georeference (``true``: by the truth)."""
        g = self.truth if true and self.truth is not None else Georef(self.origin_ne_m, self.rotation_rad)
        return _pixel_to_ne(g, self.gsd_m, x, y)

    def ne_to_pixel(self, north_m, east_m, *, true: bool = False) -> np.ndarray:
        """(..., 2) (column, row) of (north, east) by the claimed georeference (``true``: by the truth)."""
        g = self.truth if true and self.truth is not None else Georef(self.origin_ne_m, self.rotation_rad)
        n, e = np.broadcast_arrays(np.asarray(north_m, float), np.asarray(east_m, float))
        c, s = np.cos(g.rotation_rad), np.sin(g.rotation_rad)
        dn, de = n - g.origin_ne_m[0], e - g.origin_ne_m[1]
        # inverse of (dn, de) = R(phi) (-y gsd, x gsd)
        u, v = c * dn + s * de, -s * dn + c * de
        return np.stack([v / self.gsd_m, -u / self.gsd_m], -1)


def _pixel_to_ne(g: Georef, gsd_m: float, x, y) -> np.ndarray:
    x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
    c, s = np.cos(g.rotation_rad), np.sin(g.rotation_rad)
    a, b = -y * gsd_m, x * gsd_m  # north-up offsets
    return np.stack([g.origin_ne_m[0] + c * a - s * b, g.origin_ne_m[1] + s * a + c * b], -1)


# --- the map day --------------------------------------------------------------------------


def map_day_scene(scene: Scene, cfg: MapConfig) -> Scene:
    """The scene on the day the map was taken: ``cfg.sun``, the crops ``season_shift`` later (earlier
    when negative) with ``replant_fraction`` of the fields sown with another crop, and the objects of
    ``move_kinds`` ``move_m`` away in a direction drawn from ``cfg.seed``. The layout is the same."""
    c = scene.config
    upd: dict = {"sun": cfg.sun}
    if c.landscape is not None:
        land = c.landscape
        fields = land.fields.model_copy(update={"replant_fraction": cfg.replant_fraction, "replant_seed": cfg.seed})
        upd["landscape"] = land.model_copy(update={"season": float(np.clip(land.season + cfg.season_shift, 0.0, 1.0)), "fields": fields})
    day = Scene(c.model_copy(update=upd), base_dir=scene._base_dir, source=scene.source)
    if cfg.move_m > 0 and cfg.move_kinds:
        rng = np.random.default_rng([cfg.seed, 0xCA2])
        moved = []
        for o in day.objects:
            if o.kind in cfg.move_kinds:
                a = rng.uniform(0.0, 2 * np.pi)
                o = o.model_copy(
                    update={
                        "north_m": o.north_m + cfg.move_m * np.cos(a),
                        "east_m": o.east_m + cfg.move_m * np.sin(a),
                        "yaw_deg": o.yaw_deg + rng.uniform(-60.0, 60.0),
                    }
                )
            moved.append(o)
        day.objects = moved
    return day


def map_grid(scene: Scene, cfg: MapConfig) -> tuple[tuple[int, int], tuple[float, float]]:
    """((rows, columns), true (north, east) of pixel (0, 0)'s centre) of the map of ``scene``."""
    n0, n1, e0, e1 = scene.terrain.bounds_ne_m
    cn, ce = cfg.center_ne_m if cfg.center_ne_m is not None else (0.5 * (n0 + n1), 0.5 * (e0 + e1))
    sn, se = cfg.size_m if cfg.size_m is not None else (n1 - n0, e1 - e0)
    H, W = max(1, int(round(sn / cfg.gsd_m))), max(1, int(round(se / cfg.gsd_m)))
    top, left = cn + 0.5 * H * cfg.gsd_m, ce - 0.5 * W * cfg.gsd_m
    return (H, W), (top - 0.5 * cfg.gsd_m, left + 0.5 * cfg.gsd_m)


def render_orthophoto(scene: Scene, cfg: MapConfig) -> tuple[np.ndarray, tuple[float, float]]:
    """(image (H, W, 3) uint8, true north/east of pixel (0, 0)'s centre): the map day's scene seen from
    straight above, rasterised tile by tile ``oversample`` times finer than ``gsd_m`` (the ground: its
    texture times its vertex colours, bilinear; the objects: their upward faces with their baked
    shading, lowest object first), area-averaged down, blurred and shifted in colour. Not cached:
    :func:`orthophoto` is."""
    import cv2

    (H, W), origin = map_grid(scene, cfg)
    k = int(cfg.oversample)
    g = cfg.gsd_m / k
    day = map_day_scene(scene, cfg)
    ground = _Ground(day, g)
    tops = _top_faces(day, cfg.show_target)
    boxes = np.array([t[1] for t in tops]).reshape(-1, 4)
    t_map = max(1, TILE_PX // k)
    out = np.zeros((H, W, 3), np.uint8)
    for r0 in range(0, H, t_map):
        for c0 in range(0, W, t_map):
            h, w = min(t_map, H - r0), min(t_map, W - c0)
            n_top = origin[0] + 0.5 * cfg.gsd_m - r0 * cfg.gsd_m  # the tile's north and west edges
            e_left = origin[1] - 0.5 * cfg.gsd_m + c0 * cfg.gsd_m
            img = ground.draw(n_top, e_left, h * k, w * k)
            n_bot, e_right = n_top - h * cfg.gsd_m, e_left + w * cfg.gsd_m
            near = np.flatnonzero((boxes[:, 1] >= n_bot) & (boxes[:, 0] <= n_top) & (boxes[:, 3] >= e_left) & (boxes[:, 2] <= e_right))
            for i in near:  # in order of height: the higher ones cover the lower
                tri, rgb = tops[i][2], tops[i][3]
                _fill(img, np.stack([(tri[..., 1] - e_left) / g - 0.5, (n_top - tri[..., 0]) / g - 0.5], -1), rgb)
            if k > 1:
                img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
            out[r0 : r0 + h, c0 : c0 + w] = img
    return _day_look(out, cfg), origin


class _Ground:
    """The terrain from straight above: its texture (the landscape image, or the grass tile repeated)
    times its vertex colours, as the renderer's flat shader multiplies them, sampled on a north-up grid."""

    def __init__(self, scene: Scene, g: float):
        import cv2

        T = scene.terrain
        self.g = g
        self.n0, self.n1, self.e0, self.e1 = T.bounds_ne_m
        self.dn, self.de = T.cell_m
        land = scene.config.landscape
        texel_m = None if land is None or g <= 1.5 * land.texture_px_m else g  # a coarse map: a coarse image
        mesh = scene.terrain_mesh(with_skirt=False, texel_m=texel_m)
        self.vcol = np.ascontiguousarray(np.asarray(mesh.vertex_rgb, np.float32).reshape(T.shape[0], T.shape[1], 3)[::-1])
        self.tex = None if mesh.texture_rgb is None else np.asarray(mesh.texture_rgb)
        self.tile_m = None
        if self.tex is not None and mesh.texture_repeats:  # a tile every tile_m, shrunk to about the map's pixel
            tex_cfg = T.config.texture
            self.tile_m = tex_cfg.tile_m
            n = max(2, int(round(tex_cfg.tile_m / g)))
            if n < self.tex.shape[0] / 1.5:
                self.tex = cv2.resize(self.tex, (n, n), interpolation=cv2.INTER_AREA)

    def draw(self, n_top: float, e_left: float, rows: int, cols: int) -> np.ndarray:
        """(rows, cols, 3) uint8 of the ground whose pixel (0, 0) has its north-west corner at (n_top, e_left)."""
        import cv2

        g = self.g
        # vertex colours, bilinear, edge values beyond the grid (its skirt)
        M = np.array(
            [[g / self.de, 0.0, (e_left + 0.5 * g - self.e0) / self.de], [0.0, g / self.dn, (self.n1 - n_top + 0.5 * g) / self.dn]]
        )
        shade = cv2.warpAffine(self.vcol, M, (cols, rows), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        if self.tex is None:
            return np.clip(shade * 255.0 + 0.5, 0, 255).astype(np.uint8)
        th, tw = self.tex.shape[:2]
        if self.tile_m is None:  # one image over the grid, repeated beyond it (as the renderer's texture)
            px_e, px_n = (self.e1 - self.e0) / tw, (self.n1 - self.n0) / th
            M = np.array(
                [[g / px_e, 0.0, (e_left + 0.5 * g - self.e0) / px_e - 0.5], [0.0, g / px_n, (self.n1 - n_top + 0.5 * g) / px_n - 0.5]]
            )
        else:  # the tile: u = east / tile_m, v = north / tile_m, its row 0 at v = 1
            f = tw / self.tile_m
            M = np.array([[g * f, 0.0, (e_left + 0.5 * g) * f - 0.5], [0.0, g * f, th - (n_top - 0.5 * g) * f - 0.5]])
        tex = cv2.warpAffine(self.tex, M, (cols, rows), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_WRAP)
        return np.clip(tex.astype(np.float32) * shade + 0.5, 0, 255).astype(np.uint8)


def _fill(img: np.ndarray, tri_xy: np.ndarray, rgb: np.ndarray) -> None:
    """Paint the pixels of ``img`` whose centres (integer x, y) lie in the triangles ``tri_xy`` (F, 3, 2),
    each with its colour ``rgb`` (F, 3); where triangles overlap, the last one (the faces come lowest
    first). Centres on an edge count as inside (no gaps between neighbours, no bias of the outline)."""
    h, w = img.shape[:2]
    x0, y0 = np.ceil(tri_xy.reshape(-1, 2).min(axis=0) - 1e-9).astype(int)
    x1, y1 = np.floor(tri_xy.reshape(-1, 2).max(axis=0) + 1e-9).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
    if x1 < x0 or y1 < y0:
        return
    X = np.arange(x0, x1 + 1, dtype=float)[None, None, :]
    Y = np.arange(y0, y1 + 1, dtype=float)[None, :, None]
    a, b, c = (tri_xy[:, k, :, None, None] for k in range(3))  # (F, 2, 1, 1)
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    sgn = np.where(area < 0, -1.0, 1.0)
    eps = 1e-9 * np.maximum(np.abs(area), 1.0)

    def edge(p, q):
        return sgn * ((q[:, 0] - p[:, 0]) * (Y - p[:, 1]) - (q[:, 1] - p[:, 1]) * (X - p[:, 0])) >= -eps

    inside = edge(a, b) & edge(b, c) & edge(c, a) & (np.abs(area) > 0)  # (F, rows, cols)
    hit = inside.any(axis=0)
    if not hit.any():
        return
    last = inside.shape[0] - 1 - np.argmax(inside[::-1], axis=0)
    block = img[y0 : y1 + 1, x0 : x1 + 1]
    block[hit] = rgb[last[hit]]


def _top_faces(scene: Scene, with_target: bool) -> list:
    """[(top height, (n_min, n_max, e_min, e_max), upward triangles (F, 3, 2) north/east, colours (F, 3) uint8)]
    of every object (and the cloth), lowest top first."""
    meshes = scene.object_meshes() + ([scene.target_mesh()] if with_target else [])
    out = []
    for m in meshes:
        p = np.asarray(m.positions_ned_m, float)
        f = np.asarray(m.faces)
        tri = p[f]
        nz = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2]
        up = nz < -1e-9  # normal towards -down: seen from above
        if not up.any():
            continue
        col = m.face_rgb if m.face_rgb is not None else np.asarray(m.vertex_rgb)[f].mean(axis=1)
        order = np.argsort(-tri[up][..., 2].mean(axis=1), kind="stable")  # lowest face first (down is +)
        rgb = np.clip(np.asarray(col, float)[up][order] * 255.0 + 0.5, 0, 255).astype(np.uint8)
        ne = tri[up][order][..., :2]
        box = (float(ne[..., 0].min()), float(ne[..., 0].max()), float(ne[..., 1].min()), float(ne[..., 1].max()))
        out.append((float(-p[:, 2].min()), box, ne, rgb))
    out.sort(key=lambda t: t[0])
    return out


def _day_look(img: np.ndarray, cfg: MapConfig) -> np.ndarray:
    """The resampling blur and the colour and contrast of the map's imagery."""
    import cv2

    f = img.astype(np.float32) * np.float32(1.0 / 255.0)
    if cfg.blur_sigma_px > 0:
        f = cv2.GaussianBlur(f, (0, 0), cfg.blur_sigma_px)
    f *= np.asarray(cfg.gain_rgb, np.float32)
    if cfg.saturation != 1.0:
        lum = f @ np.array([0.299, 0.587, 0.114], np.float32)
        f = lum[..., None] + np.float32(cfg.saturation) * (f - lum[..., None])
    f = np.float32(0.5 + cfg.brightness) + np.float32(cfg.contrast) * (f - np.float32(0.5))
    return np.clip(f * 255.0 + 0.5, 0, 255).astype(np.uint8)


# --- the cache ----------------------------------------------------------------------------

_PER_RUN = ("georef_sigma_m", "georef_rotation_sigma_deg")  # drawn per run: not part of the image


def cache_dir(override: Union[str, Path, None] = None) -> Path:
    """Where maps are cached: ``override``, else ``$UAVLOC_CACHE_DIR/maps``, else ``$XDG_CACHE_HOME/uavloc/maps``
    (default ``~/.cache/uavloc/maps``)."""
    if override is not None:
        return Path(override)
    if os.environ.get("UAVLOC_CACHE_DIR"):
        return Path(os.environ["UAVLOC_CACHE_DIR"]) / "maps"
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "uavloc" / "maps"


def map_key(scene: Scene, cfg: MapConfig) -> str:
    """Hex hash of what the orthophoto is made of: the scene's contents (its validated config with any
    overrides, without its own ``map:``; a heightmap file's bytes), the map settings that shape the
    image, and the generators' versions."""
    from sim.scene.landscape import LAYOUT_VERSION

    h = hashlib.sha256()
    h.update(f"uavloc-map {MAP_VERSION} layout {LAYOUT_VERSION}\n".encode())
    h.update(scene.config.model_dump_json(exclude={"map"}).encode())
    h.update(cfg.model_dump_json(exclude=set(_PER_RUN)).encode())
    t = scene.config.terrain
    if t.kind == "heightmap" and t.file:
        p = Path(t.file)
        p = p if p.is_absolute() else scene._base_dir / p
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def orthophoto(scene: Scene, cfg: MapConfig, cache: Union[str, Path, None] = None) -> tuple[np.ndarray, tuple[float, float], str]:
    """(image, true origin of pixel (0, 0), key): from the cache, or rendered (:func:`render_orthophoto`)
    and cached."""
    import cv2

    key = map_key(scene, cfg)
    d = cache_dir(cache)
    stem = f"{scene.name}-{key[:24]}"
    png, meta_p = d / f"{stem}.png", d / f"{stem}.json"
    shape, origin = map_grid(scene, cfg)
    if meta_p.is_file() and png.is_file():
        try:
            meta = json.loads(meta_p.read_text())
            bgr = cv2.imread(str(png), cv2.IMREAD_COLOR)
            if meta.get("key") == key and bgr is not None and bgr.shape[:2] == tuple(shape):
                return np.ascontiguousarray(bgr[..., ::-1]), (float(meta["origin_ne_m"][0]), float(meta["origin_ne_m"][1])), key
        except (OSError, ValueError, KeyError, TypeError):
            pass  # unreadable: made again
    img, origin = render_orthophoto(scene, cfg)
    d.mkdir(parents=True, exist_ok=True)
    tmp = f".{os.getpid()}-{os.urandom(4).hex()}"
    tmp_png = d / f"{stem}{tmp}.png"
    cv2.imwrite(str(tmp_png), np.ascontiguousarray(img[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    os.replace(tmp_png, png)
    meta = {
        "key": key,
        "scene": scene.name,
        "gsd_m": cfg.gsd_m,
        "origin_ne_m": list(origin),
        "shape": list(shape),
        "map": cfg.model_dump(mode="json"),
    }
    tmp_meta = d / f"{stem}{tmp}.json"
    tmp_meta.write_text(json.dumps(meta, indent=1))
    os.replace(tmp_meta, meta_p)
    return img, origin, key


# --- the georeferencing error ---------------------------------------------------------------


def draw_georef_error(cfg: MapConfig, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """(offset (north, east) m, rotation rad) of one run: N(0, georef_sigma_m^2) per axis, then
    N(0, georef_rotation_sigma_deg^2) in degrees, in that order."""
    offset = rng.normal(0.0, cfg.georef_sigma_m, 2)
    rot = float(np.radians(rng.normal(0.0, cfg.georef_rotation_sigma_deg)))
    return offset, rot


def with_georef_error(m: GeoMap, offset_ne_m, rotation_rad: float = 0.0) -> GeoMap:
    """``m`` (whose claim is its truth) claiming a georeference moved by ``offset_ne_m`` and turned by
    ``rotation_rad`` about the map's centre; the image stays."""
    truth = m.truth if m.truth is not None else Georef(m.origin_ne_m, m.rotation_rad)
    off = np.asarray(offset_ne_m, float).reshape(2)
    centre = _pixel_to_ne(truth, m.gsd_m, *m.center_px)
    o = np.asarray(truth.origin_ne_m, float) - centre
    c, s = np.cos(rotation_rad), np.sin(rotation_rad)
    claimed = centre + off + np.array([c * o[0] - s * o[1], s * o[0] + c * o[1]])
    d = m.dem  # its axes carry m's own offset: the true DEM's plus m.offset_ne_m
    dem = HeightGrid(d.north_m - m.offset_ne_m[0] + off[0], d.east_m - m.offset_ne_m[1] + off[1], d.heights_m)
    return GeoMap(
        m.image_rgb,
        m.gsd_m,
        (float(claimed[0]), float(claimed[1])),
        dem,
        float(truth.rotation_rad + rotation_rad),
        truth,
        (float(off[0]), float(off[1])),
        float(rotation_rad),
        m.key,
    )


def make_map(
    scene: Scene,
    config: Optional[MapConfig] = None,
    rng: Optional[np.random.Generator] = None,
    *,
    cache: Union[str, Path, None] = None,
) -> GeoMap:
    """The map of ``scene`` (settings ``config``, default the scene file's ``map:``): the cached
    orthophoto, the terrain as the DEM, and with ``rng`` a georeferencing error drawn from it
    (:func:`draw_georef_error`); without, the claim is the truth."""
    cfg = scene.config.map if config is None else config
    img, origin, key = orthophoto(scene, cfg, cache)
    img.flags.writeable = False
    T = scene.terrain
    m = GeoMap(img, float(cfg.gsd_m), origin, HeightGrid(T.north_m, T.east_m, T.heights_m), 0.0, Georef(origin, 0.0), key=key)
    if rng is None:
        return m
    offset, rot = draw_georef_error(cfg, rng)
    return with_georef_error(m, offset, rot)


class TileFeatureStore:
    """The map's tile features on disk (:func:`localization.registration.set_tile_store`), next to the
    maps in :func:`cache_dir`: one ``.npz`` per tile under ``features-<key>`` (``key``:
    :func:`localization.registration.tile_key`, the digest of the image, the tiling and the code
    that detects the features), written atomically, so the runs over one map (every seed: only the
    georeference differs) detect each tile once. A tile read back is exactly the one written (the
    same arrays and dtypes); an entry of another shape or dtype is not read."""

    def __init__(self, key: str, cache: Union[str, Path, None] = None):
        self.dir = cache_dir(cache) / f"features-{key}"

    def _path(self, kind: str, level: int, tx: int, ty: int) -> Path:
        return self.dir / f"{kind}-l{level}-{tx}-{ty}.npz"

    def get(self, kind: str, level: int, tx: int, ty: int):
        p = self._path(kind, level, tx, ty)
        if not p.exists():
            return None
        try:
            with np.load(p) as z:
                pts, resp, desc = z["pts"], z["resp"], z["desc"]
        except (OSError, ValueError, KeyError):  # a damaged entry: detect the tile again
            return None
        n = len(pts)
        if not (
            pts.dtype == np.float64 and pts.shape == (n, 2) and resp.dtype == np.float64 and resp.shape == (n,)
            and desc.ndim == 2 and len(desc) == n and desc.dtype == (np.float32 if kind == "sift" else np.uint8)
        ):  # aligned by hand # fmt: skip
            return None  # not what _tile_features puts: detect the tile again
        return pts, resp, desc

    def put(self, kind: str, level: int, tx: int, ty: int, features) -> None:
        pts, resp, desc = features
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            p = self._path(kind, level, tx, ty)
            tmp = p.with_name(f".{p.stem}.{os.getpid()}-{os.urandom(4).hex()}.npz")
            np.savez(tmp, pts=pts, resp=resp, desc=desc)
            os.replace(tmp, p)
        except OSError:  # a read-only or full cache: the features stay in memory only
            pass
