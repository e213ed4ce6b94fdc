"""``map_registration``: the information-weighted average of the target's registered fixes.

Each frame the ground station registered to the operator's map (``localization.registration``)
carries the target's ground position ``obs.registered_ne_m`` with its covariance
``obs.registered_cov_m2`` (:class:`localization.estimators.base.Observation`); this estimator sums
their information, ``P = (sum R_k^-1)^-1``, ``x = P sum R_k^-1 z_k``. The registered fixes do not
inherit the GPS and attitude errors of the telemetry; they do inherit the map's georeferencing
error, which no averaging removes. Fixes are gated: once ``min_fixes`` are in, a fix further than
``gate_sigma`` (Mahalanobis, against ``P + R_k``) from the estimate is left out (a wrong match that
passed RANSAC). ``floor_sigma_m`` is added in quadrature to every fix's sigma (their errors are not
independent: the same map, the same textures). Frames without a registered fix are ignored.

``gate_center: median`` gates against the coordinate-wise median of every fix so far (gated ones
included) and the fix's own covariance instead of the running estimate and ``P + R_k``: a wrong fix
among the first ``min_fixes`` then cannot lock the gate onto itself (on relief, where a few
registrations on few inliers are metres off; hilly_map).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from localization.estimators.base import Observation, param_int, param_number, register


@register("map_registration")
class MapRegistrationEstimator:
    """The weighted average of registered fixes (see the module docstring)."""

    def __init__(self, gate_sigma: Optional[float] = 5.0, min_fixes: int = 3, floor_sigma_m: float = 0.1, gate_center: str = "mean"):
        if gate_center not in ("mean", "median"):
            raise ValueError(f"gate_center must be 'mean' or 'median', got {gate_center!r}")
        self.gate_center = gate_center
        self.gate_sigma = param_number("gate_sigma", gate_sigma, gt=0, none_ok=True, what="Mahalanobis sigmas; null: no gate")
        self.min_fixes = param_int("min_fixes", min_fixes, 1, what="fixes before the gate acts")
        self.floor_sigma_m = float(param_number("floor_sigma_m", floor_sigma_m, ge=0, what="m added in quadrature per fix") or 0.0)
        self.reset()

    def reset(self) -> None:
        self._info = np.zeros((2, 2))
        self._vec = np.zeros(2)
        self._down_m = 0.0
        self.n_fixes = 0
        self.n_gated = 0
        self._all: list[np.ndarray] = []  # every finite fix (gate_center: median)

    def update(self, obs: Observation) -> None:
        z, R = obs.registered_ne_m, obs.registered_cov_m2
        if z is None or R is None:
            return
        z = np.asarray(z, float).reshape(2)
        R = np.asarray(R, float).reshape(2, 2) + (self.floor_sigma_m**2) * np.eye(2)
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(R))):
            return
        try:
            Ri = np.linalg.inv(R)
        except np.linalg.LinAlgError:
            return
        if self.gate_center == "median":
            self._all.append(z)
            if self.gate_sigma is not None and len(self._all) > (self.min_fixes or 1):
                d = z - np.median(np.array(self._all), axis=0)
                if float(d @ Ri @ d) > self.gate_sigma**2:
                    self.n_gated += 1
                    return
        elif self.gate_sigma is not None and self.n_fixes >= (self.min_fixes or 1):
            P = np.linalg.inv(self._info)
            d = z - P @ self._vec
            if float(d @ np.linalg.solve(P + R, d)) > self.gate_sigma**2:
                self.n_gated += 1
                return
        self._info += Ri
        self._vec += Ri @ z
        self.n_fixes += 1
        if obs.ground_ned_m is not None:
            self._down_m = float(obs.ground_ned_m[2])

    def estimate(self, t_s: float) -> Optional[np.ndarray]:
        if self.n_fixes == 0:
            return None
        ne = np.linalg.solve(self._info, self._vec)
        return np.array([ne[0], ne[1], self._down_m])

    def covariance(self, t_s: float) -> Optional[np.ndarray]:
        return None if self.n_fixes == 0 else np.linalg.inv(self._info)
