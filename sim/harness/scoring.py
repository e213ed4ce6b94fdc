"""Scoring: the ground station's decisions against the truth (only the harness knows it).

The station returns a :class:`sim.ground.station.FrameReport` per frame and never sees the
target; :class:`Scoring` puts each report beside the truth of the same instant and gives

- the ``samples.csv`` row (:class:`sim.harness.sample.Sample`): the raw point against the
  target at the frame's capture time, each estimator against the target at ``t_s`` (when the
  estimate was made; the same instant for a stationary target), the UAV's true pose;
- what the recording shows of the frame: the camera at its true pose with the detection, the
  raw point and the estimates with their errors (and covariances).

Errors are horizontal, ``np.hypot`` of the north and east differences.

The truth scored against (:class:`ScoringConfig`, the scenario's ``scoring`` section): the target's
true position (``truth: true``), or its GPS survey (``gps_survey``): where a receiver of the flown
telemetry model would have put it (:func:`gps_survey_ne_m`). The thesis measured its target with the
same GPS (thesis 4.1), so the GPS error common to the aircraft and the survey cancels in its Table 5.1;
"the same GPS" here is the same error process as the aircraft's, continued backward in time from the
flight's first fix over the survey (a Gauss-Markov error of tau 1100 s barely changes in the minutes
between; its bias is the same; its white noise is fresh), drawn from the run's own survey stream
(``sim.world.build``, stream 11). Both truths are kept (:attr:`Scoring.truths`), so the outputs can
give the final errors against either (docs/scoring.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal, Mapping, Optional

import numpy as np

from localization.estimators.base import Estimator, PointFilterEstimator, has_covariance
from localization.geometry import CameraIntrinsics
from sim.ground.station import FrameReport, Stopwatch
from sim.harness.sample import Sample
from sim.sensors.base import Frame


@dataclass(frozen=True)
class ScoringConfig:
    """The scenario's ``scoring`` section (made by :func:`sim.world.frozen_config`): the truth scored
    against, the survey's averaging time and how long before the flight's first fix it ended (s)."""

    truth: Literal["true", "gps_survey"] = "true"
    survey_s: float = 60.0
    survey_lead_s: float = 0.0


def survey_lags_s(rate_hz: float, survey_s: float, lead_s: float) -> np.ndarray:
    """(n,) the survey's fixes as seconds before the flight's first fix: ``n = max(1, round(survey_s
    rate_hz))`` fixes at the receiver's rate, the last one ``lead_s`` before it."""
    n = max(1, int(round(float(survey_s) * float(rate_hz))))
    return float(lead_s) + np.arange(n, dtype=float) / float(rate_hz)


def gps_survey_ne_m(telemetry, rng: np.random.Generator, survey_s: float, lead_s: float) -> np.ndarray:
    """(2,) the survey's mean horizontal GPS error (survey minus truth, north/east m): the fixes of
    :func:`survey_lags_s` at the flown receiver's rate (``telemetry.gps_rate_hz``), each the error of
    ``telemetry.gps_errors_before_first_fix_ne_m`` (the aircraft's error process, backward), from ``rng``."""
    lags = survey_lags_s(telemetry.gps_rate_hz, survey_s, lead_s)
    return np.asarray(telemetry.gps_errors_before_first_fix_ne_m(lags, rng), float).reshape(-1, 2).mean(axis=0)


def can_survey(telemetry) -> bool:
    """Whether the telemetry model can tell its GPS error before the flight (the built-in ones can)."""
    return hasattr(telemetry, "gps_errors_before_first_fix_ne_m") and hasattr(telemetry, "gps_rate_hz")


def horizontal_error_m(p, truth) -> float:
    """|p - truth| in north/east (m); ``np.hypot`` of the element differences."""
    return float(np.hypot(p[0] - truth[0], p[1] - truth[1]))


class Scoring:
    """Scores every frame the station handled, and logs it to ``recorder``.

    ``truth_ned_m``: (3,) the stationary target as scored (the true position, or its GPS survey);
    ``motion``: a moving target's ``position_ned_m(t_s)`` provider (or None); ``intrinsics``: what the
    recording draws the camera with (the station's believed ones); ``estimators``: the station's, for
    their covariances; ``truths``: every truth of the run by name (``"true"``, ``"gps_survey"``: (3,)
    NED m, or None where there is none), for the outputs; ``truth``: the name of the one scored."""

    def __init__(
        self,
        truth_ned_m,
        recorder,
        intrinsics: CameraIntrinsics,
        estimators: Mapping[str, Estimator],
        stopwatch: Stopwatch,
        motion=None,
        truths: Optional[Mapping[str, Optional[np.ndarray]]] = None,
        truth: str = "true",
    ):
        self.truth_ned_m = np.asarray(truth_ned_m, float)
        self.truths = dict(truths) if truths is not None else {"true": self.truth_ned_m}
        self.truth = truth
        self.motion = motion
        self.recorder = recorder
        self.intr = intrinsics
        self.estimators = estimators
        self.sw = stopwatch
        # A recorder that computes the built-in estimators' covariances itself (the output worker's:
        # RemoteRecorder.mirror_covariance) gets their consider terms' changes, noted from the start
        mirrors = getattr(recorder, "active", False) and getattr(recorder, "mirrors_covariances", False)
        self._mirror = recorder.mirror_covariance if mirrors else None
        if self._mirror is not None:
            for est in estimators.values():
                journal = getattr(est, "journal_consider", None)
                if journal is not None:
                    journal()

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
        if self._mirror is not None:
            covs = {n: self._mirror(n, e, report.t_s) for n, e in self.estimators.items() if has_covariance(e)}
        elif rec.active:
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


def final_errors_by_truth(result) -> dict[str, dict[str, Optional[float]]]:
    """truth name -> estimator name -> the final horizontal error (m) against that truth: against the
    scored truth the last samples row's own ``{name}_err_m`` (a moving target's too), against another
    the last row's estimate beside it (a stationary target's truths, :attr:`Scoring.truths` as the run
    kept them); None where the last estimate is missing or the run has no such truth."""
    rows = getattr(result, "samples", None) or []
    last = rows[-1] if rows else None
    scored = getattr(result, "truth", "true")
    out: dict[str, dict[str, Optional[float]]] = {}
    for tname, truth in (getattr(result, "truths", None) or {}).items():
        errs: dict[str, Optional[float]] = {}
        for name in result.estimator_names:
            e = None
            if last is not None and tname == scored:
                v = last.get(f"{name}_err_m")
                e = float(v) if v is not None and math.isfinite(v) else None
            elif last is not None and truth is not None:
                n, east = last.get(f"{name}_north_m"), last.get(f"{name}_east_m")
                if n is not None and east is not None and math.isfinite(n) and math.isfinite(east):
                    e = horizontal_error_m((n, east), truth)
            errs[name] = e
        out[tname] = errs
    return out


def scoring_metrics(result) -> Optional[dict]:
    """The ``scoring`` block of metrics.json of a run scored against its GPS survey (None when scored
    against the true position: those runs' metrics are as they always were): the truth, the survey's
    settings, the survey minus the true position (north, east m) and each estimator's final error against
    both truths."""
    truth = getattr(result, "truth", "true")
    if truth == "true":
        return None
    truths = getattr(result, "truths", {}) or {}
    s = result.scenario.scoring
    true, survey = truths.get("true"), truths.get("gps_survey")
    offset = None if true is None or survey is None else [float(survey[0] - true[0]), float(survey[1] - true[1])]
    return {
        "truth": truth,
        "survey_s": float(s.survey_s),
        "survey_lead_s": float(s.survey_lead_s),
        "gps_survey_minus_true_ne_m": offset,
        "final_error_m": final_errors_by_truth(result),
    }
