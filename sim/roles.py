"""The roles of the closed loop: one ``typing.Protocol`` each, optional hooks included.

:func:`sim.loop.simulate` calls only what these declare (no ``getattr``/``hasattr`` probing),
and every implementation passes the shared conformance test of its role
(``tests/test_roles.py``). A hook that a kind of component does not need is still there, as a
no-op or a ``False`` flag, so a new implementation sees the whole contract in one place.

The flight system:

| role | implementations |
|---|---|
| :class:`Vehicle` | ``sim.vehicle.base.XmlAutopilotedAircraft`` (default), ``AutopilotedAircraft`` |
| :class:`Gimbal` | ``sim.sensors.gimbal.Gimbal`` |
| :class:`TelemetrySource` | ``sim.sensors.telemetry.TelemetryModel``, ``sim.sensors.sensor_telemetry.ProcessTelemetry`` / |
| | ``SensorTelemetry``, ``sim.sensors.faults.GpsOutageTelemetry`` |
| :class:`Camera` | ``sim.sensors.rendered_camera.RenderedCamera``, ``sim.sensors.analytic_camera.AnalyticCamera`` |
| :class:`VideoLink` | ``sim.sensors.video_link.VideoLink``, ``sim.sensors.faults.FaultyLink`` |
| :class:`Detector` | ``sim.ground.detector.ColourDetector`` / ``PassThroughDetector``, ``sim.sensors.faults.FaultyDetector`` |
| :class:`Geolocator` | ``sim.ground.geolocator.FlatGeolocator`` / ``TerrainGeolocator`` |
| :class:`Registrar` | ``sim.ground.registrar.MapRegistrar`` |
| :class:`Estimator` | ``localization/estimators/`` (built-in kinds and plug-ins) |
| :class:`Station` | ``sim.ground.station.GroundStation`` |
| :class:`Mission` | ``sim.ground.mission.Mission`` |

The harness:

| role | implementations |
|---|---|
| :class:`Scorer` | ``sim.harness.scoring.Scoring`` |
| :class:`Recorder` | ``sim.output.recording.Recorder``, ``sim.output.output_worker.RemoteRecorder``, ``sim.output.base.NullRecorder`` |
| :class:`Monitor` | ``sim.vehicle.envelope.EnvelopeMonitor`` |
| :class:`Faults` | ``sim.sensors.faults.FaultSet`` |

Times are simulation seconds, positions NED metres, angles radians (``docs/frames.md``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, Mapping, Optional, Protocol, Sized, runtime_checkable

import numpy as np

from localization.estimators.base import Estimator

if TYPE_CHECKING:  # the data the roles pass (imported for the annotations only: no import cycle)
    from localization.geometry import Geolocation
    from sim.ground.station import FrameReport
    from sim.harness.sample import Sample
    from sim.sensors.base import Frame
    from sim.sensors.telemetry import TelemetryRecord

__all__ = [
    "Camera", "Detector", "Estimator", "Faults", "Geolocator", "Gimbal", "Mission", "Monitor", "Recorder", "Registrar", "ROLES",
    "Scorer", "Station", "TelemetrySource", "Vehicle", "VideoLink",
]  # one list # fmt: skip

Event = tuple[float, str]  # (t_s, text): a line of the run's event log


@runtime_checkable
class Vehicle(Protocol):
    """The aircraft with its autopilot. ``step(guidance)`` advances by ``dt_s`` and returns the true
    state (``t_s, pos_ned_m, vel_ned_mps, euler_rad, omega_body_rps, accel_body_mps2, airspeed_mps,
    course_rad, wind_ned_mps, altitude_m``), asking ``guidance(state)`` whenever its autopilot ticks."""

    @property
    def dt_s(self) -> float: ...

    @property
    def state(self) -> Any: ...

    def step(self, guidance: Callable[[Any], Any]) -> Any: ...

    def close(self) -> None: ...


@runtime_checkable
class Gimbal(Protocol):
    """The two-axis servos: ``command(az, el)`` (rad), integrated ``advance_steps(n, dt_s)`` lazily;
    ``actual_rad`` and ``commanded_rad`` are (2,) (az, el)."""

    @property
    def actual_rad(self) -> np.ndarray: ...

    @property
    def commanded_rad(self) -> np.ndarray: ...

    def command(self, az_rad: float, el_rad: float) -> None: ...

    def advance_steps(self, n_steps: int, dt_s: float) -> Any: ...


@runtime_checkable
class TelemetrySource(Protocol):
    """The true state -> what the ground station receives. ``sample(state, gimbal_cmd_rad)`` at the
    telemetry rate; ``step(state)`` at every FDM step, called only when ``wants_every_state`` (a
    sensor-level model integrating its IMU)."""

    @property
    def wants_every_state(self) -> bool: ...

    def step(self, state: Any) -> None: ...

    def sample(self, state: Any, gimbal_cmd_rad: np.ndarray) -> TelemetryRecord: ...


@runtime_checkable
class Camera(Protocol):
    """Captures one frame of the TRUE pose with the ACTUAL gimbal angles.

    - ``kind``: metrics.json's ``camera`` ("rendered", "analytic");
    - ``defers_readback``: :meth:`capture` only starts the image, :meth:`resolve` finishes it when
      the frame arrives (the rasteriser works while the loop flies on); else ``resolve`` is the
      identity and is never called;
    - :meth:`start_run`: the loop is about to fly (a rendered camera starts deferring its readbacks),
      with which images the recording will store (``stores_image(ahead)``) and how many frames are
      in flight (``frames_ahead()``);
    - ``dropped``: frames its own honesty checks dropped, by cause; :meth:`drain_events`: its events."""

    @property
    def kind(self) -> str: ...

    @property
    def defers_readback(self) -> bool: ...

    @property
    def dropped(self) -> Mapping[str, int]: ...

    def capture(self, t_s: float, state: Any, gimbal_actual_rad: np.ndarray) -> Frame: ...

    def resolve(self, frame: Frame) -> Frame: ...

    def start_run(self, stores_image: Callable[[int], bool], frames_ahead: Callable[[], int]) -> None: ...

    def drain_events(self) -> list[Event]: ...

    def close(self) -> None: ...


@runtime_checkable
class VideoLink(Protocol):
    """Frames and telemetry in; ``arrivals(t_s)``: (frame, paired telemetry) once a frame's latency has
    elapsed. ``in_flight``: the frames sent and not yet arrived (the loop skips ``arrivals`` while empty)."""

    @property
    def in_flight(self) -> Sized: ...

    def telemetry(self, record: TelemetryRecord) -> None: ...

    def send(self, frame: Frame) -> None: ...

    def arrivals(self, t_s: float) -> list[tuple[Frame, TelemetryRecord]]: ...


@runtime_checkable
class Detector(Protocol):
    """``detect(frame, prior_xy)`` -> (2,) pixel or None; ``prior_xy`` is the last detection (or None)."""

    def detect(self, frame: Frame, prior_xy: Optional[np.ndarray] = None) -> Optional[np.ndarray]: ...


@runtime_checkable
class Geolocator(Protocol):
    """``locate(pixel_xy, tel)`` -> one-row :class:`Geolocation`; ``on_ground(ne_m)`` -> (3,) the point
    on the ground it knows; ``reports_down``: its points carry their own height (``est_down_m``)."""

    @property
    def reports_down(self) -> bool: ...

    def locate(self, pixel_xy: np.ndarray, tel: TelemetryRecord) -> Geolocation: ...

    def on_ground(self, ne_m: Any) -> np.ndarray: ...


@runtime_checkable
class Registrar(Protocol):
    """``register(frame, tel, pixel_xy)`` -> the map registration's outcome
    (:class:`sim.ground.registrar.RegistrationOutcome`), or None when none is due or the frame has no
    image; ``summary()`` -> its counts (tried, ok, failures by reason); ``cfg.hold_s``: how long a
    registered pose's correction is kept."""

    @property
    def cfg(self) -> Any: ...

    def register(self, frame: Frame, tel: TelemetryRecord, pixel_xy: Optional[np.ndarray]) -> Any: ...

    def summary(self) -> dict: ...


@runtime_checkable
class Station(Protocol):
    """The ground station: ``process`` each arriving frame with its telemetry into a
    :class:`FrameReport`; ``start()`` points the gimbal before the first frame."""

    @property
    def estimators(self) -> Mapping[str, Estimator]: ...

    @property
    def detections(self) -> int: ...

    @property
    def first_sample_t_s(self) -> Optional[float]: ...

    def start(self) -> None: ...

    def process(self, t_s: float, frame: Frame, tel: TelemetryRecord) -> FrameReport: ...

    def drain_events(self) -> list[Event]: ...

    def registration_summary(self) -> dict: ...


@runtime_checkable
class Mission(Protocol):
    """Modes and guidance: ``guidance_command(state)`` for the Python autopilot (``active_guidance`` and
    ``guidance_token`` for one that flies the guidance itself), ``orbit_radius_error(state)`` once
    settled, ``finished``: a termination reason or None."""

    @property
    def mode(self) -> str: ...

    @property
    def finished(self) -> Optional[str]: ...

    @property
    def orbit_center_ne_m(self) -> Optional[np.ndarray]: ...

    def guidance_command(self, state: Any) -> Any: ...

    def poll_events(self) -> list[Event]: ...

    def orbit_radius_error(self, state: Any) -> Optional[float]: ...


@runtime_checkable
class Scorer(Protocol):
    """The harness's side of a frame: the station's report against the truth (the samples.csv row of a
    detection, or None) and what the recording shows of it. ``truths``: every truth of the run by name
    (``"true"``, ``"gps_survey"``: (3,) NED m, or None), ``truth``: the name of the one scored against."""

    truths: dict
    truth: str

    def frame(self, frame: Frame, report: FrameReport) -> Optional[Sample]: ...

    def truth_at(self, t_s: float) -> np.ndarray: ...


@runtime_checkable
class Recorder(Protocol):
    """What the loop and the scoring log. ``active`` False: the loop skips building what only a
    recording needs (a :class:`sim.output.base.NullRecorder`)."""

    @property
    def active(self) -> bool: ...

    def log_scene(self, scene: Any, target_truth_ned_m: Any, home_lat_lon_alt: Any = None) -> None: ...

    def log_uav(
        self, t_s: float, pos_ned_m: Any, R_ned_from_body: Any, airspeed_mps: float, altitude_m: float, wind_ned_mps: Any
    ) -> None: ...

    def log_gimbal(self, t_s: float, commanded_rad: Any, actual_rad: Any) -> None: ...

    def log_target_motion(self, track_ned_m: Any) -> None: ...

    def log_target(self, t_s: float, truth_ned_m: Any) -> None: ...

    def log_camera(
        self, t_s: float, pos_cam_ned_m: Any, R_ned_from_cam_thesis: Any, intrinsics: Any, image_rgb: Any = None, detection_xy: Any = None
    ) -> None: ...

    def log_estimates(
        self,
        t_s: float,
        raw_ned_m: Any,
        lam_m: Any,
        estimates: Mapping[str, Any],
        errors_m: Mapping[str, float],
        *,
        used: bool = True,
        covariances: Any = None,
    ) -> None: ...

    def log_orbit(self, t_s: float, center_ne_m: Any, radius_m: float, altitude_m: float) -> None: ...

    def log_event(self, t_s: float, text: str, level: str = "INFO") -> None: ...

    def stores_image(self, ahead: int = 0) -> bool: ...

    def close(self) -> None: ...


@runtime_checkable
class Monitor(Protocol):
    """The envelope monitor: a termination reason for a state the flight must not go on from, or None."""

    def check(self, t_s: float, state: Any, orbit_radius_error_m: Optional[float] = None) -> Optional[str]: ...


@runtime_checkable
class Faults(Protocol):
    """The faults switched on: their events as they happen, and the run's summary (counts)."""

    def drain_events(self) -> list[Event]: ...

    def summary(self) -> dict: ...


# role name -> protocol: what the conformance test walks
ROLES: dict[str, type] = {
    "vehicle": Vehicle, "gimbal": Gimbal, "telemetry": TelemetrySource, "camera": Camera, "link": VideoLink,
    "detector": Detector, "geolocator": Geolocator, "estimator": Estimator, "station": Station, "mission": Mission, "registrar": Registrar,
    "scoring": Scorer, "recorder": Recorder, "monitor": Monitor, "faults": Faults,
}  # one table # fmt: skip
