"""Constant-velocity Kalman filter of a moving ground target (filterpy), with innovation gating.

State x = [north, east, v_north, v_east] (m, m/s). Measurements are the (north, east) of the
flat-ground points of *used* observations, z = H x + v, H = [I 0], R = r_m2 I (m^2; the thesis's
R = 100 I by default). The target's acceleration is white noise of spectral density q^2
(q = ``q_mps2`` in m/s^2 per sqrt(Hz)), discretised exactly for the actual dt between frames
(Bar-Shalom et al. 2001, 6.2.2):

    F(dt) = [[I, dt I], [0, I]],     Q(dt) = q^2 [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]].

Each used measurement: predict to its capture time, gate, update. After ``warmup`` accepted
measurements, one whose innovation nu = z - H x has nu^T S^-1 nu > ``gate_chi2``
(S = H P H^T + R) is skipped and counted in ``n_gated``; the state stays as it was (not even
predicted: F and Q compose exactly, so a later predict reaches the same state).
``estimate(t_s)`` / ``covariance(t_s)`` predict to ``t_s`` without changing the state.

Re-acquisition: after ``reacquire_after`` consecutive gated measurements the track is declared
lost and restarted from those measurements (a fresh filter fed them in order; ``n_restarts``).
Without it a gate that rejects everything is a trap: the state coasts on its last velocity, the
innovation and its predicted sigma both grow linearly with the coast, so nu^T S^-1 nu tends to
the constant (v_true - v)^T P_v^-1 (v_true - v); for a spurious velocity beyond the gate only the
slow q^2 dt growth of P_v lets a measurement in again, if ever, while the prediction runs off at
that speed (docs/estimator_methods.md, "The lock-out, and re-acquisition"). A false detection (a
random pixel) rarely repeats
``reacquire_after`` times in a row; a lost track always does.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from filterpy.kalman import KalmanFilter as _FilterpyKalman

from localization.estimators.base import Observation, param_int, param_number, register

_H = np.hstack([np.eye(2), np.zeros((2, 2))])  # z = H x: the position


def cv_F(dt: float) -> np.ndarray:
    """(4, 4) constant-velocity transition over dt (s)."""
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt  # p' = p + dt v
    return F


def cv_Q(dt: float, q_mps2: float) -> np.ndarray:
    """(4, 4) process noise of white acceleration (density q_mps2^2) over dt >= 0 (s)."""
    q2 = q_mps2**2
    Q = np.zeros((4, 4))
    Q[0, 0] = Q[1, 1] = q2 * dt**3 / 3.0  # position: q^2 dt^3 / 3
    Q[0, 2] = Q[2, 0] = Q[1, 3] = Q[3, 1] = q2 * dt**2 / 2.0  # cross: q^2 dt^2 / 2
    Q[2, 2] = Q[3, 3] = q2 * dt  # velocity: q^2 dt
    return Q


def check_reacquire_after(reacquire_after) -> None:
    """ValueError unless None or a whole number >= 1 of consecutive gated measurements."""
    param_int("reacquire_after", reacquire_after, 1, none_ok=True, what="of consecutive gated measurements (null: never)")


class ReacquiringTrack:
    """The update/re-acquisition logic the gated trackers share (cv_kalman, imm).

    The subclass has ``reset()`` (which empties ``_rejected`` and zeroes the counters),
    ``_measure(t_s, z3)`` (accept, gate into ``_rejected``, or skip as out of order),
    ``reacquire_after`` and the counters ``n_gated``, ``n_out_of_order``, ``n_restarts``; and the
    accessors of a predicted track, from its ``_predict`` and ``_state_x``.
    """

    # set by _set_gating
    gate_chi2: Optional[float]
    warmup: int
    reacquire_after: Optional[int]
    # set by the subclass's reset()
    n: int  # accepted measurements
    n_gated: int
    n_out_of_order: int  # used measurements older than the state (skipped)
    n_restarts: int  # re-acquisitions after reacquire_after consecutive gated measurements
    _rejected: list[tuple[float, np.ndarray]]  # (t_s, (3,) ground point) since the last accepted
    _t: Optional[float]  # time of the state, None before the first measurement
    _down_m: float

    # the subclass's
    def reset(self) -> None:
        raise NotImplementedError

    def _measure(self, t: float, z3: np.ndarray) -> None:
        raise NotImplementedError

    def _predict(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(x (4,), P (4, 4)) predicted to t_s without changing the state (only once n > 0)."""
        raise NotImplementedError

    def _state_x(self) -> np.ndarray:
        """(4,) the state of the subclass's filter (only once n > 0)."""
        raise NotImplementedError

    def update(self, obs: Observation) -> None:
        z3 = obs.ground_ned_m if obs.used else None
        if z3 is None:
            return  # no detection / not used: bookkeeping only
        self._measure(float(obs.t_s), np.asarray(z3, float))
        if self.reacquire_after is not None and len(self._rejected) >= self.reacquire_after:
            self._restart()

    def _restart(self) -> None:
        """The track is lost: a fresh track from the consecutive rejected measurements (counters kept)."""
        buffered, counts = self._rejected, (self.n_gated, self.n_out_of_order, self.n_restarts + 1)
        self.reset()
        for t, z3 in buffered:
            self._measure(t, z3)
        self.n_gated, self.n_out_of_order, self.n_restarts = counts

    def _set_gating(self, gate_chi2, warmup, reacquire_after) -> None:
        """Check and keep the gate (chi-square bound or None), warm-up count and re-acquisition count."""
        param_number("gate_chi2", gate_chi2, gt=0, none_ok=True, what="chi-square bound; null: no gating")
        param_int("warmup", warmup, 1, what="measurements")
        check_reacquire_after(reacquire_after)
        self.gate_chi2 = None if gate_chi2 is None else float(gate_chi2)
        self.warmup = int(warmup)
        self.reacquire_after = None if reacquire_after is None else int(reacquire_after)

    def _gated(self, t: float, z3: np.ndarray) -> None:
        self.n_gated += 1
        self._rejected.append((t, z3))

    def _accepted(self, t: float, z3: np.ndarray) -> None:
        self._t, self._down_m = t, float(z3[2])
        self.n += 1
        self._rejected.clear()

    def estimate(self, t_s: float) -> Optional[np.ndarray]:
        """(3,) NED position predicted to t_s (down: that of the newest used ground point), or None."""
        if self.n == 0:
            return None
        x, _ = self._predict(t_s)
        return np.array([x[0], x[1], self._down_m])

    def covariance(self, t_s: float) -> Optional[np.ndarray]:
        """(2, 2) m^2 north/east covariance predicted to t_s, or None."""
        if self.n == 0:
            return None
        return self._predict(t_s)[1][:2, :2].copy()

    def state_covariance(self, t_s: float) -> Optional[np.ndarray]:
        """(4, 4) covariance of [n, e, vn, ve] predicted to t_s, or None."""
        return None if self.n == 0 else self._predict(t_s)[1]

    @property
    def velocity_ne_mps(self) -> Optional[np.ndarray]:
        """(2,) estimated north/east velocity (m/s), or None before the first measurement."""
        return None if self.n == 0 else np.array(self._state_x()[2:4], float)


@register("cv_kalman")
class CVKalman(ReacquiringTrack):
    """Constant-velocity target tracker; see the module docstring.

    Params: ``r_m2`` (100.0) measurement variance per axis (m^2); ``q_mps2`` (0.2) white
    acceleration density (m/s^2/sqrt(Hz)); ``v0_sigma_mps`` (5.0) prior velocity std at the
    first measurement (the first position is the first measurement, variance r_m2);
    ``gate_chi2`` (13.8 = chi2(2) at 0.999; None: no gating); ``warmup`` (5) accepted
    measurements before gating starts; ``reacquire_after`` (5) consecutive gated measurements
    after which the track restarts from them (None: never, the behaviour before the fix).
    """

    predicts_motion = True  # estimate(t_s) moves with t_s: the ground station points and orbits there

    def __init__(
        self,
        r_m2: float = 100.0,
        q_mps2: float = 0.2,
        v0_sigma_mps: float = 5.0,
        gate_chi2: Optional[float] = 13.8,
        warmup: int = 5,
        reacquire_after: Optional[int] = 5,
    ) -> None:
        for name, v in (("r_m2", r_m2), ("v0_sigma_mps", v0_sigma_mps)):
            param_number(name, v, gt=0)
        param_number("q_mps2", q_mps2, ge=0, what="m/s^2 per sqrt(Hz); 0 = exactly constant velocity")
        self.r_m2 = float(r_m2)
        self.q_mps2 = float(q_mps2)
        self.v0_sigma_mps = float(v0_sigma_mps)
        self._set_gating(gate_chi2, warmup, reacquire_after)
        self.reset()

    def reset(self) -> None:
        kf = _FilterpyKalman(dim_x=4, dim_z=2)
        kf.H = _H.copy()
        kf.R = self.r_m2 * np.eye(2)  # R = r I
        self.kf = kf
        self.n = 0  # accepted measurements
        self.n_gated = 0
        self.n_out_of_order = 0  # used measurements older than the state (skipped)
        self.n_restarts = 0  # re-acquisitions after reacquire_after consecutive gated measurements
        self._rejected = []  # (t_s, (3,) ground point) since the last accepted
        self._t = None  # time of the state
        self._down_m = 0.0

    def _measure(self, t: float, z3: np.ndarray) -> None:
        z = z3[:2]
        kf = self.kf
        if self.n == 0:
            kf.x = np.array([z[0], z[1], 0.0, 0.0])  # x0 = [z, 0]
            kf.P = np.diag([self.r_m2, self.r_m2, self.v0_sigma_mps**2, self.v0_sigma_mps**2])
            self._t, self._down_m, self.n = t, float(z3[2]), 1
            return
        assert self._t is not None  # n > 0: set by the first measurement
        dt = t - self._t
        if dt < 0:
            self.n_out_of_order += 1
            return
        F, Q = cv_F(dt), cv_Q(dt, self.q_mps2)
        x_pred = F @ kf.x  # x- = F x
        P_pred = F @ kf.P @ F.T + Q  # P- = F P F^T + Q
        if self.gate_chi2 is not None and self.n >= self.warmup:
            nu = z - _H @ x_pred  # innovation
            S = _H @ P_pred @ _H.T + kf.R  # S = H P- H^T + R
            if float(nu @ np.linalg.solve(S, nu)) > self.gate_chi2:  # nu^T S^-1 nu > gate
                self._gated(t, z3)
                return
        kf.F, kf.Q = F, Q
        kf.predict()  # x = F x; P = F P F^T + Q
        kf.update(z)  # K = P H^T S^-1; x = x + K nu; P = (I - K H) P (I - K H)^T + K R K^T
        self._accepted(t, z3)

    def _predict(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        assert self._t is not None  # only called once n > 0
        dt = float(t_s) - self._t
        F = cv_F(dt)
        x = F @ self.kf.x
        P = F @ self.kf.P @ F.T + cv_Q(max(dt, 0.0), self.q_mps2)  # no process noise backwards
        return x, P

    def _state_x(self) -> np.ndarray:
        return self.kf.x
