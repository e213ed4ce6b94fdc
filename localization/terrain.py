"""The line of sight against a height map: exact ray / triangulated-terrain intersection.

Over hilly terrain the thesis's flat-ground assumption (eq. 3.13) breaks; the
ground station instead intersects each pixel's ray with a height map.

:class:`HeightGrid` is a regular grid of altitudes (m, up positive; NED down =
-height) triangulated exactly as the simulator's terrain
(``sim.scene.terrain.Terrain``): cell (i, j) (i north index, j east index) is
split along its diagonal from vertex (i, j) to (i+1, j+1). With u, v the
fractional north, east offsets inside the cell, the triangle u >= v spans
vertices (i,j), (i+1,j), (i+1,j+1) and the triangle u < v spans (i,j),
(i,j+1), (i+1,j+1); the surface is linear on each.

:func:`intersect_ray` walks the cells under the ray's horizontal projection in
order (a 2-D DDA over the grid lines it crosses) and intersects both triangles
of every cell exactly, so no crossing is missed however steep or thin the
relief. Only the part of the ray whose altitude is within the map's height
range is walked.

This module is pure numpy/scipy: it must not import ``sim``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Union

import numpy as np

__all__ = ["HeightGrid", "TerrainStatus", "TerrainHit", "intersect_ray"]

# Barycentric slack (in cell units) of the point-in-triangle test: a hit exactly on a
# shared edge or vertex must be found from either side despite rounding.
_EDGE_TOL = 1e-10


def _axis(a, name: str) -> tuple[np.ndarray, float]:
    a = np.array(a, dtype=float)
    if a.ndim != 1 or a.size < 2:
        raise ValueError(f"{name} must be a 1-D axis of at least 2 values (m), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    step = float(a[1] - a[0])
    d = np.diff(a)
    if not np.all(d > 0):
        raise ValueError(f"{name} must be strictly increasing")
    if np.max(np.abs(d - step)) > 1e-9 * max(step, np.max(np.abs(a))):
        raise ValueError(f"{name} must be a regular grid axis (equal spacing); resample irregular maps first")
    a.setflags(write=False)
    return a, step


@dataclass(frozen=True, eq=False)
class HeightGrid:
    """Regular height map: ``heights_m[i, j]`` (m, altitude, up positive) at ``north_m[i]``, ``east_m[j]``.

    ``north_m`` (n,) and ``east_m`` (m,) are strictly increasing, evenly spaced
    axes (m, world NED); ``heights_m`` is (n, m) and finite. Arrays are copied
    and made read-only.
    """

    north_m: np.ndarray
    east_m: np.ndarray
    heights_m: np.ndarray

    def __post_init__(self) -> None:
        n, dn = _axis(self.north_m, "north_m")
        e, de = _axis(self.east_m, "east_m")
        h = np.array(self.heights_m, dtype=float)
        if h.shape != (n.size, e.size):
            raise ValueError(f"heights_m must be (len(north_m), len(east_m)) = {(n.size, e.size)}, got {h.shape}")
        if not np.all(np.isfinite(h)):
            raise ValueError("heights_m must be finite (fill holes in the map before use)")
        h.setflags(write=False)
        object.__setattr__(self, "north_m", n)
        object.__setattr__(self, "east_m", e)
        object.__setattr__(self, "heights_m", h)
        object.__setattr__(self, "_cell", (dn, de))

    # -- properties --
    @property
    def cell_m(self) -> tuple[float, float]:
        """(north, east) grid spacing, m."""
        return self._cell  # type: ignore[attr-defined]

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights_m.shape

    @property
    def bounds_ne_m(self) -> tuple[float, float, float, float]:
        """(north_min, north_max, east_min, east_max), m."""
        return (float(self.north_m[0]), float(self.north_m[-1]), float(self.east_m[0]), float(self.east_m[-1]))

    # -- construction --
    @classmethod
    def from_flat(cls, bounds_ne_m, cell_m: Union[float, tuple[float, float]], height_m: float = 0.0) -> "HeightGrid":
        """Flat map at altitude ``height_m`` (m) from ``bounds_ne_m`` = (north_min, north_max, east_min, east_max).

        The axes start at the minimum bounds and step ``cell_m`` (scalar or
        (north, east), m); they reach or just pass the maximum bounds.
        """
        n0, n1, e0, e1 = (float(b) for b in bounds_ne_m)
        dn, de = np.broadcast_to(np.asarray(cell_m, float), (2,))
        if not (dn > 0 and de > 0):
            raise ValueError(f"cell_m must be > 0, got {cell_m}")
        if not (n1 > n0 and e1 > e0):
            raise ValueError(f"bounds_ne_m must be (north_min, north_max, east_min, east_max) with max > min, got {bounds_ne_m}")
        kn = int(np.ceil((n1 - n0) / dn - 1e-9)) + 1
        ke = int(np.ceil((e1 - e0) / de - 1e-9)) + 1
        north, east = n0 + dn * np.arange(kn), e0 + de * np.arange(ke)
        return cls(north, east, np.full((kn, ke), float(height_m)))

    # -- queries --
    def _interp(self, fi: np.ndarray, fj: np.ndarray) -> np.ndarray:
        """Height at fractional grid indices (fi north, fj east), both inside [0, n-1] x [0, m-1]."""
        H = self.heights_m
        i = np.clip(np.floor(fi).astype(np.int64), 0, H.shape[0] - 2)
        j = np.clip(np.floor(fj).astype(np.int64), 0, H.shape[1] - 2)
        u, v = fi - i, fj - j
        ha, hb, hc, hd = H[i, j], H[i + 1, j], H[i, j + 1], H[i + 1, j + 1]
        lower = ha + u * (hb - ha) + v * (hd - hb)  # u >= v: (i,j), (i+1,j), (i+1,j+1)
        upper = ha + v * (hc - ha) + u * (hd - hc)  # u < v: (i,j), (i,j+1), (i+1,j+1)
        return np.where(u >= v, lower, upper)

    def height_m(self, north_m, east_m, *, clamp: bool = False) -> np.ndarray:
        """Altitude (m) of the triangulated surface at (north, east) m; any broadcastable shapes.

        Points on the grid's edge are inside. Outside the grid's horizontal
        extent (or for NaN input) the result is NaN, unless ``clamp=True``: then
        the coordinates are clamped to the grid, i.e. the edge heights extend
        outwards, exactly as the simulator's ``Scene.height_m``.
        """
        n, e = np.broadcast_arrays(np.asarray(north_m, float), np.asarray(east_m, float))
        n0, n1, e0, e1 = self.bounds_ne_m
        dn, de = self.cell_m
        if clamp:
            n, e = np.clip(n, n0, n1), np.clip(e, e0, e1)
        inside = (n >= n0) & (n <= n1) & (e >= e0) & (e <= e1)  # False for NaN
        fi = np.where(inside, (n - n0) / dn, 0.0)
        fj = np.where(inside, (e - e0) / de, 0.0)
        return np.where(inside, self._interp(fi, fj), np.nan)

    # -- derived maps --
    def resampled(self, cell_m: Union[float, tuple[float, float]]) -> "HeightGrid":
        """This surface sampled on a regular grid of spacing ``cell_m`` (scalar or (north, east), m).

        The new axes start at this grid's south-west corner and stay inside its
        extent (the last row/column may stop short of the far edge by less than
        one new cell). Each new vertex takes the height of this triangulation
        there, so coarser maps lose relief between vertices, like a real
        coarse DEM; resampling at the original spacing returns the same grid.
        """
        dn_new, de_new = (float(c) for c in np.broadcast_to(np.asarray(cell_m, float), (2,)))
        if not (dn_new > 0 and de_new > 0):
            raise ValueError(f"cell_m must be > 0, got {cell_m}")
        dn, de = self.cell_m
        axes = []
        for axis_old, step_old, step_new in ((self.north_m, dn, dn_new), (self.east_m, de, de_new)):
            span = (axis_old.size - 1) * step_old
            k = int(np.floor(span / step_new + 1e-9)) + 1
            if k < 2:
                raise ValueError(f"cell_m {step_new} m exceeds the map's extent {span} m: use a smaller cell")
            f = np.minimum(np.arange(k) * (step_new / step_old), axis_old.size - 1)
            # New vertices that coincide with old ones (to rounding) are snapped onto them, so an
            # integer-multiple spacing reproduces the old axes and heights bit for bit.
            idx = np.round(f)
            snap = np.abs(f - idx) < 1e-9
            f = np.where(snap, idx, f)
            pos = np.where(snap, axis_old[idx.astype(np.int64)], axis_old[0] + f * step_old)
            axes.append((f, pos, snap))
        (fi, north, snap_i), (fj, east, snap_j) = axes
        FI, FJ = np.meshgrid(fi, fj, indexing="ij")
        heights = self._interp(FI, FJ)
        on_vertex = snap_i[:, None] & snap_j[None, :]  # copy, rather than interpolate, shared vertices
        heights[on_vertex] = self.heights_m[FI[on_vertex].astype(np.int64), FJ[on_vertex].astype(np.int64)]
        return HeightGrid(north, east, heights)

    def with_height_error(
        self,
        rng: np.random.Generator,
        sigma_m: float,
        correlation_m: float = 0.0,
        bias_m: float = 0.0,
    ) -> "HeightGrid":
        """The same map with Gaussian height errors: ``heights + bias_m + sigma_m * z``.

        ``z`` is white noise (``correlation_m = 0``) or white noise smoothed by
        a Gaussian kernel of standard deviation ``correlation_m`` (m) (its
        autocorrelation is then ``exp(-r^2 / (4 correlation_m^2))``). ``z`` is
        standardised to zero sample mean and unit sample std over the grid, so
        the error field has exactly mean ``bias_m`` and std ``sigma_m``: a
        smooth field's random offset is what ``bias_m`` models. Draws come from
        ``rng`` only, so a given seed reproduces the map.
        """
        if not sigma_m >= 0.0:
            raise ValueError(f"sigma_m must be >= 0 m, got {sigma_m}")
        if not correlation_m >= 0.0:
            raise ValueError(f"correlation_m must be >= 0 m, got {correlation_m}")
        if not np.isfinite(bias_m):
            raise ValueError(f"bias_m must be finite, got {bias_m}")
        z = rng.standard_normal(self.shape)
        if correlation_m > 0.0:
            dn, de = self.cell_m
            from scipy.ndimage import gaussian_filter  # (lazy: scipy.ndimage costs ~0.1-0.3 s to import)

            z = gaussian_filter(z, sigma=(correlation_m / dn, correlation_m / de), mode="reflect")
        z = z - z.mean()
        s = z.std()
        z = z / s if s > 0 else z
        return HeightGrid(self.north_m, self.east_m, self.heights_m + bias_m + sigma_m * z)


class TerrainStatus(IntEnum):
    """Outcome of :func:`intersect_ray` per ray (codes shared with ``geometry.RayStatus`` where they mean the same).

    - OK: the first crossing of the ray with the triangulated surface, inside the map.
    - NON_FINITE: a NaN/inf in the origin or direction, or a zero direction.
    - SKY: no crossing, and the ray climbs or stays level above the map's
      highest vertex while still over the map (it can meet no terrain as high
      as the map's; includes straight-up rays).
    - ORIGIN_BELOW: the origin is over the map at or below the surface.
    - LEFT_MAP: the ray is not over the map before it could meet the terrain:
      the origin is outside the grid's horizontal extent, or the ray leaves that
      extent with no crossing while not yet above the map's highest vertex
      (descending, or level/climbing but still within the height range). Never
      guessed: the terrain beyond the map is unknown.
    """

    OK = 0
    NON_FINITE = 1
    SKY = 2
    ORIGIN_BELOW = 3
    LEFT_MAP = 4


@dataclass(frozen=True, eq=False)
class TerrainHit:
    """Per-ray result of :func:`intersect_ray`.

    ``point_ned_m`` (N, 3) first intersection, NED m, NaN where status != OK.
    ``range_m`` (N,) distance from the origin to it, m, NaN where not OK.
    ``status`` (N,) int8 :class:`TerrainStatus` codes.
    """

    point_ned_m: np.ndarray
    range_m: np.ndarray
    status: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return self.status == TerrainStatus.OK

    def __len__(self) -> int:
        return int(self.status.shape[0])


def _rows(a, name: str) -> np.ndarray:
    a = np.asarray(a, float)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must be (3,) or (N, 3) NED, got shape {np.shape(a)}")
    return a


class _Walker:
    """Per-grid constants for the ray walk."""

    def __init__(self, grid: HeightGrid):
        self.g = grid
        self.H = grid.heights_m
        self.n0, self.e0 = float(grid.north_m[0]), float(grid.east_m[0])
        self.dn, self.de = grid.cell_m
        self.ni, self.nj = grid.shape[0] - 1, grid.shape[1] - 1  # last vertex index
        self.hmin, self.hmax = float(self.H.min()), float(self.H.max())

    def _height_at(self, fi: float, fj: float) -> float:
        """Scalar HeightGrid._interp (same formulas; numpy call overhead dominates one point)."""
        i, j = min(int(np.floor(fi)), self.ni - 1), min(int(np.floor(fj)), self.nj - 1)
        u, v = fi - i, fj - j
        H = self.H
        ha, hb, hc, hd = H[i, j], H[i + 1, j], H[i, j + 1], H[i + 1, j + 1]
        return float(ha + u * (hb - ha) + v * (hd - hb) if u >= v else ha + v * (hc - ha) + u * (hd - hc))

    def ray(self, o: np.ndarray, d: np.ndarray) -> tuple[float, int]:
        """(t, status) for one ray; ``d`` a unit vector, t the range in m."""
        fi0, fj0 = (o[0] - self.n0) / self.dn, (o[1] - self.e0) / self.de
        if not (0.0 <= fi0 <= self.ni and 0.0 <= fj0 <= self.nj):
            return np.nan, TerrainStatus.LEFT_MAP
        alt0, s = -o[2], -d[2]  # altitude and its rate per metre along the ray
        if alt0 <= self._height_at(fi0, fj0):
            return np.nan, TerrainStatus.ORIGIN_BELOW
        gi, gj = d[0] / self.dn, d[1] / self.de  # fractional-index rates per metre
        # Range at which the horizontal projection leaves the grid (inf if vertical).
        t_exit = np.inf
        for f0, g, top in ((fi0, gi, self.ni), (fj0, gj, self.nj)):
            if g > 0:
                t_exit = min(t_exit, (top - f0) / g)
            elif g < 0:
                t_exit = min(t_exit, -f0 / g)
        # Only the stretch of the ray between the altitudes hmax and hmin can meet the terrain.
        if s < 0:
            t_lo = max(0.0, (alt0 - self.hmax) / -s)
            t_hi = (alt0 - self.hmin) / -s
            t_hi = t_hi + 1e-9 * (1.0 + t_hi)  # rounding slack: the bottom crossing must be walked
            if t_lo > t_exit:
                return np.nan, TerrainStatus.LEFT_MAP
            above_at_exit = False
        else:
            if alt0 > self.hmax:
                return np.nan, TerrainStatus.SKY
            t_lo = 0.0
            t_hi = (self.hmax - alt0) / s if s > 0 else np.inf
            above_at_exit = t_hi <= t_exit  # climbs past the highest vertex over the map
        t_hi = min(t_hi, t_exit)
        t = self._walk(fi0, fj0, gi, gj, alt0, s, t_lo, t_hi)
        if np.isfinite(t):
            return t, TerrainStatus.OK
        if s >= 0 and above_at_exit:
            return np.nan, TerrainStatus.SKY
        return np.nan, TerrainStatus.LEFT_MAP

    def _walk(self, fi0, fj0, gi, gj, alt0, s, t_lo, t_hi) -> float:
        """First crossing range (m) in the cells crossed for t in [t_lo, t_hi], or inf."""
        # Ranges at which the projection crosses north (fi integer) and east (fj integer) grid
        # lines: with t_lo and t_hi they cut [t_lo, t_hi] into pieces that each lie in one cell.
        cuts = [np.array([t_lo, t_hi])]
        for f0, g in ((fi0, gi), (fj0, gj)):
            if g != 0.0:
                a, b = f0 + g * t_lo, f0 + g * t_hi
                k = np.arange(np.ceil(min(a, b)), np.floor(max(a, b)) + 1.0)
                cuts.append((k - f0) / g)
        ts = np.sort(np.concatenate(cuts))
        ts = ts[(ts >= t_lo) & (ts <= t_hi)]
        mid = 0.5 * (ts[:-1] + ts[1:]) if ts.size > 1 else ts
        # Rounding can put a midpoint a hair past the grid's edge: clamp to the edge cells
        # (np.minimum/np.maximum, as np.clip's overhead shows at this size).
        i = np.minimum(np.maximum(np.floor(fi0 + gi * mid), 0.0), self.ni - 1).astype(np.int64)
        j = np.minimum(np.maximum(np.floor(fj0 + gj * mid), 0.0), self.nj - 1).astype(np.int64)
        H = self.H
        ha, hb, hc, hd = H[i, j], H[i + 1, j], H[i, j + 1], H[i + 1, j + 1]
        u0, v0 = fi0 - i, fj0 - j  # cell-local coordinates of the origin
        with np.errstate(divide="ignore", invalid="ignore"):
            # alt0 + s t = plane(u0 + gi t, v0 + gj t), solved for t on each triangle's plane.
            t_low = (ha + u0 * (hb - ha) + v0 * (hd - hb) - alt0) / (s - gi * (hb - ha) - gj * (hd - hb))
            t_up = (ha + v0 * (hc - ha) + u0 * (hd - hc) - alt0) / (s - gj * (hc - ha) - gi * (hd - hc))
            ul, vl = u0 + gi * t_low, v0 + gj * t_low
            uu, vu = u0 + gi * t_up, v0 + gj * t_up
        tol = _EDGE_TOL
        ok_low = np.isfinite(t_low) & (t_low >= 0) & (vl >= -tol) & (ul <= 1 + tol) & (ul - vl >= -tol)
        ok_up = np.isfinite(t_up) & (t_up >= 0) & (uu >= -tol) & (vu <= 1 + tol) & (vu - uu >= -tol)
        cand = np.concatenate([t_low[ok_low], t_up[ok_up]])
        return float(cand.min()) if cand.size else np.inf


def intersect_ray(grid: HeightGrid, origin_ned_m, dir_ned) -> TerrainHit:
    """First intersection of rays with the triangulated height map.

    ``origin_ned_m`` (N, 3) or (3,) ray origins, NED m; ``dir_ned`` (N, 3) or
    (3,) directions (any non-zero length, NED); single rows broadcast. Returns
    a :class:`TerrainHit` with N rows (N = 1 for two single rays). The hit is
    exact on the triangulation (to rounding); see :class:`TerrainStatus` for
    the failure codes. Cost is one small vectorised step per ray over the cells
    its projection crosses between the map's highest and lowest altitudes.
    """
    o = _rows(origin_ned_m, "origin_ned_m")
    d = _rows(dir_ned, "dir_ned")
    if o.shape[0] != d.shape[0] and 1 not in (o.shape[0], d.shape[0]):
        raise ValueError(f"origin_ned_m ({o.shape[0]} rows) and dir_ned ({d.shape[0]} rows) must broadcast")
    n = max(o.shape[0], d.shape[0])
    o, d = np.broadcast_to(o, (n, 3)), np.broadcast_to(d, (n, 3))
    norm = np.linalg.norm(d, axis=1)
    finite = np.isfinite(o).all(1) & np.isfinite(d).all(1) & (norm > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        du = d / norm[:, None]
    walker = _Walker(grid)
    rng_m = np.full(n, np.nan)
    status = np.full(n, TerrainStatus.NON_FINITE, dtype=np.int8)
    for k in np.flatnonzero(finite):
        rng_m[k], status[k] = walker.ray(o[k], du[k])
    point = o + rng_m[:, None] * du
    return TerrainHit(point_ned_m=point, range_m=rng_m, status=status)
