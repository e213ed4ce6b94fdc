"""Joint target position and constant telemetry biases by batch nonlinear least squares.

Unknowns theta = [north, east, (down), b_roll, b_pitch, b_heading, b_az, b_el, b_alt]
(m, rad, m). A bias is reported minus true, so the corrected telemetry of frame i is
att_i - b_att, gimbal_i - b_gim, and down_i + b_alt (a reported altitude too high by b_alt).
Residuals (dimensionless):

    r_i     = (project(p, pos_i + b_alt e3, att_i - b_att, gim_i - b_gim) - q_i) / sigma_px   (2 per frame)
    r_prior = b_j / sigma_j                                                                    (one per bias)

minimised by ``scipy.optimize.least_squares`` over the observations of the last ``window_s``
seconds, at most every ``refit_period_s``, warm-started from the last solution. The covariance
is (J^T J)^-1 at the solution (sigma_px taken as the true pixel noise). See
docs/estimator_methods.md for which biases one orbit (and cw + ccw) makes observable.

Two options (off by default):

- ``crab``: the reported heading is the GPS ground course chi, wrong by the crab angle; two more
  unknowns ``c = (w_n, w_e) / Va`` (air-mass velocity over airspeed) give the heading
  ``chi + asin(c_n sin chi - c_e cos chi)`` (then minus b_heading), with a prior ``c / prior_sigma_crab``.
- ``adapt_sigma``: the pixel sigma of the residuals is re-estimated from the fit (the reprojection
  scatter is mostly telemetry noise, ~20 px in thesis_orbit, not the 2 px of the pixel), so that
  the bias priors keep the weight they are meant to have.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.optimize import least_squares

from localization.estimators.base import Observation, param_bool, param_int, param_number, register
from localization.geometry import CameraIntrinsics, MountGeometry, project

BIAS_NAMES = ("roll", "pitch", "heading", "az", "el", "alt")  # the last in m, the others in rad


@dataclass(frozen=True)
class FrameArrays:
    """Stacked frames: t (N,) s, pixel (N, 2) px, pos (N, 3) m NED, att (N, 3) rad, gimbal (N, 2) rad."""

    t: np.ndarray
    pixel: np.ndarray
    pos: np.ndarray
    att: np.ndarray
    gimbal: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])


def stack_observations(observations: Sequence[Observation]) -> FrameArrays:
    """The detected frames of ``observations`` as arrays."""
    obs = [o for o in observations if o.pixel_xy is not None]
    if not obs:
        z = np.zeros((0,))
        return FrameArrays(z, z.reshape(0, 2), z.reshape(0, 3), z.reshape(0, 3), z.reshape(0, 2))
    return FrameArrays(
        np.array([o.t_s for o in obs], float),
        np.array([o.pixel_xy for o in obs], float),
        np.array([o.telemetry.pos_ned_m for o in obs], float),
        np.array([o.telemetry.att_rad for o in obs], float),
        np.array([o.telemetry.gimbal_rad for o in obs], float),
    )


CRAB_NAMES = ("crab_n", "crab_e")  # air-mass velocity (north, east) / airspeed, dimensionless


def param_names(estimate_down: bool, crab: bool = False) -> tuple[str, ...]:
    return ("north", "east") + (("down",) if estimate_down else ()) + BIAS_NAMES + (CRAB_NAMES if crab else ())


def crab_heading_rad(course_rad: np.ndarray, crab_ne) -> np.ndarray:
    """Heading (rad) of an aircraft holding ground course ``course_rad`` (N,) in an air-mass velocity of
    ``crab_ne`` = (w_n, w_e) / Va: ``chi + asin(c_n sin chi - c_e cos chi)`` (no sideslip); the sine
    is clipped to +-0.99 so that any hypothesis of the solver has a heading. ``crab_ne`` may be
    (..., 1, 2), one per hypothesis (then (..., N))."""
    chi = np.asarray(course_rad, float)
    c = np.asarray(crab_ne, float)
    s = np.clip(c[..., 0] * np.sin(chi) - c[..., 1] * np.cos(chi), -0.99, 0.99)
    return chi + np.arcsin(s)


def reprojection_residuals(
    theta: np.ndarray,
    frames: FrameArrays,
    intrinsics: CameraIntrinsics,
    mount: MountGeometry,
    sigma_px: float,
    estimate_down: bool,
    down_m: float = 0.0,
    crab: bool = False,
) -> np.ndarray:
    """(2N,) pixel residuals / sigma_px of the hypothesis theta (no priors); see the module docstring.
    ``theta`` (H, P): H hypotheses at once, (H, 2N) (with a zero mount one vectorised pass, each row
    the doubles of its own call: the same element-wise operations).

    With ``crab`` theta ends with (c_n, c_e) and the reported heading is taken as the ground course.
    Hypotheses that put the target behind a camera give a residual of 1e3 / sigma_px there.
    """
    theta = np.asarray(theta, float)
    if theta.ndim == 2 and not mount.is_zero:  # project() takes one target: one hypothesis at a time
        return np.array([reprojection_residuals(t, frames, intrinsics, mount, sigma_px, estimate_down, down_m, crab) for t in theta])
    k = 3 if estimate_down else 2
    lead = theta.shape[:-1]  # () or (H,)
    tgt = theta[..., :3] if estimate_down else np.concatenate([theta[..., :2], np.full(lead + (1,), down_m)], axis=-1)
    b = theta[..., None, k:]  # (..., 1, P - k): broadcast over the frames
    shift = np.zeros(lead + (1, 3))
    shift[..., 2] = b[..., 5]
    pos = frames.pos + shift  # true down = reported down + b_alt
    att = frames.att - b[..., 0:3]  # true attitude = reported - bias
    if crab:
        att[..., 2] = crab_heading_rad(frames.att[:, 2], b[..., 6:8]) - b[..., 2]
    gim = frames.gimbal - b[..., 3:5]
    if mount.is_zero:
        pred = pixels_zero_mount(tgt, pos, att, gim, intrinsics)
    else:
        pred = project(tgt, pos, att, gim, intrinsics, mount).pixel_xy
    r = (pred - frames.pixel) / sigma_px
    return np.where(np.isfinite(r), r, 1e3 / sigma_px).reshape(lead + (-1,))


def pixels_zero_mount(tgt: np.ndarray, pos: np.ndarray, att: np.ndarray, gim: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """(N, 2) pixels of one target (3,) seen from N poses with a zero mount: :func:`project`'s chain
    (eq. 3.1) written out on (N,) columns, NaN behind the camera. With leading dimensions (tgt
    (..., 3), the poses (..., N, k)), (..., N, 2): one pass for several hypotheses.

    The solver calls the residuals a dozen times per Jacobian over every frame, so this skips the
    (N, 3, 3) matrix stacks: v = R_v^b (p_obj - p_uav), g = R_b^g v (with R_b^g's zeros dropped),
    c = R_g^c g (a permutation), q = C c. The same values as :func:`project` to rounding
    (tests/test_bias_ls.py holds them to 1e-9 px)."""
    d = np.asarray(tgt)[..., None, :] - pos  # (..., N, 3)
    d0, d1, d2 = d[..., 0], d[..., 1], d[..., 2]
    cf, sf = np.cos(att[..., 0]), np.sin(att[..., 0])
    ct, st = np.cos(att[..., 1]), np.sin(att[..., 1])
    cp, sp = np.cos(att[..., 2]), np.sin(att[..., 2])
    ca, sa = np.cos(gim[..., 0]), np.sin(gim[..., 0])
    ce, se = np.cos(gim[..., 1]), np.sin(gim[..., 1])
    # R_v^b rows (thesis 3.2.2) applied to d
    v0 = ct * cp * d0 + ct * sp * d1 - st * d2
    v1 = (sf * st * cp - cf * sp) * d0 + (sf * st * sp + cf * cp) * d1 + sf * ct * d2
    v2 = (cf * st * cp + sf * sp) * d0 + (cf * st * sp - sf * cp) * d1 + cf * ct * d2
    # R_b^g = R_y(el) R_z(az) = [[ce ca, ce sa, se], [-sa, ca, 0], [-se ca, -se sa, ce]]
    h = ca * v0 + sa * v1
    g0 = ce * h + se * v2
    g1 = ca * v1 - sa * v0
    g2 = ce * v2 - se * h
    # R_g^c = [[0, 0, -1], [0, 1, 0], [1, 0, 0]]: camera (x, y, z) = (-g2, g1, g0), z the depth
    C = intrinsics.C
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (C[0, 0] * -g2 + C[0, 1] * g1 + C[0, 2] * g0) / g0
        w = (C[1, 0] * -g2 + C[1, 1] * g1 + C[1, 2] * g0) / g0
    pix = np.stack([u, w], axis=-1)
    pix[~(g0 > 0.0)] = np.nan
    return pix


@dataclass(frozen=True)
class BiasFit:
    """One solution: ``theta`` (p,), ``covariance`` (p, p), ``names`` (p,), ``cost`` (0.5 sum r^2),
    ``reduced_chi2`` of the pixel residuals, ``n_frames``, ``t_s`` (time of the newest frame)."""

    theta: np.ndarray
    covariance: np.ndarray
    names: tuple
    cost: float
    reduced_chi2: float
    n_frames: int
    t_s: float
    success: bool


@dataclass(frozen=True)
class Observability:
    """Singular values (descending) of the whitened Jacobian, its condition number, the null-space
    basis rows (k, p) for singular values below ``tol`` * the largest, and the correlation matrix
    of (J^T J + prior)^-1; ``names`` label the p columns (biases in degrees and metres)."""

    names: tuple
    singular_values: np.ndarray
    condition: float
    rank: int
    null_space: np.ndarray
    correlation: np.ndarray
    sigma: np.ndarray


def observability(
    frames: FrameArrays,
    theta: np.ndarray,
    intrinsics: CameraIntrinsics = CameraIntrinsics(),
    mount: MountGeometry = MountGeometry(),
    *,
    sigma_px: float = 1.0,
    estimate_down: bool = False,
    prior_sigma_deg: float = 5.0,
    prior_sigma_alt_m: float = 10.0,
    tol: float = 1e-6,
    step: float = 1e-6,
) -> Observability:
    """Rank and conditioning of the reprojection Jacobian at ``theta`` (central differences).

    Columns are in metres for positions, degrees for angle biases and metres for the altitude bias,
    so singular values are px / sigma_px per m or per deg. ``sigma``/``correlation`` include the
    bias priors (the posterior with them); the singular values do not.
    """
    theta = np.asarray(theta, float)
    k = 3 if estimate_down else 2
    scale = np.ones(theta.shape[0])
    scale[k : k + 5] = np.deg2rad(1.0)  # per degree
    cols = []
    for j in range(theta.shape[0]):
        h = np.zeros_like(theta)
        h[j] = step * scale[j]
        rp = reprojection_residuals(theta + h, frames, intrinsics, mount, sigma_px, estimate_down)
        rm = reprojection_residuals(theta - h, frames, intrinsics, mount, sigma_px, estimate_down)
        cols.append((rp - rm) / (2 * step))
    J = np.stack(cols, axis=1)
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    rank = int(np.sum(s > tol * s[0]))
    prior = np.zeros(theta.shape[0])
    prior[k : k + 5] = 1.0 / prior_sigma_deg**2
    prior[k + 5] = 1.0 / prior_sigma_alt_m**2
    C = np.linalg.inv(J.T @ J + np.diag(prior))  # posterior covariance (deg, m)
    sd = np.sqrt(np.diag(C))
    return Observability(
        param_names(estimate_down), s, float(s[0] / s[-1]) if s[-1] > 0 else float("inf"), rank, Vt[rank:], C / np.outer(sd, sd), sd
    )


def _all_at_once(fun_batch):
    """``workers`` for ``least_squares``: its finite-difference Jacobian's P evaluations (each at
    theta with one element stepped) as one call of ``fun_batch`` on the (P, P) stack, each row the
    doubles its own call gives; the differences, steps and Jacobian stay scipy's own."""

    def evaluate(_fun, thetas):
        return list(fun_batch(np.array(list(thetas))))

    return evaluate


@register("bias_ls")
class BiasLS:
    """Target position and six constant telemetry biases, batch least squares; see the module docstring.

    Params: ``window_s`` (None = every frame) sliding window (s); ``refit_period_s`` (2.0) minimum
    time between refits; ``min_frames`` (20) before the first fit; ``sigma_px`` (2.0) pixel noise;
    ``prior_sigma_deg`` (5.0: a scalar or 5 values for roll, pitch, heading, az, el) and
    ``prior_sigma_alt_m`` (10.0) zero-mean Gaussian bias priors; ``estimate_down`` (False: the target
    is on the datum ``down_m`` = 0); ``use_unused`` (False: only frames that passed the slew and
    crosswind checks, as the commanded gimbal is wrong during a slew); ``loss`` ("linear", or any
    ``least_squares`` robust loss with ``f_scale_px``); ``max_nfev`` (100) per refit; ``crab``
    (False) and ``prior_sigma_crab`` (0.5, of w / Va), ``adapt_sigma`` (False): see the module docstring.
    """

    def __init__(
        self,
        window_s: Optional[float] = None,
        refit_period_s: float = 2.0,
        min_frames: int = 20,
        sigma_px: float = 2.0,
        prior_sigma_deg=5.0,
        prior_sigma_alt_m: float = 10.0,
        estimate_down: bool = False,
        down_m: float = 0.0,
        use_unused: bool = False,
        loss: str = "linear",
        f_scale_px: float = 3.0,
        max_nfev: int = 100,
        crab: bool = False,
        prior_sigma_crab: float = 0.5,
        adapt_sigma: bool = False,
    ) -> None:
        param_number("window_s", window_s, gt=0, none_ok=True, what="seconds; null: all frames")
        param_number("refit_period_s", refit_period_s, ge=0, what="s")
        param_int("min_frames", min_frames, 5, what="frames before the first fit")
        param_int("max_nfev", max_nfev, 1, what="solver evaluations per refit")
        for name, flag in (("estimate_down", estimate_down), ("use_unused", use_unused), ("crab", crab), ("adapt_sigma", adapt_sigma)):
            param_bool(name, flag)
        param_number("down_m", down_m, what="datum down, m")
        if isinstance(prior_sigma_deg, (bool, str)):
            raise ValueError(
                f"prior_sigma_deg must be a positive scalar or 5 values (roll, pitch, heading, az, el), got {prior_sigma_deg!r}"
            )
        sig = (
            np.broadcast_to(np.asarray(prior_sigma_deg, float), (5,))
            if np.ndim(prior_sigma_deg) == 0
            else np.asarray(prior_sigma_deg, float)
        )
        if sig.shape != (5,) or not (np.isfinite(sig).all() and (sig > 0).all()):
            raise ValueError(
                f"prior_sigma_deg must be a positive scalar or 5 values (roll, pitch, heading, az, el), got {prior_sigma_deg!r}"
            )
        for name, v in (
            ("sigma_px", sigma_px),
            ("prior_sigma_alt_m", prior_sigma_alt_m),
            ("f_scale_px", f_scale_px),
            ("prior_sigma_crab", prior_sigma_crab),
        ):
            param_number(name, v, gt=0)
        if loss not in ("linear", "soft_l1", "huber", "cauchy", "arctan"):
            raise ValueError(f"loss must be one of linear, soft_l1, huber, cauchy, arctan; got {loss!r}")
        self.window_s = None if window_s is None else float(window_s)
        self.refit_period_s = float(refit_period_s)
        self.min_frames = int(min_frames)
        self.sigma_px = float(sigma_px)
        self.crab = bool(crab)
        self.adapt_sigma = bool(adapt_sigma)
        # (6,) rad..., m; with crab (8,): then two of w / Va
        self.prior_sigma = (
            np.r_[np.deg2rad(sig), float(prior_sigma_alt_m)]
            if not self.crab
            else np.r_[np.deg2rad(sig), float(prior_sigma_alt_m), float(prior_sigma_crab), float(prior_sigma_crab)]
        )
        self.estimate_down = bool(estimate_down)
        self.down_m = float(down_m)
        self.use_unused = bool(use_unused)
        self.loss = loss
        self.f_scale_px = float(f_scale_px)
        self.max_nfev = int(max_nfev)
        self.reset()

    def reset(self) -> None:
        self._frames: list[tuple] = []  # (t, pixel, pos, att, gim, ground or None)
        self._intrinsics: Optional[CameraIntrinsics] = None
        self._mount: Optional[MountGeometry] = None
        self.fit: Optional[BiasFit] = None
        self.n_fits = 0
        self._last_fit_t = -np.inf
        self._sigma_fit_px = self.sigma_px  # the residual scale of the fits (adapt_sigma: re-estimated)

    @property
    def _k(self) -> int:
        return 3 if self.estimate_down else 2

    def update(self, obs: Observation) -> None:
        if obs.pixel_xy is None or not (obs.used or self.use_unused):
            return  # bookkeeping only
        if self._intrinsics is None:
            self._intrinsics, self._mount = obs.intrinsics, obs.mount
        tel = obs.telemetry
        self._frames.append(
            (
                float(obs.t_s),
                np.asarray(obs.pixel_xy, float),
                np.asarray(tel.pos_ned_m, float),
                np.asarray(tel.att_rad, float),
                np.asarray(tel.gimbal_rad, float),
                None if obs.ground_ned_m is None else np.asarray(obs.ground_ned_m, float),
            )
        )
        t = float(obs.t_s)
        if self.window_s is not None:
            while self._frames and self._frames[0][0] <= t - self.window_s:
                self._frames.pop(0)
        if len(self._frames) >= self.min_frames and (self.fit is None or t - self._last_fit_t >= self.refit_period_s):
            self.refit()

    def _arrays(self) -> FrameArrays:
        f = self._frames
        return FrameArrays(
            np.array([x[0] for x in f]),
            np.array([x[1] for x in f]),
            np.array([x[2] for x in f]),
            np.array([x[3] for x in f]),
            np.array([x[4] for x in f]),
        )

    def _theta0(self) -> np.ndarray:
        if self.fit is not None:
            return self.fit.theta.copy()  # warm start
        g = np.array([x[5] for x in self._frames if x[5] is not None])
        if g.size:
            c = np.median(g, axis=0)  # flat-ground points: a robust start
        else:
            c = np.array([x[2] for x in self._frames]).mean(axis=0)  # under the orbit
        start = [c[0], c[1]] + ([self.down_m] if self.estimate_down else [])
        return np.r_[start, np.zeros(self.prior_sigma.shape[0])]

    def refit(self) -> BiasFit:
        """Solve now over the current window (normally called by ``update``)."""
        if len(self._frames) < self.min_frames:
            raise ValueError(f"bias_ls needs at least min_frames={self.min_frames} frames to fit, has {len(self._frames)}")
        frames = self._arrays()
        k = self._k
        K, M = self._intrinsics, self._mount
        assert K is not None and M is not None  # set by the first frame, and there are min_frames
        m = 2 * len(frames)
        x0 = self._theta0()
        for _ in range(3 if self.adapt_sigma else 1):
            sigma = self._sigma_fit_px

            def fun(theta, sigma=sigma):  # (P,) or (H, P) hypotheses -> (M,) or (H, M)
                r = reprojection_residuals(theta, frames, K, M, sigma, self.estimate_down, self.down_m, self.crab)
                return np.concatenate([r, theta[..., k:] / self.prior_sigma], axis=-1)  # pixel residuals, then b_j / sigma_j

            x_scale = np.r_[np.ones(k) * 10.0, self.prior_sigma]
            res = least_squares(
                fun,
                x0,
                method="trf",
                x_scale=x_scale,
                loss=self.loss,
                f_scale=self.f_scale_px / sigma,
                max_nfev=self.max_nfev,
                workers=_all_at_once(fun),
            )
            x0 = res.x
            chi2 = float(np.sum(res.fun[:m] ** 2))
            if self.adapt_sigma:  # the RMS pixel residual of this fit is the sigma of the next
                rms = sigma * float(np.sqrt(chi2 / max(m - res.x.shape[0], 1)))
                if not np.isfinite(rms) or abs(rms / sigma - 1.0) < 0.02:
                    break
                self._sigma_fit_px = max(rms, self.sigma_px)  # never below the pixel noise
        J = res.jac
        cov = np.linalg.pinv(J.T @ J)  # (J^T J)^-1, whitened residuals
        self.fit = BiasFit(
            res.x.copy(),
            cov,
            param_names(self.estimate_down, self.crab),
            float(res.cost),
            chi2 / max(m - res.x.shape[0], 1),
            len(frames),
            float(frames.t[-1]),
            bool(res.success),
        )
        self.n_fits += 1
        self._last_fit_t = float(frames.t[-1])
        return self.fit

    # --- contract ------------------------------------------------------------------------

    def estimate(self, t_s: float) -> Optional[np.ndarray]:
        if self.fit is None:
            return None
        th = self.fit.theta
        return np.array([th[0], th[1], th[2] if self.estimate_down else self.down_m])

    def covariance(self, t_s: float) -> Optional[np.ndarray]:
        """(2, 2), or (3, 3) with ``estimate_down``, m^2 position covariance, or None."""
        if self.fit is None:
            return None
        k = self._k
        return self.fit.covariance[:k, :k].copy()

    @property
    def biases(self) -> Optional[dict]:
        """Bias estimates {roll_deg, pitch_deg, heading_deg, az_deg, el_deg, alt_m}, or None."""
        if self.fit is None:
            return None
        b = self.fit.theta[self._k :]
        out = {f"{n}_deg": float(np.rad2deg(v)) for n, v in zip(BIAS_NAMES[:5], b[:5])}
        out["alt_m"] = float(b[5])
        return out

    @property
    def bias_sigmas(self) -> Optional[dict]:
        """1-sigma of each bias from the covariance, same keys and units as ``biases``."""
        if self.fit is None:
            return None
        k = self._k
        sd = np.sqrt(np.diag(self.fit.covariance)[k:])
        out = {f"{n}_deg": float(np.rad2deg(v)) for n, v in zip(BIAS_NAMES[:5], sd[:5])}
        out["alt_m"] = float(sd[5])
        return out

    @property
    def crab_ne(self) -> Optional[np.ndarray]:
        """With ``crab``: the fitted (w_n, w_e) / Va (2,), dimensionless; else None."""
        if self.fit is None or not self.crab:
            return None
        return self.fit.theta[self._k + 6 : self._k + 8].copy()
