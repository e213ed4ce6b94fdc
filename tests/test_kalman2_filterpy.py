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


def _kalman2_like(f: KalmanFilter) -> _Kalman2:
    kf = _Kalman2(dim_x=2, dim_z=2)
    kf.x, kf.P, kf.Q, kf.R = f.x0.copy(), f.P0.copy(), f.Q.copy(), f.R.copy()
    kf.F, kf.H = np.eye(2), np.eye(2)
    return kf


@pytest.mark.parametrize("seed", range(6))
def test_the_float_kalman_filter_gives_filterpys_values_to_rounding(seed):
    """KalmanFilter runs the 2x2 algebra in floats; filterpy's numpy form (_Kalman2) is its oracle:
    estimate, covariance and gain agree to 1e-12 relative over 1,500 updates with full Q and R."""
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(2, 2)), rng.normal(size=(2, 2))
    f = KalmanFilter(x0=(1.0, -2.0), p0=(1200.0, 900.0), q=a @ a.T * rng.uniform(0.0, 1.0), r=b @ b.T * 50.0 + np.eye(2))
    ref = _kalman2_like(f)
    for _ in range(1500):
        z = rng.normal([30.0, -20.0], 8.0, 2)
        f.update(z)
        ref.predict()
        ref.update(z)
        np.testing.assert_allclose(f.estimate, ref.x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(f.covariance, ref.P, rtol=1e-12, atol=1e-12 * np.abs(ref.P).max())
        np.testing.assert_allclose(f.gain, ref.K, rtol=1e-12, atol=1e-12)
    assert not np.array_equal(f.covariance, 1200.0 * np.eye(2))  # it moved


def test_the_float_kalman_gate_is_the_chi_square_of_numpys_solve():
    """The gate nu^T S^-1 nu > gate_chi2 in floats takes the same decisions as numpy's solve, on
    measurements spread across the gate (a third of them beyond it), and gated ones change nothing."""
    rng = np.random.default_rng(7)
    f = KalmanFilter(q=[[0.5, 0.2], [0.2, 0.3]], r=[[30.0, 5.0], [5.0, 20.0]], gate_chi2=9.21)
    ref = _kalman2_like(f)
    f.update(np.array([1.0, 2.0]))  # the first is never gated
    ref.predict()
    ref.update(np.array([1.0, 2.0]))
    gated = 0
    for _ in range(600):
        z = ref.x + rng.normal(0.0, 9.0, 2)
        nu = z - ref.x
        beyond = float(nu @ np.linalg.solve(ref.P + ref.Q + ref.R, nu)) > 9.21
        before = f.estimate
        f.update(z)
        if beyond:
            gated += 1
            np.testing.assert_array_equal(f.estimate, before)
            assert f.gain is None
        else:
            ref.predict()
            ref.update(z)
        assert f.n_gated == gated
        np.testing.assert_allclose(f.estimate, ref.x, rtol=1e-12, atol=1e-12)
    assert 100 < gated < 500
