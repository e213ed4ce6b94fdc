"""What the sensors give the loop: the :class:`Frame` (the roles' protocols: :mod:`sim.roles`).

The implementations: cameras in :mod:`sim.sensors.rendered_camera` (pyrender) and
:mod:`sim.sensors.analytic_camera` (projection + pixel noise), telemetry in
:mod:`sim.sensors.telemetry`, the video link in :mod:`sim.sensors.video_link`.
A camera sees the TRUE pose with the ACTUAL gimbal angles; the ground station
only ever gets telemetry and frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass(frozen=True)
class Frame:
    """A camera frame on its way to the ground station (it arrives after the link's latency)."""

    capture_t_s: float
    image: Optional[np.ndarray]  # (H, W, 3) uint8 RGB; None for the analytic camera
    pixel_xy: Optional[np.ndarray]  # (2,) analytic target pixel (with noise), None if not seen / rendered
    camera_ned_m: np.ndarray  # (3,) true camera centre at capture (for the recording)
    R_ned_from_cam: np.ndarray  # (3, 3) true thesis-camera -> NED at capture (for the recording)
    true_pos_ned_m: Optional[np.ndarray] = None  # (3,) true UAV position at capture (scoring only)
    true_euler_rad: Optional[np.ndarray] = None  # (3,) true roll, pitch, yaw at capture (scoring only)
    image_black_outside: Optional[tuple[int, int, int, int]] = None  # (x0, y0, x1, y1) px of a partial frame
    # (x0, y0, x1, y1) px of a whole rendered frame: outside it no pixel passes the detector's colour
    # threshold (its partial rectangle, sim.sensors.camera.CameraRenderer.mask_within)
    image_mask_within: Optional[tuple[int, int, int, int]] = None
