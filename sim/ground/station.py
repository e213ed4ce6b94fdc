"""Step 6 of the loop: what the ground station does with each frame that reaches it.

Segment the cloth (or take the analytic pixel), servo the gimbal, localise
the pixel with the telemetry (thesis eqs. 3.9-3.14), decide whether the
sample is used (ray met the ground, not a crosswind leg, servos not slewing),
update every estimator, move the orbit centre, and report what it decided (a
:class:`FrameReport`). It is configured by a :class:`sim.ground.config.StationConfig` and knows
the world only through the frames, the telemetry and the :class:`OperatorKnowledge`; the
harness (:mod:`sim.harness.scoring`) turns each report into a ``samples.csv`` row.

Beyond the thesis (scenario section ``localization``):

- ``wind: estimate``: a :class:`localization.wind.WindEstimator` is fed each new
  GPS fix's ground velocity with the pitot airspeed of the telemetry that
  carries it; once the wind is determined, a GPS-course heading
  (``telemetry.heading_source: gps_course``) is corrected by the crab angle
  (:func:`localization.wind.crab_angle_rad` of the course, which between
  fixes is the gyro-predicted one) before geolocating, and crosswind rejection
  uses the estimated wind. The corrected telemetry is what the Observation carries.
  With ``orbit_weighting: angle`` the usable samples are thinned in proportion to the
  ground speed (:class:`localization.wind.EqualAngleSampler`), so that the estimators
  weigh every stretch of the orbit equally (the rest: ``orbit_thinned``, not used).
- ``ground: terrain``: the geolocator (:mod:`sim.ground.geolocator`) intersects the line of
  sight with the operator's height map; a ray that leaves the map is never used.
- ``registration``: the registrar (:mod:`sim.ground.registrar`) registers frames to the operator's
  map at its own rate; a registered target fix goes into the Observation (``registered_ne_m``,
  ``registered_cov_m2``), the outcome into the FrameReport (``reg_status``, ``reg_inliers``).
  With ``registered_pose`` the registered vehicle pose replaces the telemetry's (the frames
  between registrations: the telemetry plus the last registration's correction, for ``hold_s``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from localization.estimators.base import (
    Estimator,
    Observation,
    observation_from_geolocation,
)
from localization.consider import ErrorModel, FrameErrors
from localization.geometry import CameraIntrinsics, Geolocation, MountGeometry, wrap_pi
from localization.wind import (
    EqualAngleSampler,
    WindEstimate,
    WindEstimator,
    crab_angle_rad,
    heading_from_wind,
)
from sim.ground.config import StationConfig
from sim.ground.mission import Mission
from sim.ground.operator import OperatorKnowledge
from sim.ground.tracker import GimbalTracker
from sim.roles import Detector, Geolocator, Registrar
from sim.sensors.base import Frame
from sim.sensors.telemetry import TelemetryRecord


class Stopwatch:
    """Wall time per loop stage (s), for the benchmark's breakdown."""

    def __init__(self):
        self.totals: dict[str, float] = {}

    def add(self, stage: str, t0: float) -> float:
        t1 = time.perf_counter()
        self.totals[stage] = self.totals.get(stage, 0.0) + (t1 - t0)
        return t1


class SettleMonitor:
    """When may the ground station trust the commanded gimbal angles? (thesis 4.1: no servo feedback)

    From the servo specification alone (rate limit, lag; never the actual
    angles) it predicts how far each command step is from done at a frame's
    capture time: a rate-limited ramp of |d| / rate, then the first-order tail
    |d| exp(-(t - t_ramp) / tau). Frames whose predicted residual exceeds
    ``tolerance_deg`` are flagged ``gimbal_settling`` and not used.
    """

    def __init__(self, rate_limit_dps: float, time_constant_s: float, tolerance_deg: float, enabled: bool):
        self.rate_rps = math.radians(rate_limit_dps)
        self.tau_s = max(time_constant_s, 1e-6)
        self.tol_rad = math.radians(tolerance_deg)
        self.enabled = enabled
        self._last_cmd: Optional[np.ndarray] = None
        self._history: deque[tuple[float, float]] = deque(maxlen=32)  # (t_cmd, step_rad)

    def command(self, t_s: float, cmd_rad) -> np.ndarray:
        cmd = np.asarray(cmd_rad, float)
        last = self._last_cmd
        if last is not None:
            if cmd.shape == (2,) and last.shape == (2,):  # (az, el), every frame: in floats, the same double
                (c0, c1), (l0, l1) = cmd.tolist(), last.tolist()
                a, b = abs(wrap_pi(c0 - l0)), abs(wrap_pi(c1 - l1))
                step = a if a >= b else b if b >= a else math.nan  # np.max's NaN too
            else:
                step = float(np.max(np.abs(wrap_pi(cmd - last))))
            if step > 0.0:
                self._history.append((t_s, step))
        self._last_cmd = cmd
        return cmd

    def residual_rad(self, capture_t_s: float) -> float:
        total = 0.0
        for t_cmd, step in self._history:
            dt = capture_t_s - t_cmd
            if dt < 0:
                continue  # commanded after the frame was taken
            t_ramp = max(0.0, step / self.rate_rps - self.tau_s)
            total += step if dt < t_ramp else step * math.exp(-(dt - t_ramp) / self.tau_s)
        return total

    def settling(self, capture_t_s: float) -> bool:
        return self.enabled and self.residual_rad(capture_t_s) > self.tol_rad


def yaw_off_air_velocity_rad(roll_rad: float, pitch_rad: float) -> float:
    """Body yaw minus the heading of the air-relative velocity (rad), no sideslip, level flight.

    The air velocity is ``V [cos a, 0, sin a]`` in body axes; level flight gives
    ``tan a = tan(theta) / cos(phi)``; its horizontal direction is the yaw minus
    ``atan2(sin a sin phi, cos a cos theta + sin a cos phi sin theta)`` (about theta tan phi:
    3 deg for the Zagi's 10 deg pitch in a 19 deg bank)."""
    phi, theta = float(roll_rad), float(pitch_rad)
    a = math.atan2(math.tan(theta), max(math.cos(phi), 1e-3))
    return math.atan2(math.sin(a) * math.sin(phi), math.cos(a) * math.cos(theta) + math.sin(a) * math.cos(phi) * math.sin(theta))


def crosswind(course_rad: float, wind_to_rad: float, reject_deg: Optional[float], wind_mps: float) -> bool:
    """True when the course is within ``reject_deg`` of perpendicular to the wind (thesis ch. 5)."""
    if reject_deg is None or wind_mps <= 0.0:
        return False
    rel = abs(wrap_pi(course_rad - wind_to_rad))  # 0..pi
    return abs(rel - math.pi / 2) <= math.radians(reject_deg)


@dataclass(frozen=True)
class FrameReport:
    """What the station decided about one frame that reached it (the harness scores it: :mod:`sim.harness.scoring`).

    ``pixel_xy``: (2,) the detection (undistorted), None when nothing was found (then ``geo`` is
    None and the flags are False); ``telemetry``: the record as used (crab-corrected);
    ``geo``: the one-row geolocation; ``estimates``: name -> (2,) or (3,) NED m, or None;
    ``extra``: the columns of the options (wind estimate, orbit thinning, the map's down)."""

    t_s: float  # ground-station time the frame was processed
    capture_t_s: float
    telemetry: TelemetryRecord
    pixel_xy: Optional[np.ndarray]
    geo: Optional[Geolocation]
    used: bool
    crosswind_rejected: bool
    gimbal_settling: bool
    orbit_thinned: Optional[bool]
    estimates: dict[str, Optional[np.ndarray]]
    extra: dict = field(default_factory=dict)
    reg_status: str = ""  # map registration of this frame: "" not tried, "ok", or why it failed
    reg_inliers: int = 0

    @property
    def detected(self) -> bool:
        return self.pixel_xy is not None


class GroundStation:
    """Processes frames in arrival order; ``command_gimbal(t_s, (az, el))`` sends gimbal commands.

    ``estimators`` maps each scenario entry's name to its estimator; the orbit
    centre follows ``center_estimator`` (a name, or "none"). Every frame that
    arrives becomes one :class:`Observation` for every estimator and one :class:`FrameReport`.
    """

    def __init__(
        self,
        cfg: StationConfig,
        intrinsics: CameraIntrinsics,
        mount: MountGeometry,
        mission: Mission,
        command_gimbal: Callable[[float, np.ndarray], None],
        stopwatch: Stopwatch,
        detector: Detector,
        estimators: dict[str, Estimator],
        geolocator: Geolocator,
        *,
        undistort: Optional[Callable[[np.ndarray], np.ndarray]] = None,
        operator: Optional[OperatorKnowledge] = None,
        wind_estimator: Optional[WindEstimator] = None,
        registrar: Optional[Registrar] = None,
        registered_pose: bool = False,
        error_model: Optional[ErrorModel] = None,
    ):
        self.cfg = cfg
        self.undistort = undistort  # believed lens model: detected pixel -> ideal pixel (camera.distortion)
        self.intr = intrinsics
        self.mount = mount
        self.mission = mission
        self.command_gimbal = command_gimbal
        self.sw = stopwatch
        self.detector = detector
        self.estimators = estimators
        self.geolocator = geolocator
        self.center_estimator = cfg.center_estimator
        self.tracker = GimbalTracker(cfg.tracker, intrinsics, mount)
        self.settle = SettleMonitor(
            cfg.servo_rate_limit_dps, cfg.servo_time_constant_s, cfg.tracker.slew_tolerance_deg,
            cfg.tracker.reject_while_slewing,
        )  # aligned by hand # fmt: skip
        # crosswind rejection's wind before (or without) an estimate: the operator's forecast
        self.operator = operator if operator is not None else OperatorKnowledge()
        self._wind_to_rad = self.operator.wind_forecast_to_rad or 0.0
        self._wind_mps = self.operator.wind_forecast_mps or 0.0
        self.estimate_ned_m: Optional[np.ndarray] = None  # best current estimate (chosen estimator, else raw)
        self.prior_px: Optional[np.ndarray] = None
        self.detections = 0
        self.n_used = 0
        self.first_sample_t_s: Optional[float] = None
        self.error_model = error_model  # the declared errors the observations carry (consider covariances)
        self._prev_tel: Optional[TelemetryRecord] = None  # the previous frame's record (turn rate)
        self.wind_estimator = wind_estimator  # localization.wind: estimate
        self.wind: Optional[WindEstimate] = None  # the current wind estimate, once determined
        self._last_fix_t_s = -math.inf
        self.correct_heading = self.wind_estimator is not None and cfg.heading_from_gps_course
        angle = self.wind_estimator is not None and cfg.orbit_weighting == "angle"
        self.angle_sampler = EqualAngleSampler() if angle else None
        # (telemetry t_s, received heading, heading used) per frame, rad: for tests and diagnostics
        self.heading_log: list[tuple[float, float, float]] = []
        self.registrar = registrar  # localization.registration (None: off)
        self.registered_pose = registered_pose and registrar is not None
        self._pose_fix: Optional[tuple[float, np.ndarray, np.ndarray]] = None  # (t, d pos, d att) of the last registered pose

    def drain_events(self) -> list[tuple[float, str]]:
        """The gimbal tracker's state changes since the last call, as ``(t_s, text)``."""
        ev = self.tracker.events
        if not ev:
            return []
        out = [(e.t_s, f"gimbal tracker: {e.from_state} -> {e.to_state}") for e in ev]
        ev.clear()
        return out

    def _observe_air(self, tel: TelemetryRecord) -> None:
        """Feed each new GPS fix (ground velocity + airspeed) to the wind estimator."""
        fix_t = float(getattr(tel, "gps_fix_t_s", math.nan))
        if self.wind_estimator is None or not fix_t > self._last_fix_t_s:
            return
        self._last_fix_t_s = fix_t
        self.wind_estimator.add(fix_t, tel.gps_vel_ne_mps, tel.airspeed_mps)
        self.wind = self.wind_estimator.estimate()

    def _corrected(self, tel: TelemetryRecord) -> TelemetryRecord:
        """``tel`` with a GPS-course heading replaced by the body yaw from the estimated wind.

        Between fixes the telemetry's course is the fix's course plus the gyro-integrated
        *heading* change, so the crab angle to add is the one at the fix (from the fix's
        ground velocity), not the crab of the predicted course. With ``yaw_from_bank`` the
        nose's yaw off the air-velocity direction in a banked turn is added; with
        ``arc_prediction`` the position between fixes follows the turn."""
        w = self.wind
        if not self.correct_heading or w is None:
            return tel
        cfg = self.cfg
        v_fix = np.asarray(getattr(tel, "gps_vel_ne_mps", (math.nan, math.nan)), float)
        if np.all(np.isfinite(v_fix)) and np.hypot(*v_fix) > 0.0:
            course_fix = math.atan2(v_fix[1], v_fix[0])
            air_fix = float(heading_from_wind(v_fix, w.wind_ne_mps))
            crab = wrap_pi(air_fix - course_fix)
        else:  # no fix velocity: the crab angle of the (predicted) course
            course_fix = air_fix = math.nan
            crab = float(crab_angle_rad(tel.course_rad, w.wind_ne_mps, w.airspeed_scale * tel.airspeed_mps))
        if not math.isfinite(crab):
            return tel
        att = np.asarray(tel.att_rad, float).copy()
        air_heading = tel.course_rad + crab
        yaw = air_heading
        if cfg.yaw_from_bank:
            yaw += yaw_off_air_velocity_rad(att[0], att[1])
        att[2] = wrap_pi(yaw)
        pos = np.asarray(tel.pos_ned_m, float).copy()
        fix_ne = np.asarray(getattr(tel, "gps_fix_ne_m", (math.nan, math.nan)), float)
        dt = tel.t_s - float(getattr(tel, "gps_fix_t_s", math.nan))
        if cfg.arc_prediction and cfg.gps_predicts_between_fixes and math.isfinite(air_fix) and np.all(np.isfinite(fix_ne)) and dt > 0.0:
            turn = wrap_pi(tel.course_rad - course_fix)  # gyro-integrated heading change since the fix
            va = float(np.hypot(*(v_fix - w.wind_ne_mps)))
            half = 0.5 * turn
            chord = va * dt * (math.sin(half) / half if abs(half) > 1e-9 else 1.0)
            mid = air_fix + half
            pos[:2] = fix_ne + w.wind_ne_mps * dt + chord * np.array([math.cos(mid), math.sin(mid)])
        return dataclasses.replace(tel, att_rad=att, pos_ned_m=pos)

    def _register(self, frame: Frame, tel: TelemetryRecord, pixel):
        """(telemetry as used, outcome or None, usable): the map registration of ``frame`` when due;
        with ``registered_pose``, the registered pose (or the last one's correction, ``hold_s``) in
        ``tel``, and ``usable`` False for a frame without one when ``unregistered: drop``."""
        if self.registrar is None:
            return tel, None, True
        t0 = time.perf_counter()
        out = self.registrar.register(frame, tel, pixel)
        self.sw.add("registration", t0)
        if not self.registered_pose:
            return tel, out, True
        pos, att = np.asarray(tel.pos_ned_m, float), np.asarray(tel.att_rad, float)
        if out is not None and out.pos_ned_m is not None and out.att_rad is not None:
            self._pose_fix = (frame.capture_t_s, out.pos_ned_m - pos, wrap_pi(out.att_rad - att))
        fix = self._pose_fix
        if fix is None or frame.capture_t_s - fix[0] > self.registrar.cfg.hold_s + 1e-9:
            return tel, out, self.registrar.cfg.unregistered != "drop"
        return dataclasses.replace(tel, pos_ned_m=pos + fix[1], att_rad=wrap_pi(att + fix[2])), out, True

    def registration_summary(self) -> dict:
        """The registrar's counts (metrics.json's ``registration``), {} without one."""
        return {} if self.registrar is None else self.registrar.summary()

    def _frame_errors(self, received: TelemetryRecord, used: TelemetryRecord, capture_t_s: float) -> Optional[FrameErrors]:
        """What the frame's Observation says of its errors: the declared model, the wind estimate the
        heading was corrected with (``used`` is not ``received``), and the known errors the station
        leaves in (:meth:`_systematic`); None without a model."""
        if self.error_model is None:
            return None
        sys_terms = self._systematic(received, used, capture_t_s)
        w = self.wind
        if used is received or w is None:
            return FrameErrors(self.error_model, systematic=sys_terms)
        va = w.airspeed_scale * float(getattr(used, "airspeed_mps", math.nan))
        return FrameErrors(self.error_model, np.asarray(w.wind_ne_mps, float), np.asarray(w.wind_covariance, float), va, sys_terms)

    def _systematic(self, received: TelemetryRecord, used: TelemetryRecord, capture_t_s: float) -> np.ndarray:
        """(10,) the known-size errors of the frame's telemetry terms (localization.consider.TERMS) that the
        station does not correct: the telemetry is ``dt = tel.t_s - capture`` newer than the image (the
        pairing of ``telemetry.latency_s``), so its position is ahead by the ground velocity times dt
        and its heading by the heading's rate times dt (from the previous frame's record); a GPS-course
        heading is the direction of the air velocity (crab-corrected) or of the ground velocity, not of
        the nose, which yaws off the air velocity in a banked turn (``yaw_off_air_velocity_rad``,
        unless ``yaw_from_bank`` added it)."""
        out = np.zeros(10)
        prev, self._prev_tel = self._prev_tel, used
        dt = float(received.t_s) - float(capture_t_s)
        if math.isfinite(dt) and dt != 0.0:
            v = np.asarray(getattr(received, "gps_vel_ne_mps", (math.nan, math.nan)), float)
            if not all(map(math.isfinite, v.ravel().tolist())):
                assert self.error_model is not None
                c = float(received.course_rad)
                v = self.error_model.airspeed_mps * np.array([math.cos(c), math.sin(c)])
            out[0:2] = v * dt
            if prev is not None and 0.0 < received.t_s - prev.t_s <= 1.0:
                rate = wrap_pi(float(used.att_rad[2]) - float(prev.att_rad[2])) / (received.t_s - prev.t_s)
                out[5] = rate * dt
        if self.cfg.heading_from_gps_course and not (self.cfg.yaw_from_bank and used is not received):
            out[5] -= yaw_off_air_velocity_rad(float(used.att_rad[0]), float(used.att_rad[1]))
        return out

    def _thinned(self, tel: TelemetryRecord) -> bool:
        """``orbit_weighting: angle``: is this otherwise usable sample left out to even out the orbit?

        The keep ratio is ``Vg / (Va + |w|)`` of the wind triangle at the sample's air heading
        (the crab-corrected heading; else the fix's ground course, which is the air heading
        to within the crab angle); nothing is thinned before the wind is determined."""
        w = self.wind
        if self.angle_sampler is None or w is None:
            return False
        va = w.airspeed_scale * float(tel.airspeed_mps)
        if self.correct_heading:
            psi = float(tel.att_rad[2])
        else:
            v_fix = np.asarray(getattr(tel, "gps_vel_ne_mps", (math.nan, math.nan)), float)
            psi = float(heading_from_wind(v_fix, w.wind_ne_mps))
        return not self.angle_sampler.offer(self.angle_sampler.keep_ratio(psi, w.wind_ne_mps, va))

    def _wind_extra(self) -> dict:
        w = self.wind
        if self.wind_estimator is None:
            return {}
        if w is None:
            return {"wind_north_mps": math.nan, "wind_east_mps": math.nan, "airspeed_scale": math.nan}
        return {
            "wind_north_mps": float(w.wind_ne_mps[0]),
            "wind_east_mps": float(w.wind_ne_mps[1]),
            "airspeed_scale": float(w.airspeed_scale),
        }

    def _on_ground(self, ne) -> np.ndarray:
        """(3,) the point ``ne`` on the ground the station knows (its geolocator's)."""
        return self.geolocator.on_ground(ne)

    def _predicted_center(self, t_s: float) -> Optional[np.ndarray]:
        """The centre estimator's estimate at ``t_s`` on the ground, if it predicts a moving target
        (class attribute ``predicts_motion``, e.g. cv_kalman); else None (its estimate stays put)."""
        est = self.estimators.get(self.center_estimator)
        if est is None or not getattr(est, "predicts_motion", False):
            return None
        e = est.estimate(t_s)
        return None if e is None else self._on_ground(np.asarray(e, float)[:2])

    def start(self) -> None:
        """Initial gimbal pointing (the tracker's search pointing)."""
        self.command_gimbal(0.0, self.settle.command(0.0, self.tracker.command_rad))

    def _command(self, t_s: float, cmd) -> None:
        self.command_gimbal(t_s, self.settle.command(t_s, cmd))

    def _detect(self, frame: Frame) -> Optional[np.ndarray]:
        t0 = time.perf_counter()
        pixel = self.detector.detect(frame, self.prior_px)
        if frame.image is not None:
            self.sw.add("detection", t0)
        if pixel is not None and self.undistort is not None:
            pixel = np.asarray(self.undistort(pixel), float)
        return pixel

    def _update_estimators(self, obs: Observation, t_s: float) -> dict[str, Optional[np.ndarray]]:
        out = {}
        for name, est in self.estimators.items():
            try:
                est.update(obs)
                e = est.estimate(t_s)
            except SystemExit as exc:  # a plug-in cannot end the run as a success (SystemExit is no Exception)
                raise RuntimeError(
                    f"estimator {name!r} called sys.exit({exc.code!r}); an estimator reports a "
                    f"missed update by returning None from estimate(), it never exits"
                ) from exc
            if e is not None:
                try:
                    e = np.asarray(e, float)
                except (TypeError, ValueError):
                    e = np.empty(0)  # no array at all: reported as such below
                if e.shape not in ((2,), (3,)):  # named here, not as a numpy message somewhere downstream
                    raise RuntimeError(
                        f"estimator {name!r}: estimate({t_s:g}) returned shape {e.shape}; it must be "
                        "(north, east) or (north, east, down) in metres, or None for no estimate"
                    )
            out[name] = e
        return out

    def process(self, t_s: float, frame: Frame, tel: TelemetryRecord) -> FrameReport:
        """Handle one frame at ground time ``t_s`` with telemetry ``tel``: what was decided."""
        pixel = self._detect(frame)
        self._observe_air(tel)
        received_heading = float(tel.att_rad[2])
        received, tel = tel, self._corrected(tel)
        errors = self._frame_errors(received, tel, frame.capture_t_s)
        self.heading_log.append((tel.t_s, received_heading, float(tel.att_rad[2])))
        tel, reg, pose_usable = self._register(frame, tel, pixel)
        reg_fields = {} if reg is None else {"reg_status": reg.status, "reg_inliers": reg.n_inliers}
        if pixel is None:
            c = self.mission.orbit_center_ne_m
            guess = self.estimate_ned_m if self.estimate_ned_m is not None or c is None else np.array([c[0], c[1], 0.0])
            predicted = self._predicted_center(t_s)
            if predicted is not None:  # a moving-target estimator: point (and orbit) where it predicts now
                guess = predicted
                self.mission.on_estimate(t_s, None, predicted[:2], False, n_used=self.n_used)
            self._command(t_s, self.tracker.on_miss(t_s, tel, guess))
            self.prior_px = None
            estimates = self._update_estimators(
                observation_from_geolocation(frame.capture_t_s, None, tel, self.intr, self.mount, None, False, t_s, errors),
                t_s)  # aligned by hand # fmt: skip
            return FrameReport(t_s, frame.capture_t_s, tel, None, None, False, False, False, None, estimates, {}, **reg_fields)
        self.detections += 1
        self.prior_px = pixel
        slewing = self.settle.settling(frame.capture_t_s)
        self._command(t_s, self.tracker.on_detection(t_s, pixel))

        t0 = time.perf_counter()
        geo = self.geolocator.locate(pixel, tel)
        t0 = self.sw.add("localization", t0)
        ok = bool(geo.valid[0])
        est = geo.target_ned_m[0] if ok else None
        wind_to, wind_mps = self._wind_to_rad, self._wind_mps
        if self.wind is not None:  # the estimated wind, once there is one
            wind_to, wind_mps = math.atan2(self.wind.wind_ne_mps[1], self.wind.wind_ne_mps[0]), self.wind.speed_mps
        rejected = crosswind(tel.course_rad, wind_to, self.cfg.reject_crosswind_deg, wind_mps)
        used = ok and not rejected and not slewing and pose_usable
        thinned = used and self._thinned(tel)
        used = used and not thinned
        if self.first_sample_t_s is None and ok:
            self.first_sample_t_s = t_s
        obs = observation_from_geolocation(frame.capture_t_s, pixel, tel, self.intr, self.mount, geo, used, t_s, errors)
        if reg is not None and reg.target_ne_m is not None:
            obs = dataclasses.replace(obs, registered_ne_m=reg.target_ne_m, registered_cov_m2=reg.target_cov_m2)
        estimates = self._update_estimators(obs, t_s)
        center = estimates.get(self.center_estimator)
        chosen = None if center is None else center[:2]
        if chosen is not None and not all(map(math.isfinite, np.ravel(chosen).tolist())):  # the orbit cannot follow a NaN
            raise RuntimeError(
                f"the orbit centre's estimator {self.center_estimator!r} returned a non-finite "
                f"estimate {chosen.tolist()} at t = {t_s:g} s; it must return finite metres or None"
            )
        if chosen is not None:
            self.estimate_ned_m = self._on_ground(chosen)
        elif ok:
            self.estimate_ned_m = est
        self.n_used += used
        self.mission.on_estimate(t_s, est, chosen, used, n_used=self.n_used)
        self.sw.add("estimators", t0)
        extra = self._wind_extra()
        if self.angle_sampler is not None:
            extra["orbit_thinned"] = thinned
        if self.geolocator.reports_down:
            extra["est_down_m"] = float(est[2]) if ok else math.nan
        return FrameReport(
            t_s,
            frame.capture_t_s,
            tel,
            pixel,
            geo,
            used,
            rejected,
            slewing,
            thinned if self.angle_sampler is not None else None,
            estimates,
            extra,
            **reg_fields,
        )
