"""Filters of thesis 3.5 against closed forms and a literal transcription of the pseudo-code."""

from __future__ import annotations

import numpy as np
import pytest

from localization.estimators.filters import (
    FILTERS,
    KalmanFilter,
    MovingAverage,
    PointFilter,
    RecursiveLeastSquares,
    TrueAverage,
    make_filter,
)


@pytest.fixture
def samples() -> np.ndarray:
    rng = np.random.default_rng(42)
    return np.array([5.2, 50.5]) + rng.normal(0.0, 10.0, size=(200, 2))


def test_every_registered_filter_follows_the_protocol():
    assert set(FILTERS) == {"true_average", "moving_average", "rls", "kalman"}
    for name in FILTERS:
        f = make_filter(name, window=3) if name == "moving_average" else make_filter(name)
        assert isinstance(f, PointFilter)
        assert f.name == name
        assert f.estimate is None and f.covariance is None
        out = f.update(np.array([1.0, 2.0]), t_s=0.0)
        assert out.shape == (2,)
        assert f.update(None, t_s=0.1) is not None
        f.reset()
        assert f.estimate is None


def test_make_filter_rejects_unknown_names_and_parameters():
    with pytest.raises(ValueError, match="kalman"):
        make_filter("kalmann")
    with pytest.raises(ValueError, match="p0"):
        make_filter("kalman", P0=3.0)
    assert make_filter("kalman", r=4.0).R[1, 1] == 4.0


def test_true_average_is_the_mean_and_its_covariance_the_standard_error(samples):
    f = TrueAverage()
    for k, z in enumerate(samples, start=1):
        est = f.update(z)
        np.testing.assert_allclose(est, samples[:k].mean(axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(f.covariance, np.cov(samples, rowvar=False) / len(samples), rtol=1e-10)


def test_missed_measurements_change_nothing(samples):
    for f in (TrueAverage(), MovingAverage(window=5), RecursiveLeastSquares(), KalmanFilter()):
        for z in samples[:10]:
            f.update(z)
        before, cov = f.estimate, f.covariance
        np.testing.assert_array_equal(f.update(None), before)
        np.testing.assert_array_equal(f.covariance, cov)


def test_bad_points_are_rejected():
    f = TrueAverage()
    with pytest.raises(ValueError, match="shape"):
        f.update(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        f.update(np.array([np.nan, 1.0]))


def test_moving_average_over_the_last_n(samples):
    f = MovingAverage(window=7)
    for k, z in enumerate(samples, start=1):
        est = f.update(z)
        np.testing.assert_allclose(est, samples[max(0, k - 7) : k].mean(axis=0), atol=1e-12)
    assert f.n == 7
    np.testing.assert_allclose(f.covariance, np.cov(samples[-7:], rowvar=False) / 7, rtol=1e-10)


def test_moving_average_over_the_last_orbit(samples):
    # 4 Hz images (exact binary times), 12 s orbit: the window holds the 48 samples with t_now - 12 < t <= t_now.
    period_s, rate_hz = 12.0, 4.0
    t = np.arange(len(samples)) / rate_hz
    f = MovingAverage.over_orbit(period_s)
    for k in range(len(samples)):
        est = f.update(samples[k], t_s=t[k])
        keep = (t[: k + 1] > t[k] - period_s) & (t[: k + 1] <= t[k])
        np.testing.assert_allclose(est, samples[: k + 1][keep].mean(axis=0), atol=1e-12)
    assert f.n == 48
    with pytest.raises(ValueError, match="decrease"):
        f.update(samples[0], t_s=0.0)
    with pytest.raises(ValueError, match="t_s"):
        MovingAverage(window_s=1.0).update(samples[0])


def test_moving_average_needs_one_window():
    with pytest.raises(ValueError):
        MovingAverage()
    with pytest.raises(ValueError):
        MovingAverage(window=3, window_s=2.0)
    with pytest.raises(ValueError):
        MovingAverage(window=0)


def test_rls_equals_the_true_average(samples):
    rls, avg = RecursiveLeastSquares(), TrueAverage()
    for k, z in enumerate(samples, start=1):
        np.testing.assert_allclose(rls.update(z), avg.update(z), rtol=0, atol=1e-9)
        # P_N = (A_N^T A_N)^-1 = 1/N for the all-ones regressor.
        assert rls.axes[0].P_N[0, 0] == pytest.approx(1.0 / k, rel=1e-12)
    assert rls.axes[1].A_N.shape == (len(samples), 1)
    np.testing.assert_array_equal(rls.axes[1].b_N, samples[:, 1])
    np.testing.assert_allclose(np.diag(rls.covariance), np.diag(avg.covariance), rtol=1e-9)


def _thesis_kalman(Ys, x0, P0, Q, R):
    """Literal transcription of the thesis's Kalman pseudo-code, returns every x and P."""
    x_old, P_old = np.array(x0, float), np.array(P0, float)  # (3.30), (3.31); Q (3.32), R (3.33)
    I = np.eye(2)
    xs, Ps = [], []
    for Y in Ys:  # (3.34) Y = [x_cc + lambda (xbar - x_cc), y_cc + lambda (ybar - y_cc)]
        P = P_old + Q  # (3.35)
        K = P @ np.linalg.inv(P + R)  # (3.36)
        x = x_old + K @ (Y - x_old)  # (3.37)
        P = (I - K) @ P  # (3.38)
        x_old = x  # (3.39)
        P_old = P  # (3.40)
        xs.append(x)
        Ps.append(P)
    return xs, Ps


@pytest.mark.parametrize(
    "params",
    [
        {},  # the thesis's values
        {"x0": (3.0, -4.0), "p0": (50.0, 80.0), "q": 0.5, "r": [[30.0, 5.0], [5.0, 20.0]]},
    ],
)
def test_kalman_equals_the_thesis_pseudocode_step_by_step(samples, params):
    kf = KalmanFilter(**params)
    xs, Ps = _thesis_kalman(samples, kf.x0, kf.P0, kf.Q, kf.R)
    for z, x_ref, P_ref in zip(samples, xs, Ps):
        np.testing.assert_allclose(kf.update(z), x_ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(kf.covariance, P_ref, rtol=1e-9, atol=1e-12)


def test_kalman_defaults_are_the_thesis_values():
    kf = KalmanFilter()
    np.testing.assert_array_equal(kf.x0, [0.0, 0.0])
    np.testing.assert_array_equal(kf.P0, 1200.0 * np.eye(2))
    np.testing.assert_array_equal(kf.Q, 0.01 * np.eye(2))
    np.testing.assert_array_equal(kf.R, 100.0 * np.eye(2))
    # First step in closed form: K = 1200.01 / 1300.01 on each axis, prior x0 = 0.
    z = np.array([10.0, -20.0])
    np.testing.assert_allclose(kf.update(z), z * 1200.01 / 1300.01, rtol=1e-12)
    np.testing.assert_allclose(np.diag(kf.covariance), 1200.01 * 100.0 / 1300.01, rtol=1e-12)


def test_kalman_with_q_zero_converges_to_the_mean(samples):
    # With Q = 0 and a diffuse prior the Kalman filter is the (Bayesian) mean: x_N -> mean as P0 -> inf.
    kf = KalmanFilter(p0=1e12, q=0.0, r=100.0)
    for z in samples:
        kf.update(z)
    np.testing.assert_allclose(kf.estimate, samples.mean(axis=0), atol=1e-6)
    np.testing.assert_allclose(np.diag(kf.covariance), 100.0 / len(samples), rtol=1e-6)


def test_rls_in_floats_is_the_literal_pseudocode_to_rounding():
    """The filter's float recursion (_RlsAxisFloats) against the thesis's pseudo-code kept literal
    (_RlsAxis, numpy's 1x1 matrices): P_N to the bit, X_N to 1e-12 relative, over 1,500 samples."""
    from localization.estimators.filters import _RlsAxis, _RlsAxisFloats

    rng = np.random.default_rng(3)
    literal, floats = _RlsAxis(), _RlsAxisFloats()
    for b in rng.normal(300.0, 50.0, 1500).tolist():
        x_lit, x_flt = literal.update(b), floats.update(b)
        assert floats.P == float(literal.P_N[0, 0])
        assert x_flt == pytest.approx(x_lit, rel=1e-12)
    np.testing.assert_array_equal(floats.b_N, literal.b_N)
    np.testing.assert_array_equal(floats.A_N, literal.A_N)


def test_the_true_averages_floats_are_numpys_running_sums_to_the_bit(samples):
    """TrueAverage in floats gives the doubles of its running sums on (2,) arrays (Welford)."""
    avg = TrueAverage()
    mean, m2 = np.zeros(2), np.zeros((2, 2))
    for n, z in enumerate(samples, start=1):
        delta = z - mean
        mean = mean + delta / n
        m2 = m2 + np.outer(delta, z - mean)
        assert avg.update(z).tobytes() == mean.tobytes()
    assert avg.covariance.tobytes() == (m2 / (len(samples) - 1) / len(samples)).tobytes()
