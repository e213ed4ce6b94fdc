"""Scenario files: one YAML document describes a whole closed-loop run.

Loading order: the file's ``base:`` chain (paths relative to the file that
names them, or bare names from ``scenarios/``), deep-merged child over
parent, then ``--set key.path=value`` overrides, then pydantic validation.
Every error names the file and the dotted key path, and says how to fix it.
"""

from __future__ import annotations

import difflib
import math
import re
from pathlib import Path
from typing import Any, Literal, Optional, get_args, get_origin

from pydantic import (
    BaseModel,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from localization.detection import DetectorConfig
from localization.geometry import CameraIntrinsics
from sim.config import limits as L
from sim.config.limits import check_limits_ordered  # noqa: F401 (re-exported: the gimbal section's rule)
from sim.config.camera_error_spec import CalibrationErrorSpec, ClockSpec, DistortionSpec
from sim.config.error_spec import ProcessTelemetrySpec, SensorTelemetrySpec
from sim.config.errors import KeyedProblems, UavlocInputError
from sim.config.faults_spec import FaultsSpec
from sim.config.motion_spec import TargetMotionSpec
from sim.config.paths import REPO_ROOT, SCENARIO_DIR, SCENE_DIR  # noqa: F401 (re-exported: other modules import it from here)
from sim.config.schema_base import Strict, format_validation, key_row
from sim.config.yaml_io import deep_merge, parse_yaml_value, read_yaml_mapping

# --- world -------------------------------------------------------------------------


class HomeSpec(Strict):
    """Geodetic origin of the local NED frame (BYU's flying field by default)."""

    lat_deg: float = Field(40.2466, ge=-90, le=90)
    lon_deg: float = Field(-111.6480, ge=-180, le=180)
    alt_m: float = Field(1387.0, ge=-500, le=5000, description="home altitude above sea level, m (the Zagi trims up to 5000 m)")


class AircraftSpec(Strict):
    model: Literal["zagi"] = "zagi"
    fdm_rate_hz: float = Field(100.0, ge=L.FDM_RATE_HZ_MIN, le=L.FDM_RATE_HZ_MAX, description="JSBSim rate, a whole number of Hz")
    autopilot_rate_hz: float = Field(50.0, gt=0, le=L.FDM_RATE_HZ_MAX, description="a whole number of Hz")
    autopilot: Literal["jsbsim", "python"] = Field(
        "jsbsim",
        description="where the autopilot and guidance run: jsbsim (aircraft/zagi/systems, the XML) or "
        "python (sim/vehicle/autopilot.py and guidance.py, the reference); the same flight "
        "to rounding",
    )

    @model_validator(mode="after")
    def _rates_divide(self):
        for key in ("fdm_rate_hz", "autopilot_rate_hz"):
            v = getattr(self, key)
            if v != int(v):
                raise ValueError(f"{key} ({v}) must be a whole number of Hz")
        ratio = self.fdm_rate_hz / self.autopilot_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"autopilot_rate_hz ({self.autopilot_rate_hz}) must divide fdm_rate_hz ({self.fdm_rate_hz})")
        return self


class InitialSpec(Strict):
    north_m: float = 0.0
    east_m: float = 0.0
    altitude_m: float = Field(60.0, gt=L.MIN_INITIAL_ALTITUDE_M, description="above home, m")
    heading_deg: float = Field(0.0, ge=-360, le=360)
    airspeed_mps: float = Field(13.0, ge=L.TRIM_AIRSPEED_MPS_MIN, le=L.TRIM_AIRSPEED_MPS_MAX, description="the Zagi's trimmable range")


class SteadyWindSpec(Strict):
    speed_mps: float = Field(0.0, ge=0, le=30)
    from_deg: float = Field(270.0, ge=-360, le=360, description="direction the wind blows FROM, deg true")


class TurbulenceSpec(Strict):
    type: Literal["none", "milspec", "tustin"] = "none"
    severity: Literal["light", "moderate", "severe"] = "light"
    windspeed_20ft_mps: Optional[float] = Field(
        None, ge=0, le=40, description="wind at 20 ft; null: the MIL-F-8785C value of the severity (15/30/45 kt)"
    )


class GustSpec(Strict):
    start_s: float = Field(ge=0)
    duration_s: float = Field(gt=0)
    amplitude_ned_mps: tuple[float, float, float]


class WindSpec(Strict):
    steady: SteadyWindSpec = SteadyWindSpec()
    turbulence: TurbulenceSpec = TurbulenceSpec()
    gusts: list[GustSpec] = []


# --- what the operator knows -----------------------------------------------------------


class WindForecastSpec(Strict):
    speed_mps: float = Field(ge=0, le=30, description="forecast wind speed")
    from_deg: float = Field(ge=-360, le=360, description="direction the forecast wind blows FROM, deg true")


class OperatorSpec(Strict):
    """What the operator knows before the flight, besides the aircraft's telemetry: the only knowledge of
    the world the flight system (ground station) gets. The true wind (``wind``) never reaches it."""

    wind_forecast: Optional[WindForecastSpec] = Field(
        None,
        description="the wind the operator was told {speed_mps, from_deg}, or null; crosswind rejection "
        "uses it while localization.wind has no estimate",
    )
    target_guess_ne_m: Optional[tuple[float, float]] = Field(
        None,
        description="where the operator believes the target is, north/east m: the first orbit's centre "
        "(mission.start_mode orbit); null: the true target plus mission.orbit.initial_guess_error_m",
    )


# --- what the ground station receives ------------------------------------------------


class ErrorSourceSpec(Strict):
    """A telemetry error: white noise (1 sigma) plus a per-run constant bias drawn once (1 sigma)."""

    noise_sigma: float = Field(0.0, ge=0)
    bias_sigma: float = Field(0.0, ge=0)


class GpsSpec(Strict):
    rate_hz: float = Field(1.0, ge=0.2, le=20)
    horizontal_m: ErrorSourceSpec = ErrorSourceSpec()
    velocity_mps: ErrorSourceSpec = Field(
        ErrorSourceSpec(),
        description="error of the fix's ground velocity (north, east), m/s per axis; drawn from the air-data stream, not the telemetry one",
    )
    predict: bool = Field(True, description="first-order prediction between fixes (thesis 1.3.1)")


class AttitudeSpec(Strict):
    """Roll/pitch/yaw errors in degrees; dynamic values apply in turns or accelerations."""

    static_deg: ErrorSourceSpec = ErrorSourceSpec()
    dynamic_deg: ErrorSourceSpec = ErrorSourceSpec()
    dynamic_roll_rate_dps: float = Field(15.0, gt=0, description="|p| above this counts as dynamic")
    dynamic_accel_g: float = Field(0.25, gt=0, description="|specific force - 1 g| above this is dynamic")


class AirspeedSpec(Strict):
    """The pitot's true-airspeed reading (m/s): ``(1 + scale_error) * Va + bias + noise``.

    Its noise and per-run bias come from their own random stream (spawned after
    the original five), so adding them changes no other draw."""

    noise_sigma: float = Field(0.0, ge=0, description="white noise, 1 sigma, m/s")
    bias_sigma: float = Field(0.0, ge=0, description="per-run constant bias drawn once, 1 sigma, m/s")
    scale_error: float = Field(0.0, ge=-0.5, le=0.5, description="fractional scale error (0.05: reads 5 % high)")


class TelemetrySpec(Strict):
    rate_hz: float = Field(10.0, gt=0, le=200)
    gps: GpsSpec = GpsSpec()
    airspeed_mps: AirspeedSpec = AirspeedSpec()
    baro_altitude_m: ErrorSourceSpec = ErrorSourceSpec()
    attitude: AttitudeSpec = AttitudeSpec()
    heading_source: Literal["true", "ahrs", "gps_course"] = "ahrs"
    latency_s: float = Field(0.0, ge=0, le=5, description="image data lags telemetry by this much")
    compensate_latency: bool = Field(False, description="pair each image with the telemetry nearest its capture time, not the newest")
    model: Literal["table_4_1", "process", "sensors"] = Field(
        "table_4_1",
        description="table_4_1: drawn noise + per-run bias (thesis Table 4.1, the keys above); process: every "
        "source an error process (telemetry.process, or the keys above as one); sensors: simulated gyros, "
        "accelerometers, GPS, pitot, baro (+ magnetometer) and an onboard attitude estimator (docs/sensors.md)",
    )
    process: Optional[ProcessTelemetrySpec] = Field(
        None, description="model process: each source's error process; null = the Table 4.1 keys above as one"
    )
    sensors: SensorTelemetrySpec = SensorTelemetrySpec()
    clock: ClockSpec = Field(ClockSpec(), description="image timestamp error (camera vs telemetry clock)")

    @field_validator("heading_source", mode="before")
    @classmethod
    def _yaml_true(cls, v):
        return "true" if v is True else v  # bare `true` in YAML is a boolean

    @property
    def flown_heading_source(self) -> str:
        """The heading the flown ``model`` reports: ``heading_source`` (table_4_1), the process section's
        (process), or for sensors ``gps_course`` when ``sensors.heading`` is the GPS course, else ``ahrs``
        (the estimator's or the magnetometer's heading: an attitude reference, not the course)."""
        if self.model == "table_4_1":
            return self.heading_source
        if self.model == "process":
            return self.process.heading_source if self.process is not None else self.heading_source
        return "gps_course" if self.sensors.heading == "gps_course" else "ahrs"

    @property
    def flown_gps_predict(self) -> bool:
        """Whether the flown ``model`` predicts the position between GPS fixes (first order)."""
        if self.model == "table_4_1":
            return self.gps.predict
        if self.model == "process":
            return self.process.gps.predict if self.process is not None else self.gps.predict
        return self.sensors.gps_predict


# Table 4.1's telemetry keys: read by model table_4_1, and by model process without a process section
_TABLE_4_1_KEYS = ("telemetry.gps", "telemetry.airspeed_mps", "telemetry.baro_altitude_m", "telemetry.attitude")


def keys_the_model_ignores(scn: Scenario) -> list[tuple[str, str]]:
    """(key prefix, why) of the ``telemetry`` keys the flown ``telemetry.model`` does not read: a value
    given there would change nothing (a sweep over it would give identical rows)."""
    t = scn.telemetry
    out: list[tuple[str, str]] = []
    if t.model == "table_4_1":
        why = "telemetry.model table_4_1 reads the Table 4.1 keys (telemetry.gps, .attitude, ...)"
        out += [("telemetry.process", why), ("telemetry.sensors", why)]
    elif t.model == "process" and t.process is not None:
        why = "telemetry.model process with a telemetry.process section reads that section"
        out += [(k, why) for k in (*_TABLE_4_1_KEYS, "telemetry.heading_source", "telemetry.sensors")]
    elif t.model == "process":
        why = "telemetry.model process without a telemetry.process section reads Table 4.1's keys"
        out += [("telemetry.sensors", why)]
    else:
        why = "telemetry.model sensors reads telemetry.sensors (its heading: telemetry.sensors.heading)"
        out += [(k, why) for k in (*_TABLE_4_1_KEYS, "telemetry.heading_source", "telemetry.process")]
    return out


def check_keys_read(scn: Scenario, keys, source: str) -> None:
    """UavlocInputError when one of ``keys`` (dotted key paths given by the user: overrides, the file's own
    keys) is one the flown telemetry model ignores (:func:`keys_the_model_ignores`) and holds another value
    than its default, naming it and the fix."""
    ignored = keys_the_model_ignores(scn)
    if not ignored or not keys:
        return
    given, default = scn.model_dump(), _default_dump()

    def at(d: Any, key: str) -> Any:
        for part in key.split("."):
            if not isinstance(d, dict) or part not in d:
                return _MISSING
            d = d[part]
        return d

    for key in keys:
        if at(given, key) == at(default, key):
            continue  # the default, written out (a run folder's scenario.yaml holds every key)
        for prefix, why in ignored:
            if key == prefix or key.startswith(prefix + "."):
                raise UavlocInputError(
                    f"{source}: key {key!r}: the flown model ignores it ({why}), so it would change nothing; "
                    f"remove it, or choose the telemetry.model that reads it"
                )


_MISSING = object()


def _default_dump() -> dict:
    return Scenario().model_dump()


# --- sensors and actuators -------------------------------------------------------------


class ImageEffectsSpec(Strict):
    noise_sigma: float = Field(0.0, ge=0, description="additive Gaussian, 0-255 scale")
    gain: float = Field(1.0, gt=0)
    blur_sigma_px: float = Field(0.0, ge=0)


class CameraSpec(Strict):
    width_px: int = Field(CameraIntrinsics.width_px, gt=0, le=4096)
    height_px: int = Field(CameraIntrinsics.height_px, gt=0, le=4096)
    fx_px: float = Field(CameraIntrinsics.fx_px, gt=0)
    fy_px: float = Field(CameraIntrinsics.fy_px, gt=0)
    ox_px: Optional[float] = None
    oy_px: Optional[float] = None
    rate_hz: float = Field(5.0, gt=0, le=60)
    pixel_noise_px: float = Field(2.5, ge=0, description="1 sigma, used only with --no-render")
    gimbal_offset_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    camera_offset_g_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    effects: ImageEffectsSpec = ImageEffectsSpec()
    calibration_error: CalibrationErrorSpec = CalibrationErrorSpec()
    distortion: DistortionSpec = DistortionSpec()
    engine: Literal["auto", "gl", "pyrender"] = Field(
        "auto",
        description="rendered runs: 'auto' draws with the flat GL engine (pixel- and depth-identical "
        "to pyrender's flat path, tests/test_camera_engine.py, without importing pyrender), 'pyrender' "
        "renders through pyrender itself",
    )
    partial_frames: bool = Field(
        True,
        description="rendered runs: a frame whose image the recording does not store is drawn only "
        "where the detector can find its colours (the cloth, red distractors) and is black elsewhere; the "
        "detections are those of whole frames (tests/test_partial_frames.py), 2-4x cheaper. Off with "
        "image effects, lens distortion or pyrender's engine; false: every frame whole",
    )

    @model_validator(mode="after")
    def _believed_focal_positive(self):
        for axis in ("fx_px", "fy_px"):
            believed = getattr(self, axis) + getattr(self.calibration_error, axis)
            if not believed > 0:
                raise ValueError(
                    f"camera.calibration_error.{axis} makes the ground station's focal length "
                    f"{believed:g} px; it must stay > 0 (camera.{axis} is {getattr(self, axis):g})"
                )
        return self


class GimbalSpec(Strict):
    rate_limit_dps: float = Field(200.0, gt=0, description="thesis servos: about 5 ms per degree")
    time_constant_s: float = Field(0.05, ge=0)
    az_limits_deg: tuple[float, float] = (-180.0, 180.0)
    el_limits_deg: tuple[float, float] = (-10.0, 100.0)
    bias_sigma_deg: float = Field(
        0.0, ge=0, description="1 sigma of the constant actual-minus-commanded error, drawn once per run per axis"
    )
    mount_misalignment_deg: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0),
        description="gimbal base relative to the body: roll, pitch, yaw (3-2-1), deg; true camera pose only, the ground station assumes 0",
    )

    @model_validator(mode="after")
    def _limits_ordered(self):
        check_limits_ordered(self, "gimbal.")
        return self


class DetectorSpec(Strict):
    min_area_px: int = Field(DetectorConfig.min_area_px, ge=1, description="smallest accepted red blob")
    max_area_px: int = Field(DetectorConfig.max_area_px, gt=1)
    reject_border: bool = Field(True, description="drop blobs touching the image edge (their centroid is biased)")

    @model_validator(mode="after")
    def _areas_ordered(self):
        if not self.min_area_px <= self.max_area_px:
            raise ValueError(f"detector.min_area_px ({self.min_area_px}) must not exceed max_area_px ({self.max_area_px})")
        return self


class TrackerSpec(Strict):
    gain: float = Field(0.7, gt=0, le=1, description="fraction of the pixel error corrected per image")
    lost_timeout_s: float = Field(10.0, gt=0)
    search_az_deg: float = 0.0
    search_el_deg: float = 60.0
    reject_while_slewing: bool = Field(True, description="drop frames captured before the servos can have reached a commanded slew")
    slew_tolerance_deg: float = Field(0.5, gt=0, description="predicted servo residual above which a frame counts as slewing (Table 4.1 U)")
    scan_az_deg: float = Field(15.0, ge=0, le=180, description="azimuth scan around a known estimate while searching")
    scan_period_s: float = Field(6.0, gt=0)


# --- the scene -----------------------------------------------------------------------


class TargetSpec(Strict):
    """Where the cloth lies; a key left out (null) keeps the scene file's own value."""

    north_m: Optional[float] = Field(None, description="null: the scene file's target")
    east_m: Optional[float] = Field(None, description="null: the scene file's target")
    size_m: Optional[float] = Field(None, gt=0, le=50, description="null: the scene file's target")
    yaw_deg: Optional[float] = Field(None, description="null: the scene file's target")
    motion: TargetMotionSpec = TargetMotionSpec()  # moving targets (sim/scene/motion.py); not a scene-file key

    def overrides(self) -> dict:
        """The keys given, as scene-file ``target`` overrides."""
        return {k: v for k, v in self.model_dump(exclude={"motion"}).items() if v is not None}


class SceneRefSpec(Strict):
    file: str = Field("flat_field", description="a name in scenes/, or a path relative to the scenario file")
    target: TargetSpec = TargetSpec()


# --- mission -------------------------------------------------------------------------


class OrbitSpec(Strict):
    radius_m: float = Field(
        50.0,
        gt=5,
        le=2000,
        description="at least mission.airspeed_mps^2 / (g tan 40 deg), "
        "the autopilot's tightest still-air turn: 20.5 m at 13 m/s (checked at load)",
    )
    direction: Literal["cw", "ccw"] = "cw"
    initial_guess_error_m: tuple[float, float] = Field(
        (0.0, 0.0), description="operator's first guess minus truth, north/east m (start_mode orbit)"
    )
    settle_s: float = Field(30.0, ge=0, description="orbit metrics ignore this long after each entry")


class SearchSpec(Strict):
    center_ne_m: tuple[float, float] = (0.0, 0.0)
    width_m: float = Field(200.0, gt=0)
    height_m: float = Field(200.0, gt=0)
    line_spacing_m: float = Field(60.0, gt=0)
    heading_deg: float = 0.0


class MissionSpec(Strict):
    start_mode: Literal["search", "orbit"] = "orbit"
    altitude_m: float = Field(60.0, gt=5, le=2000)
    airspeed_mps: float = Field(
        13.0, ge=L.TRIM_AIRSPEED_MPS_MIN, le=L.TRIM_AIRSPEED_MPS_MAX, description="commanded airspeed, within the Zagi's trimmable range"
    )
    orbit: OrbitSpec = OrbitSpec()
    search: SearchSpec = SearchSpec()
    center_estimator: str = Field("true_average", description="name of the estimators entry the orbit centre follows, or none")
    center_update_period_s: float = Field(1.0, gt=0)
    min_samples_to_move: int = Field(5, ge=1)
    reject_crosswind_deg: Optional[float] = Field(
        None, ge=0, le=90, description="drop samples flown within this angle of perpendicular to the wind"
    )
    max_orbits: Optional[float] = Field(None, gt=0)
    orbit_pattern: Literal["one_way", "cw_then_ccw"] = Field(
        "one_way",
        description="cw_then_ccw: fly orbit.direction for one orbit (counted from orbit.settle_s "
        "after orbit entry), then reverse and keep flying the other way",
    )

    @model_validator(mode="after")
    def _orbit_flyable(self):
        """An orbit tighter than the autopilot's bank limit allows even in still air cannot be flown: the
        aircraft circles wider and the run's figures would be of another orbit."""
        r_min = L.min_orbit_radius_m(self.airspeed_mps)
        if self.orbit.radius_m < r_min:
            raise KeyedProblems(
                [
                    (
                        ("orbit", "radius_m"),
                        (
                            f"{self.orbit.radius_m:g} m is tighter than the autopilot can fly at mission.airspeed_mps "
                            f"{self.airspeed_mps:g} m/s: {r_min:.1f} m in still air (bank limit {L.ROLL_LIMIT_DEG:g} deg; "
                            f"wind needs more, `uavloc plan` checks the geometry); use at least {math.ceil(r_min)} m, or a "
                            "lower airspeed"
                        ),
                    )
                ]
            )
        return self


class EstimatorSpec(Strict):
    """One estimator: ``kind`` is a built-in name or ``package.module:Class`` (importable from
    ``PYTHONPATH``); ``params`` go to its constructor as keyword arguments (docs/estimators.md).
    For ``moving_average``, ``params.window: orbit`` means the last full orbit (its period in s)."""

    name: str = Field(min_length=1, description="label: samples.csv columns, metrics.json block, recording")
    kind: str = Field(min_length=1, description="built-in kind or package.module:Class")
    params: dict[str, Any] = {}

    @field_validator("name")
    @classmethod
    def _label(cls, v: str) -> str:
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", v):
            raise ValueError(f"name {v!r} must be a letter then letters, digits or '_' (it names CSV columns)")
        return v

    # kind and params are checked by ScenarioSpec (entry_problems), so that every entry's problems
    # and the centre estimator's are reported together: a failing entry would stop pydantic there.


def entry_problems(spec: EstimatorSpec, orbit_period_s: float) -> list[tuple[tuple, str]]:
    """Every problem of one estimators entry as (key path under the entry, message): an unknown kind,
    an unknown param (with the closest valid name), and each bad value its constructor reports."""
    from localization.estimators.base import BUILTIN, _load_builtins, param_problems, resolve_kind, signature_names

    try:
        factory = resolve_kind(spec.kind)
    except ValueError as exc:
        msg = str(exc)
        if ":" not in spec.kind:
            _load_builtins()
            close = difflib.get_close_matches(spec.kind, sorted(BUILTIN), n=1)
            if close:
                msg = f"did you mean {close[0]!r}? " + msg
        return [(("kind",), msg)]
    problems: list[tuple[tuple, str]] = []
    params = dict(spec.params)
    if spec.kind == "moving_average":
        w = params.get("window")
        if "window" in params and w != "orbit" and (isinstance(w, bool) or not isinstance(w, int) or w < 1):
            problems.append((("params", "window"), f"window must be a whole number of samples >= 1 or 'orbit', got {w!r}"))
            params.pop("window")
        ws = params.get("window_s")
        if "window_s" in params and (isinstance(ws, bool) or not isinstance(ws, (int, float)) or not (math.isfinite(ws) and ws > 0)):
            problems.append((("params", "window_s"), f"window_s must be a positive number of seconds, got {ws!r}"))
            params.pop("window_s")
    valid = signature_names(factory)
    if valid is not None:
        if spec.kind == "moving_average":
            valid = valid | {"window"}  # window: orbit becomes window_s
        for key in [k for k in params if k not in valid]:
            close = difflib.get_close_matches(key, sorted(valid), n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            problems.append(
                (("params", key), f"unknown param of kind {spec.kind!r}; {hint}it takes: {', '.join(sorted(valid)) or '(none)'}")
            )
            params.pop(key)
    checked = EstimatorSpec.model_construct(name=spec.name, kind=spec.kind, params=params)
    for key, msg in param_problems(spec.kind, factory, resolved_estimator_params(checked, orbit_period_s)):
        if key is None and problems:  # a dropped key's default may clash with another key: not the user's
            continue
        problems.append((("params",) + ((key,) if key is not None else ()), msg + ("" if key else f" (kind {spec.kind!r})")))
    return problems


def resolved_estimator_params(spec: EstimatorSpec, orbit_period_s: float) -> dict[str, Any]:
    """The constructor keywords of ``spec``: ``moving_average``'s ``window: orbit`` becomes
    ``window_s`` = the orbit period (s); everything else as written."""
    params = dict(spec.params)
    if spec.kind == "moving_average" and params.get("window") == "orbit":
        params.pop("window")
        params["window_s"] = orbit_period_s
    return params


# The thesis's four filters (3.5), side by side; each filter's own defaults are its parameters.
DEFAULT_ESTIMATORS = (
    EstimatorSpec(name="true_average", kind="true_average"),
    EstimatorSpec(name="moving_average", kind="moving_average", params={"window": "orbit"}),
    EstimatorSpec(name="rls", kind="rls"),
    EstimatorSpec(name="kalman", kind="kalman"),
)


class EnvelopeSpec(Strict):
    """The flight envelope: a run that leaves it ends with its own termination reason (never "duration")."""

    min_airspeed_mps: float = Field(6.0, ge=0, le=40)
    max_airspeed_mps: float = Field(35.0, gt=0, le=100)
    max_bank_deg: float = Field(75.0, gt=0, le=180)
    max_pitch_deg: float = Field(50.0, gt=0, le=90)
    loss_of_control_s: float = Field(0.5, ge=0, description="a limit must be broken this long to end the run")
    min_height_above_terrain_m: float = Field(2.0, description="below this over the scene's terrain: ground contact")
    orbit_radius_error_m: float = Field(25.0, gt=0, description="orbit not held: |radius error| above this ...")
    orbit_error_s: float = Field(20.0, ge=0, description="... for longer than this (after orbit.settle_s)")
    scene_margin_m: float = Field(0.0, ge=0, description="allowed distance beyond the scene's terrain grid")
    enabled: bool = Field(True, description="false: fly on whatever happens (for studying crashes)")

    @model_validator(mode="after")
    def _ordered(self):
        if not self.max_airspeed_mps > self.min_airspeed_mps:
            raise ValueError("envelope: max_airspeed_mps must exceed min_airspeed_mps")
        return self


# --- ground-station localization options (beyond the thesis) ---------------------------------


class MapSpec(Strict):
    """The terrain map as the ground station knows it (``localization.ground: terrain``): the
    scene's height grid, resampled to ``cell_m`` and perturbed by
    ``height_bias_m + height_sigma_m * z``, z a unit-variance field smoothed over
    ``height_correlation_m``, drawn from its own stream of the scenario seed."""

    cell_m: Optional[float] = Field(None, gt=0, le=1000, description="map resolution, m; null: the scene's own grid")
    height_sigma_m: float = Field(0.0, ge=0, le=100, description="1 sigma of the map's height error, m")
    height_correlation_m: float = Field(
        0.0, ge=0, le=10000, description="Gaussian correlation length of the height error, m (0: white per vertex)"
    )
    height_bias_m: float = Field(0.0, ge=-100, le=100, description="constant height error of the map, m")


class WindEstimatorSpec(Strict):
    """The wind-triangle fit (``localization.wind.WindEstimator``) on GPS velocity and pitot airspeed."""

    window_s: float = Field(120.0, gt=0, le=3600, description="sliding window of fixes fitted, s")
    min_samples: int = Field(20, ge=4, description="fixes needed before the wind is used")
    min_course_spread_deg: float = Field(90.0, ge=0, le=360, description="ground courses in the window must span this much turn, deg")
    fit_airspeed_scale: bool = Field(True, description="also fit the pitot scale k in |v_g - w| = k Va")


class RegistrationSpec(Strict):
    """Registration of rendered frames to the operator's georeferenced map (the scene's ``map:``;
    docs/registration.md): at ``rate_hz`` the map window is predicted from the telemetry pose with
    the sigmas below, the frame registered (``localization.registration.register``), the target
    pixel mapped to the ground and the camera pose solved. Needs a scene with a landscape and the
    rendered camera."""

    enabled: bool = Field(False, description="register frames to the map (rendered runs on a scene with a landscape only)")
    rate_hz: float = Field(1.0, gt=0, le=30, description="registrations per second (on the frames that arrive)")
    features: Literal["sift", "orb", "dense"] = Field("sift", description="what is matched (localization.registration.register)")
    fallback: Optional[Literal["sift", "orb", "dense"]] = Field(
        None, description="a second matcher, tried when features finds too few matches or inliers (null: none)"
    )
    min_inliers: Optional[int] = Field(None, ge=5, le=10000, description="RANSAC inliers needed; null: 15 (keypoints) or 10 (dense)")
    horizontal_sigma_m: float = Field(6.0, ge=0, le=1000, description="1 sigma per axis of the telemetry position (window margin), m")
    attitude_sigma_deg: float = Field(4.0, ge=0, le=45, description="the telemetry attitude's assumed 1 sigma (window margin), deg")
    altitude_sigma_m: float = Field(4.0, ge=0, le=1000, description="the telemetry altitude's assumed 1 sigma (window margin), m")
    k_sigma: float = Field(3.0, ge=0, le=10, description="window margin in sigmas")
    pixel_sigma_px: float = Field(1.0, ge=0, le=100, description="1 sigma of the detected target pixel (in the fix covariance), px")
    hold_s: float = Field(
        1.0, ge=0, le=60, description="registered_pose: frames between registrations take the last one's correction for this long, s"
    )
    unregistered: Literal["telemetry", "drop"] = Field(
        "telemetry",
        description="registered_pose: a frame with no registered pose (none within hold_s) keeps the telemetry pose "
        "(telemetry), or is not used by the estimators (drop: only registered poses reach them)",
    )
    min_depression_deg: float = Field(
        35.0, ge=0, le=89, description="register only the part of the frame this far below the horizon (0: the whole frame), deg"
    )
    dense_patches: int = Field(40, ge=1, le=1000, description="the dense matcher: about this many patches over the footprint")
    dense_min_patch_px: int = Field(32, ge=8, le=256, description="the dense matcher: the smallest patch side, rectified (map) px")
    dense_turn_deg: float = Field(
        0.0,
        ge=0,
        le=45,
        description="the dense matcher: also try the rectified frame turned by up to this, in 3 deg steps (the telemetry's "
        "heading and attitude error turn it against the map), deg; 0: not turned",
    )
    dense_scale_max: float = Field(
        1.0,
        ge=1,
        le=2,
        description="the dense matcher: also try the rectified frame scaled by 1.07^k within [1 / this, this] (an altitude "
        "or tilt error scales it), with every turn; 1: not scaled",
    )
    dense_candidates: int = Field(
        3, ge=1, le=100, description="the dense matcher: the global correlation peaks (over all turns and scales) judged by their patches"
    )
    pose_gate_sigma: Optional[float] = Field(
        None,
        gt=0,
        le=100,
        description="reject a registered pose (pose_off_prior) further than this many of the sigmas above from the "
        "telemetry's, per axis and angle (a wrong match, an ambiguous PnP on few inliers); null: no gate",
    )


class LocalizationSpec(Strict):
    """Ground-station options that go beyond the thesis's pipeline (docs/localization_methods.md)."""

    wind: Literal["none", "estimate"] = Field(
        "none",
        description="estimate: fit the wind from GPS velocity and airspeed; with heading_source gps_course "
        "the heading is corrected by the crab angle before geolocating",
    )
    ground: Literal["flat", "terrain"] = Field(
        "flat", description="flat: the thesis's ground plane at the home altitude; terrain: intersect the ray with the map"
    )
    geolocator: Optional[str] = Field(
        None,
        description="package.module:Class of your own geolocator (pixel + telemetry -> ground point; "
        "docs/geolocators.md), built as Class(intrinsics, mount, operator, **geolocator_params); null: the "
        "built-in one of localization.ground",
    )
    geolocator_params: dict[str, Any] = Field({}, description="keyword arguments of localization.geolocator")
    map: MapSpec = MapSpec()
    registration: RegistrationSpec = RegistrationSpec()
    registered_pose: bool = Field(
        False,
        description="replace the telemetry pose of each observation by the registered one (registration.enabled), "
        "so every estimator sees the GPS and attitude errors removed",
    )
    wind_estimator: WindEstimatorSpec = WindEstimatorSpec()
    yaw_from_bank: bool = Field(
        False,
        description="with wind: estimate, also add the yaw of the nose off the air-velocity direction in a banked "
        "turn (angle of attack from the reported pitch and roll, level flight, no sideslip)",
    )
    arc_prediction: bool = Field(
        False,
        description="with wind: estimate, re-predict the position between GPS fixes along the turn "
        "(air-relative arc plus wind drift) instead of the telemetry's straight line",
    )
    orbit_weighting: Literal["time", "angle"] = Field(
        "time",
        description="with wind: estimate, time: every sample counts (the thesis); angle: once the wind is "
        "determined, samples are kept in proportion to the ground speed of the wind triangle, so each stretch "
        "of the orbit weighs the same however long the aircraft takes over it (kept: used; the rest: "
        "orbit_thinned in samples.csv)",
    )


class ScoringSpec(Strict):
    """What the harness scores the ground station's estimates against (``sim/harness/scoring.py``; the
    station never sees it). The thesis measured its target with the same GPS (thesis 4.1, Table 5.1):
    the GPS error common to the aircraft and the survey cancels in its figures. docs/scoring.md."""

    truth: Literal["true", "gps_survey"] = Field(
        "true",
        description="true: the target's true position; gps_survey: where a GPS receiver of the flown telemetry "
        "model, the aircraft's own (the same error process, correlated as the model says), surveyed it, "
        "averaged over survey_s (a stationary target only). With gps_survey metrics.json's `scoring` block "
        "gives the final errors against both",
    )
    survey_s: float = Field(
        60.0,
        gt=0,
        le=3600,
        description="how long the survey averages the receiver's fixes, s (at its fix rate); 60: a surveyor's "
        "minute on the cloth, a handheld receiver's waypoint averaging of 2005 (removes the white noise, "
        "not the Gauss-Markov error of a correlation time of minutes)",
    )
    survey_lead_s: float = Field(
        0.0,
        ge=0,
        le=36000,
        description="how long before the flight's first fix the survey ended, s; 0: just before launch (the "
        "GPS error most in common, as the thesis's argument assumes)",
    )

    @field_validator("truth", mode="before")
    @classmethod
    def _yaml_true(cls, v):
        return "true" if v is True else v  # bare `true` in YAML is a boolean


class LoggingSpec(Strict):
    recording: bool = True
    image_every_n: int = Field(5, ge=1, description="log every n-th camera image to the recording")
    jpeg_quality: int = Field(75, ge=10, le=100)


class Scenario(Strict):
    name: str = "unnamed"
    description: str = ""
    seed: int = Field(0, ge=0)
    duration_s: float = Field(300.0, gt=0, le=36000)
    home: HomeSpec = HomeSpec()
    aircraft: AircraftSpec = AircraftSpec()
    initial: InitialSpec = InitialSpec()
    wind: WindSpec = WindSpec()
    operator: OperatorSpec = OperatorSpec()
    telemetry: TelemetrySpec = TelemetrySpec()
    camera: CameraSpec = CameraSpec()
    gimbal: GimbalSpec = GimbalSpec()
    detector: DetectorSpec = DetectorSpec()
    tracker: TrackerSpec = TrackerSpec()
    scene: SceneRefSpec = SceneRefSpec()
    mission: MissionSpec = MissionSpec()
    estimators: list[EstimatorSpec] = list(DEFAULT_ESTIMATORS)
    localization: LocalizationSpec = LocalizationSpec()
    scoring: ScoringSpec = ScoringSpec()
    logging: LoggingSpec = LoggingSpec()
    faults: FaultsSpec = FaultsSpec()
    envelope: EnvelopeSpec = EnvelopeSpec()

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("name must not be empty")
        return v

    @model_validator(mode="before")
    @classmethod
    def _renamed_sections(cls, data):
        if isinstance(data, dict):
            if "filters" in data:
                raise ValueError(
                    "section 'filters' is now 'estimators': a list of {name, kind, params} "
                    "(docs/estimators.md); the default is the thesis's four filters"
                )
            m = data.get("mission")
            if isinstance(m, dict) and "center_filter" in m:
                raise ValueError("mission.center_filter is now mission.center_estimator (an estimators entry's name)")
        return data

    @model_validator(mode="after")
    def _estimators_checked(self):
        """Names unique, the centre estimator one of them, and every entry's params accepted by its
        constructor (built once here with the params the run will use), all reported together, so
        that a bad value fails at load (exit 2) rather than at t = 0 of the flight."""
        problems: list[tuple[tuple, str]] = []
        names = [e.name for e in self.estimators]
        if not names:
            problems.append(
                (
                    ("estimators",),
                    "the list is empty; give at least one {name, kind, params} entry, "
                    "or leave 'estimators' out for the thesis's four filters",
                )
            )
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            problems.append((("estimators",), f"names must be unique, {dup} given twice"))
        c = self.mission.center_estimator
        if c != "none" and c not in names:
            close = difflib.get_close_matches(c, names, n=1)
            hint = f"did you mean '{close[0]}'? " if close else ""
            choices = f"one of {', '.join(names)} or none" if names else "none (the estimators list is empty)"
            problems.append(
                (("mission", "center_estimator"), f"{c!r} is not the name of an estimators entry; {hint}choose {choices} (got {c!r})")
            )
        for i, spec in enumerate(self.estimators):
            problems.extend((("estimators", i) + loc, msg) for loc, msg in entry_problems(spec, self.orbit_period_s))
        loc_w = self.localization
        if loc_w.orbit_weighting == "angle" and loc_w.wind != "estimate":
            problems.append(
                (
                    ("localization", "orbit_weighting"),
                    "angle weighting needs the estimated wind: set localization.wind: estimate, or "
                    f"localization.orbit_weighting: time (got angle with localization.wind: {loc_w.wind})",
                )
            )
        heading = self.telemetry.flown_heading_source
        for key in ("yaw_from_bank", "arc_prediction"):  # both act inside the wind estimate's heading correction
            if getattr(loc_w, key) and loc_w.wind != "estimate":
                problems.append(
                    (
                        ("localization", key),
                        f"localization.{key} works only with the estimated wind: set localization.wind: "
                        f"estimate, or localization.{key}: false (got localization.wind: {loc_w.wind})",
                    )
                )
            elif getattr(loc_w, key) and heading != "gps_course":
                problems.append(
                    (
                        ("localization", key),
                        f"localization.{key} acts inside the crab-angle correction of a GPS-course heading, and "
                        f"telemetry.model {self.telemetry.model} reports another heading ({heading}), so it would change "
                        "nothing: report the GPS course (telemetry.heading_source, telemetry.process.heading_source or "
                        f"telemetry.sensors.heading: gps_course), or localization.{key}: false",
                    )
                )
        if not loc_w.registration.enabled:
            if loc_w.registered_pose:
                problems.append((("localization", "registered_pose"), "the registered pose needs localization.registration.enabled: true"))
            problems.extend(
                (("estimators", i, "kind"), f"{e.kind} needs localization.registration.enabled: true (registered fixes)")
                for i, e in enumerate(self.estimators)
                if e.kind == "map_registration"
            )
        if problems:
            raise KeyedProblems(problems)
        return self

    @model_validator(mode="after")
    def _survey_of_a_stationary_target(self):
        if self.scoring.truth == "gps_survey" and self.scene.target.motion.kind != "stationary":
            raise KeyedProblems(
                [
                    (
                        ("scoring", "truth"),
                        (
                            f"gps_survey surveys a stationary target before the flight; this one moves "
                            f"(scene.target.motion.kind {self.scene.target.motion.kind}): score it against "
                            "scoring.truth: true"
                        ),
                    )
                ]
            )
        return self

    @model_validator(mode="after")
    def _rejection_knows_the_wind(self):
        if self.mission.reject_crosswind_deg is not None and self.operator.wind_forecast is None and self.localization.wind != "estimate":
            raise KeyedProblems(
                [
                    (
                        ("mission", "reject_crosswind_deg"),
                        (
                            "crosswind rejection needs a wind the ground station knows: give operator.wind_forecast "
                            "{speed_mps, from_deg} (what the operator was told; the true wind never reaches the station) "
                            "or localization.wind: estimate"
                        ),
                    )
                ]
            )
        return self

    @model_validator(mode="after")
    def _sensor_rates_within_fdm(self):
        """A simulated sensor samples the FDM state at most once per FDM step: a faster rate would be
        flown at the FDM's while its noise is scaled for its own."""
        if self.telemetry.model != "sensors":
            return self
        fdm, suite = self.aircraft.fdm_rate_hz, self.telemetry.sensors.sensors
        problems = [
            (("telemetry", "sensors", "sensors", name, "rate_hz"),
             f"{name} at {getattr(suite, name).rate_hz:g} Hz is faster than aircraft.fdm_rate_hz ({fdm:g} Hz), "
             f"which it samples; use at most {fdm:g} Hz, or raise aircraft.fdm_rate_hz")
            for name in ("gyro", "accel", "gps", "pitot", "baro", "magnetometer")
            if getattr(suite, name).rate_hz > fdm
        ]  # aligned by hand # fmt: skip
        if problems:
            raise KeyedProblems(problems)
        return self

    @model_validator(mode="after")
    def _geolocator_named(self):
        loc = self.localization
        if loc.geolocator is not None and ":" not in loc.geolocator:
            raise KeyedProblems(
                [
                    (
                        ("localization", "geolocator"),
                        (
                            f"{loc.geolocator!r} is not package.module:Class; the built-in geolocators are chosen by "
                            "localization.ground (flat, terrain), a geolocator of your own is named as package.module:Class"
                        ),
                    )
                ]
            )
        if loc.geolocator is None and loc.geolocator_params:
            raise KeyedProblems(
                [
                    (
                        ("localization", "geolocator_params"),
                        (
                            "geolocator_params are for a geolocator of your own: give localization.geolocator "
                            "(package.module:Class), or leave geolocator_params out"
                        ),
                    )
                ]
            )
        return self

    @model_validator(mode="after")
    def _one_target_guess(self):
        if self.operator.target_guess_ne_m is not None and any(self.mission.orbit.initial_guess_error_m):
            raise KeyedProblems(
                [
                    (
                        ("operator", "target_guess_ne_m"),
                        (
                            "give the operator's first guess once: operator.target_guess_ne_m (a position) or "
                            "mission.orbit.initial_guess_error_m (an offset from the truth), not both"
                        ),
                    )
                ]
            )
        return self

    @model_validator(mode="after")
    def _rates_divide_fdm(self):
        fdm = self.aircraft.fdm_rate_hz
        for key, hz in (("telemetry.rate_hz", self.telemetry.rate_hz), ("camera.rate_hz", self.camera.rate_hz)):
            if not L.divides(fdm, hz):
                raise ValueError(f"{key} ({hz} Hz) must divide aircraft.fdm_rate_hz ({fdm} Hz); choose e.g. {L.divisors_hint(fdm, hz)}")
        return self

    @property
    def orbit_period_s(self) -> float:
        return 2.0 * math.pi * self.mission.orbit.radius_m / self.mission.airspeed_mps


# --- loading -------------------------------------------------------------------------


def resolve_scenario_path(name: str | Path, relative_to: Path | None = None) -> Path:
    """A path as given, else relative to the naming file, else ``scenarios/NAME(.yaml)``."""
    p = Path(name)
    candidates = [p]
    if relative_to is not None and not p.is_absolute():
        candidates.append(relative_to.parent / p)
    candidates += [SCENARIO_DIR / p, SCENARIO_DIR / f"{p}.yaml"]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    names = sorted(f.stem for f in SCENARIO_DIR.glob("*.yaml"))
    if p.is_dir():
        raise FileNotFoundError(
            f"scenario {str(name)!r} is a folder, not a scenario file; give a .yaml file "
            f"(a run folder's scenario.yaml, say) or a shipped name: {', '.join(names)}"
        )
    import difflib

    close = difflib.get_close_matches(p.stem, names, n=3, cutoff=0.6) if p.suffix in ("", ".yaml", ".yml") else []
    hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    raise FileNotFoundError(f"scenario file {str(name)!r} not found{hint} (shipped scenarios: {', '.join(names)})")


def load_raw(path: Path, _chain: tuple[Path, ...] = ()) -> dict:
    """The merged mapping of ``path`` and its ``base:`` chain (child keys win)."""
    if path in _chain:
        raise UavlocInputError(f"{path}: 'base' chain loops: {' -> '.join(map(str, _chain + (path,)))}")
    data = read_yaml_mapping(path)
    _resolve_scene_file(path, data)
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str) or not base.strip():
        raise UavlocInputError(
            f"{path}: key 'base': must be one scenario file name or path (text), e.g. 'base: thesis_orbit.yaml'; got {base!r}"
        )
    try:
        base_path = resolve_scenario_path(base, relative_to=path)
    except FileNotFoundError as exc:
        raise UavlocInputError(f"{path}: key 'base': {exc}") from exc
    return deep_merge(load_raw(base_path, _chain + (path,)), data)


def _resolve_scene_file(path: Path, data: dict) -> None:
    """``scene.file`` given relative to the scenario file (like ``base:``) becomes absolute; a bare
    name (``flat_field``) found nowhere there stays a name for ``scenes/``."""
    scene = data.get("scene")
    f = scene.get("file") if isinstance(scene, dict) else None
    if isinstance(f, str) and f.strip() and not Path(f).is_absolute():
        cand = path.parent / f
        if cand.is_file():
            scene["file"] = str(cand.resolve())
        elif (Path(f).parent != Path(".") or Path(f).suffix in (".yaml", ".yml")) and not Path(f).is_file():
            if not (SCENE_DIR / Path(f).name).is_file():
                raise UavlocInputError(
                    f"{path}: key 'scene.file': {f!r} not found (looked for {cand}, relative to the scenario file, and in scenes/)"
                )


def apply_override(data: dict, assignment: str) -> dict:
    """Apply one ``key.path=value`` (value parsed as YAML) to a nested mapping."""
    if "=" not in assignment:
        raise UavlocInputError(f"--set {assignment!r}: expected key.path=value, e.g. wind.steady.speed_mps=3")
    key, _, raw = assignment.partition("=")
    parts = [p for p in key.strip().split(".") if p]
    if not parts:
        raise UavlocInputError(f"--set {assignment!r}: empty key")
    value = parse_yaml_value(raw, f"--set {assignment!r}")
    out = deep_merge(data, {})
    node = out
    for p in parts[:-1]:
        child = node.get(p)
        node[p] = dict(child) if isinstance(child, dict) else {}
        node = node[p]
    node[parts[-1]] = value
    return out


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Read, merge (``base:``), override (``key.path=value``) and validate a scenario."""
    resolved = resolve_scenario_path(path)
    data = load_raw(resolved)
    for assignment in overrides:
        data = apply_override(data, assignment)
    data.setdefault("name", resolved.stem)
    source = str(resolved) + (f" (with overrides {', '.join(overrides)})" if overrides else "")
    try:
        scn = Scenario.model_validate(data)
    except ValidationError as exc:
        raise UavlocInputError(format_validation(source, exc, Scenario)) from None
    # a key the user sets (an override: --set, a swept key) must be read by the flown model; a file's own
    # keys are not checked (a run folder's scenario.yaml writes every key out, inherited ones included)
    keys = [a.partition("=")[0].strip() for a in overrides]
    check_keys_read(scn, keys, source)
    return scn


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    return s.model_dump(mode="json")


def reference_markdown() -> str:
    """Markdown table of every scenario key with its type, default and description (docs/scenarios.md)."""
    rows: list[str] = []

    def walk(model: type[BaseModel], prefix: str, defaults: BaseModel | None) -> None:
        # ``defaults``: the instance the parent holds by default, so that a sub-model's defaults set by
        # its parent (the gyro's noise in the sensor suite, say) are the ones shown
        for name, f in model.model_fields.items():
            ann = f.annotation
            key = f"{prefix}{name}"
            value = getattr(defaults, name) if defaults is not None else f.default
            sub = [a for a in (ann, *get_args(ann)) if isinstance(a, type) and issubclass(a, BaseModel)]
            if sub and get_origin(ann) is not list:
                walk(sub[0], key + ".", value if isinstance(value, BaseModel) else None)
                continue
            rows.append(key_row(key, f, value))

    walk(Scenario, "", Scenario())
    head = [
        "# Scenario keys",
        "",
        "Generated from `sim/config/scenario.py` (`python -c 'import sim.config.scenario as s; print(s.reference_markdown())'`);",
        "a test keeps this file in step with the schema. Units are in the key names. A scenario may",
        "start with `base: other.yaml` and override any key; `uavloc run --set key.path=value` overrides",
        "one key from the command line. Unknown keys, wrong types and out-of-range values are errors",
        "that name the file and the key path.",
        "",
        "| key | type | default | limits | meaning |",
        "|---|---|---|---|---|",
    ]
    return "\n".join(head + rows) + "\n"
