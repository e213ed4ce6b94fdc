"""The analytic camera (``--no-render``): the target's projected centre plus pixel noise.

It sees what the thesis's chain predicts, through the same intrinsics and
mount as the rendered camera; like the segmentation's border rejection, the
whole cloth must be inside the image. Pixel noise is this camera's error source.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from localization.geometry import CameraIntrinsics, MountGeometry, R_cam_from_ned, camera_center_ned, project
from sim.sensors.base import Frame


class AnalyticCamera:
    """Frames carry ``pixel_xy`` (2,) px, or None when the cloth is not wholly in the image."""

    def __init__(self, target_ned_m, target_size_m: float, intrinsics: CameraIntrinsics, mount: MountGeometry,
                 pixel_noise_px: float, rng: np.random.Generator):
        self.target_ned_m = np.asarray(target_ned_m, float)
        self.target_size_m = float(target_size_m)
        self.intrinsics = intrinsics
        self.mount = mount
        self.pixel_noise_px = float(pixel_noise_px)
        self.rng = rng

    def _pixel(self, state, gimbal_rad) -> Optional[np.ndarray]:
        intr = self.intrinsics
        proj = project(self.target_ned_m, state.pos_ned_m, state.euler_rad, gimbal_rad, intr, self.mount)
        if not proj.in_image[0]:
            return None
        px = proj.pixel_xy[0]
        # Like the segmentation's border rejection: the whole cloth must be inside the image.
        half_px = intr.fx_px * self.target_size_m / (2.0 * max(float(proj.depth_m[0]), 1e-6)) + 1.0
        if not (half_px <= px[0] <= intr.width_px - 1 - half_px and half_px <= px[1] <= intr.height_px - 1 - half_px):
            return None
        return px + self.rng.normal(0.0, self.pixel_noise_px, 2)

    def capture(self, t_s: float, state, gimbal_actual_rad) -> Frame:
        centre = camera_center_ned(state.pos_ned_m, state.euler_rad, gimbal_actual_rad, self.mount)[0]
        R = R_cam_from_ned(state.euler_rad, gimbal_actual_rad)[0].T
        return Frame(t_s, None, self._pixel(state, gimbal_actual_rad), centre, R)

    def close(self) -> None:
        pass
