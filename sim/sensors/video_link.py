"""The video link: image latency and the pairing of each image with telemetry.

Every error of timing lives here. A frame captured at ``capture_t_s`` reaches
the ground station at ``capture_t_s + latency_s``. The thesis pairs each image
with the newest telemetry record at arrival (so latency becomes a pose error);
with ``compensate`` the record nearest the capture time is used instead
(thesis ch. 6, future work).
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass, field

from sim.sensors.base import Frame
from sim.sensors.camera_errors import ClockConfig, FrameClock


@dataclass(frozen=True)
class VideoLinkConfig:
    """What the link reads of the scenario's ``telemetry`` section (made by :func:`sim.world.build`;
    defaults: the section's): ``latency_s``, ``compensate_latency``, the telemetry's rate (its
    ``rate_hz``, for the history kept) and the image ``clock``."""

    latency_s: float = 0.0
    compensate_latency: bool = False
    telemetry_rate_hz: float = 10.0
    clock: ClockConfig = field(default_factory=ClockConfig)


class VideoLink:
    """``telemetry(rec)`` as records arrive, ``send(frame)`` at capture, ``arrivals(t_s)`` each tick."""

    def __init__(self, latency_s: float, compensate: bool, telemetry_rate_hz: float, clock=None):
        self.latency_s = float(latency_s)
        self.compensate = bool(compensate)
        # telemetry.clock (sim.sensors.camera_errors.FrameClock) or None: the station sees each frame
        # stamped at clock.stamp(capture); arrival stays capture + latency (physical time)
        self.clock = clock
        self._frames: deque[Frame] = deque()
        self.in_flight = self._frames  # frames sent and not yet arrived (the loop skips arrivals() while empty)
        # enough history to reach back over the latency (plus margin)
        self._history: deque = deque(maxlen=max(4, int(telemetry_rate_hz * (self.latency_s + 2.0))))
        self._latest = None

    @classmethod
    def from_config(cls, config: VideoLinkConfig, rng_clock=None) -> "VideoLink":
        """The link of ``config``, its clock's jitter drawn from ``rng_clock``."""
        c = config
        return cls(c.latency_s, c.compensate_latency, c.telemetry_rate_hz, FrameClock.from_config(c.clock, rng_clock))

    def telemetry(self, record) -> None:
        self._latest = record
        self._history.append(record)

    def send(self, frame: Frame) -> None:
        if self.clock is not None:  # physical capture time kept for the arrival, the stamp for the station
            frame = _Stamped(frame, self.clock.stamp(frame.capture_t_s))
        self._frames.append(frame)

    def _pair(self, frame: Frame):
        if self.compensate and self._history:
            return min(self._history, key=lambda r: abs(r.t_s - frame.capture_t_s))
        return self._latest

    def arrivals(self, t_s: float) -> list[tuple[Frame, object]]:
        """Frames whose latency has elapsed by ``t_s``, in capture order, each with its telemetry."""
        out = []
        while self._frames and _physical_t(self._frames[0]) + self.latency_s <= t_s + 1e-9:
            frame = self._frames.popleft()
            if isinstance(frame, _Stamped):
                frame = dataclasses.replace(frame.frame, capture_t_s=frame.stamp_t_s)
            out.append((frame, self._pair(frame)))
        return out


class _Stamped:
    """A frame in flight with its clock stamp (the station receives the frame with ``capture_t_s`` = stamp)."""

    __slots__ = ("frame", "stamp_t_s")

    def __init__(self, frame: Frame, stamp_t_s: float):
        self.frame, self.stamp_t_s = frame, stamp_t_s

    @property
    def capture_t_s(self) -> float:
        return self.frame.capture_t_s


def _physical_t(f) -> float:
    return f.capture_t_s
