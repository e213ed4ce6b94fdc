"""IMM tracker (near-constant velocity + manoeuvre): the Markov chain, consistency, mode switching
in a turn, gating, a stationary target with false detections."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.linalg import expm

from localization.estimators import base
from localization.estimators.consistency import chi2_band, nees
from localization.estimators.imm import mode_transition
from orbit_synth import observations, orbit_truth
from test_cv_kalman import _stationary_with_a_bad_start


def _run(est, obs):
    for o in obs:
        est.update(o)
    return est


def _honest(truth_ne: np.ndarray, t: np.ndarray, rng) -> list:
    """Observations at times t whose ground points are truth_ne (N, 2) + N(0, 100 I) (exactly R)."""
    tr = orbit_truth(len(t) / 5.0)
    obs = observations(tr)
    z = truth_ne + rng.normal(0.0, 10.0, truth_ne.shape)
    return [dataclasses.replace(o, t_s=float(t[i]), ground_ned_m=np.r_[z[i], 0.0]) for i, o in enumerate(obs)]


def test_mode_transition_is_a_markov_chain_that_composes():
    soj = (60.0, 10.0)
    M = mode_transition(0.3, soj)
    np.testing.assert_allclose(M.sum(axis=1), 1.0)
    np.testing.assert_allclose(mode_transition(0.3, soj) @ mode_transition(0.5, soj), mode_transition(0.8, soj), atol=1e-15)
    np.testing.assert_allclose(mode_transition(0.0, soj), np.eye(2))
    pi = np.array([1 / 10.0, 1 / 60.0]) / (1 / 10.0 + 1 / 60.0)  # stationary: (l1, l0) / (l0 + l1)
    np.testing.assert_allclose(pi @ M, pi, atol=1e-15)
    np.testing.assert_allclose(mode_transition(1e4, soj), np.vstack([pi, pi]), atol=1e-12)
    generator = np.array([[-1 / 60.0, 1 / 60.0], [1 / 10.0, -1 / 10.0]])
    np.testing.assert_allclose(M, expm(0.3 * generator), atol=1e-14)  # the chain's exact M = expm(A dt)


def test_nees_of_a_constant_velocity_target_is_inside_the_chi2_band():
    vel = np.array([2.0, -1.0])
    t = np.arange(150) / 5.0  # 30 s at 5 Hz
    pos_err, state_err, P2, P4 = [], [], [], []
    for seed in range(20):
        obs = _honest(np.outer(t, vel) + [20.0, -10.0], t, np.random.default_rng(700 + seed))
        est = _run(base.make_estimator("imm", {"q_cv_mps2": 0.0}), obs)  # the CV model is the truth
        te = obs[-1].t_s
        pos_err.append(est.estimate(te)[:2] - (vel * te + [20.0, -10.0]))
        state_err.append(np.r_[pos_err[-1], est.velocity_ne_mps - vel])
        P2.append(est.covariance(te))
        P4.append(est.state_covariance(te))
        assert est.mode_probabilities[0] > 0.8  # on a straight line the CV model dominates
    m2 = nees(np.array(pos_err), np.array(P2)).mean()
    lo, hi = chi2_band(2, 20)
    assert lo < m2 < hi, (m2, lo, hi)
    # the manoeuvre model's share of Q makes the velocity covariance conservative, never overconfident
    m4 = nees(np.array(state_err), np.array(P4)).mean()
    assert m4 < chi2_band(4, 20)[1], m4


def test_without_manoeuvres_it_is_the_cv_kalman_filter_and_its_nees_is_in_the_band():
    vel = np.array([2.0, -1.0])
    t = np.arange(150) / 5.0  # 30 s at 5 Hz
    state_err, P4 = [], []
    for seed in range(20):
        obs = _honest(np.outer(t, vel), t, np.random.default_rng(800 + seed))
        # sojourn in the CV mode ~ forever: the manoeuvre model's weight stays ~1e-10
        est = _run(base.make_estimator("imm", {"q_cv_mps2": 0.0, "sojourn_cv_s": 1e10}), obs)
        cv = _run(base.make_estimator("cv_kalman", {"q_mps2": 0.0}), obs)
        te = obs[-1].t_s
        np.testing.assert_allclose(est.estimate(te), cv.estimate(te), atol=1e-6)  # a second implementation
        np.testing.assert_allclose(est.state_covariance(te), cv.state_covariance(te), rtol=1e-5, atol=1e-6)
        state_err.append(np.r_[est.estimate(te)[:2] - vel * te, est.velocity_ne_mps - vel])
        P4.append(est.state_covariance(te))
    m4 = nees(np.array(state_err), np.array(P4)).mean()
    lo, hi = chi2_band(4, 20)
    assert lo < m4 < hi, (m4, lo, hi)


def _turn_path(t: np.ndarray) -> np.ndarray:
    """(N, 2): 5 m/s north until 60 s, a quarter circle of radius 25 m to the east (7.85 s), then east."""
    R, t1 = 25.0, 60.0
    tt = np.pi / 2 * R / 5.0
    a = np.clip((t - t1) * 5.0 / R, 0.0, np.pi / 2)
    n = 5.0 * np.minimum(t, t1) + R * np.sin(a)
    e = R * (1.0 - np.cos(a)) + 5.0 * np.maximum(t - t1 - tt, 0.0)
    return np.c_[n, e]


@pytest.mark.parametrize("seed", range(3))
def test_mode_probability_moves_to_the_manoeuvre_model_in_a_turn_and_back(seed):
    t = np.arange(700) / 5.0  # 140 s
    truth = _turn_path(t)
    obs = _honest(truth, t, np.random.default_rng(seed))
    est = base.make_estimator("imm", {})
    cv = base.make_estimator("cv_kalman", {"q_mps2": 0.005})
    mu, err, cv_err = [], [], []
    for i, o in enumerate(obs):
        est.update(o)
        cv.update(o)
        mu.append(est.mode_probabilities[1])
        err.append(np.linalg.norm(est.estimate(o.t_s)[:2] - truth[i]))
        cv_err.append(np.linalg.norm(cv.estimate(o.t_s)[:2] - truth[i]))
    mu, err, cv_err = map(np.array, (mu, err, cv_err))
    straight_before, turn, straight_after = (t > 30) & (t < 60), (t > 62) & (t < 75), t > 100
    assert mu[straight_before].mean() < 0.15
    assert mu[turn].max() > 0.6  # the manoeuvre model takes over in the turn
    assert mu[straight_after].mean() < 0.15  # and hands back on the straight
    assert err[turn].max() < 0.6 * cv_err[turn].max()  # it follows the turn better than a small-q CV filter
    assert np.median(err[straight_after]) < 4.0


def test_a_false_detection_is_gated_and_does_not_pull():
    t = np.arange(300) / 5.0
    truth = np.outer(t, [2.0, 0.0])
    obs = _honest(truth, t, np.random.default_rng(9))
    est, twin = _run(base.make_estimator("imm", {}), obs[:200]), _run(base.make_estimator("imm", {}), obs[:200])
    fake = dataclasses.replace(obs[200], ground_ned_m=np.r_[truth[200] + [60.0, 0.0], 0.0])
    est.update(fake)
    assert est.n_gated == twin.n_gated + 1
    _run(est, obs[201:])
    _run(twin, obs[201:])
    np.testing.assert_allclose(est.estimate(t[-1]), twin.estimate(t[-1]), rtol=0, atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_a_stationary_target_with_false_detections_does_not_diverge(seed):
    obs, target = _stationary_with_a_bad_start(10 + seed, false_rate=0.1)
    est = _run(base.make_estimator("imm", {}), obs)
    t = obs[-1].t_s
    assert np.linalg.norm(est.estimate(t)[:2] - target) < 6.0
    assert np.linalg.norm(est.velocity_ne_mps) < 1.0  # no runaway velocity
    assert est.n_gated >= sum(1 for o in obs[20:] if np.linalg.norm(o.ground_ned_m[:2] - target) > 49.0)
