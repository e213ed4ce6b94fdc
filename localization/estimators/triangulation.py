"""Least-squares intersection of lines of sight (no ground model), robustified by Huber IRLS.

Each detected frame gives a ray: origin o_i (the camera centre, m NED) and unit direction d_i.
With the projector P_i = I - d_i d_i^T onto the plane perpendicular to d_i, the target estimate is

    p* = argmin_p  sum_i w_i |P_i (p - o_i)|^2      =>   A p* = b,
    A = sum_i w_i P_i  (3, 3),     b = sum_i w_i P_i o_i  (3,)

(P_i is symmetric and idempotent). The sums are accumulated per ray (O(1) per update) and the
3x3 system solved each update; every ``refit_every`` rays an IRLS pass re-weights all rays in the
window with Huber weights w_i = min(1, huber_m / |r_i|) of the perpendicular residual
r_i = P_i (p - o_i) and rebuilds the sums exactly. The estimate includes the target's height.

Covariance: cov(p*) = s^2 A^-1 with s^2 = sum_i w_i |r_i|^2 / (2 n - 3) (each ray constrains two
directions; three unknowns), floored at ``min_sigma_m``^2. This treats the residual as isotropic
in metres: exact for errors that are isotropic in the plane across each ray with a common scale
(e.g. pixel noise at a common range, as on an orbit).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from localization.estimators.base import Observation, register


def _perp_basis(d: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal rows spanning the plane perpendicular to the unit vector d (3,)."""
    a = np.eye(3)[int(np.argmin(np.abs(d)))]  # the axis least aligned with d
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(d, e1)])


@register("triangulation")
class Triangulation:
    """Huber-robust least-squares intersection of rays; see the module docstring.

    Params: ``min_rays`` (10) rays before an estimate; ``huber_m`` (3.0) Huber threshold on the
    perpendicular miss distance (m), None for plain least squares; ``refit_every`` (25) rays
    between IRLS passes; ``irls_iters`` (5) passes of re-weighting per refit; ``window_s``
    (None = all rays) keeps only rays newer than ``t - window_s``; ``use_unused`` (True) takes
    rays of detected frames that failed the flat-ground checks; ``gate_chi2`` (None) once an
    estimate exists, skip (and count in ``n_gated``) a ray whose 2-D perpendicular residual has
    Mahalanobis^2 > gate_chi2 against S = E (cov + s^2 I) E^T (E: the basis across the ray);
    ``min_sigma_m`` (0.05) floor of the residual scale s.
    """

    estimates_height = True  # its down is estimated (metrics.json: error_3d_m)

    def __init__(self, min_rays: int = 10, huber_m: Optional[float] = 3.0, refit_every: int = 25,
                 irls_iters: int = 5, window_s: Optional[float] = None, use_unused: bool = True,
                 gate_chi2: Optional[float] = None, min_sigma_m: float = 0.05) -> None:
        if int(min_rays) != min_rays or min_rays < 2:
            raise ValueError(f"min_rays must be a whole number >= 2 (two rays fix a point), got {min_rays!r}")
        if huber_m is not None and not (np.isfinite(huber_m) and huber_m > 0):
            raise ValueError(f"huber_m must be a positive distance in m, or None for plain least squares, got {huber_m!r}")
        if int(refit_every) != refit_every or refit_every < 1:
            raise ValueError(f"refit_every must be a positive whole number of rays, got {refit_every!r}")
        if int(irls_iters) != irls_iters or irls_iters < 1:
            raise ValueError(f"irls_iters must be a positive whole number, got {irls_iters!r}")
        if window_s is not None and not (np.isfinite(window_s) and window_s > 0):
            raise ValueError(f"window_s must be a positive number of seconds or None (all rays), got {window_s!r}")
        if gate_chi2 is not None and not (np.isfinite(gate_chi2) and gate_chi2 > 0):
            raise ValueError(f"gate_chi2 must be None (no gating) or a positive chi-square bound, got {gate_chi2!r}")
        if not (np.isfinite(min_sigma_m) and min_sigma_m > 0):
            raise ValueError(f"min_sigma_m must be a positive distance in m, got {min_sigma_m!r}")
        self.min_rays = int(min_rays)
        self.huber_m = None if huber_m is None else float(huber_m)
        self.refit_every = int(refit_every)
        self.irls_iters = int(irls_iters)
        self.window_s = None if window_s is None else float(window_s)
        self.use_unused = bool(use_unused)
        self.gate_chi2 = None if gate_chi2 is None else float(gate_chi2)
        self.min_sigma_m = float(min_sigma_m)
        self.reset()

    # --- state ---------------------------------------------------------------------------

    def reset(self) -> None:
        cap = 256
        self._o = np.empty((cap, 3))  # ray origins relative to self._ref (m)
        self._d = np.empty((cap, 3))  # unit directions
        self._t = np.empty(cap)
        self._w = np.empty(cap)  # the weight each ray carries in the sums
        self._start = 0  # first ray inside the window
        self._n = 0  # rays stored
        self._ref: Optional[np.ndarray] = None  # first origin: sums are centred on it (rounding)
        self._A = np.zeros((3, 3))  # sum w P
        self._b = np.zeros(3)  # sum w P o
        self._c = 0.0  # sum w o^T P o
        self._sw = 0.0  # sum w (for the record)
        self._p: Optional[np.ndarray] = None  # estimate relative to _ref
        self._since_refit = 0
        self.n_gated = 0

    @property
    def n_rays(self) -> int:
        """Rays inside the window."""
        return self._n - self._start

    def _grow(self) -> None:
        keep = slice(self._start, self._n)
        m = self._n - self._start
        cap = max(256, 2 * m + 2)
        for name in ("_o", "_d", "_t", "_w"):
            old = getattr(self, name)
            new = np.empty((cap,) + old.shape[1:])
            new[:m] = old[keep]
            setattr(self, name, new)
        self._n, self._start = m, 0

    def _add(self, o: np.ndarray, d: np.ndarray, w: float, sign: float = 1.0) -> None:
        P = np.eye(3) - np.outer(d, d)  # P_i = I - d_i d_i^T
        Po = P @ o
        self._A += sign * w * P  # A = sum w_i P_i
        self._b += sign * w * Po  # b = sum w_i P_i o_i
        self._c += sign * w * float(o @ Po)  # c = sum w_i o_i^T P_i o_i
        self._sw += sign * w

    def _huber(self, r: np.ndarray) -> np.ndarray:
        """Huber weights of miss distances r (n,): w = 1 for r <= k, k / r beyond."""
        if self.huber_m is None:
            return np.ones_like(r)
        return np.minimum(1.0, self.huber_m / np.maximum(r, 1e-300))

    def _solve(self) -> Optional[np.ndarray]:
        if self.n_rays < self.min_rays:
            return None
        if np.linalg.cond(self._A) > 1e12:  # all rays (nearly) parallel: no intersection
            return None
        return np.linalg.solve(self._A, self._b)  # A p = b

    def _refit(self) -> None:
        """IRLS over the window: w <- huber(|P_i (p - o_i)|), rebuild A, b, c exactly."""
        sl = slice(self._start, self._n)
        o, d = self._o[sl], self._d[sl]
        w = np.ones(o.shape[0])
        p = None
        for _ in range(self.irls_iters):
            P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]  # (n, 3, 3)
            Po = np.einsum("nij,nj->ni", P, o)
            A = np.einsum("n,nij->ij", w, P)
            b = w @ Po
            if np.linalg.cond(A) > 1e12:
                p = None
                break
            p_new = np.linalg.solve(A, b)
            r = np.linalg.norm(Po - np.einsum("nij,j->ni", P, p_new), axis=1)  # |P_i (p - o_i)|
            w_new = self._huber(r)
            converged = p is not None and np.linalg.norm(p_new - p) < 1e-9 * (1.0 + np.linalg.norm(p_new))
            p = p_new
            if converged or self.huber_m is None:
                break
            w = w_new
        # rebuild the sums with the final weights
        P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        Po = np.einsum("nij,nj->ni", P, o)
        self._w[sl] = w
        self._A = np.einsum("n,nij->ij", w, P)
        self._b = w @ Po
        self._c = float(w @ np.einsum("ni,ni->n", o, Po))
        self._sw = float(w.sum())
        self._p = self._solve()
        self._since_refit = 0

    # --- contract -------------------------------------------------------------------------

    def update(self, obs: Observation) -> None:
        if obs.ray_dir_ned is None or obs.ray_origin_ned_m is None:
            return  # no detection, or no ray: bookkeeping only (nothing to keep)
        if not (obs.used or self.use_unused):
            return
        d = np.asarray(obs.ray_dir_ned, float)
        if self._ref is None:
            self._ref = np.asarray(obs.ray_origin_ned_m, float).copy()
        o = np.asarray(obs.ray_origin_ned_m, float) - self._ref
        t = float(obs.t_s)
        if self._p is not None and self.gate_chi2 is not None:
            E = _perp_basis(d)
            r = E @ (self._p - o)  # 2-D perpendicular residual of the new ray
            S = E @ self._cov_rel() @ E.T + self._s2() * np.eye(2)  # predicted residual covariance
            if float(r @ np.linalg.solve(S, r)) > self.gate_chi2:  # r^T S^-1 r > gate
                self.n_gated += 1
                return
        w = 1.0
        if self._p is not None:
            w = float(self._huber(np.array([np.linalg.norm(o - self._p - d * (d @ (o - self._p)))]))[0])
        if self._n == self._o.shape[0]:
            self._grow()
        i = self._n
        self._o[i], self._d[i], self._t[i], self._w[i] = o, d, t, w
        self._n += 1
        self._add(o, d, w)
        if self.window_s is not None:
            while self._t[self._start] <= t - self.window_s:  # keep t - window_s < t_i <= t
                j = self._start
                self._add(self._o[j], self._d[j], self._w[j], sign=-1.0)
                self._start += 1
        self._since_refit += 1
        if self.n_rays >= self.min_rays and (self._p is None or self._since_refit >= self.refit_every):
            self._refit()
        else:
            self._p = self._solve()

    def _s2(self) -> float:
        """Residual variance per direction: sum w |r|^2 / (2 n - 3), floored (m^2)."""
        p = self._p
        ssr = float(p @ self._A @ p - 2.0 * self._b @ p + self._c)  # sum w |P (p - o)|^2
        dof = max(2 * self.n_rays - 3, 1)
        return max(ssr / dof, self.min_sigma_m**2)

    def _cov_rel(self) -> np.ndarray:
        return self._s2() * np.linalg.inv(self._A)  # cov = s^2 A^-1

    def estimate(self, t_s: float) -> Optional[np.ndarray]:
        return None if self._p is None else self._p + self._ref

    def covariance(self, t_s: float) -> Optional[np.ndarray]:
        """(3, 3) m^2 NED covariance of the estimate, or None before one."""
        return None if self._p is None else self._cov_rel()

    @property
    def weights(self) -> np.ndarray:
        """(n_rays,) Huber weights of the rays in the window (1 = inlier)."""
        return self._w[self._start : self._n].copy()
