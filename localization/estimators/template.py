"""Template estimator: copy this file, rename the class, fill in the three methods.

It is a complete, working estimator (the median of the used ground points, a
robust cousin of the thesis's true average) so that it can be run as it is:

    estimators:
      - {name: median, kind: localization.estimators.template:MedianEstimator}

or, from your own file ``my_estimators.py`` in a folder on ``PYTHONPATH``,
``kind: my_estimators:MyEstimator``. See docs/estimators.md for the contract.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from localization.estimators.base import Observation


class MedianEstimator:
    """Component-wise median of the ground points of used observations (m NED).

    ``min_samples``: no estimate before this many points; ``max_samples``: keep
    only the newest ones (bounded memory and cost).
    """

    def __init__(self, min_samples: int = 1, max_samples: int = 5000):
        if min_samples < 1 or max_samples < min_samples:
            raise ValueError(f"need 1 <= min_samples <= max_samples, got {min_samples}, {max_samples}")
        self.min_samples = int(min_samples)
        self.max_samples = int(max_samples)
        self.reset()

    def update(self, obs: Observation) -> None:
        # Called for every frame; skip frames without a usable ground point (update(None)).
        if not obs.used or obs.ground_ned_m is None:
            return
        self._points.append(np.asarray(obs.ground_ned_m, float))
        if len(self._points) > self.max_samples:
            del self._points[0]

    def estimate(self, t_s: float) -> Optional[np.ndarray]:
        if len(self._points) < self.min_samples:
            return None
        return np.median(np.asarray(self._points), axis=0)  # (3,) north, east, down (m)

    def covariance(self, t_s: float) -> Optional[np.ndarray]:
        # Optional: the asymptotic covariance of the median, (pi / 2) S / n for Gaussian scatter.
        n = len(self._points)
        if n < 2:
            return None
        p = np.asarray(self._points)[:, :2]
        return (np.pi / 2.0) * np.cov(p, rowvar=False) / n  # (2, 2) m^2

    def reset(self) -> None:
        self._points: list[np.ndarray] = []
