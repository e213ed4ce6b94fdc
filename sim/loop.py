"""The closed loop. :func:`simulate` owns the simulation clock; it takes built components
(:func:`sim.world.build` makes them from a scenario) and builds nothing itself.

Order of one FDM tick (dt = 1 / aircraft.fdm_rate_hz, 100 Hz by default):

1. vehicle step (:mod:`sim.vehicle`): every ``autopilot_every`` steps (50 Hz)
   the autopilot asks the mission for guidance (search pattern or orbit ->
   course / altitude / airspeed) and sets elevons and throttle; then JSBSim
   advances -> the true aircraft state;
   The envelope monitor (:mod:`sim.vehicle.envelope`) checks the new state
   whenever the telemetry (10 Hz) or the camera ticks: ground or terrain contact, loss
   of control, an orbit that cannot be held, or leaving the scene end the run
   with their own termination reason, before any frame of such a state is taken;
   a telemetry model that needs every state (simulated IMU) gets it here;
2. gimbal servo step towards the current command (rate limit, lag, bias):
   advanced lazily, exactly as step by step, just before anything reads the
   actual angles or sends a new command;
3. telemetry (every ``telemetry_every`` steps, 10 Hz): what the ground station
   receives (GPS fix when due, prediction between fixes, baro, attitude,
   commanded gimbal angles) goes into the video link;
4. camera (every ``camera_every`` steps, 5 Hz): a frame of the true pose with
   the ACTUAL gimbal angles, rendered or analytic, is sent down the link;
5. ground station (:class:`sim.ground.station.GroundStation`): each frame whose
   latency has elapsed arrives with its paired telemetry; it is searched for
   the target, drives the gimbal tracker, is localised (its geolocator: thesis eqs.
   3.9-3.14), checked (crosswind, slew, ray) and given to every estimator; the orbit
   centre follows the chosen estimator. The harness (:class:`sim.harness.scoring.Scoring`)
   then scores the station's report against the truth: the samples.csv row and the
   recording's camera, raw point and estimates;
6. mission bookkeeping (with the autopilot tick): mode and tracker events,
   orbit metrics, termination.

Logging to the recorder happens where each datum is produced.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Optional

import numpy as np

from sim.vehicle.base import R_ned_from_body

if TYPE_CHECKING:
    from sim.world import Components


@dataclass(frozen=True)
class LoopConfig:
    """What the loop itself needs of the scenario (made by :func:`sim.world.build`)."""

    duration_s: float
    fdm_rate_hz: float
    orbit_radius_m: float  # the recording's orbit circle
    altitude_m: float
    home_lat_lon_alt: tuple[float, float, float]  # deg, deg, m: the recording's geodetic anchor


@dataclass
class RunResult:
    scenario: Any  # the sim.config.scenario.Scenario the run flew (for the outputs; the loop never reads it)
    samples: list[dict] = field(default_factory=list)  # Sample.as_row() per detection
    frames: int = 0
    detections: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    termination: str = "duration"
    orbit_radius_errors_m: list[float] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    stage_s: dict[str, float] = field(default_factory=dict)
    first_sample_t_s: Optional[float] = None
    estimator_names: list[str] = field(default_factory=list)
    faults: dict = field(default_factory=dict)  # FaultSet.summary(): counts per fault, dead-reckoning error
    analytic_dropped: dict = field(default_factory=dict)  # frames the analytic camera's honesty checks dropped
    registration: dict = field(default_factory=dict)  # the station's map registration counts ({}: off)
    camera: str = ""  # how the run saw: the camera's ``kind`` ("rendered", "analytic") or its class name
    truths: dict = field(default_factory=dict)  # the harness's truths by name ("true", "gps_survey": (3,) NED m or None)
    truth: str = "true"  # the one the samples are scored against (scenario scoring.truth)
    final_covariances: dict = field(default_factory=dict)  # name -> the covariance(t_end) (nested lists, m^2) or None


# Termination reasons that mean the flight, not the run, failed (the CLI exits 3 on them).
ENVELOPE_REASONS = ("ground_contact", "loss_of_control", "orbit_not_held", "left_scene")


def envelope_failure(termination: str) -> bool:
    """True when ``termination`` is one of the envelope monitor's reasons."""
    return termination.split(":", 1)[0] in ENVELOPE_REASONS


TRACK_FRAME_DT_S = 1.0  # a moving target's track, one point a second, for the recording's 3D view


def _start_recording(c: Components) -> None:
    """What the recording knows before the flight, in the order its default view needs: a moving target's
    whole track, the scene, the first orbit (these frame the 3D view), then the first event."""
    rec, mission, cfg = c.recorder, c.mission, c.loop
    motion = c.target_motion
    if rec.active and motion is not None and motion.moving:  # its truth drawn where it is, the view framing all of it
        n = int(cfg.duration_s // TRACK_FRAME_DT_S) + 1
        times = [k * TRACK_FRAME_DT_S for k in range(n)] + [cfg.duration_s]
        rec.log_target_motion([motion.position_ned_m(t) for t in times])
    if rec.active:  # the scene as rendered: terrain with its colours, objects, the cloth
        rec.log_scene(c.scene, c.target_ned_m, cfg.home_lat_lon_alt)
    centre = mission.orbit_center_ne_m
    if centre is not None:
        rec.log_orbit(0.0, centre, cfg.orbit_radius_m, cfg.altitude_m)
    where = "" if centre is None else f" around the initial guess ({centre[0]:.1f}, {centre[1]:.1f}) m"
    rec.log_event(0.0, f"mission start: {mission.mode}{where}")


def simulate(
    c: Components, *, progress: Callable[[float, float], None] | None = None, on_sample: Callable[[dict], None] | None = None
) -> RunResult:
    """Fly the components ``c`` (a :class:`sim.world.Components`) for the scenario's duration.

    ``progress(sim_time_s, duration_s)`` is called about once per simulated
    second; ``on_sample(row)`` with each samples.csv row as it is produced (the CLI streams them
    to disk). If a component raises, the exception carries everything produced
    so far as ``exc.uavloc_result`` (the CLI writes it out) and is re-raised.
    The components are closed at the end.
    """
    wall0 = time.perf_counter()
    cfg = c.loop
    vehicle, gimbal, camera, link, station, mission, rec, sw = (
        c.vehicle, c.gimbal, c.camera, c.link, c.station, c.mission, c.recorder, c.stopwatch)  # aligned by hand # fmt: skip
    n_ap, n_tel, n_cam = c.autopilot_every, c.telemetry_every, c.camera_every
    dt = vehicle.dt_s
    n_steps = int(round(cfg.duration_s * cfg.fdm_rate_hz))
    radius_m, altitude_m = cfg.orbit_radius_m, cfg.altitude_m
    res = RunResult(scenario=c.scenario, estimator_names=list(station.estimators), camera=str(camera.kind))
    res.truths, res.truth = dict(c.scoring.truths), str(c.scoring.truth)
    monitor, faults = c.monitor, c.faults
    tel_step = c.telemetry.step if c.telemetry.wants_every_state else None  # sensor-level telemetry
    in_flight = link.in_flight  # frames in flight are logged before the one being captured
    camera.start_run(rec.stores_image, in_flight.__len__)
    resolve = camera.resolve if camera.defers_readback else None
    last_progress = -1.0
    last_r_err: Optional[float] = None
    pending = 0  # gimbal servo steps not yet integrated

    def flush_gimbal() -> None:
        nonlocal pending
        if pending:
            gimbal.advance_steps(pending, dt)  # bit-identical to `pending` calls of step(dt)
            pending = 0

    station.start()
    _start_recording(c)
    # Hot-loop locals (the loop runs 100 times per simulated second; attribute lookups add up).
    perf = time.perf_counter
    vstep, guidance = vehicle.step, mission.guidance_command
    tel_sample, send, capture, arrivals = c.telemetry.sample, link.send, camera.capture, link.arrivals
    scoring = c.scoring
    target_motion = c.target_motion
    log_target = rec.log_target if rec.active and target_motion is not None and target_motion.moving else None
    totals = sw.totals
    fdm_s = totals.setdefault("fdm+autopilot", 0.0)  # summed here, stored at the end (same key order)
    n_ap10 = n_ap * 10
    try:
        for step in range(n_steps):
            t0 = perf()
            # 1. vehicle: autopilot tick (with mission guidance) when due, then JSBSim
            state = vstep(guidance)
            t = float(state.t_s)
            if tel_step is not None:
                tel_step(state)
            tel_due, cam_due = step % n_tel == 0, step % n_cam == 0
            if monitor is not None and (tel_due or cam_due):
                reason = monitor.check(t, state, last_r_err)
                if reason is not None:
                    res.termination = reason
                    res.events.append((t, f"run ended: {reason}"))
                    rec.log_event(t, f"run ended: {reason}", level="ERROR")
                    res.sim_time_s = t
                    break
            # 2. gimbal servo (integrated when next read or commanded)
            pending += 1
            t1 = perf()
            fdm_s += t1 - t0
            t0 = t1
            # 3. telemetry into the video link
            if tel_due:
                link.telemetry(tel_sample(state, gimbal.commanded_rad))
                t0 = sw.add("telemetry", t0)
                if rec.active:
                    flush_gimbal()
                    rec.log_uav(t, state.pos_ned_m, R_ned_from_body(state), state.airspeed_mps, state.altitude_m, state.wind_ned_mps)
                    rec.log_gimbal(t, gimbal.commanded_rad, gimbal.actual_rad)
                    t0 = sw.add("logging", t0)
            # 4. camera: the true pose with the ACTUAL gimbal angles
            if cam_due:
                flush_gimbal()
                res.frames += 1
                send(capture(t, state, gimbal.actual_rad))
                t0 = sw.add("render", t0)
                if log_target is not None:  # a moving target's truth, where it is now
                    log_target(t, target_motion.position_ned_m(t))
                    t0 = sw.add("logging", t0)
            # 5. ground station, for each frame whose latency has elapsed
            if in_flight:  # no arrivals while no frame is on its way
                for frame, tel in arrivals(t):
                    if resolve is not None:  # the rendered image, finished while the loop flew on
                        tr = time.perf_counter()
                        frame = resolve(frame)
                        sw.add("render", tr)
                    flush_gimbal()  # the station may command the gimbal
                    sample = scoring.frame(frame, station.process(t, frame, tel))  # the harness scores it
                    if sample is not None:
                        res.samples.append(row := sample.as_row())
                        if on_sample is not None:
                            on_sample(row)
            # 6. mission bookkeeping: mode changes, orbit metrics, termination
            if step % n_ap == 0:
                events = list(mission.poll_events())  # a list of our own: extended below
                events += station.drain_events()
                if faults is not None:
                    events += faults.drain_events()
                events += camera.drain_events()
                for ev in events:
                    res.events.append(ev)
                    rec.log_event(*ev)
                r_err = last_r_err = mission.orbit_radius_error(state)
                if r_err is not None:
                    res.orbit_radius_errors_m.append(r_err)
                if rec.active and (events or step % n_ap10 == 0):  # (a NullRecorder logs no circle)
                    centre = mission.orbit_center_ne_m
                    if centre is not None:
                        tl = perf()
                        rec.log_orbit(t, centre, radius_m, altitude_m)  # the recorder drops unchanged circles
                        sw.add("logging", tl)
                if mission.finished:
                    res.termination = mission.finished
                    break
            if progress is not None and t - last_progress >= 1.0:
                progress(t, cfg.duration_s)
                last_progress = t
            res.sim_time_s = t
    except BaseException as exc:
        if isinstance(exc, KeyboardInterrupt):  # Ctrl-C, or SIGTERM raised as KeyboardInterrupt("SIGTERM")
            res.termination = f"interrupted: {str(exc) or 'SIGINT'}"  # (the exception itself is always truthy)
        else:
            res.termination = f"error: {type(exc).__name__}: {exc}"
        try:
            setattr(exc, "uavloc_result", res)  # the CLI writes what was produced before the failure
        except AttributeError:
            pass
        raise
    finally:
        totals["fdm+autopilot"] = fdm_s
        res.detections = station.detections
        res.first_sample_t_s = station.first_sample_t_s
        res.wall_time_s = time.perf_counter() - wall0
        res.stage_s = dict(sw.totals)
        res.faults = faults.summary() if faults is not None else {}
        res.analytic_dropped = dict(camera.dropped)
        res.registration = station.registration_summary()
        res.final_covariances = final_covariances(station.estimators, res.sim_time_s)
        if res.analytic_dropped.get("occluded"):
            res.faults.setdefault("counts", {})["frames_occluded"] = res.analytic_dropped["occluded"]
        c.close()
    return res


def final_covariances(estimators, t_s: float) -> dict:
    """name -> each estimator's ``covariance(t_s)`` as nested lists (m^2), or None: without a
    ``covariance``, without a covariance yet, or one that raises or is no finite square array (a
    plug-in's own bug; metrics.json's ``r95_m`` is then null, the run goes on)."""
    out: dict = {}
    for name, est in estimators.items():
        cov = getattr(est, "covariance", None)
        P = None
        if callable(cov):
            try:
                P = cov(t_s)
            except Exception:  # noqa: BLE001 (a plug-in's covariance must not lose the run's results)
                P = None
        try:
            a = None if P is None else np.asarray(P, float)
        except (TypeError, ValueError):
            a = None
        ok = a is not None and a.ndim == 2 and a.shape[0] == a.shape[1] >= 2 and bool(np.all(np.isfinite(a)))
        out[name] = a.tolist() if ok and a is not None else None
    return out


def run_scenario(scn, *, render: bool = True, recorder=None, progress=None, renderer=None, on_sample=None) -> RunResult:
    """Build the components of ``scn`` (:func:`sim.world.build`) and :func:`simulate` them."""
    from sim.world import build

    wall0 = time.perf_counter()
    res = simulate(build(scn, render=render, recorder=recorder, renderer=renderer), progress=progress, on_sample=on_sample)
    res.wall_time_s = time.perf_counter() - wall0  # start-up (JSBSim load, trim, renderer) included, as before
    return res
