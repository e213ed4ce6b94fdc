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
out for the flight). It is rendered top-down orthographically (objects seen from above: roofs,
crowns, hedges), in tiles, ``oversample`` times finer than ``gsd_m``, area-averaged down to
``gsd_m``, blurred (``blur_sigma_px``: the resampling of an orthophoto), then shifted in colour
(``gain_rgb``, ``saturation``, ``contrast`` about mid grey, ``brightness``).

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
TILE_PX = 2048  # rendered tile side (oversampled pixels)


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
    """(image (H, W, 3) uint8, true north/east of pixel (0, 0)'s centre): the map day's scene drawn
    from above (:meth:`sim.sensors.camera.CameraRenderer.render_top_view`, tile by tile), resampled,
    blurred and shifted in colour. Not cached: :func:`orthophoto` is."""
    import cv2

    from sim.sensors.camera import CameraRenderer

    (H, W), origin = map_grid(scene, cfg)
    k = int(cfg.oversample)
    g = cfg.gsd_m / k
    tile = (TILE_PX // k) * k  # oversampled pixels per tile: a whole number of map pixels
    t_map = tile // k
    top_left = (origin[0] + 0.5 * cfg.gsd_m - 0.5 * g, origin[1] - 0.5 * cfg.gsd_m + 0.5 * g)  # oversampled pixel (0, 0)
    out = np.zeros((H, W, 3), np.uint8)
    day = map_day_scene(scene, cfg)
    with CameraRenderer(day) as cam:
        if not cfg.show_target:
            cam.set_target_offset((0.0, 0.0, 1.0e6))  # far below the view volume
        for r0 in range(0, H, t_map):
            for c0 in range(0, W, t_map):
                R0, C0 = r0 * k, c0 * k
                centre = (top_left[0] - (R0 + 0.5 * (tile - 1)) * g, top_left[1] + (C0 + 0.5 * (tile - 1)) * g)
                img, _ = cam.render_top_view(tile, tile * g, centre)
                if k > 1:
                    img = cv2.resize(img, (t_map, t_map), interpolation=cv2.INTER_AREA)
                h, w = min(t_map, H - r0), min(t_map, W - c0)
                out[r0 : r0 + h, c0 : c0 + w] = img[:h, :w]
    return _day_look(out, cfg), origin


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
