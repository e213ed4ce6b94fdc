"""Gimbal servo tracker: keep the target centred, point at the estimate when lost.

States: ``searching`` (fixed search pointing, nothing seen yet or lost for
longer than the timeout), ``tracking`` (a detection in the latest image),
``lost`` (no detection, pointing at the current estimate until the timeout).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from localization.geometry import (
    CameraIntrinsics,
    MountGeometry,
    look_at_gimbal,
    wrap_pi,
)
from sim.ground.config import TrackerConfig


@dataclass(frozen=True)
class TrackerEvent:
    t_s: float
    from_state: str
    to_state: str


def pixel_to_gimbal_angles(pixel_xy, gimbal_rad, intrinsics: CameraIntrinsics) -> np.ndarray:
    """(az, el) in rad that put the body-frame ray through ``pixel_xy`` on the optical axis.

    Needs no attitude: the ray is rotated camera -> gimbal -> body with the
    (commanded) gimbal angles alone.
    """
    az, el = _pixel_to_gimbal_angles_1(float(pixel_xy[0]), float(pixel_xy[1]), float(gimbal_rad[0]), float(gimbal_rad[1]), intrinsics)
    return np.array([az, el])


def _pixel_to_gimbal_angles_1(x: float, y: float, az: float, el: float, k: CameraIntrinsics) -> tuple[float, float]:
    """:func:`pixel_to_gimbal_angles` in floats: ray_b = R_b^g^T R_g^c^T C^-1 [x y 1] written out (the
    numpy chain R_gimbal_from_body, R_CAM_FROM_GIMBAL and the intrinsics is the tests' oracle)."""
    # R_g^c^T C^-1 [x y 1]: the camera ray (-(y - oy) / fy, (x - ox) / fx, 1) in gimbal axes
    g1, g2 = (x - k.ox_px) / k.fx_px, (y - k.oy_px) / k.fy_px
    ca, sa, ce, se = math.cos(az), math.sin(az), math.cos(el), math.sin(el)
    # R_b^g = R_y(el) R_z(az) = ((ce ca, ce sa, se), (-sa, ca, 0), (-se ca, -se sa, ce)); ray_b = R_b^g^T (1, g1, g2)
    b0 = ce * ca - sa * g1 - se * ca * g2
    b1 = ce * sa + ca * g1 - se * sa * g2
    b2 = se + ce * g2
    return math.atan2(b1, b0), math.atan2(b2, math.hypot(b0, b1))


class GimbalTracker:
    """Turns detections (or their absence) into gimbal commands (rad)."""

    def __init__(self, cfg: TrackerConfig, intrinsics: CameraIntrinsics, mount: MountGeometry = MountGeometry()):
        self.cfg = cfg
        self.intrinsics = intrinsics
        self.mount = mount
        self.state = "searching"
        self.last_seen_t_s: float | None = None
        self.command_rad = np.radians([cfg.search_az_deg, cfg.search_el_deg])
        self.events: list[TrackerEvent] = []

    def _set_state(self, t_s: float, new: str) -> None:
        if new != self.state:
            self.events.append(TrackerEvent(t_s, self.state, new))
            self.state = new

    def on_detection(self, t_s: float, pixel_xy) -> np.ndarray:
        """Servo towards the detected pixel: command += gain * (angles to pixel - command)."""
        c_az, c_el = self.command_rad.tolist()
        t_az, t_el = _pixel_to_gimbal_angles_1(float(pixel_xy[0]), float(pixel_xy[1]), c_az, c_el, self.intrinsics)
        gain = self.cfg.gain
        # command += gain wrap_pi(target - command), its azimuth wrapped (wrap_pi of floats: the arrays' doubles)
        c_az, c_el = c_az + gain * wrap_pi(t_az - c_az), c_el + gain * wrap_pi(t_el - c_el)
        self.command_rad = np.array([wrap_pi(c_az), c_el])
        self.last_seen_t_s = t_s
        self._set_state(t_s, "tracking")
        return self.command_rad.copy()

    def on_miss(self, t_s: float, telemetry=None, estimate_ned_m=None) -> np.ndarray:
        """No detection: point at the estimate until the timeout, then search.

        Searching with an estimate (e.g. the orbit centre) scans the azimuth
        around it (+-scan_az_deg over scan_period_s); without one the gimbal
        holds the fixed search pointing.
        """
        recent = self.last_seen_t_s is not None and t_s - self.last_seen_t_s <= self.cfg.lost_timeout_s
        have_estimate = estimate_ned_m is not None and telemetry is not None
        if recent and have_estimate:
            self.command_rad = look_at_gimbal(estimate_ned_m, telemetry.pos_ned_m, telemetry.att_rad, self.mount)[0]
            self._set_state(t_s, "lost")
        elif not recent:
            if have_estimate:
                look = look_at_gimbal(estimate_ned_m, telemetry.pos_ned_m, telemetry.att_rad, self.mount)[0]
                scan = math.radians(self.cfg.scan_az_deg) * math.sin(2 * math.pi * t_s / self.cfg.scan_period_s)
                self.command_rad = np.array([float(wrap_pi(look[0] + scan)), look[1]])
            else:
                self.command_rad = np.radians([self.cfg.search_az_deg, self.cfg.search_el_deg])
            self._set_state(t_s, "searching")
        return self.command_rad.copy()
