"""Scene files: the pydantic schema of scenes/*.yaml (terrain, target, objects, sun, landscape, map)."""

from __future__ import annotations

from typing import Literal, Optional, Union

from pydantic import Field, field_validator, model_validator

from sim.config.schema_base import Strict, key_row

RGB = tuple[float, float, float]


def _check_rgb(v: RGB) -> RGB:
    if not all(0.0 <= c <= 1.0 for c in v):
        raise ValueError(f"colours are floats in 0..1 (a 0-255 colour renders wrong), got {list(v)}")
    return v


# --- schema ----------------------------------------------------------------------------


class TextureConfig(Strict):
    """Ground appearance. ``grass``: a seeded, seamless grass tile repeated every
    ``tile_m`` times large-scale patches in the vertex colours; ``plain``: one colour."""

    kind: Literal["grass", "plain"] = "grass"
    color_rgb: RGB = (0.30, 0.48, 0.20)
    seed: int = Field(0, ge=0)
    tile_m: float = Field(24.0, gt=0, description="ground size of one texture tile")
    tile_px: int = Field(512, ge=16, le=4096)
    patch_variation: float = Field(0.22, ge=0, le=1, description="large-scale brightness variation (0..1)")
    patch_scale_m: float = Field(30.0, gt=0)
    soil_fraction: float = Field(0.08, ge=0, le=0.9, description="fraction of bare brownish soil in the tile")
    shading: bool = Field(True, description="bake sun shading of slopes into the vertex colours")

    _rgb = field_validator("color_rgb")(_check_rgb)


class SunConfig(Strict):
    azimuth_deg: float = Field(135.0, description="direction towards the sun, clockwise from north")
    elevation_deg: float = Field(40.0, gt=0, le=90)
    ambient: float = Field(0.3, ge=0, le=1)


class TerrainConfig(Strict):
    kind: Literal["flat", "procedural", "heightmap"] = "flat"
    size_m: tuple[float, float] = Field((800.0, 800.0), description="north, east extent of the grid")
    center_ne_m: tuple[float, float] = (0.0, 0.0)
    grid_n: int = Field(129, ge=2, le=2049, description="vertices per side (flat, procedural)")
    height_offset_m: float = Field(0.0, description="added to every height (altitude of the lowest point)")
    # procedural
    seed: int = Field(0, ge=0)
    relief_m: float = Field(25.0, ge=0, description="peak-to-peak height (procedural)")
    feature_m: float = Field(180.0, gt=0, description="wavelength of the largest hills (procedural)")
    roughness: float = Field(2.6, ge=0, le=6, description="spectral exponent: larger is smoother")
    # heightmap
    file: Optional[str] = Field(None, description="heightmap .npy or .png, relative to the scene file")
    height_scale_m: float = Field(1.0, gt=0, description=".npy: multiplier; .png: height of full white (255 or 65535)")
    skirt_m: float = Field(3000.0, ge=0, description="edge-height extension drawn around the grid")
    texture: TextureConfig = TextureConfig()

    @field_validator("size_m")
    @classmethod
    def _positive_size(cls, v):
        if not (v[0] > 0 and v[1] > 0):
            raise ValueError(f"size_m must be positive (north, east) metres, got {list(v)}")
        return v

    @model_validator(mode="after")
    def _kind_fields(self):
        if self.kind == "heightmap" and not self.file:
            raise ValueError("kind heightmap needs `file: <heightmap.npy|.png>`")
        if self.kind != "heightmap" and self.file:
            raise ValueError(f"`file` is only read for kind heightmap (kind is {self.kind}); remove it")
        return self


class TargetConfig(Strict):
    """The red cloth, lying on the terrain (it drapes over slopes)."""

    north_m: float = 0.0
    east_m: float = 0.0
    size_m: Union[float, tuple[float, float]] = Field(2.0, description="side, or (length, width)")
    yaw_deg: float = Field(0.0, description="length axis, clockwise from north")
    color_rgb: RGB = (0.85, 0.06, 0.05)
    lift_m: float = Field(0.03, ge=0, le=1, description="height of the cloth above the ground (no z-fighting)")
    grid_n: int = Field(9, ge=2, le=65, description="vertices per side of the draped cloth")

    _rgb = field_validator("color_rgb")(_check_rgb)

    @field_validator("size_m")
    @classmethod
    def _size(cls, v):
        lw = (v, v) if isinstance(v, (int, float)) else v
        if not (0 < lw[0] <= 100 and 0 < lw[1] <= 100):
            raise ValueError(f"size_m must be in (0, 100] m, got {v}")
        return v

    @property
    def size_lw_m(self) -> tuple[float, float]:
        v = self.size_m
        return (float(v), float(v)) if isinstance(v, (int, float)) else (float(v[0]), float(v[1]))


ObjectKind = Literal["box", "cylinder", "tarp", "tree", "building", "hedge"]

# Default colours by kind; tarps and boxes default to reddish: they are the distractors.
_DEFAULT_COLOR: dict[str, RGB] = {
    "box": (0.62, 0.16, 0.12),
    "cylinder": (0.55, 0.30, 0.22),
    "tarp": (0.72, 0.28, 0.20),
    "tree": (0.13, 0.27, 0.10),
    "building": (0.62, 0.58, 0.52),
    "hedge": (0.17, 0.30, 0.12),
}
# The roof slab of a building without ``roof_rgb``.
DEFAULT_ROOF_RGB: RGB = (0.45, 0.22, 0.17)


class ObjectConfig(Strict):
    """One distractor (box, cylinder, tarp) or occluder (tree, building, hedge).

    ``size_m`` is (length, width, height); a cylinder or tree uses length and
    width as its diameters, a tarp ignores the height. A hedge is a box (a
    hedgerow segment, green by default); a building is a box with a roof slab
    of ``roof_rgb``.
    """

    kind: ObjectKind
    north_m: float
    east_m: float
    size_m: tuple[float, float, float] = (2.0, 2.0, 2.0)
    yaw_deg: float = 0.0
    color_rgb: Optional[RGB] = None
    roof_rgb: Optional[RGB] = Field(None, description="building: the roof slab's colour (default a brownish tile)")

    @field_validator("color_rgb", "roof_rgb")
    @classmethod
    def _rgb(cls, v):
        return None if v is None else _check_rgb(v)

    @field_validator("size_m")
    @classmethod
    def _size(cls, v):
        if not all(x > 0 for x in v):
            raise ValueError(f"size_m must be positive (length, width, height), got {list(v)}")
        return v


class ScatterConfig(Strict):
    """``count`` objects of one kind at seeded random places (uniform in a disc or the grid)."""

    kind: ObjectKind
    count: int = Field(10, ge=0, le=5000)
    seed: int = Field(0, ge=0)
    size_m: tuple[float, float, float] = (2.0, 2.0, 2.0)
    size_jitter: float = Field(0.3, ge=0, lt=1, description="relative uniform jitter of every size")
    color_rgb: Optional[RGB] = None
    color_jitter: float = Field(0.08, ge=0, le=0.5)
    center_ne_m: Optional[tuple[float, float]] = Field(None, description="disc centre (default: the target)")
    radius_m: Optional[float] = Field(None, gt=0, description="disc radius (default: the whole grid)")
    keep_clear_m: float = Field(8.0, ge=0, description="no object centre this close to the target")

    @field_validator("color_rgb")
    @classmethod
    def _rgb(cls, v):
        return None if v is None else _check_rgb(v)


# --- landscape: fields, roads, farmstead, hedgerows, ponds (sim.scene.landscape) --------------

CropKind = Literal["wheat", "barley", "maize", "rapeseed", "grass", "ploughed", "beet"]


def _check_range(v: tuple[float, float]) -> tuple[float, float]:
    if not (0 < v[0] <= v[1]):
        raise ValueError(f"a (smallest, largest) range needs 0 < smallest <= largest, got {list(v)}")
    return v


class FieldsConfig(Strict):
    """The field pattern: the ground is split, seeded, into convex fields between ``size_m``."""

    size_m: tuple[float, float] = Field((70.0, 200.0), description="(smallest, largest) side of a field, m")
    orientation_deg: Optional[float] = Field(None, description="main direction of the pattern, clockwise from north (null: seeded)")
    angle_jitter_deg: float = Field(10.0, ge=0, le=45, description="each boundary turns up to this from the pattern")
    margin_m: float = Field(1.5, ge=0, le=10, description="grass strip on each side of every field boundary")
    crops: dict[CropKind, float] = Field(
        {"wheat": 3.0, "barley": 2.0, "maize": 2.0, "rapeseed": 1.0, "grass": 3.0, "ploughed": 1.0, "beet": 1.0},
        description="relative frequency of each crop",
    )
    replant_fraction: float = Field(0.0, ge=0, le=1, description="share of fields sown with another crop (another year)")
    replant_seed: int = Field(0, ge=0)

    _range = field_validator("size_m")(_check_range)

    @field_validator("crops")
    @classmethod
    def _weights(cls, v):
        if not v or any(w < 0 for w in v.values()) or sum(v.values()) <= 0:
            raise ValueError("crops: give at least one crop with a positive weight (none negative)")
        return v


class RoadsConfig(Strict):
    paved: int = Field(1, ge=0, le=4, description="paved roads straight through the scene")
    paved_width_m: float = Field(6.0, gt=0, le=30)
    paved_clear_m: float = Field(25.0, ge=0, description="no paved road centre line this close to the grid's centre")
    track_fraction: float = Field(0.3, ge=0, le=1, description="share of the long field boundaries that are dirt tracks")
    track_width_m: float = Field(3.0, gt=0, le=10)


class HedgesConfig(Strict):
    fraction: float = Field(0.35, ge=0, le=1, description="share of the other field boundaries with a hedgerow")
    height_m: tuple[float, float] = (1.8, 3.2)
    width_m: float = Field(2.0, gt=0, le=10)
    segment_m: float = Field(14.0, gt=1, le=200, description="length of one hedge box")
    gap_fraction: float = Field(0.12, ge=0, lt=1, description="share of the segments left out (gaps)")
    tree_every_m: float = Field(45.0, ge=0, description="a hedgerow tree about every ... m (0: none)")

    _range = field_validator("height_m")(_check_range)


class TreeLinesConfig(Strict):
    """Trees along both sides of the paved roads."""

    spacing_m: float = Field(12.0, gt=1, description="distance between trees along a road")
    gap_fraction: float = Field(0.25, ge=0, le=1, description="share of the places left without a tree")
    size_m: tuple[float, float, float] = (7.0, 7.0, 12.0)


class FarmsteadConfig(Strict):
    count: int = Field(1, ge=0, le=10)
    distance_m: tuple[float, float] = Field((110.0, 280.0), description="(nearest, farthest) from the grid's centre")
    yard_m: tuple[float, float] = Field((60.0, 45.0), description="yard size along, across the road")

    _range = field_validator("distance_m")(_check_range)


class PondsConfig(Strict):
    count: int = Field(1, ge=0, le=20)
    radius_m: tuple[float, float] = (9.0, 18.0)
    distance_m: tuple[float, float] = Field((60.0, 260.0), description="(nearest, farthest) from the grid's centre")

    _range = field_validator("radius_m", "distance_m")(_check_range)


class LandscapeConfig(Strict):
    """Rural structure drawn into the terrain's texture (one image over the whole grid) plus the
    objects standing on it (hedges, trees, buildings), laid out from ``seed``
    (:mod:`sim.scene.landscape`)."""

    seed: int = Field(0, ge=0)
    texture_px_m: float = Field(0.15, ge=0.05, le=2.0, description="ground size of one texel of the landscape image")
    season: float = Field(0.6, ge=0, le=1, description="0 spring, 0.5 early summer, 1 harvest: the crops' colours")
    fields: FieldsConfig = FieldsConfig()
    roads: RoadsConfig = RoadsConfig()
    hedges: HedgesConfig = HedgesConfig()
    tree_lines: Optional[TreeLinesConfig] = Field(TreeLinesConfig(), description="trees along the paved roads (null: none)")
    farmstead: FarmsteadConfig = FarmsteadConfig()
    ponds: PondsConfig = PondsConfig()
    keep_clear_m: float = Field(30.0, ge=0, description="no landscape object this close to the target")
    shadow_strength: float = Field(0.45, ge=0, le=0.9, description="objects' shadows darken the ground by this (0: none)")


# --- the map product (sim.scene.map) -----------------------------------------------------


class MapConfig(Strict):
    """The georeferenced map of the scene (:func:`sim.scene.map.make_map`): an orthophoto taken on
    another day, with its own light, season and car, resampled, and a georeference with an error."""

    gsd_m: float = Field(0.3, ge=0.02, le=10, description="ground sample distance of the orthophoto, m per pixel")
    center_ne_m: Optional[tuple[float, float]] = Field(None, description="centre of the mapped area (null: the terrain grid's)")
    size_m: Optional[tuple[float, float]] = Field(None, description="north, east extent of the mapped area (null: the grid)")
    sun: SunConfig = SunConfig(azimuth_deg=220.0, elevation_deg=55.0, ambient=0.35)
    season_shift: float = Field(-0.35, ge=-1, le=1, description="the map's season minus the flight day's")
    replant_fraction: float = Field(0.25, ge=0, le=1, description="share of fields with another crop on the map")
    seed: int = Field(0, ge=0, description="the map day's draws (crops sown, objects moved)")
    move_kinds: list[ObjectKind] = Field(["box", "tarp"], description="objects that were elsewhere on the map's day (the car, the tarps)")
    move_m: float = Field(15.0, ge=0, description="how far they were")
    show_target: bool = Field(False, description="the red cloth on the map (it was laid out for the flight)")
    gain_rgb: tuple[float, float, float] = Field((1.06, 1.0, 0.92), description="per-channel colour gain")
    contrast: float = Field(0.85, gt=0, le=3, description="about mid grey")
    brightness: float = Field(0.03, ge=-0.5, le=0.5, description="added, 0..1 scale")
    saturation: float = Field(0.85, ge=0, le=3)
    oversample: int = Field(2, ge=1, le=4, description="rendered at gsd / oversample, then area-resampled")
    blur_sigma_px: float = Field(0.6, ge=0, le=10, description="Gaussian blur of the resampling, map pixels")
    georef_sigma_m: float = Field(0.5, ge=0, description="per-run georeference offset, 1 sigma per axis (north, east)")
    georef_rotation_sigma_deg: float = Field(0.02, ge=0, le=10, description="per-run georeference rotation, 1 sigma")

    @field_validator("size_m")
    @classmethod
    def _positive(cls, v):
        if v is not None and not (v[0] > 0 and v[1] > 0):
            raise ValueError(f"size_m must be positive (north, east) metres, got {list(v)}")
        return v


class SceneConfig(Strict):
    name: str = "unnamed"
    description: str = ""
    terrain: TerrainConfig = TerrainConfig()
    target: TargetConfig = TargetConfig()
    objects: list[ObjectConfig] = []
    scatter: list[ScatterConfig] = []
    sun: SunConfig = SunConfig()
    sky_rgb: RGB = (0.62, 0.74, 0.90)
    landscape: Optional[LandscapeConfig] = Field(None, description="rural structure (null: the terrain texture alone)")
    map: MapConfig = MapConfig()

    _rgb = field_validator("sky_rgb")(_check_rgb)


def reference_markdown() -> str:
    """Markdown table of every scene-file key with its type, default, limits and description
    (the key reference at the end of docs/scenes.md; a test keeps the two in step)."""
    import re
    from typing import get_args, get_origin

    from pydantic import BaseModel

    rows = ["| key | type | default | limits | meaning |", "|---|---|---|---|---|"]

    def walk(model: type[BaseModel], prefix: str, defaults) -> None:
        for name, f in model.model_fields.items():
            ann, key = f.annotation, f"{prefix}{name}"
            value = getattr(defaults, name) if defaults is not None else ("required" if f.is_required() else f.default)
            sub = [a for a in (ann, *get_args(ann)) if isinstance(a, type) and issubclass(a, BaseModel)]
            if sub and get_origin(ann) is list:  # a list of items: its row, then an item's keys
                rows.append(f"| `{key}` | list | `{value}` |  | {f.description or ''} |")
                walk(sub[0], key + "[].", None)
                continue
            if sub and get_origin(ann) is not list:
                if type(None) in get_args(ann):  # an optional section: its own row, then its keys
                    rows.append(f"| `{key}` | section or null | `{'null' if value is None else '{...}'}` |  | {f.description or ''} |")
                walk(sub[0], key + ".", value if isinstance(value, BaseModel) else sub[0]())
                continue
            tname = str(ann).replace("typing.", "").replace("<class '", "").replace("'>", "").replace("sim.scene.config.", "")
            rows.append(key_row(key, f, value, re.sub(r"Literal\[[^\]]*\]", "name", tname)))

    walk(SceneConfig, "", SceneConfig())
    return "\n".join(rows) + "\n"
