"""Constant-velocity Kalman tracker: tracking, consistency, gating, prediction."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from localization.estimators import base
from localization.estimators.consistency import chi2_band, nees
from localization.estimators.cv_kalman import cv_F, cv_Q
from orbit_synth import observations, orbit_truth


def _run(est, obs):
    for o in obs:
        est.update(o)
    return est


def test_discretisation_composes_exactly():
    F1, F2 = cv_F(0.3), cv_F(0.5)
    np.testing.assert_allclose(F2 @ F1, cv_F(0.8), atol=1e-15)
    Q = F2 @ cv_Q(0.3, 0.7) @ F2.T + cv_Q(0.5, 0.7)  # Q(a + b) = F(b) Q(a) F(b)^T + Q(b)
    np.testing.assert_allclose(Q, cv_Q(0.8, 0.7), atol=1e-14)


@pytest.mark.parametrize("speed", [2.0, 5.0])
def test_tracks_a_constant_velocity_target(speed):
    vel = speed * np.array([np.cos(0.6), np.sin(0.6)])
    tr = orbit_truth(120.0, target0=(20.0, -10.0, 0.0), target_vel=vel)
    obs = observations(tr, np.random.default_rng(7), pixel_sigma=2.0, att_sigma_deg=1.0)
    est = _run(base.make_estimator("cv_kalman", {}), obs)
    t = obs[-1].t_s
    assert np.linalg.norm(est.estimate(t)[:2] - tr.target[-1, :2]) < 2.5
    np.testing.assert_allclose(est.velocity_ne_mps, vel, atol=0.3)
    np.testing.assert_allclose(
        est.estimate(t + 10.0)[:2] - est.estimate(t)[:2], 10.0 * est.velocity_ne_mps, atol=1e-9
    )  # estimate(t) predicts; the state does not change
    np.testing.assert_allclose(est.estimate(t)[:2], est.estimate(t)[:2])
    # the stationary thesis filter lags a moving target
    thesis = _run(base.make_estimator("kalman", {}), obs)
    assert np.linalg.norm(thesis.estimate(t)[:2] - tr.target[-1, :2]) > 10.0 * speed


def test_nees_of_honest_measurements_is_inside_the_chi2_band():
    vel = np.array([2.0, -1.0])
    tr = orbit_truth(60.0, target_vel=vel)
    base_obs = observations(tr)
    pos_err, state_err, P2, P4 = [], [], [], []
    for seed in range(30):
        rng = np.random.default_rng(500 + seed)
        noise = rng.normal(0.0, 10.0, (len(base_obs), 2))  # exactly R = 100 I
        obs = [dataclasses.replace(o, ground_ned_m=np.r_[tr.target[i, :2] + noise[i], 0.0]) for i, o in enumerate(base_obs)]
        est = _run(base.make_estimator("cv_kalman", {"q_mps2": 0.0}), obs)  # the true model: q = 0
        t = obs[-1].t_s
        pos_err.append(est.estimate(t)[:2] - tr.target[-1, :2])
        P2.append(est.covariance(t))
        state_err.append(np.r_[pos_err[-1], est.velocity_ne_mps - vel])
        P4.append(est.state_covariance(t))
    m2 = nees(np.array(pos_err), np.array(P2)).mean()
    m4 = nees(np.array(state_err), np.array(P4)).mean()
    lo2, hi2 = chi2_band(2, 30)
    lo4, hi4 = chi2_band(4, 30)
    assert lo2 < m2 < hi2, (m2, lo2, hi2)
    assert lo4 < m4 < hi4, (m4, lo4, hi4)


def test_a_false_detection_40m_off_is_gated_and_does_not_pull():
    tr = orbit_truth(60.0, target_vel=(2.0, 0.0))
    obs = observations(tr, np.random.default_rng(9), pixel_sigma=2.0, att_sigma_deg=0.5)
    est = _run(base.make_estimator("cv_kalman", {}), obs[:200])
    twin = _run(base.make_estimator("cv_kalman", {}), obs[:200])
    o = obs[200]
    fake = dataclasses.replace(o, ground_ned_m=np.r_[tr.target[200, :2] + [40.0, 0.0], 0.0])
    est.update(fake)
    assert est.n_gated == 1 and twin.n_gated == 0
    _run(est, obs[201:])
    _run(twin, obs[201:])
    t = obs[-1].t_s
    np.testing.assert_allclose(est.estimate(t), twin.estimate(t), rtol=0, atol=1e-9)
    ungated = _run(base.make_estimator("cv_kalman", {"gate_chi2": None}), obs[:200])
    before = ungated.estimate(o.t_s)
    ungated.update(fake)
    assert np.linalg.norm(ungated.estimate(o.t_s) - before) > 1.0  # without the gate it is pulled


def _stationary_with_a_bad_start(seed: int, false_rate: float = 0.0):
    """A stationary target at (30, -20) m seen with honest R = 100 I noise for 120 s at 5 Hz, after
    a 4 s burst of 20 ground points running east at 15 m/s (a false track the filter follows), and
    false detections 50-150 m off with probability ``false_rate`` per frame."""
    rng = np.random.default_rng(seed)
    tr = orbit_truth(121.0)
    base_obs = observations(tr)
    target = np.array([30.0, -20.0])
    pts = target + rng.normal(0.0, 10.0, (len(base_obs), 2))
    pts[:20] = target + np.c_[np.zeros(20), 15.0 * tr.t[:20]]  # the burst: 15 m/s east
    false = rng.random(len(base_obs)) < false_rate
    false[:20] = False
    ang = rng.uniform(0, 2 * np.pi, false.sum())
    pts[false] = target + rng.uniform(50.0, 150.0, false.sum())[:, None] * np.c_[np.cos(ang), np.sin(ang)]
    return [dataclasses.replace(o, ground_ned_m=np.r_[pts[i], 0.0]) for i, o in enumerate(base_obs)], target


def test_a_gate_lock_out_on_a_stationary_target_is_reacquired():
    obs, target = _stationary_with_a_bad_start(3)
    t = obs[-1].t_s
    locked = _run(base.make_estimator("cv_kalman", {"reacquire_after": None}), obs)
    # before the fix: the filter learns ~15 m/s, the gate rejects every true point and the
    # prediction coasts on: nu^T S^-1 nu tends to (dv)^T P_v^-1 dv, which stays above the gate
    assert locked.n == 20 and locked.n_gated == len(obs) - 20
    assert np.linalg.norm(locked.estimate(t)[:2] - target) > 10.0 * t  # > 10 m/s x 120 s away
    fixed = _run(base.make_estimator("cv_kalman", {}), obs)
    assert fixed.n_restarts == 1 and 5 <= fixed.n_gated <= 10  # 5 rejections, a fresh track from them
    # a stationary target, 600 honest points of sigma 10 m with q = 0.2: a few metres
    assert np.linalg.norm(fixed.estimate(t)[:2] - target) < 6.0
    assert np.linalg.norm(fixed.velocity_ne_mps) < 1.0


@pytest.mark.parametrize("seed", range(5))
def test_a_stationary_target_with_false_detections_does_not_diverge(seed):
    obs, target = _stationary_with_a_bad_start(10 + seed, false_rate=0.1)
    est = _run(base.make_estimator("cv_kalman", {}), obs)
    n_false = sum(1 for o in obs[20:] if np.linalg.norm(o.ground_ned_m[:2] - target) > 49.0)
    assert n_false > 40
    t = obs[-1].t_s
    assert np.linalg.norm(est.estimate(t)[:2] - target) < 6.0
    assert np.linalg.norm(est.estimate(t + 30.0)[:2] - target) < 6.0 + 30.0 * 1.0  # no runaway velocity
    assert est.n_gated >= n_false  # every false point gated (plus the burst's rejections)


def test_reacquire_after_is_checked():
    with pytest.raises(ValueError, match="reacquire_after"):
        base.make_estimator("cv_kalman", {"reacquire_after": 0})
