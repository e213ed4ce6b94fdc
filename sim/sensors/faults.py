"""Scheduled faults as wrappers around the loop's components.

Each wrapper has the methods of what it wraps (so :func:`sim.loop.simulate`
is unchanged), counts what it did in ``counts: dict[str, int]`` and appends
``(t_s, text)`` to ``events`` (window starts and ends, outage summaries) for
the loop to drain with :meth:`drain_events`. Random faults draw from a seeded
``numpy.random.Generator`` a fixed number of numbers per call, whether or not
the fault fires, so changing a probability never shifts the rest of the stream;
windowed faults happen in ``{start_s, duration_s}`` windows of sim time.

| fault | wrapper | wraps |
|---|---|---|
| detection drop-outs, false blobs | :class:`FaultyDetector` | the station's Detector (``detect``) |
| GPS outage, dead reckoning | :class:`GpsOutage` (+ :class:`GpsOutageTelemetry` for :class:`~sim.sensors.telemetry.TelemetryModel`) | the TelemetrySource |
| telemetry lost / duplicated, frames dropped | :class:`FaultyLink` | the VideoLink (``telemetry``, ``send``) |
| gimbal at a limit | :class:`GimbalLimit` | the station's gimbal command function ``(t_s, (az, el))`` |

:class:`FaultWrappers` makes the wrappers of a :class:`FaultsConfig` (the scenario's ``faults:``
section, converted by :func:`sim.world.build`) around each part BEFORE that part is built into
the loop (the station gets the wrapped detector and gimbal command function, the telemetry model
its :class:`GpsOutage` or its wrapper); nothing is patched after it is built. Its ``fault_set``
is the run's :class:`FaultSet`.
Occlusion by scene objects is always modelled (the rendered camera sees what is in front; the analytic
camera ray-casts the scene and counts the frames as ``frames_occluded``, with events): it is not a
fault wrapper.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from localization.geometry import wrap_pi

__all__ = [
    "DetectionFaultsConfig",
    "FaultSet",
    "FaultWrappers",
    "FaultsConfig",
    "FaultyDetector",
    "FaultyLink",
    "GimbalFaultsConfig",
    "GimbalLimit",
    "GpsFaultsConfig",
    "GpsOutage",
    "GpsOutageTelemetry",
    "TelemetryLinkFaultsConfig",
    "VideoLinkFaultsConfig",
    "WindowConfig",
    "Windows",
]


# --- what the wrappers read of the scenario's faults: section (the schema validates and documents it) ---


@dataclass(frozen=True)
class WindowConfig:
    """A sim-time interval [start_s, start_s + duration_s)."""

    start_s: float
    duration_s: float


@dataclass(frozen=True)
class DetectionFaultsConfig:
    drop_probability_per_frame: float
    drop_windows_s: tuple[WindowConfig, ...]
    false_blob_probability_per_frame: float


@dataclass(frozen=True)
class GpsFaultsConfig:
    outage_windows_s: tuple[WindowConfig, ...]


@dataclass(frozen=True)
class TelemetryLinkFaultsConfig:
    lost_probability_per_record: float
    duplicated_probability_per_record: float


@dataclass(frozen=True)
class VideoLinkFaultsConfig:
    frame_drop_probability_per_frame: float
    frame_drop_windows_s: tuple[WindowConfig, ...]


@dataclass(frozen=True)
class GimbalFaultsConfig:
    limit_windows_s: tuple[WindowConfig, ...]
    az_limits_deg: tuple[float, float]
    el_limits_deg: tuple[float, float]


@dataclass(frozen=True)
class FaultsConfig:
    """All scheduled faults of a run (made by :func:`sim.world.build` from ``faults:``)."""

    detection: DetectionFaultsConfig
    gps: GpsFaultsConfig
    telemetry_link: TelemetryLinkFaultsConfig
    video_link: VideoLinkFaultsConfig
    gimbal: GimbalFaultsConfig


class Windows:
    """Sim-time windows [start, start + duration); from :class:`WindowConfig`s or ``(start_s, duration_s)`` pairs."""

    def __init__(self, windows=()):
        pairs = []
        for w in windows:
            start, dur = (w.start_s, w.duration_s) if hasattr(w, "start_s") else w
            if not (float(start) >= 0.0 and float(dur) > 0.0 and math.isfinite(start) and math.isfinite(dur)):
                raise ValueError(f"a window needs start_s >= 0 and duration_s > 0, got ({start}, {dur})")
            pairs.append((float(start), float(start) + float(dur)))
        self.spans = sorted(pairs)

    def index(self, t_s: float) -> int | None:
        """Index of the window holding ``t_s``, or None."""
        for i, (a, b) in enumerate(self.spans):
            if a - 1e-9 <= t_s < b - 1e-9:
                return i
        return None

    def __bool__(self) -> bool:
        return bool(self.spans)


class _Fault:
    """Counts, events, and start/end events of the windows as time passes."""

    def __init__(self, name: str):
        self.name = name
        self.counts: dict[str, int] = {}
        self.events: list[tuple[float, str]] = []
        self._open: dict[str, int | None] = {}

    def _count(self, key: str, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n

    def _event(self, t_s: float, text: str) -> None:
        self.events.append((float(t_s), f"fault: {text}"))

    def _in_window(self, label: str, windows: Windows, t_s: float) -> bool:
        """Whether ``t_s`` is in one of ``windows``; logs and counts each window's start and end."""
        i = windows.index(t_s)
        was = self._open.get(label)
        if i != was:
            if was is not None:
                a, b = windows.spans[was]
                self._event(t_s, f"{label} window {a:g}-{b:g} s ended")
                self._on_window_end(label, t_s)
            if i is not None:
                a, b = windows.spans[i]
                self._event(t_s, f"{label} window {a:g}-{b:g} s started")
                self._count(f"{label}_windows")
            self._open[label] = i
        return i is not None

    def _on_window_end(self, label: str, t_s: float) -> None:
        pass

    def drain_events(self) -> list[tuple[float, str]]:
        out, self.events = self.events, []
        return out


class FaultyDetector(_Fault):
    """Detector with drop-outs (returns None) and false blobs (a uniformly random pixel in the image).

    Per frame it draws 4 uniforms: drop-out, false blob, pixel x, pixel y. A frame
    inside ``drop_windows`` or with draw < ``drop_probability`` gives None; else with
    draw < ``false_blob_probability`` the pixel is random. The inner detector is
    always called (so its own state and cost are as without the fault). Counts:
    ``frames_dropped_out`` (every frame in a drop-out), ``detections_dropped``
    (those where the inner detector had found the target), ``false_blobs``,
    ``detection_drop_windows``.
    """

    def __init__(
        self,
        inner,
        rng: np.random.Generator,
        *,
        width_px: int,
        height_px: int,
        drop_probability: float = 0.0,
        drop_windows=(),
        false_blob_probability: float = 0.0,
    ):
        super().__init__("detection")
        for name, p in (("drop_probability", drop_probability), ("false_blob_probability", false_blob_probability)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {p}")
        self.inner = inner
        self.rng = rng
        self.width_px, self.height_px = int(width_px), int(height_px)
        self.drop_probability = float(drop_probability)
        self.drop_windows = Windows(drop_windows)
        self.false_blob_probability = float(false_blob_probability)

    def detect(self, frame, prior_xy=None):
        t = float(frame.capture_t_s)
        u = self.rng.random(4)
        pixel = self.inner.detect(frame, prior_xy)
        if self._in_window("detection_drop", self.drop_windows, t) or u[0] < self.drop_probability:
            self._count("frames_dropped_out")
            if pixel is not None:
                self._count("detections_dropped")
            return None
        if u[1] < self.false_blob_probability:
            self._count("false_blobs")
            return np.array([u[2] * (self.width_px - 1), u[3] * (self.height_px - 1)])
        return pixel

    def __getattr__(self, name):
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


class GpsOutage(_Fault):
    """GPS outages in ``windows``: no fix is used inside one; the telemetry dead-reckons.

    Telemetry models with built-in support (:class:`~sim.sensors.sensor_telemetry.ProcessTelemetry`,
    :class:`~sim.sensors.sensor_telemetry.SensorTelemetry`, attribute ``gps_outage``) ask
    :meth:`gps_blocked` at each fix and report :meth:`dead_reckoning` at each record;
    others are wrapped in :class:`GpsOutageTelemetry`. Counts: ``gps_outage_windows``,
    ``gps_fixes_lost``, ``gps_dead_reckoned_records``; each window's end event gives
    the largest horizontal dead-reckoning error (m) against the truth, also kept in
    ``max_dead_reckoning_error_m``.
    """

    def __init__(self, windows=()):
        super().__init__("gps")
        self.windows = Windows(windows)
        self.max_dead_reckoning_error_m = 0.0
        self._window_max_m = 0.0

    def active(self, t_s: float) -> bool:
        return self._in_window("gps_outage", self.windows, float(t_s))

    def gps_blocked(self, t_s: float) -> bool:
        """True (and counted as a lost fix) when a fix at ``t_s`` falls in an outage."""
        if self.active(t_s):
            self._count("gps_fixes_lost")
            return True
        return False

    def dead_reckoning(self, t_s: float, err_m: float) -> None:
        """A record at ``t_s`` was dead-reckoned with horizontal error ``err_m`` (m) against the truth."""
        self._count("gps_dead_reckoned_records")
        if math.isfinite(err_m):
            self._window_max_m = max(self._window_max_m, err_m)
            self.max_dead_reckoning_error_m = max(self.max_dead_reckoning_error_m, err_m)

    def _on_window_end(self, label: str, t_s: float) -> None:
        self._event(t_s, f"GPS back; largest dead-reckoning error {self._window_max_m:.1f} m")
        self._window_max_m = 0.0


class GpsOutageTelemetry:
    """Wraps a TelemetrySource without built-in outages (today's :class:`~sim.sensors.telemetry.TelemetryModel`).

    Inside an outage the record's north/east is the last good record's plus the
    last fix velocity times the time since (the velocity from the inner's
    ``last_fix_velocity_ne_mps``, or TelemetryModel's fix velocity); the course
    is the last good course propagated with the first-order yaw rate
    (q sin(phi) + r cos(phi)) / cos(theta) of the state, as TelemetryModel
    predicts between fixes; with ``heading_source: gps_course`` the heading is
    that course too; the fix fields (``gps_vel_ne_mps``, ``gps_fix_t_s``, ``gps_fix_ne_m``) stay
    the last good record's, so no fix of the outage reaches the station's wind estimate. The inner
    model is still sampled every record, so its random stream (and every record after the outage)
    is as without it.
    ``step`` and other attributes pass through to the inner source.
    """

    def __init__(self, inner, outage: GpsOutage):
        self.inner = inner
        self.outage = outage
        self._good = None  # last record outside an outage
        self._vel = np.zeros(2)
        self._course = 0.0
        self._t_prev: float | None = None

    def _inner_velocity(self) -> np.ndarray:
        v = getattr(self.inner, "last_fix_velocity_ne_mps", None)
        if v is None:
            v = getattr(self.inner, "_fix_vel_ne_mps", np.zeros(2))
        return np.asarray(v, float).copy()

    def sample(self, state, gimbal_cmd_rad):
        rec = self.inner.sample(state, gimbal_cmd_rad)
        t = float(rec.t_s)
        if not self.outage.active(t) or self._good is None:
            self._good, self._vel, self._course, self._t_prev = rec, self._inner_velocity(), rec.course_rad, t
            return rec
        if getattr(self.inner, "_fix_t_s", None) == t:
            self.outage.gps_blocked(t)  # the inner model took a fix that never arrived
        phi, theta = float(state.euler_rad[0]), float(state.euler_rad[1])
        q, r = float(state.omega_body_rps[1]), float(state.omega_body_rps[2])
        self._course += (q * math.sin(phi) + r * math.cos(phi)) / max(math.cos(theta), 1e-3) * (t - self._t_prev)
        self._t_prev = t
        course = wrap_pi(self._course)
        ne = np.asarray(self._good.pos_ned_m[:2], float) + self._vel * (t - self._good.t_s)
        self.outage.dead_reckoning(t, float(np.hypot(*(ne - np.asarray(state.pos_ned_m[:2], float)))))
        att = np.asarray(rec.att_rad, float).copy()
        cfg = getattr(self.inner, "cfg", None)
        if getattr(cfg, "heading_source", None) == "gps_course":
            att[2] = course
        g = self._good  # the fix the dead reckoning runs from: no fix of the outage reaches the station (its wind estimate)
        return dataclasses.replace(
            rec,
            pos_ned_m=np.array([ne[0], ne[1], rec.pos_ned_m[2]]),
            att_rad=att,
            course_rad=course,
            gps_vel_ne_mps=np.asarray(g.gps_vel_ne_mps, float).copy(),
            gps_fix_t_s=g.gps_fix_t_s,
            gps_fix_ne_m=np.asarray(g.gps_fix_ne_m, float).copy(),
        )

    def __getattr__(self, name):
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


class FaultyLink(_Fault):
    """VideoLink with telemetry records lost or duplicated and frames dropped.

    ``telemetry(record)``: one uniform u per record; u < ``lost_probability``: not
    delivered; else u < lost + ``duplicated_probability``: the previous delivered
    record is delivered again instead. The first record is always delivered (the
    ground station needs one to pair frames with). ``send(frame)``: one uniform
    per frame; a frame inside ``frame_drop_windows`` or with u < ``frame_drop_probability``
    never arrives. Counts: ``telemetry_lost``, ``telemetry_duplicated``,
    ``frames_dropped``, ``frame_drop_windows``.
    """

    def __init__(
        self,
        inner,
        rng: np.random.Generator,
        *,
        lost_probability: float = 0.0,
        duplicated_probability: float = 0.0,
        frame_drop_probability: float = 0.0,
        frame_drop_windows=(),
    ):
        super().__init__("link")
        ps = (lost_probability, duplicated_probability, frame_drop_probability)
        if not all(0.0 <= p <= 1.0 for p in ps) or lost_probability + duplicated_probability > 1.0:
            raise ValueError(f"probabilities must be in [0, 1] (lost + duplicated <= 1), got {ps}")
        self.inner = inner
        self.rng = rng
        self.lost_probability = float(lost_probability)
        self.duplicated_probability = float(duplicated_probability)
        self.frame_drop_probability = float(frame_drop_probability)
        self.frame_drop_windows = Windows(frame_drop_windows)
        self._prev = None

    def telemetry(self, record) -> None:
        u = float(self.rng.random())
        if self._prev is not None:
            if u < self.lost_probability:
                self._count("telemetry_lost")
                return
            if u < self.lost_probability + self.duplicated_probability:
                self._count("telemetry_duplicated")
                self.inner.telemetry(self._prev)
                return
        self.inner.telemetry(record)
        self._prev = record

    def send(self, frame) -> None:
        u = float(self.rng.random())
        if self._in_window("frame_drop", self.frame_drop_windows, float(frame.capture_t_s)) or u < self.frame_drop_probability:
            self._count("frames_dropped")
            return
        self.inner.send(frame)

    def arrivals(self, t_s: float) -> list:
        return self.inner.arrivals(t_s)

    def __getattr__(self, name):
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


class GimbalLimit(_Fault):
    """Gimbal command function ``(t_s, (az, el)) -> None`` whose commands are clamped into
    ``az_limits_deg`` x ``el_limits_deg`` during ``windows`` (the gimbal at a limit / stuck).

    The station's :class:`~sim.ground.station.SettleMonitor` still sees the unclamped
    command (it predicts slews of the command it sent); telemetry reports the clamped
    one (``gimbal.commanded_rad``). Counts: ``gimbal_commands_clamped``, ``gimbal_limit_windows``.
    """

    def __init__(self, inner: Callable, *, windows=(), az_limits_deg=(-180.0, 180.0), el_limits_deg=(-10.0, 100.0)):
        super().__init__("gimbal")
        self.inner = inner
        self.windows = Windows(windows)
        self._lo = np.radians([az_limits_deg[0], el_limits_deg[0]])
        self._hi = np.radians([az_limits_deg[1], el_limits_deg[1]])
        if not np.all(self._lo <= self._hi):
            raise ValueError(f"limits must be (low, high) with low <= high, got {az_limits_deg}, {el_limits_deg}")

    def __call__(self, t_s: float, cmd) -> None:
        cmd = np.asarray(cmd, float)
        if self._in_window("gimbal_limit", self.windows, float(t_s)):
            clamped = np.clip(cmd, self._lo, self._hi)
            if not np.array_equal(clamped, cmd):
                self._count("gimbal_commands_clamped")
            cmd = clamped
        self.inner(t_s, cmd)


class FaultSet:
    """The fault wrappers of a run: merged ``counts`` and ``drain_events()`` (time order)."""

    def __init__(self, faults=()):
        self.faults: list[_Fault] = list(faults)

    @property
    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for f in self.faults:
            for k, v in f.counts.items():
                out[k] = out.get(k, 0) + v
        return dict(sorted(out.items()))

    def drain_events(self) -> list[tuple[float, str]]:
        return sorted((ev for f in self.faults for ev in f.drain_events()), key=lambda e: e[0])

    def summary(self) -> dict:
        """For ``metrics.json["faults"]``: the counts, and the largest GPS dead-reckoning error (m)."""
        out: dict = {"counts": self.counts}
        gps = [f for f in self.faults if isinstance(f, GpsOutage)]
        if gps:
            out["max_dead_reckoning_error_m"] = max(f.max_dead_reckoning_error_m for f in gps)
        return out


class FaultWrappers:
    """The fault wrappers of ``config``, put around each part before it is built into the loop.

    ``config`` None: every method returns what it is given and ``fault_set`` is None (no fault on).
    Otherwise ``rng`` is spawned into one Generator per random fault (detector, link), in that
    order; only faults switched on are wrapped. :meth:`detector`, :meth:`gimbal_command` and
    :meth:`link` return the wrapped part (call each once); ``gps_outage`` is the :class:`GpsOutage`
    to give a telemetry model with built-in outages (or to wrap one without in
    :class:`GpsOutageTelemetry`), or None. ``fault_set``: the wrappers as one :class:`FaultSet`
    (detection, gimbal, GPS, link).
    """

    def __init__(self, config: FaultsConfig | None, rng: np.random.Generator | None = None, *, width_px: int = 0, height_px: int = 0):
        self.config = config
        self.width_px, self.height_px = int(width_px), int(height_px)
        self._detection: FaultyDetector | None = None
        self._gimbal: GimbalLimit | None = None
        self._link: FaultyLink | None = None
        self.gps_outage: GpsOutage | None = None
        if config is None:
            return
        self._rng_det, self._rng_link = rng.spawn(2)
        if config.gps.outage_windows_s:
            self.gps_outage = GpsOutage(config.gps.outage_windows_s)

    def detector(self, inner):
        """The station's detector, with drop-outs and false blobs when they are on."""
        d = None if self.config is None else self.config.detection
        if d is None or not (d.drop_probability_per_frame > 0 or d.drop_windows_s or d.false_blob_probability_per_frame > 0):
            return inner
        self._detection = FaultyDetector(
            inner, self._rng_det, width_px=self.width_px, height_px=self.height_px,
            drop_probability=d.drop_probability_per_frame, drop_windows=d.drop_windows_s,
            false_blob_probability=d.false_blob_probability_per_frame)  # aligned by hand # fmt: skip
        return self._detection

    def gimbal_command(self, inner: Callable) -> Callable:
        """The station's gimbal command function ``(t_s, (az, el))``, clamped in the limit windows when on."""
        gb = None if self.config is None else self.config.gimbal
        if gb is None or not gb.limit_windows_s:
            return inner
        self._gimbal = GimbalLimit(inner, windows=gb.limit_windows_s, az_limits_deg=gb.az_limits_deg, el_limits_deg=gb.el_limits_deg)
        return self._gimbal

    def link(self, inner):
        """The video link, losing / duplicating telemetry records and dropping frames when on."""
        if self.config is None:
            return inner
        tl, vl = self.config.telemetry_link, self.config.video_link
        if not (
            tl.lost_probability_per_record > 0
            or tl.duplicated_probability_per_record > 0
            or vl.frame_drop_probability_per_frame > 0
            or vl.frame_drop_windows_s
        ):
            return inner
        self._link = FaultyLink(
            inner,
            self._rng_link,
            lost_probability=tl.lost_probability_per_record,
            duplicated_probability=tl.duplicated_probability_per_record,
            frame_drop_probability=vl.frame_drop_probability_per_frame,
            frame_drop_windows=vl.frame_drop_windows_s,
        )
        return self._link

    @property
    def fault_set(self) -> FaultSet | None:
        if self.config is None:
            return None
        return FaultSet(f for f in (self._detection, self._gimbal, self.gps_outage, self._link) if f is not None)
