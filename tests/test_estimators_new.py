"""The three new estimators against the estimator contract; consistency helpers; thesis-KF gating."""

from __future__ import annotations


import numpy as np
import pytest
from scipy.stats import chi2

from localization.estimators import base
from localization.estimators.consistency import chi2_band, mahalanobis2, nees
from localization.estimators.filters import KalmanFilter
from orbit_synth import K, MOUNT, observations, orbit_truth

NEW_KINDS = ("triangulation", "bias_ls", "cv_kalman", "imm")


@pytest.fixture(scope="module")
def orbit_obs():
    tr = orbit_truth(30.0, direction=+1, wander_m=3.0)
    return observations(tr, np.random.default_rng(0), pixel_sigma=1.0)


def _no_detection(obs):
    return base.observation_from(obs.t_s + 0.1, None, obs.telemetry, K, MOUNT)


@pytest.mark.parametrize("kind", NEW_KINDS)
def test_contract(kind, orbit_obs):
    assert kind in base.builtin_kinds()
    est = base.make_estimator(kind, {})
    assert isinstance(est, base.Estimator)
    assert est.estimate(0.0) is None and est.covariance(0.0) is None
    est.update(_no_detection(orbit_obs[0]))
    assert est.estimate(0.0) is None
    for o in orbit_obs:
        est.update(o)
    t = orbit_obs[-1].t_s
    e = est.estimate(t)
    assert e.shape == (3,) and np.linalg.norm(e[:2]) < 3.0  # the target is at the origin
    cov = est.covariance(t)
    assert cov.shape in ((2, 2), (3, 3)) and np.all(np.linalg.eigvalsh(cov) > 0)
    est.update(_no_detection(orbit_obs[-1]))  # a frame without detection changes nothing
    np.testing.assert_array_equal(est.estimate(t), e)
    np.testing.assert_array_equal(est.covariance(t), cov)
    est.reset()
    assert est.estimate(t) is None and est.covariance(t) is None


@pytest.mark.parametrize(
    "kind, params",
    [
        ("triangulation", {"huber_m": -1.0}),
        ("cv_kalman", {"r_m2": 0.0}),
        ("imm", {"q_cv_mps2": 2.0}),
        ("bias_ls", {"prior_sigma_deg": [1.0, 2.0]}),
        ("triangulation", {"bogus": 1}),
    ],
)
def test_bad_params_raise_valueerror_saying_what(kind, params):
    with pytest.raises(ValueError, match=list(params)[0]):
        base.make_estimator(kind, params)


def test_mahalanobis_and_nees_match_closed_forms():
    S = np.array([[4.0, 0.0], [0.0, 9.0]])
    assert mahalanobis2(np.array([2.0, 3.0]), S) == pytest.approx(2.0)  # 4/4 + 9/9
    e = np.array([[1.0, 0.0], [0.0, 3.0]])
    np.testing.assert_allclose(nees(e, np.stack([S, S])), [0.25, 1.0])
    with pytest.raises(ValueError, match="covariances"):
        nees(e, S)


def test_chi2_band_is_the_scaled_chi2_interval_and_covers_simulated_means():
    lo, hi = chi2_band(2, 30)
    assert (lo, hi) == pytest.approx((chi2.ppf(0.025, 60) / 30, chi2.ppf(0.975, 60) / 30))
    assert lo < 2.0 < hi
    rng = np.random.default_rng(5)
    means = (rng.normal(size=(4000, 30, 2)) ** 2).sum(-1).mean(-1)  # mean NEES of 30 honest 2-dof runs
    inside = np.mean((means > lo) & (means < hi))
    assert 0.93 < inside < 0.97


def test_thesis_kalman_default_is_unchanged_and_gate_skips_a_40m_outlier():
    rng = np.random.default_rng(3)
    z = rng.normal(0.0, 5.0, (60, 2))  # inside R = 100 m^2: nu^T S^-1 nu ~ chi2(2) / 4
    plain, gated0 = KalmanFilter(), KalmanFilter(gate_chi2=None)
    for zi in z:
        a, b = plain.update(zi), gated0.update(zi)
        np.testing.assert_array_equal(a, b)
    gated = KalmanFilter(gate_chi2=13.8)
    for zi in z:
        gated.update(zi)
    assert gated.n_gated == 0  # P(chi2(2) > 4 * 13.8) ~ 1e-12 per sample
    np.testing.assert_array_equal(gated.estimate, plain.estimate)
    before, P = gated.estimate, gated.covariance
    out = gated.update(before + np.array([40.0, 0.0]))  # 40^2 / (P + Q + R ~ 102) = 15.7 > 13.8
    assert gated.n_gated == 1
    np.testing.assert_array_equal(out, before)
    np.testing.assert_array_equal(gated.covariance, P)
    plain.update(before + np.array([40.0, 0.0]))
    assert np.linalg.norm(plain.estimate - before) > 0.5  # without the gate it is pulled
