"""Consider covariances: what the declared per-run errors do to an estimate (Schmidt-Kalman style).

The thesis's filters report the scatter of their samples about their mean (S / N for the true
average) or their own model's P (the Kalman filter's, with R = 100 I). Neither knows that every
sample of a flight shares some errors: the attitude and altitude biases of Table 4.1, the GPS
error (nearly constant over a flight), the gimbal servo bias, and, with the GPS course as
heading, the crab angle. Their covariances shrink as 1 / N while the error does not
(``uavloc nees``: mean NEES from 12 to 7000 before this module).

A *consider* covariance (Schmidt's consider analysis, as in orbit determination) leaves the
estimate alone and says what the declared errors do to it. Every built-in stationary estimator
is, to first order, a linear combination of its samples, ``x = sum_i W_i z_i`` (``W_i``: ``I / N``
for the true average, ``(I - K_n) ... (I - K_{i+1}) K_i`` for the Kalman filter, ``A^-1 w_i`` for
the triangulation), and each sample's error is, to first order,

    dz_i = G_i (B_i b + n_i) + (the heading's crab and the known errors below),

with ``G_i`` the partial derivatives of the sample (its ground point, or its ray's miss at the
target's range) with respect to the ten telemetry terms of :data:`TERMS` (thesis eq. 4.2: Table
4.3's partials, at the sample's own geometry: :func:`ray_jacobian`), ``b`` the per-run constants
(:data:`BIASES`, drawn once per flight, 1 sigma declared), ``B_i`` which of them reach this
sample's terms (the static or the dynamic attitude set, by the record's ``dynamic`` flag), and
``n_i`` the white errors (``N_i`` their covariance). Then

    cov(x) = S_b diag(sigma_b^2) S_b^T + sum_i W_i G_i N_i G_i^T W_i^T + P_gps + P_crab + v v^T,
    S_b = sum_i W_i G_i B_i,

summed recursively, O(1) per sample, for a filter with a gain (:class:`RecursiveConsider`; the
Kalman filter's prior x0 adds ``W_0 P0 W_0^T``, ``W_0 = (I - K_n) ... (I - K_1)``), or over the
samples in its window (:func:`batch_terms`: the moving average, the triangulation). The filter's
own covariance (its samples' scatter, or its model's P) is not used: what the errors are is
what the scenario declares. The further terms:

- ``P_gps``: GPS white noise is drawn per fix and held (predicted) until the next one, so the
  samples of one fix share it: ``sum_f A_f diag(sigma^2) A_f^T``, ``A_f = sum_{i in f} W_i G_i[:, :2]``.
- ``P_crab``: with the GPS course as heading the heading misses the nose by the crab angle, to
  first order ``a_i^T w`` for the air-mass velocity ``w`` (:func:`heading_wind_gradient`; between
  fixes the crab of the fix, whose course the gyro carries on). A sample whose heading the station
  corrected with its wind estimate ``w_hat_i`` keeps ``a_i^T (w - w_hat_i)``; one taken before the
  wind was determined (or with only a forecast) keeps the whole crab. With ``w - w_hat = L u``
  (``L L^T`` the latest estimate's covariance, ``u`` standard normal; the estimates of a flight
  share most of their fixes, so fully correlated) the error is ``M_u w_hat + (S_c + M_u L) u``,
  ``M_u = sum_{uncorrected} W_i g_i a_i^T``, ``S_c = sum_{corrected} W_i g_i a_i^T L_i`` (g the
  heading column of G). ``M_u w_hat`` is a crab the estimate keeps, of a size the station knows
  (the early samples', or every sample's with only a forecast): it is considered as a term of
  its own size (a known shape with a unit-normal scale), so that the covariance says how far off
  the estimate may be, not where. And the wind triangle is the air velocity's heading, not the
  nose's: the sideslip is taken as an error of the wind of ``crab_model_fraction`` of its speed,
  per axis, on every GPS-course sample.
- ``v v^T``: errors of a known size the station leaves uncorrected (:attr:`FrameErrors.systematic`:
  the pairing with telemetry newer than the image, the nose's yaw off the air velocity in a banked
  turn), ``v = sum_i W_i G_i s_i``, again a known shape with a unit-normal scale.

What is declared is the scenario's documented error model (:class:`ErrorModel`, made by
``sim.world.error_model_of`` from the scenario's ``telemetry``, ``gimbal`` and ``camera``
sections and the operator's wind forecast), never a run's draw. It reaches the estimators through
the :class:`localization.estimators.base.Observation`'s ``errors`` field (:class:`FrameErrors`:
the model, and per frame the wind estimate its heading was corrected with and the known errors
left in); a plug-in estimator may use it or not. Without it (``errors`` None), or when it declares
nothing, a built-in estimator's covariance is its own, as before.

Units: m, rad, px; NED. Pure: no ``sim`` import.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from localization.geometry import CameraIntrinsics, MountGeometry, _cos_sin_1, _gimbal_ray_to_ned, camera_center_ned

# The ten telemetry terms of a sample (thesis eq. 4.2 / Table 4.1), in this order, as columns of
# every Jacobian here: the reported position (north, east, down; m), attitude (roll, pitch, heading;
# rad), the gimbal angles (azimuth, elevation; rad) and the pixel (x, y; px).
TERMS: tuple[str, ...] = ("north_m", "east_m", "down_m", "roll_rad", "pitch_rad", "yaw_rad", "gimbal_az_rad", "gimbal_el_rad",
                          "pixel_x_px", "pixel_y_px")  # aligned by hand # fmt: skip
N_TERMS = len(TERMS)
_STEP = np.array([1e-3, 1e-3, 1e-3, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-3, 1e-3])  # central-difference steps (exact to ~1e-9)

# The per-run constants b, in this order (B_i maps them onto the terms of a sample).
BIASES: tuple[str, ...] = ("gps_north_m", "gps_east_m", "altitude_m", "roll_rad", "pitch_rad", "yaw_rad", "roll_dynamic_rad",
                           "pitch_dynamic_rad", "yaw_dynamic_rad", "gimbal_az_rad", "gimbal_el_rad")  # aligned by hand # fmt: skip
N_BIASES = len(BIASES)


_T3 = tuple[float, float, float]
_T2 = tuple[float, float]


@dataclass(frozen=True)
class ErrorModel:
    """The error model a scenario declares, as 1-sigma values (m, rad, px); 0 is "not declared".

    Per-run constants (``*_bias*``): drawn once per flight (a Gauss-Markov error whose time constant
    is long against the flight is one too, with its stationary sigma). ``attitude_bias_dynamic_rad``
    applies to the records flagged ``dynamic`` (turns, accelerations), ``attitude_bias_rad`` to the
    others; None: the same constants in both regimes. Attitude triples are (roll, pitch, heading).
    White (``*_white*``): drawn per record (attitude, altitude), per frame (pixel) or per GPS fix
    (``gps_white_ne_m``, held between fixes). ``heading_from_course``: the heading reported is the
    GPS ground course, so it carries the crab angle: of the wind the station estimated (the
    :class:`FrameErrors` of a corrected frame) or, for the frames no estimate corrected, of the
    operator's forecast ``wind_forecast_ne_mps`` (air-mass velocity north, east, m/s; None: not
    known, and then the crab of those frames is not in the covariance). ``airspeed_mps``: the
    airspeed the crab is computed with where a record carries none. ``crab_model_fraction``: the
    wind triangle's own error as a heading-from-course model (the nose is not the air velocity:
    sideslip), as an error of the wind of this fraction of its speed, per axis, 1 sigma.
    """

    gps_bias_ne_m: _T2 = (0.0, 0.0)
    altitude_bias_m: float = 0.0
    attitude_bias_rad: _T3 = (0.0, 0.0, 0.0)
    attitude_bias_dynamic_rad: Optional[_T3] = None
    gimbal_bias_rad: _T2 = (0.0, 0.0)
    gps_white_ne_m: _T2 = (0.0, 0.0)
    altitude_white_m: float = 0.0
    attitude_white_rad: _T3 = (0.0, 0.0, 0.0)
    attitude_white_dynamic_rad: Optional[_T3] = None
    pixel_white_px: float = 0.0
    heading_from_course: bool = False
    wind_forecast_ne_mps: Optional[_T2] = None
    airspeed_mps: float = 13.0
    crab_model_fraction: float = 0.0

    def __post_init__(self) -> None:
        for name in ("altitude_bias_m", "altitude_white_m", "pixel_white_px", "crab_model_fraction"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"ErrorModel.{name} must be a finite sigma >= 0, got {v!r}")
        for name in ("gps_bias_ne_m", "attitude_bias_rad", "attitude_bias_dynamic_rad", "gimbal_bias_rad", "gps_white_ne_m",
                     "attitude_white_rad", "attitude_white_dynamic_rad"):  # aligned by hand # fmt: skip
            v = getattr(self, name)
            if v is not None and not all(math.isfinite(x) and x >= 0.0 for x in v):
                raise ValueError(f"ErrorModel.{name} must hold finite sigmas >= 0, got {v!r}")
        if self.wind_forecast_ne_mps is not None and not all(math.isfinite(x) for x in self.wind_forecast_ne_mps):
            raise ValueError(f"ErrorModel.wind_forecast_ne_mps must be finite, got {self.wind_forecast_ne_mps!r}")
        if not (math.isfinite(self.airspeed_mps) and self.airspeed_mps > 0.0):
            raise ValueError(f"ErrorModel.airspeed_mps must be > 0, got {self.airspeed_mps!r}")

    def scaled(self, factor: float) -> ErrorModel:
        """Every sigma times ``factor`` (the forecast wind unchanged)."""
        f = float(factor)

        def t(v):
            return None if v is None else tuple(f * x for x in v)

        return dataclasses.replace(
            self, gps_bias_ne_m=t(self.gps_bias_ne_m), altitude_bias_m=f * self.altitude_bias_m,
            attitude_bias_rad=t(self.attitude_bias_rad), attitude_bias_dynamic_rad=t(self.attitude_bias_dynamic_rad),
            gimbal_bias_rad=t(self.gimbal_bias_rad), gps_white_ne_m=t(self.gps_white_ne_m), altitude_white_m=f * self.altitude_white_m,
            attitude_white_rad=t(self.attitude_white_rad), attitude_white_dynamic_rad=t(self.attitude_white_dynamic_rad),
            pixel_white_px=f * self.pixel_white_px,
        )  # aligned by hand # fmt: skip

    @property
    def declares_anything(self) -> bool:
        """Whether any sigma is declared, or a crab (a forecast, or the GPS course as heading)."""
        d = self.__dict__.get("_declares")
        if d is None:  # asked once per sample by every estimator: computed once (the model is frozen)
            d = bool(np.any(self.bias_sigmas()) or np.any(self.white_variances(False)) or np.any(self.white_variances(True))
                     or any(self.gps_white_ne_m) or self.heading_from_course)  # aligned by hand # fmt: skip
            object.__setattr__(self, "_declares", d)
        return d

    def _cached(self, key: str, make) -> np.ndarray:
        """``make()``, computed once per model (it is frozen) and read-only: the estimators ask for
        these arrays with every sample."""
        a = self.__dict__.get(key)
        if a is None:
            a = make()
            a.flags.writeable = False
            object.__setattr__(self, key, a)
        return a

    def bias_sigmas(self) -> np.ndarray:
        """(N_BIASES,) sigma of each per-run constant, in :data:`BIASES` order."""
        return self._cached("_bias_sigmas", self._bias_sigmas)

    def _bias_sigmas(self) -> np.ndarray:
        dyn = self.attitude_bias_rad if self.attitude_bias_dynamic_rad is None else self.attitude_bias_dynamic_rad
        return np.array([*self.gps_bias_ne_m, self.altitude_bias_m, *self.attitude_bias_rad, *dyn, *self.gimbal_bias_rad], float)

    def bias_map(self, dynamic: bool) -> np.ndarray:
        """(N_TERMS, N_BIASES) B: the term perturbations a unit of each constant makes in a record
        (``dynamic``: of the dynamic regime). An altitude error is minus a down error."""
        return self._cached(f"_bias_map_{bool(dynamic)}", lambda: self._bias_map(bool(dynamic)))

    def _bias_map(self, dynamic: bool) -> np.ndarray:
        B = np.zeros((N_TERMS, N_BIASES))
        B[0, 0] = B[1, 1] = 1.0
        B[2, 2] = -1.0
        att = 6 if (dynamic and self.attitude_bias_dynamic_rad is not None) else 3
        for k in range(3):
            B[3 + k, att + k] = 1.0
        B[6, 9] = B[7, 10] = 1.0
        return B

    def white_variances(self, dynamic: bool) -> np.ndarray:
        """(N_TERMS,) variance of the per-record white error of each term (the GPS's is per fix: 0 here)."""
        return self._cached(f"_white_variances_{bool(dynamic)}", lambda: self._white_variances(bool(dynamic)))

    def _white_variances(self, dynamic: bool) -> np.ndarray:
        att = self.attitude_white_dynamic_rad if (dynamic and self.attitude_white_dynamic_rad is not None) else self.attitude_white_rad
        v = np.zeros(N_TERMS)
        v[2] = self.altitude_white_m**2
        v[3:6] = np.square(att)
        v[8:10] = self.pixel_white_px**2
        return v


@dataclass
class FrameErrors:
    """What an :class:`~localization.estimators.base.Observation` carries about its errors: the
    declared ``model``, and whether the station corrected a GPS-course heading with a wind estimate
    (``wind_ne_mps`` (2,) air-mass velocity, its covariance ``wind_cov`` (2, 2) in (m/s)^2, and
    ``airspeed_mps`` the true airspeed it used; all None: not corrected), and ``systematic`` (10,)
    the known-size errors of the frame's :data:`TERMS` that the station left uncorrected (the
    pairing with telemetry newer than the image, the nose's yaw off the air velocity of a
    GPS-course heading; None: none), considered as one term of their own size. Mutable only for
    its cache: :meth:`jacobian` is computed once per frame for all the estimators that ask."""

    model: ErrorModel
    wind_ne_mps: Optional[np.ndarray] = None
    wind_cov: Optional[np.ndarray] = None
    airspeed_mps: Optional[float] = None
    systematic: Optional[np.ndarray] = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def heading_corrected(self) -> bool:
        return self.wind_ne_mps is not None

    def jacobian(self, obs: Any):
        """``(o, d, dO, dD)`` of ``obs``'s ray (:func:`ray_jacobian`), computed once; None without a ray."""
        if "ray" not in self._cache:
            ok = obs.pixel_xy is not None and obs.ray_dir_ned is not None
            self._cache["ray"] = ray_jacobian(obs.pixel_xy, obs.telemetry, obs.intrinsics, obs.mount) if ok else None
        return self._cache["ray"]

    def wind_sqrt(self) -> np.ndarray:
        """(2, 2) L with L L^T = ``wind_cov`` (zeros without one), computed once."""
        if "L" not in self._cache:
            self._cache["L"] = np.zeros((2, 2)) if self.wind_cov is None else _sqrtm_psd(np.asarray(self.wind_cov, float)[:2, :2])
        return self._cache["L"]


def _sqrtm_psd(P: np.ndarray) -> np.ndarray:
    """A square root L (L L^T = P) of a symmetric positive semi-definite P (eigen-decomposition)."""
    vals, vecs = np.linalg.eigh(0.5 * (P + P.T))
    return vecs * np.sqrt(np.clip(vals, 0.0, None))


def ray_jacobian(pixel_xy, telemetry, intrinsics: CameraIntrinsics, mount: MountGeometry):
    """The ray of one sample and its partial derivatives with respect to the ten :data:`TERMS`.

    Returns ``(o, d, dO, dD)``: the camera centre (3,) m NED, the unit line of sight (3,), and
    their (3, 10) Jacobians (m per term unit; unit direction per term unit). Without lever arms,
    analytic (:func:`_ray_jacobian_analytic`); with them (which turn with the attitude and the
    gimbal, so dO has attitude columns) by central differences (:func:`ray_jacobian_numeric`)."""
    if mount.is_zero:
        return _ray_jacobian_analytic(
            np.asarray(pixel_xy, float).reshape(2).tolist(),
            np.asarray(telemetry.pos_ned_m, float).tolist(),
            np.asarray(telemetry.att_rad, float).tolist(),
            np.asarray(telemetry.gimbal_rad, float).tolist(),
            intrinsics,
        )
    return ray_jacobian_numeric(pixel_xy, telemetry, intrinsics, mount)


def _ray_jacobian_analytic(pixel: list, pos: list, att: list, gim: list, k: CameraIntrinsics):
    """:func:`ray_jacobian` without lever arms, in floats: the five planar rotations of
    :func:`localization.geometry._gimbal_ray_to_ned` carried forward with their derivatives with respect
    to (roll, pitch, yaw, az, el, u, v), u and v the pixel's normalised coordinates; then the unit
    direction's ``(I - d d^T) / |ray|``. The camera centre is the position (dO = [I 0])."""
    (cf, ct, cp, ca, ce), (sf, st, sp, sa, se) = _cos_sin_1(*att, *gim)
    u, v = (pixel[0] - k.ox_px) / k.fx_px, (pixel[1] - k.oy_px) / k.fy_px
    # gradients over (roll, pitch, yaw, az, el, u, v)
    x1, z1 = ce - se * v, se + ce * v  # R_y(el)^T
    dx1 = [0.0, 0.0, 0.0, 0.0, -se - ce * v, 0.0, -se]
    dz1 = [0.0, 0.0, 0.0, 0.0, ce - se * v, 0.0, ce]
    x2, y2 = ca * x1 - sa * u, sa * x1 + ca * u  # R_z(az)^T
    dx2 = [ca * a for a in dx1]
    dy2 = [sa * a for a in dx1]
    dx2[3], dy2[3] = -sa * x1 - ca * u, ca * x1 - sa * u
    dx2[5], dy2[5] = -sa, ca
    y3, z3 = cf * y2 - sf * z1, sf * y2 + cf * z1  # R_x(roll)^T
    dy3 = [cf * a - sf * b for a, b in zip(dy2, dz1)]
    dz3 = [sf * a + cf * b for a, b in zip(dy2, dz1)]
    dy3[0], dz3[0] = -sf * y2 - cf * z1, cf * y2 - sf * z1
    x4, z4 = ct * x2 + st * z3, ct * z3 - st * x2  # R_y(pitch)^T
    dx4 = [ct * a + st * b for a, b in zip(dx2, dz3)]
    dz4 = [ct * b - st * a for a, b in zip(dx2, dz3)]
    dx4[1], dz4[1] = -st * x2 + ct * z3, -st * z3 - ct * x2
    x5, y5 = cp * x4 - sp * y3, sp * x4 + cp * y3  # R_z(yaw)^T
    dx5 = [cp * a - sp * b for a, b in zip(dx4, dy3)]
    dy5 = [sp * a + cp * b for a, b in zip(dx4, dy3)]
    dx5[2], dy5[2] = -sp * x4 - cp * y3, cp * x4 - sp * y3
    r = math.sqrt(x5 * x5 + y5 * y5 + z4 * z4)
    d = (x5 / r, y5 / r, z4 / r)
    # the seven columns, then the pixel's (per px, not per normalised unit)
    dD = np.zeros((3, N_TERMS))
    for j, (a, b, c) in enumerate(zip(dx5, dy5, dz4)):
        dot = d[0] * a + d[1] * b + d[2] * c
        dD[0, 3 + j], dD[1, 3 + j], dD[2, 3 + j] = (a - d[0] * dot) / r, (b - d[1] * dot) / r, (c - d[2] * dot) / r
    dD[:, 8] /= k.fx_px
    dD[:, 9] /= k.fy_px
    dO = np.zeros((3, N_TERMS))
    dO[0, 0] = dO[1, 1] = dO[2, 2] = 1.0
    return np.array(pos, float), np.array(d), dO, dD


def _ray_jacobians_analytic(pixel: np.ndarray, pos: np.ndarray, att: np.ndarray, gim: np.ndarray, k: CameraIntrinsics):
    """``(o, d, dO, dD)`` of :func:`_ray_jacobian_analytic` for n samples ((n, 2) pixels, (n, 3) positions and
    attitudes, (n, 2) gimbal angles): the same IEEE operations, in the same order, on (n,) arrays (each
    derivative list a (7, n) array), so the same bits."""
    n = pixel.shape[0]
    ang = np.concatenate([att, gim], axis=1).T  # (5, n): roll, pitch, yaw, az, el
    c, s = np.cos(ang), np.sin(ang)
    cf, ct, cp, ca, ce = c
    sf, st, sp, sa, se = s
    u, v = (pixel[:, 0] - k.ox_px) / k.fx_px, (pixel[:, 1] - k.oy_px) / k.fy_px
    z = np.zeros(n)
    x1, z1 = ce - se * v, se + ce * v  # R_y(el)^T
    dx1 = np.array([z, z, z, z, -se - ce * v, z, -se])  # (7, n)
    dz1 = np.array([z, z, z, z, ce - se * v, z, ce])
    x2, y2 = ca * x1 - sa * u, sa * x1 + ca * u  # R_z(az)^T
    dx2, dy2 = ca * dx1, sa * dx1
    dx2[3], dy2[3] = -sa * x1 - ca * u, ca * x1 - sa * u
    dx2[5], dy2[5] = -sa, ca
    y3, z3 = cf * y2 - sf * z1, sf * y2 + cf * z1  # R_x(roll)^T
    dy3, dz3 = cf * dy2 - sf * dz1, sf * dy2 + cf * dz1
    dy3[0], dz3[0] = -sf * y2 - cf * z1, cf * y2 - sf * z1
    x4, z4 = ct * x2 + st * z3, ct * z3 - st * x2  # R_y(pitch)^T
    dx4, dz4 = ct * dx2 + st * dz3, ct * dz3 - st * dx2
    dx4[1], dz4[1] = -st * x2 + ct * z3, -st * z3 - ct * x2
    x5, y5 = cp * x4 - sp * y3, sp * x4 + cp * y3  # R_z(yaw)^T
    dx5, dy5 = cp * dx4 - sp * dy3, sp * dx4 + cp * dy3
    dx5[2], dy5[2] = -sp * x4 - cp * y3, cp * x4 - sp * y3
    r = np.sqrt(x5 * x5 + y5 * y5 + z4 * z4)
    d0, d1, d2 = x5 / r, y5 / r, z4 / r
    dot = d0 * dx5 + d1 * dy5 + d2 * dz4  # (7, n)
    dD = np.zeros((n, 3, N_TERMS))
    dD[:, 0, 3:] = ((dx5 - d0 * dot) / r).T
    dD[:, 1, 3:] = ((dy5 - d1 * dot) / r).T
    dD[:, 2, 3:] = ((dz4 - d2 * dot) / r).T
    dD[:, :, 8] /= k.fx_px
    dD[:, :, 9] /= k.fy_px
    dO = np.zeros((n, 3, N_TERMS))
    dO[:, 0, 0] = dO[:, 1, 1] = dO[:, 2, 2] = 1.0
    return np.array(pos, float), np.stack([d0, d1, d2], axis=1), dO, dD


def ray_jacobian_numeric(pixel_xy, telemetry, intrinsics: CameraIntrinsics, mount: MountGeometry):
    """:func:`ray_jacobian` by central differences of :func:`localization.geometry.geolocate`'s line of
    sight and camera centre (one vectorised evaluation of 21 rows): any mount, and the test oracle of
    the analytic form."""
    x0 = np.concatenate([np.asarray(telemetry.pos_ned_m, float), np.asarray(telemetry.att_rad, float),
                         np.asarray(telemetry.gimbal_rad, float), np.asarray(pixel_xy, float).reshape(2)])  # aligned by hand # fmt: skip
    rows = np.concatenate([x0[None], x0 + np.diag(_STEP), x0 - np.diag(_STEP)])
    k = intrinsics
    # geolocate's line of sight (its C^-1 [x y 1] and the five rotations), without the ground
    ray = _gimbal_ray_to_ned((rows[:, 8] - k.ox_px) / k.fx_px, (rows[:, 9] - k.oy_px) / k.fy_px, rows[:, 3:6], rows[:, 6:8])
    d = ray / np.sqrt(np.einsum("ni,ni->n", ray, ray))[:, None]
    o = rows[:, 0:3] if mount.is_zero else camera_center_ned(rows[:, 0:3], rows[:, 3:6], rows[:, 6:8], mount)
    n = N_TERMS
    dO = ((o[1 : n + 1] - o[n + 1 :]) / (2.0 * _STEP[:, None])).T
    dD = ((d[1 : n + 1] - d[n + 1 :]) / (2.0 * _STEP[:, None])).T
    return o[0].copy(), d[0].copy(), dO, dD


def ground_jacobian(o: np.ndarray, d: np.ndarray, dO: np.ndarray, dD: np.ndarray, ground_down_m: float = 0.0) -> np.ndarray:
    """(2, 10) partials of the (north, east) ground point ``o + lam d``, ``lam`` such that its down is
    ``ground_down_m`` (a horizontal plane; on terrain, the plane through the sample's own point)."""
    lam = (ground_down_m - o[2]) / d[2]
    dlam = -(dO[2] + lam * dD[2]) / d[2]
    return (dO + lam * dD + np.outer(d, dlam))[:2]


def ray_displacement_jacobian(o: np.ndarray, d: np.ndarray, dO: np.ndarray, dD: np.ndarray, range_m: float) -> np.ndarray:
    """(3, 10) partials of the ray's miss of a point at ``range_m`` along it, across the ray:
    ``P (dO + range dD)`` with ``P = I - d d^T`` (what moves a least-squares intersection of rays)."""
    P = np.eye(3) - np.outer(d, d)
    return P @ (dO + range_m * dD)


def heading_wind_gradient(telemetry, wind_ne_mps, airspeed_mps: float) -> np.ndarray:
    """(2,) ``a``: the heading error of a GPS-course heading per m/s of air-mass velocity (north,
    east) left uncorrected, to first order at ``wind_ne_mps``: ``reported - true ~ a^T (w - w_used)``.

    With the fix's ground velocity ``v`` in the record (the station corrects with the air heading
    ``atan2(v - w)``): ``a = [-d_e, d_n] / |d|^2``, ``d = v - w``; else from the course and the
    airspeed: ``a = [-sin chi, cos chi] / (Va cos crab)``."""
    w = np.asarray(wind_ne_mps, float)
    v = np.asarray(getattr(telemetry, "gps_vel_ne_mps", (math.nan, math.nan)), float)
    if v.shape == (2,) and np.all(np.isfinite(v)):
        dv = v - w
        n2 = float(dv @ dv)
        if n2 > 1.0:
            return np.array([-dv[1], dv[0]]) / n2
    chi = float(telemetry.course_rad)
    s, c = math.sin(chi), math.cos(chi)
    ratio = max(-0.99, min(0.99, (s * w[0] - c * w[1]) / airspeed_mps))  # sin(crab) = w_left / Va
    return np.array([-s, c]) / (airspeed_mps * math.sqrt(1.0 - ratio * ratio))


# --- one sample's consider terms -------------------------------------------------------------------


@dataclass(frozen=True)
class Sample:
    """One sample's consider terms for an estimate of dimension k (2: north, east; 3: with down).

    ``GB`` (k, N_BIASES): ``G B`` (the sample's response to a unit of each per-run constant);
    ``R`` (k, k): its white-error covariance ``G N G^T``; ``Gpos`` (k, 2): its response to the
    GPS's north and east error (shared by the samples of one fix, ``fix``: the fix time, NaN when
    not known: its own); ``Cu`` (k, 2): ``g a^T`` of a GPS-course heading the station did not
    correct (g the heading column of G), else zeros; ``CL`` (k, 2): ``g a^T L`` of one it corrected
    with a wind estimate of covariance ``L L^T``, else zeros (``Cc``: its ``g a^T``); ``D`` (k,):
    ``G s`` of the frame's known uncorrected errors ``s`` (:attr:`FrameErrors.systematic`), else
    zeros. ``packed`` (k, 20): the linear terms in the layout of ``_SB`` ... ``_VS`` when made with
    them (:func:`block_samples`), else None (:func:`_packed` concatenates them)."""

    GB: np.ndarray
    R: np.ndarray
    Gpos: np.ndarray
    fix: float
    Cu: np.ndarray
    CL: np.ndarray
    D: np.ndarray
    Cc: np.ndarray
    packed: Optional[np.ndarray] = field(default=None, compare=False, repr=False)


def sample_of(G: np.ndarray, obs: Any, fe: FrameErrors) -> Sample:
    """The consider terms of the sample whose (k, 10) Jacobian is ``G`` (ground point or ray miss)."""
    m = fe.model
    tel = obs.telemetry
    dyn = bool(getattr(tel, "dynamic", False))
    GB = G @ m.bias_map(dyn)
    R = (G * m.white_variances(dyn)) @ G.T
    k = G.shape[0]
    Cu, CL, Cc = np.zeros((k, 2)), np.zeros((k, 2)), np.zeros((k, 2))
    if m.heading_from_course:
        g = G[:, 5]
        if fe.heading_corrected:
            assert fe.wind_ne_mps is not None
            va = fe.airspeed_mps if fe.airspeed_mps is not None and math.isfinite(fe.airspeed_mps) else m.airspeed_mps
            Cc = np.outer(g, heading_wind_gradient(tel, fe.wind_ne_mps, va))
            CL = Cc @ fe.wind_sqrt()
        else:
            va = float(getattr(tel, "airspeed_mps", math.nan))
            va = va if math.isfinite(va) and va > 1.0 else m.airspeed_mps
            Cu = np.outer(g, heading_wind_gradient(_FixCourse(tel), (0.0, 0.0), va))  # the crab of the fix's course
    fix = float(getattr(tel, "gps_fix_t_s", math.nan))
    D = np.zeros(k) if fe.systematic is None else G @ np.asarray(fe.systematic, float)
    return Sample(GB, R, G[:, 0:2].copy(), fix, Cu, CL, D, Cc)


class _FixCourse:
    """The course of a record's GPS fix (its ground velocity's direction; else the record's course): an
    uncorrected GPS-course heading between fixes is the fix's course plus the gyro's heading change, so
    it misses the nose by the crab of the fix, not of the predicted course. Linearised at no wind."""

    def __init__(self, tel):
        v = np.asarray(getattr(tel, "gps_vel_ne_mps", (math.nan, math.nan)), float)
        ok = v.shape == (2,) and bool(np.all(np.isfinite(v))) and float(v @ v) > 1.0
        self.course_rad = math.atan2(v[1], v[0]) if ok else float(tel.course_rad)


def point_sample(obs: Any) -> Optional[Sample]:
    """The consider terms of an observation's ground point (north, east), or None (no ray, no errors)."""
    fe = getattr(obs, "errors", None)
    if fe is None or obs.ground_ned_m is None:
        return None
    if "point" not in fe._cache:  # once per frame, for all the point filters
        jac = fe.jacobian(obs)
        if jac is None:
            fe._cache["point"] = None
        else:
            o, d, dO, dD = jac
            fe._cache["point"] = sample_of(ground_jacobian(o, d, dO, dD, float(obs.ground_ned_m[2])), obs, fe)
    return fe._cache["point"]


# --- combining samples into an estimate's covariance ---------------------------------------------


@dataclass
class Terms:
    """The consider sums of one estimate (k the estimate's dimension): ``S_b`` (k, N_BIASES),
    ``P_white`` and ``P_gps`` (k, k), ``M_u`` and ``S_c`` (k, 2) (the crab, see the module docstring),
    ``P_prior`` (k, k) (a prior's share, the Kalman filter's x0)."""

    S_b: np.ndarray
    P_white: np.ndarray
    P_gps: np.ndarray
    M_u: np.ndarray
    S_c: np.ndarray
    P_prior: np.ndarray
    v_sys: np.ndarray
    M_c: np.ndarray

    def covariance(self, model: ErrorModel, wind: Optional[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        """(k, k) m^2: the total. ``wind``: (w_hat (2,), L (2, 2)) the latest wind the station used (or the
        forecast with L = 0), or None: the crab of uncorrected samples is not known and left out."""
        # Every known-shape term is a column block of X (a unit-normal scale each): P = X X^T + the rest.
        cols = [self.S_b * model.bias_sigmas(), self.v_sys[:, None]]
        if wind is None:
            cols.append(self.S_c)
        else:
            w, L = wind
            M = (self.M_u + self.M_c) * (model.crab_model_fraction * float(np.hypot(*w)))
            cols += [(self.M_u @ w)[:, None], self.S_c + self.M_u @ L, M]
        X = np.concatenate(cols, axis=1)
        P = X @ X.T + self.P_white + self.P_gps + self.P_prior
        return 0.5 * (P + P.T)

    def parts(self, model: ErrorModel, wind) -> dict[str, np.ndarray]:
        """The covariance split by source (for diagnostics): biases each, white, GPS per fix, crab, prior."""
        sb = self.S_b * model.bias_sigmas()
        out = {name: np.outer(sb[:, j], sb[:, j]) for j, name in enumerate(BIASES)}
        out.update(white=self.P_white, gps_white=self.P_gps, prior=self.P_prior, systematic=np.outer(self.v_sys, self.v_sys))
        if wind is None:
            out["crab"] = self.S_c @ self.S_c.T
        else:
            w, L = wind
            v, T = self.M_u @ w, self.S_c + self.M_u @ L
            M = (self.M_u + self.M_c) * (model.crab_model_fraction * float(np.hypot(*w)))
            out.update(crab_uncorrected=np.outer(v, v), crab_wind_estimate=T @ T.T, crab_model=M @ M.T)
        return out


def wind_of(model: ErrorModel, fe: Optional[FrameErrors]) -> Optional[tuple[np.ndarray, np.ndarray]]:
    """The wind the crab of the uncorrected samples is computed with: the latest estimate the station
    corrected with (``fe``), else the operator's forecast (no uncertainty), else None (not known)."""
    if fe is not None and fe.heading_corrected:
        assert fe.wind_ne_mps is not None
        return np.asarray(fe.wind_ne_mps, float), fe.wind_sqrt()
    if model.wind_forecast_ne_mps is not None:
        return np.asarray(model.wind_forecast_ne_mps, float), np.zeros((2, 2))
    return None


# The linear sums of a recursive estimate side by side in one (k, 20) array (one numpy operation per
# sample for all of them): S_b, A_fix (the open GPS fix's weight), M_u, S_c, M_c, v_sys.
_SB, _AF, _MU, _SC, _MC, _VS = slice(0, 11), slice(11, 13), slice(13, 15), slice(15, 17), slice(17, 19), slice(19, 20)
_N_LIN = 20


def _packed(s: Sample) -> np.ndarray:
    """(k, 20) a sample's linear terms in the layout of ``_SB`` ... ``_VS``."""
    if s.packed is not None:
        return s.packed
    return np.concatenate([s.GB, s.Gpos, s.Cu, s.CL, s.Cc, s.D[:, None]], axis=1)


class RecursiveConsider:
    """The consider terms of a recursive linear estimate ``x_n = (I - K_n) x_{n-1} + K_n z_n`` (the true
    average: K_n = I / n; the Kalman filter: its gain), O(1) per sample. ``prior_cov``: the covariance
    of a prior ``x_0`` that the first gains do not fully replace (the Kalman filter's P0), or None.

    Samples are entered with :meth:`defer` (their terms computed, in one vectorised pass, when
    :meth:`terms` is next asked for) or :meth:`add` (terms given)."""

    def __init__(self, model: ErrorModel, dim: int = 2, prior_cov: Optional[np.ndarray] = None):
        self.model = model
        k = self.dim = int(dim)
        self.prior_cov = None if prior_cov is None else np.asarray(prior_cov, float)
        self._sig2 = np.square(np.asarray(model.gps_white_ne_m, float))
        self._W0 = np.eye(k)
        self._lin = np.zeros((k, _N_LIN))  # S_b, A_fix, M_u, S_c, M_c, v_sys (see _SB ... _VS)
        self._P_w = np.zeros((k, k))
        self._P_closed = np.zeros((k, k))  # the GPS white of the fixes before the current one
        self._fix: Optional[float] = None
        self._last: Optional[FrameErrors] = None  # the latest frame whose heading was corrected
        self._n = 0
        self._pending: list = []  # (gain: float k of k I, or (k, k) K; observation), not yet summed

    @property
    def n(self) -> int:
        """Samples entered, deferred ones included."""
        return self._n + len(self._pending)

    def defer(self, K: np.ndarray, obs: Any) -> None:
        """A sample entered the estimate with gain ``K`` (k, k): its terms (:func:`point_sample`) are
        summed when :meth:`terms` is next asked for, with the other deferred ones in one vectorised pass."""
        K = np.asarray(K, float)
        if self.dim == 2 and K.shape == (2, 2):
            (k00, k01), (k10, k11) = K.tolist()
            if k01 == 0.0 and k10 == 0.0 and k00 == k11:  # k I (the true average's, an isotropic Kalman filter's)
                self._pending.append((k00, obs))
                return
        self._pending.append((K.copy(), obs))

    def _flush(self) -> None:
        pend, self._pending = self._pending, []
        if not pend:
            return
        samples = _present(point_samples([o for _, o in pend]))
        i = 0
        while i < len(pend):
            j = i
            while j < len(pend) and isinstance(pend[j][0], float):
                j += 1
            if j - i > 1:  # a run of scalar gains: summed at once
                self._add_scalars(np.array([k for k, _ in pend[i:j]]), samples[i:j], [o.errors for _, o in pend[i:j]])
            elif j - i == 1:
                self._add_scalar(pend[i][0], samples[i], pend[i][1].errors)
            else:
                j = i + 1
                self.add(pend[i][0], samples[i], pend[i][1].errors)
            i = j

    def _new_fix(self, fix: float) -> None:
        """A sample of another GPS fix than the open one's (NaN: every sample its own): close it."""
        A = self._lin[:, _AF]
        self._P_closed = self._P_closed + (A * self._sig2) @ A.T
        self._lin[:, _AF] = 0.0
        self._fix = fix

    def add(self, K: np.ndarray, s: Sample, fe: FrameErrors) -> None:
        """A sample entered the estimate with gain ``K`` (k, k), its terms ``s``."""
        K = np.asarray(K, float)
        if self.dim == 2 and K.shape == (2, 2):
            (k00, k01), (k10, k11) = K.tolist()
            if k01 == 0.0 and k10 == 0.0 and k00 == k11:  # k I (the true average's, an isotropic Kalman filter's)
                self._add_scalar(k00, s, fe)
                return
        F = np.eye(self.dim) - K
        if self._fix is None or not (s.fix == self._fix):
            self._new_fix(s.fix)
        self._P_closed = F @ self._P_closed @ F.T
        self._lin = F @ self._lin + K @ _packed(s)  # every linear sum: x_n = F x_{n-1} + K z_n
        self._W0 = F @ self._W0
        self._P_w = F @ self._P_w @ F.T + K @ s.R @ K.T
        if fe.heading_corrected:
            self._last = fe
        self._n += 1

    def _add_scalar(self, k: float, s: Sample, fe: FrameErrors) -> None:
        """:meth:`add` with K = k I, in scalar products (the same sums)."""
        f = 1.0 - k
        if self._fix is None or not (s.fix == self._fix):
            self._new_fix(s.fix)
        self._P_closed = (f * f) * self._P_closed
        self._lin = f * self._lin + k * _packed(s)
        self._W0 = f * self._W0
        self._P_w = (f * f) * self._P_w + (k * k) * s.R
        if fe.heading_corrected:
            self._last = fe
        self._n += 1

    def _add_scalars(self, k: np.ndarray, samples: list, fes: list) -> None:
        """:meth:`_add_scalar` of n samples in turn (gains ``k`` (n,)), summed with their final weights
        ``w_i = k_i prod_{j > i} (1 - k_j)``: the same sums, vectorised."""
        f = 1.0 - k
        after = np.append(np.cumprod(f[::-1])[::-1][1:], 1.0)  # prod_{j > i} f_j
        F = float(f[0] * after[0])  # prod of all f
        w = k * after
        X = np.array([_packed(s) for s in samples])  # (n, k, 20)
        R = np.array([s.R for s in samples])
        sig2 = self._sig2
        # GPS fixes: runs of equal fix times (NaN: each its own), the first perhaps the open one's
        fix = np.array([s.fix for s in samples], float)
        new = np.ones(fix.size, bool)
        new[1:] = ~(fix[1:] == fix[:-1])
        cont = self._fix is not None and bool(fix[0] == self._fix)
        new[0] = not cont
        group = np.cumsum(new) - (0 if cont else 1)  # group 0: the open fix continued, or the block's first
        A = np.zeros((int(group[-1]) + 1, self.dim, 2))
        np.add.at(A, group, w[:, None, None] * X[:, :, _AF])
        old = F * self._lin[:, _AF]
        if cont:
            A[0] += old
            P_closed = (F * F) * self._P_closed
        else:
            P_closed = (F * F) * self._P_closed + (old * sig2) @ old.T
        self._P_closed = P_closed + np.einsum("fij,j,fkj->ik", A[:-1], sig2, A[:-1])
        self._lin = F * self._lin + np.einsum("n,nij->ij", w, X)
        self._lin[:, _AF] = A[-1]
        self._fix = float(fix[-1])
        self._W0 = F * self._W0
        self._P_w = (F * F) * self._P_w + np.einsum("n,nij->ij", w * w, R)
        for fe in reversed(fes):
            if fe.heading_corrected:
                self._last = fe
                break
        self._n += len(samples)

    def terms(self) -> Terms:
        self._flush()
        A = self._lin[:, _AF]
        P_gps = self._P_closed + (A * self._sig2) @ A.T
        prior = np.zeros((self.dim, self.dim)) if self.prior_cov is None else self._W0 @ self.prior_cov @ self._W0.T
        L = self._lin.copy()
        return Terms(L[:, _SB], self._P_w.copy(), P_gps, L[:, _MU], L[:, _SC], prior, L[:, 19], L[:, _MC])

    def covariance(self) -> np.ndarray:
        terms = self.terms()  # first: flushes the deferred samples (and their latest wind)
        return terms.covariance(self.model, wind_of(self.model, self._last))


def batch_terms(M: np.ndarray, w: np.ndarray, samples: dict[str, np.ndarray], gps_white_ne_m) -> Terms:
    """The consider sums of an estimate ``x = M sum_i w_i z_i`` (M (k, k) common, w (n,) per sample)
    from stacked sample arrays ``samples``: ``GB`` (n, k, N_BIASES), ``R`` (n, k, k), ``Gpos`` (n, k, 2),
    ``fix`` (n,), ``Cu``, ``CL`` (n, k, 2). O(n)."""
    w = np.asarray(w, float)
    k = M.shape[0]
    if w.size == 0:
        z = np.zeros((k, 2))
        return Terms(np.zeros((k, N_BIASES)), np.zeros((k, k)), np.zeros((k, k)), z, z.copy(), np.zeros((k, k)), np.zeros(k), z.copy())
    S_b = M @ np.einsum("n,nij->ij", w, samples["GB"])
    P_w = M @ np.einsum("n,nij->ij", w * w, samples["R"]) @ M.T
    fix = np.asarray(samples["fix"], float)
    fix = np.where(np.isfinite(fix), fix, -1.0 - np.arange(fix.size))  # NaN: each its own
    _, group = np.unique(fix, return_inverse=True)
    A = np.zeros((int(group.max()) + 1, k, 2))
    np.add.at(A, group, w[:, None, None] * samples["Gpos"])
    sig2 = np.square(np.asarray(gps_white_ne_m, float))
    P_gps = M @ np.einsum("fij,j,fkj->ik", A, sig2, A) @ M.T
    M_u = M @ np.einsum("n,nij->ij", w, samples["Cu"])
    S_c = M @ np.einsum("n,nij->ij", w, samples["CL"])
    v_sys = M @ (w @ samples["D"])
    M_c = M @ np.einsum("n,nij->ij", w, samples["Cc"])
    return Terms(S_b, P_w, P_gps, M_u, S_c, np.zeros((k, k)), v_sys, M_c)


def stack(samples: list[Sample]) -> dict[str, np.ndarray]:
    """The arrays :func:`batch_terms` takes, from a list of samples."""
    return {
        "GB": np.array([s.GB for s in samples]),
        "R": np.array([s.R for s in samples]),
        "Gpos": np.array([s.Gpos for s in samples]),
        "fix": np.array([s.fix for s in samples], float),
        "Cu": np.array([s.Cu for s in samples]),
        "CL": np.array([s.CL for s in samples]),
        "D": np.array([s.D for s in samples]),
        "Cc": np.array([s.Cc for s in samples]),
    }


# --- the same terms for a block of samples (vectorised; what the estimators use) -----------------
#
# The estimators defer their consider terms: a sample's terms are computed when a covariance is
# asked for, for every sample deferred since, in one vectorised pass (a --no-render flight asks
# once, at its end; a recorded one every frame, and then the block is one sample). The per-sample
# functions above are the reference the block functions are tested against.


def _present(samples: list[Optional[Sample]]) -> list[Sample]:
    """``samples`` without None: the estimators defer only observations with a ray and a ground point."""
    out = [s for s in samples if s is not None]
    if len(out) != len(samples):
        raise ValueError("a deferred observation has no ray or no ground point (no consider terms)")
    return out


def ray_jacobians(pixel_xy: np.ndarray, pos_ned_m: np.ndarray, att_rad: np.ndarray, gimbal_rad: np.ndarray,
                  intrinsics: CameraIntrinsics, mount: MountGeometry):  # aligned by hand # fmt: skip
    """:func:`ray_jacobian` of n samples at once: ``(o, d, dO, dD)`` with shapes (n, 3), (n, 3),
    (n, 3, 10), (n, 3, 10), from the (n, 2) pixels and the (n, 3) / (n, 3) / (n, 2) telemetry."""
    if mount.is_zero:  # analytic, vectorised (~1 us a sample)
        return _ray_jacobians_analytic(
            np.asarray(pixel_xy, float).reshape(-1, 2), np.asarray(pos_ned_m, float).reshape(-1, 3),
            np.asarray(att_rad, float).reshape(-1, 3), np.asarray(gimbal_rad, float).reshape(-1, 2), intrinsics,
        )  # aligned by hand # fmt: skip
    x0 = np.concatenate([pos_ned_m, att_rad, gimbal_rad, pixel_xy], axis=1)  # (n, 10)
    n = x0.shape[0]
    steps = np.diag(_STEP)
    rows = np.concatenate([x0[:, None], x0[:, None] + steps, x0[:, None] - steps], axis=1).reshape(-1, N_TERMS)  # (n * 21, 10)
    k = intrinsics
    ray = _gimbal_ray_to_ned((rows[:, 8] - k.ox_px) / k.fx_px, (rows[:, 9] - k.oy_px) / k.fy_px, rows[:, 3:6], rows[:, 6:8])
    d = ray / np.sqrt(np.einsum("ni,ni->n", ray, ray))[:, None]
    o = rows[:, 0:3] if mount.is_zero else camera_center_ned(rows[:, 0:3], rows[:, 3:6], rows[:, 6:8], mount)
    d = d.reshape(n, 2 * N_TERMS + 1, 3)
    o = o.reshape(n, 2 * N_TERMS + 1, 3)
    m = N_TERMS
    h = 2.0 * _STEP[None, :, None]
    dO = ((o[:, 1 : m + 1] - o[:, m + 1 :]) / h).transpose(0, 2, 1)
    dD = ((d[:, 1 : m + 1] - d[:, m + 1 :]) / h).transpose(0, 2, 1)
    return o[:, 0].copy(), d[:, 0].copy(), dO, dD


def ground_jacobians(o: np.ndarray, d: np.ndarray, dO: np.ndarray, dD: np.ndarray, ground_down_m: np.ndarray) -> np.ndarray:
    """:func:`ground_jacobian` of n samples: (n, 2, 10), ``ground_down_m`` (n,)."""
    lam = (ground_down_m - o[:, 2]) / d[:, 2]
    dlam = -(dO[:, 2] + lam[:, None] * dD[:, 2]) / d[:, 2, None]
    return (dO + lam[:, None, None] * dD + d[:, :, None] * dlam[:, None, :])[:, :2]


def ray_displacement_jacobians(o: np.ndarray, d: np.ndarray, dO: np.ndarray, dD: np.ndarray, range_m: np.ndarray) -> np.ndarray:
    """:func:`ray_displacement_jacobian` of n samples: (n, 3, 10), ``range_m`` (n,)."""
    P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    return np.einsum("nij,njt->nit", P, dO + range_m[:, None, None] * dD)


def _heading_wind_gradients(v_ne: np.ndarray, course_rad: np.ndarray, wind_ne: np.ndarray, airspeed_mps: np.ndarray) -> np.ndarray:
    """:func:`heading_wind_gradient` of n records: (n, 2), from their (n, 2) fix ground velocities (NaN:
    none), (n,) courses, (n, 2) winds and (n,) airspeeds."""
    dv = v_ne - wind_ne
    n2 = np.einsum("ni,ni->n", dv, dv)
    with np.errstate(invalid="ignore"):
        use_v = np.isfinite(n2) & (n2 > 1.0)
    s, c = np.sin(course_rad), np.cos(course_rad)
    ratio = np.clip((s * wind_ne[:, 0] - c * wind_ne[:, 1]) / airspeed_mps, -0.99, 0.99)
    by_course = np.stack([-s, c], axis=1) / (airspeed_mps * np.sqrt(1.0 - ratio * ratio))[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        by_v = np.stack([-dv[:, 1], dv[:, 0]], axis=1) / n2[:, None]
    return np.where(use_v[:, None], by_v, by_course)


_NAN2 = (math.nan, math.nan)


def block_samples(G: np.ndarray, obs_list: list) -> list[Sample]:
    """:func:`sample_of` of n observations (one declared model, :func:`uniform`) whose (n, k, 10)
    Jacobians are ``G``, vectorised."""
    fes = [o.errors for o in obs_list]
    m = fes[0].model
    n, k = G.shape[0], G.shape[1]
    tels = [o.telemetry for o in obs_list]
    dyn = np.array([bool(getattr(t, "dynamic", False)) for t in tels])
    B = np.where(dyn[:, None, None], m.bias_map(True)[None], m.bias_map(False)[None])
    V = np.where(dyn[:, None], m.white_variances(True)[None], m.white_variances(False)[None])
    GB = np.einsum("nkt,ntb->nkb", G, B)
    R = np.einsum("nkt,nt,nlt->nkl", G, V, G)
    Cu, CL, Cc = np.zeros((n, k, 2)), np.zeros((n, k, 2)), np.zeros((n, k, 2))
    if m.heading_from_course:
        g = G[:, :, 5]
        vel = np.array([getattr(t, "gps_vel_ne_mps", _NAN2) for t in tels], float).reshape(n, 2)
        course = np.array([float(t.course_rad) for t in tels])
        corr = np.array([fe.heading_corrected for fe in fes])
        if corr.any():
            i = np.flatnonzero(corr)
            va = np.array([fes[j].airspeed_mps if fes[j].airspeed_mps is not None and math.isfinite(fes[j].airspeed_mps)
                           else m.airspeed_mps for j in i], float)  # aligned by hand # fmt: skip
            w = np.array([fes[j].wind_ne_mps for j in i], float).reshape(-1, 2)
            a = _heading_wind_gradients(vel[i], course[i], w, va)
            Cc[i] = g[i][:, :, None] * a[:, None, :]
            CL[i] = np.einsum("nkj,njl->nkl", Cc[i], np.array([fes[j].wind_sqrt() for j in i]))
        if not corr.all():
            i = np.flatnonzero(~corr)
            va = np.array([float(getattr(tels[j], "airspeed_mps", math.nan)) for j in i])
            va = np.where(np.isfinite(va) & (va > 1.0), va, m.airspeed_mps)
            v = vel[i]
            with np.errstate(invalid="ignore"):
                ok = np.all(np.isfinite(v), axis=1) & (np.einsum("ni,ni->n", v, v) > 1.0)
            chi = np.where(ok, np.arctan2(v[:, 1], v[:, 0]), course[i])  # _FixCourse: the fix's course
            a = _heading_wind_gradients(np.full((i.size, 2), np.nan), chi, np.zeros((i.size, 2)), va)
            Cu[i] = g[i][:, :, None] * a[:, None, :]
    fix = np.array([float(getattr(t, "gps_fix_t_s", math.nan)) for t in tels])
    sys_ = np.array([np.zeros(N_TERMS) if fe.systematic is None else np.asarray(fe.systematic, float) for fe in fes])
    D = np.einsum("nkt,nt->nk", G, sys_)
    Gpos = G[:, :, 0:2].copy()
    X = np.concatenate([GB, Gpos, Cu, CL, Cc, D[:, :, None]], axis=2)  # (n, k, 20): _packed of each, at once
    return [Sample(GB[j], R[j], Gpos[j], float(fix[j]), Cu[j], CL[j], D[j], Cc[j], X[j]) for j in range(n)]


def uniform(obs_list: list) -> bool:
    """Whether observations share one camera, one mount and one declared model (one block)."""
    o0 = obs_list[0]
    k0, m0, e0 = o0.intrinsics, o0.mount, o0.errors.model
    return all((o.intrinsics is k0 or o.intrinsics == k0) and (o.mount is m0 or o.mount == m0)
               and (o.errors.model is e0 or o.errors.model == e0) for o in obs_list)  # aligned by hand # fmt: skip


def jacobians_of(obs_list: list):
    """:func:`ray_jacobians` of observations that all have a ray: those not yet in their
    :class:`FrameErrors`' cache in one pass (then cached; one camera and mount, else one by one),
    stacked with the others."""
    todo = [o for o in obs_list if "ray" not in o.errors._cache]
    if todo and not uniform(todo):
        for x in todo:
            x.errors.jacobian(x)
        todo = []
    if todo:
        tels = [o.telemetry for o in todo]
        o, d, dO, dD = ray_jacobians(
            np.array([x.pixel_xy for x in todo], float).reshape(-1, 2),
            np.array([t.pos_ned_m for t in tels], float).reshape(-1, 3),
            np.array([t.att_rad for t in tels], float).reshape(-1, 3),
            np.array([t.gimbal_rad for t in tels], float).reshape(-1, 2),
            todo[0].intrinsics,
            todo[0].mount,
        )
        for j, x in enumerate(todo):
            x.errors._cache["ray"] = (o[j], d[j], dO[j], dD[j])
        if len(todo) == len(obs_list):
            return o, d, dO, dD
    rays = [x.errors._cache["ray"] for x in obs_list]
    return tuple(np.array([r[i] for r in rays]) for i in range(4))


def point_samples(obs_list: list) -> list[Optional[Sample]]:
    """:func:`point_sample` of each observation, those not yet cached in one vectorised pass (and
    cached in their :class:`FrameErrors`, for the other estimators)."""
    todo = [o for o in obs_list if o.errors is not None and "point" not in o.errors._cache]
    if len(todo) > 1:
        for o in [o for o in todo if o.ground_ned_m is None or o.pixel_xy is None or o.ray_dir_ned is None]:
            o.errors._cache["point"] = None
        todo = [o for o in todo if "point" not in o.errors._cache]
    if len(todo) > 1 and uniform(todo):
        o, d, dO, dD = jacobians_of(todo)
        G = ground_jacobians(o, d, dO, dD, np.array([float(x.ground_ned_m[2]) for x in todo]))
        for x, s in zip(todo, block_samples(G, todo)):
            x.errors._cache["point"] = s
    return [point_sample(o) for o in obs_list]


class SampleWindow:
    """The consider terms of a window's samples, each with weight 1 / n (a moving average of its n
    newest): observations are appended as they come and their terms computed when :meth:`terms` is
    asked for (those appended since, in one vectorised pass); the window's sums are kept as samples
    enter and leave, so that a covariance asked every frame costs O(1), not O(n)."""

    def __init__(self, gps_white_ne_m) -> None:
        self._sig2 = np.square(np.asarray(gps_white_ne_m, float))
        self._rows: collections.deque = collections.deque()  # (X (2, 20), R (2, 2), fix key, Gpos (2, 2))
        self._pending: list = []  # observations appended after the rows
        self._sum_X = np.zeros((2, _N_LIN))  # sum of the packed linear terms (_SB ... _VS; _AF unused)
        self._sum_R = np.zeros((2, 2))
        self._fixes: dict = {}  # fix key -> [count, sum of Gpos (2, 2)] (NaN fix: each sample its own key)
        self._own = 0

    def __len__(self) -> int:
        return len(self._rows) + len(self._pending)

    def append(self, obs: Any) -> None:
        self._pending.append(obs)

    def keep_last(self, n: int) -> None:
        """Drop all but the newest ``n`` samples."""
        drop = max(0, len(self) - int(n))
        while drop and self._rows:
            X, R, key, G = self._rows.popleft()
            self._sum_X -= X
            self._sum_R -= R
            g = self._fixes[key]
            g[0] -= 1
            if g[0]:
                g[1] = g[1] - G
            else:
                del self._fixes[key]
            drop -= 1
        del self._pending[:drop]

    def _flush(self) -> None:
        if not self._pending:
            return
        for s in _present(point_samples(self._pending)):
            X = _packed(s)
            self._sum_X += X
            self._sum_R += s.R
            if math.isnan(s.fix):
                self._own += 1
                key: Any = ("own", self._own)
            else:
                key = s.fix
            g = self._fixes.get(key)
            if g is None:
                self._fixes[key] = [1, s.Gpos.copy()]
            else:
                g[0] += 1
                g[1] = g[1] + s.Gpos
            self._rows.append((X, s.R, key, s.Gpos))
        self._pending = []

    def terms(self) -> Terms:
        """The consider sums of the window's mean (weights 1 / n)."""
        self._flush()
        n = len(self._rows)
        if not n:
            return batch_terms(np.eye(2), np.zeros(0), {}, self._sig2)
        A = np.array([g[1] for g in self._fixes.values()])  # (fixes, 2, 2): each fix's summed response
        P_gps = np.einsum("fij,j,fkj->ik", A, self._sig2, A) / (n * n)
        X = self._sum_X / n
        return Terms(X[:, _SB], self._sum_R / (n * n), P_gps, X[:, _MU], X[:, _SC], np.zeros((2, 2)), X[:, 19], X[:, _MC])
