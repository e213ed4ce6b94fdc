"""Interacting multiple model (IMM) tracker of a manoeuvring ground target (filterpy), with gating.

Two constant-velocity models of the state x = [north, east, v_north, v_east] (m, m/s), the same
F(dt), Q(dt) and measurement z = H x + v, R = r_m2 I as cv_kalman (its module docstring), that
differ only in the white-acceleration density: a near-constant-velocity model (``q_cv_mps2``,
small: it averages the orbit-periodic errors) and a manoeuvre model (``q_manoeuvre_mps2``, large:
it follows turns and starts). filterpy's :class:`~filterpy.kalman.IMMEstimator` mixes them
(Bar-Shalom et al. 2001, 11.6.6): mixing, per-model predict and update, mode probabilities from
the per-model likelihoods.

Mode switching is a continuous-time Markov chain with mean sojourn times ``sojourn_cv_s`` and
``sojourn_manoeuvre_s`` (rates l0 = 1/tau0, l1 = 1/tau1), discretised exactly for the actual dt:

    p01(dt) = l0 / (l0 + l1) (1 - exp(-(l0 + l1) dt)),   p10(dt) = l1 / (l0 + l1) (1 - exp(-(l0 + l1) dt)),

so M(a) M(b) = M(a + b) as F and Q do; the first measurement starts the chain at its stationary
distribution (l1, l0) / (l0 + l1).

Gating as cv_kalman's: after ``warmup`` accepted measurements a measurement outside the
``gate_chi2`` gate (nu_j^T S_j^-1 nu_j) of *every* model is skipped (the state is restored to
before the predict) and counted in ``n_gated``; ``reacquire_after`` consecutive ones restart the track
from them (:class:`~localization.estimators.cv_kalman.ReacquiringTrack`).
``estimate(t_s)`` / ``covariance(t_s)`` predict the mixture to ``t_s`` without changing the state:
both models share F, so the mixture's mean is F x and its covariance F P F^T + sum_j c_j Q_j(dt)
(x, P the combined posterior, c = mu M(dt) the predicted mode probabilities).
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from filterpy.kalman import IMMEstimator as _FilterpyIMM
from filterpy.kalman import KalmanFilter as _FilterpyKalman

from localization.estimators.base import param_number, register
from localization.estimators.cv_kalman import _H, ReacquiringTrack, cv_F, cv_Q


def mode_transition(dt: float, sojourn_s: tuple[float, float]) -> np.ndarray:
    """(2, 2) Markov transition matrix M[i, j] = P(mode j at t + dt | mode i at t), dt >= 0 (s)."""
    l0, l1 = 1.0 / sojourn_s[0], 1.0 / sojourn_s[1]
    s = l0 + l1
    leave = 1.0 - np.exp(-s * dt)
    p01, p10 = l0 / s * leave, l1 / s * leave
    return np.array([[1.0 - p01, p01], [p10, 1.0 - p10]])


@register("imm")
class IMM(ReacquiringTrack):
    """Two-model IMM target tracker (near-constant velocity + manoeuvre); see the module docstring.

    Params: ``r_m2`` (100.0) measurement variance per axis (m^2); ``q_cv_mps2`` (0.005) and
    ``q_manoeuvre_mps2`` (1.0) white-acceleration densities (m/s^2/sqrt(Hz)) of the two models;
    ``sojourn_cv_s`` (60.0) and ``sojourn_manoeuvre_s`` (10.0) mean times in each mode (s);
    ``v0_sigma_mps`` (5.0) prior velocity std; ``gate_chi2`` (13.8; None: no gating);
    ``warmup`` (5); ``reacquire_after`` (5; None: never), as cv_kalman's.
    """

    predicts_motion = True  # estimate(t_s) moves with t_s: the ground station points and orbits there

    def __init__(
        self,
        r_m2: float = 100.0,
        q_cv_mps2: float = 0.005,
        q_manoeuvre_mps2: float = 1.0,
        sojourn_cv_s: float = 60.0,
        sojourn_manoeuvre_s: float = 10.0,
        v0_sigma_mps: float = 5.0,
        gate_chi2: Optional[float] = 13.8,
        warmup: int = 5,
        reacquire_after: Optional[int] = 5,
    ) -> None:
        for name, v in (
            ("r_m2", r_m2),
            ("v0_sigma_mps", v0_sigma_mps),
            ("sojourn_cv_s", sojourn_cv_s),
            ("sojourn_manoeuvre_s", sojourn_manoeuvre_s),
            ("q_manoeuvre_mps2", q_manoeuvre_mps2),
        ):
            param_number(name, v, gt=0)
        param_number("q_cv_mps2", q_cv_mps2, ge=0, what="m/s^2 per sqrt(Hz)")
        if not q_cv_mps2 < q_manoeuvre_mps2:
            raise ValueError(f"q_cv_mps2 must be >= 0 and below q_manoeuvre_mps2 ({q_manoeuvre_mps2!r}), got {q_cv_mps2!r}")
        self.r_m2 = float(r_m2)
        self.q_mps2 = (float(q_cv_mps2), float(q_manoeuvre_mps2))
        self.sojourn_s = (float(sojourn_cv_s), float(sojourn_manoeuvre_s))
        self.v0_sigma_mps = float(v0_sigma_mps)
        self._set_gating(gate_chi2, warmup, reacquire_after)
        self.reset()

    def reset(self) -> None:
        self.imm: Optional[_FilterpyIMM] = None
        self.n = 0  # accepted measurements
        self.n_gated = 0
        self.n_out_of_order = 0
        self.n_restarts = 0
        self._rejected = []
        self._t = None  # time of the state
        self._down_m = 0.0

    def _start(self, t: float, z3: np.ndarray) -> None:
        filters = []
        for _ in self.q_mps2:
            kf = _FilterpyKalman(dim_x=4, dim_z=2)
            kf.H, kf.R = _H.copy(), self.r_m2 * np.eye(2)
            kf.x = np.array([z3[0], z3[1], 0.0, 0.0])  # x0 = [z, 0]
            kf.P = np.diag([self.r_m2, self.r_m2, self.v0_sigma_mps**2, self.v0_sigma_mps**2])
            filters.append(kf)
        l0, l1 = 1.0 / self.sojourn_s[0], 1.0 / self.sojourn_s[1]
        self.imm = _FilterpyIMM(filters, np.array([l1, l0]) / (l0 + l1), np.eye(2))  # stationary mu
        self._t, self._down_m, self.n = t, float(z3[2]), 1

    def _running(self) -> _FilterpyIMM:
        """The filterpy IMM, which exists from the first measurement on (n > 0)."""
        assert self.imm is not None, "no IMM before the first measurement"
        return self.imm

    def _measure(self, t: float, z3: np.ndarray) -> None:
        z = z3[:2]
        if self.n == 0:
            self._start(t, z3)
            return
        assert self._t is not None  # n > 0: set by the first measurement
        dt = t - self._t
        if dt < 0:
            self.n_out_of_order += 1
            return
        imm = self._running()
        saved = [(kf.x.copy(), kf.P.copy()) for kf in imm.filters], imm.x.copy(), imm.P.copy(), imm.M
        for kf, q in zip(imm.filters, self.q_mps2):
            kf.F, kf.Q = cv_F(dt), cv_Q(dt, q)
        imm.M = mode_transition(dt, self.sojourn_s)
        imm._compute_mixing_probabilities()  # filterpy mixes with the M of the last update; dt varies
        imm.predict()  # mix, then each model: x = F x; P = F P F^T + Q_j
        if self.gate_chi2 is not None and self.n >= self.warmup:
            d2 = []
            for kf in imm.filters:
                nu = z - _H @ kf.x
                S = _H @ kf.P @ _H.T + kf.R
                d2.append(float(nu @ np.linalg.solve(S, nu)))
            if min(d2) > self.gate_chi2:  # outside every model's gate: back to the state before predict
                for kf, (x, P) in zip(imm.filters, saved[0]):
                    kf.x, kf.P = x, P
                imm.x, imm.P, imm.M = saved[1], saved[2], saved[3]
                imm._compute_mixing_probabilities()  # omega, cbar of the restored mu and M
                self._gated(t, z3)
                return
        imm.update(z)  # per-model update; mu_j ~ c_j L_j; combined x, P
        self._accepted(t, z3)

    def _predict(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        assert self._t is not None  # only called once n > 0
        dt = float(t_s) - self._t
        imm = self._running()
        F = cv_F(dt)
        x = F @ imm.x
        P = F @ imm.P @ F.T
        if dt > 0:  # no process noise backwards
            c = imm.mu @ mode_transition(dt, self.sojourn_s)
            P = P + sum(cj * cv_Q(dt, q) for cj, q in zip(c, self.q_mps2))
        return x, P

    def _state_x(self) -> np.ndarray:
        return self._running().x

    @property
    def mode_probabilities(self) -> Optional[np.ndarray]:
        """(2,) probabilities of (near-constant velocity, manoeuvre) after the last accepted measurement."""
        return None if self.n == 0 else np.array(self._running().mu, float)
