"""Line-of-sight queries on a scene, and what the rendered camera + detector would see.

:class:`SceneRaycaster` answers "is the segment from the camera to each point
free of terrain and scene objects?" with the scene's own geometry:

- terrain: the triangulation of :meth:`Scene.height_m` (every cell split along
  its south-west -> north-east diagonal; edge heights extended outside the grid,
  as the rendered skirt). Along a straight segment the height of the segment
  above that surface is piecewise linear in the segment parameter, with kinks
  only where the segment crosses a north grid line, an east grid line or a cell
  diagonal; its minimum is therefore at one of those crossings or an end, so
  evaluating it there is EXACT (no marching step to choose);
- objects (trees, buildings, boxes, tarps, ...): Möller–Trumbore on the
  triangles of :meth:`Scene.object_meshes`, after a slab test against each
  object's bounding box. The red cloth itself never occludes.

trimesh's ray module needs embree or rtree, neither of which is installed, so
this is plain numpy. Cost: see docs/reliability.md (about 0.1 ms per ray on the
hilly scene).

:func:`analytic_detectable` decides, from the cloth's projected corners, whether
the rendered camera + :func:`localization.detection.detect_target` + the ground
station's border rule would accept it.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

_CHUNK = 1024  # rays per vectorised block (memory: about CHUNK x 4 x grid_n floats)
_NEAR_M = 0.01  # margin of the segments' bounding box against object boxes (far above rounding)


_CACHE: dict[tuple, "SceneRaycaster"] = {}
_CACHE_SIZE = 8


def raycaster_for(scene, end_tolerance_m: float = 0.25) -> "SceneRaycaster":
    """The :class:`SceneRaycaster` of ``scene``, shared by every scene of the same geometry in this process.

    A sweep or comparison builds the same scene for each of its runs, and the raycaster's object
    triangles cost about as much as the FDM's start-up. The key is what the raycaster is made of: the
    terrain's heights and grid and the objects as placed (a scatter keeps clear of the target, so the
    placed objects, not the scatter's settings; the sun and the sky are no geometry). The raycaster keeps
    no state between queries, so sharing it changes
    no result."""
    import hashlib

    T = scene.terrain
    key = (
        hashlib.blake2b(np.ascontiguousarray(T.heights_m, float).tobytes(), digest_size=16).hexdigest(),
        tuple(map(float, T.north_m[[0, -1]])),
        tuple(map(float, T.east_m[[0, -1]])),
        T.shape,
        tuple(o.model_dump_json() for o in scene.objects),
        float(end_tolerance_m),
    )
    rc = _CACHE.get(key)
    if rc is None:
        rc = SceneRaycaster(scene, end_tolerance_m)
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))  # the oldest
        _CACHE[key] = rc
    return rc


class SceneRaycaster:
    """Visibility of world points from a camera centre over ``scene``.

    ``end_tolerance_m``: the last this-many metres of each segment are not tested, so a
    point lying on a surface (the cloth on the ground, a point on a wall) is not occluded
    by that surface itself.
    """

    def __init__(self, scene, end_tolerance_m: float = 0.25):
        self.scene = scene
        self.terrain = scene.terrain
        self.end_tolerance_m = float(end_tolerance_m)
        T = self.terrain
        self._n0, self._e0 = float(T.north_m[0]), float(T.east_m[0])
        self._dn, self._de = T.cell_m
        self._nn, self._ne = T.shape
        h = np.asarray(T.heights_m, float)
        # flat ground: a segment between two points above a plane stays above it, so only its ends count
        self._flat_height_m = float(h.flat[0]) if np.all(h == h.flat[0]) else None
        self._objects = []  # (bbox_min (3,), bbox_max (3,), v0 (F,3), e1 (F,3), e2 (F,3))
        for m in scene.object_meshes():
            tri = m.positions_ned_m.astype(float)[m.faces.astype(np.int64)]
            if not len(tri):
                continue
            self._objects.append(
                (tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0), tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            )
        # every object's box at once (M, 3), for one vectorised slab test per query
        self._lo = np.array([o[0] for o in self._objects], float).reshape(-1, 3)
        self._hi = np.array([o[1] for o in self._objects], float).reshape(-1, 3)
        self._boxes = list(zip(self._lo.tolist(), self._hi.tolist()))  # the same boxes as floats

    # -- public --
    def visible(self, camera_ned_m, points_ned_m) -> np.ndarray:
        """(K,) bool: the segment camera (3,) -> each point (K, 3), NED m, meets neither terrain nor objects."""
        cam = np.asarray(camera_ned_m, float).reshape(3)
        pts = np.atleast_2d(np.asarray(points_ned_m, float))
        if pts.shape[-1] != 3:
            raise ValueError(f"points_ned_m must be (K, 3), got {pts.shape}")
        if len(pts) <= 8 and self._flat_height_m is not None:  # the analytic camera's cloth, every frame
            few = self._visible_few_flat(cam.tolist(), pts.tolist())
            if few is not None:
                return few
        out = np.empty(len(pts), bool)
        for s in range(0, len(pts), _CHUNK):
            p = pts[s : s + _CHUNK]
            d = p - cam
            length = np.sqrt(np.add.reduce(d * d, axis=1))  # np.linalg.norm(d, axis=1) for real d, without its dispatch
            t_end = np.clip(1.0 - self.end_tolerance_m / np.maximum(length, 1e-12), 0.0, 1.0)
            vis = ~self._terrain_blocks(cam, p, t_end)
            if self._objects and vis.any():
                idx = np.nonzero(vis)[0]
                vis[idx] = ~self._objects_block(cam, p[idx], t_end[idx])
            out[s : s + _CHUNK] = vis
        return out

    def _visible_few_flat(self, cam: list, pts: list) -> Optional[np.ndarray]:
        """:meth:`visible` of a few points over flat terrain in floats, the same operations in the same
        order (the ends of each segment against the plane, then the near-box prefilter of
        :meth:`_objects_block`); None (the vectorised path) when an object box is near the segments
        or a point is not finite."""
        c0, c1, c2 = cam
        if not (all(map(math.isfinite, cam)) and all(math.isfinite(v) for p in pts for v in p)):
            return None
        tol, flat = self.end_tolerance_m, self._flat_height_m
        vis, ends = [], []
        for n, e, d in pts:
            d0, d1, d2 = n - c0, e - c1, d - c2
            t_end = min(max(1.0 - tol / max(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), 1e-12), 0.0), 1.0)
            ok = not (min(-c2, -(c2 + t_end * d2)) - flat < 0.0)
            vis.append(ok)
            if ok:
                ends.append((n, e, d))
        if self._objects and ends:
            lo = [min(c, min(p[i] for p in ends)) - _NEAR_M for i, c in enumerate(cam)]
            hi = [max(c, max(p[i] for p in ends)) + _NEAR_M for i, c in enumerate(cam)]
            for blo, bhi in self._boxes:
                if blo[0] <= hi[0] and blo[1] <= hi[1] and blo[2] <= hi[2] and bhi[0] >= lo[0] and bhi[1] >= lo[1] and bhi[2] >= lo[2]:
                    return None  # a box the segments may meet: the slab and triangle tests
        return np.array(vis, bool)

    def terrain_clearance_m(self, camera_ned_m, points_ned_m) -> np.ndarray:
        """(K,) lowest height of each segment above the terrain (negative: it passes under the ground)."""
        cam = np.asarray(camera_ned_m, float).reshape(3)
        pts = np.atleast_2d(np.asarray(points_ned_m, float))
        return self._terrain_min(cam, pts, np.ones(len(pts)))

    # -- terrain --
    def _terrain_min(self, cam: np.ndarray, p: np.ndarray, t_end: np.ndarray) -> np.ndarray:
        d = p - cam
        if self._flat_height_m is not None:  # the altitude is linear along the segment: its ends bound it
            return np.minimum(-cam[2], -(cam[2] + t_end * d[:, 2])) - self._flat_height_m
        fi0, fi1 = (cam[0] - self._n0) / self._dn, (p[:, 0] - self._n0) / self._dn
        fj0, fj1 = (cam[1] - self._e0) / self._de, (p[:, 1] - self._e0) / self._de
        dfi, dfj = fi1 - fi0, fj1 - fj0
        with np.errstate(divide="ignore", invalid="ignore"):
            ti = (np.arange(self._nn)[None, :] - fi0) / dfi[:, None]
            tj = (np.arange(self._ne)[None, :] - fj0) / dfj[:, None]
            k = np.arange(-(self._ne - 1), self._nn)[None, :]  # diagonals: fi - fj = k
            dk = (dfi - dfj)[:, None]
            tk = (k - (fi0 - fj0)) / dk
        t = np.concatenate([ti, tj, tk, np.zeros((len(p), 1)), t_end[:, None]], axis=1)
        t = np.where(np.isfinite(t) & (t >= 0.0) & (t <= t_end[:, None]), t, 0.0)
        n = cam[0] + t * d[:, 0:1]
        e = cam[1] + t * d[:, 1:2]
        alt = -(cam[2] + t * d[:, 2:3])
        return (alt - self.terrain.height_m(n, e)).min(axis=1)

    def _terrain_blocks(self, cam, p, t_end) -> np.ndarray:
        return self._terrain_min(cam, p, t_end) < 0.0

    # -- objects --
    def _objects_block(self, cam, p, t_end) -> np.ndarray:
        blocked = np.zeros(len(p), bool)
        # Only boxes that overlap the bounding box of all the segments (camera and points, widened by
        # _NEAR_M) can pass the slab test below: a box separated from it along one axis by more than
        # rounding gives an entry parameter > 1 or an exit parameter < 0 on that axis (or +-inf for a
        # segment parallel to it), so its column of ``box`` would be all False. The slab test runs on
        # the others only, with the same element-wise operations: the same result, cheaper.
        seg_lo = np.minimum(cam, np.fmin.reduce(p, axis=0)) - _NEAR_M  # fmin: a NaN point is never blocked
        seg_hi = np.maximum(cam, np.fmax.reduce(p, axis=0)) + _NEAR_M
        near = np.nonzero(((self._lo <= seg_hi) & (self._hi >= seg_lo)).all(axis=1))[0]
        if not len(near):
            return blocked
        lo, hi = self._lo[near], self._hi[near]
        d = p - cam
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
        # slab test of each segment [0, t_end] against every near object's box at once: (K, M, 3), the
        # same element-wise operations as one object at a time (NaN-ignoring max/min: fmax/fmin)
        with np.errstate(invalid="ignore"):
            ta, tb = (lo - cam)[None] * inv[:, None, :], (hi - cam)[None] * inv[:, None, :]
        tmin = np.fmax.reduce(np.minimum(ta, tb), axis=2)
        tmax = np.fmin.reduce(np.maximum(ta, tb), axis=2)
        box = (tmax >= np.maximum(tmin, 0.0)) & (tmin <= t_end[:, None])  # (K, M)
        inside = np.all((cam >= lo) & (cam <= hi), axis=1)  # (M,)
        box |= inside[None, :]
        for j in np.nonzero(box.any(axis=0))[0]:
            cand = ~blocked & box[:, j]
            if not cand.any():
                continue
            _, _, v0, e1, e2 = self._objects[near[j]]
            idx = np.nonzero(cand)[0]
            blocked[idx] = _segments_hit_triangles(cam, d[idx], t_end[idx], v0, e1, e2)
        return blocked


def _segments_hit_triangles(o, d, t_end, v0, e1, e2, eps: float = 1e-12) -> np.ndarray:
    """(K,) any triangle hit by o + t d for 0 < t < t_end (Möller–Trumbore, both faces)."""
    pvec = np.cross(d[:, None, :], e2[None, :, :])  # (K, F, 3)
    det = np.einsum("fj,kfj->kf", e1, pvec)
    ok = np.abs(det) > eps
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = o[None, :] - v0  # (F, 3)
    u = np.einsum("fj,kfj->kf", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)  # (F, 3)
    v = np.einsum("kj,fj->kf", d, qvec) * inv
    t = np.einsum("fj,fj->f", e2, qvec)[None, :] * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9) & (t < t_end[:, None])
    return hit.any(axis=1)


# --- what the detector would accept ------------------------------------------------------------


def _clip_to_image(poly: np.ndarray, width_px: int, height_px: int) -> np.ndarray:
    """Sutherland–Hodgman clip of a polygon (M, 2) to the image's pixel area [-0.5, W-0.5] x [-0.5, H-0.5]."""
    out = poly
    for axis, bound, keep_less in ((0, -0.5, False), (0, width_px - 0.5, True), (1, -0.5, False), (1, height_px - 0.5, True)):
        if len(out) == 0:
            break
        src, out = out, []
        for k in range(len(src)):
            a, b = src[k - 1], src[k]
            ina = a[axis] <= bound if keep_less else a[axis] >= bound
            inb = b[axis] <= bound if keep_less else b[axis] >= bound
            if inb != ina:
                s = (bound - a[axis]) / (b[axis] - a[axis])
                out.append(a + s * (b - a))
            if inb:
                out.append(b)
        out = np.array(out, float).reshape(-1, 2)
    return out


def _moments(poly: np.ndarray) -> tuple[float, float, float, float]:
    """(area, lambda_min, lambda_max, bbox area) of a simple polygon (M, 2) from its exact moments."""
    if len(poly) < 3:
        return 0.0, 0.0, 0.0, 0.0
    x, y = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    c = x * y1 - x1 * y
    A = 0.5 * c.sum()
    if abs(A) < 1e-12:
        return 0.0, 0.0, 0.0, 0.0
    cx, cy = ((x + x1) * c).sum() / (6 * A), ((y + y1) * c).sum() / (6 * A)
    sxx = ((x * x + x * x1 + x1 * x1) * c).sum() / (12 * A) - cx * cx
    syy = ((y * y + y * y1 + y1 * y1) * c).sum() / (12 * A) - cy * cy
    sxy = ((x * y1 + 2 * x * y + 2 * x1 * y1 + x1 * y) * c).sum() / (24 * A) - cx * cy
    half = np.hypot(0.5 * (sxx - syy), sxy)
    lmin, lmax = 0.5 * (sxx + syy) - half, 0.5 * (sxx + syy) + half
    bbox = float(np.ptp(x) * np.ptp(y))
    return abs(float(A)), float(lmin), float(lmax), bbox


def analytic_detectable(
    corners_px,
    width_px: int,
    height_px: int,
    *,
    min_area_px: float = 12,
    max_area_px: float = 60000,
    reject_border: bool = True,
    in_front: Optional[np.ndarray] = None,
    kernel_px: int = 3,
    max_aspect_ratio: float = 4.0,
    min_fill_ratio: float = 0.3,
) -> bool:
    """Would the rendered camera + detect_target + the station's border rule accept this cloth?

    ``corners_px`` (M, 2): the cloth outline projected to pixels, in order (pixel centres at
    integers, as ``geometry.project``); ``in_front`` (M,) bool: corners in front of the camera
    (default: all finite corners). Rules, mirroring the pipeline:

    - every corner in front of the camera (the cloth crossing the camera plane is not imaged);
    - border (``reject_border``): the blob touches the image edge when the outline reaches a
      border pixel's centre (x <= 0, y <= 0, x >= W-1 or y >= H-1): rejected. Without the
      rule, the outline is clipped to the image and the visible part judged;
    - area (the pixel count of a rasterised polygon is its area) in [min_area_px, max_area_px];
    - the 3 x 3 opening erases blobs thinner than ``kernel_px``: the minor width sqrt(12 lambda_min)
      of the outline's second moments (a rectangle's width) must be >= kernel_px;
    - the detector's shape limits: aspect sqrt(lambda_max / lambda_min) <= max_aspect_ratio (with each
      pixel's own 1/12 px^2 variance added, as the detector's pixel moments have it),
      fill ratio area / bbox area >= min_fill_ratio.

    Occlusion is not judged here: combine with :meth:`SceneRaycaster.visible`.
    """
    poly = np.asarray(corners_px, float).reshape(-1, 2)
    front = np.all(np.isfinite(poly), axis=1) if in_front is None else np.asarray(in_front, bool)
    if not front.all() or not np.all(np.isfinite(poly)):
        return False
    if reject_border:
        if poly[:, 0].min() <= 0 or poly[:, 1].min() <= 0 or poly[:, 0].max() >= width_px - 1 or poly[:, 1].max() >= height_px - 1:
            return False
    else:
        poly = _clip_to_image(poly, width_px, height_px)
    area, lmin, lmax, bbox = _moments(poly)
    if not (min_area_px <= area <= max_area_px) or lmin <= 0:
        return False
    if kernel_px > 1 and np.sqrt(12.0 * lmin) < kernel_px:
        return False
    # The detector measures the moments of whole pixels: each adds the variance of a unit square,
    # 1/12 px^2 per axis, which makes a thin rasterised cloth less elongated than its outline.
    if np.sqrt((lmax + 1.0 / 12.0) / (lmin + 1.0 / 12.0)) > max_aspect_ratio:
        return False
    return bool(bbox > 0 and area / bbox >= min_fill_ratio)
