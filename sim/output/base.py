"""The recorder role: what the loop and the ground station log, and a recorder that logs nothing.

:class:`sim.output.recording.Recorder` writes a rerun ``.rrd``; :class:`NullRecorder`
is the template and the default, so no code checks ``recorder is not None``.
"""

from __future__ import annotations

from typing import Any, Mapping, Protocol, runtime_checkable


@runtime_checkable
class RecorderLike(Protocol):
    """Times are simulation seconds; positions NED metres; angles radians."""

    def log_static_scene(self, target_truth_ned_m, target_corners_ned_m=None, **terrain) -> None: ...

    def log_scene(self, scene, target_truth_ned_m, home_lat_lon_alt=None) -> None:
        """``log_static_scene`` of a scene's meshes (optional: the loop falls back to building them)."""
        ...

    def log_uav(self, t_s: float, pos_ned_m, R_ned_from_body, airspeed_mps: float, altitude_m: float,
                wind_ned_mps) -> None: ...

    def log_gimbal(self, t_s: float, commanded_rad, actual_rad) -> None: ...

    def log_target(self, t_s: float, truth_ned_m) -> None:
        """A moving target's true position now (3,) NED."""
        ...

    def log_camera(self, t_s: float, pos_cam_ned_m, R_ned_from_cam_thesis, intrinsics, image_rgb=None,
                   detection_xy=None) -> None: ...

    def log_estimates(self, t_s: float, raw_ned_m, lam_m, estimates: Mapping[str, Any],
                      errors_m: Mapping[str, float], *, used: bool = True, covariances=None) -> None: ...

    def log_orbit(self, t_s: float, center_ne_m, radius_m: float, altitude_m: float) -> None: ...

    def log_event(self, t_s: float, text: str, level: str = "INFO") -> None: ...

    def stores_image(self, ahead: int = 0) -> bool:
        """Would the image passed to the ``ahead``-th :meth:`log_camera` call from now (0: the next)
        be stored? (A rendered camera draws the others only where the detector looks.)"""
        ...

    def close(self) -> None: ...


class NullRecorder:
    """Logs nothing (``--no-recording``, sweeps, tests). Also the template of a recorder."""

    active = False

    def log_static_scene(self, target_truth_ned_m, target_corners_ned_m=None, **scene) -> None:
        pass

    def log_scene(self, scene, target_truth_ned_m, home_lat_lon_alt=None) -> None:
        pass

    def log_uav(self, t_s, pos_ned_m, R_ned_from_body, airspeed_mps, altitude_m, wind_ned_mps) -> None:
        pass

    def log_gimbal(self, t_s, commanded_rad, actual_rad) -> None:
        pass

    def log_target(self, t_s, truth_ned_m) -> None:
        pass

    def log_camera(self, t_s, pos_cam_ned_m, R_ned_from_cam_thesis, intrinsics, image_rgb=None,
                   detection_xy=None) -> None:
        pass

    def log_estimates(self, t_s, raw_ned_m, lam_m, estimates, errors_m, *, used=True, covariances=None) -> None:
        pass

    def log_orbit(self, t_s, center_ne_m, radius_m, altitude_m) -> None:
        pass

    def log_event(self, t_s, text, level="INFO") -> None:
        pass

    def stores_image(self, ahead: int = 0) -> bool:
        return False

    def close(self) -> None:
        pass
