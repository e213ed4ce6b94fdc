"""Schema of the camera, mount and clock errors of a real flight (docs/sensors.md, "Camera, mount and clock errors").

Every default is zero / off, so a scenario without these keys flies exactly as before.
The TRUE side (camera renders / projects) and the BELIEVED side (the ground station's
model) differ by these errors:

- ``camera.calibration_error``: the station's intrinsics minus the camera's, px;
- ``camera.distortion``: the lens's Brown-Conrady coefficients (true) and the station's
  calibrated ones (believed), with which it undistorts each detected pixel;
- ``gimbal.mount_misalignment_deg``: the gimbal base's 3-2-1 angles relative to the body
  (true camera pose only; the station assumes zero);
- ``telemetry.clock``: the image timestamp the station sees minus the true capture time.
"""

from __future__ import annotations

from pydantic import Field

from sim.config.schema_base import Strict

Coeffs5 = tuple[float, float, float, float, float]
ZERO5: Coeffs5 = (0.0, 0.0, 0.0, 0.0, 0.0)


class CalibrationErrorSpec(Strict):
    """The ground station's believed intrinsics minus the camera's true ones, px (all 0: perfect calibration)."""

    fx_px: float = Field(0.0, ge=-500, le=500, description="believed minus true focal length x, px")
    fy_px: float = Field(0.0, ge=-500, le=500, description="believed minus true focal length y, px")
    ox_px: float = Field(0.0, ge=-500, le=500, description="believed minus true principal point x, px")
    oy_px: float = Field(0.0, ge=-500, le=500, description="believed minus true principal point y, px")

    @property
    def any(self) -> bool:
        return any((self.fx_px, self.fy_px, self.ox_px, self.oy_px))


class DistortionSpec(Strict):
    """Lens distortion (OpenCV Brown-Conrady k1, k2, p1, p2, k3; dimensionless, on normalised coordinates).

    ``lens_k1_k2_p1_p2_k3``: the real lens (the rendered image is remapped, the analytic pixel
    distorted, with the camera's TRUE intrinsics). ``calibrated_k1_k2_p1_p2_k3``: what the ground
    station believes (null: the lens's own values, a perfect distortion calibration); the station
    undistorts every detected pixel with them and its believed intrinsics before geolocating.
    All zero (the default): no distortion and no undistortion (the pixel passes unchanged)."""

    lens_k1_k2_p1_p2_k3: Coeffs5 = Field(ZERO5, description="the lens's true coefficients")
    calibrated_k1_k2_p1_p2_k3: Coeffs5 | None = Field(None, description="the ground station's coefficients; null: equal to the lens's")

    @property
    def lens(self) -> Coeffs5:
        return tuple(self.lens_k1_k2_p1_p2_k3)

    @property
    def believed(self) -> Coeffs5:
        return self.lens if self.calibrated_k1_k2_p1_p2_k3 is None else tuple(self.calibrated_k1_k2_p1_p2_k3)

    @property
    def lens_distorts(self) -> bool:
        return any(self.lens)

    @property
    def station_undistorts(self) -> bool:
        return any(self.believed)


class ClockSpec(Strict):
    """Clock error between camera and telemetry: the station sees each image stamped at
    ``capture + offset_s + jitter`` (jitter white, 1 sigma ``jitter_sigma_s``, per frame, from its own
    random stream). Latency (arrival) stays physical; pairing with ``telemetry.compensate_latency``,
    the settle monitor and the estimators use the stamped time."""

    offset_s: float = Field(0.0, ge=-2, le=2, description="constant image-stamp minus true capture time, s")
    jitter_sigma_s: float = Field(0.0, ge=0, le=1, description="per-frame white jitter of the stamp, 1 sigma, s")

    @property
    def any(self) -> bool:
        return self.offset_s != 0.0 or self.jitter_sigma_s > 0.0
