"""The thesis Kalman filter's written-out filterpy equations (filters._Kalman2) give filterpy's doubles."""

import numpy as np
import pytest

from localization.estimators.filters import KalmanFilter, _Kalman2

filterpy_kalman = pytest.importorskip("filterpy.kalman")


@pytest.mark.parametrize("seed", range(5))
def test_kalman2_equals_filterpy_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    a, b = _Kalman2(dim_x=2, dim_z=2), filterpy_kalman.KalmanFilter(dim_x=2, dim_z=2)
    for kf in (a, b):
        kf.x = np.array([0.0, 0.0])
        kf.P = 1200.0 * np.eye(2)
        kf.Q = 0.01 * np.eye(2) + (0.001 * seed) * np.array([[0.0, 1.0], [1.0, 0.0]])
        kf.R = 100.0 * np.eye(2)
        kf.F = np.eye(2)
        kf.H = np.eye(2)
    for _ in range(300):
        z = rng.normal([30.0, -20.0], 8.0, 2)
        a.predict()
        a.update(z)
        b.predict()
        b.update(z)
        assert a.x.tobytes() == b.x.tobytes() and a.P.tobytes() == b.P.tobytes()


def test_thesis_kalman_filter_state_shapes():
    f = KalmanFilter()
    assert f.estimate is None
    f.update(np.array([1.0, 2.0]))
    assert f.estimate.shape == (2,) and f.covariance.shape == (2, 2)
