"""Terrain: the height grid and its triangulation (the one the renderer draws)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from sim.config.errors import UavlocInputError
from sim.scene.config import TerrainConfig

# --- geometry --------------------------------------------------------------------------


@dataclass(frozen=True)
class MeshData:
    """A triangle mesh in world NED metres, for the renderer.

    Faces wind counter-clockwise seen from outside (normals out, right-handed).
    Either ``vertex_rgb`` or ``face_rgb`` (floats 0..1) colours it; ``uv`` and
    ``texture_rgb`` (H, W, 3 uint8) add a multiplicative texture, repeated (a tile) or, with
    ``texture_repeats`` False, one image over the mesh (a landscape; repeated only beyond it).
    """

    name: str
    positions_ned_m: np.ndarray  # (V, 3) float32
    faces: np.ndarray  # (F, 3) uint32
    vertex_rgb: Optional[np.ndarray] = None  # (V, 3) float32
    face_rgb: Optional[np.ndarray] = None  # (F, 3) float32
    uv: Optional[np.ndarray] = None  # (V, 2) float32
    texture_rgb: Optional[np.ndarray] = None
    texture_repeats: bool = True


def _spectral_noise(rng: np.random.Generator, shape: tuple[int, int], spacing: tuple[float, float], amplitude) -> np.ndarray:
    """Zero-mean, unit-std periodic Gaussian field with radial amplitude spectrum ``amplitude(k)``
    (k in cycles per metre)."""
    kn = np.fft.fftfreq(shape[0], d=spacing[0])[:, None]
    ke = np.fft.fftfreq(shape[1], d=spacing[1])[None, :]
    k = np.hypot(kn, ke)
    spec = np.fft.fft2(rng.standard_normal(shape)) * amplitude(k)
    spec[0, 0] = 0.0
    f = np.real(np.fft.ifft2(spec))
    s = f.std()
    return f / s if s > 0 else f


def _procedural_heights(cfg: TerrainConfig, n_n: int, n_e: int, d_n: float, d_e: float) -> np.ndarray:
    rng = np.random.default_rng(cfg.seed)
    k0 = 1.0 / cfg.feature_m
    kmax = 1.0 / (4.0 * max(d_n, d_e))  # nothing finer than ~4 cells: the mesh resolves it
    # Generate on twice the size and crop, so the FFT's periodicity does not show.
    f = _spectral_noise(
        rng,
        (2 * n_n, 2 * n_e),
        (d_n, d_e),
        lambda k: (k * k + k0 * k0) ** (-cfg.roughness / 2.0) * np.exp(-((k / kmax) ** 2)),
    )[:n_n, :n_e]
    span = f.max() - f.min()
    return (f - f.min()) * (cfg.relief_m / span if span > 0 else 0.0)


def _read_heightmap(path: Path, scale_m: float) -> np.ndarray:
    """(rows, cols) map image -> heights (north index ascending, east index ascending)."""
    if not path.is_file():
        raise UavlocInputError(f"terrain.file: heightmap {path} not found")
    if path.suffix.lower() == ".npy":
        try:
            a = np.asarray(np.load(path, allow_pickle=False), dtype=float) * scale_m
        except (ValueError, TypeError, OSError, EOFError) as exc:
            raise UavlocInputError(f"terrain.file: cannot read {path} as a numeric .npy array ({exc})") from None
    elif path.suffix.lower() == ".png":
        import cv2

        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise UavlocInputError(f"terrain.file: cannot read image {path}")
        if img.ndim == 3:
            img = img[..., :3].mean(axis=2)
        full = 65535.0 if img.dtype == np.uint16 else 255.0
        a = img.astype(float) / full * scale_m
    else:
        raise UavlocInputError(f"terrain.file: {path} must be .npy or .png")
    if a.ndim != 2 or min(a.shape) < 2:
        raise UavlocInputError(f"terrain.file: {path} must be a 2-D array at least 2 x 2, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))
        kind = "NaN" if np.isnan(a).any() else "infinite"
        raise UavlocInputError(
            f"terrain.file: {path} holds {len(bad)} {kind} height(s), the first at row "
            f"{bad[0][0]}, column {bad[0][1]}; every height must be a finite number"
        )
    return a[::-1, :].copy()  # row 0 is the north edge; our index 0 is the south edge


class Terrain:
    """Height grid ``heights_m[i, j]`` at ``north_m[i]``, ``east_m[j]`` (altitudes, m)."""

    def __init__(self, north_m: np.ndarray, east_m: np.ndarray, heights_m: np.ndarray, cfg: TerrainConfig):
        self.north_m = np.asarray(north_m, float)
        self.east_m = np.asarray(east_m, float)
        self.heights_m = np.asarray(heights_m, float)
        h = self.heights_m
        h0 = float(h.flat[0]) if h.size else math.nan
        # (height_at of a flat grid: h0 + 0.0, which is h0, or +0.0 for a height of -0.0)
        self._flat_height_m = h0 + 0.0 if math.isfinite(h0) and bool(np.all(h == h0)) else None
        self.config = cfg
        self.cell_m = (float(self.north_m[1] - self.north_m[0]), float(self.east_m[1] - self.east_m[0]))

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights_m.shape

    @property
    def is_flat(self) -> bool:
        return bool(np.ptp(self.heights_m) == 0.0)

    @property
    def bounds_ne_m(self) -> tuple[float, float, float, float]:
        """(north_min, north_max, east_min, east_max) of the grid."""
        return (float(self.north_m[0]), float(self.north_m[-1]), float(self.east_m[0]), float(self.east_m[-1]))

    def _cell(self, north_m, east_m):
        """Cell-local coordinates (u, v) in [0, 1] and the cell's corner heights (i,j), (i+1,j), (i,j+1), (i+1,j+1)."""
        n, e = np.broadcast_arrays(np.asarray(north_m, float), np.asarray(east_m, float))
        H = self.heights_m
        fi = (np.clip(n, self.north_m[0], self.north_m[-1]) - self.north_m[0]) / self.cell_m[0]
        fj = (np.clip(e, self.east_m[0], self.east_m[-1]) - self.east_m[0]) / self.cell_m[1]
        i = np.clip(np.floor(fi).astype(np.int64), 0, H.shape[0] - 2)
        j = np.clip(np.floor(fj).astype(np.int64), 0, H.shape[1] - 2)
        return fi - i, fj - j, H[i, j], H[i + 1, j], H[i, j + 1], H[i + 1, j + 1]

    def height_m(self, north_m, east_m) -> np.ndarray:
        """Altitude of the mesh surface at (north, east), m; any broadcastable shapes.

        Cell (i, j) is split along its diagonal from (i, j) to (i+1, j+1): with
        u, v the fractional north, east offsets, triangle u >= v interpolates
        corners (i,j), (i+1,j), (i+1,j+1) and triangle u < v corners (i,j),
        (i,j+1), (i+1,j+1), the triangles the mesh is built from. Points off the
        grid take the height of the nearest edge point.
        """
        u, v, ha, hb, hc, hd = self._cell(north_m, east_m)
        lower = ha + u * (hb - ha) + v * (hd - hb)  # u >= v
        upper = ha + v * (hc - ha) + u * (hd - hc)  # u < v
        return np.where(u >= v, lower, upper)

    def height_at(self, north_m: float, east_m: float) -> float:
        """:meth:`height_m` of one finite point as a float, without arrays (the envelope monitor's
        per-tick query): the same operations in the same order, so the same double."""
        n, e = float(north_m), float(east_m)
        if not (math.isfinite(n) and math.isfinite(e)):
            return float(self.height_m(n, e))
        flat = self._flat_height_m
        if flat is not None:  # every node the same height h: the interpolation's h + u 0 + v 0, without it
            return flat
        N, E, H = self.north_m, self.east_m, self.heights_m
        n0, e0 = float(N[0]), float(E[0])
        fi = (min(max(n, n0), float(N[-1])) - n0) / self.cell_m[0]
        fj = (min(max(e, e0), float(E[-1])) - e0) / self.cell_m[1]
        i = min(max(math.floor(fi), 0), H.shape[0] - 2)
        j = min(max(math.floor(fj), 0), H.shape[1] - 2)
        u, v = fi - i, fj - j
        ha, hb, hc, hd = float(H[i, j]), float(H[i + 1, j]), float(H[i, j + 1]), float(H[i + 1, j + 1])
        if u >= v:
            return ha + u * (hb - ha) + v * (hd - hb)
        return ha + v * (hc - ha) + u * (hd - hc)

    def normal_ned(self, north_m, east_m) -> np.ndarray:
        """Upward unit normal of the mesh triangle under (north, east): (..., 3) NED."""
        u, v, ha, hb, hc, hd = self._cell(north_m, east_m)
        dh_dn = np.where(u >= v, hb - ha, hd - hc) / self.cell_m[0]
        dh_de = np.where(u >= v, hd - hb, hc - ha) / self.cell_m[1]
        nrm = np.stack([-dh_dn, -dh_de, -np.ones_like(dh_dn)], axis=-1)  # up: towards -down
        return nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)


def _grid_faces(n_n: int, n_e: int) -> np.ndarray:
    """Two triangles per cell, split (i,j)-(i+1,j+1), wound so their normals point up (-down)."""
    idx = np.arange(n_n * n_e, dtype=np.uint32).reshape(n_n, n_e)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()  # b: north of a
    c, d = idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()  # c: east of a
    # In NED north x east = down, so (a, d, b) and (a, c, d) have up-pointing normals.
    return np.concatenate([np.stack([a, d, b], 1), np.stack([a, c, d], 1)]).astype(np.uint32)
