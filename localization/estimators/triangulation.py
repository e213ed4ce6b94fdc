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

Heading model (``heading_harmonics`` = k >= 1; default 0: the rays as given). A heading error
rotates a ray about the vertical through the aircraft. When the heading reported is the GPS
course, the error is the crab angle, which depends on the course (to first order in wind /
airspeed it is a sinusoid of the course): on an orbit it turns with the orbit, and every ray
misses the target sideways by range x crab. Plain triangulation cannot average that out, and the
cone of lines of sight amplifies it: for rays at depression delta around a circle, a mean sideways
shift D moves the horizontal estimate by D / (1 - cos^2(delta) / 2) (1.5 x at 35 deg). With k >= 1
the heading error is modelled as

    h(chi) = c_0 + sum_{j=1..k} (a_j cos(j chi) + b_j sin(j chi)),   chi the reported course,

each ray (and its lever arm about the reported position) is rotated by -h about the vertical, and
(p, c, a, b) are fitted jointly by Gauss-Newton inside the IRLS refits. A target offset and the
first harmonic of h both move the rays sideways by a sinusoid of the orbit phase, but only the
target offset also moves them in their vertical plane (by the radial component times
sin(delta)): that is what separates them, so no wind estimate and no ground model are needed.
The harmonics are fitted only once the courses in the window go round (the mean resultant
length of exp(i j chi) at most 0.25 for every j <= k, i.e. about 0.8 of an orbit); before that
h = 0. The covariance then is s^2 (A - A_pt A_tt^-1 A_tp)^-1 (the coefficients marginalised).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from localization.consider import (
    N_BIASES,
    ErrorModel,
    FrameErrors,
    batch_terms,
    block_samples,
    jacobians_of,
    ray_displacement_jacobians,
    uniform,
    wind_of,
)
from localization.estimators.base import Observation, param_bool, param_int, param_number, register


_MAX_HARMONICS = 3
_CONSIDER = ("_cGB", "_cR", "_cGpos", "_cfix", "_cCu", "_cCL", "_cD", "_cCc")
_COVERAGE_R = 0.25  # harmonics are fitted once |mean exp(i j chi)| <= this for every j (0.8 of an orbit)


def _rot_z(v: np.ndarray, ang: np.ndarray) -> np.ndarray:
    """(n, 3) vectors v rotated by ang (n,) rad about the NED down axis (clockwise seen from above)."""
    c, s = np.cos(ang), np.sin(ang)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)


def _z_cross(v: np.ndarray) -> np.ndarray:
    """(n, 3) z x v for the down axis z: the derivative of a rotation about it."""
    return np.stack([-v[:, 1], v[:, 0], np.zeros(v.shape[0])], axis=1)


def _perp_basis(d: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal rows spanning the plane perpendicular to the unit vector d (3,)."""
    a = np.eye(3)[int(np.argmin(np.abs(d)))]  # the axis least aligned with d
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(d, e1)])


def _ls_point(o: np.ndarray, d: np.ndarray, w: np.ndarray) -> Optional[np.ndarray]:
    """argmin sum w_i |P_i (p - o_i)|^2 for rays (n, 3), (n, 3); None when they are (nearly) parallel."""
    P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    A = np.einsum("n,nij->ij", w, P)
    if np.linalg.cond(A) > 1e12:
        return None
    return np.linalg.solve(A, w @ np.einsum("nij,nj->ni", P, o))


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
    ``min_sigma_m`` (0.05) floor of the residual scale s; ``heading_harmonics`` (0) k >= 1 fits the
    heading error as a constant plus k harmonics of the reported course (the crab angle of a GPS
    course as heading; module docstring), 0 leaves the rays as given.
    """

    estimates_height = True  # its down is estimated (metrics.json: error_3d_m)

    def __init__(
        self,
        min_rays: int = 10,
        huber_m: Optional[float] = 3.0,
        refit_every: int = 25,
        irls_iters: int = 5,
        window_s: Optional[float] = None,
        use_unused: bool = True,
        gate_chi2: Optional[float] = None,
        min_sigma_m: float = 0.05,
        heading_harmonics: int = 0,
    ) -> None:
        param_int("min_rays", min_rays, 2, what="(two rays fix a point)")
        param_number("huber_m", huber_m, gt=0, none_ok=True, what="m; null: plain least squares")
        param_int("refit_every", refit_every, 1, what="rays")
        param_int("irls_iters", irls_iters, 1)
        param_number("window_s", window_s, gt=0, none_ok=True, what="seconds; null: all rays")
        param_bool("use_unused", use_unused)
        param_number("gate_chi2", gate_chi2, gt=0, none_ok=True, what="chi-square bound; null: no gating")
        param_number("min_sigma_m", min_sigma_m, gt=0, what="m")
        param_int("heading_harmonics", heading_harmonics, 0, _MAX_HARMONICS, what="(0: no heading model)")
        self.min_rays = int(min_rays)
        self.huber_m = None if huber_m is None else float(huber_m)
        self.refit_every = int(refit_every)
        self.irls_iters = int(irls_iters)
        self.window_s = None if window_s is None else float(window_s)
        self.use_unused = bool(use_unused)
        self.gate_chi2 = None if gate_chi2 is None else float(gate_chi2)
        self.min_sigma_m = float(min_sigma_m)
        self.heading_harmonics = int(heading_harmonics)
        self.reset()

    # --- state ---------------------------------------------------------------------------

    def reset(self) -> None:
        cap = 256
        self._o = np.empty((cap, 3))  # ray origins relative to self._ref (m)
        self._d = np.empty((cap, 3))  # unit directions
        self._t = np.empty(cap)
        self._w = np.empty(cap)  # the weight each ray carries in the sums
        # heading model only: the rays as received (_o, _d hold them rotated by -h), course, lever arm
        self._o0 = np.empty((cap, 3))
        self._d0 = np.empty((cap, 3))
        self._chi = np.empty(cap)
        self._lev = np.empty((cap, 3))  # camera centre - reported position (m)
        # consider terms per ray (localization.consider.Sample of the ray's miss at the target's range)
        self._cGB = np.zeros((cap, 3, N_BIASES))
        self._cR = np.zeros((cap, 3, 3))
        self._cGpos = np.zeros((cap, 3, 2))
        self._cfix = np.full(cap, np.nan)
        self._cCu = np.zeros((cap, 3, 2))
        self._cCL = np.zeros((cap, 3, 2))
        self._cD = np.zeros((cap, 3))
        self._cCc = np.zeros((cap, 3, 2))
        self._pending: list = []  # (ray index, observation, estimate - origin (3,) or None): terms not yet computed
        self._model: Optional[ErrorModel] = None  # the declared errors (None: the own covariance)
        self._last_fe: Optional[FrameErrors] = None  # the latest frame whose heading the station corrected
        self._theta = np.zeros(1 + 2 * self.heading_harmonics)  # c_0, a_1, b_1, ... (rad)
        self._schur = np.zeros((3, 3))  # A_pt A_tt^-1 A_tp of the last refit (covariance)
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
        self._flush_consider()  # the deferred rays' terms land at their indices before the rows move
        keep = slice(self._start, self._n)
        m = self._n - self._start
        cap = max(256, 2 * m + 2)
        for name in ("_o", "_d", "_t", "_w", "_o0", "_d0", "_chi", "_lev", *_CONSIDER):
            old = getattr(self, name)
            new = np.zeros((cap,) + old.shape[1:]) if name in _CONSIDER else np.empty((cap,) + old.shape[1:])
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
        if self.heading_harmonics and self._refit_heading():
            return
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
        self._set_sums(sl, o, d, w)  # the sums rebuilt with the final weights

    # --- heading model --------------------------------------------------------------------

    def _phi(self, chi: np.ndarray) -> np.ndarray:
        """(n, 1 + 2k) regressors [1, cos chi, sin chi, cos 2 chi, ...]; a non-finite course: constant only."""
        ok = np.isfinite(chi)
        c = np.where(ok, chi, 0.0)
        cols = [np.ones_like(c)]
        for j in range(1, self.heading_harmonics + 1):
            cols += [np.where(ok, np.cos(j * c), 0.0), np.where(ok, np.sin(j * c), 0.0)]
        return np.stack(cols, axis=1)

    def _covered(self, chi: np.ndarray) -> bool:
        """Have the courses gone round enough for every harmonic to be told from a target offset?"""
        c = chi[np.isfinite(chi)]
        if c.size < self.min_rays:
            return False
        return all(abs(np.exp(1j * j * c).mean()) <= _COVERAGE_R for j in range(1, self.heading_harmonics + 1))

    def _rotated(self, sl: slice, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Origins (n, 3) and directions (n, 3) of the rays in ``sl`` corrected by -h, and h (n,)."""
        h = self._phi(self._chi[sl]) @ theta
        lev = _rot_z(self._lev[sl], -h)
        return self._o0[sl] - self._lev[sl] + lev, _rot_z(self._d0[sl], -h), h

    def _refit_heading(self) -> bool:
        """Gauss-Newton for (p, theta) with Huber IRLS weights, then rebuild the sums with the
        corrected rays (rays added before the next refit use the same theta). False (nothing
        fitted, theta = 0, the window's rays as received) while the courses have not gone round
        or heading and position are not separable: the plain refit follows."""
        sl = slice(self._start, self._n)
        chi = self._chi[sl]
        theta = self._theta.copy()
        ok = self._covered(chi)
        if ok:
            Phi = self._phi(chi)
            m = Phi.shape[1]
            w = np.ones(chi.shape[0])
            o, d, _ = self._rotated(sl, theta)
            p = _ls_point(o, d, w)
            ok = p is not None
        schur = np.zeros((3, 3))
        for _ in range(self.irls_iters if ok else 0):  # one Gauss-Newton step on (p, theta) per pass
            v = p - o
            s = np.einsum("ni,ni->n", v, d)
            r = v - d * s[:, None]  # P' (p - o'), (n, 3)
            zl = _z_cross(o - (self._o0[sl] - self._lev[sl]))  # z x (rotated lever arm)
            jh = zl - d * np.einsum("ni,ni->n", d, zl)[:, None] + s[:, None] * _z_cross(d)  # dr/dh, (n, 3)
            P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
            N = np.zeros((3 + m, 3 + m))  # the Gauss-Newton normal matrix of (p, theta)
            N[:3, :3] = np.einsum("n,nij->ij", w, P)
            N[:3, 3:] = np.einsum("n,ni,nk->ik", w, jh, Phi)
            N[3:, :3] = N[:3, 3:].T
            N[3:, 3:] = np.einsum("n,n,nj,nk->jk", w, np.einsum("ni,ni->n", jh, jh), Phi, Phi)
            if np.linalg.cond(N) > 1e12:  # heading and position not separable from these rays
                ok = False
                break
            g = np.concatenate([w @ r, Phi.T @ (w * np.einsum("ni,ni->n", jh, r))])
            step = -np.linalg.solve(N, g)
            p, theta = p + step[:3], theta + step[3:]
            schur = N[:3, 3:] @ np.linalg.solve(N[3:, 3:], N[3:, :3])
            o, d, _ = self._rotated(sl, theta)
            res = p - o
            w_new = self._huber(np.linalg.norm(res - d * np.einsum("ni,ni->n", res, d)[:, None], axis=1))
            if np.abs(step).max() < 1e-12 * (1.0 + np.linalg.norm(p)):
                break
            w = w_new
        if not ok:
            self._theta, self._schur = np.zeros_like(self._theta), np.zeros((3, 3))
            self._o[sl], self._d[sl] = self._o0[sl], self._d0[sl]
            return False
        self._theta, self._schur = theta, schur
        self._o[sl], self._d[sl] = o, d
        self._set_sums(sl, o, d, w)
        return True

    def _set_sums(self, sl, o: np.ndarray, d: np.ndarray, w: np.ndarray) -> None:
        """The normal-equation sums of the rays (origins o, unit directions d, (n, 3)) with weights w."""
        P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        Po = np.einsum("nij,nj->ni", P, o)
        self._w[sl] = w
        self._A = np.einsum("n,nij->ij", w, P)
        self._b = w @ Po
        self._c = float(w @ np.einsum("ni,ni->n", o, Po))
        self._sw = float(w.sum())
        self._p = self._solve()
        self._since_refit = 0

    @property
    def heading_coeffs_rad(self) -> np.ndarray:
        """(1 + 2k,) fitted heading error c_0, a_1, b_1, a_2, b_2, ... (rad); zeros until fitted."""
        return self._theta.copy()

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
        if self.heading_harmonics:  # keep the ray as received; use it corrected by the current h
            o0, d0 = o, d
            chi = float(obs.telemetry.course_rad)
            lev = np.asarray(obs.ray_origin_ned_m, float) - np.asarray(obs.telemetry.pos_ned_m, float)
            h = self._phi(np.array([chi])) @ self._theta
            o = o0 - lev + _rot_z(lev[None], -h)[0]
            d = _rot_z(d0[None], -h)[0]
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
        if self.heading_harmonics:
            self._o0[i], self._d0[i], self._chi[i], self._lev[i] = o0, d0, chi, lev
        elif obs.errors is not None:
            self._consider_ray(i, obs, o)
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

    def _consider_ray(self, i: int, obs: Observation, o_rel: np.ndarray) -> None:
        """Ray ``i``'s consider terms: its miss across itself at the target's range (the current
        estimate's, else its flat-ground point's), per unit of each declared error. Deferred: computed
        with the other pending rays when a covariance is asked for (:meth:`_flush_consider`)."""
        fe = obs.errors
        assert fe is not None
        if not fe.model.declares_anything or obs.pixel_xy is None or obs.ray_dir_ned is None:
            return
        if self._p is None and obs.ground_ned_m is None:
            return  # no range to take the miss at (the first rays without a ground point): no terms
        self._pending.append((i, obs, None if self._p is None else self._p - o_rel))
        self._model = fe.model
        if fe.heading_corrected:
            self._last_fe = fe

    def _flush_consider(self) -> None:
        """The pending rays' consider terms, in one vectorised pass (localization.consider)."""
        pend, self._pending = self._pending, []
        if not pend:
            return
        for part in [pend] if uniform([ob for _, ob, _ in pend]) else [[e] for e in pend]:
            obs_part = [ob for _, ob, _ in part]
            o, d, dO, dD = jacobians_of(obs_part)
            rng = np.array([float(d[j] @ rel) if rel is not None else float(np.linalg.norm(np.asarray(ob.ground_ned_m, float) - o[j]))
                            for j, (_, ob, rel) in enumerate(part)])  # along the ray to the estimate, else to its ground point # fmt: skip
            for (i, _, _), smp in zip(part, block_samples(ray_displacement_jacobians(o, d, dO, dD, rng), obs_part)):
                self._cGB[i], self._cR[i], self._cGpos[i], self._cfix[i] = smp.GB, smp.R, smp.Gpos, smp.fix
                self._cCu[i], self._cCL[i], self._cD[i], self._cCc[i] = smp.Cu, smp.CL, smp.D, smp.Cc

    def _consider_cov(self) -> Optional[np.ndarray]:
        """The consider covariance (3, 3) of the estimate: the declared errors of the rays in the
        window through ``p = A^-1 sum w_i P_i q_i`` (module docstring of localization.consider)."""
        m = self._model
        if m is None or self.heading_harmonics:
            return None
        self._flush_consider()
        sl = slice(self._start, self._n)
        arrays = {"GB": self._cGB[sl], "R": self._cR[sl], "Gpos": self._cGpos[sl], "fix": self._cfix[sl], "Cu": self._cCu[sl],
                  "CL": self._cCL[sl], "D": self._cD[sl], "Cc": self._cCc[sl]}  # aligned by hand # fmt: skip
        terms = batch_terms(np.linalg.inv(self._A), self._w[sl], arrays, m.gps_white_ne_m)
        return terms.covariance(m, wind_of(m, self._last_fe))

    def _s2(self) -> float:
        """Residual variance per direction: sum w |r|^2 / (2 n - 3), floored (m^2)."""
        p = self._p
        assert p is not None  # only called with an estimate (covariance)
        ssr = float(p @ self._A @ p - 2.0 * self._b @ p + self._c)  # sum w |P (p - o)|^2
        dof = max(2 * self.n_rays - 3 - (self._theta.size if self._theta.any() else 0), 1)
        return max(ssr / dof, self.min_sigma_m**2)

    def _cov_rel(self) -> np.ndarray:
        if self.heading_harmonics and self._theta.any():  # heading coefficients marginalised
            return self._s2() * np.linalg.inv(self._A - self._schur)
        return self._s2() * np.linalg.inv(self._A)  # cov = s^2 A^-1

    def estimate(self, t_s: float) -> Optional[np.ndarray]:
        return None if self._p is None else self._p + self._ref

    def covariance(self, t_s: float) -> Optional[np.ndarray]:
        """(3, 3) m^2 NED covariance of the estimate, or None before one: the consider covariance of
        the declared errors when the observations carry them (not with ``heading_harmonics``), else
        :meth:`own_covariance`."""
        if self._p is None:
            return None
        c = self._consider_cov()
        return self._cov_rel() if c is None else c

    def own_covariance(self, t_s: float) -> Optional[np.ndarray]:
        """(3, 3) m^2: ``s^2 A^-1`` (the residual scatter), without the consider terms; None before an estimate."""
        return None if self._p is None else self._cov_rel()

    @property
    def weights(self) -> np.ndarray:
        """(n_rays,) Huber weights of the rays in the window (1 = inlier)."""
        return self._w[self._start : self._n].copy()
