"""A recorder that logs nothing (the recorder role's protocol: :class:`sim.roles.Recorder`).

:class:`sim.output.recording.Recorder` writes a rerun ``.rrd``; :class:`NullRecorder`
is the template and the default, so no code checks ``recorder is not None``.
"""

from __future__ import annotations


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

    def log_target_motion(self, track_ned_m) -> None:
        pass

    def log_target(self, t_s, truth_ned_m) -> None:
        pass

    def log_camera(self, t_s, pos_cam_ned_m, R_ned_from_cam_thesis, intrinsics, image_rgb=None, detection_xy=None) -> None:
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
