"""The one config boundary: :func:`build` turns a validated scenario into components.

The components never import the scenario schema (tests/test_layout.py), are never handed a schema
object (tests/test_config_boundary.py): each reads a small frozen config defined in its own module
(``GimbalConfig``, ``EnvelopeLimits``, ``TargetMotionConfig``, ``TelemetryConfig``,
``ProcessTelemetryConfig``, ``SensorTelemetryConfig``, ``FaultsConfig``, ``VideoLinkConfig``,
``ClockConfig``, ``CalibrationErrorConfig``, ``DistortionConfig``, ``ImageEffectsConfig``,
``ColourDetectorConfig``, ``WindConfig``, ...), which :func:`frozen_config` makes here from its
section, field by field.

Each scenario section becomes its runtime object here and nowhere else:

| section (keys) | component | where its error sources are drawn |
|---|---|---|
| ``home``, ``initial``, ``aircraft`` | :class:`sim.vehicle.base.XmlAutopilotedAircraft` (JSBSim with the autopilot and guidance in its XML; ``aircraft.autopilot: python``: :class:`sim.vehicle.base.AutopilotedAircraft`, the Python reference) | |
| ``wind`` (``steady``, ``turbulence``, ``gusts``) | configured by ``sim/vehicle/wind.py`` (:func:`wind_config_of`), applied by ``sim/vehicle/fdm.py`` | turbulence: JSBSim's Dryden model, seeded from the FDM stream |
| ``gimbal`` (``bias_sigma_deg``, ``mount_misalignment_deg``) | :class:`sim.sensors.gimbal.Gimbal` | servo bias: ``sim.sensors.gimbal.draw_bias_deg``; mount: ``sim/sensors/camera_errors.py`` |
| ``camera`` (``pixel_noise_px``, ``effects``, ``calibration_error``, ``distortion``) | ``RenderedCamera`` / ``AnalyticCamera`` (``sim/sensors/``) | pixel noise: ``analytic_camera.py``; image noise: ``camera.py``; lens and calibration: ``camera_errors.py`` |
| ``telemetry`` (``gps``, ``baro_altitude_m``, ``attitude``, ``heading_source``, ``airspeed_mps``, ``model``, ``process``, ``sensors``) | ``TelemetryModel`` (``telemetry.py``, Table 4.1), ``ProcessTelemetry`` / ``SensorTelemetry`` (``sensor_telemetry.py``, ``sensor_suite.py``, ``attitude_estimator.py``, ``error_processes.py``) | there |
| ``telemetry`` (``latency_s``, ``compensate_latency``, ``clock``) | :class:`sim.sensors.video_link.VideoLink` | latency, pairing, clock offset and jitter |
| ``faults`` | wrappers from ``sim/sensors/faults.py`` around the detector, link, telemetry and gimbal command | there |
| ``scene`` | :class:`sim.scene.Scene` (terrain, target, objects), ``sim/scene/motion.py`` (a moving target) | the random walk: ``motion.py`` |
| ``detector``, ``tracker``, ``estimators``, ``mission``, ``localization`` | :class:`sim.ground.station.GroundStation` with its detector, estimators, map and :class:`sim.ground.mission.Mission` | the map's height error: ``ground_map_of`` |
| ``localization.registration`` | :class:`sim.ground.registrar.MapRegistrar` with the operator's orthophoto (``ortho_map_of``) | the georeferencing error: ``sim.scene.map.draw_georef_error`` |
| ``envelope`` | :class:`sim.vehicle.envelope.EnvelopeMonitor` | |
| ``scoring`` | :class:`sim.harness.scoring.Scoring` (the harness: the truth scored against; :func:`scoring_of`) | the GPS survey: ``sim.harness.scoring.gps_survey_ne_m`` |
| ``logging`` | the recorder (passed in) | |

Every random draw comes from Generators spawned here from the scenario seed,
one per component, in a fixed order (see :func:`build`: telemetry, pixels,
gimbal, image, FDM, air data, map, sensors, faults, clock, target motion, GPS survey, the orthophoto's
georeferencing error), so
that the same seed gives the same numbers. New streams are added at the end
(``SeedSequence(seed).spawn(n)[:k]`` equals ``spawn(k)``), so older results
stay identical.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from localization.geometry import CameraIntrinsics, MountGeometry
from sim import roles
from sim.config.errors import UavlocInputError
from sim.config.scenario import Scenario, resolved_estimator_params
from sim.ground.station import Stopwatch
from sim.loop import LoopConfig
from sim.output.base import NullRecorder


@dataclass(frozen=True)
class Components:
    """Everything :func:`sim.loop.simulate` needs, each typed by its role (:mod:`sim.roles`); built by
    :func:`build` (or by hand, in tests)."""

    scenario: Scenario  # what the run flew (the outputs read it; the loop reads ``loop``)
    loop: LoopConfig
    vehicle: roles.Vehicle
    gimbal: roles.Gimbal
    camera: roles.Camera
    telemetry: roles.TelemetrySource
    link: roles.VideoLink
    station: roles.Station
    mission: roles.Mission
    recorder: roles.Recorder
    scene: Any  # sim.scene.Scene: the world as built (the truth)
    stopwatch: Stopwatch
    telemetry_every: int  # FDM steps per telemetry record
    camera_every: int  # FDM steps per camera frame
    autopilot_every: int  # FDM steps per autopilot tick
    scoring: roles.Scorer
    monitor: Optional[roles.Monitor] = None  # None: envelope.enabled false
    faults: Optional[roles.Faults] = None  # None: no faults switched on
    target_motion: Any = None  # sim.scene.motion.TargetMotion: the target's truth at time t

    @property
    def target_ned_m(self) -> np.ndarray:
        return np.asarray(self.scene.target.center_ned_m, float)

    def close(self) -> None:
        self.camera.close()
        self.vehicle.close()


def steps_per(fast_hz: float, slow_hz: float, what: str) -> int:
    """How many FDM steps one tick of a slower part takes; it must divide the FDM rate."""
    from sim.config.limits import divides, divisors_hint

    if not divides(fast_hz, slow_hz):  # the schema checks this first (Scenario._rates_divide_fdm)
        raise UavlocInputError(
            f"{what} ({slow_hz} Hz) must divide aircraft.fdm_rate_hz ({fast_hz} Hz); choose e.g. {divisors_hint(fast_hz, slow_hz)}"
        )
    return int(round(fast_hz / slow_hz))


def intrinsics_of(scn: Scenario) -> CameraIntrinsics:
    """The camera section as intrinsics (principal point at the image centre unless given)."""
    c = scn.camera
    return CameraIntrinsics(
        width_px=c.width_px,
        height_px=c.height_px,
        fx_px=c.fx_px,
        fy_px=c.fy_px,
        ox_px=c.width_px / 2.0 if c.ox_px is None else c.ox_px,
        oy_px=c.height_px / 2.0 if c.oy_px is None else c.oy_px,
    )


def mount_of(scn: Scenario) -> MountGeometry:
    g, c = (tuple(float(v) for v in xyz) for xyz in (scn.camera.gimbal_offset_b_m, scn.camera.camera_offset_g_m))
    return MountGeometry((g[0], g[1], g[2]), (c[0], c[1], c[2]))


def build_estimators(scn: Scenario) -> dict:
    """name -> estimator, for every ``estimators`` entry (params resolved, e.g. window: orbit)."""
    from localization.estimators.base import make_estimator

    return {e.name: make_estimator(e.kind, resolved_estimator_params(e, scn.orbit_period_s)) for e in scn.estimators}


def build_scene(scn: Scenario):
    from sim.scene import load_scene

    t = scn.scene.target.overrides()  # the keys the scenario gives; the rest stay the scene file's
    return load_scene(scn.scene.file, overrides={"target": t} if t else None)


def operator_of(scn: Scenario, truth_ned_m=None, ground_map=None, ortho_map=None):
    """The scenario's ``operator:`` section as the flight system receives it (:class:`OperatorKnowledge`).

    ``operator.target_guess_ne_m``, or else (scenarios written before it) the true target
    ``truth_ned_m`` plus ``mission.orbit.initial_guess_error_m``: the one place that offset is
    converted into a position. ``ground_map``: the map the operator carries (``ground_map_of``)."""
    from sim.ground.operator import OperatorKnowledge

    op = scn.operator
    guess = None
    if op.target_guess_ne_m is not None:
        guess = np.asarray(op.target_guess_ne_m, float)
    elif truth_ned_m is not None:
        guess = np.asarray(truth_ned_m[:2], float) + np.asarray(scn.mission.orbit.initial_guess_error_m)
    rest = {"target_guess_ne_m": guess, "ground_map": ground_map, "ortho_map": ortho_map}
    f = op.wind_forecast
    return OperatorKnowledge(**rest) if f is None else OperatorKnowledge.with_forecast(f.speed_mps, f.from_deg, **rest)


def mission_config_of(scn: Scenario):
    """The ``mission`` section as the :class:`sim.ground.config.MissionConfig` the mission flies."""
    from sim.ground.config import MissionConfig

    return frozen_config(MissionConfig, scn.mission)


def detector_config_of(scn: Scenario):
    """The ``detector`` section as the :class:`sim.ground.detector.ColourDetectorConfig` of the rendered
    run's detector; its ``detection`` thresholds are also the analytic camera's detector limits."""
    from sim.ground.detector import ColourDetectorConfig

    return frozen_config(ColourDetectorConfig, scn.detector)


def station_config_of(scn: Scenario):
    """What the ground station is configured with (:class:`sim.ground.config.StationConfig`): the
    ``tracker``, ``localization`` and ``mission`` options, the servo specification it predicts settling
    from (``gimbal``) and what its telemetry is made of (``telemetry``)."""
    from sim.ground.config import StationConfig, TrackerConfig

    loc, m = scn.localization, scn.mission
    return StationConfig(
        center_estimator=m.center_estimator, reject_crosswind_deg=m.reject_crosswind_deg,
        tracker=frozen_config(TrackerConfig, scn.tracker), servo_rate_limit_dps=scn.gimbal.rate_limit_dps,
        servo_time_constant_s=scn.gimbal.time_constant_s,
        heading_from_gps_course=scn.telemetry.flown_heading_source == "gps_course",
        gps_predicts_between_fixes=scn.telemetry.flown_gps_predict, yaw_from_bank=loc.yaw_from_bank,
        arc_prediction=loc.arc_prediction, orbit_weighting=loc.orbit_weighting,
    )  # aligned by hand # fmt: skip


def _process_sigmas(ep, duration_s: float) -> tuple[float, float]:
    """(per-run sigma, white sigma) of an error process over a flight of ``duration_s``: its bias,
    Gauss-Markov (stationary sigma: its time constant is long against a flight, or the estimate
    sees its newest value) and random walk (its spread at the end) as one constant."""
    const = math.sqrt(ep.bias_sigma**2 + ep.gauss_markov.sigma**2 + ep.random_walk_sigma_per_sqrt_s**2 * duration_s)
    return const, float(ep.white_sigma)


def error_model_of(scn: Scenario):
    """The error model ``scn`` declares (:class:`localization.consider.ErrorModel`), for the estimators'
    consider covariances: the 1-sigma values of its documented model, never a run's draw.

    - ``telemetry.model: table_4_1``: Table 4.1's keys (``gps.horizontal_m``, ``baro_altitude_m``,
      ``attitude.static_deg`` / ``dynamic_deg``: noise and per-run bias sigmas; the attitude's for
      roll, pitch and heading). With the GPS course as heading the course stands where the thesis's
      psi stood, so Table 4.1's psi sigmas stay declared for it (the thesis read its 5 deg as the
      uncertainty of the heading it used), and the crab comes on top.
    - ``process``: each process's bias, Gauss-Markov and random walk (over ``duration_s``) as a
      per-run constant, its white sigma as white.
    - ``sensors``: the GPS's and the baro's processes so; the attitude the onboard estimator makes
      of its sensors, to first order: roll and pitch off by the accelerometer's constant errors over
      g (bias and Gauss-Markov), roll also by the pitot's constant error through the centripetal
      compensation in the orbit's bank (``dVa / Va tan(bank)``, ``dVa / Va = dq / (2 q)``); a GPS-course
      heading white by the velocity noise over the airspeed (its constant errors: the crab).
    - ``gimbal.bias_sigma_deg`` for both servos, ``camera.pixel_noise_px`` for the pixel.
    - the crab when the heading is the GPS course (also the sensors' estimator heading without a
      magnetometer, which the GPS course corrects): the station's wind estimate per frame, or the
      operator's ``wind_forecast`` for the frames no estimate corrected.
    Not declared (no sigma in the schema): the camera's calibration and distortion, the mount
    misalignment, the latency and clock, the map's height errors."""
    from localization.consider import ErrorModel
    from localization.wind import wind_from_meteo

    t = scn.telemetry
    rad = math.pi / 180.0
    dur = float(scn.duration_s)
    heading = t.flown_heading_source
    if t.model == "sensors":
        sen = t.sensors.sensors
        gps_c, gps_w = _process_sigmas(sen.gps.horizontal_error_m, dur)
        alt_c, alt_w = _process_sigmas(sen.baro.error_m, dur)
        acc = sen.accel.error_mps2
        tilt = math.hypot(acc.bias_sigma, acc.gauss_markov.sigma) / 9.80665
        va = scn.mission.airspeed_mps
        q_pa = 0.5 * sen.pitot.air_density_kgpm3 * va * va
        dva = math.hypot(sen.pitot.error_pa.bias_sigma, sen.pitot.error_pa.gauss_markov.sigma) / (2.0 * q_pa)
        tan_bank = va * va / (9.80665 * scn.mission.orbit.radius_m)
        course = t.sensors.heading == "gps_course" or (t.sensors.heading == "estimator" and not sen.magnetometer.enabled)
        heading = "gps_course" if course else heading
        head_w = sen.gps.velocity_error_mps.white_sigma / va if course else 0.0
        att_b: tuple[float, float, float] = (math.hypot(tilt, dva * tan_bank), tilt, 0.0)
        att_w: tuple[float, float, float] = (0.0, 0.0, head_w)
        att_bd = att_wd = None
        gps_b, gps_wh = (gps_c, gps_c), (gps_w, gps_w)
    else:
        from sim.config.error_spec import ProcessTelemetrySpec

        # table_4_1 flies its Table 4.1 keys (a process section there is not read); process its section or them
        p = ProcessTelemetrySpec.from_table_4_1(t) if t.model == "table_4_1" else process_telemetry_config_spec(t)
        n_c, n_w = _process_sigmas(p.gps.north_error_m, dur)
        e_c, e_w = _process_sigmas(p.gps.east_error_m, dur)
        alt_c, alt_w = _process_sigmas(p.baro_altitude_error_m, dur)
        gps_b, gps_wh = (n_c, e_c), (n_w, e_w)

        def axes(a):
            r, pi, h = (_process_sigmas(x, dur) for x in (a.roll_error_deg, a.pitch_error_deg, a.heading_error_deg))
            return (r[0] * rad, pi[0] * rad, h[0] * rad), (r[1] * rad, pi[1] * rad, h[1] * rad)

        att_b, att_w = axes(p.attitude.static)
        att_bd, att_wd = axes(p.attitude.dynamic) if p.attitude.dynamic is not None else (None, None)
        heading = p.heading_source
    if heading == "true":  # the true heading: no heading error at all
        att_b, att_w = (att_b[0], att_b[1], 0.0), (att_w[0], att_w[1], 0.0)
        att_bd = None if att_bd is None else (att_bd[0], att_bd[1], 0.0)
        att_wd = None if att_wd is None else (att_wd[0], att_wd[1], 0.0)
    f = scn.operator.wind_forecast
    forecast = None if f is None else tuple(float(x) for x in wind_from_meteo(f.speed_mps, f.from_deg))
    g = scn.gimbal.bias_sigma_deg * rad
    return ErrorModel(
        gps_bias_ne_m=gps_b, altitude_bias_m=alt_c, attitude_bias_rad=att_b, attitude_bias_dynamic_rad=att_bd,
        gimbal_bias_rad=(g, g), gps_white_ne_m=gps_wh, altitude_white_m=alt_w, attitude_white_rad=att_w,
        attitude_white_dynamic_rad=att_wd, pixel_white_px=float(scn.camera.pixel_noise_px),
        heading_from_course=heading == "gps_course", wind_forecast_ne_mps=forecast,  # type: ignore[arg-type]
        airspeed_mps=float(scn.mission.airspeed_mps), crab_model_fraction=CRAB_MODEL_FRACTION,
    )  # aligned by hand # fmt: skip


# The wind triangle's error as a model of the nose's heading (localization.consider.ErrorModel.crab_model_fraction):
# after the crab and the yaw of the nose off the air velocity in a bank, the GPS-course heading still misses the
# Zagi's nose by its sideslip, a first harmonic of the course of 0.56 deg in thesis_orbit's 2.24 m/s wind and
# 1.15 deg in crosswind's 5 m/s (the same in every seed: 5.7 % and 5.2 % of the wind speed as an error of the
# wind; measured on the tuning seeds 3 and 7 with every telemetry error off), declared as 6 % per axis.
CRAB_MODEL_FRACTION = 0.06


def process_telemetry_config_spec(tel):
    """The ``telemetry.process`` section, or (null) the Table 4.1 keys as one (the schema object)."""
    from sim.config.error_spec import ProcessTelemetrySpec

    return tel.process or ProcessTelemetrySpec.from_table_4_1(tel)


def geolocator_of(scn: Scenario, intrinsics: CameraIntrinsics, mount: MountGeometry, operator) -> roles.Geolocator:
    """The geolocator of ``localization``: a plug-in (``localization.geolocator``: package.module:Class, built as
    ``Class(intrinsics, mount, operator, **geolocator_params)``), else the built-in one of ``localization.ground``:
    flat (the thesis), or the operator's height map. A plug-in that cannot be imported or built, or lacks the
    role's members (:class:`sim.roles.Geolocator`), is a ValueError naming it."""
    from sim.ground.geolocator import FlatGeolocator, TerrainGeolocator

    loc = scn.localization
    if loc.geolocator is not None:
        import importlib

        mod_name, _, attr = loc.geolocator.partition(":")
        try:
            cls = getattr(importlib.import_module(mod_name), attr)
        except ImportError as exc:
            raise ValueError(f"cannot import module {mod_name!r} ({exc}); is its folder on PYTHONPATH?") from None
        except AttributeError:
            raise ValueError(f"module {mod_name!r} has no {attr!r}") from None
        try:
            geo = cls(intrinsics, mount, operator, **loc.geolocator_params)
        except Exception as exc:  # noqa: BLE001 (a plug-in's constructor: the user's input, named)
            raise ValueError(
                f"{loc.geolocator}(intrinsics, mount, operator, **geolocator_params) raised {type(exc).__name__}: {exc}"
            ) from None
        lacks = [m for m in ("locate", "on_ground", "reports_down") if not hasattr(geo, m)]
        if lacks:
            raise ValueError(f"{loc.geolocator} lacks {', '.join(lacks)} (the geolocator role: docs/geolocators.md)")
        return geo
    if loc.ground == "terrain":
        if operator.ground_map is None:
            raise ValueError("localization.ground: terrain needs the operator's height map (ground_map)")
        return TerrainGeolocator(intrinsics, mount, operator.ground_map)
    return FlatGeolocator(intrinsics, mount)


def preflight(scn: Scenario, scene=None, source: str = "the scenario", motion=None) -> None:
    """The input checks that need the scene, made before anything is built or written (UavlocInputError
    naming ``source``, the key and the fix): the aircraft starts over the scene, a stationary target
    lies on it, a moving target's path stays on it for the whole run, no estimator's name overwrites
    samples.csv's own columns. (A flight that leaves the scene
    later is the envelope monitor's ``left_scene``, a result; a start outside it is an input error.)"""
    from sim.scene.motion import TargetMotion, TargetMotionConfig

    from localization.estimators.base import make_estimator
    from sim.harness.sample import estimator_name_problem

    for k, e in enumerate(scn.estimators):
        why = estimator_name_problem(e.name)
        if why is not None:
            raise UavlocInputError(f"{source}: estimators[{k}].name: {why}")
        try:  # a plug-in whose constructor fails is the user's input: said now, not after files exist
            make_estimator(e.kind, resolved_estimator_params(e, scn.orbit_period_s))
        except ValueError as exc:
            raise UavlocInputError(f"{source}: estimators[{k}] ({e.name}): {exc}") from None
    scene = build_scene(scn) if scene is None else scene
    if scn.localization.registration.enabled and scene.config.landscape is None:
        raise UavlocInputError(
            f"{source}: localization.registration: the scene {scn.scene.file} has no landscape, so no map worth "
            "registering to; fly a scene with one (farmland, hilly) or set localization.registration.enabled: false"
        )
    if scn.localization.geolocator is not None:  # a plug-in that cannot be built: said before any file exists
        try:
            grid = None
            if scn.localization.ground == "terrain":  # the map as the run draws it (its own stream, 6)
                grid = ground_map_of(scn, scene, np.random.default_rng(np.random.SeedSequence(scn.seed).spawn(N_STREAMS)[6]))
            geolocator_of(scn, intrinsics_of(scn), mount_of(scn), operator_of(scn, scene.target.center_ned_m, grid))
        except ValueError as exc:
            raise UavlocInputError(f"{source}: localization.geolocator: {exc}") from None
    n0, n1, e0, e1 = scene.terrain.bounds_ne_m
    where = f"the scene {scn.scene.file} spans {n0:.0f}..{n1:.0f} m north, {e0:.0f}..{e1:.0f} m east"
    i = scn.initial
    if not (n0 <= i.north_m <= n1 and e0 <= i.east_m <= e1):
        raise UavlocInputError(
            f"{source}: initial.north_m, initial.east_m: the aircraft starts at ({i.north_m:g}, "
            f"{i.east_m:g}) m, outside the scene ({where}); start it over the scene"
        )
    tn, te = (float(v) for v in np.asarray(scene.target.center_ned_m, float)[:2])
    if not (n0 <= tn <= n1 and e0 <= te <= e1):
        raise UavlocInputError(
            f"{source}: scene.target: the target at ({tn:g}, {te:g}) m is outside the scene ({where}); put it on the scene"
        )
    if motion is None:  # the run's path (a random walk's draws: a Generator of the run's own target stream)
        rng = np.random.default_rng(np.random.SeedSequence(scn.seed).spawn(N_STREAMS)[10])
        motion = TargetMotion(scene, frozen_config(TargetMotionConfig, scn.scene.target.motion), rng)
    left = motion.check_inside(scene.terrain.bounds_ne_m, scn.duration_s)
    if left is not None:
        raise UavlocInputError(
            f"{source}: scene.target.motion: {left}; start it elsewhere, slow it down, shorten duration_s or give waypoints that turn back"
        )


def target_size_of(scn: Scenario, scene=None) -> float:
    """The cloth's side for the analytic camera: the scenario's ``scene.target.size_m``, else the
    scene file's (its longer side)."""
    if scn.scene.target.size_m is not None:
        return float(scn.scene.target.size_m)
    scene = build_scene(scn) if scene is None else scene
    return float(max(scene.target.size_m))


N_STREAMS = 13  # Generators spawned from the scenario seed (see build)


def scoring_of(scn: Scenario, telemetry, truth_ned, recorder, intrinsics, estimators, stopwatch, moving, rng: np.random.Generator):
    """The harness's :class:`sim.harness.scoring.Scoring` of the ``scoring`` section: both truths of a
    stationary target (the true position; its GPS survey by a receiver of the flown ``telemetry``
    model, drawn from ``rng``, the survey's own stream), scored against ``scoring.truth``'s."""
    from sim.harness.scoring import Scoring, ScoringConfig, can_survey, gps_survey_ne_m

    cfg = frozen_config(ScoringConfig, scn.scoring)
    true = np.asarray(truth_ned, float)
    truths: dict = {"true": true, "gps_survey": None}
    if moving is None and can_survey(telemetry):
        offset = gps_survey_ne_m(telemetry, rng, cfg.survey_s, cfg.survey_lead_s)
        truths["gps_survey"] = true + np.array([offset[0], offset[1], 0.0])
    scored = truths[cfg.truth]
    if scored is None:
        raise UavlocInputError(
            "scoring.truth: gps_survey needs a stationary target and a telemetry model that can say its GPS error "
            "before the flight (table_4_1, process, sensors); use scoring.truth: true"
        )
    return Scoring(scored, recorder, intrinsics, estimators, stopwatch, motion=moving, truths=truths, truth=cfg.truth)


def check_render(scn: Scenario, render: bool, source: str = "the scenario") -> None:
    """UavlocInputError when ``scn`` needs images and ``render`` is off (the analytic camera has none)."""
    if scn.localization.registration.enabled and not render:
        raise UavlocInputError(
            f"{source}: localization.registration needs rendered frames to register; the analytic camera "
            "(--no-render) has no images: fly it rendered, or set localization.registration.enabled: false"
        )


def ortho_map_of(geomap) -> "Any":
    """The operator's :class:`localization.registration.OrthoMap` of a :class:`sim.scene.map.GeoMap`: its
    image, GSD, CLAIMED origin and rotation, and DEM (never its ``truth``)."""
    from localization.registration import OrthoMap

    return OrthoMap(geomap.image_rgb, geomap.gsd_m, geomap.origin_ne_m, geomap.dem, geomap.rotation_rad)


def registrar_of(scn: Scenario, scene, rng: np.random.Generator, intrinsics: CameraIntrinsics, mount: MountGeometry):
    """(the operator's orthophoto, the :class:`sim.ground.registrar.MapRegistrar`) of
    ``localization.registration`` (both None when it is off): the scene's map with its georeferencing
    error drawn from ``rng``."""
    from sim.ground.registrar import MapRegistrar, RegistrarConfig

    r = scn.localization.registration
    if not r.enabled:
        return None, None
    ortho = ortho_map_of(scene.map(rng))
    return ortho, MapRegistrar(frozen_config(RegistrarConfig, r), ortho, intrinsics, mount)


def ground_map_of(scn: Scenario, scene, rng: np.random.Generator):
    """The height map the ground station knows: ``scene``'s terrain grid as a
    :class:`localization.terrain.HeightGrid`, resampled to ``localization.map.cell_m`` (null: as
    is) and given the map's height errors (bias + correlated noise drawn from ``rng``)."""
    from localization.terrain import HeightGrid

    m = scn.localization.map
    t = scene.terrain
    grid = HeightGrid(t.north_m, t.east_m, t.heights_m)
    if m.cell_m is not None:
        grid = grid.resampled(m.cell_m)
    if m.height_sigma_m > 0 or m.height_bias_m != 0:
        grid = grid.with_height_error(rng, m.height_sigma_m, m.height_correlation_m, m.height_bias_m)
    return grid


def analytic_camera_of(scn: Scenario, scene, rng: np.random.Generator, *, motion=None, camera_errors=None):
    """The analytic camera (:class:`sim.sensors.analytic_camera.AnalyticCamera`) of ``scn`` over ``scene``:
    the one place it is made, for a ``--no-render`` run (:func:`build`) and for the probe that checks it
    against the rendered camera (``sim/experiments/camera_honesty.py``).

    Its target, size and corners, the detector limits, the scene's ray casts, the mount misalignment and
    the lens are the scenario's; ``motion``: the run's :class:`sim.scene.motion.TargetMotion` (a
    stationary one, or None, leaves the cloth where the scene put it); ``rng``: its pixel noise (child 1
    of the seed in a run); ``camera_errors``: :func:`_camera_errors` of ``scn`` when already made."""
    from sim.scene.raycast import raycaster_for
    from sim.sensors.analytic_camera import AnalyticCamera

    cam_err = _camera_errors(scn, intrinsics_of(scn)) if camera_errors is None else camera_errors
    return AnalyticCamera(
        np.asarray(scene.target.center_ned_m, float),
        target_size_of(scn, scene),
        intrinsics_of(scn),
        mount_of(scn),
        scn.camera.pixel_noise_px,
        rng,
        corners_ned_m=scene.target.corners_ned_m,
        detector_config=detector_config_of(scn).detection,
        raycaster=raycaster_for(scene),
        misalignment_rad=cam_err["misalignment_rad"],
        distorter=cam_err["distorter"],
        motion=motion if motion is not None and motion.moving else None,
    )


def build(scn: Scenario, *, render: bool, recorder=None, renderer=None) -> Components:
    """All components of ``scn``. ``render``: the pyrender camera (else the analytic one);
    ``renderer``: an already started CameraRenderer to reuse (not closed with the run);
    ``recorder``: a Recorder, or None for the NullRecorder."""
    from sim.ground.detector import ColourDetector, PassThroughDetector
    from sim.ground.mission import Mission
    from sim.ground.station import GroundStation
    from sim.sensors.video_link import VideoLink
    from sim.vehicle.base import AutopilotedAircraft

    # children 0-4 as always (spawn(N)[:5] == spawn(5), so old results stay); 5: air data (pitot, GPS
    # velocity); 6: the ground station's map errors; 7: sensor-level telemetry; 8: faults; 9: the
    # camera/telemetry clock jitter; 10: the target's random walk (scene.target.motion kind random_walk);
    # 11: the harness's GPS survey of the target (scoring.truth: gps_survey; drawn whatever the truth);
    # 12: the orthophoto's georeferencing error (localization.registration).
    streams = (np.random.default_rng(s) for s in np.random.SeedSequence(scn.seed).spawn(N_STREAMS))
    (
        rng_tel,
        rng_pix,
        rng_gimbal,
        rng_img,
        rng_fdm,
        rng_air,
        rng_map,
        rng_sens,
        rng_faults,
        rng_clock,
        rng_target,
        rng_survey,
        rng_ortho,
    ) = streams
    fdm_hz = scn.aircraft.fdm_rate_hz
    n_ap = steps_per(fdm_hz, scn.aircraft.autopilot_rate_hz, "aircraft.autopilot_rate_hz")
    n_tel = steps_per(fdm_hz, scn.telemetry.rate_hz, "telemetry.rate_hz")
    n_cam = steps_per(fdm_hz, scn.camera.rate_hz, "camera.rate_hz")
    intr, mount = intrinsics_of(scn), mount_of(scn)
    cam_err = _camera_errors(scn, intr)  # camera / mount / clock errors (all off by default)
    recorder = NullRecorder() if recorder is None else recorder
    estimators = build_estimators(scn)

    scene = build_scene(scn)
    truth_ned = np.asarray(scene.target.center_ned_m, float)
    from sim.scene.motion import TargetMotion, TargetMotionConfig

    motion = TargetMotion(scene, frozen_config(TargetMotionConfig, scn.scene.target.motion), rng_target)
    preflight(scn, scene, motion=motion)
    check_render(scn, render)
    moving = motion if motion.moving else None  # stationary: the components exactly as before
    fdm, autopilot = _build_aircraft(scn, seed=int(rng_fdm.integers(1, 2**31 - 1)))
    sw = Stopwatch()
    ground_map = ground_map_of(scn, scene, rng_map) if scn.localization.ground == "terrain" else None
    believed = cam_err["believed"]
    ortho, registrar = registrar_of(scn, scene, rng_ortho, believed, mount)
    operator = operator_of(scn, truth_ned, ground_map, ortho)
    mission = Mission(mission_config_of(scn), operator.target_guess_ne_m)
    if scn.aircraft.autopilot == "jsbsim":  # the loops and guidance in aircraft/zagi/systems (the default)
        from sim.vehicle.base import XmlAutopilotedAircraft
        from sim.vehicle.jsbsim_autopilot import JSBSimAutopilotAircraft

        xml = JSBSimAutopilotAircraft(fdm, rate_hz=int(scn.aircraft.autopilot_rate_hz))
        vehicle: roles.Vehicle = XmlAutopilotedAircraft(xml, n_ap, mission.active_guidance, mission.guidance_token)
    else:  # the Python reference (sim/vehicle/autopilot.py, guidance.py)
        vehicle = AutopilotedAircraft(fdm, autopilot, n_ap)
    gimbal = _build_gimbal(scn, rng_gimbal)
    camera: roles.Camera
    detector: roles.Detector
    detector_cfg = detector_config_of(scn)
    try:
        if render:
            from sim.sensors.rendered_camera import ImageEffectsConfig, RenderedCamera

            effects = frozen_config(ImageEffectsConfig, scn.camera.effects)
            if renderer is None:
                rc = RenderedCamera.start(scene, intr, mount, effects, rng_img, motion=moving, engine=scn.camera.engine)
            else:
                rc = RenderedCamera(renderer, mount, owns_renderer=False, motion=moving)
            rc.misalignment_rad, rc.distortion_maps = cam_err["misalignment_rad"], cam_err["maps"]
            colour = ColourDetector.from_config(detector_cfg)
            enable = getattr(rc.renderer, "enable_partial", None)  # (a renderer passed in may not have it)
            whole = registrar is not None  # registration needs whole frames
            if scn.camera.partial_frames and not whole and not effects.active and rc.distortion_maps is None and enable is not None:
                from localization.detection import colours_can_pass

                # frames the recording does not store: drawn only where the detector can find red
                cfg = colour.config
                rc.partial_frames = enable(lambda lo, hi, q: colours_can_pass(lo, hi, cfg, q), max(cfg.kernel_px, 1))
            camera, detector = rc, colour
        else:
            camera = analytic_camera_of(scn, scene, rng_pix, motion=moving, camera_errors=cam_err)
            detector = PassThroughDetector()
    except BaseException:
        vehicle.close()
        raise
    faults = _fault_wrappers(scn, rng_faults)  # the faults wrap each part before it is built in
    detector, command_gimbal = faults.detector(detector), faults.gimbal_command(lambda t, cmd: gimbal.command(*cmd))
    wind_estimator = None
    if scn.localization.wind == "estimate":
        from localization.wind import WindEstimator

        wind_estimator = WindEstimator(**scn.localization.wind_estimator.model_dump())
    station = GroundStation(
        station_config_of(scn),
        believed,
        mount,
        mission,
        command_gimbal,
        sw,
        detector,
        estimators,
        geolocator_of(scn, believed, mount, operator),
        undistort=cam_err["undistort"],
        operator=operator,
        wind_estimator=wind_estimator,
        registrar=registrar,
        registered_pose=scn.localization.registered_pose,
        error_model=error_model_of(scn),
    )
    monitor = None
    if scn.envelope.enabled:
        from sim.vehicle.envelope import EnvelopeLimits, EnvelopeMonitor

        monitor = EnvelopeMonitor(frozen_config(EnvelopeLimits, scn.envelope), scene.height_at, scene.terrain.bounds_ne_m)
    telemetry = _build_telemetry(scn, rng_tel, rng_air, rng_sens, faults.gps_outage)
    scoring = scoring_of(scn, telemetry, truth_ned, recorder, believed, estimators, sw, moving, rng_survey)
    link = faults.link(VideoLink.from_config(video_link_config_of(scn.telemetry), rng_clock))
    home = scn.home
    loop = LoopConfig(
        duration_s=scn.duration_s,
        fdm_rate_hz=scn.aircraft.fdm_rate_hz,
        orbit_radius_m=scn.mission.orbit.radius_m,
        altitude_m=scn.mission.altitude_m,
        home_lat_lon_alt=(home.lat_deg, home.lon_deg, home.alt_m),
    )
    c = Components(
        scenario=scn, loop=loop, vehicle=vehicle, gimbal=gimbal, camera=camera, telemetry=telemetry,
        link=link, station=station, mission=mission, recorder=recorder, scene=scene,
        stopwatch=sw, telemetry_every=n_tel, camera_every=n_cam, autopilot_every=n_ap, scoring=scoring,
        monitor=monitor, target_motion=motion, faults=faults.fault_set,
    )  # aligned by hand # fmt: skip
    return c


def frozen_config(cls, spec, **given):
    """The frozen dataclass ``cls`` from the schema object ``spec``: each field is the spec's attribute of
    the same name (``given`` ones excepted); nested dataclass fields (also optional ones and tuples of
    them) are converted the same way, lists become tuples. The one spec -> runtime config converter."""
    hints = typing.get_type_hints(cls)
    kw = {
        f.name: given[f.name] if f.name in given else _config_value(hints[f.name], getattr(spec, f.name))
        for f in dataclasses.fields(cls)
        if f.init
    }
    return cls(**kw)


def _config_value(hint, value):
    """``value`` (from a spec) as a field of type ``hint`` of a runtime config."""
    if value is None:
        return None
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        arms = [a for a in args if a is not type(None)]
        return _config_value(arms[0], value) if len(arms) == 1 else value
    if origin is tuple and isinstance(value, (list, tuple)):
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_config_value(args[0], v) for v in value)
        return tuple(_config_value(a, v) for a, v in zip(args, value)) if args else tuple(value)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return frozen_config(hint, value)
    return value


def _fault_wrappers(scn: Scenario, rng: np.random.Generator):
    """The ``faults`` section's wrappers (:class:`sim.sensors.faults.FaultWrappers`; none when every fault
    is off, and then ``rng`` is not touched)."""
    from sim.sensors.faults import FaultsConfig, FaultWrappers

    if not scn.faults.any:
        return FaultWrappers(None)
    return FaultWrappers(frozen_config(FaultsConfig, scn.faults), rng, width_px=scn.camera.width_px, height_px=scn.camera.height_px)


def _build_gimbal(scn: Scenario, rng: np.random.Generator):
    """The servos of the ``gimbal`` section (bias drawn from ``rng``), pointing where the tracker searches."""
    from sim.sensors.gimbal import Gimbal, GimbalConfig, draw_bias_deg

    return Gimbal(
        frozen_config(
            GimbalConfig,
            scn.gimbal,
            bias_deg=draw_bias_deg(rng, scn.gimbal.bias_sigma_deg),
            initial_deg=(scn.tracker.search_az_deg, scn.tracker.search_el_deg),
        )
    )


def _camera_errors(scn: Scenario, intr: CameraIntrinsics) -> dict:
    """The camera section's errors (sim/sensors/camera_errors.py): ``believed`` intrinsics of the
    station, its ``undistort`` (or None), the lens's ``distorter`` (analytic) and remap ``maps``
    (rendered; built once), the mount ``misalignment_rad`` (or None). All None / ``intr`` when off."""
    from sim.sensors.camera_errors import (
        CalibrationErrorConfig,
        DistortionConfig,
        PixelDistorter,
        believed_intrinsics,
        station_undistorter,
    )

    believed = believed_intrinsics(intr, frozen_config(CalibrationErrorConfig, scn.camera.calibration_error))
    lens = frozen_config(DistortionConfig, scn.camera.distortion)
    distorter = maps = None
    if lens.lens_distorts:
        from localization.distortion import distortion_maps, opencv_K

        distorter = PixelDistorter(intr, lens.lens)
        maps = distortion_maps(intr.width_px, intr.height_px, opencv_K(intr), lens.lens)
    mis = np.radians(np.asarray(scn.gimbal.mount_misalignment_deg, float))
    return {
        "believed": believed,
        "undistort": station_undistorter(believed, lens),
        "distorter": distorter,
        "maps": maps,
        "misalignment_rad": mis if np.any(mis) else None,
    }


def _build_telemetry(
    scn: Scenario, rng_tel: np.random.Generator, rng_air: np.random.Generator, rng_sens: np.random.Generator, gps_outage=None
):
    """The telemetry model of ``telemetry.model`` (table_4_1 draws from the original stream), with
    ``gps_outage`` (a :class:`sim.sensors.faults.GpsOutage`, or None) built in or wrapped around it."""
    t = scn.telemetry
    if t.model == "table_4_1":
        from sim.sensors.faults import GpsOutageTelemetry
        from sim.sensors.telemetry import TelemetryConfig, TelemetryModel

        model = TelemetryModel(frozen_config(TelemetryConfig, t), rng_tel, rng_air)
        return model if gps_outage is None else GpsOutageTelemetry(model, gps_outage)
    from sim.sensors.sensor_telemetry import ProcessTelemetry, SensorTelemetry, SensorTelemetryConfig

    if t.model == "process":
        return ProcessTelemetry.from_config(process_telemetry_config(t), rng_sens, t.rate_hz, gps_outage=gps_outage, rng_air=rng_air)
    return SensorTelemetry.from_config(frozen_config(SensorTelemetryConfig, t.sensors), rng_sens, t.rate_hz, gps_outage=gps_outage)


def video_link_config_of(tel):
    """The :class:`sim.sensors.video_link.VideoLinkConfig` of a scenario ``telemetry`` section."""
    from sim.sensors.video_link import VideoLinkConfig

    return frozen_config(VideoLinkConfig, tel, telemetry_rate_hz=tel.rate_hz)


def process_telemetry_config(tel):
    """The :class:`sim.sensors.sensor_telemetry.ProcessTelemetryConfig` of a scenario ``telemetry`` section:
    its ``process`` section, or (null) its Table 4.1 keys as one (``ProcessTelemetrySpec.from_table_4_1``)."""
    from sim.sensors.sensor_telemetry import ProcessTelemetryConfig

    return frozen_config(ProcessTelemetryConfig, process_telemetry_config_spec(tel))


def wind_config_of(wind):
    """The :class:`sim.vehicle.wind.WindConfig` of a scenario ``wind`` section: its steady wind, the
    MIL-F-8785C turbulence preset of ``turbulence.severity`` (``windspeed_20ft_mps``, if given, replacing
    the preset's W20) and its gusts."""
    from sim.vehicle.wind import Gust, SteadyWind, Turbulence, WindConfig

    t = wind.turbulence
    turbulence = Turbulence() if t.type == "none" else Turbulence.preset(t.severity, t.type, t.windspeed_20ft_mps)
    return WindConfig(
        steady=frozen_config(SteadyWind, wind.steady, down_mps=0.0),  # (the section has no vertical wind)
        turbulence=turbulence,
        gusts=tuple(frozen_config(Gust, g) for g in wind.gusts),
    )


def _build_aircraft(scn: Scenario, seed: int):
    """JSBSim's Zagi at the initial state in the scenario's wind, and its autopilot."""
    from sim.vehicle.autopilot import Autopilot
    from sim.vehicle.fdm import ZagiFDM

    i = scn.initial
    fdm = ZagiFDM(
        home_lat_deg=scn.home.lat_deg,
        home_lon_deg=scn.home.lon_deg,
        home_alt_m=scn.home.alt_m,
        pos_ne_m=(i.north_m, i.east_m),
        altitude_m=i.altitude_m,
        heading_deg=i.heading_deg,
        airspeed_mps=i.airspeed_mps,
        fdm_rate_hz=int(scn.aircraft.fdm_rate_hz),
        seed=seed,
        wind=wind_config_of(scn.wind),
    )
    autopilot = Autopilot(fdm.trim, rate_hz=int(scn.aircraft.autopilot_rate_hz), fdm_rate_hz=int(scn.aircraft.fdm_rate_hz))
    return fdm, autopilot
