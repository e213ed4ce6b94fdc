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
6. ground station (:class:`sim.ground.station.GroundStation`): each queued
   frame whose latency has elapsed is segmented, drives the gimbal tracker,
   is localised with the newest telemetry (thesis eqs. 3.9-3.14), passes the
   crosswind and slew checks, and updates every filter; the orbit centre
   follows the chosen filter;
7. mission bookkeeping: mode and tracker events, orbit metrics, termination.

Logging to the rerun recording happens where each datum is produced.

Every random draw comes from Generators spawned from the scenario seed.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from localization.geometry import CameraIntrinsics, MountGeometry, project
from sim.config.errors import UavlocInputError
from sim.config.scenario import Scenario
from sim.ground.mission import Mission
from sim.ground.station import Frame, GroundStation, Stopwatch
from sim.sensors.telemetry import TelemetryModel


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


def _analytic_pixel(scn: Scenario, intr: CameraIntrinsics, proj, rng: np.random.Generator) -> Optional[np.ndarray]:
    """--no-render camera: the projected cloth centre plus pixel noise, if the whole cloth is in the image."""
    if not proj.in_image[0]:
        return None
    px = proj.pixel_xy[0]
    # Like the segmentation's border rejection: the whole cloth must be inside the image.
    half_px = intr.fx_px * scn.scene.target.size_m / (2.0 * max(float(proj.depth_m[0]), 1e-6)) + 1.0
    if not (half_px <= px[0] <= intr.width_px - 1 - half_px and half_px <= px[1] <= intr.height_px - 1 - half_px):
        return None
    return px + rng.normal(0.0, scn.camera.pixel_noise_px, 2)


def run_scenario(
    scn: Scenario,
    *,
    render: bool = True,
    recorder=None,
    progress: Callable[[float, float], None] | None = None,
    renderer=None,
) -> RunResult:
    """Fly ``scn`` closed loop; ``recorder`` (sim.output.recording.Recorder) is optional.

    ``progress(sim_time_s, duration_s)`` is called about once per simulated
    second. If a component raises, the exception carries everything produced
    so far as ``exc.uavloc_result`` (the CLI writes it out) and is re-raised.
    """
    from sim.world import (
        build_world,  # heavy imports (JSBSim, pyrender) only when flying
    )

    wall0 = time.perf_counter()
    rng_tel, rng_pix, rng_gimbal, rng_img, rng_fdm = (
        np.random.default_rng(s) for s in np.random.SeedSequence(scn.seed).spawn(5)
    )
    intr = intrinsics_of(scn)
    mount = MountGeometry(tuple(scn.camera.gimbal_offset_b_m), tuple(scn.camera.camera_offset_g_m))
    fdm_hz = scn.aircraft.fdm_rate_hz
    n_ap = _ratio(fdm_hz, scn.aircraft.autopilot_rate_hz, "aircraft.autopilot_rate_hz")
    n_tel = _ratio(fdm_hz, scn.telemetry.rate_hz, "telemetry.rate_hz")
    n_cam = _ratio(fdm_hz, scn.camera.rate_hz, "camera.rate_hz")
    dt = 1.0 / fdm_hz
    n_steps = int(round(scn.duration_s * fdm_hz))

    world = build_world(scn, seed=int(rng_fdm.integers(1, 2**31 - 1)), rng_gimbal=rng_gimbal, render=render,
                        intrinsics=intr, mount=mount, renderer=renderer, rng_image=rng_img)
    truth_ned = world.target_ned_m
    tel_model = TelemetryModel(scn.telemetry, rng_tel)
    mission = Mission(scn, truth_ned)
    sw = Stopwatch()
    station = GroundStation(scn, intr, mount, truth_ned, mission, lambda t, cmd: world.gimbal.command(*cmd), sw,
                            recorder)
    res = RunResult(scenario=scn, filter_names=list(station.filters))
    queue: deque[Frame] = deque()
    tel_history: deque = deque(maxlen=max(4, int(scn.telemetry.rate_hz * (scn.telemetry.latency_s + 2.0))))
    latest_tel = None
    last_progress = -1.0
    state = world.fdm.state
    controls = None
    station.start()
    radius_m, altitude_m = scn.mission.orbit.radius_m, scn.mission.altitude_m

    if recorder is not None:
        terrain = {}
        if not world.scene.terrain.is_flat:  # hills: log the mesh itself (flat ground: a quad)
            mesh = world.scene.terrain_mesh(with_skirt=False)
            terrain = {"terrain_vertices_ned_m": mesh.positions_ned_m, "terrain_faces": mesh.faces}
        recorder.log_static_scene(truth_ned, world.target_corners_ned_m, **terrain)
        c = mission.orbit_center_ne_m
        where = "" if c is None else f" around the initial guess ({c[0]:.1f}, {c[1]:.1f}) m"
        recorder.log_event(0.0, f"mission start: {mission.mode}{where}")
        if c is not None:
            recorder.log_orbit(0.0, c, radius_m, altitude_m)
    try:
        for step in range(n_steps):
            t0 = time.perf_counter()
            # 1. autopilot tick
            if step % n_ap == 0:
                controls = world.autopilot.compute(mission.guidance_command(state), state)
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
            # 5. camera: the true pose with the ACTUAL gimbal angles
            if step % n_cam == 0:
                res.frames += 1
                actual = world.gimbal.actual_rad
                pose = (world.camera_center(state), world.R_ned_from_cam(state))
                if render:
                    img = world.render(state.pos_ned_m, state.euler_rad, actual)
                    queue.append(Frame(t, img, None, *pose))
                else:
                    proj = project(truth_ned, state.pos_ned_m, state.euler_rad, actual, intr, mount)
                    queue.append(Frame(t, None, _analytic_pixel(scn, intr, proj, rng_pix), *pose))
                sw.add("render", t0)
            # 6. ground station, once a frame's latency has elapsed
            while queue and queue[0].capture_t_s + scn.telemetry.latency_s <= t + 1e-9:
                frame = queue.popleft()
                # The thesis pairs each image with the newest telemetry (its latency error);
                # with compensate_latency the record nearest the capture time is used.
                tel = latest_tel
                if scn.telemetry.compensate_latency and tel_history:
                    tel = min(tel_history, key=lambda r: abs(r.t_s - frame.capture_t_s))
                row = station.process(t, frame, tel)
                if row is not None:
                    res.samples.append(row)
            # 7. mission bookkeeping: mode changes, orbit metrics, termination
            if step % n_ap == 0:
                events = mission.poll_events() + [
                    (e.t_s, f"gimbal tracker: {e.from_state} -> {e.to_state}") for e in station.tracker.events
                ]
                station.tracker.events.clear()
                for ev in events:
                    res.events.append(ev)
                    if recorder is not None:
                        recorder.log_event(*ev)
                r_err = mission.orbit_radius_error(state)
                if r_err is not None:
                    res.orbit_radius_errors_m.append(r_err)
                c = mission.orbit_center_ne_m
                if recorder is not None and c is not None and (events or step % (n_ap * 10) == 0):
                    recorder.log_orbit(t, c, radius_m, altitude_m)  # logged only when it moved
                if mission.finished:
                    res.termination = mission.finished
                    break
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
        res.detections = station.detections
        res.first_sample_t_s = station.first_sample_t_s
        res.wall_time_s = time.perf_counter() - wall0
        res.stage_s = dict(sw.totals)
        world.close()
    return res
