"""The detector role (:class:`sim.roles.Detector`): find the target's pixel in a frame, or say there is none.

:class:`ColourDetector` segments the red cloth with OpenCV
(:func:`localization.detection.detect_target`); :class:`PassThroughDetector`
takes the analytic camera's pixel as it is (and is the template).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from localization.detection import DetectorConfig, detect_target
from sim.sensors.base import Frame


@dataclass(frozen=True)
class ColourDetectorConfig:
    """What the scenario's ``detector`` section sets (made by :func:`sim.world.build`; defaults: the
    section's): the accepted blob areas, px, and whether blobs touching the image border are dropped.
    The colour, morphology and shape thresholds stay :class:`DetectorConfig`'s."""

    min_area_px: int = DetectorConfig.min_area_px
    max_area_px: int = DetectorConfig.max_area_px
    reject_border: bool = True

    @property
    def detection(self) -> DetectorConfig:
        """The thresholds :func:`localization.detection.detect_target` runs with (also the analytic camera's)."""
        return DetectorConfig(min_area_px=self.min_area_px, max_area_px=self.max_area_px)


class ColourDetector:
    """HSV segmentation of the red cloth; blobs touching the border are dropped if ``reject_border``."""

    def __init__(self, config: DetectorConfig, reject_border: bool):
        self.config = config
        self.reject_border = reject_border

    @classmethod
    def from_config(cls, config: ColourDetectorConfig) -> "ColourDetector":
        return cls(config.detection, config.reject_border)

    def detect(self, frame: Frame, prior_xy=None) -> Optional[np.ndarray]:
        det = detect_target(
            frame.image,
            self.config,
            prior_xy=prior_xy,
            black_outside=getattr(frame, "image_black_outside", None),
            within=getattr(frame, "image_mask_within", None),
        )
        if det is None or (det.touches_border and self.reject_border):
            return None  # a cut-off blob's centroid is biased towards the image centre
        return np.asarray(det.pixel_xy, float)


class PassThroughDetector:
    """The analytic camera already says where the target is (with its pixel noise)."""

    def detect(self, frame: Frame, prior_xy=None) -> Optional[np.ndarray]:
        return frame.pixel_xy
