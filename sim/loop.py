"""The closed loop. :func:`run_scenario` owns the simulation clock.

Order of one FDM tick (dt = 1 / aircraft.fdm_rate_hz):

1. autopilot tick (every fdm/autopilot steps): the mission picks the guidance
   (search pattern or orbit) -> course/altitude/airspeed commands -> autopilot
   -> elevon/throttle inputs;
2. FDM step (JSBSim) -> true aircraft state;
3. gimbal servo step towards the current command (rate limit, lag, bias);
4. telemetry tick (every fdm/telemetry steps): what the ground station
   receives (GPS fix when due, prediction between fixes, baro, attitude);
5. camera tick (every fdm/camera steps): render the true pose with the actual
   gimbal angles (or, with ``render=False``, project the target analytically
   and add pixel noise); the frame is queued with its capture time;
6. ground station: each queued frame whose latency has elapsed is segmented,
   drives the gimbal tracker, is localised with the latest telemetry
   (thesis eqs. 3.9-3.14), passes the crosswind rejection, and updates every
   filter; the orbit centre follows the chosen filter;
7. logging (rerun recording, samples table).

Every random draw comes from Generators spawned from the scenario seed.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from localization.detection import DetectorConfig, detect_target
from localization.filters import make_filter
from localization.geometry import CameraIntrinsics, MountGeometry, geolocate, project
from sim.errors import UavlocInputError
from sim.mission import Mission
from sim.scenario import Scenario
from sim.telemetry import TelemetryModel
from sim.tracker import GimbalTracker


@dataclass
class Frame:
    """A camera frame waiting for the ground station (latency)."""

    capture_t_s: float
    image: Optional[np.ndarray]  # (H, W, 3) uint8, None without rendering
    pixel_xy: Optional[np.ndarray]  # analytic pixel (no-render mode) or None
    truth_pixel_xy: Optional[np.ndarray]


@dataclass
class RunResult:
    scenario: Scenario
    samples: list[dict] = field(default_factory=list)
    frames: int = 0
    detections: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    termination: str = "duration"
    orbit_radius_errors_m: list[float] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    stage_s: dict[str, float] = field(default_factory=dict)
    first_sample_t_s: Optional[float] = None
    filter_names: list[str] = field(default_factory=list)


def _ratio(fast_hz: float, slow_hz: float, what: str) -> int:
    r = fast_hz / slow_hz
    if abs(r - round(r)) > 1e-6 or round(r) < 1:
        raise UavlocInputError(
            f"{what} ({slow_hz} Hz) must divide aircraft.fdm_rate_hz ({fast_hz} Hz); "
            f"choose e.g. {fast_hz / max(1, round(r))} Hz"
        )
    return int(round(r))


def intrinsics_of(scn: Scenario) -> CameraIntrinsics:
    c = scn.camera
    return CameraIntrinsics(
        width_px=c.width_px,
        height_px=c.height_px,
        fx_px=c.fx_px,
        fy_px=c.fy_px,
        ox_px=c.width_px / 2.0 if c.ox_px is None else c.ox_px,
        oy_px=c.height_px / 2.0 if c.oy_px is None else c.oy_px,
    )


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
        if self._last_cmd is not None:
            step = float(np.max(np.abs((cmd - self._last_cmd + np.pi) % (2 * np.pi) - np.pi)))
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


def _crosswind(course_rad: float, wind_to_rad: float, reject_deg: Optional[float], wind_mps: float) -> bool:
    """True when the course is within ``reject_deg`` of perpendicular to the wind (thesis ch. 5)."""
    if reject_deg is None or wind_mps <= 0.0:
        return False
    rel = abs((course_rad - wind_to_rad + math.pi) % (2 * math.pi) - math.pi)  # 0..pi
    return abs(rel - math.pi / 2) <= math.radians(reject_deg)


class _Stopwatch:
    def __init__(self):
        self.totals: dict[str, float] = {}

    def add(self, stage: str, t0: float) -> float:
        t1 = time.perf_counter()
        self.totals[stage] = self.totals.get(stage, 0.0) + (t1 - t0)
        return t1


def run_scenario(
    scn: Scenario,
    *,
    render: bool = True,
    recorder=None,
    progress: Callable[[float, float], None] | None = None,
    renderer=None,
) -> RunResult:
    """Fly ``scn`` closed loop. ``recorder`` (sim.recording.Recorder) is optional.

    ``progress(sim_time_s, duration_s)`` is called about once per simulated second.
    Returns everything produced so far even when a component raises: the
    exception is attached to ``RunResult.termination`` and re-raised by the caller.
    """
    from sim.world import build_world  # heavy imports (JSBSim, pyrender) only when flying

    wall0 = time.perf_counter()
    seeds = np.random.SeedSequence(scn.seed)
    rng_tel, rng_pix, rng_gimbal, rng_img, seed_fdm = (np.random.default_rng(s) for s in seeds.spawn(5))
    intr = intrinsics_of(scn)
    mount = MountGeometry(tuple(scn.camera.gimbal_offset_b_m), tuple(scn.camera.camera_offset_g_m))
    fdm_hz = scn.aircraft.fdm_rate_hz
    n_ap = _ratio(fdm_hz, scn.aircraft.autopilot_rate_hz, "aircraft.autopilot_rate_hz")
    n_tel = _ratio(fdm_hz, scn.telemetry.rate_hz, "telemetry.rate_hz")
    n_cam = _ratio(fdm_hz, scn.camera.rate_hz, "camera.rate_hz")
    dt = 1.0 / fdm_hz
    n_steps = int(round(scn.duration_s * fdm_hz))

    world = build_world(scn, seed=int(seed_fdm.integers(1, 2**31 - 1)), rng_gimbal=rng_gimbal, render=render,
                        intrinsics=intr, mount=mount, renderer=renderer, rng_image=rng_img)
    truth_ned = world.target_ned_m
    tel_model = TelemetryModel(scn.telemetry, rng_tel)
    tracker = GimbalTracker(scn.tracker, intr, mount)
    det_cfg = DetectorConfig(min_area_px=scn.detector.min_area_px, max_area_px=scn.detector.max_area_px)
    mission = Mission(scn, truth_ned)

    filters = {}
    for name in scn.filters.enabled:
        if name == "moving_average":
            w = scn.filters.moving_average_window
            filters[name] = make_filter(name, **({"window_s": scn.orbit_period_s} if w == "orbit" else {"window": int(w)}))
        elif name == "kalman":
            k = scn.filters.kalman
            filters[name] = make_filter(name, x0=k.x0_m, p0=k.p0_m2, q=k.q_m2, r=k.r_m2)
        else:
            filters[name] = make_filter(name)
    res = RunResult(scenario=scn, filter_names=list(filters))
    sw = _Stopwatch()

    wind = scn.wind.steady
    wind_to_rad = math.radians(wind.from_deg + 180.0)
    queue: deque[Frame] = deque()
    latest_tel = None
    tel_history: deque = deque(maxlen=max(4, int(scn.telemetry.rate_hz * (scn.telemetry.latency_s + 2.0))))
    last_progress = -1.0
    estimate_ned: Optional[np.ndarray] = None
    prior_px: Optional[np.ndarray] = None
    n_used = 0
    state = world.fdm.state
    controls = None
    settle = SettleMonitor(scn.gimbal.rate_limit_dps, scn.gimbal.time_constant_s, scn.tracker.slew_tolerance_deg,
                           scn.tracker.reject_while_slewing)
    world.gimbal.command(*settle.command(0.0, tracker.command_rad))

    if recorder is not None:
        recorder.log_static_scene(truth_ned, world.target_corners_ned_m)
        c = mission.orbit_center_ne_m
        where = "" if c is None else f" around the initial guess ({c[0]:.1f}, {c[1]:.1f}) m"
        recorder.log_event(0.0, f"mission start: {mission.mode}{where}")
    try:
        for step in range(n_steps):
            t0 = time.perf_counter()
            # 1. autopilot tick
            if step % n_ap == 0:
                cmd = mission.guidance_command(state)
                controls = world.autopilot.compute(cmd, state)
            # 2. FDM
            state = world.fdm.step(controls)
            t = float(state.t_s)
            # 3. gimbal servo
            world.gimbal.step(dt)
            t0 = sw.add("fdm+autopilot", t0)
            # 4. telemetry
            if step % n_tel == 0:
                latest_tel = tel_model.sample(state, world.gimbal.commanded_rad)
                tel_history.append(latest_tel)
                t0 = sw.add("telemetry", t0)
                if recorder is not None:
                    recorder.log_uav(t, state.pos_ned_m, world.R_ned_from_body(state), state.airspeed_mps,
                                     state.altitude_m, state.wind_ned_mps)
                    recorder.log_gimbal(t, world.gimbal.commanded_rad, world.gimbal.actual_rad)
                    t0 = sw.add("logging", t0)
            # 5. camera
            if step % n_cam == 0:
                res.frames += 1
                actual = world.gimbal.actual_rad
                proj = project(truth_ned, state.pos_ned_m, state.euler_rad, actual, intr, mount)
                truth_px = proj.pixel_xy[0] if proj.in_image[0] else None
                if render:
                    img = world.render(state.pos_ned_m, state.euler_rad, actual)
                    t0 = sw.add("render", t0)
                    queue.append(Frame(t, img, None, truth_px))
                else:
                    px = None
                    # Like the segmentation's border rejection: the whole cloth must be in the image.
                    half_px = intr.fx_px * scn.scene.target.size_m / (2.0 * max(float(proj.depth_m[0]), 1e-6)) + 1.0
                    k = intr
                    inside = truth_px is not None and (
                        half_px <= truth_px[0] <= k.width_px - 1 - half_px and half_px <= truth_px[1] <= k.height_px - 1 - half_px
                    )
                    if inside and world.target_visible(state, actual):
                        px = truth_px + rng_pix.normal(0.0, scn.camera.pixel_noise_px, 2)
                    queue.append(Frame(t, None, px, truth_px))
            # 6. ground station
            while queue and queue[0].capture_t_s + scn.telemetry.latency_s <= t + 1e-9:
                frame = queue.popleft()
                # The thesis pairs each image with the newest telemetry (its latency error);
                # with compensate_latency the record nearest the image's capture time is used.
                tel = latest_tel
                if scn.telemetry.compensate_latency and tel_history:
                    tel = min(tel_history, key=lambda r: abs(r.t_s - frame.capture_t_s))
                if frame.image is not None:
                    t0 = time.perf_counter()
                    det = detect_target(frame.image, det_cfg, prior_xy=prior_px)
                    t0 = sw.add("detection", t0)
                    if det is not None and det.touches_border and scn.detector.reject_border:
                        det = None
                    pixel = None if det is None else np.asarray(det.pixel_xy, float)
                else:
                    pixel = frame.pixel_xy
                if pixel is None:
                    c = mission.orbit_center_ne_m
                    guess = estimate_ned if estimate_ned is not None or c is None else np.array([c[0], c[1], 0.0])
                    world.gimbal.command(*settle.command(t, tracker.on_miss(t, tel, guess)))
                    mission.on_miss(t)
                    prior_px = None
                    if recorder is not None and frame.image is not None:
                        recorder.log_camera(frame.capture_t_s, world.camera_center(state), world.R_ned_from_cam(state),
                                            intr, frame.image, None)
                    continue
                res.detections += 1
                prior_px = pixel
                slewing = settle.settling(frame.capture_t_s)
                world.gimbal.command(*settle.command(t, tracker.on_detection(t, pixel)))
                t0 = time.perf_counter()
                geo = geolocate(pixel, tel.pos_ned_m, tel.att_rad, tel.gimbal_rad, intr, mount)
                t0 = sw.add("localization", t0)
                ok = bool(geo.valid[0])
                est = geo.target_ned_m[0] if ok else None
                rejected = _crosswind(tel.course_rad, wind_to_rad, scn.mission.reject_crosswind_deg, wind.speed_mps)
                used = ok and not rejected and not slewing
                if res.first_sample_t_s is None and ok:
                    res.first_sample_t_s = t
                fil_est = {}
                for name, f in filters.items():
                    e = f.update(est[:2] if used else None, t_s=t)
                    fil_est[name] = None if e is None else np.asarray(e, float)
                chosen = fil_est.get(scn.mission.center_filter) if scn.mission.center_filter != "none" else None
                estimate_ned = (
                    np.array([chosen[0], chosen[1], 0.0]) if chosen is not None else (est if ok else estimate_ned)
                )
                n_used += used
                mission.on_estimate(t, est if ok else None, chosen, used, n_used=n_used)
                t0 = sw.add("filters", t0)
                row = {
                    "t_s": t,
                    "capture_t_s": frame.capture_t_s,
                    "telemetry_t_s": tel.t_s,
                    "pixel_x": pixel[0],
                    "pixel_y": pixel[1],
                    "north_m": tel.pos_ned_m[0],
                    "east_m": tel.pos_ned_m[1],
                    "altitude_m": -tel.pos_ned_m[2],
                    "roll_deg": math.degrees(tel.att_rad[0]),
                    "pitch_deg": math.degrees(tel.att_rad[1]),
                    "yaw_deg": math.degrees(tel.att_rad[2]),
                    "gimbal_az_deg": math.degrees(tel.gimbal_rad[0]),
                    "gimbal_el_deg": math.degrees(tel.gimbal_rad[1]),
                    "true_north_m": truth_ned[0],
                    "true_east_m": truth_ned[1],
                    "true_down_m": truth_ned[2],
                    "est_north_m": est[0] if ok else math.nan,
                    "est_east_m": est[1] if ok else math.nan,
                    "lambda_m": geo.lam_m[0],
                    "err_m": float(np.hypot(*(est[:2] - truth_ned[:2]))) if ok else math.nan,
                    "ray_status": int(geo.status[0]),
                    "used": used,
                    "crosswind_rejected": rejected,
                    "gimbal_settling": slewing,
                }
                errs = {"raw": row["err_m"]}
                for name, e in fil_est.items():
                    row[f"{name}_north_m"] = e[0] if e is not None else math.nan
                    row[f"{name}_east_m"] = e[1] if e is not None else math.nan
                    row[f"{name}_err_m"] = float(np.hypot(*(e - truth_ned[:2]))) if e is not None else math.nan
                    errs[name] = row[f"{name}_err_m"]
                res.samples.append(row)
                if recorder is not None:
                    if frame.image is not None:
                        recorder.log_camera(frame.capture_t_s, world.camera_center(state), world.R_ned_from_cam(state),
                                            intr, frame.image, pixel)
                    recorder.log_estimates(t, est if ok else None, row["lambda_m"], fil_est, errs)
                sw.add("logging", t0)
            # mission bookkeeping: orbit metrics, mode changes, termination
            if step % n_ap == 0:
                for ev in mission.poll_events():
                    res.events.append(ev)
                    if recorder is not None:
                        recorder.log_event(ev[0], ev[1])
                        c = mission.orbit_center_ne_m
                        if c is not None:
                            recorder.log_orbit(ev[0], c, scn.mission.orbit.radius_m, scn.mission.altitude_m)
                r_err = mission.orbit_radius_error(state)
                if r_err is not None:
                    res.orbit_radius_errors_m.append(r_err)
                if recorder is not None and step % (n_ap * 10) == 0 and mission.orbit_center_ne_m is not None:
                    recorder.log_orbit(t, mission.orbit_center_ne_m, scn.mission.orbit.radius_m, scn.mission.altitude_m)
                if mission.finished:
                    res.termination = mission.finished
                    break
            for ev in tracker.events:
                res.events.append((ev.t_s, f"gimbal tracker: {ev.from_state} -> {ev.to_state}"))
                if recorder is not None:
                    recorder.log_event(ev.t_s, f"gimbal tracker: {ev.from_state} -> {ev.to_state}")
            tracker.events.clear()
            if progress is not None and t - last_progress >= 1.0:
                progress(t, scn.duration_s)
                last_progress = t
            res.sim_time_s = t
    except BaseException as exc:
        res.termination = f"error: {type(exc).__name__}: {exc}"
        try:
            exc.uavloc_result = res  # the CLI writes what was produced before the failure
        except AttributeError:
            pass
        raise
    finally:
        res.wall_time_s = time.perf_counter() - wall0
        res.stage_s = dict(sw.totals)
        world.close()
    return res
