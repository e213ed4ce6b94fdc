"""Scoring: the ground station's decisions against the truth (only the harness knows it).

The station returns a :class:`sim.ground.station.FrameReport` per frame and never sees the
target; :class:`Scoring` puts each report beside the truth of the same instant and gives

- the ``samples.csv`` row (:class:`sim.harness.sample.Sample`): the raw point against the
  target at the frame's capture time, each estimator against the target at ``t_s`` (when the
  estimate was made; the same instant for a stationary target), the UAV's true pose;
- what the recording shows of the frame: the camera at its true pose with the detection, the
  raw point and the estimates with their errors (and covariances).

Errors are horizontal, ``np.hypot`` of the north and east differences.
"""

from __future__ import annotations

import math
import time
from typing import Mapping, Optional

import numpy as np

from localization.estimators.base import Estimator, PointFilterEstimator, has_covariance
from localization.geometry import CameraIntrinsics
from sim.ground.station import FrameReport, Stopwatch
from sim.harness.sample import Sample
from sim.sensors.base import Frame


def horizontal_error_m(p, truth) -> float:
    """|p - truth| in north/east (m); ``np.hypot`` of the element differences."""
    return float(np.hypot(p[0] - truth[0], p[1] - truth[1]))


class Scoring:
    """Scores every frame the station handled, and logs it to ``recorder``.

    ``truth_ned_m``: (3,) the stationary target; ``motion``: a moving target's
    ``position_ned_m(t_s)`` provider (or None); ``intrinsics``: what the recording draws the
    camera with (the station's believed ones); ``estimators``: the station's, for their covariances."""

    def __init__(
        self, truth_ned_m, recorder, intrinsics: CameraIntrinsics, estimators: Mapping[str, Estimator], stopwatch: Stopwatch, motion=None
    ):
        self.truth_ned_m = np.asarray(truth_ned_m, float)
        self.motion = motion
        self.recorder = recorder
        self.intr = intrinsics
        self.estimators = estimators
        self.sw = stopwatch

    def truth_at(self, t_s: float) -> np.ndarray:
        """(3,) the target's true position at ``t_s`` (NED m)."""
        return self.truth_ned_m if self.motion is None else self.motion.position_ned_m(t_s)

    def frame(self, frame: Frame, report: FrameReport) -> Optional[Sample]:
        """The samples.csv row of a frame with a detection (None without one); logs the frame."""
        t0 = time.perf_counter()  # timed: the stored images' JPEG encoding is most of a rendered run's recording
        rec = self.recorder
        rec.log_camera(frame.capture_t_s, frame.camera_ned_m, frame.R_ned_from_cam, self.intr, frame.image, report.pixel_xy)
        if not report.detected:
            self.sw.add("logging", t0)
            return None
        sample, errs = self.sample(frame, report)
        estimates = report.estimates
        shown = {n: (e if e is None or not isinstance(self.estimators[n], PointFilterEstimator) else e[:2]) for n, e in estimates.items()}
        covs = None
        if rec.active:
            covs = {n: e.covariance(report.t_s) for n, e in self.estimators.items() if has_covariance(e)}
        raw = report.geo.target_ned_m[0] if bool(report.geo.valid[0]) else None
        rec.log_estimates(report.t_s, raw, sample.lambda_m, shown, errs, used=report.used, covariances=covs)
        self.sw.add("logging", t0)
        return sample

    def sample(self, frame: Frame, report: FrameReport) -> tuple[Sample, dict[str, float]]:
        """The row of a detected frame, and the errors (m) by name (``raw`` and every estimator)."""
        t_s, geo, tel, pixel = report.t_s, report.geo, report.telemetry, report.pixel_xy
        ok = bool(geo.valid[0])
        est = geo.target_ned_m[0] if ok else None
        truth = truth_now = self.truth_ned_m
        if self.motion is not None:  # the raw point is of the capture time, the estimates of t_s
            truth = self.motion.position_ned_m(frame.capture_t_s)
            truth_now = self.motion.position_ned_m(t_s)
        errs = {"raw": horizontal_error_m(est, truth) if ok else math.nan}
        per_est = {}
        for name, e in report.estimates.items():
            if e is None:
                per_est[name] = (math.nan, math.nan, math.nan, math.nan)
            else:
                per_est[name] = (e[0], e[1], horizontal_error_m(e, truth_now), e[2] if len(e) > 2 else math.nan)
            errs[name] = per_est[name][2]
        extra = {k: v for k, v in report.extra.items() if k != "est_down_m"}
        if self.motion is not None:
            extra.update(true_now_north_m=truth_now[0], true_now_east_m=truth_now[1], true_now_down_m=truth_now[2])
        if "est_down_m" in report.extra:  # after the truth, as the columns have always been ordered
            extra["est_down_m"] = report.extra["est_down_m"]
        tp, te = frame.true_pos_ned_m, frame.true_euler_rad
        truth_pose = (
            {}
            if tp is None
            else dict(
                true_uav_north_m=tp[0],
                true_uav_east_m=tp[1],
                true_altitude_m=-tp[2],
                true_roll_deg=math.degrees(te[0]),
                true_pitch_deg=math.degrees(te[1]),
                true_yaw_deg=math.degrees(te[2]),
            )
        )
        sample = Sample(
            t_s=t_s, capture_t_s=report.capture_t_s, telemetry_t_s=tel.t_s,
            pixel_x=pixel[0], pixel_y=pixel[1],
            north_m=tel.pos_ned_m[0], east_m=tel.pos_ned_m[1], altitude_m=-tel.pos_ned_m[2],
            roll_deg=math.degrees(tel.att_rad[0]), pitch_deg=math.degrees(tel.att_rad[1]),
            yaw_deg=math.degrees(tel.att_rad[2]),
            gimbal_az_deg=math.degrees(tel.gimbal_rad[0]), gimbal_el_deg=math.degrees(tel.gimbal_rad[1]),
            true_north_m=truth[0], true_east_m=truth[1], true_down_m=truth[2],
            est_north_m=est[0] if ok else math.nan, est_east_m=est[1] if ok else math.nan,
            lambda_m=geo.lam_m[0], err_m=errs["raw"],
            ray_status=int(geo.status[0]), used=report.used, crosswind_rejected=report.crosswind_rejected,
            gimbal_settling=report.gimbal_settling, estimates=per_est, extra=extra, **truth_pose,
        )  # aligned by hand # fmt: skip
        return sample, errs
