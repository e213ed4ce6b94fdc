"""Filters that fuse per-image target estimates into one location (thesis 3.5).

Every filter takes one horizontal estimate ``z`` per image, a (2,) array of
north/east metres (the first two components of eq. 3.12, i.e. eq. 3.18 /
3.34), and returns its current estimate. ``z = None`` is a missed
measurement: nothing changes and the current estimate is returned.

Implementations: :class:`TrueAverage` (eq. 3.15), :class:`MovingAverage`
(eq. 3.16, by sample count or by time, e.g. the last full orbit),
:class:`RecursiveLeastSquares` (the pseudo-code 3.17-3.29) and
:class:`KalmanFilter` (the pseudo-code 3.30-3.40 on ``filterpy.kalman.KalmanFilter``'s
equations). :func:`make_filter` builds one by name.

The per-sample work runs in plain floats (a frame's 2x2 algebra costs less written out than as
numpy calls on tiny arrays). The numpy forms stay beside them as the tests' oracles: the RLS
pseudo-code literally (:class:`_RlsAxis`) and filterpy's equations in numpy (:class:`_Kalman2`);
the true average's floats are its numpy running sums to the bit, the RLS's and Kalman filter's
agree with their oracles to about 1e-13 relative (tests/test_filters.py,
tests/test_kalman2_filterpy.py).
"""

from __future__ import annotations

import inspect
import math
from collections import deque
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from localization.estimators.base import param_int, param_number


class _Kalman2:
    """The part of ``filterpy.kalman.KalmanFilter`` (1.4.5) the thesis filter uses, written out with
    the same numpy operations in the same order (so the same doubles): ``predict()`` with no
    control input and ``update(z)`` with the filter's own R and H (Joseph form). Importing
    filterpy pulls in scipy (about a second); tests hold the two equal, and :class:`KalmanFilter`'s
    floats to this."""

    def __init__(self, dim_x: int, dim_z: int):
        self.dim_x, self.dim_z = dim_x, dim_z
        self.x = np.zeros(dim_x)
        self.P = np.eye(dim_x)
        self.Q = np.eye(dim_x)
        self.R = np.eye(dim_z)
        self.F = np.eye(dim_x)
        self.H = np.zeros((dim_z, dim_x))
        self._alpha_sq = 1.0
        self._I = np.eye(dim_x)
        self.K = np.zeros((dim_x, dim_z))

    def predict(self) -> None:
        dot = np.dot
        self.x = dot(self.F, self.x)
        self.P = self._alpha_sq * dot(dot(self.F, self.P), self.F.T) + self.Q

    def update(self, z) -> None:
        dot = np.dot
        z = np.atleast_2d(z)  # filterpy's reshape_z for a 1-D state
        if z.shape[1] == self.dim_z:
            z = z.T
        if z.shape != (self.dim_z, 1):
            raise ValueError(f"z (shape {z.shape}) must be convertible to shape ({self.dim_z}, 1)")
        if self.x.ndim == 1:
            z = z[:, 0]
        R, H = self.R, self.H
        y = z - dot(H, self.x)
        PHT = dot(self.P, H.T)
        S = dot(H, PHT) + R
        K = dot(PHT, np.linalg.inv(S))
        self.K = K  # (filterpy keeps it too)
        self.x = self.x + dot(K, y)
        I_KH = self._I - dot(K, H)
        self.P = dot(dot(I_KH, self.P), I_KH.T) + dot(dot(K, R), K.T)


@runtime_checkable
class PointFilter(Protocol):
    """A filter of a stationary 2-D point (north, east in m)."""

    name: str

    def update(self, z: np.ndarray | None, t_s: float | None = None) -> np.ndarray | None:
        """Add estimate ``z`` (2,) taken at time ``t_s`` (s; only time windows need it).

        Returns the current estimate (2,), or None while there is none.
        """
        ...

    @property
    def estimate(self) -> np.ndarray | None:
        """(2,) current estimate (m) or None before the first sample."""
        ...

    @property
    def covariance(self) -> np.ndarray | None:
        """(2, 2) covariance of the estimate (m^2) or None where not defined."""
        ...

    def reset(self) -> None:
        """Forget every sample (back to the state after construction)."""
        ...


def _as_point(z) -> np.ndarray | None:
    """z as a finite (2,) float array; None stays None (a missed measurement)."""
    if z is None:
        return None
    arr = np.asarray(z, dtype=float).reshape(-1)
    if arr.shape != (2,):
        raise ValueError(f"a point estimate must have shape (2,) (north, east in m), got {np.shape(z)}")
    a0, a1 = arr.tolist()
    if not (math.isfinite(a0) and math.isfinite(a1)):
        raise ValueError(f"a point estimate must be finite, got {arr}; pass None for a missed measurement")
    return arr


def _as_matrix(value, name: str) -> np.ndarray:
    """A scalar s -> s I (2x2); a (2,) -> diag; a (2, 2) as is."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(2)
    elif arr.shape == (2,):
        arr = np.diag(arr)
    if arr.shape != (2, 2) or not np.isfinite(arr).all():
        raise ValueError(f"{name} must be a finite scalar, (2,) diagonal or (2, 2) matrix, got {value!r}")
    return arr


def _as_covariance(value, name: str, definite: bool) -> np.ndarray:
    """:func:`_as_matrix`, and ValueError unless symmetric with eigenvalues > 0 (``definite``) or >= 0:
    a negative variance (``q: -1``) would make the filter's covariance meaningless, not fail."""
    if isinstance(value, (bool, str)):
        raise ValueError(f"{name} must be a finite scalar, (2,) diagonal or (2, 2) matrix, got {value!r}")
    arr = _as_matrix(value, name)
    eig = np.linalg.eigvalsh(arr) if np.allclose(arr, arr.T) else None
    if eig is None or (eig.min() <= 0 if definite else eig.min() < 0):
        need = "positive definite (variances > 0)" if definite else "positive semi-definite (variances >= 0)"
        raise ValueError(f"{name} must be a symmetric {need} covariance, m^2 (a scalar means that times I), got {value!r}")
    return arr


def _copy(a: np.ndarray | None) -> np.ndarray | None:
    return None if a is None else a.copy()


class TrueAverage:
    """Mean of every sample so far (eq. 3.15), O(1) memory (Welford's running sums).

    ``covariance`` is the covariance of the mean, S / N with S the unbiased
    sample covariance (defined from N = 2 on). ``gain``: the weight of the last
    sample, I / N (None after a missed one): the mean is x_N = (I - K) x_{N-1} + K z_N.
    """

    name = "true_average"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self._mean = (0.0, 0.0)  # floats: numpy's elementwise results on (2,) arrays, the same doubles
        self._m2 = (0.0, 0.0, 0.0, 0.0)  # sum of outer products of deviations, (00, 01, 10, 11)
        self.gain: np.ndarray | None = None

    def update(self, z, t_s: float | None = None) -> np.ndarray | None:
        z = _as_point(z)
        self.gain = None
        if z is not None:
            self.n += 1
            n = self.n
            g = 1.0 / n
            self.gain = np.array(((g, 0.0), (0.0, g)))  # I / n (np.eye(2) / n, the same doubles)
            (z0, z1), (m0, m1) = z.tolist(), self._mean
            d0, d1 = z0 - m0, z1 - m1  # delta = z - mean
            m0, m1 = m0 + d0 / n, m1 + d1 / n  # running form of (3.15)
            self._mean = (m0, m1)
            e0, e1 = z0 - m0, z1 - m1
            a00, a01, a10, a11 = self._m2
            self._m2 = (a00 + d0 * e0, a01 + d0 * e1, a10 + d1 * e0, a11 + d1 * e1)  # + np.outer(delta, z - mean)
        return self.estimate

    @property
    def estimate(self) -> np.ndarray | None:
        return np.array(self._mean) if self.n else None

    @property
    def covariance(self) -> np.ndarray | None:
        if self.n < 2:
            return None
        a00, a01, a10, a11 = self._m2
        return np.array(((a00, a01), (a10, a11))) / (self.n - 1) / self.n


class _RowBuffer:
    """(2,) rows in arrival order in one (capacity, 2) array: ``append``, ``popleft``, ``len`` and
    ``rows()``, the (n, 2) C-contiguous view of them (the values ``np.asarray`` of a deque of the rows
    gives, without building it per call)."""

    __slots__ = ("_a", "_i0", "_i1")

    def __init__(self, capacity: int = 64) -> None:
        self._a = np.empty((capacity, 2))
        self._i0 = self._i1 = 0

    def __len__(self) -> int:
        return self._i1 - self._i0

    def append(self, row: np.ndarray) -> None:
        if self._i1 == self._a.shape[0]:  # at the end: move the rows to the front, or into twice the room
            n = self._i1 - self._i0
            a = self._a if n <= self._a.shape[0] // 2 else np.empty((2 * self._a.shape[0], 2))
            a[:n] = self._a[self._i0 : self._i1]
            self._a, self._i0, self._i1 = a, 0, n
        self._a[self._i1] = row
        self._i1 += 1

    def popleft(self) -> np.ndarray:
        """The oldest row (a view, valid until the next append)."""
        row = self._a[self._i0]
        self._i0 += 1
        return row

    def rows(self) -> np.ndarray:
        return self._a[self._i0 : self._i1]


class MovingAverage:
    """Mean of the most recent samples (eq. 3.16): the last ``window`` samples,
    or those taken less than ``window_s`` seconds before the newest one.

    The time form is the "last full orbit" average: pass the orbit period as
    ``window_s`` (see :meth:`over_orbit`) and give every update its ``t_s``.
    ``covariance`` is the windowed sample covariance / n (from n = 2 on).
    """

    name = "moving_average"
    windowed = True  # equal weights on its n newest samples (localization.consider)

    def __init__(self, window: int | None = None, window_s: float | None = None) -> None:
        if (window is None) == (window_s is None):
            raise ValueError("MovingAverage needs exactly one of window (samples) or window_s (seconds)")
        param_int("window", window, 1, none_ok=True, what="samples")
        param_number("window_s", window_s, gt=0, none_ok=True, what="seconds")
        self.window = None if window is None else int(window)
        self.window_s = None if window_s is None else float(window_s)
        self.reset()

    @classmethod
    def over_orbit(cls, orbit_period_s: float) -> "MovingAverage":
        """Average over the last full orbit of period ``orbit_period_s`` (s)."""
        return cls(window_s=orbit_period_s)

    _RESUM_EVERY = 1024  # recompute the running sum exactly this often (bounds rounding drift)

    def reset(self) -> None:
        self._z = _RowBuffer()
        self._t: deque[float] = deque()
        self._sum = np.zeros(2)
        self._updates = 0
        self._mean: np.ndarray | None = None

    def _pop_oldest(self) -> None:
        self._sum -= self._z.popleft()
        if self._t:
            self._t.popleft()

    def update(self, z, t_s: float | None = None) -> np.ndarray | None:
        z = _as_point(z)
        if z is None:
            return self.estimate
        if self.window_s is not None:
            if t_s is None or not np.isfinite(t_s):
                raise ValueError("a time-window MovingAverage needs the sample time t_s (s) on every update")
            if self._t and t_s < self._t[-1]:
                raise ValueError(f"sample times must not decrease: {t_s} after {self._t[-1]}")
            self._t.append(float(t_s))
        self._z.append(z)
        self._sum += z
        if self.window_s is not None:
            assert t_s is not None  # checked above
            while self._t[0] <= t_s - self.window_s:  # keep t_s - window_s < t_i <= t_s
                self._pop_oldest()
        else:
            assert self.window is not None  # exactly one of window, window_s (the constructor)
            if len(self._z) > self.window:  # keep the last n
                self._pop_oldest()
        self._updates += 1
        if self._updates % self._RESUM_EVERY == 0:
            self._sum = np.sum(self._z.rows(), axis=0)
        self._mean = self._sum / len(self._z)  # (3.16)
        return self.estimate

    @property
    def n(self) -> int:
        """Number of samples in the window now."""
        return len(self._z)

    @property
    def estimate(self) -> np.ndarray | None:
        return _copy(self._mean)

    @property
    def covariance(self) -> np.ndarray | None:
        if len(self._z) < 2:
            return None
        return np.cov(self._z.rows(), rowvar=False) / len(self._z)


_I_1x1 = np.eye(1)  # a_N1 of (3.17), one read-only array (the same values as np.eye(1) per update)
_I_1x1.flags.writeable = False


class _RlsAxis:
    """The thesis's RLS pseudo-code for one axis (3.17-3.29), kept literal: the oracle of the
    filter's :class:`_RlsAxisFloats`.

    ``A_N`` (N, 1) and ``b_N`` (N,) grow by one row per sample as in
    (3.24)-(3.25), stored in a doubling buffer; (3.26) is O(N) per update.
    """

    def __init__(self) -> None:
        self.P_N: np.ndarray | None = None  # (1, 1)
        self._A = np.empty((0, 1))
        self._b = np.empty(0)
        self.N = 0
        self.X: float | None = None

    @property
    def A_N(self) -> np.ndarray:
        return self._A[: self.N]

    @property
    def b_N(self) -> np.ndarray:
        return self._b[: self.N]

    def _append(self, a: np.ndarray, b: float) -> None:
        if self.N == self._b.shape[0]:
            cap = max(16, 2 * self.N)
            self._A = np.concatenate([self._A, np.empty((cap - self.N, 1))])
            self._b = np.concatenate([self._b, np.empty(cap - self.N)])
        self._A[self.N] = a
        self._b[self.N] = b
        self.N += 1

    def update(self, b_N1: float) -> float:
        a_N1 = _I_1x1  # (3.17) a_N1 = I_1x1; b_N1 (3.18) is the caller's x_cc + lambda (xbar - x_cc)
        if self.N == 0:  # isempty(A_N)
            self._append(a_N1[0], b_N1)  # (3.19) A_N = [a_N1], (3.20) b_N = [b_N1]
            A_N = self.A_N
            P_N1 = np.linalg.inv(A_N.T @ A_N)  # (3.21) P_N = (A_N^T A_N)^-1
            X_N1 = P_N1 @ A_N.T @ self.b_N  # (3.22) X_N1 = P_N A_N^T b_N
        else:
            P_N = self.P_N
            assert P_N is not None  # N > 0: set by the first sample
            P_N1 = P_N - (P_N @ a_N1.T @ a_N1 @ P_N) / (1.0 + a_N1 @ P_N @ a_N1.T)  # (3.23)
            self._append(a_N1[0], b_N1)  # (3.24) A_N1 = [A_N a_N1]^T, (3.25) b_N1 = [b_N b_N1]^T
            X_N1 = P_N1 @ self.A_N.T @ self.b_N  # (3.26) X_N1 = P_N1 A_N1^T b_N1
        self.P_N = P_N1  # (3.27) P_N = P_N1; (3.28)-(3.29) A_N, b_N already hold the new rows
        self.X = float(X_N1[0])
        return self.X


class _RlsAxisFloats:
    """:class:`_RlsAxis` in floats, the filter's own: the same recursion with a_N1 = 1, where
    (3.23) is P - P P / (1 + P) (the literal form's doubles) and A_N1^T b_N1 of (3.26) is the running
    sum of the b's (the literal form sums them again each update, in BLAS's order: the same value to
    rounding). ``A_N``, ``b_N`` and ``P_N`` give the literal form's arrays."""

    __slots__ = ("P", "_sum", "_b", "X")

    def __init__(self) -> None:
        self.P: float | None = None  # P_N, the (1, 1)'s element
        self._sum = 0.0  # A_N^T b_N
        self._b: list[float] = []  # b_N
        self.X: float | None = None

    @property
    def N(self) -> int:
        return len(self._b)

    @property
    def A_N(self) -> np.ndarray:
        return np.ones((len(self._b), 1))

    @property
    def b_N(self) -> np.ndarray:
        return np.array(self._b, dtype=float)

    @property
    def P_N(self) -> np.ndarray | None:
        return None if self.P is None else np.array([[self.P]])

    def update(self, b_N1: float) -> float:
        P = self.P
        # (3.21) P_N = (A_N^T A_N)^-1 = 1 for the first sample; else (3.23) with a_N1 = 1
        P = 1.0 if P is None else P - (P * P) / (1.0 + P)
        self._b.append(b_N1)  # (3.20) / (3.25) b_N1 = [b_N b_N1]^T
        self._sum += b_N1  # A_N1^T b_N1 (A all ones)
        self.P = P  # (3.27) P_N = P_N1
        self.X = X = P * self._sum  # (3.22) / (3.26) X_N1 = P_N1 A_N1^T b_N1
        return X


class RecursiveLeastSquares:
    """The thesis's RLS filter (3.17-3.29), run separately for north and east.

    Fits the constant model b_i = X * 1 by least squares, so its result is the
    true average (3.15). ``covariance`` is the least-squares parameter
    covariance diag(s_x^2, s_y^2) P_N, with s^2 the residual variance
    b_N - A_N X over N - 1 degrees of freedom (defined from N = 2 on).
    """

    name = "rls"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        # X (north) and Y (east): "the same equations apply for Y" (in floats; _RlsAxis is the literal form)
        self.axes = (_RlsAxisFloats(), _RlsAxisFloats())
        self.gain: np.ndarray | None = None  # K of the last update: I / N (the true average's), None after a miss

    def update(self, z, t_s: float | None = None) -> np.ndarray | None:
        z = _as_point(z)
        self.gain = None
        if z is not None:
            b0, b1 = z.tolist()
            self.axes[0].update(b0)
            self.axes[1].update(b1)
            g = 1.0 / self.n
            self.gain = np.array(((g, 0.0), (0.0, g)))  # I / N (np.eye(2) / N, the same doubles)
        return self.estimate

    @property
    def n(self) -> int:
        return self.axes[0].N

    @property
    def estimate(self) -> np.ndarray | None:
        if self.n == 0:
            return None
        return np.array([axis.X for axis in self.axes])

    @property
    def covariance(self) -> np.ndarray | None:
        if self.n < 2:
            return None
        var = []
        for ax in self.axes:
            assert ax.P is not None  # N >= 2: set by the first sample
            s2 = float(np.sum((ax.b_N - ax.X) ** 2)) / (ax.N - 1)  # residual variance (A_N X = X: all ones)
            var.append(s2 * ax.P)
        return np.diag(var)


class KalmanFilter:
    """The thesis's Kalman filter of a stationary target (3.30-3.40) on filterpy.

    State x = [north, east] (m), F = H = I. Defaults are the thesis's:
    ``x0 = [0, 0]``, ``p0 = 1200 I``, ``q = 0.01 I``, ``r = 100 I`` (scalars
    mean multiples of I; (2,) diagonals and (2, 2) matrices are accepted).
    Each measurement is one predict (3.35) then one update (3.36)-(3.38), in
    the thesis's order. filterpy's update uses the Joseph form of (3.38),
    which equals (I - K) P for this optimal gain up to rounding.
    A missed measurement (None) changes nothing, as the thesis's routine
    only runs when there is an image; ``estimate``/``covariance`` are None
    before the first measurement (x0, P0 are a prior, not an estimate).

    ``gate_chi2`` (optional, default None = the thesis's filter, no gating):
    once the filter has an estimate, a measurement whose innovation
    nu = z - x has ``nu^T S^-1 nu > gate_chi2`` (S = P + Q + R, the
    innovation covariance after the predict) is skipped (no predict, no update)
    and counted in ``n_gated``; e.g. 13.8 is chi2(2) at 0.999. The first
    measurement is never gated (the prior P0 is not a measured estimate).
    """

    name = "kalman"

    def __init__(self, x0=(0.0, 0.0), p0=1200.0, q=0.01, r=100.0, gate_chi2=None) -> None:
        param_number("gate_chi2", gate_chi2, gt=0, none_ok=True, what="chi-square bound; null: no gating")
        self.gate_chi2 = None if gate_chi2 is None else float(gate_chi2)
        self.x0 = np.asarray(x0, dtype=float).reshape(-1)
        if self.x0.shape != (2,) or not np.isfinite(self.x0).all():
            raise ValueError(f"x0 must be a finite (2,) north/east point, got {x0!r}")
        self.P0 = _as_covariance(p0, "p0", definite=True)
        self.Q = _as_covariance(q, "q", definite=False)
        self.R = _as_covariance(r, "r", definite=True)
        self.reset()

    def reset(self) -> None:
        # The state as floats (the 2x2 algebra written out; _Kalman2, filterpy's numpy form, is the
        # tests' oracle): x = (north, east) m, P, Q, R as (p00, p01, p10, p11) m^2.
        self._x = tuple(self.x0.tolist())  # (3.30) x_old = [0, 0]^T
        self._P = tuple(self.P0.ravel().tolist())  # (3.31) P_old = 1200 I
        self._Q = tuple(self.Q.ravel().tolist())  # (3.32) Q = 0.01 I
        self._R = tuple(self.R.ravel().tolist())  # (3.33) R = 100 I
        # F = H = I: a stationary target whose measurement Y (3.34) is the position itself
        self.n = 0
        self.n_gated = 0
        self.gain: np.ndarray | None = None  # K of the last update (None after a missed or gated one)

    def _gated(self, z0: float, z1: float) -> bool:
        """True if gating is on, there is an estimate, and z's innovation is beyond the gate."""
        if self.gate_chi2 is None or self.n == 0:
            return False
        (x0, x1), (p00, p01, p10, p11), (q00, q01, q10, q11), (r00, r01, r10, r11) = self._x, self._P, self._Q, self._R
        n0, n1 = z0 - x0, z1 - x1  # innovation nu = Y - x_old (H = I)
        s00, s01, s10, s11 = p00 + q00 + r00, p01 + q01 + r01, p10 + q10 + r10, p11 + q11 + r11  # S = P_old + Q + R
        det = s00 * s11 - s01 * s10
        d2 = (n0 * (s11 * n0 - s01 * n1) + n1 * (s00 * n1 - s10 * n0)) / det  # nu^T S^-1 nu
        return d2 > self.gate_chi2

    def update(self, z, t_s: float | None = None) -> np.ndarray | None:
        z = _as_point(z)  # Y of (3.34): x_cc + lambda (xbar_obj - x_cc), same for y
        self.gain = None
        if z is None:
            return self.estimate
        z0, z1 = z.tolist()
        if self._gated(z0, z1):
            self.n_gated += 1
            return self.estimate
        (x0, x1), (p00, p01, p10, p11), (q00, q01, q10, q11), (r00, r01, r10, r11) = self._x, self._P, self._Q, self._R
        # (3.35) P = F P_old F^T + Q = P_old + Q   (x = F x_old = x_old)
        p00, p01, p10, p11 = p00 + q00, p01 + q01, p10 + q10, p11 + q11
        # (3.36) K = P H^T (H P H^T + R)^-1 = P S^-1, S = P + R
        s00, s01, s10, s11 = p00 + r00, p01 + r01, p10 + r10, p11 + r11
        det = s00 * s11 - s01 * s10
        i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
        k00, k01 = p00 * i00 + p01 * i10, p00 * i01 + p01 * i11
        k10, k11 = p10 * i00 + p11 * i10, p10 * i01 + p11 * i11
        # (3.37) x = x_old + K (Y - H x_old)
        y0, y1 = z0 - x0, z1 - x1
        self._x = (x0 + (k00 * y0 + k01 * y1), x1 + (k10 * y0 + k11 * y1))
        # (3.38) P = (I - K H) P (I - K H)^T + K R K^T: filterpy's Joseph form, (I - K) P to rounding
        a00, a01, a10, a11 = 1.0 - k00, -k01, -k10, 1.0 - k11  # I - K H
        b00, b01 = a00 * p00 + a01 * p10, a00 * p01 + a01 * p11  # (I - K) P
        b10, b11 = a10 * p00 + a11 * p10, a10 * p01 + a11 * p11
        c00, c01 = k00 * r00 + k01 * r10, k00 * r01 + k01 * r11  # K R
        c10, c11 = k10 * r00 + k11 * r10, k10 * r01 + k11 * r11
        self._P = (
            (b00 * a00 + b01 * a01) + (c00 * k00 + c01 * k01),
            (b00 * a10 + b01 * a11) + (c00 * k10 + c01 * k11),
            (b10 * a00 + b11 * a01) + (c10 * k00 + c11 * k01),
            (b10 * a10 + b11 * a11) + (c10 * k10 + c11 * k11),
        )
        self.n += 1  # (3.39)-(3.40) x_old = x, P_old = P
        self.gain = np.array(((k00, k01), (k10, k11)))
        return self.estimate

    @property
    def prior_covariance(self) -> np.ndarray:
        """P0: the covariance of the prior x0, whose weight (I - K_n) ... (I - K_1) the estimate keeps."""
        return self.P0

    @property
    def estimate(self) -> np.ndarray | None:
        return np.array(self._x) if self.n else None

    @property
    def covariance(self) -> np.ndarray | None:
        p00, p01, p10, p11 = self._P
        return np.array(((p00, p01), (p10, p11))) if self.n else None


# Registry: filter name -> constructor. Add a filter by adding an entry.
FILTERS: dict[str, Callable[..., PointFilter]] = {
    TrueAverage.name: TrueAverage,
    MovingAverage.name: MovingAverage,
    RecursiveLeastSquares.name: RecursiveLeastSquares,
    KalmanFilter.name: KalmanFilter,
}


def make_filter(name: str, **params) -> PointFilter:
    """Build the filter registered as ``name`` with constructor ``params``.

    Raises ValueError naming the valid filters, or the valid parameters.
    """
    try:
        cls = FILTERS[name]
    except KeyError:
        raise ValueError(f"unknown filter {name!r}; valid filters: {', '.join(sorted(FILTERS))}") from None
    sig = inspect.signature(cls)
    try:
        sig.bind(**params)
    except TypeError:
        valid = ", ".join(sig.parameters) or "(none)"
        raise ValueError(f"filter {name!r} got parameters {sorted(params)}; it takes: {valid}") from None
    return cls(**params)
