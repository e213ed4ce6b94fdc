"""Image registration to a georeferenced orthophoto: the camera frame -> map pixels -> ground NE.

The GPS error is nearly constant over a flight, so averaging, triangulation and bias
estimation all inherit it; registering the frame to a georeferenced map does not
(Conte et al. 2008). This module is the estimation component, pure numpy + OpenCV
(it must not import ``sim``):

- :class:`OrthoMap`: the orthophoto, its ground sample distance and georeference, an
  optional DEM (:class:`localization.terrain.HeightGrid`).
- :func:`predict_window`: the map window the frame should show, from the telemetry pose
  and its uncertainty (k sigma margin), with the predicted image -> map homography.
- :func:`register`: keypoints (SIFT / ORB) or dense patches of the gradient structure
  matched between the frame and the window, RANSAC homography, least-squares refinement
  on the inliers (:func:`refine_homography`).
- :func:`map_point`: a target pixel straight to ground NE with its 2x2 covariance (flat
  ground: whatever the GPS and attitude errors).
- :func:`camera_pose_from_registration`: the camera pose by PnP of the inliers against
  the map points lifted to 3-D with the DEM (flat: down 0).

Map pixel axes (one convention, everywhere here): pixel (col, row) = (x, y), integer
coordinates are pixel centres (as OpenCV); column -> east, row -> south (north-up):
``north = origin_n - row * gsd``, ``east = origin_e + col * gsd``. NE arrays are
(N, 2) as (north, east) in m; pixel arrays are (N, 2) as (x, y). Image pixels follow
docs/frames.md (x right, y down). Homographies act on column vectors ``[x, y, 1]``.
See docs/registration.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any, Optional

import cv2
import numpy as np

from localization.geometry import (
    CameraIntrinsics,
    MountGeometry,
    R_cam_from_ned,
    R_gimbal_from_body,
    ZERO_MOUNT,
    camera_center_ned,
    R_CAM_FROM_GIMBAL,
)
from localization.terrain import HeightGrid, TerrainStatus, intersect_ray

__all__ = [
    "OrthoMap",
    "MapWindow",
    "WindowPrediction",
    "predict_window",
    "ground_homography",
    "prepare_features",
    "set_tile_store",
    "tile_key",
    "RegStatus",
    "Registration",
    "register",
    "HomographyFit",
    "refine_homography",
    "MappedPoint",
    "map_point",
    "CameraPose",
    "camera_pose_from_points",
    "camera_pose_from_registration",
    "pose_point",
    "vehicle_pose_from_camera",
    "FEATURES",
]

FEATURES = ("sift", "orb", "akaze", "dense")

# thesis camera axes -> OpenCV camera axes (docs/frames.md): x_cv = y_c, y_cv = -x_c, z_cv = z_c
_R_CV_FROM_CAM = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def _rows2(a, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2) or (2,), got {np.shape(a)}")
    return arr


def _apply_h(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Homography H (3, 3) applied to points (N, 2): (N, 2); NaN where w == 0."""
    w = xy @ H[2, :2] + H[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.stack([(xy @ H[0, :2] + H[0, 2]) / w, (xy @ H[1, :2] + H[1, 2]) / w], axis=-1)


def _translation(dx: float, dy: float) -> np.ndarray:
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


# --- the map -------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class OrthoMap:
    """A georeferenced orthophoto: ``image_rgb`` (H, W, 3) uint8, north-up.

    ``gsd_m``: ground sample distance (m/px, square pixels). ``origin_ne_m``: (north, east)
    in m of pixel (0, 0)'s centre. Column -> east, row -> south. ``dem``: optional
    elevation model (altitude up, m) of the same area; None means flat ground.
    ``rotation_rad``: the claimed georeference's rotation of the pixel axes from north-up
    (clockwise seen from above; :meth:`sim.scene.map.GeoMap.pixel_to_ne`): pixel (x, y) is at
    ``origin + R(phi) (-y gsd, x gsd)``; 0 (the default) is north-up exactly. The image
    is copied and made read-only. Features are detected lazily per 512 px tile and
    cached on the map (:func:`register`); the cache is not part of the map's value and
    is not pickled.
    """

    image_rgb: np.ndarray
    gsd_m: float
    origin_ne_m: tuple[float, float]
    dem: Optional[HeightGrid] = None
    rotation_rad: float = 0.0

    def __post_init__(self) -> None:
        img = np.array(self.image_rgb)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"image_rgb must be (H, W, 3) uint8 RGB, got shape {img.shape} dtype {img.dtype}")
        if img.shape[0] < 2 or img.shape[1] < 2:
            raise ValueError(f"image_rgb must be at least 2 x 2 px, got {img.shape[:2]}")
        if not (np.isfinite(self.gsd_m) and self.gsd_m > 0):
            raise ValueError(f"gsd_m must be a positive finite m/px, got {self.gsd_m}")
        origin = tuple(float(v) for v in self.origin_ne_m)
        if len(origin) != 2 or not all(map(math.isfinite, origin)):
            raise ValueError(f"origin_ne_m must be a finite (north, east) in m, got {self.origin_ne_m}")
        if self.dem is not None and not isinstance(self.dem, HeightGrid):
            raise ValueError(f"dem must be a localization.terrain.HeightGrid or None, got {type(self.dem).__name__}")
        img.setflags(write=False)
        object.__setattr__(self, "image_rgb", img)
        object.__setattr__(self, "gsd_m", float(self.gsd_m))
        object.__setattr__(self, "origin_ne_m", origin)
        if not math.isfinite(float(self.rotation_rad)):
            raise ValueError(f"rotation_rad must be finite, got {self.rotation_rad}")
        object.__setattr__(self, "rotation_rad", float(self.rotation_rad))
        self.__dict__["_cache"] = {}  # gray image and per-kind tile features: derived, lazily filled

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "_cache"}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.image_rgb.setflags(write=False)  # pickle restores arrays writeable
        self.__dict__["_cache"] = {}

    @property
    def shape_px(self) -> tuple[int, int]:
        """(H, W) in pixels."""
        return int(self.image_rgb.shape[0]), int(self.image_rgb.shape[1])

    @property
    def gray(self) -> np.ndarray:
        """(H, W) uint8 grey image (cached)."""
        c = self.__dict__["_cache"]
        if "gray" not in c:
            c["gray"] = cv2.cvtColor(self.image_rgb, cv2.COLOR_RGB2GRAY)
        return c["gray"]

    @property
    def _A(self) -> np.ndarray:
        """(2, 2) d(north, east) / d(x, y): m per map px (the claimed rotation included)."""
        c, s_ = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        g = self.gsd_m
        return np.array([[-s_ * g, -c * g], [c * g, -s_ * g]])

    @property
    def H_ne_from_px(self) -> np.ndarray:
        """(3, 3): map pixel [x, y, 1] -> [north, east, 1] (m)."""
        n0, e0 = self.origin_ne_m
        A = self._A
        return np.array([[A[0, 0], A[0, 1], n0], [A[1, 0], A[1, 1], e0], [0.0, 0.0, 1.0]])

    @property
    def H_px_from_ne(self) -> np.ndarray:
        """(3, 3): [north, east, 1] (m) -> map pixel [x, y, 1]."""
        n0, e0 = self.origin_ne_m
        if self.rotation_rad == 0.0:
            g = self.gsd_m
            return np.array([[0.0, 1.0 / g, -e0 / g], [-1.0 / g, 0.0, n0 / g], [0.0, 0.0, 1.0]])
        Ai = np.linalg.inv(self._A)
        t = -Ai @ np.array([n0, e0])
        return np.array([[Ai[0, 0], Ai[0, 1], t[0]], [Ai[1, 0], Ai[1, 1], t[1]], [0.0, 0.0, 1.0]])

    @property
    def bounds_ne_m(self) -> tuple[float, float, float, float]:
        """(north_min, north_max, east_min, east_max) of the area the pixels cover (outer edges), m."""
        h, w = self.shape_px
        if self.rotation_rad == 0.0:
            n0, e0 = self.origin_ne_m
            g = self.gsd_m
            return (n0 - (h - 0.5) * g, n0 + 0.5 * g, e0 - 0.5 * g, e0 + (w - 0.5) * g)
        ne = self.ne_from_px(_corners_px(w, h))
        return (float(ne[:, 0].min()), float(ne[:, 0].max()), float(ne[:, 1].min()), float(ne[:, 1].max()))

    def ne_from_px(self, px_xy) -> np.ndarray:
        """Map pixels (N, 2) as (x = col, y = row) -> ground (N, 2) as (north, east), m."""
        p = _rows2(px_xy, "px_xy")
        n0, e0 = self.origin_ne_m
        if self.rotation_rad == 0.0:
            return np.stack([n0 - p[:, 1] * self.gsd_m, e0 + p[:, 0] * self.gsd_m], axis=-1)
        return p @ self._A.T + np.array([n0, e0])

    def px_from_ne(self, ne_m) -> np.ndarray:
        """Ground (N, 2) as (north, east), m -> map pixels (N, 2) as (x = col, y = row)."""
        q = _rows2(ne_m, "ne_m")
        n0, e0 = self.origin_ne_m
        if self.rotation_rad == 0.0:
            return np.stack([(q[:, 1] - e0) / self.gsd_m, (n0 - q[:, 0]) / self.gsd_m], axis=-1)
        return (q - np.array([n0, e0])) @ np.linalg.inv(self._A).T

    def down_m(self, ne_m, ground_down_m: float = 0.0) -> np.ndarray:
        """NED down (m) of the ground at (N, 2) NE points: from the DEM (NaN off it), else ``ground_down_m``."""
        q = _rows2(ne_m, "ne_m")
        if self.dem is None:
            return np.full(q.shape[0], float(ground_down_m))
        return -self.dem.height_m(q[:, 0], q[:, 1])


# --- predicting the window --------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MapWindow:
    """A map pixel rectangle [x0, x0 + width) x [y0, y0 + height) to register a frame against.

    ``H_map_from_image_prior`` (3, 3): the telemetry's image px -> map px homography, or
    None (then :func:`register` matches scale- and rotation-invariant features blind).
    ``margin_px``: how far (map px) the true scene may sit from the prediction (k sigma).
    ``camera_prior``: on relief, the telemetry camera (``K`` (3, 3) OpenCV intrinsics,
    ``R_cam_from_ned`` (3, 3) thesis camera axes, ``camera_ned_m`` (3,)): :func:`register` then
    orthorectifies the frame through the map's DEM instead of the plane of the homography prior.
    ``centre_margin_px``: the same k sigma for the ground point of the frame's centre (smaller: its ray
    is shorter and steeper than the corners'), or None; the dense matcher's turned and scaled search
    looks for the frame's centre within it.
    """

    x0_px: int
    y0_px: int
    width_px: int
    height_px: int
    H_map_from_image_prior: Optional[np.ndarray] = None
    margin_px: float = 0.0
    camera_prior: Optional[tuple[np.ndarray, np.ndarray, np.ndarray]] = None
    centre_margin_px: Optional[float] = None

    def __post_init__(self) -> None:
        if self.width_px < 0 or self.height_px < 0:
            raise ValueError(f"window size must be >= 0 px, got {self.width_px} x {self.height_px}")
        if self.H_map_from_image_prior is not None:
            H = np.array(self.H_map_from_image_prior, dtype=float)
            if H.shape != (3, 3) or not np.isfinite(H).all():
                raise ValueError(f"H_map_from_image_prior must be a finite (3, 3), got shape {H.shape}")
            H.setflags(write=False)
            object.__setattr__(self, "H_map_from_image_prior", H)
        if not (np.isfinite(self.margin_px) and self.margin_px >= 0):
            raise ValueError(f"margin_px must be >= 0, got {self.margin_px}")
        if self.centre_margin_px is not None and not (np.isfinite(self.centre_margin_px) and self.centre_margin_px >= 0):
            raise ValueError(f"centre_margin_px must be >= 0 or None, got {self.centre_margin_px}")

    def clipped(self, shape_px: tuple[int, int]) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1) of the window inside a map of ``shape_px`` = (H, W); x1 <= x0 when empty."""
        h, w = shape_px
        return max(self.x0_px, 0), max(self.y0_px, 0), min(self.x0_px + self.width_px, w), min(self.y0_px + self.height_px, h)


@dataclass(frozen=True, eq=False)
class WindowPrediction:
    """:func:`predict_window`'s answer: ``window`` or None with ``reason``.

    ``reason``: "" (a window), "non_finite" (a NaN/inf pose), "near_horizon" (an image
    corner's ray is less than ``min_depression_rad`` below the horizon), "off_map" (less
    than ``min_overlap`` of the footprint is on the map). ``footprint_ne_m`` (4, 2): the
    image corners on the ground (north, east) m (None unless all four meet the ground);
    ``margin_m``: the k sigma margin, m.
    """

    window: Optional[MapWindow]
    reason: str
    footprint_ne_m: Optional[np.ndarray] = None
    margin_m: float = float("nan")


def ground_homography(
    pos_ned_m,
    att_rad,
    gimbal_rad,
    intrinsics: CameraIntrinsics = CameraIntrinsics(),
    mount: MountGeometry = ZERO_MOUNT,
    ground_down_m: float = 0.0,
) -> np.ndarray:
    """(3, 3) homography image px [x, y, 1] -> ground [north, east, 1] (m) on the plane down = ``ground_down_m``.

    The geolocation of eqs. 3.9-3.14 (localization.geometry) as one matrix: with the
    ray ``a(q) = R_I^c^T C^-1 q`` and the camera centre p, ``ne = p_ne + (g - p_d) a_ne / a_d``.
    One pose: (3,) position, (3,) attitude, (2,) gimbal angles.
    """
    R = R_cam_from_ned(att_rad, gimbal_rad)[0]
    p = camera_center_ned(pos_ned_m, att_rad, gimbal_rad, mount)[0]
    A = R.T @ np.linalg.inv(intrinsics.C)  # rows: north, east, down components of the ray per q
    dz = float(ground_down_m) - p[2]
    return np.stack([p[0] * A[2] + dz * A[0], p[1] * A[2] + dz * A[1], A[2]])


def _corners_px(width_px: int, height_px: int) -> np.ndarray:
    """(4, 2) outer corners of a W x H image (pixel centres are integers): its full extent."""
    w, h = width_px - 0.5, height_px - 0.5
    return np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]])


def _dem_ground_down(dem: HeightGrid, p_cc: np.ndarray, ray_ned: np.ndarray) -> float:
    hit = intersect_ray(dem, p_cc, ray_ned)
    if hit.status[0] == TerrainStatus.OK:
        return float(hit.point_ned_m[0, 2])
    return -float(np.mean(dem.heights_m))  # the optical axis misses the DEM: its mean level


def predict_window(
    ortho: OrthoMap,
    pos_ned_m,
    att_rad,
    gimbal_rad,
    intrinsics: CameraIntrinsics = CameraIntrinsics(),
    mount: MountGeometry = ZERO_MOUNT,
    *,
    horizontal_sigma_m: float,
    attitude_sigma_rad: float,
    altitude_sigma_m: float = 0.0,
    k_sigma: float = 3.0,
    ground_down_m: Optional[float] = None,
    min_depression_rad: float = math.radians(10.0),
    min_overlap: float = 0.5,
    relief: Optional[bool] = None,
) -> WindowPrediction:
    """The map window covering the frame's ground footprint plus a k sigma margin.

    Pose (telemetry): ``pos_ned_m`` (3,), ``att_rad`` (3,) roll, pitch, yaw, ``gimbal_rad``
    (2,) az, el. Its uncertainty: ``horizontal_sigma_m`` (GPS, per axis), ``attitude_sigma_rad``
    (any axis), ``altitude_sigma_m``. A corner at slant range r seen ``dep`` below the horizon
    moves on the ground by ``r sigma_att / sin(dep)`` for an angle error and by
    ``d sigma_alt / h`` (d its horizontal distance) for an altitude error; the margin is
    k times the root sum square with the GPS sigma, the largest over the corners. The
    ground is the plane ``ground_down_m`` (default: the DEM under the optical axis, or 0).
    ``relief`` (default: the map's DEM is not flat): the window carries the telemetry camera
    (``MapWindow.camera_prior``), so that :func:`register` orthorectifies the frame through the DEM.
    """
    if not (horizontal_sigma_m >= 0 and attitude_sigma_rad >= 0 and altitude_sigma_m >= 0 and k_sigma >= 0):
        raise ValueError(
            f"sigmas and k_sigma must be >= 0, got horizontal {horizontal_sigma_m} m, attitude {attitude_sigma_rad} rad, "
            f"altitude {altitude_sigma_m} m, k {k_sigma}"
        )
    pos = np.asarray(pos_ned_m, float).reshape(3)
    att = np.asarray(att_rad, float).reshape(3)
    gim = np.asarray(gimbal_rad, float).reshape(2)
    if not (np.isfinite(pos).all() and np.isfinite(att).all() and np.isfinite(gim).all()):
        return WindowPrediction(None, "non_finite")
    R = R_cam_from_ned(att, gim)[0]
    p_cc = camera_center_ned(pos, att, gim, mount)[0]
    Cinv = np.linalg.inv(intrinsics.C)
    if ground_down_m is None:
        ground = _dem_ground_down(ortho.dem, p_cc, R[2]) if ortho.dem is not None else 0.0
    else:
        ground = float(ground_down_m)
    corners = _corners_px(intrinsics.width_px, intrinsics.height_px)
    rays = (np.c_[corners, np.ones(4)] @ Cinv.T) @ R  # (4, 3) NED ray directions (R^T applied per row)
    depression = np.arcsin(rays[:, 2] / np.linalg.norm(rays, axis=1))
    height = ground - p_cc[2]
    if not (height > 0) or np.min(depression) < min_depression_rad:
        return WindowPrediction(None, "near_horizon")
    lam = height / rays[:, 2]
    ground_pts = p_cc + lam[:, None] * rays  # (4, 3)
    footprint = ground_pts[:, :2]
    slant = np.linalg.norm(ground_pts - p_cc, axis=1)
    horiz = np.linalg.norm(footprint - p_cc[:2], axis=1)
    margin_m = float(
        k_sigma
        * np.max(
            np.sqrt(
                horizontal_sigma_m**2 + (attitude_sigma_rad * slant / np.sin(depression)) ** 2 + (altitude_sigma_m * horiz / height) ** 2
            )
        )
    )
    # the same for the frame's centre (its ray through the plane of the ground)
    ray_c = (np.array([(intrinsics.width_px - 1) / 2.0, (intrinsics.height_px - 1) / 2.0, 1.0]) @ Cinv.T) @ R
    pt_c = p_cc + (height / ray_c[2]) * ray_c
    slant_c = float(np.linalg.norm(pt_c - p_cc))
    dep_c = math.asin(ray_c[2] / float(np.linalg.norm(ray_c)))
    horiz_c = float(np.linalg.norm(pt_c[:2] - p_cc[:2]))
    margin_c_m = float(
        k_sigma
        * math.sqrt(
            horizontal_sigma_m**2 + (attitude_sigma_rad * slant_c / math.sin(dep_c)) ** 2 + (altitude_sigma_m * horiz_c / height) ** 2
        )
    )
    fp_px = ortho.px_from_ne(footprint)
    h, w = ortho.shape_px
    # the share of the footprint on the map (both convex; the map's pixels span [-0.5, W - 0.5])
    map_poly = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]], np.float32)
    inter, _ = cv2.intersectConvexConvex(fp_px.astype(np.float32), map_poly)
    area = float(abs(cv2.contourArea(fp_px.astype(np.float32))))
    if not (area > 0) or inter / area < min_overlap:
        return WindowPrediction(None, "off_map", footprint, margin_m)
    m_px = margin_m / ortho.gsd_m
    x0 = int(np.floor(fp_px[:, 0].min() - m_px))
    y0 = int(np.floor(fp_px[:, 1].min() - m_px))
    x1 = int(np.ceil(fp_px[:, 0].max() + m_px)) + 1
    y1 = int(np.ceil(fp_px[:, 1].max() + m_px)) + 1
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    H_prior = ortho.H_px_from_ne @ ground_homography(pos, att, gim, intrinsics, mount, ground)
    if relief is None:
        relief = ortho.dem is not None and float(np.ptp(ortho.dem.heights_m)) > 0.0
    cam = (_K(intrinsics), R, p_cc) if relief and ortho.dem is not None else None
    window = MapWindow(x0, y0, x1 - x0, y1 - y0, H_prior / H_prior[2, 2], m_px, cam, margin_c_m / ortho.gsd_m)
    return WindowPrediction(window, "", footprint, margin_m)


# --- features ---------------------------------------------------------------------------------

_TILE_PX = 512  # map features are detected per tile, lazily, and cached on the map
_TILE_BORDER_PX = 48  # context around a tile so that its edge keypoints see what the window sees
_TILE_FEATURES = 1500  # strongest keypoints kept per tile
_TILE_OVERFETCH = 4  # a tile's detector keeps this many times _TILE_FEATURES; the core's strongest are kept
_MAX_LEVEL = 4  # the coarsest pyramid level a large footprint is rectified at (16 x the GSD)


def _detector(kind: str, n_features: int) -> Any:
    if kind == "sift":
        return cv2.SIFT.create(nfeatures=n_features)
    if kind == "orb":
        return cv2.ORB.create(nfeatures=n_features, fastThreshold=10)
    if kind == "akaze":
        make = getattr(cv2, "AKAZE_create", None)
        if make is None:
            raise ValueError(f"features='akaze' needs cv2.AKAZE_create, which this OpenCV ({cv2.__version__}) lacks: use 'sift' or 'orb'")
        return make()
    raise ValueError(f"features must be one of {FEATURES}, got {kind!r}")


def _detect(gray: np.ndarray, kind: str, n_features: int, mask: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pts (N, 2) float64 px, response (N,), descriptors (N, D)) of ``gray``."""
    kps, desc = _detector(kind, n_features).detectAndCompute(gray, mask)
    if desc is None or len(kps) == 0:
        return np.zeros((0, 2)), np.zeros(0), np.zeros((0, 128 if kind == "sift" else 32), np.float32 if kind == "sift" else np.uint8)
    pts = np.array([k.pt for k in kps], float)
    resp = np.array([k.response for k in kps], float)
    if kind == "akaze" and len(kps) > n_features:  # AKAZE has no feature cap of its own
        keep = np.argsort(-resp)[:n_features]
        return pts[keep], resp[keep], desc[keep]
    return pts, resp, desc


def _pyramid(ortho: OrthoMap, level: int) -> np.ndarray:
    """The map's grey image at pyramid ``level`` (cv2.pyrDown ``level`` times, cached): level-l pixel x is
    level-0 pixel 2^l x."""
    c = ortho.__dict__["_cache"]
    key = ("gray", level)
    if key not in c:
        c[key] = ortho.gray if level == 0 else cv2.pyrDown(_pyramid(ortho, level - 1))
    return c[key]


def _tile_features(ortho: OrthoMap, kind: str, level: int, tiles: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pts (M, 2) level px, response (M,), desc (M, D)) of the map's ``tiles`` at ``level`` (detected once, cached)."""
    cache = ortho.__dict__["_cache"].setdefault(("features", kind, level), {})
    gray = _pyramid(ortho, level)
    h, w = gray.shape
    parts = []
    store = ortho.__dict__["_cache"].get("tile_store")
    for tx, ty in tiles:
        if (tx, ty) not in cache and store is not None:
            got = store.get(kind, level, tx, ty)
            if got is not None:
                cache[(tx, ty)] = got
        if (tx, ty) not in cache:
            cx0, cy0 = tx * _TILE_PX, ty * _TILE_PX
            bx0, by0 = max(cx0 - _TILE_BORDER_PX, 0), max(cy0 - _TILE_BORDER_PX, 0)
            bx1, by1 = min(cx0 + _TILE_PX + _TILE_BORDER_PX, w), min(cy0 + _TILE_PX + _TILE_BORDER_PX, h)
            pts, resp, desc = _detect(gray[by0:by1, bx0:bx1], kind, _TILE_OVERFETCH * _TILE_FEATURES)
            pts = pts + (bx0, by0)
            lo, hi = np.array([cx0, cy0]) - 0.5, np.array([cx0, cy0]) + _TILE_PX - 0.5
            core = np.flatnonzero(np.all((pts >= lo) & (pts < hi), axis=1))
            keep = core[np.argsort(-resp[core], kind="stable")[:_TILE_FEATURES]]
            cache[(tx, ty)] = (pts[keep], resp[keep], desc[keep])
            if store is not None:
                store.put(kind, level, tx, ty, cache[(tx, ty)])
        parts.append(cache[(tx, ty)])
    return tuple(np.concatenate([p[k] for p in parts]) for k in range(3))  # type: ignore[return-value]


def set_tile_store(ortho: OrthoMap, store: Any) -> None:
    """Give ``ortho`` a store of its tiles' features (e.g. on disk, shared by the runs over one map):
    ``store.get(kind, level, tx, ty)`` returns a tile's (pts (M, 2), response (M,), desc (M, D)) or
    None, ``store.put(kind, level, tx, ty, features)`` keeps one. A tile missing from the in-memory
    cache is asked of the store before it is detected, and a detected one is put there. The store
    must give back exactly what was put: the features are the map image's alone (not its
    georeference), so the registrations are the same with or without it."""
    for m in ("get", "put"):
        if not callable(getattr(store, m, None)):
            raise ValueError(f"a tile store needs a {m}() method, got {type(store).__name__}")
    ortho.__dict__["_cache"]["tile_store"] = store


_TILE_CODE = ("_detector", "_detect", "_tile_features")  # the functions that make a tile's features


def _tile_code() -> bytes:
    """The source of :data:`_TILE_CODE` as this process runs it (looked up now, so a replaced function
    counts), or its code object where there is no source."""
    import inspect
    import marshal

    g = globals()
    parts = []
    for name in _TILE_CODE:
        fn = g[name]
        try:
            parts.append(inspect.getsource(fn).encode())
        except (OSError, TypeError):
            parts.append(marshal.dumps(fn.__code__))
    return b"\0".join(parts)


def tile_key(ortho: OrthoMap) -> str:
    """A hex digest of what the map's tile features depend on: the image, the tiling, the code that
    detects and selects them (:data:`_TILE_CODE`'s source) and this OpenCV. A store keyed by it
    holds only features this process would compute itself: an edited detector or selection (or
    another checkout's) gets a new key, never the features of the code it replaced."""
    import hashlib

    h = hashlib.sha1(np.ascontiguousarray(ortho.image_rgb).data)
    h.update(f"{_TILE_PX}/{_TILE_BORDER_PX}/{_TILE_FEATURES}/{_TILE_OVERFETCH}/{cv2.__version__}".encode())
    h.update(hashlib.sha1(_tile_code()).digest())
    return h.hexdigest()[:20]


def prepare_features(ortho: OrthoMap, features: str = "sift", levels: tuple[int, ...] = (0, 1, 2)) -> int:
    """Detect and cache the map's features on every tile of the given pyramid ``levels`` now (the
    first registrations over a region pay for its tiles otherwise); returns the number of tiles
    (0 for "dense", which keeps no features: its pyramid levels are built)."""
    if features != "dense":
        _detector(features, 1)
    n = 0
    for level in levels:
        if not (isinstance(level, int) and 0 <= level <= _MAX_LEVEL):
            raise ValueError(f"levels must be integers in [0, {_MAX_LEVEL}], got {levels}")
        h, w = _pyramid(ortho, level).shape
        if features == "dense":
            continue
        tiles = [(tx, ty) for ty in range((h - 1) // _TILE_PX + 1) for tx in range((w - 1) // _TILE_PX + 1)]
        _tile_features(ortho, features, level, tiles)
        n += len(tiles)
    return n


def _map_features(
    ortho: OrthoMap,
    kind: str,
    rect: tuple[int, int, int, int],
    max_n: int,
    level: int = 0,
    region: Optional[np.ndarray] = None,
    grow_px: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The strongest ``max_n`` map features inside ``rect`` = (x0, y0, x1, y1) (level-0 px), and, if given, inside
    the convex quad ``region`` (4, 2) level-0 px grown by ``grow_px``: (pts (M, 2) level-0 px, desc (M, D))."""
    f = float(2**level)
    x0, y0, x1, y1 = (int(v) for v in (np.floor(rect[0] / f), np.floor(rect[1] / f), np.ceil(rect[2] / f), np.ceil(rect[3] / f)))
    h, w = _pyramid(ortho, level).shape
    x1, y1 = min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return np.zeros((0, 2)), np.zeros((0, 1))
    tiles = [(tx, ty) for ty in range(y0 // _TILE_PX, (y1 - 1) // _TILE_PX + 1) for tx in range(x0 // _TILE_PX, (x1 - 1) // _TILE_PX + 1)]
    pts, resp, desc = _tile_features(ortho, kind, level, tiles)
    pts = pts * f  # level-0 px
    inside = (pts[:, 0] >= rect[0]) & (pts[:, 0] <= rect[2] - 1) & (pts[:, 1] >= rect[1]) & (pts[:, 1] <= rect[3] - 1)
    if region is not None:
        inside &= _in_quad(pts, region, grow_px)
    idx = np.flatnonzero(inside)
    idx = idx[np.argsort(-resp[idx], kind="stable")[:max_n]]
    return pts[idx], desc[idx]


def _in_quad(pts: np.ndarray, quad: np.ndarray, grow_px: float) -> np.ndarray:
    """(N,) bool: points (N, 2) inside the convex quad (4, 2) pushed out by ``grow_px`` along each edge's normal."""
    edges = np.roll(quad, -1, axis=0) - quad
    orient = np.sign(np.sum(edges[:, 0] * np.roll(edges[:, 1], -1) - edges[:, 1] * np.roll(edges[:, 0], -1)))
    normal = orient * np.stack([-edges[:, 1], edges[:, 0]], axis=-1) / np.linalg.norm(edges, axis=1)[:, None]  # inward
    dist = np.einsum("nkd,kd->nk", pts[:, None, :] - quad[None, :, :], normal)
    return np.all(dist >= -grow_px, axis=1)


def _match(
    q_desc: np.ndarray,
    t_desc: np.ndarray,
    ratio: float,
    q_pts: Optional[np.ndarray] = None,
    t_pts: Optional[np.ndarray] = None,
    gate_px: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """(query index, train index) of the matches passing Lowe's ratio test among the candidates within ``gate_px``."""
    if len(q_desc) < 1 or len(t_desc) < 2:
        return np.zeros(0, int), np.zeros(0, int)
    norm = cv2.NORM_L2 if q_desc.dtype == np.float32 else cv2.NORM_HAMMING
    matcher = cv2.BFMatcher(norm)
    if np.isfinite(gate_px) and q_pts is not None and t_pts is not None:
        q32, t32 = q_pts.astype(np.float32), t_pts.astype(np.float32)
        dx = np.subtract.outer(q32[:, 0], t32[:, 0])
        dy = np.subtract.outer(q32[:, 1], t32[:, 1])
        mask = (dx * dx + dy * dy <= np.float32(gate_px * gate_px)).view(np.uint8)
        knn = matcher.knnMatch(q_desc, t_desc, k=2, mask=mask, compactResult=True)
    else:
        knn = matcher.knnMatch(q_desc, t_desc, k=2)
    qi, ti = [], []
    for m in knn:
        if len(m) == 2 and m[0].distance < ratio * m[1].distance:
            qi.append(m[0].queryIdx)
            ti.append(m[0].trainIdx)
    return np.array(qi, int), np.array(ti, int)


# --- dense matching: patch NCC of the gradient structure ---------------------------------------

_DENSE_PATCHES = 40  # the patch side is chosen for about this many patches over the footprint ...
_DENSE_PATCH_PX = (32, 64)  # ... within these sides (rectified px); patches do not overlap: independent errors
_DENSE_MIN_NCC = 0.3  # a patch's correlation peak below this is no match
_DENSE_DISTINCT = 0.9  # ... nor one whose runner-up (more than 2 px away) reaches 0.9 of it
_DENSE_GLOBAL_MIN_NCC = 0.15  # the global shift's peak (a large template: lower correlations are significant)
_DENSE_GLOBAL_EXCLUDE_PX = 4  # ... its runner-up is looked for beyond this (coarse px): a large template's peak is broad
_DENSE_CANDIDATES = 3  # global shifts tried (the best correlation peaks), each judged by its patches
_DENSE_COARSE = 1  # the global shift is searched this many pyramid levels coarser (2 x: more tolerant of rotation)
_DENSE_ROT_ALLOW = 0.06  # patch search radius per px from the frame's centre after the global shift (rotation, scale)
_DENSE_AREA_FACTOR = 2  # patches are cheap: rectify at 2 x the feature path's area before going down a level
_DENSE_SCALE_STEP = 1.07  # the scales tried (dense_scale_max): 1, 1.07^+-1, 1.07^+-2, ...
_DENSE_TURN_STEP_DEG = 3.0  # the turns of the rectified frame tried (dense_turn_deg): 0, +-3, +-6, ... deg


def _scales(max_factor: float) -> tuple[float, ...]:
    """The scales tried for a search within [1 / ``max_factor``, ``max_factor``]: 1 first, then
    ``_DENSE_SCALE_STEP`` ^ +-1, ^ +-2, ..."""
    n = int(math.floor(math.log(max_factor) / math.log(_DENSE_SCALE_STEP) + 1e-9))
    out = [1.0]
    for i in range(1, n + 1):
        out += [_DENSE_SCALE_STEP**-i, _DENSE_SCALE_STEP**i]
    return tuple(out)


def _turns_rad(max_deg: float) -> tuple[float, ...]:
    """The turns tried for a search of +-``max_deg``: 0 first, then +-step, +-2 step, ... (rad)."""
    n = int(math.floor(max_deg / _DENSE_TURN_STEP_DEG + 1e-9))
    out = [0.0]
    for i in range(1, n + 1):
        out += [math.radians(i * _DENSE_TURN_STEP_DEG), -math.radians(i * _DENSE_TURN_STEP_DEG)]
    return tuple(out)


def _structure(gray: np.ndarray) -> np.ndarray:
    """The gradient magnitude (float32) of a grey image blurred by 1 px: edges whatever their polarity or
    colours, so that a field that changed colour or a shifted contrast keeps its outline.

    The magnitude is numpy's (each pixel rounded once per operation, as IEEE says): cv2.magnitude's
    SIMD path approximates, and which pixels it rounds which way depends on where in memory the
    arrays lie (numpy's allocator: 16-byte aligned, the rest the process's allocation history), so a
    flight's registrations moved in the last bits with its timing (docs/registration.md)."""
    g = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 1.0)
    gx, gy = cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1)
    return np.sqrt(gx * gx + gy * gy)


def _subpixel(res: np.ndarray, px: int, py: int) -> tuple[float, float]:
    """Sub-pixel (x, y) of the peak at integer (px, py) of a correlation surface: a parabola through its 3
    neighbours per axis."""
    h, w = res.shape
    dx = dy = 0.0
    if 0 < px < w - 1:
        a, b, c = res[py, px - 1], res[py, px], res[py, px + 1]
        den = a - 2.0 * b + c
        dx = float(0.5 * (a - c) / den) if den < 0 else 0.0
    if 0 < py < h - 1:
        a, b, c = res[py - 1, px], res[py, px], res[py + 1, px]
        den = a - 2.0 * b + c
        dy = float(0.5 * (a - c) / den) if den < 0 else 0.0
    return px + dx, py + dy


def _peaks(res: np.ndarray, n: int, exclude_px: int) -> list[tuple[float, float, float]]:
    """The ``n`` highest peaks (x, y sub-pixel, value) of a correlation surface, each more than ``exclude_px``
    (per axis) from the higher ones; the last entry's value is then the runner-up of the one before."""
    work = res.copy()
    out = []
    for _ in range(n):
        _, top, _, (px, py) = cv2.minMaxLoc(work)
        if top <= -1.0:
            break
        x, y = _subpixel(res, px, py)
        out.append((x, y, float(top)))
        e = exclude_px
        work[max(py - e, 0) : py + e + 1, max(px - e, 0) : px + e + 1] = -1.0
    return out


def _ncc(area: np.ndarray, tpl: np.ndarray, x: float, y: float, r: float, origin: tuple[int, int]) -> tuple[Optional[np.ndarray], int, int]:
    """Normalised correlation of ``tpl`` over ``area`` (whose pixel (0, 0) is at ``origin``) for top-left
    places within r px of (x, y): (surface or None when the search leaves the area, its origin x, y)."""
    th, tw = tpl.shape
    ah, aw = area.shape
    ax0, ay0 = max(int(math.floor(x - r)) - origin[0], 0), max(int(math.floor(y - r)) - origin[1], 0)
    ax1, ay1 = min(int(math.ceil(x + r)) + tw - origin[0], aw), min(int(math.ceil(y + r)) + th - origin[1], ah)
    if ax1 - ax0 < tw + 2 or ay1 - ay0 < th + 2:
        return None, 0, 0
    return cv2.matchTemplate(area[ay0:ay1, ax0:ax1], tpl, cv2.TM_CCOEFF_NORMED), ax0 + origin[0], ay0 + origin[1]


def _map_structure(ortho: OrthoMap, level: int, box: tuple[int, int, int, int]) -> tuple[np.ndarray, tuple[int, int]]:
    """The map's structure image at ``level`` over ``box`` = (x0, y0, x1, y1) level px (clipped), and its origin."""
    g = _pyramid(ortho, level)
    h, w = g.shape
    x0, y0, x1, y1 = max(box[0], 0), max(box[1], 0), min(box[2], w), min(box[3], h)
    if x1 <= x0 or y1 <= y0:
        return np.zeros((0, 0), np.float32), (x0, y0)
    return _structure(g[y0:y1, x0:x1]), (x0, y0)


@dataclass(frozen=True)
class _DenseSearch:
    """Where the dense matcher looks and with what patches: the map ``ortho`` at pyramid ``level``, the
    rectified frame's pixel (0, 0) at level px ``rect_origin``, the global shift within ``gate_px``
    (level px) of its prediction, about ``n_patches`` patches of a side within ``patch_px`` (min, max)."""

    ortho: OrthoMap
    level: int
    rect_origin: tuple[int, int]
    gate_px: float
    n_patches: int = _DENSE_PATCHES
    patch_px: tuple[int, int] = _DENSE_PATCH_PX


def _dense_matches(
    rect: np.ndarray,
    valid: np.ndarray,
    search: _DenseSearch,
    rotations_rad: tuple[float, ...] = (0.0,),
    scales: tuple[float, ...] = (1.0,),
    n_candidates: int = _DENSE_CANDIDATES,
    centre_gate_px: Optional[float] = None,
) -> tuple[np.ndarray, np.ndarray, str]:
    """Patch correspondences between the rectified frame and the map at pyramid ``level``.

    ``rect`` (h, w) grey with its ``valid`` mask; ``search`` (:class:`_DenseSearch`): the map, the level,
    where ``rect`` lies on it, the gate and the patches. First candidate global shifts: the best peaks
    of the frame's largest valid centred square correlated with the map within ``gate_px`` (level
    px), ``_DENSE_COARSE`` levels coarser. Then, for each candidate, every textured patch within a few
    px (plus the rotation allowance) of its shifted place; the candidate with the most patch matches
    wins (a wrong shift finds few). The patch side is chosen for about ``n_patches`` patches over the
    footprint, within ``patch_px`` (min, max).

    ``rotations_rad``: the rectified frame turned about its centre by each of these angles (the
    telemetry's heading and attitude error turn the rectified frame against the map, and a turn of a
    few degrees already blurs the large square's correlation): the global search runs on every turned
    frame, the ``n_candidates`` best peaks over all of them are judged by their patches (on their
    own turned frame) that agree on one affine map (:func:`_affine_agreeing`), the winner's patches
    are looked for again within a few px of where that map puts them (guided), and its frame points
    are turned back. ``scales``: the same for the frame scaled about its centre (an altitude or tilt
    error scales it), every scale with every turn. ``n_candidates``: the global peaks judged (over
    all turns and scales; without turns and scales: the peaks of the one search);
    ``centre_gate_px`` (level px): the turned and scaled search's global shift is looked for within
    this of its prediction (the turns and scales take up what moves the frame's edges more than its
    centre: the heading, the tilt and the altitude error), default ``gate_px``. (0,) and
    (1,) (the defaults): the frame as rectified. Returns (rect points, map points) in level px and a
    sentence on a failure ("" otherwise).
    """
    if tuple(rotations_rad) == (0.0,) and tuple(scales) == (1.0,):
        r_pts, m_pts, why, _ = _dense_one(rect, valid, search, n_peaks=n_candidates)
        return r_pts, m_pts, why
    global_search = search if centre_gate_px is None else replace(search, gate_px=min(search.gate_px, centre_gate_px))
    h, w = rect.shape
    centre = ((w - 1) / 2.0, (h - 1) / 2.0)
    turned = []
    pool: list[tuple[float, int, tuple[float, float, float]]] = []
    why = ""
    hyps = [(a, sc) for sc in scales for a in rotations_rad]
    for j, (a, sc) in enumerate(hyps):
        M = cv2.getRotationMatrix2D(centre, math.degrees(a), sc)  # counter-clockwise on screen by a
        rr = cv2.warpAffine(rect, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        vv = cv2.warpAffine(valid, M, (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        vv[[0, -1], :] = 0  # the distance transform takes the image's edge for no edge:
        vv[:, [0, -1]] = 0  # the frame turned into a corner must not reach it
        turned.append((M, rr, vv))
        _, _, why_j, cands = _dense_one(rr, vv, global_search, cands_only=True)
        why = why or why_j
        pool += [(c[2], j, c) for c in cands]
    if not pool:
        return np.zeros((0, 2)), np.zeros((0, 2)), why
    pool.sort(key=lambda t: (-t[0], t[1]))
    # each candidate judged by its patches that agree on one affine map (a wrong shift's matches scatter),
    # then the winner's patches looked for again where that map puts them (guided: a few px)
    best: tuple[int, int, Optional[np.ndarray]] = (0, -1, None)
    for _, j, c in pool[:n_candidates]:
        M, rr, vv = turned[j]
        r_pts, m_pts, _, _ = _dense_one(rr, vv, search, given=[c])
        n_ok, A = _affine_agreeing(r_pts, m_pts)
        if n_ok > best[0]:
            best = (n_ok, j, A)
    n_ok, j, A = best
    if A is None:
        return np.zeros((0, 2)), np.zeros((0, 2)), ""
    M, rr, vv = turned[j]
    r_pts, m_pts, _, _ = _dense_one(rr, vv, search, affine=A)
    if len(r_pts) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2)), ""
    Mi = cv2.invertAffineTransform(M)  # turned rect px -> rect px
    local = r_pts - search.rect_origin
    back = local @ Mi[:, :2].T + Mi[:, 2] + search.rect_origin
    return back, m_pts, ""


_DENSE_AGREE_PX = 3.0  # patches agreeing on an affine map: within this (level px) of it


def _affine_agreeing(r_pts: np.ndarray, m_pts: np.ndarray) -> tuple[int, Optional[np.ndarray]]:
    """How many of the correspondences (N, 2) -> (N, 2) agree (within ``_DENSE_AGREE_PX``) on one affine
    map, by RANSAC, and that map (2, 3) refitted to them; (0, None) for fewer than 4 points or no fit."""
    if len(r_pts) < 4:
        return 0, None
    A, mask = cv2.estimateAffine2D(r_pts, m_pts, method=cv2.RANSAC, ransacReprojThreshold=_DENSE_AGREE_PX, maxIters=2000, confidence=0.999)
    if A is None or mask is None:
        return 0, None
    keep = mask.ravel().astype(bool)
    if keep.sum() < 3:
        return 0, None
    A_ls, _ = cv2.estimateAffine2D(r_pts[keep], m_pts[keep], method=cv2.LMEDS)
    return int(keep.sum()), (A_ls if A_ls is not None else A)


def _dense_one(
    rect: np.ndarray,
    valid: np.ndarray,
    search: _DenseSearch,
    cands_only: bool = False,
    given: Optional[list[tuple[float, float, float]]] = None,
    n_peaks: int = _DENSE_CANDIDATES,
    affine: Optional[np.ndarray] = None,
) -> tuple[np.ndarray, np.ndarray, str, list[tuple[float, float, float]]]:
    """:func:`_dense_matches` at one turn and scale: (rect points, map points, a sentence on a failure, the global
    candidates (shift x, shift y, NCC)). ``cands_only``: stop after the global search; ``given``: skip it
    and judge these candidates by their patches; ``n_peaks``: the global peaks kept; ``affine`` (2, 3):
    guided, no global search: each patch is looked for within a few px of where this map of level px
    (rect -> map) puts it."""
    empty = np.zeros((0, 2))
    ortho, level, gate_px, n_patches, patch_px = search.ortho, search.level, search.gate_px, search.n_patches, search.patch_px
    ox, oy = search.rect_origin
    ok = (valid > 0).astype(np.uint8)
    # coarse: pyrDown keeps the even pixels, so coarse px a is rect px k a
    k = 2**_DENSE_COARSE
    rect_g, ok_g = rect, ok
    for _ in range(_DENSE_COARSE):
        rect_g, ok_g = cv2.pyrDown(rect_g), (cv2.pyrDown(ok_g * 255) == 255).astype(np.uint8)
    dist = cv2.distanceTransform(ok_g, cv2.DIST_L2, 5)
    _, dmax, _, (cx, cy) = cv2.minMaxLoc(dist)
    half = int(dmax / math.sqrt(2.0)) - 1
    if half < 8:
        return empty, empty, "the footprint is too small for the global shift", []
    if given is None:
        tpl = _structure(rect_g)[cy - half : cy + half, cx - half : cx + half]
        pred_x, pred_y = ox / k + cx - half, oy / k + cy - half  # the square's top-left, coarse-level px
        r_g = gate_px / k
        pad = int(math.ceil(r_g)) + 2 * half + 8
        box_g = (int(pred_x) - pad, int(pred_y) - pad, int(pred_x) + pad, int(pred_y) + pad)
        area_g, org_g = _map_structure(ortho, level + _DENSE_COARSE, box_g)
        res, rx0, ry0 = _ncc(area_g, tpl, pred_x, pred_y, r_g, org_g)
        if res is None:
            return empty, empty, "the global search leaves the map", []
        peaks = _peaks(res, n_peaks, _DENSE_GLOBAL_EXCLUDE_PX)
        cands = [(k * (x + rx0 - pred_x), k * (y + ry0 - pred_y), v) for x, y, v in peaks]
        cands = [c for c in cands if c[2] >= _DENSE_GLOBAL_MIN_NCC]
        if not cands:
            return empty, empty, f"no global correlation peak (best {float(res.max()):.2f})", []
        if cands_only:
            return empty, empty, "", cands
    else:
        cands = given
    # patches: a grid of non-overlapping squares, fully valid and textured; larger where the footprint allows
    # (a 48-64 px patch of the gradient is far more often right across a change of season than a 24 px one)
    s_r = _structure(rect)
    P = int(np.clip(math.sqrt(float(np.count_nonzero(ok)) / n_patches), *patch_px))
    inside = cv2.erode(ok, np.ones((P, P), np.uint8))
    texture = float(np.std(s_r[ok > 0]))
    ccx, ccy = k * cx, k * cy  # the global square's centre, rect px
    c = (P - 1) / 2.0  # a patch's centre from its top-left, in rect and in map px alike
    grid = [
        (u, v)
        for v in range(0, rect.shape[0] - P + 1, P)
        for u in range(0, rect.shape[1] - P + 1, P)
        if inside[v + P // 2, u + P // 2] and float(s_r[v : v + P, u : u + P].std()) >= 0.3 * texture
    ]
    if affine is not None:  # guided: the shift of each patch from the map given
        cands = [(0.0, 0.0, 1.0)]
        hh, ww = rect.shape
        box = np.array([[ox, oy], [ox + ww, oy], [ox, oy + hh], [ox + ww, oy + hh]], float)
        moved = box @ affine[:, :2].T + affine[:, 2] - box
        reach = int(math.ceil(np.abs(moved).max())) + k + 4 + P
    else:
        reach = int(math.ceil(max(abs(cd[0]) for cd in cands) + max(abs(cd[1]) for cd in cands))) + k + 4 + P
        reach += int(_DENSE_ROT_ALLOW * math.hypot(*rect.shape))
    area, org = _map_structure(ortho, level, (ox - reach, oy - reach, ox + rect.shape[1] + reach, oy + rect.shape[0] + reach))
    best: tuple[list, list] = ([], [])
    for sx, sy, _ in cands:
        r_pts, m_pts = [], []
        for u, v in grid:
            if affine is not None:
                q = affine[:, :2] @ np.array([ox + u + c, oy + v + c]) + affine[:, 2]
                radius = k + 2.0
                res, rx0, ry0 = _ncc(area, s_r[v : v + P, u : u + P], float(q[0]) - c, float(q[1]) - c, radius, org)
            else:
                radius = k + 2.0 + _DENSE_ROT_ALLOW * math.hypot(u + c - ccx, v + c - ccy)
                res, rx0, ry0 = _ncc(area, s_r[v : v + P, u : u + P], ox + u + sx, oy + v + sy, radius, org)
            if res is None:
                continue
            pk = _peaks(res, 2, 2)
            if pk[0][2] < _DENSE_MIN_NCC or (len(pk) > 1 and pk[1][2] >= _DENSE_DISTINCT * pk[0][2]):
                continue
            r_pts.append((ox + u + c, oy + v + c))
            m_pts.append((pk[0][0] + rx0 + c, pk[0][1] + ry0 + c))
        if len(r_pts) > len(best[0]):
            best = (r_pts, m_pts)
    return np.array(best[0], float).reshape(-1, 2), np.array(best[1], float).reshape(-1, 2), "", cands


# --- the homography fit ---------------------------------------------------------------------


def _normaliser(pts: np.ndarray) -> np.ndarray:
    """Hartley's similarity: centroid to 0, mean distance to sqrt(2). (3, 3)."""
    c = pts.mean(axis=0)
    d = float(np.mean(np.linalg.norm(pts - c, axis=1)))
    s = math.sqrt(2.0) / d if d > 0 else 1.0
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class HomographyFit:
    """Least-squares homography image px -> map px, residuals in map px (noise on the map side).

    ``H`` (3, 3) with ``H[2, 2] = 1``. ``cov_H`` (9, 9): first-order covariance of H's
    entries (row-major) from the residuals, ``sigma_px^2 (J^T J)^-1`` pushed through the
    parametrisation (rank 8, or 6 for an affine fit). ``sigma_px``: residual standard
    deviation per axis, ``sqrt(RSS / (2N - p))``; ``rms_px``: RMS residual length;
    ``residuals_px`` (N, 2) map minus fitted.
    """

    H: np.ndarray
    cov_H: np.ndarray
    sigma_px: float
    rms_px: float
    residuals_px: np.ndarray
    n_points: int
    n_params: int
    converged: bool


def _proj_jac(Hn: np.ndarray, x: np.ndarray, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mapped points (N, 2) and their Jacobian (2N, p) w.r.t. the free entries of Hn (row-major index ``free``)."""
    xh = np.c_[x, np.ones(len(x))]
    num = xh @ Hn[:2].T
    w = xh @ Hn[2]
    uv = num / w[:, None]
    n = len(x)
    J9 = np.zeros((n, 2, 9))
    J9[:, 0, 0:3] = xh / w[:, None]
    J9[:, 1, 3:6] = xh / w[:, None]
    J9[:, 0, 6:9] = -uv[:, 0:1] * xh / w[:, None]
    J9[:, 1, 6:9] = -uv[:, 1:2] * xh / w[:, None]
    return uv, J9[:, :, free].reshape(2 * n, len(free))


def refine_homography(image_px, map_px, H_init=None, *, affine: bool = False, max_iter: int = 30) -> HomographyFit:
    """Levenberg-Marquardt fit of H (image px -> map px) to (N, 2) correspondences, from ``H_init``.

    Minimises the map-side squared residuals in Hartley-normalised coordinates (so that
    H[2, 2] = 1 is a safe gauge). ``affine=True`` fixes the projective row to (0, 0, 1):
    6 parameters; its mapped-point variance is then the closed form of linear least
    squares, ``sigma^2 (1/N + (x - xbar)^T S^-1 (x - xbar))`` per axis for an exact fit.
    ``H_init`` defaults to the DLT (OpenCV, all points). Needs N >= 5 (affine: 4).
    """
    x = _rows2(image_px, "image_px")
    y = _rows2(map_px, "map_px")
    if x.shape != y.shape:
        raise ValueError(f"image_px and map_px must have the same shape, got {x.shape} and {y.shape}")
    p = 6 if affine else 8
    n = x.shape[0]
    if 2 * n <= p:
        raise ValueError(f"a {'n affine' if affine else ' homography'} fit needs more than {p // 2} points, got {n}")
    if H_init is None:
        H0, _ = cv2.findHomography(x, y, 0)
        if H0 is None:
            raise ValueError("the DLT found no homography for these points (degenerate configuration)")
    else:
        H0 = np.asarray(H_init, float)
    Tx, Ty = _normaliser(x), _normaliser(y)
    xn, yn = _apply_h(Tx, x), _apply_h(Ty, y)
    Hn = Ty @ H0 @ np.linalg.inv(Tx)
    Hn = Hn / Hn[2, 2]
    if affine:
        Hn[2, :2] = 0.0
        Hn = Hn / Hn[2, 2]
    free = np.arange(6) if affine else np.arange(8)
    uv, J = _proj_jac(Hn, xn, free)
    r = (yn - uv).ravel()
    cost = float(r @ r)
    lam = 1e-3
    converged = False
    for _ in range(max_iter):
        JtJ = J.T @ J
        g = J.T @ r
        try:
            step = np.linalg.solve(JtJ + lam * np.diag(np.diag(JtJ)), g)
        except np.linalg.LinAlgError:
            break
        cand = Hn.copy().ravel()
        cand[free] += step
        Hc = cand.reshape(3, 3)
        uv_c, J_c = _proj_jac(Hc, xn, free)
        r_c = (yn - uv_c).ravel()
        cost_c = float(r_c @ r_c)
        if np.isfinite(cost_c) and cost_c <= cost:
            small = np.max(np.abs(step)) < 1e-12 or cost - cost_c <= 1e-15 * max(cost, 1e-300)
            Hn, uv, J, r, cost = Hc, uv_c, J_c, r_c, cost_c
            lam = max(lam / 10.0, 1e-12)
            if small:
                converged = True
                break
        else:
            lam *= 10.0
            if lam > 1e8:
                converged = True  # no step lowers the cost: at the minimum to rounding
                break
    dof = 2 * n - p
    s2_n = cost / dof  # normalised map units^2
    JtJ = J.T @ J
    cov_theta = s2_n * np.linalg.pinv(JtJ)
    # vec_r(A X B) = (A kron B^T) vec_r(X): raw H = Ty^-1 Hn Tx, then the gauge H[2, 2] = 1
    G = np.kron(np.linalg.inv(Ty), Tx.T)[:, free]
    H_raw = np.linalg.inv(Ty) @ Hn @ Tx
    c = H_raw[2, 2]
    H = H_raw / c
    P = (np.eye(9) - np.outer(H.ravel(), np.eye(9)[8])) / c
    cov_H = P @ G @ cov_theta @ G.T @ P.T
    res_px = y - _apply_h(H, x)
    s_y = Ty[0, 0]
    return HomographyFit(
        H=H,
        cov_H=0.5 * (cov_H + cov_H.T),
        sigma_px=math.sqrt(s2_n) / s_y,
        rms_px=float(np.sqrt(np.mean(np.sum(res_px**2, axis=1)))),
        residuals_px=res_px,
        n_points=n,
        n_params=p,
        converged=converged,
    )


# --- registration ----------------------------------------------------------------------------


class RegStatus(str, Enum):
    """Why a registration did (or did not) produce a homography; the value names it in metrics."""

    OK = "ok"
    TOO_FEW_MATCHES = "too_few_matches"  # fewer ratio-test matches than min_inliers (featureless, blur, cloud)
    TOO_FEW_INLIERS = "too_few_inliers"  # RANSAC kept fewer than min_inliers
    WINDOW_OFF_MAP = "window_off_map"  # no window, or it is (almost) entirely off the map
    DEGENERATE = "degenerate"  # the fit exists but is not a usable view (collinear inliers, mirror, horizon, scale)


@dataclass(frozen=True, eq=False)
class Registration:
    """:func:`register`'s result. Arrays are empty and ``H_map_from_image`` None unless ``status`` is OK.

    ``H_map_from_image`` (3, 3): image px -> map px. ``n_matches``: ratio-test matches
    (within the gate); ``n_inliers``: correspondences of the final fit; ``inlier_ratio``
    = n_inliers / n_matches. ``image_px``, ``map_px`` (n_inliers, 2): the inliers.
    ``fit``: the least-squares fit (its ``cov_H`` and ``sigma_px`` make the covariance of
    :func:`map_point`). ``detail``: a sentence for logs.
    """

    status: RegStatus
    H_map_from_image: Optional[np.ndarray] = None
    n_matches: int = 0
    n_inliers: int = 0
    inlier_ratio: float = 0.0
    image_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    map_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    fit: Optional[HomographyFit] = None
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.status is RegStatus.OK


def _fail(status: RegStatus, detail: str, n_matches: int = 0, n_inliers: int = 0) -> Registration:
    return Registration(status, None, n_matches, n_inliers, n_inliers / n_matches if n_matches else 0.0, detail=detail)


def _ransac(src: np.ndarray, dst: np.ndarray, ransac_px: float) -> tuple[Optional[np.ndarray], np.ndarray]:
    if len(src) < 4:
        return None, np.zeros(len(src), bool)
    H, mask = cv2.findHomography(src, dst, cv2.USAC_MAGSAC, ransac_px, maxIters=2000, confidence=0.999)
    if H is None or mask is None:
        return None, np.zeros(len(src), bool)
    return H, mask.ravel().astype(bool)


def _gray(image) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
        raise ValueError(f"image_rgb must be (H, W, 3) uint8 RGB or (H, W) uint8 grey, got shape {img.shape} dtype {img.dtype}")
    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def _rectify_dem(
    src: np.ndarray,
    ortho: OrthoMap,
    cam: tuple[np.ndarray, np.ndarray, np.ndarray],
    origin: tuple[int, int],
    size: tuple[int, int],
    f: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthorectify the grey frame ``src`` through the map's DEM: rect px (i, j) is level-0 map px
    ((origin + (j, i)) f), its ground point (DEM) projected by the camera ``cam`` = (K, R_cam_from_ned,
    camera_ned_m). Returns (rect (h, w) uint8, valid (h, w) uint8 0/255, lut (h, w, 2) float32: the
    frame px (x, y) of each rect px, NaN where the ground is off the DEM or behind the camera)."""
    K, R_ci, p_c = cam
    w, h = size
    jj, ii = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    px = np.c_[((jj.ravel() + origin[0]) * f), ((ii.ravel() + origin[1]) * f)]
    ne = ortho.ne_from_px(px)
    down = ortho.down_m(ne)
    X = (np.c_[ne, down] - p_c) @ (_R_CV_FROM_CAM @ R_ci).T  # OpenCV camera axes
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(X[:, 2] > 1e-6, X[:, 2], np.nan)
        u = K[0, 0] * X[:, 0] / z + K[0, 2]
        v = K[1, 1] * X[:, 1] / z + K[1, 2]
    lut = np.stack([u, v], axis=-1).reshape(h, w, 2).astype(np.float32)
    ih, iw = src.shape
    inside = (
        np.isfinite(lut).all(axis=-1)
        & (lut[..., 0] >= -0.5)
        & (lut[..., 0] <= iw - 0.5)
        & (lut[..., 1] >= -0.5)
        & (lut[..., 1] <= ih - 0.5)
    )
    mx = np.where(inside, lut[..., 0], -1.0).astype(np.float32)
    my = np.where(inside, lut[..., 1], -1.0).astype(np.float32)
    rect = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    valid = np.where(inside, 255, 0).astype(np.uint8)
    valid[[0, -1], :] = 0  # the footprint through the DEM may overrun the planar box: its edge is no frame edge,
    valid[:, [0, -1]] = 0  # but patches and the dense matcher's square must stay inside the box
    return rect, valid, lut


def _lookup(lut: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear samples (N, 2) of ``lut`` (h, w, 2) at rect px ``pts`` (N, 2) as (x, y); NaN outside."""
    h, w = lut.shape[:2]
    x, y = pts[:, 0], pts[:, 1]
    x0 = np.clip(np.floor(x).astype(int), 0, w - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, h - 2)
    ax, ay = (x - x0)[:, None], (y - y0)[:, None]
    out = (
        lut[y0, x0] * (1 - ax) * (1 - ay)
        + lut[y0, x0 + 1] * ax * (1 - ay)
        + lut[y0 + 1, x0] * (1 - ax) * ay
        + lut[y0 + 1, x0 + 1] * ax * ay
    ).astype(float)
    out[(x < 0) | (y < 0) | (x > w - 1) | (y > h - 1)] = np.nan
    return out


_MIN_INLIERS_FEATURES = 15  # default min_inliers for keypoint features (plentiful, a few wrong)
_MIN_INLIERS_DENSE = 10  # ... for dense patches (about 40 over a footprint, rarely wrong)
_MIN_WINDOW_PX = 32  # a window narrower than this (after clipping to the map) has too little to match


def register(
    image_rgb,
    ortho: OrthoMap,
    window: Optional[MapWindow],
    *,
    features: str = "sift",
    ratio: float = 0.75,
    ransac_px: float = 3.0,
    min_inliers: Optional[int] = None,
    max_features: int = 1000,
    max_map_features: int = 2000,
    max_rect_area_px: int = 250_000,
    dense_patches: int = _DENSE_PATCHES,
    dense_min_patch_px: int = _DENSE_PATCH_PX[0],
    dense_turn_deg: float = 0.0,
    dense_scale_max: float = 1.0,
    dense_candidates: int = _DENSE_CANDIDATES,
) -> Registration:
    """Register a frame (H, W, 3) uint8 RGB (or (H, W) grey) to the map inside ``window``.

    ``features``: "sift" (default; the most accurate), "orb" (faster, coarser), "akaze" (if this
    OpenCV has it), or "dense": patches of the gradient structure correlated with the map's (NCC),
    which survive a change of colours, contrast and crop texture that keypoint descriptors do not
    (docs/registration.md); it needs a prior, and finds one by SIFT when the window has none.

    With the window's telemetry prior the frame is first rectified into the map's pixel grid
    (blurred before down-sampling), so both images share the map's GSD and north-up axes,
    and a match is searched only within the window's margin (+ 2 ``ransac_px``) of its
    predicted place. A footprint larger than ``max_rect_area_px`` (dense: twice that) is
    rectified at a coarser level of the map's pyramid (2^l x the GSD, matched against that
    level). Without a prior, scale- and rotation-invariant features are matched blind to get
    one, then the same rectified pass runs. RANSAC (MAGSAC++, threshold ``ransac_px`` map px)
    picks the inliers; :func:`refine_homography` fits them, and the matches within
    ``ransac_px`` of that fit are refitted once. ``min_inliers`` defaults to 15 (keypoints) or
    10 (dense). ``ratio`` (Lowe's test), ``max_features`` (the frame's keypoints) and
    ``max_map_features`` (the map's strongest, in the footprint grown by the gate) concern
    keypoints only; ``dense_patches`` (about this many patches over the footprint),
    ``dense_min_patch_px`` (their smallest side, rectified px) and ``dense_turn_deg`` (the rectified
    frame is also tried turned by up to this much, in 3 deg steps, against the telemetry's heading
    error; 0: not turned), ``dense_scale_max`` (... and scaled by 1.07^k within [1 / this, this]
    against an altitude or tilt error; 1: not scaled) and ``dense_candidates`` (the global
    correlation peaks, over all turns and scales, judged by their patches) the dense matcher only. A window
    with a ``camera_prior`` (relief: :func:`predict_window` on a DEM that is not flat) is
    orthorectified through the map's DEM instead of the prior's plane; RANSAC then picks the
    inliers in the orthorectified grid, and the homography fitted to them is a local
    approximation (use the PnP pose, :func:`camera_pose_from_registration`). Data failures come back as a status, never an exception
    (:class:`RegStatus`); a bad argument raises ValueError.
    """
    if not (0 < ratio <= 1):
        raise ValueError(f"ratio must be in (0, 1], got {ratio}")
    if not (ransac_px > 0):
        raise ValueError(f"ransac_px must be > 0 map px, got {ransac_px}")
    if min_inliers is None:
        min_inliers = _MIN_INLIERS_DENSE if features == "dense" else _MIN_INLIERS_FEATURES
    if min_inliers < 5:
        raise ValueError(f"min_inliers must be >= 5 (an 8-parameter fit with residuals), got {min_inliers}")
    if dense_patches < 1 or not (8 <= dense_min_patch_px <= 256):
        raise ValueError(f"dense_patches must be >= 1 and dense_min_patch_px in [8, 256], got {dense_patches}, {dense_min_patch_px}")
    if not (0.0 <= dense_turn_deg <= 45.0 and 1.0 <= dense_scale_max <= 2.0 and 1 <= dense_candidates <= 100):
        raise ValueError(
            f"dense_turn_deg must be in [0, 45] deg, dense_scale_max in [1, 2], dense_candidates in [1, 100], "
            f"got {dense_turn_deg}, {dense_scale_max}, {dense_candidates}"
        )
    if max_features < 1 or max_map_features < 1 or max_rect_area_px < _MIN_WINDOW_PX**2:
        raise ValueError(
            f"max_features, max_map_features must be >= 1 and max_rect_area_px >= {_MIN_WINDOW_PX**2}, "
            f"got {max_features}, {max_map_features}, {max_rect_area_px}"
        )
    if features != "dense":
        _detector(features, 1)  # an unknown or missing kind fails here
    gray = _gray(image_rgb)
    if window is None:
        return _fail(RegStatus.WINDOW_OFF_MAP, "no window (predict_window gave none)")
    x0, y0, x1, y1 = window.clipped(ortho.shape_px)
    if x1 - x0 < _MIN_WINDOW_PX or y1 - y0 < _MIN_WINDOW_PX:
        return _fail(RegStatus.WINDOW_OFF_MAP, f"the window clipped to the map is {max(x1 - x0, 0)} x {max(y1 - y0, 0)} px")
    ih, iw = gray.shape
    corners = _corners_px(iw, ih)
    H0 = window.H_map_from_image_prior
    gate = window.margin_px + 2.0 * ransac_px
    if H0 is None:
        # blind pass: scale- and rotation-invariant matching of the raw frame against the whole window
        blind = "sift" if features == "dense" else features  # patches need a prior: invariant features find one
        m_pts, m_desc = _map_features(ortho, blind, (x0, y0, x1, y1), max_map_features)
        if len(m_pts) < min_inliers:
            return _fail(RegStatus.TOO_FEW_MATCHES, f"{len(m_pts)} map features in the window (blind pass)")
        f_pts, _, f_desc = _detect(gray, blind, max_features)
        qi, ti = _match(f_desc, m_desc, ratio)
        if len(qi) < min_inliers:
            return _fail(RegStatus.TOO_FEW_MATCHES, f"{len(qi)} matches (blind pass)", len(qi))
        H0, inl = _ransac(f_pts[qi], m_pts[ti], 2.0 * ransac_px)
        if H0 is None or inl.sum() < min_inliers:
            n_in = int(inl.sum())
            return _fail(RegStatus.TOO_FEW_INLIERS, f"{n_in} RANSAC inliers of {len(qi)} matches (blind pass)", len(qi), n_in)
        gate = 4.0 * ransac_px
    H0 = H0 / H0[2, 2]  # w(0, 0) = 1: a valid view has w > 0 over the whole image
    if not np.all(np.c_[corners, np.ones(4)] @ H0[2] > 0):
        return _fail(RegStatus.DEGENERATE, "the predicted view reaches the horizon")
    fp = _apply_h(H0, corners)
    bx0, by0 = max(int(np.floor(fp[:, 0].min())), x0), max(int(np.floor(fp[:, 1].min())), y0)
    bx1, by1 = min(int(np.ceil(fp[:, 0].max())) + 1, x1), min(int(np.ceil(fp[:, 1].max())) + 1, y1)
    if bx1 - bx0 < _MIN_WINDOW_PX or by1 - by0 < _MIN_WINDOW_PX:
        return _fail(RegStatus.WINDOW_OFF_MAP, "the predicted footprint is (almost) outside the window")
    level = 0
    area_cap = max_rect_area_px * (_DENSE_AREA_FACTOR if features == "dense" else 1)
    while (bx1 - bx0) * (by1 - by0) > area_cap * 4**level and level < _MAX_LEVEL:
        level += 1
    f = float(2**level)
    if features != "dense":
        m_pts, m_desc = _map_features(ortho, features, (x0, y0, x1, y1), max_map_features, level, fp, gate)
        if len(m_pts) < min_inliers:
            return _fail(RegStatus.TOO_FEW_MATCHES, f"{len(m_pts)} map features under the footprint")
    # rectify the frame into the map grid (level l: 2^l map px per px) over the footprint's bounding box
    lx0, ly0 = int(np.floor(bx0 / f)), int(np.floor(by0 / f))
    size = (int(np.ceil(bx1 / f)) - lx0, int(np.ceil(by1 / f)) - ly0)
    H_rect = _translation(-lx0, -ly0) @ np.diag([1.0 / f, 1.0 / f, 1.0]) @ H0
    scale = math.sqrt(abs(np.linalg.det(_jacobian(H_rect, np.array([[iw / 2.0, ih / 2.0]]))[0])))  # rect px per image px
    src = gray
    if scale < 0.8:  # down-sampling: blur first, against aliasing
        src = cv2.GaussianBlur(gray, (0, 0), 0.5 * math.sqrt(1.0 / scale**2 - 1.0))
    cam = window.camera_prior if ortho.dem is not None else None
    lut = None
    if cam is not None:  # relief: through the DEM, not the plane of the prior
        rect, valid, lut = _rectify_dem(src, ortho, cam, (lx0, ly0), size, f)
    else:
        rect = cv2.warpPerspective(src, H_rect, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        valid = cv2.warpPerspective(np.full(gray.shape, 255, np.uint8), H_rect, size, flags=cv2.INTER_NEAREST)
    valid = cv2.erode(valid, np.ones((9, 9), np.uint8))  # keypoints whose patch crosses the frame's edge are not the map's
    if features == "dense":
        patch_px = (dense_min_patch_px, max(dense_min_patch_px, _DENSE_PATCH_PX[1]))
        r_pts, m_pts, why = _dense_matches(
            rect,
            valid,
            _DenseSearch(ortho, level, (lx0, ly0), gate / f, dense_patches, patch_px),
            _turns_rad(dense_turn_deg),
            _scales(dense_scale_max),
            dense_candidates,
            None if window.centre_margin_px is None else (window.centre_margin_px + 2.0 * ransac_px) / f,
        )
        if why:
            return _fail(RegStatus.TOO_FEW_MATCHES, why)
        src_pts, dst_pts = r_pts * f, m_pts * f  # level-0 map px
    else:
        r_pts, _, r_desc = _detect(rect, features, max_features, valid)
        r_pts = (r_pts + (lx0, ly0)) * f  # level-0 map px
        qi, ti = _match(r_desc, m_desc, ratio, r_pts, m_pts, gate)
        src_pts, dst_pts = r_pts[qi], m_pts[ti]
    n_matches = len(src_pts)
    if n_matches < min_inliers:
        return _fail(RegStatus.TOO_FEW_MATCHES, f"{n_matches} matches within {gate:.0f} px of the prediction", n_matches)
    H_res, inl = _ransac(src_pts, dst_pts, ransac_px)
    if H_res is None or inl.sum() < min_inliers:
        return _fail(RegStatus.TOO_FEW_INLIERS, f"{int(inl.sum())} RANSAC inliers of {n_matches} matches", n_matches, int(inl.sum()))
    map_all = dst_pts
    if lut is not None:
        # relief: the rectified points back in the frame through the DEM's look-up; the inliers are
        # RANSAC's in the orthorectified grid (where the telemetry's error is a smooth warp); the
        # image -> map homography is then a local approximation only (the pose: PnP on the DEM)
        img_all = _lookup(lut, src_pts / f - (lx0, ly0))
        inl = inl & np.isfinite(img_all).all(axis=1)
        if inl.sum() < min_inliers:
            return _fail(
                RegStatus.TOO_FEW_INLIERS, f"{int(inl.sum())} inliers on the DEM of {n_matches} matches", n_matches, int(inl.sum())
            )
        H_init, _ = cv2.findHomography(img_all[inl], map_all[inl], 0)
        fit = refine_homography(img_all[inl], map_all[inl], H_init if H_init is not None else H_res @ H0)
    else:
        img_all = _apply_h(np.linalg.inv(H0), src_pts)  # the rectified points back in the frame
        fit = refine_homography(img_all[inl], map_all[inl], H_res @ H0)
        # one re-selection: every match within ransac_px of the refined fit
        inl2 = np.linalg.norm(map_all - _apply_h(fit.H, img_all), axis=1) < ransac_px
        if inl2.sum() >= min_inliers and not np.array_equal(inl2, inl):
            fit = refine_homography(img_all[inl2], map_all[inl2], fit.H)
            inl = inl2
    n_in = int(inl.sum())
    why = _degenerate(fit, img_all[inl], (iw, ih), H0 if window.H_map_from_image_prior is not None else None)
    if why:
        return _fail(RegStatus.DEGENERATE, why, n_matches, n_in)
    return Registration(
        RegStatus.OK,
        fit.H,
        n_matches,
        n_in,
        n_in / n_matches,
        img_all[inl],
        map_all[inl],
        fit,
        f"{n_in} inliers of {n_matches} matches (pyramid level {level}), residual sigma {fit.sigma_px:.2f} map px",
    )


def _jacobian(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """d(H x)/dx at points (N, 2): (N, 2, 2)."""
    w = xy @ H[2, :2] + H[2, 2]
    uv = _apply_h(H, xy)
    J = np.empty((len(xy), 2, 2))
    J[:, 0, :] = (H[0, :2][None, :] - uv[:, 0:1] * H[2, :2][None, :]) / w[:, None]
    J[:, 1, :] = (H[1, :2][None, :] - uv[:, 1:2] * H[2, :2][None, :]) / w[:, None]
    return J


def _degenerate(fit: HomographyFit, img_pts: np.ndarray, size_wh: tuple[int, int], H_prior: Optional[np.ndarray]) -> str:
    """Why the fit is no usable view ('' when it is)."""
    H = fit.H
    if not (np.isfinite(H).all() and np.isfinite(fit.cov_H).all()):
        return "the fit is not finite"
    iw, ih = size_wh
    spread = np.linalg.svd(img_pts - img_pts.mean(axis=0), compute_uv=False) / math.sqrt(len(img_pts))
    if spread[1] < 0.02 * max(iw, ih):
        return f"the inliers lie on a line or a spot (spread {spread[1]:.1f} px)"
    corners = _corners_px(iw, ih)
    if not np.all(np.c_[corners, np.ones(4)] @ H[2] > 0):
        return "the registered view reaches the horizon"
    J = _jacobian(H, np.array([[iw / 2.0, ih / 2.0]]))[0]
    det = float(np.linalg.det(J))
    if det <= 0:
        return "the registered view is mirrored"
    if H_prior is not None:
        det0 = float(np.linalg.det(_jacobian(H_prior, np.array([[iw / 2.0, ih / 2.0]]))[0]))
        if not (0.25 < det / det0 < 4.0):
            return f"the registered scale is {math.sqrt(det / det0):.2f} x the telemetry's"
    return ""


# --- the target on the map ------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MappedPoint:
    """:func:`map_point`'s answer for N pixels.

    ``ne_m`` (N, 2) (north, east) m; ``cov_ne_m2`` (N, 2, 2) m^2 in the same order;
    ``down_m`` (N,) the ground's NED down there (DEM, or the flat ground); ``map_px``
    (N, 2) and ``cov_map_px2`` (N, 2, 2) the same in map pixels (x, y).
    """

    ne_m: np.ndarray
    cov_ne_m2: np.ndarray
    down_m: np.ndarray
    map_px: np.ndarray
    cov_map_px2: np.ndarray


def map_point(reg: Registration, ortho: OrthoMap, pixel_xy, pixel_sigma_px=0.0, *, ground_down_m: float = 0.0) -> MappedPoint:
    """Image pixel(s) (N, 2) -> ground NE through the registered homography, with covariance.

    The covariance is first order: the fit's parameter covariance ``cov_H`` through the
    Jacobian of the mapped point w.r.t. H's entries, plus ``pixel_sigma_px`` (the target
    pixel's own std per axis, image px; scalar or (N,)) through dH(x)/dx; in m^2 via the
    GSD (x -> east, y -> south). Flat ground is assumed between the inliers and the target.
    """
    if not reg.ok or reg.H_map_from_image is None or reg.fit is None:
        raise ValueError(f"map_point needs an OK registration, got status {reg.status.value!r} ({reg.detail})")
    pix = _rows2(pixel_xy, "pixel_xy")
    sig = np.broadcast_to(np.asarray(pixel_sigma_px, float), (pix.shape[0],))
    if not np.all(sig >= 0):
        raise ValueError(f"pixel_sigma_px must be >= 0 px, got {pixel_sigma_px}")
    H = reg.H_map_from_image
    q = _apply_h(H, pix)
    xh = np.c_[pix, np.ones(len(pix))]
    w = xh @ H[2]
    Jh = np.zeros((len(pix), 2, 9))
    Jh[:, 0, 0:3] = xh / w[:, None]
    Jh[:, 1, 3:6] = xh / w[:, None]
    Jh[:, 0, 6:9] = -q[:, 0:1] * xh / w[:, None]
    Jh[:, 1, 6:9] = -q[:, 1:2] * xh / w[:, None]
    Jx = _jacobian(H, pix)
    cov_px = np.einsum("nij,jk,nlk->nil", Jh, reg.fit.cov_H, Jh) + sig[:, None, None] ** 2 * np.einsum("nij,nkj->nik", Jx, Jx)
    # map px (x east, y south) -> (north, east): north = -y g, east = x g (turned by the claimed rotation)
    A = ortho._A if ortho.rotation_rad else np.array([[0.0, -1.0], [1.0, 0.0]]) * ortho.gsd_m
    cov_ne = np.einsum("ij,njk,lk->nil", A, cov_px, A)
    ne = ortho.ne_from_px(q)
    return MappedPoint(ne, cov_ne, ortho.down_m(ne, ground_down_m), q, cov_px)


# --- the camera pose from the registration ----------------------------------------------------


@dataclass(frozen=True, eq=False)
class CameraPose:
    """A camera pose in world NED: ``camera_ned_m`` (3,) optical centre, ``R_cam_from_ned`` (3, 3)
    (thesis camera axes, docs/frames.md), ``reprojection_rms_px`` of the points used, ``n_points``.

    From a PnP fit also its parameters and their covariance: ``rt`` (6,) OpenCV's (rvec, tvec) of the
    world points about ``origin_ned_m`` (3,), ``cov_rt`` (6, 6) (rad, m) first order from the fit's
    reprojection residuals (:func:`camera_pose_from_points`); None for a pose given otherwise."""

    camera_ned_m: np.ndarray
    R_cam_from_ned: np.ndarray
    reprojection_rms_px: float
    n_points: int
    rt: Optional[np.ndarray] = None
    origin_ned_m: Optional[np.ndarray] = None
    cov_rt: Optional[np.ndarray] = None


def _pose_of_rt(rt: np.ndarray, origin_ned_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(camera_ned_m (3,), R_cam_from_ned (3, 3)) of OpenCV's (rvec, tvec) ``rt`` (6,) about ``origin_ned_m``."""
    R_cv, _ = cv2.Rodrigues(np.asarray(rt[:3], float).reshape(3, 1))
    return origin_ned_m - R_cv.T @ np.asarray(rt[3:], float), _R_CV_FROM_CAM.T @ R_cv


def _K(intrinsics: CameraIntrinsics) -> np.ndarray:
    k = intrinsics
    return np.array([[k.fx_px, 0.0, k.ox_px], [0.0, k.fy_px, k.oy_px], [0.0, 0.0, 1.0]])


def camera_pose_from_points(
    image_px,
    ground_ned_m,
    intrinsics: CameraIntrinsics = CameraIntrinsics(),
    *,
    prior: Optional[tuple[np.ndarray, np.ndarray]] = None,
) -> CameraPose:
    """PnP of (N, 2) image px against (N, 3) world NED points (m): the camera's pose.

    Coplanar points (flat ground) use IPPE (both of its solutions tried), others SQPnP;
    ``prior`` = (R_cam_from_ned (3, 3), camera_ned_m (3,)) adds an iterative solve from
    it. The best by reprojection error is refined (Levenberg-Marquardt). Points are
    centred on their centroid first, for conditioning at large NED offsets. N >= 6.
    """
    x = _rows2(image_px, "image_px")
    P = np.asarray(ground_ned_m, float)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] != x.shape[0]:
        raise ValueError(f"ground_ned_m must be (N, 3) with N = len(image_px) = {x.shape[0]}, got {P.shape}")
    if x.shape[0] < 6:
        raise ValueError(f"camera_pose_from_points needs >= 6 points, got {x.shape[0]}")
    if not (np.isfinite(x).all() and np.isfinite(P).all()):
        raise ValueError("image_px and ground_ned_m must be finite")
    c = P.mean(axis=0)
    obj = P - c
    K = _K(intrinsics)
    dist = np.zeros(5)
    planar = float(np.ptp(obj[:, 2])) <= 1e-9 * max(1.0, float(np.max(np.abs(obj))))
    candidates = []
    _, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, x, K, dist, flags=cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_SQPNP)
    candidates += list(zip(rvecs, tvecs))
    if prior is not None:
        R_ci, p_c = np.asarray(prior[0], float), np.asarray(prior[1], float)
        R_cv = _R_CV_FROM_CAM @ R_ci
        rvec0, _ = cv2.Rodrigues(R_cv)
        tvec0 = -R_cv @ (p_c - c)
        ok, rv, tv = cv2.solvePnP(obj, x, K, dist, rvec0.copy(), tvec0.reshape(3, 1).copy(), True, cv2.SOLVEPNP_ITERATIVE)
        if ok:
            candidates.append((rv, tv))
    if not candidates:
        raise ValueError("PnP found no pose for these points (degenerate configuration)")

    def rms(rv, tv) -> float:
        proj, _ = cv2.projectPoints(obj, rv, tv, K, dist)
        return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - x) ** 2, axis=1))))

    rv, tv = min(candidates, key=lambda c_: rms(*c_))
    rv, tv = cv2.solvePnPRefineLM(obj, x, K, dist, rv.copy(), tv.copy())
    R_cv, _ = cv2.Rodrigues(rv)
    R_ci = _R_CV_FROM_CAM.T @ R_cv
    cam = c - R_cv.T @ tv.ravel()
    # Gauss-Newton covariance of (rvec, tvec): s^2 (J^T J)^-1, J the reprojection's Jacobian (2N, 6)
    # and s^2 the residuals' variance per coordinate (2N - 6 degrees of freedom)
    proj, jac = cv2.projectPoints(obj, rv, tv, K, dist)
    res = proj.reshape(-1, 2) - x
    J = jac[:, :6]
    dof = max(2 * x.shape[0] - 6, 1)
    cov_rt = float(np.sum(res * res)) / dof * np.linalg.pinv(J.T @ J)
    rt = np.r_[rv.ravel(), tv.ravel()]
    return CameraPose(cam, R_ci, rms(rv, tv), x.shape[0], rt, c, cov_rt)


def camera_pose_from_registration(
    reg: Registration,
    ortho: OrthoMap,
    intrinsics: CameraIntrinsics = CameraIntrinsics(),
    *,
    ground_down_m: float = 0.0,
    prior: Optional[tuple[np.ndarray, np.ndarray]] = None,
) -> CameraPose:
    """The camera pose from a registration's inliers: map points lifted to 3-D (the DEM, or the
    flat ground ``ground_down_m``), then :func:`camera_pose_from_points`. Inliers off the DEM are dropped."""
    if not reg.ok:
        raise ValueError(f"camera_pose_from_registration needs an OK registration, got status {reg.status.value!r} ({reg.detail})")
    ne = ortho.ne_from_px(reg.map_px)
    down = ortho.down_m(ne, ground_down_m)
    on = np.isfinite(down)
    return camera_pose_from_points(reg.image_px[on], np.c_[ne[on], down[on]], intrinsics, prior=prior)


def pose_point(
    pose: CameraPose, ortho: OrthoMap, pixel_xy, intrinsics: CameraIntrinsics = CameraIntrinsics(), *, ground_down_m: float = 0.0
) -> np.ndarray:
    """Image pixel(s) (N, 2) -> ground (N, 3) NED m: the line of sight from the registered camera
    ``pose`` met with the map's DEM (first crossing; NaN where it misses), or the flat ground
    ``ground_down_m`` without a DEM. On relief this replaces :func:`map_point`'s homography, which
    assumes flat ground between the inliers and the target."""
    pix = _rows2(pixel_xy, "pixel_xy")
    rays = (np.c_[pix, np.ones(len(pix))] @ np.linalg.inv(intrinsics.C).T) @ pose.R_cam_from_ned  # (N, 3) NED
    p = np.broadcast_to(pose.camera_ned_m, rays.shape)
    if ortho.dem is None:
        with np.errstate(invalid="ignore", divide="ignore"):
            lam = np.where(rays[:, 2] > 0, (float(ground_down_m) - p[:, 2]) / rays[:, 2], np.nan)
        return p + np.where(lam > 0, lam, np.nan)[:, None] * rays
    hit = intersect_ray(ortho.dem, np.ascontiguousarray(p), rays)
    return np.where((hit.status == TerrainStatus.OK)[:, None], hit.point_ned_m, np.nan)


def pose_point_covariance(
    pose: CameraPose,
    ortho: OrthoMap,
    pixel_xy,
    intrinsics: CameraIntrinsics = CameraIntrinsics(),
    pixel_sigma_px=0.0,
    *,
    ground_down_m: float = 0.0,
) -> np.ndarray:
    """(N, 2, 2) m^2: the covariance of :func:`pose_point`'s (north, east) for pixel(s) (N, 2), first
    order: the PnP pose's ``cov_rt`` and the pixel's own ``pixel_sigma_px`` (std per axis, px) through
    the ray's meeting with the DEM (central differences of :func:`pose_point`). NaN where the ray misses;
    ValueError for a pose without ``cov_rt``."""
    if pose.cov_rt is None or pose.rt is None or pose.origin_ned_m is None:
        raise ValueError("pose_point_covariance needs a pose from camera_pose_from_points (with its cov_rt)")
    pix = _rows2(pixel_xy, "pixel_xy")
    sig = float(pixel_sigma_px)
    if not sig >= 0.0:
        raise ValueError(f"pixel_sigma_px must be >= 0 px, got {pixel_sigma_px}")

    origin = pose.origin_ned_m

    def ne(rt: np.ndarray, px: np.ndarray) -> np.ndarray:
        cam, R = _pose_of_rt(rt, origin)
        return pose_point(CameraPose(cam, R, 0.0, 0), ortho, px, intrinsics, ground_down_m=ground_down_m)[:, :2]

    rt = np.asarray(pose.rt, float)
    steps = np.r_[np.full(3, 1e-5), np.full(3, 1e-3)]  # rad, m: small against the DEM's cells, large against rounding
    G = np.empty((len(pix), 2, 6))
    for i in range(6):
        d = np.zeros(6)
        d[i] = steps[i]
        G[:, :, i] = (ne(rt + d, pix) - ne(rt - d, pix)) / (2.0 * steps[i])
    cov = np.einsum("nij,jk,nlk->nil", G, pose.cov_rt, G)
    if sig > 0.0:
        Gp = np.empty((len(pix), 2, 2))
        for i in range(2):
            d = np.zeros(2)
            d[i] = 0.05  # px
            Gp[:, :, i] = (ne(rt, pix + d) - ne(rt, pix - d)) / 0.1
        cov = cov + sig * sig * np.einsum("nij,nkj->nik", Gp, Gp)
    return cov


def vehicle_pose_from_camera(pose: CameraPose, gimbal_rad, mount: MountGeometry = ZERO_MOUNT) -> tuple[np.ndarray, np.ndarray]:
    """(pos_ned_m (3,), att_rad (3,) roll, pitch, yaw) that, with the reported ``gimbal_rad`` (2,),
    reproduce the camera pose: ``R_v^b = (R_g^c R_b^g)^T R_I^c`` and the mount's lever arm removed.

    The camera rotation has 3 degrees of freedom, attitude plus gimbal 5: keeping the gimbal
    angles puts every rotation error into the attitude, which is all the geolocation sees.
    """
    gim = np.asarray(gimbal_rad, float).reshape(2)
    R_bv = (R_CAM_FROM_GIMBAL @ R_gimbal_from_body(gim[0], gim[1])[0]).T @ pose.R_cam_from_ned
    roll = math.atan2(R_bv[1, 2], R_bv[2, 2])
    pitch = -math.asin(max(-1.0, min(1.0, R_bv[0, 2])))
    yaw = math.atan2(R_bv[0, 1], R_bv[0, 0])
    att = np.array([roll, pitch, yaw])
    lever = camera_center_ned(np.zeros(3), att, gim, mount)[0]
    return pose.camera_ned_m - lever, att
