"""The ground station's map registration (``localization.registration``; docs/registration.md).

At its own rate, on rendered frames only, :class:`MapRegistrar` predicts the map window from the
frame's telemetry pose and its assumed uncertainty, registers the frame to the operator's
orthophoto (:func:`localization.registration.register`) and gives, for a successful registration,

- the detected target pixel's ground position and 2x2 covariance (:func:`map_point`);
- the camera pose by PnP of the inliers (:func:`camera_pose_from_registration`), as the vehicle
  position and attitude that, with the reported gimbal angles, reproduce it
  (:func:`vehicle_pose_from_camera`).

Only the part of the frame seen at least ``min_depression_deg`` below the horizon (by the
telemetry attitude; its bounding box) is registered: an oblique frame's far part is blurred and
foreshortened, and would push the rectified footprint to a coarser pyramid level. (Seed 1 of
kestrel_2005_map, 60 s, SIFT: 17 % of the tries registered with the whole frame, 48 % from 30 deg,
76 % from 35, 43 % from 40.)

With ``fallback`` (e.g. ``dense`` after ``sift``), a try whose first matcher finds too few
matches or inliers is matched again with the second; it counts once (the first matcher's failure
when both fail). (Seed 1, 60 s: SIFT alone 76 %, with the dense fallback 87 %, about 16 ms per
fallback.)

On relief (the map's DEM is not flat) the frame is orthorectified through the DEM
(:func:`localization.registration.predict_window`'s camera prior), and the target's fix is the
registered PnP pose's line of sight met with the DEM (:func:`pose_point`), not the homography's
(which assumes flat ground between the inliers and the target). With ``pose_gate_sigma`` a
registered pose further than that many of the window's sigmas from the telemetry's is rejected
(``pose_off_prior``). ``dense_turn_deg``, ``dense_scale_max`` and ``dense_candidates`` go to the
dense matcher (the rectified frame also tried turned and scaled, against the telemetry's attitude
error). docs/registration.md, "On relief".

It knows the world only through the frames, the telemetry and the map the operator carries
(:class:`sim.ground.operator.OperatorKnowledge`, never the map's true georeference). Every try is
counted, failures by reason (:class:`localization.registration.RegStatus`), for metrics.json.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from localization.geometry import CameraIntrinsics, MountGeometry, R_cam_from_ned, camera_center_ned
from localization.registration import (
    OrthoMap,
    RegStatus,
    camera_pose_from_registration,
    map_point,
    pose_point,
    pose_point_covariance,
    predict_window,
    register,
    set_tile_store,
    tile_key,
    vehicle_pose_from_camera,
)
from sim.sensors.base import Frame
from sim.sensors.telemetry import TelemetryRecord


@dataclass(frozen=True)
class RegistrarConfig:
    """The ``localization.registration`` section as the registrar reads it (see its schema)."""

    rate_hz: float = 1.0
    features: str = "sift"
    fallback: Optional[str] = None  # a second matcher, tried when the first finds too few matches or inliers
    min_inliers: Optional[int] = None
    horizontal_sigma_m: float = 6.0
    attitude_sigma_deg: float = 4.0
    altitude_sigma_m: float = 4.0
    k_sigma: float = 3.0
    pixel_sigma_px: float = 1.0
    hold_s: float = 1.0
    unregistered: str = "telemetry"  # registered_pose: a frame without a registered pose keeps the telemetry's, or "drop"
    min_depression_deg: float = 35.0  # register only the part of the frame seen this far below the horizon (0: all)
    dense_patches: int = 40  # the dense matcher: about this many patches over the footprint ...
    dense_min_patch_px: int = 32  # ... none smaller than this (rectified px)
    dense_turn_deg: float = 0.0  # ... the rectified frame also tried turned by up to this (3 deg steps; 0: not)
    dense_scale_max: float = 1.0  # ... and scaled by 1.07^k within [1 / this, this] (1: not)
    dense_candidates: int = 3  # ... the global correlation peaks judged by their patches
    pose_gate_sigma: Optional[float] = None  # a registered pose further than this many sigmas from the telemetry's: pose_off_prior


@dataclass(frozen=True, eq=False)
class RegistrationOutcome:
    """One registration try: ``status`` (a :class:`RegStatus` value; ``near_horizon`` or ``non_finite``
    when no window could be predicted (:func:`predict_window`'s reason); ``pose_failed`` when the
    homography was found but PnP was not; ``pose_off_prior`` when the pose gate rejected it),
    ``n_inliers``; when ok: ``target_ne_m`` (2,) and ``target_cov_m2`` (2, 2) of the pixel given
    (None without one), ``target_down_m``, and the registered vehicle ``pos_ned_m`` (3,), ``att_rad`` (3,)."""

    status: str
    n_inliers: int = 0
    target_ne_m: Optional[np.ndarray] = None
    target_cov_m2: Optional[np.ndarray] = None
    target_down_m: float = 0.0
    pos_ned_m: Optional[np.ndarray] = None
    att_rad: Optional[np.ndarray] = None

    @property
    def ok(self) -> bool:
        return self.status == RegStatus.OK.value


class MapRegistrar:
    """Registers every frame that arrives at least ``1 / rate_hz`` after the last one tried."""

    def __init__(self, cfg: RegistrarConfig, ortho: OrthoMap, intrinsics: CameraIntrinsics, mount: MountGeometry, store: bool = True):
        self.cfg = cfg
        self.ortho = ortho
        self.intr = intrinsics
        self.mount = mount
        self._next_t_s = -math.inf
        self.tried = 0
        self.ok = 0
        self.failures: dict[str, int] = {}
        self.ok_by_fallback = 0
        self.wall_s = 0.0
        # relief (a DEM that is not flat): the frame is orthorectified through the DEM (predict_window's
        # camera prior) and the target fixed by the PnP pose's ray against the DEM, not the homography
        self.relief = ortho.dem is not None and float(np.ptp(ortho.dem.heights_m)) > 0.0
        if store:  # the map's tile features on disk, shared by every run over this map (the same registrations)
            from sim.scene.map import TileFeatureStore

            set_tile_store(ortho, TileFeatureStore(tile_key(ortho)))

    def register(self, frame: Frame, tel: TelemetryRecord, pixel_xy: Optional[np.ndarray]) -> Optional[RegistrationOutcome]:
        """The outcome of registering ``frame`` (paired with ``tel``; ``pixel_xy`` the target's
        detection or None), or None when no registration is due or the frame has no image."""
        if frame.image is None or frame.capture_t_s < self._next_t_s:
            return None
        self._next_t_s = frame.capture_t_s + 1.0 / self.cfg.rate_hz - 1e-9
        t0 = time.perf_counter()
        out = self._try(frame.image, tel, pixel_xy)
        self.wall_s += time.perf_counter() - t0
        self.tried += 1
        if out.ok:
            self.ok += 1
        else:
            self.failures[out.status] = self.failures.get(out.status, 0) + 1
        return out

    def _try(self, image: np.ndarray, tel: TelemetryRecord, pixel_xy) -> RegistrationOutcome:
        c = self.cfg
        pos, att, gim = (np.asarray(v, float) for v in (tel.pos_ned_m, tel.att_rad, tel.gimbal_rad))
        x0, y0, x1, y1 = self._crop(att, gim)
        intr = self.intr
        if (x0, y0, x1, y1) != (0, 0, intr.width_px, intr.height_px):  # the crop is a camera of its own
            image = np.ascontiguousarray(image[y0:y1, x0:x1])
            intr = dataclasses.replace(intr, width_px=x1 - x0, height_px=y1 - y0, ox_px=intr.ox_px - x0, oy_px=intr.oy_px - y0)
            if pixel_xy is not None:
                pixel_xy = np.asarray(pixel_xy, float) - (x0, y0)
        pred = predict_window(
            self.ortho, pos, att, gim, intr, self.mount,
            horizontal_sigma_m=c.horizontal_sigma_m, attitude_sigma_rad=math.radians(c.attitude_sigma_deg),
            altitude_sigma_m=c.altitude_sigma_m, k_sigma=c.k_sigma,
        )  # aligned by hand # fmt: skip
        if pred.window is None:  # off the map, or the frame reaching the horizon / a non-finite pose: by name
            return RegistrationOutcome(RegStatus.WINDOW_OFF_MAP.value if pred.reason == "off_map" else pred.reason)
        dense = {
            "dense_patches": c.dense_patches,
            "dense_min_patch_px": c.dense_min_patch_px,
            "dense_turn_deg": c.dense_turn_deg,
            "dense_scale_max": c.dense_scale_max,
            "dense_candidates": c.dense_candidates,
        }
        reg = register(image, self.ortho, pred.window, features=c.features, min_inliers=c.min_inliers, **dense)
        if c.fallback is not None and reg.status in (RegStatus.TOO_FEW_MATCHES, RegStatus.TOO_FEW_INLIERS):
            second = register(image, self.ortho, pred.window, features=c.fallback, min_inliers=c.min_inliers, **dense)
            if second.ok:
                self.ok_by_fallback += 1
                reg = second
        if not reg.ok:
            return RegistrationOutcome(reg.status.value, reg.n_inliers)
        ne = cov = None
        down = 0.0
        if pixel_xy is not None:
            mp = map_point(reg, self.ortho, np.asarray(pixel_xy, float), c.pixel_sigma_px)
            ne, cov, down = mp.ne_m[0], mp.cov_ne_m2[0], float(mp.down_m[0]) if np.isfinite(mp.down_m[0]) else 0.0
        try:
            prior = (R_cam_from_ned(att, gim)[0], camera_center_ned(pos, att, gim, self.mount)[0])
            pose = camera_pose_from_registration(reg, self.ortho, intr, prior=prior)
            v_pos, v_att = vehicle_pose_from_camera(pose, gim, self.mount)
        except ValueError:
            return RegistrationOutcome("pose_failed", reg.n_inliers, ne, cov, down)
        if not (np.all(np.isfinite(v_pos)) and np.all(np.isfinite(v_att))):
            return RegistrationOutcome("pose_failed", reg.n_inliers, ne, cov, down)
        if c.pose_gate_sigma is not None and self._off_prior(pos, att, v_pos, v_att):
            return RegistrationOutcome("pose_off_prior", reg.n_inliers)
        if self.relief and pixel_xy is not None:  # on relief: the registered pose's ray met with the DEM
            p = pose_point(pose, self.ortho, np.asarray(pixel_xy, float), intr)[0]
            ne, down = (p[:2], float(p[2])) if np.all(np.isfinite(p)) else (None, 0.0)
            # the PnP pose's own covariance along the ray (not the homography's: flat ground assumed)
            cov = None
            if ne is not None:
                cov = pose_point_covariance(pose, self.ortho, np.asarray(pixel_xy, float), intr, c.pixel_sigma_px)[0]
                if not np.all(np.isfinite(cov)):  # a perturbed ray off the DEM: no fix
                    ne, cov = None, None
        return RegistrationOutcome(RegStatus.OK.value, reg.n_inliers, ne, cov, down, v_pos, v_att)

    def _off_prior(self, pos: np.ndarray, att: np.ndarray, v_pos: np.ndarray, v_att: np.ndarray) -> bool:
        """Is the registered vehicle pose further than ``pose_gate_sigma`` sigmas from the telemetry's
        (per horizontal axis ``horizontal_sigma_m``, down ``altitude_sigma_m``, per angle
        ``attitude_sigma_deg``)? A wrong match or an ambiguous PnP on few inliers gives such a pose."""
        c = self.cfg
        k = float(c.pose_gate_sigma)
        d = np.abs(v_pos - pos)
        d_att = np.degrees(np.abs((v_att - att + math.pi) % (2.0 * math.pi) - math.pi))
        return bool(np.any(d[:2] > k * c.horizontal_sigma_m) or d[2] > k * c.altitude_sigma_m or np.any(d_att > k * c.attitude_sigma_deg))

    def _crop(self, att: np.ndarray, gim: np.ndarray) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1) px: the bounding box of the image seen at least ``min_depression_deg``
        below the horizon by the telemetry attitude (the whole image when that is off or too little)."""
        k = self.intr
        w, h = k.width_px, k.height_px
        if self.cfg.min_depression_deg <= 0 or not (np.all(np.isfinite(att)) and np.all(np.isfinite(gim))):
            return 0, 0, w, h
        xs, ys = np.meshgrid(np.linspace(0, w - 1, 17), np.linspace(0, h - 1, 13))
        q = np.c_[xs.ravel(), ys.ravel(), np.ones(xs.size)]
        rays = (q @ np.linalg.inv(k.C).T) @ R_cam_from_ned(att, gim)[0]
        dep = np.degrees(np.arcsin(rays[:, 2] / np.linalg.norm(rays, axis=1)))
        keep = dep >= self.cfg.min_depression_deg
        if keep.sum() < 4:
            return 0, 0, w, h
        px = q[keep, :2]
        step_x, step_y = (w - 1) / 16.0, (h - 1) / 12.0
        x0, x1 = int(max(0, px[:, 0].min() - step_x)), int(min(w, px[:, 0].max() + step_x + 1))
        y0, y1 = int(max(0, px[:, 1].min() - step_y)), int(min(h, px[:, 1].max() + step_y + 1))
        if x1 - x0 < w // 4 or y1 - y0 < h // 4:
            return 0, 0, w, h
        return x0, y0, x1, y1

    def summary(self) -> dict:
        """metrics.json's ``registration``: tries, successes, their share, failures by reason, wall time."""
        return {
            "tried": self.tried,
            "ok": self.ok,
            "ok_share": round(self.ok / self.tried, 4) if self.tried else None,
            "failures": dict(sorted(self.failures.items())),
            **({"ok_by_fallback": self.ok_by_fallback} if self.cfg.fallback is not None else {}),
            "wall_s": round(self.wall_s, 3),
        }
