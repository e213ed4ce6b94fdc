"""Rural structure of a scene: fields, roads, a farmstead, hedgerows, tree lines and ponds.

:func:`build_layout` lays the landscape out from the scene file's ``landscape:`` section
(:class:`sim.scene.config.LandscapeConfig`), every draw from generators seeded by it:

- fields: the terrain grid is split into convex polygons (binary space partition). The first
  cuts are the paved roads, straight through the scene; every piece larger than
  ``fields.size_m`` is then cut across its longer extent (along the pattern's direction or
  across it, turned by up to ``angle_jitter_deg``) at 30-70 % of that extent. A cut is a dirt
  track (``roads.track_fraction`` of the long ones), a hedgerow (``hedges.fraction`` of the
  others) or a plain boundary; every boundary carries a grass strip ``fields.margin_m`` wide on
  each side. Each field gets a crop (``fields.crops`` weights), its rows along its longer side;
- a farmstead beside a paved road (a yard with a house, a barn, a shed and a silo), ponds with
  a rim of reeds and trees, trees along the paved roads, hedgerow boxes (kind ``hedge``) and
  hedgerow trees: :class:`sim.scene.config.ObjectConfig` objects appended to the scene's.
  No object stands within ``keep_clear_m`` of the target (the objects are dropped, the layout
  stays); the layout itself is anchored at the terrain grid's centre, so a scenario that moves
  the cloth keeps the same fields and roads.

:func:`landscape_texture` draws the layout into one (H, W, 3) uint8 image over the whole grid
(``texture_px_m`` per texel; row 0 the north edge, column 0 the west edge), which the terrain
mesh maps once (not repeated): crop colours of the ``season`` with their rows, tramlines and
mowing stripes, soil, asphalt with a dashed centre line, tracks with ruts and a grass middle,
gravel, water, and the objects' shadows for the scene's sun (``shadow_strength``). The colours
are never red: every texel has G >= 0.6 R, far from the detector's red bands
(tests/test_landscape.py checks the detector's colour test on the whole image).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from sim.scene.config import LandscapeConfig, ObjectConfig, RGB

# --- crops and ground colours ------------------------------------------------------------


@dataclass(frozen=True)
class Crop:
    """One crop's look: canopy colours at season 0 (spring), 0.5 (early summer) and 1 (harvest),
    the soil between its rows, the rows (spacing, contrast by season), tramlines, mowing stripes."""

    canopy: tuple[RGB, RGB, RGB]
    soil: RGB
    row_m: float
    row_contrast: tuple[float, float, float]
    tram_m: float = 0.0  # tramline spacing (0: none): two wheel tracks 1.8 m apart
    stripe_m: float = 0.0  # mowing stripes (0: none)
    stripe_contrast: float = 0.0
    grain: float = 0.10  # pixel-scale brightness noise


_SOIL = (0.45, 0.37, 0.27)
CROPS: dict[str, Crop] = {
    "wheat": Crop(((0.30, 0.50, 0.20), (0.44, 0.55, 0.22), (0.78, 0.68, 0.40)), _SOIL, 0.5, (0.30, 0.06, 0.04), tram_m=20.0),
    "barley": Crop(((0.34, 0.52, 0.22), (0.56, 0.60, 0.30), (0.82, 0.76, 0.52)), _SOIL, 0.5, (0.30, 0.06, 0.04), tram_m=18.0),
    "maize": Crop(((0.34, 0.46, 0.22), (0.22, 0.40, 0.14), (0.34, 0.44, 0.18)), (0.48, 0.39, 0.28), 0.75, (0.80, 0.40, 0.12)),
    "rapeseed": Crop(((0.30, 0.48, 0.18), (0.84, 0.79, 0.22), (0.45, 0.44, 0.24)), _SOIL, 0.45, (0.25, 0.05, 0.05), tram_m=24.0),
    "grass": Crop(((0.32, 0.52, 0.20), (0.30, 0.50, 0.18), (0.42, 0.50, 0.22)), (0.36, 0.44, 0.20), 1.0, (0.0, 0.0, 0.0),
                  stripe_m=5.0, stripe_contrast=0.07, grain=0.12),
    "ploughed": Crop(((0.47, 0.38, 0.28), (0.44, 0.36, 0.26), (0.49, 0.40, 0.29)), (0.33, 0.27, 0.20), 0.6, (0.55, 0.55, 0.55),
                     grain=0.12),
    "beet": Crop(((0.42, 0.38, 0.27), (0.22, 0.40, 0.17), (0.25, 0.42, 0.19)), (0.46, 0.38, 0.28), 0.5, (0.85, 0.30, 0.10)),
}  # aligned by hand # fmt: skip

# Ground classes of the label image (fields carry their index in a second image).
FIELD, MARGIN, HEDGE_BASE, TRACK, TRACK_GRASS, RUT, VERGE, PAVED, LINE, YARD, RIM, WATER = range(12)
CLASS_RGB = np.array(
    [
        (0.0, 0.0, 0.0),  # FIELD: per field
        (0.33, 0.47, 0.21),  # MARGIN: grass strip
        (0.22, 0.31, 0.15),  # HEDGE_BASE: shaded ground under a hedgerow
        (0.57, 0.49, 0.38),  # TRACK: packed earth
        (0.36, 0.46, 0.22),  # TRACK_GRASS: the track's middle
        (0.46, 0.39, 0.30),  # RUT
        (0.38, 0.48, 0.24),  # VERGE
        (0.33, 0.33, 0.34),  # PAVED: asphalt
        (0.74, 0.74, 0.70),  # LINE: centre line paint
        (0.55, 0.53, 0.49),  # YARD: gravel and concrete
        (0.36, 0.41, 0.22),  # RIM: reeds and mud
        (0.13, 0.20, 0.22),  # WATER
    ],
    np.float32,
)
CLASS_GRAIN = np.array([0.0, 0.12, 0.14, 0.08, 0.12, 0.08, 0.12, 0.05, 0.03, 0.07, 0.14, 0.03], np.float32)
CLASS_MID = np.array([0.0, 0.06, 0.08, 0.06, 0.06, 0.05, 0.06, 0.04, 0.02, 0.06, 0.08, 0.05], np.float32)

ROOF_RGB: tuple[RGB, ...] = ((0.36, 0.36, 0.38), (0.48, 0.30, 0.24), (0.30, 0.36, 0.31), (0.56, 0.54, 0.50))
WALL_RGB: tuple[RGB, ...] = ((0.70, 0.67, 0.60), (0.55, 0.50, 0.42), (0.62, 0.60, 0.56))
TREE_RGB: RGB = (0.14, 0.28, 0.11)

LAYOUT_VERSION = 1  # part of the map cache's key: bump when the layout or the texture changes

# --- layout --------------------------------------------------------------------------------


@dataclass
class FieldPatch:
    """A field: convex polygon (K, 2) of (north, east) m, its crop and its rows' direction."""

    polygon_ne_m: np.ndarray
    crop: str
    row_deg: float  # direction of the rows, clockwise from north
    brightness: float = 1.0
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    phase: float = 0.0


@dataclass
class Road:
    kind: str  # "paved" or "track"
    line_ne_m: np.ndarray  # (2, 2): its two ends
    width_m: float


@dataclass
class Layout:
    """What :func:`build_layout` made: the ground (fields, boundaries, roads, yards, ponds) and the objects."""

    bounds_ne_m: tuple[float, float, float, float]
    fields: list[FieldPatch] = field(default_factory=list)
    boundaries: list[tuple[np.ndarray, str]] = field(default_factory=list)  # (2, 2) segment, "plain" | "hedge" | "track"
    roads: list[Road] = field(default_factory=list)
    yards: list[np.ndarray] = field(default_factory=list)
    ponds: list[np.ndarray] = field(default_factory=list)
    hedges: list[np.ndarray] = field(default_factory=list)  # (2, 2) segments with a hedgerow
    objects: list[ObjectConfig] = field(default_factory=list)


def _unit(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([np.cos(a), np.sin(a)])  # (north, east): clockwise from north


def _clip(poly: np.ndarray, p0: np.ndarray, nrm: np.ndarray) -> np.ndarray:
    """The part of convex polygon ``poly`` (K, 2) where (x - p0) . nrm >= 0 (Sutherland-Hodgman)."""
    s = (poly - p0) @ nrm
    out = []
    k = len(poly)
    for i in range(k):
        a, b, sa, sb = poly[i], poly[(i + 1) % k], s[i], s[(i + 1) % k]
        if sa >= 0:
            out.append(a)
        if (sa >= 0) != (sb >= 0):
            out.append(a + (b - a) * (sa / (sa - sb)))
    return np.array(out) if len(out) >= 3 else np.zeros((0, 2))


def _chord(poly: np.ndarray, p0: np.ndarray, d: np.ndarray) -> Optional[np.ndarray]:
    """(2, 2) ends of the line p0 + t d inside convex ``poly``, or None."""
    nrm = np.array([-d[1], d[0]])
    s = (poly - p0) @ nrm
    pts = []
    k = len(poly)
    for i in range(k):
        a, b, sa, sb = poly[i], poly[(i + 1) % k], s[i], s[(i + 1) % k]
        if (sa >= 0) != (sb >= 0):
            pts.append(a + (b - a) * (sa / (sa - sb)))
    if len(pts) < 2:
        return None
    pts_a = np.array(pts)
    t = (pts_a - p0) @ d
    return np.array([pts_a[np.argmin(t)], pts_a[np.argmax(t)]])


def _area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _seg_dist(p: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Distance of points p (..., 2) from segment seg (2, 2)."""
    a, b = seg
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _inside(p: np.ndarray, poly: np.ndarray) -> bool:
    """Point in convex or star-shaped-about-its-mean polygon (even-odd rule)."""
    x, y = float(p[0]), float(p[1])
    inside = False
    k = len(poly)
    for i in range(k):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % k]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


class _Builder:
    def __init__(self, cfg: LandscapeConfig, bounds: tuple[float, float, float, float], target_ne, height_m):
        self.cfg = cfg
        self.bounds = bounds
        self.target = np.asarray(target_ne, float)
        self.anchor = np.array([0.5 * (bounds[0] + bounds[1]), 0.5 * (bounds[2] + bounds[3])])
        self.height_m = height_m
        self.rng = np.random.default_rng([cfg.seed, 0x1A2D])
        n0, n1, e0, e1 = bounds
        self.rect = np.array([[n0, e0], [n1, e0], [n1, e1], [n0, e1]], float)
        fc = cfg.fields
        self.theta = float(fc.orientation_deg) if fc.orientation_deg is not None else float(self.rng.uniform(0.0, 90.0))
        self.out = Layout(bounds)

    # -- fields and roads --
    def build(self) -> Layout:
        polys = [self.rect]
        cfg, rng = self.cfg, self.rng
        span = min(self.bounds[1] - self.bounds[0], self.bounds[3] - self.bounds[2])
        for i in range(cfg.roads.paved):
            d = _unit(self.theta + (90.0 if i % 2 else 0.0) + rng.uniform(-5.0, 5.0))
            nrm = np.array([-d[1], d[0]])
            lo = cfg.roads.paved_clear_m
            hi = max(lo, 0.3 * span)
            off = rng.uniform(lo, hi) * (1 if rng.random() < 0.5 else -1)
            p0 = self.anchor + off * nrm
            chord = _chord(self.rect, p0, d)
            if chord is None:
                continue
            self.out.roads.append(Road("paved", chord, cfg.roads.paved_width_m))
            nxt = []
            for p in polys:
                a, b = _clip(p, p0, nrm), _clip(p, p0, -nrm)
                nxt += [q for q in (a, b) if len(q)]
            polys = nxt
        leaves: list[np.ndarray] = []
        stack = list(polys)
        while stack:
            p = stack.pop()
            parts = self._split(p)
            if parts is None:
                leaves.append(p)
            else:
                stack += parts
        for p in leaves:
            self.out.fields.append(self._field(p))
        self._farmsteads()
        self._ponds()
        self._tree_lines()
        self._hedges()
        return self.out

    def _split(self, p: np.ndarray) -> Optional[list[np.ndarray]]:
        fc, rng = self.cfg.fields, self.rng
        lo, hi = fc.size_m
        u, v = _unit(self.theta), _unit(self.theta + 90.0)
        ext_u, ext_v = np.ptp(p @ u), np.ptp(p @ v)
        axis, ext = (u, ext_u) if ext_u >= ext_v else (v, ext_v)
        if ext <= lo * 1.6 or (ext <= hi and rng.random() < 0.45):
            return None
        other = v if axis is u else u
        jit = rng.uniform(-fc.angle_jitter_deg, fc.angle_jitter_deg)
        ang = np.degrees(np.arctan2(other[1], other[0])) + jit
        d = _unit(ang)
        nrm = np.array([-d[1], d[0]])
        t = (p @ axis).min() + rng.uniform(0.3, 0.7) * ext
        p0 = p.mean(axis=0) + (t - p.mean(axis=0) @ axis) * axis
        a, b = _clip(p, p0, nrm), _clip(p, p0, -nrm)
        if not len(a) or not len(b) or min(np.ptp(a @ axis), np.ptp(b @ axis)) < 0.5 * lo:
            return None
        chord = _chord(p, p0, d)
        if chord is not None:
            length = float(np.linalg.norm(chord[1] - chord[0]))
            r = rng.random()
            kind = "plain"
            if length > 80.0 and r < self.cfg.roads.track_fraction:
                kind = "track"
                self.out.roads.append(Road("track", chord, self.cfg.roads.track_width_m))
            elif rng.random() < self.cfg.hedges.fraction:
                kind = "hedge"
                self.out.hedges.append(chord)
            self.out.boundaries.append((chord, kind))
        return [a, b]

    def _field(self, p: np.ndarray) -> FieldPatch:
        fc, rng = self.cfg.fields, self.rng
        names = sorted(fc.crops)
        w = np.array([fc.crops[n] for n in names], float)
        crop = names[int(rng.choice(len(names), p=w / w.sum()))]
        u, v = _unit(self.theta), _unit(self.theta + 90.0)
        along = self.theta if np.ptp(p @ u) >= np.ptp(p @ v) else self.theta + 90.0
        return FieldPatch(
            p,
            crop,
            float(along + rng.uniform(-3.0, 3.0)),
            float(rng.uniform(0.93, 1.06)),
            tuple(float(x) for x in 1.0 + rng.uniform(-0.03, 0.03, 3)),  # type: ignore[arg-type]
            float(rng.uniform(0.0, 2 * np.pi)),
        )

    # -- objects --
    def _add(self, kind: str, ne, size, yaw_deg: float, color=None, roof=None) -> None:
        ne = np.asarray(ne, float)
        n0, n1, e0, e1 = self.bounds
        r = 0.5 * max(size[0], size[1])
        if not (n0 + r <= ne[0] <= n1 - r and e0 + r <= ne[1] <= e1 - r):
            return
        if np.hypot(*(ne - self.target)) < self.cfg.keep_clear_m + r:
            return
        self.out.objects.append(
            ObjectConfig(
                kind=kind,  # type: ignore[arg-type]
                north_m=float(ne[0]),
                east_m=float(ne[1]),
                size_m=tuple(float(x) for x in size),  # type: ignore[arg-type]
                yaw_deg=float(yaw_deg),
                color_rgb=None if color is None else tuple(float(c) for c in color),  # type: ignore[arg-type]
                roof_rgb=None if roof is None else tuple(float(c) for c in roof),  # type: ignore[arg-type]
            )
        )

    def _tree(self, ne, size=(6.0, 6.0, 10.0)) -> None:
        rng = self.rng
        j = 1.0 + 0.2 * rng.uniform(-1, 1, 3)
        j[1] = j[0]
        col = np.clip(np.asarray(TREE_RGB) * (1 + 0.12 * rng.uniform(-1, 1, 3)), 0, 1)
        self._add("tree", ne, np.asarray(size) * j, float(rng.uniform(0, 360)), col)

    def _road_dist(self, p: np.ndarray) -> np.ndarray:
        """(..., R) distances of points p (..., 2) from every road's centre line."""
        roads = self.out.roads
        if getattr(self, "_road_arrays", (None, -1))[1] != len(roads):
            ab = np.array([r.line_ne_m for r in roads]).reshape(-1, 2, 2)
            self._road_arrays = (ab, len(roads))
        ab = self._road_arrays[0]
        a, v = ab[:, 0], ab[:, 1] - ab[:, 0]
        q = np.asarray(p, float)[..., None, :] - a  # (..., R, 2)
        t = np.clip(np.einsum("...rk,rk->...r", q, v) / np.maximum(np.einsum("rk,rk->r", v, v), 1e-12), 0.0, 1.0)
        return np.linalg.norm(q - t[..., None] * v, axis=-1)

    def _half_widths(self) -> np.ndarray:
        return np.array([0.5 * r.width_m for r in self.out.roads])

    def _clear_of_ground_features(self, ne: np.ndarray, r: float, roads: bool = True) -> bool:
        """Not on a road (its width + r), in a yard or a pond's rim (+ r)."""
        if roads and self.out.roads and np.any(self._road_dist(ne) < self._half_widths() + r):
            return False
        for y in self.out.yards:
            c = y.mean(axis=0)
            if _inside(ne, y) or np.min(np.linalg.norm(y - ne, axis=1)) < r or np.linalg.norm(ne - c) < r:
                return False
        for pnd in self.out.ponds:
            c = pnd.mean(axis=0)
            if np.linalg.norm(ne - c) < np.max(np.linalg.norm(pnd - c, axis=1)) + 2.5 + r:
                return False
        return True

    def _farmsteads(self) -> None:
        fs, rng = self.cfg.farmstead, self.rng
        roads = [r for r in self.out.roads if r.kind == "paved"] or [r for r in self.out.roads if r.kind == "track"]
        n0, n1, e0, e1 = self.bounds
        for _ in range(fs.count):
            for _try in range(60):
                if roads:
                    rd = roads[int(rng.integers(len(roads)))]
                    a, b = rd.line_ne_m
                    d = (b - a) / np.linalg.norm(b - a)
                    base = a + rng.uniform(0.1, 0.9) * (b - a)
                    side = 1.0 if rng.random() < 0.5 else -1.0
                    nrm = side * np.array([-d[1], d[0]])
                    gap = 0.5 * rd.width_m + 2.5
                else:
                    ang = rng.uniform(0, 360)
                    d = _unit(ang)
                    nrm = np.array([-d[1], d[0]])
                    base = np.array([rng.uniform(n0, n1), rng.uniform(e0, e1)])
                    gap = 0.0
                L, W = fs.yard_m
                c = base + nrm * (gap + 0.5 * W)
                yard = np.array([c + sa * 0.5 * L * d + sb * 0.5 * W * nrm for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
                dist = np.linalg.norm(c - self.anchor)
                inside = yard[:, 0].min() > n0 + 5 and yard[:, 0].max() < n1 - 5 and yard[:, 1].min() > e0 + 5 and yard[:, 1].max() < e1 - 5
                if not (fs.distance_m[0] <= dist <= fs.distance_m[1] and inside):
                    continue
                if np.linalg.norm(c - self.target) < self.cfg.keep_clear_m + 0.5 * np.hypot(L, W):
                    continue
                if any(np.linalg.norm(c - y.mean(axis=0)) < 0.5 * np.hypot(L, W) + 0.5 * np.hypot(*fs.yard_m) for y in self.out.yards):
                    continue
                probe = np.vstack([yard, 0.5 * (yard + np.roll(yard, 1, axis=0)), [c]])
                if any(np.min(_seg_dist(probe, r.line_ne_m)) < 0.5 * r.width_m + 0.5 for r in self.out.roads):
                    continue  # a road through the yard
                self.out.yards.append(yard)
                self._buildings(c, d, nrm, L, W)
                break

    def _buildings(self, c, d, nrm, L, W) -> None:
        """A house by the road, a barn and a shed at the back, a silo, garden trees (yard frame: x along
        the road, y away from it, from the yard's centre)."""
        rng = self.rng
        yaw = float(np.degrees(np.arctan2(d[1], d[0])))

        def at(x, y):
            return c + x * d + y * nrm

        def jit(v, s=0.08):
            return np.asarray(v, float) * (1 + s * rng.uniform(-1, 1, len(v)))

        roofs = [ROOF_RGB[i] for i in rng.permutation(len(ROOF_RGB))]
        walls = [WALL_RGB[i] for i in rng.permutation(len(WALL_RGB))]
        j = rng.uniform(-1.5, 1.5, (5, 2))
        # (yard x, y of the centre, size (m), the turn off the road: a few degrees, or 90 deg at times)
        houses = (
            ((-0.5 * L + 9, -0.5 * W + 8), (12.0, 9.0, 6.5), "skew"),  # the house by the road
            ((0.5 * L - 17, 0.5 * W - 9), (28.0, 14.0, 8.0), "skew"),  # the barn at the back
            ((-0.5 * L + 12, 0.5 * W - 6.5), (18.0, 9.0, 5.0), "turn"),  # the shed
        )
        for i, ((x, y), size, turn) in enumerate(houses):
            ne, size_m = at(x + j[i, 0], y + j[i, 1]), jit(size)  # (drawn in this order: size, then the turn)
            dyaw = rng.uniform(-2, 2) if turn == "skew" else 90 * (rng.random() < 0.3)
            self._add("building", ne, size_m, yaw + dyaw, walls[i], roofs[i])
        self._add("cylinder", at(0.5 * L - 5 + j[3, 0], -0.5 * W + 7 + j[3, 1]), jit((5.0, 5.0, 11.0), 0.05), 0.0, (0.62, 0.62, 0.60))
        for k in range(3):
            self._tree(at(-0.5 * L - 4 + 3 * k + j[4, 0], -0.5 * W + 2 + 5 * k), (6.0, 6.0, 9.0))

    def _ponds(self) -> None:
        pc, rng = self.cfg.ponds, self.rng
        n0, n1, e0, e1 = self.bounds
        for _ in range(pc.count):
            for _try in range(80):
                R = rng.uniform(*pc.radius_m)
                c = np.array([rng.uniform(n0 + 2 * R + 10, n1 - 2 * R - 10), rng.uniform(e0 + 2 * R + 10, e1 - 2 * R - 10)])
                dist = np.linalg.norm(c - self.anchor)
                if not (pc.distance_m[0] <= dist <= pc.distance_m[1]):
                    continue
                if np.linalg.norm(c - self.target) < self.cfg.keep_clear_m + R + 5:
                    continue
                if not self._clear_of_ground_features(c, 1.3 * R + 12.0):
                    continue
                phi = np.linspace(0, 2 * np.pi, 48, endpoint=False)
                a1, a2, p1, p2 = rng.uniform(0, 0.16), rng.uniform(0, 0.10), rng.uniform(0, 6.3), rng.uniform(0, 6.3)
                r = R * (1 + a1 * np.sin(2 * phi + p1) + a2 * np.sin(3 * phi + p2))
                self.out.ponds.append(c + np.stack([r * np.cos(phi), r * np.sin(phi)], 1))
                for a in rng.uniform(0, 2 * np.pi, int(rng.integers(3, 7))):
                    rr = R * (1 + a1 * np.sin(2 * a + p1) + a2 * np.sin(3 * a + p2)) + 5.0
                    self._tree(c + rr * np.array([np.cos(a), np.sin(a)]))
                break

    def _tree_lines(self) -> None:
        tl, rng = self.cfg.tree_lines, self.rng
        if tl is None:
            return
        for rd in [r for r in self.out.roads if r.kind == "paved"]:
            a, b = rd.line_ne_m
            length = float(np.linalg.norm(b - a))
            d = (b - a) / length
            nrm = np.array([-d[1], d[0]])
            for side in (-1.0, 1.0):
                off = 0.5 * rd.width_m + 1.0 + 0.5 * tl.size_m[0]
                s = rng.uniform(0, tl.spacing_m)
                while s < length:
                    p = a + s * d + side * off * nrm
                    s += tl.spacing_m * rng.uniform(0.85, 1.15)
                    if rng.random() < tl.gap_fraction:
                        continue
                    near = self._road_dist(p) < self._half_widths() + 0.5 * tl.size_m[0] + 1.0
                    near[self.out.roads.index(rd)] = False  # its own road
                    if near.any():
                        continue
                    if self._clear_of_ground_features(p, 0.5 * tl.size_m[0], roads=False):
                        self._tree(p, tl.size_m)

    def _hedges(self) -> None:
        hc, rng = self.cfg.hedges, self.rng
        for seg in self.out.hedges:
            a, b = seg
            length = float(np.linalg.norm(b - a))
            d = (b - a) / length
            yaw = float(np.degrees(np.arctan2(d[1], d[0])))
            n_seg = max(1, int(round(length / hc.segment_m)))
            step = length / n_seg
            for k in range(n_seg):
                if rng.random() < hc.gap_fraction:
                    continue
                p = a + (k + 0.5) * step * d
                w = hc.width_m * rng.uniform(0.85, 1.15)
                if not self._clear_of_ground_features(p, 0.5 * w + 1.0):
                    continue
                ends = np.array([p - 0.5 * step * d, p + 0.5 * step * d])
                if self.out.roads and np.any(self._road_dist(ends) < self._half_widths() + 1.0):
                    continue  # ends on a road: leave the gate open
                col = np.clip(np.asarray((0.17, 0.30, 0.12)) * (1 + 0.1 * rng.uniform(-1, 1, 3)), 0, 1)
                self._add("hedge", p, (step - 0.6, w, rng.uniform(*hc.height_m)), yaw, col)
            if hc.tree_every_m > 0:
                s = rng.uniform(0.3, 1.0) * hc.tree_every_m
                while s < length - 3.0:
                    p = a + s * d
                    s += hc.tree_every_m * rng.uniform(0.6, 1.4)
                    if self._clear_of_ground_features(p, 4.0):
                        self._tree(p, (7.0, 7.0, 11.0))


def build_layout(cfg: LandscapeConfig, bounds_ne_m, target_ne_m, height_m=None) -> Layout:
    """The landscape of ``cfg`` over the grid ``bounds_ne_m`` (north_min, north_max, east_min, east_max);
    objects keep ``cfg.keep_clear_m`` from ``target_ne_m``."""
    return _Builder(cfg, tuple(float(b) for b in bounds_ne_m), target_ne_m, height_m).build()


# --- texture -------------------------------------------------------------------------------


def crop_look(crop: Crop, season: float) -> tuple[np.ndarray, float]:
    """(canopy RGB (3,), row contrast) of ``crop`` at ``season`` (0..1, piecewise linear over 0, 0.5, 1)."""
    s = float(np.clip(season, 0.0, 1.0))
    k, w = (0, s / 0.5) if s <= 0.5 else (1, (s - 0.5) / 0.5)
    c = (1 - w) * np.asarray(crop.canopy[k]) + w * np.asarray(crop.canopy[k + 1])
    r = (1 - w) * crop.row_contrast[k] + w * crop.row_contrast[k + 1]
    return c, float(r)


def replanted_crops(layout: Layout, cfg: LandscapeConfig) -> list[str]:
    """Each field's crop, with ``fields.replant_fraction`` of them (seeded by ``replant_seed``) sown with
    another crop of the weights (another year's)."""
    fc = cfg.fields
    crops = [f.crop for f in layout.fields]
    if fc.replant_fraction <= 0:
        return crops
    rng = np.random.default_rng([fc.replant_seed, 0x5EED])
    names = sorted(fc.crops)
    w = np.array([fc.crops[n] for n in names], float)
    for i, c in enumerate(crops):
        if rng.random() < fc.replant_fraction:
            ww = np.where(np.array(names) == c, 0.0, w)
            if ww.sum() > 0:
                crops[i] = names[int(rng.choice(len(names), p=ww / ww.sum()))]
    return crops


def _periodic_noise(seed, n: int, px_m: float, scale_m: float) -> np.ndarray:
    """(n, n) float32, zero mean, unit std, periodic, features about ``scale_m`` across."""
    return _noise(np.random.default_rng(seed), (n, n), (n, n), px_m, scale_m)


def _noise(rng: np.random.Generator, shape, big, px_m: float, scale_m: float) -> np.ndarray:
    """``shape`` cropped from a periodic ``big`` Gaussian field with amplitude spectrum exp(-(k scale_m)^2)
    (k in cycles per metre), float32, zero mean and unit std over the crop."""
    kn = np.fft.fftfreq(big[0], d=px_m)[:, None]
    ke = np.fft.rfftfreq(big[1], d=px_m)[None, :]
    amp = np.exp(-((np.hypot(kn, ke) * scale_m) ** 2))
    amp[0, 0] = 0.0
    f = np.fft.irfft2(np.fft.rfft2(rng.standard_normal(big, dtype=np.float32)) * amp, s=big)[: shape[0], : shape[1]]
    f = f.astype(np.float32)
    f -= f.mean()
    sd = f.std()
    return f / sd if sd > 0 else f


class _Raster:
    """World (north, east) -> texel coordinates of the landscape image, for OpenCV's fixed-point drawing."""

    SHIFT = 3

    def __init__(self, bounds, shape):
        self.n1, self.e0 = bounds[1], bounds[2]
        self.px_n = (bounds[1] - bounds[0]) / shape[0]
        self.px_e = (bounds[3] - bounds[2]) / shape[1]

    def pts(self, ne: np.ndarray) -> np.ndarray:
        ne = np.asarray(ne, float).reshape(-1, 2)
        x = (ne[:, 1] - self.e0) / self.px_e - 0.5
        y = (self.n1 - ne[:, 0]) / self.px_n - 0.5
        return np.round(np.stack([x, y], 1) * (1 << self.SHIFT)).astype(np.int32)

    def px(self, metres: float) -> int:
        return max(1, int(round(metres / min(self.px_n, self.px_e))))


def texture_shape(cfg: LandscapeConfig, bounds) -> tuple[int, int]:
    """(rows, columns) of the landscape image over ``bounds``: about ``texture_px_m`` per texel, both
    multiples of 4 (an RGB row of a width not a multiple of 4 would be read sheared by GL's default
    4-byte unpack alignment, which pyrender keeps)."""
    n0, n1, e0, e1 = bounds
    return (4 * max(1, int(round((n1 - n0) / cfg.texture_px_m / 4))), 4 * max(1, int(round((e1 - e0) / cfg.texture_px_m / 4))))


def _shadow_polygons(objects, sun_ned: np.ndarray) -> list[np.ndarray]:
    """Each object's shadow on level ground: the hull of its footprint and of its top's shadow."""
    import cv2

    el = np.arcsin(np.clip(-sun_ned[2], 1e-3, 1.0))
    away = -np.asarray(sun_ned[:2], float)
    nrm = np.linalg.norm(away)
    if nrm < 1e-9:
        return []
    away = away / nrm / np.tan(el)  # ground offset per metre of height
    out = []
    for o in objects:
        if o.kind == "tarp":
            continue
        L, W, H = o.size_m
        yaw = np.radians(o.yaw_deg)
        R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        c = np.array([o.north_m, o.east_m])
        if o.kind in ("tree", "cylinder"):
            a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
            foot = np.stack([0.5 * L * np.cos(a), 0.5 * W * np.sin(a)], 1) @ R.T + c
            if o.kind == "tree":  # the crown: a cone from 0.3 H up
                pts = np.vstack([foot + 0.3 * H * away, [c + H * away], c + np.array([[0.06 * L, 0], [-0.06 * L, 0]])])
            else:
                pts = np.vstack([foot, foot + H * away])
        else:
            foot = np.array([[sa * 0.5 * L, sb * 0.5 * W] for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))]) @ R.T + c
            pts = np.vstack([foot, foot + H * away])
        hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2)
        out.append(hull.astype(float))
    return out


def landscape_texture(
    layout: Layout,
    cfg: LandscapeConfig,
    *,
    season: Optional[float] = None,
    crops: Optional[list[str]] = None,
    objects=(),
    sun_ned: Optional[np.ndarray] = None,
    band_rows: int = 384,
) -> np.ndarray:
    """The landscape image (H, W, 3) uint8 over ``layout.bounds_ne_m`` (row 0 the north edge).

    ``season`` (default ``cfg.season``) picks the crops' colours, ``crops`` each field's crop
    (default :func:`replanted_crops`); ``objects`` cast shadows away from ``sun_ned`` (the unit
    vector towards the sun), darkening the ground by ``cfg.shadow_strength``."""
    import cv2

    season = cfg.season if season is None else season
    crops = replanted_crops(layout, cfg) if crops is None else crops
    bounds = layout.bounds_ne_m
    H, W = texture_shape(cfg, bounds)
    ras = _Raster(bounds, (H, W))
    S = ras.SHIFT
    cls = np.full((H, W), MARGIN, np.uint8)
    fid = np.zeros((H, W), np.uint16)
    for i, f in enumerate(layout.fields):
        p = [ras.pts(f.polygon_ne_m)]
        cv2.fillPoly(fid, p, i + 1, lineType=cv2.LINE_8, shift=S)
        cv2.fillPoly(cls, p, FIELD, lineType=cv2.LINE_8, shift=S)
    margin = ras.px(2.0 * cfg.fields.margin_m)
    if cfg.fields.margin_m > 0:
        for f in layout.fields:
            cv2.polylines(cls, [ras.pts(f.polygon_ne_m)], True, MARGIN, margin, cv2.LINE_8, S)
    for seg in layout.hedges:
        cv2.polylines(cls, [ras.pts(seg)], False, HEDGE_BASE, ras.px(cfg.hedges.width_m + 1.2), cv2.LINE_8, S)
    for rd in (r for r in layout.roads if r.kind == "track"):
        a, b = rd.line_ne_m
        d = (b - a) / np.linalg.norm(b - a)
        nrm = np.array([-d[1], d[0]])
        cv2.polylines(cls, [ras.pts(rd.line_ne_m)], False, TRACK, ras.px(rd.width_m), cv2.LINE_8, S)
        for s in (-0.32, 0.32):
            cv2.polylines(cls, [ras.pts(rd.line_ne_m + s * rd.width_m * nrm)], False, RUT, ras.px(0.16 * rd.width_m), cv2.LINE_8, S)
        cv2.polylines(cls, [ras.pts(rd.line_ne_m)], False, TRACK_GRASS, ras.px(0.2 * rd.width_m), cv2.LINE_8, S)
    for rd in (r for r in layout.roads if r.kind == "paved"):
        cv2.polylines(cls, [ras.pts(rd.line_ne_m)], False, VERGE, ras.px(rd.width_m + 3.0), cv2.LINE_8, S)
        cv2.polylines(cls, [ras.pts(rd.line_ne_m)], False, PAVED, ras.px(rd.width_m), cv2.LINE_8, S)
    for rd in (r for r in layout.roads if r.kind == "paved"):  # the dashes over every road's asphalt
        a, b = rd.line_ne_m
        length = float(np.linalg.norm(b - a))
        d = (b - a) / length
        s = 0.0
        while s < length:
            cv2.polylines(cls, [ras.pts(np.array([a + s * d, a + min(s + 3.0, length) * d]))], False, LINE, ras.px(0.15), cv2.LINE_8, S)
            s += 9.0
    for y in layout.yards:
        cv2.fillPoly(cls, [ras.pts(y)], YARD, cv2.LINE_8, S)
    for pnd in layout.ponds:
        c = pnd.mean(axis=0)
        rim = c + (pnd - c) * (1.0 + 2.5 / np.max(np.linalg.norm(pnd - c, axis=1)))
        cv2.fillPoly(cls, [ras.pts(rim)], RIM, cv2.LINE_8, S)
        cv2.fillPoly(cls, [ras.pts(pnd)], WATER, cv2.LINE_8, S)
    shade = None
    if cfg.shadow_strength > 0 and sun_ned is not None and len(objects):
        shade = np.zeros((H, W), np.uint8)
        for poly in _shadow_polygons(objects, np.asarray(sun_ned, float)):
            cv2.fillConvexPoly(shade, ras.pts(poly), 255, cv2.LINE_AA, S)
        shade = cv2.GaussianBlur(shade, (0, 0), max(0.4 / cfg.texture_px_m, 0.5))

    # the fields: each one's look is a function of the distance across its rows only (a profile),
    # drawn by one affine warp of that profile over the field's box, then masked by its outline
    out = cv2.LUT(cv2.merge([cls, cls, cls]), _class_lut())
    n0, n1, e0, e1 = bounds
    px_n, px_e = (n1 - n0) / H, (e1 - e0) / W
    px_min = min(px_n, px_e)
    for i, (f, name) in enumerate(zip(layout.fields, crops), start=1):
        poly = ras.pts(f.polygon_ne_m) / float(1 << S)
        x0, y0 = (int(np.floor(v)) for v in poly.min(axis=0))
        x1, y1 = (int(np.ceil(v)) + 1 for v in poly.max(axis=0))
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
        if x1 <= x0 or y1 <= y0:
            continue
        a = np.radians(f.row_deg + 90.0)  # across the rows
        pn, pe = np.cos(a), np.sin(a)
        corners = np.array([[y0, x0], [y0, x1], [y1, x0], [y1, x1]], float)
        across = (n1 - (corners[:, 0] + 0.5) * px_n) * pn + (e0 + (corners[:, 1] + 0.5) * px_e) * pe
        a_min, a_max = float(across.min()) - 1.0, float(across.max()) + 1.0
        da = max(0.25 * px_min, (a_max - a_min) / 30000.0)
        prof = _crop_profile(CROPS[name], season, f, a_min + da * np.arange(int(np.ceil((a_max - a_min) / da)) + 2))
        # dst pixel (x, y) of the box -> profile sample u = ((north, east) . (pn, pe) - a_min) / da
        M = np.array(
            [
                [px_e * pe / da, -px_n * pn / da, ((e0 + (x0 + 0.5) * px_e) * pe + (n1 - (y0 + 0.5) * px_n) * pn - a_min) / da],
                [0.0, 0.0, 0.0],
            ]
        )
        warped = cv2.warpAffine(prof, M, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        mask = fid[y0:y1, x0:x1] == i
        mask &= cls[y0:y1, x0:x1] == FIELD
        np.copyto(out[y0:y1, x0:x1], warped, where=mask[..., None])

    # bare patches in the fields (the same every year: soil, drainage), blended towards soil
    spots = _spots(layout, cfg, ras, (H, W))

    # brightness: grain (periodic tile, 0.2 m) and patchiness (over the whole grid, 2-3 m: the crop's
    # vigour, the same every year), by ground class; shadows; 1/128 fixed point
    seed = [cfg.seed, 0x7E47]
    T1 = 1024
    g1 = np.tile(_periodic_noise(seed + [1], T1, cfg.texture_px_m, 0.22), (1, -(-W // T1)))[:, :W]
    coarse = _coarse_noise(seed + [2], (H // 4, W // 4), 4 * px_min, 2.5)
    grain_lut = CLASS_GRAIN.copy()
    grain_lut[FIELD] = 0.10
    lut_g = np.zeros(256, np.float32)
    lut_m = np.zeros(256, np.float32)
    lut_g[: len(grain_lut)], lut_m[: len(CLASS_MID)] = grain_lut, CLASS_MID
    lut_m[FIELD] = 0.11
    k_shade = np.float32(cfg.shadow_strength / 255.0)
    band_rows = max(4, band_rows // 4 * 4)
    soil8 = np.empty((band_rows, W, 3), np.uint8)
    soil8[:] = np.clip(np.asarray(_SPOT_RGB) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    for r0 in range(0, H, band_rows):
        r1 = min(H, r0 + band_rows)
        rows = np.arange(r0, r1)
        c_b = cls[r0:r1]
        if spots is not None:
            a = spots[r0:r1].astype(np.float32) * np.float32(1.0 / 255.0)
            a *= c_b == FIELD
            out[r0:r1] = cv2.blendLinear(out[r0:r1], soil8[: r1 - r0], 1.0 - a, a)
        bright = lut_g[c_b] * np.clip(g1[rows % T1], -2.5, 2.5)
        bright += lut_m[c_b] * np.clip(_upsample4(coarse, r0, r1), -2.5, 2.5)
        bright += 1.0
        if shade is not None:
            bright *= 1.0 - k_shade * shade[r0:r1]
        b8 = np.clip(bright * 128.0 + 0.5, 0, 255).astype(np.uint8)
        out[r0:r1] = cv2.multiply(out[r0:r1], cv2.merge([b8, b8, b8]), scale=1.0 / 128.0)
    return out


_SPOT_RGB = (0.50, 0.41, 0.30)


def _spots(layout: Layout, cfg: LandscapeConfig, ras: "_Raster", shape) -> Optional[np.ndarray]:
    """(H, W) uint8 coverage (255 full) of the bare patches: about 3 per hectare of field, 1-4 m across,
    ragged; None when there are none."""
    import cv2

    rng = np.random.default_rng([cfg.seed, 0x5B07])
    m = np.zeros(shape, np.uint8)
    drawn = False
    for f in layout.fields:
        p = f.polygon_ne_m
        n = rng.poisson(3.0 * _area(p) / 1e4)
        lo, hi = p.min(axis=0), p.max(axis=0)
        for _ in range(int(n)):
            c = rng.uniform(lo, hi)
            if not _inside(c, p):
                continue
            r = rng.uniform(0.6, 2.2) * (1.0 + 0.35 * rng.uniform(-1, 1, 10))
            a = np.linspace(0, 2 * np.pi, 10, endpoint=False) + rng.uniform(0, 0.6)
            poly = c + np.stack([r * np.cos(a), r * np.sin(a)], 1)
            cv2.fillPoly(m, [ras.pts(poly)], int(rng.integers(150, 256)), cv2.LINE_AA, ras.SHIFT)
            drawn = True
    if not drawn:
        return None
    return cv2.GaussianBlur(m, (0, 0), max(0.3 / cfg.texture_px_m, 0.5))


def _fast_len(n: int) -> int:
    """The smallest 2^a 3^b 5^c >= n (a quick FFT size)."""
    best = 1 << max(0, (n - 1).bit_length())
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            m = p35
            while m < n:
                m *= 2
            best = min(best, m)
            p35 *= 3
        p5 *= 5
    return best


def _coarse_noise(seed, shape, px_m: float, scale_m: float) -> np.ndarray:
    """(rows, cols) float32 zero-mean unit-std noise with features about ``scale_m`` across, over the
    whole grid (not periodic over it: a larger periodic field, cropped)."""
    big = (_fast_len(int(shape[0] * 1.25) + 8), _fast_len(int(shape[1] * 1.25) + 8))
    return _noise(np.random.default_rng(seed), shape, big, px_m, scale_m)


def _upsample4(c: np.ndarray, r0: int, r1: int) -> np.ndarray:
    """Rows r0..r1 (multiples of 4, but r1 at the end) of ``c`` bilinearly upsampled x4, as
    ``cv2.resize`` of the whole array would give them (pixel centres aligned)."""
    import cv2

    a, b = r0 // 4, -(-r1 // 4)
    block = np.pad(c, ((1, 1), (0, 0)), mode="edge")[a : b + 2]  # rows a-1 .. b of c
    up = cv2.resize(block, (4 * c.shape[1], 4 * block.shape[0]), interpolation=cv2.INTER_LINEAR)
    return up[4 + (r0 - 4 * a) : 4 + (r1 - 4 * a)]


def _class_lut() -> np.ndarray:
    lut = np.zeros((256, 1, 3), np.uint8)
    lut[: len(CLASS_RGB), 0] = np.clip(CLASS_RGB * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return lut


def _crop_profile(crop: Crop, season: float, f: FieldPatch, a: np.ndarray) -> np.ndarray:
    """(1, K, 3) uint8: the field's colour at the distances ``a`` (m) across its rows."""
    canopy, rc = crop_look(crop, season)
    canopy = np.clip(canopy * f.brightness * np.asarray(f.tint), 0, 1)
    soil = np.asarray(crop.soil) * f.brightness
    wave = 0.5 + 0.5 * np.cos(2 * np.pi * a / crop.row_m + f.phase)
    col = canopy[None] + (soil - canopy)[None] * (rc * (1.0 - wave))[:, None]
    if crop.tram_m > 0:
        d = np.mod(a + 3.0 * f.phase, crop.tram_m) - 0.5 * crop.tram_m
        wheel = np.abs(np.abs(d) - 0.9) < 0.25
        col[wheel] = 0.35 * col[wheel] + 0.62 * soil
    if crop.stripe_m > 0:
        col *= (1.0 + crop.stripe_contrast * np.sign(np.cos(np.pi * a / crop.stripe_m)))[:, None]
    return np.clip(col * 255.0 + 0.5, 0, 255).astype(np.uint8)[None]
