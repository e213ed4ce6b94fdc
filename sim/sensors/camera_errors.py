"""Camera, mount and clock errors of a real flight, on the TRUE side and the ground station's side.

- :func:`misaligned_attitude`: the attitude whose body frame is the gimbal base, i.e. the body
  attitude followed by the mount misalignment (``R_v^base = R_mis R_v^b``). The cameras pass it to
  ``localization.geometry`` (``project``, ``R_cam_from_ned``, ``camera_center_ned``) and the renderer
  (``pyrender_camera_pose``) instead of the body attitude, so localization's defaults are untouched
  and the station, which never hears of the misalignment, geolocates with the body attitude.
  Lever arms (``camera.gimbal_offset_b_m``) are then rotated with the base frame too: a
  second-order effect of a degree on centimetres.
- :class:`PixelDistorter`: the lens on an analytic pixel (true intrinsics, lens coefficients).
- :class:`PixelUndistorter`: the ground station's undistortion (believed intrinsics, calibrated
  coefficients) of every detected pixel.
- :func:`believed_intrinsics`: the station's intrinsics (true + ``camera.calibration_error``, a
  :class:`CalibrationErrorConfig`).

The lens and the station's calibrated model are a :class:`DistortionConfig` (``camera.distortion``).
The configs are made by :func:`sim.world.build` from the scenario's sections; their defaults are the
sections' (all zero: no error).
- :class:`FrameClock`: the image stamp the station sees (``telemetry.clock``, a :class:`ClockConfig`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from localization.distortion import distort_pixels, opencv_K, undistort_pixels
from localization.geometry import CameraIntrinsics, R_body_from_vehicle


def euler_of_R_body_from_vehicle(R: np.ndarray) -> np.ndarray:
    """(3,) roll, pitch, yaw (rad, 3-2-1) of a (3, 3) R_v^b (inverse of ``R_body_from_vehicle``)."""
    R = np.asarray(R, float)
    pitch = -math.asin(max(-1.0, min(1.0, R[0, 2])))
    roll = math.atan2(R[1, 2], R[2, 2])
    yaw = math.atan2(R[0, 1], R[0, 0])
    return np.array([roll, pitch, yaw])


def misaligned_attitude(euler_rad, misalignment_rad) -> np.ndarray:
    """(3,) 3-2-1 angles of the gimbal base frame: ``R_v^base = R_b^base(mis) R_v^b(euler)``.

    ``misalignment_rad`` (roll, pitch, yaw of the base relative to the body, 3-2-1). Zero
    misalignment returns ``euler_rad`` itself (bit-identical)."""
    mis = np.asarray(misalignment_rad, float)
    e = np.asarray(euler_rad, float)
    if not np.any(mis):
        return e
    R = R_body_from_vehicle(*mis)[0] @ R_body_from_vehicle(*e)[0]
    return euler_of_R_body_from_vehicle(R)


Coeffs5 = tuple[float, float, float, float, float]  # OpenCV Brown-Conrady k1, k2, p1, p2, k3
ZERO5: Coeffs5 = (0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class CalibrationErrorConfig:
    """``camera.calibration_error``: the ground station's believed intrinsics minus the camera's true
    ones, px (all 0: a perfect calibration)."""

    fx_px: float = 0.0
    fy_px: float = 0.0
    ox_px: float = 0.0
    oy_px: float = 0.0

    @property
    def any(self) -> bool:
        return any((self.fx_px, self.fy_px, self.ox_px, self.oy_px))


@dataclass(frozen=True)
class DistortionConfig:
    """``camera.distortion``: the lens's Brown-Conrady coefficients (``lens_k1_k2_p1_p2_k3``, true;
    dimensionless, on normalised coordinates) and the ground station's (``calibrated_k1_k2_p1_p2_k3``;
    None: the lens's own, a perfect distortion calibration). All zero: no distortion, no undistortion."""

    lens_k1_k2_p1_p2_k3: Coeffs5 = ZERO5
    calibrated_k1_k2_p1_p2_k3: Optional[Coeffs5] = None

    @property
    def lens(self) -> Coeffs5:
        return self.lens_k1_k2_p1_p2_k3

    @property
    def believed(self) -> Coeffs5:
        c = self.calibrated_k1_k2_p1_p2_k3
        return self.lens if c is None else c

    @property
    def lens_distorts(self) -> bool:
        return any(self.lens)

    @property
    def station_undistorts(self) -> bool:
        return any(self.believed)


def believed_intrinsics(true: CameraIntrinsics, err: Optional[CalibrationErrorConfig]) -> CameraIntrinsics:
    """The ground station's intrinsics: ``true`` plus ``err``."""
    if err is None or not err.any:
        return true
    return dataclasses.replace(
        true, fx_px=true.fx_px + err.fx_px, fy_px=true.fy_px + err.fy_px, ox_px=true.ox_px + err.ox_px, oy_px=true.oy_px + err.oy_px
    )


class PixelDistorter:
    """The lens on ideal (pinhole) pixels: (N, 2) -> (N, 2) with the TRUE intrinsics."""

    def __init__(self, intrinsics: CameraIntrinsics, coeffs):
        self.K = opencv_K(intrinsics)
        self.dist = np.asarray(coeffs, float)

    def __call__(self, px) -> np.ndarray:
        return distort_pixels(px, self.K, self.dist)


class PixelUndistorter:
    """The ground station's undistortion of a detected (2,) pixel with its BELIEVED model."""

    def __init__(self, intrinsics: CameraIntrinsics, coeffs):
        self.K = opencv_K(intrinsics)
        self.dist = np.asarray(coeffs, float)

    def __call__(self, px) -> np.ndarray:
        return undistort_pixels(np.asarray(px, float), self.K, self.dist)[0]


def station_undistorter(believed: CameraIntrinsics, distortion: Optional[DistortionConfig]) -> Optional[PixelUndistorter]:
    """The station's undistorter of ``distortion``, or None when its coefficients are all zero."""
    if distortion is None or not distortion.station_undistorts:
        return None
    return PixelUndistorter(believed, distortion.believed)


@dataclass(frozen=True)
class ClockConfig:
    """The scenario's ``telemetry.clock`` (made by :func:`sim.world.build`; defaults: the section's): the
    image stamp the station sees minus the true capture time, s: a constant ``offset_s`` plus white
    per-frame jitter of 1 sigma ``jitter_sigma_s``."""

    offset_s: float = 0.0
    jitter_sigma_s: float = 0.0

    @property
    def any(self) -> bool:
        return self.offset_s != 0.0 or self.jitter_sigma_s > 0.0


class FrameClock:
    """Image stamps: ``capture + offset_s + N(0, jitter_sigma_s)``; one draw per frame when jitter is on."""

    def __init__(self, offset_s: float = 0.0, jitter_sigma_s: float = 0.0, rng: Optional[np.random.Generator] = None):
        self.offset_s = float(offset_s)
        self.jitter_sigma_s = float(jitter_sigma_s)
        if self.jitter_sigma_s > 0 and rng is None:
            raise ValueError("clock jitter needs a random Generator")
        self.rng = rng

    @classmethod
    def from_config(cls, config: Optional[ClockConfig], rng: Optional[np.random.Generator]) -> Optional["FrameClock"]:
        """The clock of ``config``, or None when it has no error (then ``rng`` is not needed)."""
        return None if config is None or not config.any else cls(config.offset_s, config.jitter_sigma_s, rng)

    def stamp(self, capture_t_s: float) -> float:
        jitter = float(self.rng.normal(0.0, self.jitter_sigma_s)) if self.jitter_sigma_s > 0 else 0.0
        return float(capture_t_s) + self.offset_s + jitter
