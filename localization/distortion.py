"""Lens distortion with OpenCV's Brown-Conrady model, dist = (k1, k2, p1, p2, k3).

Pixel convention (the project's and OpenCV's): integer pixel coordinates are
pixel centres, the top-left pixel's centre is (0, 0); image x grows to the
right, y downwards. The project's intrinsics are
:class:`localization.geometry.CameraIntrinsics` (fx_px, fy_px, ox_px, oy_px),
whose thesis matrix C (eq. 3.7) acts on thesis camera axes; OpenCV's K acts on
OpenCV camera axes (x right, y down, z forward). Both give the same pixel:
``K R_c^cv = C`` (docs/frames.md). :func:`opencv_K` builds K.

Model, on normalised coordinates x = (u - ox)/fx, y = (v - oy)/fy, r^2 = x^2 + y^2::

    x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y
    u_d = fx x_d + ox,  v_d = fy y_d + oy

``distort_pixels`` maps ideal (pinhole) pixels to distorted ones;
``undistort_pixels`` inverts it with OpenCV's iterative solver, iterated to
convergence and checked. ``distortion_maps`` + ``distort_image`` turn an
ideal rendered image into the distorted image a real lens would give: each
distorted output pixel samples the ideal image at ``undistort_pixels`` of itself.
Pure numpy/OpenCV: this module never imports ``sim``.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["DistortionMaps", "distort_image", "distort_pixels", "distortion_maps", "opencv_K", "undistort_pixels"]

UNDISTORT_TOL_PX = 0.05
_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-9)


def opencv_K(intrinsics) -> np.ndarray:
    """(3, 3) OpenCV camera matrix [[fx, 0, ox], [0, fy, oy], [0, 0, 1]] of a ``CameraIntrinsics``."""
    return np.array([[intrinsics.fx_px, 0.0, intrinsics.ox_px], [0.0, intrinsics.fy_px, intrinsics.oy_px], [0.0, 0.0, 1.0]])


def _check(px, K, dist) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = np.asarray(px, float)
    if p.ndim == 1 and p.shape == (2,):
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"pixels must have shape (N, 2) [x right, y down], got {np.shape(px)}")
    K = np.asarray(K, float)
    if K.shape != (3, 3) or K[0, 1] != 0.0 or K[1, 0] != 0.0 or K[2].tolist() != [0.0, 0.0, 1.0]:
        raise ValueError(
            "K must be OpenCV's [[fx, 0, ox], [0, fy, oy], [0, 0, 1]]; build it with opencv_K(intrinsics) "
            "(CameraIntrinsics.C uses thesis axes and is not K)"
        )
    d = np.asarray(dist, float).reshape(-1)
    if d.shape != (5,):
        raise ValueError(f"dist must be (k1, k2, p1, p2, k3), 5 values; got {d.shape[0]}")
    return p, K, d


def distort_pixels(px, K, dist) -> np.ndarray:
    """(N, 2) distorted pixels of ideal pinhole pixels ``px`` (N, 2); K (3, 3) OpenCV layout; dist (5,)."""
    p, K, d = _check(px, K, dist)
    k1, k2, p1, p2, k3 = d
    fx, fy, ox, oy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    x = (p[:, 0] - ox) / fx
    y = (p[:, 1] - oy) / fy
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))  # 1 + k1 r^2 + k2 r^4 + k3 r^6
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([fx * xd + ox, fy * yd + oy], axis=1)


def _cv_undistort(p: np.ndarray, K: np.ndarray, d: np.ndarray) -> np.ndarray:
    src = np.ascontiguousarray(p.reshape(-1, 1, 2))
    iter_fn = getattr(cv2, "undistortPointsIter", None)  # OpenCV 4.x: the criteria variant
    if iter_fn is not None:
        out = iter_fn(src, K, d, None, K, _CRITERIA)
    else:  # OpenCV >= 5: undistortPoints takes the criteria itself
        out = cv2.undistortPoints(src, K, d, R=None, P=K, criteria=_CRITERIA)
    return out.reshape(-1, 2)


def undistort_pixels(px, K, dist, *, tol_px: float = UNDISTORT_TOL_PX) -> np.ndarray:
    """(N, 2) ideal pixels whose distortion is ``px`` (N, 2), to within ``tol_px`` (checked by re-distorting).

    Raises ValueError where OpenCV's fixed-point iteration does not converge (a
    distortion so strong that the model folds over inside the image).
    """
    p, K, d = _check(px, K, dist)
    ideal = _cv_undistort(p, K, d)
    resid = np.linalg.norm(distort_pixels(ideal, K, d) - p, axis=1)
    bad = ~(resid <= tol_px)
    if np.any(bad):
        i = int(np.argmax(np.where(bad, np.nan_to_num(resid, nan=np.inf), -1.0)))
        raise ValueError(
            f"undistortion did not converge for {int(bad.sum())} of {len(p)} pixels (worst {tuple(p[i])}: "
            f"{resid[i]:.3g} px > {tol_px} px); the distortion model is not invertible there: "
            "use smaller coefficients or keep to the image area where the radial factor is monotonic"
        )
    return ideal


class DistortionMaps:
    """cv2.remap maps of a distorted image: map_x, map_y (height, width) float32, the ideal source pixel of each output pixel."""

    __slots__ = ("map_x", "map_y")

    def __init__(self, map_x: np.ndarray, map_y: np.ndarray):
        self.map_x = map_x
        self.map_y = map_y

    @property
    def shape(self) -> tuple[int, int]:
        return self.map_x.shape


def distortion_maps(width: int, height: int, K, dist) -> DistortionMaps:
    """Maps for :func:`distort_image`: for each distorted output pixel (u, v), the ideal pixel undistort(u, v)."""
    if int(width) <= 0 or int(height) <= 0:
        raise ValueError(f"image size must be positive, got {width} x {height}")
    u, v = np.meshgrid(np.arange(int(width), dtype=float), np.arange(int(height), dtype=float))
    ideal = undistort_pixels(np.stack([u.ravel(), v.ravel()], axis=1), K, dist)
    mx = ideal[:, 0].reshape(int(height), int(width)).astype(np.float32)
    my = ideal[:, 1].reshape(int(height), int(width)).astype(np.float32)
    return DistortionMaps(mx, my)


def distort_image(img: np.ndarray, maps: DistortionMaps, *, border_value=0) -> np.ndarray:
    """The distorted image of an ideal (pinhole) image ``img`` (H, W[, C]): bilinear ``cv2.remap``;
    output pixels whose source falls outside ``img`` get ``border_value``."""
    img = np.asarray(img)
    if img.shape[:2] != maps.shape:
        raise ValueError(
            f"image is {img.shape[1]} x {img.shape[0]} px but the maps are for "
            f"{maps.shape[1]} x {maps.shape[0]} px; build maps with distortion_maps(width, height, ...)"
        )
    return cv2.remap(img, maps.map_x, maps.map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=border_value)
