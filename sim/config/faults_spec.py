"""Pydantic schema of scheduled faults (:mod:`sim.sensors.faults`); a scenario's ``faults:`` section.

Every key has its unit in its name and limits; every default is "off", so a
scenario without ``faults:`` (or with ``faults: {}``) flies as before.
Probabilities are per event of the named kind (per frame, per record) and are
drawn from the run's fault Generator; windows are explicit sim-time intervals
``{start_s, duration_s}``. docs/sensors.md ("Faults") lists the keys with
their meaning and how they act on the loop.
"""

from __future__ import annotations

from pydantic import Field, model_validator

from sim.config.schema_base import Strict


class WindowSpec(Strict):
    """A sim-time interval [start_s, start_s + duration_s)."""

    start_s: float = Field(ge=0, le=36000)
    duration_s: float = Field(gt=0, le=36000)


Windows = list[WindowSpec]


class DetectionFaultsSpec(Strict):
    """Faults of the detector: drop-outs (returns None) and false blobs (a random pixel in the image)."""

    drop_probability_per_frame: float = Field(0.0, ge=0, le=1)
    drop_windows_s: Windows = []
    false_blob_probability_per_frame: float = Field(0.0, ge=0, le=1)


class GpsFaultsSpec(Strict):
    """GPS outages: no fix inside a window; the telemetry dead-reckons from the last fix with its velocity."""

    outage_windows_s: Windows = []


class TelemetryLinkFaultsSpec(Strict):
    """Telemetry records on the video link: lost (not delivered) or duplicated (the previous record
    delivered again instead of the new one); one uniform draw per record decides."""

    lost_probability_per_record: float = Field(0.0, ge=0, le=1)
    duplicated_probability_per_record: float = Field(0.0, ge=0, le=1)

    @model_validator(mode="after")
    def _sum(self):
        if self.lost_probability_per_record + self.duplicated_probability_per_record > 1.0:
            raise ValueError("lost_probability_per_record + duplicated_probability_per_record must be <= 1")
        return self


class VideoLinkFaultsSpec(Strict):
    """Video frames dropped on the link (never reach the ground station)."""

    frame_drop_probability_per_frame: float = Field(0.0, ge=0, le=1)
    frame_drop_windows_s: Windows = []


class GimbalFaultsSpec(Strict):
    """The gimbal at its limit: during ``limit_windows_s`` every gimbal command is clamped into
    ``az_limits_deg`` x ``el_limits_deg`` (a narrower range than the servos' own; equal low and
    high pin that axis at one angle, e.g. el_limits_deg [20, 20] = stuck at 20 deg)."""

    limit_windows_s: Windows = []
    az_limits_deg: tuple[float, float] = Field((-180.0, 180.0))
    el_limits_deg: tuple[float, float] = Field((-10.0, 100.0))

    @model_validator(mode="after")
    def _ordered(self):
        for name, lim in (("az_limits_deg", 360.0), ("el_limits_deg", 180.0)):
            lo, hi = getattr(self, name)
            if not (lo <= hi and abs(lo) <= lim and abs(hi) <= lim):
                raise ValueError(f"gimbal.{name} must be (low, high) with low <= high, |angle| <= {lim}, got {[lo, hi]}")
        return self


class FaultsSpec(Strict):
    """All scheduled faults of a run (every part off by default)."""

    detection: DetectionFaultsSpec = DetectionFaultsSpec()
    gps: GpsFaultsSpec = GpsFaultsSpec()
    telemetry_link: TelemetryLinkFaultsSpec = TelemetryLinkFaultsSpec()
    video_link: VideoLinkFaultsSpec = VideoLinkFaultsSpec()
    gimbal: GimbalFaultsSpec = GimbalFaultsSpec()

    @property
    def any(self) -> bool:
        """True when some fault is switched on."""
        return self != FaultsSpec()


__all__ = [
    "DetectionFaultsSpec",
    "FaultsSpec",
    "GimbalFaultsSpec",
    "GpsFaultsSpec",
    "TelemetryLinkFaultsSpec",
    "VideoLinkFaultsSpec",
    "WindowSpec",
]
