"""Scenes: terrain, the red-cloth target, distractors and occluders, from YAML.

A scene file (``scenes/<name>.yaml``) is validated by pydantic; unknown keys are
rejected with the file and the dotted key path. :func:`load_scene` returns a
:class:`Scene`, whose geometry is plain numpy (no renderer import here):

- world coordinates are local NED metres; heights are altitudes (``-down``);
- the terrain is a regular grid of vertices, every cell split into two
  triangles along its south-west -> north-east diagonal; :meth:`Scene.height_m`
  interpolates on exactly those triangles, so it equals the rendered mesh;
- outside the grid the edge heights extend outwards (``height_m`` clamps its
  arguments to the grid), and the renderer draws a matching skirt
  ``terrain.skirt_m`` wide, so the query and the picture agree everywhere.

Heightmap files (``.npy`` or 8/16-bit grayscale ``.png``) are read as a map
image: row 0 is the NORTH edge, column 0 the WEST edge.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
from pydantic import ValidationError

from sim.config.errors import UavlocInputError
from sim.config.paths import SCENE_DIR
from sim.config.schema_base import format_validation
from sim.config.yaml_io import deep_merge, read_yaml_mapping
from sim.scene.config import (
    _DEFAULT_COLOR,
    DEFAULT_ROOF_RGB,
    ObjectConfig,
    SceneConfig,
    TargetConfig,
    TerrainConfig,
    TextureConfig,
)
from sim.scene.terrain import (
    MeshData,
    Terrain,
    _grid_faces,
    _procedural_heights,
    _read_heightmap,
    _spectral_noise,
)

# Landscape images of this process by what they are made of (a sweep builds the same scene for each
# run: the image takes a second or two and 100-200 MB): the newest two, read-only.
_LANDSCAPE_MEMO: dict[tuple, np.ndarray] = {}
_LANDSCAPE_MEMO_SIZE = 2

# --- loading ---------------------------------------------------------------------------


def resolve_scene_path(path_or_name: Union[str, Path]) -> Path:
    """A path to an existing file, or a bare name looked up as ``scenes/<name>.yaml``."""
    p = Path(path_or_name)
    if p.is_file():
        return p.resolve()
    for cand in (SCENE_DIR / p.name, SCENE_DIR / f"{p.name}.yaml"):
        if p.parent == Path(".") and cand.is_file():
            return cand
    known = sorted(q.stem for q in SCENE_DIR.glob("*.yaml"))
    import difflib

    from sim.config.paths import SCENARIO_DIR

    hint = ""
    if p.parent == Path(".") and (SCENARIO_DIR / f"{p.stem}.yaml").is_file():  # a scenario, not a scene
        hint = f" ({p.stem!r} is a scenario; its scene is the scenario's scene.file)"
    elif close := difflib.get_close_matches(p.stem, known, n=2, cutoff=0.6):
        hint = f" (did you mean {' or '.join(repr(c) for c in close)}?)"
    raise UavlocInputError(f"scene {str(path_or_name)!r} not found{hint}; give a YAML path or one of {known}")


def scene_fingerprint(path_or_name: Union[str, Path]) -> str:
    """sha256 of the scene file and of the heightmap it reads (if any): what the scene is made of,
    without building it. Changes whenever either file's bytes change."""
    import hashlib

    path = resolve_scene_path(path_or_name)
    h = hashlib.sha256(path.read_bytes())
    raw = read_yaml_mapping(path, "a scene file is a mapping of keys (terrain, target, ...)")
    terrain = raw.get("terrain") if isinstance(raw.get("terrain"), dict) else {}
    f = terrain.get("file")
    if isinstance(f, str) and f:
        p = Path(f) if Path(f).is_absolute() else path.parent / f
        h.update(b"\0heightmap\0")
        h.update(p.read_bytes() if p.is_file() else b"(missing)")
    return h.hexdigest()


def load_scene(path_or_name: Union[str, Path], overrides: Optional[dict[str, Any]] = None) -> "Scene":
    """Read, merge ``overrides`` (nested dict, deep-merged over the file) and validate a scene."""
    path = resolve_scene_path(path_or_name)
    raw = read_yaml_mapping(path, "a scene file is a mapping of keys (terrain, target, ...)")
    if overrides:
        raw = deep_merge(raw, overrides)
    try:
        cfg = SceneConfig.model_validate(raw)
    except ValidationError as exc:
        src = f"{path}" + (" (with overrides)" if overrides else "")
        raise UavlocInputError(format_validation(src, exc, SceneConfig, "the scene")) from None
    try:
        return Scene(cfg, base_dir=path.parent, source=path)
    except UavlocInputError as exc:  # heightmap contents: name the scene file too
        raise UavlocInputError(f"{path}: {exc}") from None


_GRASS_TILES: dict[str, np.ndarray] = {}  # TextureConfig JSON -> its read-only tile (Scene._grass_texture)


def _grass_tile(cfg: TextureConfig) -> np.ndarray:
    """Seamless (periodic) grass texture, (tile_px, tile_px, 3) uint8."""
    rng = np.random.default_rng(cfg.seed + 7919)
    n = cfg.tile_px
    px_m = cfg.tile_m / n
    shape, sp = (n, n), (px_m, px_m)

    def band(scale_m):  # noise with features about scale_m across
        return _spectral_noise(rng, shape, sp, lambda k: np.exp(-((k * scale_m) ** 2)))

    clumps = band(1.2)
    blades = band(0.05)
    dry = band(3.0)
    soil_n = band(0.6)
    base = np.asarray(cfg.color_rgb, float)
    dark = base * np.array([0.62, 0.70, 0.55])
    yellow = np.clip(base * np.array([1.55, 1.15, 0.85]), 0, 1)
    t = 1.0 / (1.0 + np.exp(-1.5 * clumps))  # dark <-> base
    col = dark[None, None] * (1 - t[..., None]) + base[None, None] * t[..., None]
    w_dry = np.clip(0.5 * (dry - 0.6), 0, 0.6)[..., None]
    col = col * (1 - w_dry) + yellow[None, None] * w_dry
    col = col * (1.0 + 0.16 * np.clip(blades, -2.5, 2.5))[..., None]
    if cfg.soil_fraction > 0:
        thr = np.quantile(soil_n, 1.0 - cfg.soil_fraction)
        w_soil = np.clip((soil_n - thr) / 0.25, 0, 1)[..., None]
        soil = np.array([0.43, 0.34, 0.24]) * (1.0 + 0.08 * blades)[..., None]
        col = col * (1 - w_soil) + soil * w_soil
    return (np.clip(col, 0, 1) * 255.0 + 0.5).astype(np.uint8)


def _box(size_lwh, z_from: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Axis box in local (x fwd, y right, z down) coordinates from z_from up to z_from - h."""
    L, W, Hh = size_lwh
    x, y = np.array([-L / 2, L / 2]), np.array([-W / 2, W / 2])
    v = np.array([[x[i], y[j], z_from - Hh * k] for k in (0, 1) for j in (0, 1) for i in (0, 1)])
    # vertex index = i + 2 j + 4 k; faces wound outward in a right-handed frame.
    f = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],  # bottom (z = z_from, normal +z)
            [4, 6, 7],
            [4, 7, 5],  # top
            [0, 4, 5],
            [0, 5, 1],  # y = -W/2
            [2, 3, 7],
            [2, 7, 6],  # y = +W/2
            [0, 2, 6],
            [0, 6, 4],  # x = -L/2
            [1, 5, 7],
            [1, 7, 3],  # x = +L/2
        ]
    )
    return v, _orient_outward(v, f)


def _prism(diam_x: float, diam_y: float, h: float, top_scale: float, z_from: float = 0.0, sides: int = 12):
    """Cylinder (top_scale 1) or cone (top_scale 0) standing on z = z_from, z down."""
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.stack([0.5 * diam_x * np.cos(a), 0.5 * diam_y * np.sin(a)], 1)
    bottom = np.column_stack([ring, np.full(sides, z_from)])
    top = np.column_stack([ring * max(top_scale, 1e-3), np.full(sides, z_from - h)])
    v = np.vstack([bottom, top, [[0, 0, z_from], [0, 0, z_from - h]]])
    cb, ct = 2 * sides, 2 * sides + 1
    f = []
    for k in range(sides):
        k2 = (k + 1) % sides
        f += [[k, k2, sides + k2], [k, sides + k2, sides + k], [cb, k2, k], [ct, sides + k, sides + k2]]
    return v, _orient_outward(v, np.array(f))


def _orient_outward(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Flip faces of a convex solid whose normal points towards its centroid."""
    c = v.mean(axis=0)
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    nrm = np.cross(p1 - p0, p2 - p0)
    inward = np.einsum("ij,ij->i", nrm, (p0 + p1 + p2) / 3 - c) < 0
    f = f.copy()
    f[inward] = f[inward][:, ::-1]
    return f


def _lambert(v: np.ndarray, f: np.ndarray, sun_ned: np.ndarray, ambient: float) -> np.ndarray:
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    nrm = np.cross(p1 - p0, p2 - p0)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    return ambient + (1 - ambient) * np.clip(nrm @ sun_ned, 0, 1)


class Scene:
    """A validated scene: terrain, target, objects; geometry queries and meshes for rendering."""

    def __init__(self, config: SceneConfig, base_dir: Optional[Path] = None, source: Optional[Path] = None):
        self.config = config
        self.name = config.name
        self.source = source
        self._base_dir = Path(base_dir) if base_dir is not None else SCENE_DIR
        self.terrain = self._build_terrain(config.terrain)
        self.target = self._build_target(config.target)
        self.objects = self._build_objects()
        self.layout = None  # the landscape's layout (sim.scene.landscape.Layout), if the scene has one
        if config.landscape is not None:
            from sim.scene.landscape import build_layout

            t = config.target
            self.layout = build_layout(config.landscape, self.terrain.bounds_ne_m, (t.north_m, t.east_m))
            self.objects = self.objects + self.layout.objects

    def map(self, rng: Optional[np.random.Generator] = None, config=None, *, cache=None):
        """The georeferenced map of this scene (:func:`sim.scene.map.make_map`): the cached orthophoto of
        another day and the DEM, with a georeferencing error drawn from ``rng`` (none without)."""
        from sim.scene.map import make_map

        return make_map(self, config, rng, cache=cache)

    def __getstate__(self) -> dict:
        """Pickled without the mesh caches (they are rebuilt, the same, where needed)."""
        return {k: v for k, v in self.__dict__.items() if not k.endswith("_cache")}

    # -- terrain --
    def _build_terrain(self, cfg: TerrainConfig) -> Terrain:
        if cfg.kind == "heightmap":
            p = Path(cfg.file)
            p = p if p.is_absolute() else self._base_dir / p
            H = _read_heightmap(p, cfg.height_scale_m)
        else:
            H = np.zeros((cfg.grid_n, cfg.grid_n))
        n_n, n_e = H.shape
        d_n, d_e = cfg.size_m[0] / (n_n - 1), cfg.size_m[1] / (n_e - 1)
        if cfg.kind == "procedural":
            H = _procedural_heights(cfg, n_n, n_e, d_n, d_e)
        north = cfg.center_ne_m[0] - cfg.size_m[0] / 2 + d_n * np.arange(n_n)
        east = cfg.center_ne_m[1] - cfg.size_m[1] / 2 + d_e * np.arange(n_e)
        return Terrain(north, east, H + cfg.height_offset_m, cfg)

    def height_m(self, north_m, east_m) -> np.ndarray:
        """Terrain altitude (m, up) at (north, east), exactly on the rendered mesh."""
        return self.terrain.height_m(north_m, east_m)

    def height_at(self, north_m: float, east_m: float) -> float:
        """:meth:`height_m` of one point as a float (bit-identical, no arrays)."""
        return self.terrain.height_at(north_m, east_m)

    def ground_down_m(self, north_m, east_m) -> np.ndarray:
        """NED down coordinate of the ground, -height_m (for geolocate's ``ground_down_m``)."""
        return -self.terrain.height_m(north_m, east_m)

    @property
    def sun_ned(self) -> np.ndarray:
        """(3,) unit vector towards the sun, NED."""
        az, el = np.radians(self.config.sun.azimuth_deg), np.radians(self.config.sun.elevation_deg)
        return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])

    # -- target --
    def _build_target(self, cfg: TargetConfig) -> "Target":
        return Target(self, cfg)

    # -- objects --
    def _build_objects(self) -> list[ObjectConfig]:
        out = list(self.config.objects)
        t = self.config.target
        b = self.terrain.bounds_ne_m
        for s in self.config.scatter:
            rng = np.random.default_rng(s.seed)
            placed: list[ObjectConfig] = []
            tries = 0
            while len(placed) < s.count and tries < 50 * max(s.count, 1):
                tries += 1
                if s.radius_m is not None:
                    c = s.center_ne_m if s.center_ne_m is not None else (t.north_m, t.east_m)
                    r, a = s.radius_m * np.sqrt(rng.random()), 2 * np.pi * rng.random()
                    n, e = c[0] + r * np.cos(a), c[1] + r * np.sin(a)
                else:
                    n, e = rng.uniform(b[0], b[1]), rng.uniform(b[2], b[3])
                if np.hypot(n - t.north_m, e - t.east_m) < s.keep_clear_m:
                    continue
                jit = 1.0 + s.size_jitter * rng.uniform(-1, 1, 3)
                if s.kind in ("tree", "cylinder"):
                    jit[1] = jit[0]  # round
                base = np.asarray(s.color_rgb if s.color_rgb is not None else _DEFAULT_COLOR[s.kind])
                col = np.clip(base * (1 + s.color_jitter * rng.uniform(-1, 1, 3)), 0, 1)
                placed.append(
                    ObjectConfig(
                        kind=s.kind,
                        north_m=float(n),
                        east_m=float(e),
                        size_m=tuple(float(x) for x in np.asarray(s.size_m) * jit),
                        yaw_deg=float(rng.uniform(0, 360)),
                        color_rgb=tuple(float(x) for x in col),
                    )
                )
            out += placed
        return out

    # -- meshes for the renderer --
    def terrain_mesh(self, with_skirt: bool = True, texel_m: Optional[float] = None) -> MeshData:
        """The terrain grid (and its skirt), coloured and textured as configured; ``texel_m``: a landscape
        image this coarse instead (a preview, e.g. for a recording; the renderer takes the configured one)."""
        T = self.terrain
        tex = T.config.texture
        N, E = np.meshgrid(T.north_m, T.east_m, indexing="ij")
        H = T.heights_m
        faces = _grid_faces(*H.shape)
        pos = np.stack([N, E, -H], -1).reshape(-1, 3)
        col = self._terrain_colours(tex, H)
        if with_skirt and T.config.skirt_m > 0:
            pos, faces, col = self._add_skirt(pos, faces, col, T.config.skirt_m)
        uv = None
        texture = None
        repeats = True
        if self.layout is not None:  # one image over the grid (repeating over the skirt)
            n0, n1, e0, e1 = T.bounds_ne_m
            uv = np.stack([(pos[:, 1] - e0) / (e1 - e0), (pos[:, 0] - n0) / (n1 - n0)], 1)
            texture = self.landscape_texture(texel_m)
            repeats = False
        elif tex.kind == "grass":
            uv = np.stack([pos[:, 1], pos[:, 0]], 1) / tex.tile_m
            texture = self._grass_texture(tex)
        return MeshData(
            "terrain",
            pos.astype(np.float32),
            faces.astype(np.uint32),
            vertex_rgb=col.astype(np.float32),
            uv=None if uv is None else uv.astype(np.float32),
            texture_rgb=texture,
            texture_repeats=repeats,
        )

    def landscape_texture(self, texel_m: Optional[float] = None) -> np.ndarray:
        """The landscape image (H, W, 3) uint8 over the terrain grid (row 0 the north edge), with the
        objects' shadows for the scene's sun: built once per scene (seconds), read-only, shared.
        ``texel_m``: another texel size than ``landscape.texture_px_m`` (a coarse preview is quick)."""
        from sim.scene.landscape import landscape_texture

        if self.layout is None or self.config.landscape is None:
            raise ValueError(f"scene {self.name!r} has no landscape")
        cfg = self.config.landscape
        if texel_m is not None:
            cfg = cfg.model_copy(update={"texture_px_m": float(texel_m)})
        key = (
            cfg.model_dump_json(),
            self.config.sun.model_dump_json(),
            self.terrain.bounds_ne_m,
            tuple(o.model_dump_json() for o in self.objects),
        )
        cached = self.__dict__.get("_landscape_cache" if texel_m is None else "_landscape_preview_cache")
        if cached is None or cached[0] != key:
            rgb = _LANDSCAPE_MEMO.get(key)
            if rgb is None:
                rgb = landscape_texture(self.layout, cfg, objects=self.objects, sun_ned=self.sun_ned)
                rgb.flags.writeable = False
                while len(_LANDSCAPE_MEMO) >= _LANDSCAPE_MEMO_SIZE:
                    _LANDSCAPE_MEMO.pop(next(iter(_LANDSCAPE_MEMO)))
                _LANDSCAPE_MEMO[key] = rgb
            cached = (key, rgb)
            if texel_m is None:
                self._landscape_cache = cached
            else:
                self._landscape_preview_cache = cached
        return cached[1]

    def _terrain_colours(self, tex: TextureConfig, H: np.ndarray) -> np.ndarray:
        """(V, 3) per-vertex colours of the terrain grid, computed once per scene (the renderer and the
        recording both ask for the mesh; the patches' FFTs take ~0.1 s): a copy of the cached array."""
        key = (tex.model_dump_json(), self.config.sun.model_dump_json())
        cached = self.__dict__.get("_terrain_colour_cache")
        if cached is None or cached[0] != key:
            cached = self._terrain_colour_cache = (key, self._compute_terrain_colours(tex, H))
        return cached[1].copy()

    def _compute_terrain_colours(self, tex: TextureConfig, H: np.ndarray) -> np.ndarray:
        # Per-vertex colour: large-scale patches times baked sun shading.
        T = self.terrain
        col = np.ones(H.shape + (3,))
        if tex.kind == "plain":
            col = col * np.asarray(tex.color_rgb)[None, None]
        elif tex.patch_variation > 0:
            rng = np.random.default_rng(tex.seed + 104729)
            p1 = _spectral_noise(rng, H.shape, T.cell_m, lambda k: np.exp(-((k * tex.patch_scale_m) ** 2)))
            p2 = _spectral_noise(rng, H.shape, T.cell_m, lambda k: np.exp(-((k * 3 * tex.patch_scale_m) ** 2)))
            bright = 1.0 - tex.patch_variation * (0.5 + 0.25 * np.clip(p1, -2, 2))
            tint = 1.0 + 0.5 * tex.patch_variation * np.clip(p2, -2, 2) / 2
            col = bright[..., None] * np.stack([tint, np.ones_like(tint), 2.0 - tint], -1)
        if tex.shading:
            sun = self.sun_ned
            nrm = self._vertex_normals(H)
            shade = self.config.sun.ambient + (1 - self.config.sun.ambient) * np.clip(nrm @ sun, 0, 1)
            col = col * shade[..., None]
        return np.clip(col, 0, 1).reshape(-1, 3)

    def _grass_texture(self, tex: TextureConfig) -> np.ndarray:
        """:func:`_grass_tile` of ``tex``, built once per texture in this process (the renderer and the
        recording both ask for the terrain mesh, and every rendered run of a sweep builds its scene
        anew; ~0.1 s each): read-only, shared. The tile is a function of ``tex`` alone."""
        key = tex.model_dump_json()
        rgb = _GRASS_TILES.get(key)
        if rgb is None:
            rgb = _grass_tile(tex)
            rgb.flags.writeable = False
            if len(_GRASS_TILES) >= 4:
                _GRASS_TILES.pop(next(iter(_GRASS_TILES)))  # the oldest
            _GRASS_TILES[key] = rgb
        return rgb

    def _vertex_normals(self, H: np.ndarray) -> np.ndarray:
        """(n, e, 3) upward unit normals from central differences (for shading only)."""
        gn, ge = np.gradient(H, *self.terrain.cell_m)
        nrm = np.stack([-gn, -ge, -np.ones_like(gn)], -1)
        return nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)

    def _add_skirt(self, pos, faces, col, skirt_m):
        """Quads from every edge vertex out to skirt_m beyond, at the edge heights (= height_m)."""
        T = self.terrain
        n_n, n_e = T.shape
        idx = np.arange(n_n * n_e).reshape(n_n, n_e)
        P, F, C = [pos], [faces], [col]
        nv = pos.shape[0]
        n0, n1, e0, e1 = T.bounds_ne_m
        # edge vertex index rows, their outward offset, walking so that (in, next-in, out) winds up
        edges = [
            (idx[0, :], np.array([-skirt_m, 0.0])),  # south edge, west -> east
            (idx[:, -1], np.array([0.0, skirt_m])),  # east edge, south -> north
            (idx[-1, ::-1], np.array([skirt_m, 0.0])),  # north edge, east -> west
            (idx[::-1, 0], np.array([0.0, -skirt_m])),  # west edge, north -> south
        ]
        for ring, off in edges:
            inner = pos[ring]
            outer = inner.copy()
            outer[:, :2] += off
            k = len(ring)
            out_idx = nv + np.arange(k)
            a, b = ring[:-1], ring[1:]
            c, d = out_idx[:-1], out_idx[1:]
            F.append(np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]))
            P.append(outer)
            C.append(col[ring])
            nv += k
        # Corner squares, at the corner heights.
        corners = [(idx[0, 0], (-1, -1)), (idx[0, -1], (-1, 1)), (idx[-1, -1], (1, 1)), (idx[-1, 0], (1, -1))]
        for ci, (sn, se) in corners:
            p = pos[ci]
            quad = np.array([p, p, p, p], float)
            quad[1, 0] += sn * skirt_m
            quad[2, 0] += sn * skirt_m
            quad[2, 1] += se * skirt_m
            quad[3, 1] += se * skirt_m
            q = nv + np.arange(4)
            F.append(np.array([[q[0], q[1], q[2]], [q[0], q[2], q[3]]]))
            P.append(quad)
            C.append(np.repeat(col[ci][None], 4, 0))
            nv += 4
        pos = np.concatenate(P)
        faces = _fix_up_winding(pos, np.concatenate(F))
        return pos, faces, np.concatenate(C)

    def object_meshes(self) -> list[MeshData]:
        """Distractors and occluders as face-coloured meshes with baked sun shading (built once per
        scene: the renderer, the recording and the ray caster all ask; each call gets its own arrays)."""
        key = (self.config.sun.model_dump_json(), tuple(o.model_dump_json() for o in self.objects))
        cached = self.__dict__.get("_object_mesh_cache")
        if cached is None or cached[0] != key:
            cached = self._object_mesh_cache = (key, self._build_object_meshes())
        return [
            MeshData(
                m.name,
                *(None if a is None else a.copy() for a in (m.positions_ned_m, m.faces, m.vertex_rgb, m.face_rgb, m.uv, m.texture_rgb)),
            )
            for m in cached[1]
        ]

    def _build_object_meshes(self) -> list[MeshData]:
        out = []
        sun, amb = self.sun_ned, self.config.sun.ambient
        for k, o in enumerate(self.objects):
            base = np.asarray(o.color_rgb if o.color_rgb is not None else _DEFAULT_COLOR[o.kind], float)
            L, W, Hh = o.size_m
            parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
            if o.kind == "box":
                v, f = _box((L, W, Hh))
                parts.append((v, f, base))
            elif o.kind == "building":
                v, f = _box((L, W, Hh))
                parts.append((v, f, base))
                vr, fr = _box((L * 1.04, W * 1.04, 0.25), z_from=-Hh)
                parts.append((vr, fr, np.array(o.roof_rgb if o.roof_rgb is not None else DEFAULT_ROOF_RGB)))
            elif o.kind == "hedge":
                v, f = _box((L, W, Hh))
                parts.append((v, f, base))
            elif o.kind == "cylinder":
                v, f = _prism(L, W, Hh, 1.0)
                parts.append((v, f, base))
            elif o.kind == "tree":
                trunk_h = 0.3 * Hh
                v, f = _prism(0.12 * L, 0.12 * W, trunk_h + 0.2, 1.0, sides=6)
                parts.append((v, f, np.array([0.30, 0.22, 0.14])))
                v, f = _prism(L, W, Hh - trunk_h, 0.0, z_from=-trunk_h, sides=10)
                parts.append((v, f, base))
            elif o.kind == "tarp":
                out.append(self._draped_quad(f"tarp{k}", o.north_m, o.east_m, (L, W), o.yaw_deg, base, 0.02, 5))
                continue
            yaw = np.radians(o.yaw_deg)
            R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
            # Sink the base to the lowest ground under the footprint so nothing floats on a slope.
            r = 0.5 * max(L, W)
            g = self.terrain.height_m(o.north_m + r * np.array([0, 1, -1, 0, 0]), o.east_m + r * np.array([0, 0, 0, 1, -1]))
            z0 = -float(g.min())
            P, Fs, Cs, nv = [], [], [], 0
            for v, f, c in parts:
                w = v @ R.T + np.array([o.north_m, o.east_m, z0])
                tri = w[f]  # unshared vertices: flat colour per face
                P.append(tri.reshape(-1, 3))
                Fs.append(nv + np.arange(3 * len(f)).reshape(-1, 3))
                Cs.append(np.clip(c[None] * _lambert(w, f, sun, amb)[:, None], 0, 1))
                nv += 3 * len(f)
            out.append(
                MeshData(
                    f"{o.kind}{k}",
                    np.concatenate(P).astype(np.float32),
                    np.concatenate(Fs).astype(np.uint32),
                    face_rgb=np.concatenate(Cs).astype(np.float32),
                )
            )
        return out

    def _draped_quad(self, name, north_m, east_m, size_lw, yaw_deg, rgb, lift_m, grid_n) -> MeshData:
        pos, faces = _draped_grid(self.terrain, north_m, east_m, size_lw, yaw_deg, lift_m, grid_n)
        col = np.repeat(np.asarray(rgb, np.float32)[None], pos.shape[0], 0)
        return MeshData(name, pos.astype(np.float32), faces.astype(np.uint32), vertex_rgb=col)

    def target_mesh(self, offset_ned_m=None) -> MeshData:
        """The cloth draped on the terrain where the scene puts it; ``offset_ned_m`` (3,) m: moved by that
        north/east and draped again there (a moving target), in the coordinates of a mesh node posed at
        ``offset_ned_m`` (world = vertex + offset: each vertex's north/east stay the static one's, its down
        is the terrain's under it less the offset's). On flat ground, with the offset's down 0, the
        vertices are the static ones exactly."""
        t = self.config.target
        m = self._draped_quad("target", t.north_m, t.east_m, t.size_lw_m, t.yaw_deg, t.color_rgb, t.lift_m, t.grid_n)
        if offset_ned_m is None:
            return m
        off = np.asarray(offset_ned_m, float).reshape(3)
        pos, _ = _draped_grid(self.terrain, t.north_m, t.east_m, t.size_lw_m, t.yaw_deg, t.lift_m, t.grid_n)
        pos[:, 2] = -np.asarray(self.terrain.height_m(pos[:, 0] + off[0], pos[:, 1] + off[1]), float) - t.lift_m - off[2]
        return dataclasses.replace(m, positions_ned_m=pos.astype(np.float32))


def _fix_up_winding(pos: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Wind every triangle of a height field so that its normal points up (-down)."""
    p0, p1, p2 = pos[faces[:, 0]], pos[faces[:, 1]], pos[faces[:, 2]]
    nz = np.cross(p1 - p0, p2 - p0)[:, 2]
    faces = faces.copy()
    down = nz > 0
    faces[down] = faces[down][:, ::-1]
    return faces


def _draped_grid(terrain: Terrain, north_m, east_m, size_lw, yaw_deg, lift_m, grid_n):
    """A grid_n x grid_n rectangle centred at (north, east), length along yaw, lying on the terrain."""
    L, W = size_lw
    s = np.linspace(-0.5, 0.5, grid_n)
    a, b = np.meshgrid(s * L, s * W, indexing="ij")
    yaw = np.radians(yaw_deg)
    n = north_m + a * np.cos(yaw) - b * np.sin(yaw)
    e = east_m + a * np.sin(yaw) + b * np.cos(yaw)
    d = -terrain.height_m(n, e) - lift_m
    pos = np.stack([n, e, d], -1).reshape(-1, 3)
    faces = _fix_up_winding(pos, _grid_faces(grid_n, grid_n).astype(np.int64))
    return pos, faces


class Target:
    """The red cloth: ``center_ned_m`` (3,) (on the cloth, ``lift_m`` above the ground),
    ``size_m`` (length, width), ``yaw_deg``, ``color_rgb``, ``corners_ned_m`` (4, 3)."""

    def __init__(self, scene: Scene, cfg: TargetConfig):
        self.config = cfg
        self.size_m = cfg.size_lw_m
        self.yaw_deg = float(cfg.yaw_deg)
        self.color_rgb = tuple(float(c) for c in cfg.color_rgb)
        ground = float(scene.terrain.height_m(cfg.north_m, cfg.east_m))
        self.ground_down_m = -ground
        self.center_ned_m = np.array([cfg.north_m, cfg.east_m, -ground - cfg.lift_m])
        L, W = self.size_m
        yaw = np.radians(self.yaw_deg)
        ab = np.array([[L, W], [L, -W], [-L, -W], [-L, W]]) / 2
        n = cfg.north_m + ab[:, 0] * np.cos(yaw) - ab[:, 1] * np.sin(yaw)
        e = cfg.east_m + ab[:, 0] * np.sin(yaw) + ab[:, 1] * np.cos(yaw)
        self.corners_ned_m = np.stack([n, e, -scene.terrain.height_m(n, e) - cfg.lift_m], -1)

    def __repr__(self) -> str:
        c = self.center_ned_m
        return f"Target(center_ned_m=[{c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}], size_m={self.size_m}, yaw_deg={self.yaw_deg})"
