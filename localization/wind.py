"""Wind from the wind triangle: fit the air-mass velocity to GPS ground velocity and airspeed.

In level flight with no sideslip the ground velocity is the air-relative
velocity plus the wind, ``v_g = Va [cos psi, sin psi] + w``, so over a turn the
ground-velocity vectors lie on a circle of radius ``Va`` centred on the wind
``w``. The thesis's telemetry reports the GPS course as the heading; in wind the
two differ by the crab angle, and :func:`heading_from_wind` gives the corrected
heading once ``w`` is known.

Conventions (world NED, see docs/frames.md):

- ``wind_ne_mps`` is the **air-mass velocity** (north, east), m/s: the
  direction the air moves TO. A meteorological wind of ``speed`` blowing FROM
  ``from_deg`` (the convention of ``sim.vehicle.wind.SteadyWind``) is
  ``speed * [cos(from + 180 deg), sin(from + 180 deg)]``; e.g. 2 m/s from 270
  deg (a westerly) is ``[0, 2]``. :func:`wind_from_meteo` converts.
- ``ground_vel_ne_mps`` is the GPS ground velocity (north, east), m/s.
- ``airspeed_mps`` is the measured (pitot) true airspeed, m/s. The model is
  ``|v_g - w| = k * Va_measured``; ``k`` (``airspeed_scale``) absorbs a pitot
  scale error: a pitot reading 5 % high gives ``k = 1 / 1.05``.
- Angles are radians, clockwise from north (heading, course).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Optional

import numpy as np

__all__ = [
    "WindEstimate",
    "estimate_wind",
    "WindEstimator",
    "course_spread_rad",
    "heading_from_wind",
    "crab_angle_rad",
    "wind_from_meteo",
    "ground_speed_mps",
    "EqualAngleSampler",
]


@dataclass(frozen=True)
class WindEstimate:
    """Result of a wind-triangle fit.

    ``wind_ne_mps`` (2,) air-mass velocity (north, east), m/s.
    ``airspeed_scale`` k in ``|v_g - w| = k * Va`` (1.0 when not fitted).
    ``covariance`` (2, 2) of (w_n, w_e) in (m/s)^2, or (3, 3) of (w_n, w_e, k)
    when k was fitted. ``residual_rms_mps`` RMS of ``|v_g - w| - k Va``, m/s.
    ``n`` number of samples used.
    """

    wind_ne_mps: np.ndarray
    airspeed_scale: float
    covariance: np.ndarray
    residual_rms_mps: float
    n: int

    @property
    def wind_covariance(self) -> np.ndarray:
        """(2, 2) covariance of (w_n, w_e), (m/s)^2, whether or not k was fitted."""
        return self.covariance[:2, :2]

    @property
    def speed_mps(self) -> float:
        return float(np.hypot(*self.wind_ne_mps))

    @property
    def from_deg(self) -> float:
        """Meteorological direction the wind blows FROM, degrees in [0, 360)."""
        return float(np.degrees(np.arctan2(-self.wind_ne_mps[1], -self.wind_ne_mps[0])) % 360.0)


def wind_from_meteo(speed_mps, from_deg) -> np.ndarray:
    """Air-mass velocity (..., 2) (north, east) m/s of a wind of ``speed_mps`` blowing FROM ``from_deg``."""
    to = np.radians(np.asarray(from_deg, float) + 180.0)
    s = np.asarray(speed_mps, float)
    return np.stack([s * np.cos(to), s * np.sin(to)], axis=-1)


def course_spread_rad(ground_vel_ne_mps) -> float:
    """Angular extent (rad, 0..2 pi) of the smallest arc holding every ground course of (N, 2) velocities.

    360 deg minus the largest gap between sorted courses: a full orbit gives
    nearly 2 pi, a straight leg 0.
    """
    v = np.asarray(ground_vel_ne_mps, float).reshape(-1, 2)
    if v.shape[0] < 2:
        return 0.0
    c = np.sort(np.arctan2(v[:, 1], v[:, 0]))
    gaps = np.diff(np.concatenate([c, c[:1] + 2.0 * np.pi]))
    return float(2.0 * np.pi - gaps.max())


def _kasa(v: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic circle fit: |v|^2 = 2 v.w + (R^2 - |w|^2), linear in (w, R^2 - |w|^2)."""
    A = np.column_stack([2.0 * v, np.ones(v.shape[0])])
    sol, *_ = np.linalg.lstsq(A, np.einsum("ij,ij->i", v, v), rcond=None)
    w = sol[:2]
    r2 = sol[2] + w @ w
    return w, float(np.sqrt(max(r2, 0.0)))


def estimate_wind(
    ground_vel_ne_mps,
    airspeed_mps,
    *,
    fit_airspeed_scale: bool = True,
    min_course_spread_deg: float = 30.0,
) -> WindEstimate:
    """Batch wind-triangle fit of (N, 2) ground velocities (m/s) and (N,) airspeeds (m/s).

    Minimises ``sum (|v_g,i - w| - k Va_i)^2`` over ``w`` (and ``k`` when
    ``fit_airspeed_scale``), starting from the algebraic (Kasa) circle fit. The
    covariance is ``s^2 (J^T J)^-1`` with ``s^2`` the residual variance
    (``N - p`` degrees of freedom), i.e. it assumes independent, equal-variance
    residuals (velocity noise along the radius plus airspeed noise).

    Raises ValueError if the inputs are malformed or cannot determine the wind:
    fewer than 3 finite samples (4 when k is fitted), or ground courses spanning
    less than ``min_course_spread_deg`` (the circle's centre is then
    unobservable: fly a turn of at least that much, ideally a full orbit).
    """
    v = np.asarray(ground_vel_ne_mps, float)
    va = np.asarray(airspeed_mps, float)
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError(f"ground_vel_ne_mps must be (N, 2) (north, east) m/s, got shape {v.shape}")
    va = np.broadcast_to(va, (v.shape[0],)) if va.ndim == 0 else va
    if va.shape != (v.shape[0],):
        raise ValueError(f"airspeed_mps must be (N,) matching ground_vel_ne_mps (N={v.shape[0]}), got {va.shape}")
    keep = np.isfinite(v).all(axis=1) & np.isfinite(va)
    v, va = v[keep], va[keep]
    p = 3 if fit_airspeed_scale else 2
    n_min = p + 1  # one spare degree of freedom so that the residual variance exists
    if v.shape[0] < n_min:
        raise ValueError(
            f"wind fit needs at least {n_min} finite samples (fit_airspeed_scale={fit_airspeed_scale}), "
            f"got {v.shape[0]}: collect more ground-velocity/airspeed pairs over a turn"
        )
    spread = np.degrees(course_spread_rad(v))
    if spread < min_course_spread_deg:
        raise ValueError(
            f"ground courses span only {spread:.1f} deg; the wind needs at least {min_course_spread_deg:.0f} deg "
            "of turning (a full orbit is best): the circle's centre is not determined by a nearly straight leg"
        )
    if np.any(va <= 0.0):
        raise ValueError("airspeed_mps must be positive (m/s)")

    w0, r0 = _kasa(v)
    va_mean = float(va.mean())
    x0 = np.array([w0[0], w0[1], r0 / va_mean]) if fit_airspeed_scale else w0.copy()
    if not np.all(np.isfinite(x0)):
        x0 = np.array([0.0, 0.0, 1.0])[:p]

    def split(x):
        return x[:2], (x[2] if fit_airspeed_scale else 1.0)

    def resid(x):
        w, k = split(x)
        return np.hypot(v[:, 0] - w[0], v[:, 1] - w[1]) - k * va

    def jac(x):
        w, _ = split(x)
        d = v - w
        r = np.hypot(d[:, 0], d[:, 1])
        r = np.where(r > 0.0, r, 1.0)  # a sample exactly at the centre has no defined radial direction
        cols = [-d[:, 0] / r, -d[:, 1] / r]
        if fit_airspeed_scale:
            cols.append(-va)
        return np.column_stack(cols)

    from scipy.optimize import least_squares  # (lazy: scipy.optimize costs ~0.5 s to import)

    sol = least_squares(resid, x0, jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    x = sol.x
    r = resid(x)
    J = jac(x)
    n = v.shape[0]
    dof = n - p
    s2 = float(r @ r) / dof
    JtJ = J.T @ J
    if np.linalg.cond(JtJ) > 1e12:
        raise ValueError("the wind is not determined by these samples (singular fit): fly a wider turn, ideally a full orbit")
    cov = s2 * np.linalg.inv(JtJ)
    w, k = split(x)
    return WindEstimate(
        wind_ne_mps=np.array(w, float),
        airspeed_scale=float(k),
        covariance=0.5 * (cov + cov.T),
        residual_rms_mps=float(np.sqrt(np.mean(r * r))),
        n=n,
    )


class WindEstimator:
    """Streaming wind-triangle fit over a sliding time window.

    Call :meth:`add` at the telemetry rate and :meth:`estimate` whenever a
    wind is wanted. The fit (:func:`estimate_wind`) is redone at most every
    ``refit_period_s`` of sample time and only once the window holds at least
    ``min_samples`` samples whose courses span ``min_course_spread_deg``;
    before that :meth:`estimate` returns None. Samples older than
    ``window_s`` before the newest are dropped. Non-finite samples are ignored.
    """

    def __init__(
        self,
        window_s: float = 120.0,
        min_samples: int = 20,
        min_course_spread_deg: float = 90.0,
        refit_period_s: float = 1.0,
        fit_airspeed_scale: bool = True,
    ):
        if not window_s > 0.0:
            raise ValueError(f"window_s must be > 0 s, got {window_s}")
        if min_samples < (4 if fit_airspeed_scale else 3):
            raise ValueError(f"min_samples must be >= {4 if fit_airspeed_scale else 3} for this fit, got {min_samples}")
        if not 0.0 <= min_course_spread_deg <= 360.0:
            raise ValueError(f"min_course_spread_deg must be in [0, 360], got {min_course_spread_deg}")
        if not refit_period_s >= 0.0:
            raise ValueError(f"refit_period_s must be >= 0 s, got {refit_period_s}")
        self.window_s = float(window_s)
        self.min_samples = int(min_samples)
        self.min_course_spread_deg = float(min_course_spread_deg)
        self.refit_period_s = float(refit_period_s)
        self.fit_airspeed_scale = bool(fit_airspeed_scale)
        self._buf: deque[tuple[float, float, float, float]] = deque()
        self._t_last: Optional[float] = None
        self._t_fit: Optional[float] = None
        self._cached: Optional[WindEstimate] = None

    def __len__(self) -> int:
        return len(self._buf)

    @property
    def fit_t_s(self) -> Optional[float]:
        """Sample time (s) of the newest sample the current fit used (None before the first attempt)."""
        return self._t_fit

    def add(self, t_s: float, ground_vel_ne_mps, airspeed_mps: float) -> None:
        """Append one sample: time (s, non-decreasing), ground velocity (2,) m/s, airspeed m/s."""
        t = float(t_s)
        if self._t_last is not None and t < self._t_last:
            raise ValueError(f"t_s must not decrease: got {t} after {self._t_last}")
        vn, ve = (float(x) for x in np.asarray(ground_vel_ne_mps, float).reshape(2))
        va = float(airspeed_mps)
        if not np.isfinite([t, vn, ve, va]).all():
            return
        self._t_last = t
        self._buf.append((t, vn, ve, va))
        while self._buf and self._buf[0][0] < t - self.window_s:
            self._buf.popleft()

    def estimate(self) -> Optional[WindEstimate]:
        """The latest fit over the window, or None until the data determine the wind."""
        if self._t_last is None:
            return None
        if self._t_fit is not None and self._t_last - self._t_fit < self.refit_period_s:
            return self._cached
        self._t_fit = self._t_last
        self._cached = None
        if len(self._buf) < self.min_samples:
            return None
        a = np.asarray(self._buf)
        try:
            self._cached = estimate_wind(
                a[:, 1:3],
                a[:, 3],
                fit_airspeed_scale=self.fit_airspeed_scale,
                min_course_spread_deg=self.min_course_spread_deg,
            )
        except ValueError:
            self._cached = None  # not yet determinable (too little turning, singular): keep collecting
        return self._cached


def heading_from_wind(ground_vel_ne_mps, wind_ne_mps) -> np.ndarray:
    """Air-relative heading (rad, clockwise from north, in (-pi, pi]) of ``v_g - w``.

    ``ground_vel_ne_mps`` (..., 2) and ``wind_ne_mps`` (..., 2) broadcast; the
    result has the broadcast leading shape. This is the crab-corrected heading
    to use where the GPS course stands in for the heading (sideslip ~ 0).
    """
    d = np.asarray(ground_vel_ne_mps, float) - np.asarray(wind_ne_mps, float)
    return np.arctan2(d[..., 1], d[..., 0])


def crab_angle_rad(course_rad, wind_ne_mps, airspeed_mps) -> np.ndarray:
    """Crab angle = heading - course (rad) needed to hold ground course ``course_rad`` in wind.

    ``asin(w_left / Va)`` with ``w_left = w_n sin(chi) - w_e cos(chi)`` the
    air-mass velocity component towards the LEFT of the track. Positive means
    the nose points to the right of (clockwise from) the ground track, i.e. into
    a wind coming from the right. ``course_rad`` (...), ``wind_ne_mps`` (..., 2),
    ``airspeed_mps`` (...) broadcast. NaN where ``|w_left| > Va`` (the track
    cannot be held).
    """
    chi = np.asarray(course_rad, float)
    w = np.asarray(wind_ne_mps, float)
    w_left = w[..., 0] * np.sin(chi) - w[..., 1] * np.cos(chi)
    ratio = w_left / np.asarray(airspeed_mps, float)
    with np.errstate(invalid="ignore"):
        return np.where(np.abs(ratio) <= 1.0, np.arcsin(np.clip(ratio, -1.0, 1.0)), np.nan)


def ground_speed_mps(air_heading_rad, wind_ne_mps, airspeed_mps) -> np.ndarray:
    """Ground speed (m/s) ``|Va [cos psi, sin psi] + w|`` of the wind triangle at air heading ``psi``.

    ``air_heading_rad`` (...), ``wind_ne_mps`` (..., 2), ``airspeed_mps`` (...) broadcast (true
    airspeed, i.e. ``k Va_measured`` of a fit)."""
    psi = np.asarray(air_heading_rad, float)
    va = np.asarray(airspeed_mps, float)
    w = np.asarray(wind_ne_mps, float)
    return np.hypot(va * np.cos(psi) + w[..., 0], va * np.sin(psi) + w[..., 1])


class EqualAngleSampler:
    """Keep samples in proportion to the ground speed, so an orbit's stretches weigh the same.

    Frames come at a fixed rate in time, but in wind the aircraft spends longer on the upwind
    side of an orbit (ground speed ``Va - |w|``) than on the downwind side (``Va + |w|``): a
    plain average of the samples then weighs each stretch of the orbit by ``1 / Vg``, and an
    error that turns with the orbit (a constant heading, roll or pitch bias) no longer averages
    out. Keeping each sample with probability ``Vg / (Va + |w|)`` makes the kept samples
    uniform in arc length, i.e. in orbit angle for a circle. The choice is deterministic: a
    credit grows by that ratio per offered sample and a sample is kept whenever the credit
    reaches 1 (then 1 is spent), so about ``sum(ratio)`` of the samples are kept, spread evenly.
    """

    def __init__(self):
        self._credit = 0.0

    @staticmethod
    def keep_ratio(air_heading_rad: float, wind_ne_mps, airspeed_mps: float) -> float:
        """``Vg / (Va + |w|)`` in [0, 1] at air heading ``psi`` (rad); 1 for invalid input."""
        va = float(airspeed_mps)
        w = np.asarray(wind_ne_mps, float).reshape(2)
        vmax = va + float(np.hypot(*w))
        vg = float(ground_speed_mps(air_heading_rad, w, va))
        if not (np.isfinite(vg) and np.isfinite(vmax) and vmax > 0.0):
            return 1.0
        return min(max(vg / vmax, 0.0), 1.0)

    def offer(self, ratio: float) -> bool:
        """True if the sample offered with keep ratio ``ratio`` (0..1) is kept."""
        self._credit += min(max(float(ratio), 0.0), 1.0)
        if self._credit >= 1.0 - 1e-12:
            self._credit -= 1.0
            return True
        return False
