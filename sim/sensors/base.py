"""The sensors' roles: what a camera, a telemetry source and a video link give the loop.

Each role is a ``typing.Protocol``; the implementations live beside it:
cameras in :mod:`sim.sensors.rendered_camera` (pyrender) and
:mod:`sim.sensors.analytic_camera` (projection + pixel noise), telemetry in
:mod:`sim.sensors.telemetry`, the video link in :mod:`sim.sensors.video_link`.
A camera sees the TRUE pose with the ACTUAL gimbal angles; the ground station
only ever gets telemetry and frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Protocol, runtime_checkable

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


@runtime_checkable
class Camera(Protocol):
    """Captures one frame of the scene from the true UAV state and the actual gimbal angles (rad).

    An optional class attribute ``kind`` ("rendered", "analytic") is written to metrics.json
    as ``camera`` (else the class name)."""

    def capture(self, t_s: float, state, gimbal_actual_rad: np.ndarray) -> Frame: ...

    def close(self) -> None: ...


@runtime_checkable
class TelemetrySource(Protocol):
    """Turns the true state into what the ground station receives (sampled at the telemetry rate)."""

    def sample(self, state, gimbal_cmd_rad):
        """A telemetry record (``t_s, pos_ned_m, att_rad, gimbal_rad, course_rad``) for ``state``."""
        ...


@runtime_checkable
class VideoLinkLike(Protocol):
    """Frames and telemetry in; (frame, paired telemetry) pairs out once a frame has arrived."""

    def telemetry(self, record) -> None: ...

    def send(self, frame: Frame) -> None: ...

    def arrivals(self, t_s: float) -> list: ...
