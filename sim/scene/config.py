"""Scene files: the pydantic schema of scenes/*.yaml (terrain, target, objects, sun)."""

from __future__ import annotations

from typing import Literal, Optional, Union

from pydantic import Field, field_validator, model_validator

from sim.config.schema_base import Strict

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


ObjectKind = Literal["box", "cylinder", "tarp", "tree", "building"]

# Default colours by kind; tarps and boxes default to reddish: they are the distractors.
_DEFAULT_COLOR: dict[str, RGB] = {
    "box": (0.62, 0.16, 0.12),
    "cylinder": (0.55, 0.30, 0.22),
    "tarp": (0.72, 0.28, 0.20),
    "tree": (0.13, 0.27, 0.10),
    "building": (0.62, 0.58, 0.52),
}


class ObjectConfig(Strict):
    """One distractor (box, cylinder, tarp) or occluder (tree, building).

    ``size_m`` is (length, width, height); a cylinder or tree uses length and
    width as its diameters, a tarp ignores the height.
    """

    kind: ObjectKind
    north_m: float
    east_m: float
    size_m: tuple[float, float, float] = (2.0, 2.0, 2.0)
    yaw_deg: float = 0.0
    color_rgb: Optional[RGB] = None

    @field_validator("color_rgb")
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


class SceneConfig(Strict):
    name: str = "unnamed"
    description: str = ""
    terrain: TerrainConfig = TerrainConfig()
    target: TargetConfig = TargetConfig()
    objects: list[ObjectConfig] = []
    scatter: list[ScatterConfig] = []
    sun: SunConfig = SunConfig()
    sky_rgb: RGB = (0.62, 0.74, 0.90)

    _rgb = field_validator("sky_rgb")(_check_rgb)
