"""Triangulation of lines of sight: exactness, robustness, consistency, gating."""

from __future__ import annotations

import dataclasses

import numpy as np

from localization.estimators import base
from localization.estimators.consistency import chi2_band, nees
from localization.geometry import project
from orbit_synth import K, MOUNT, Tel, observations, orbit_truth

HILL = np.array([10.0, -5.0, -24.0])  # a target 24 m above the datum


def _run(est, obs):
    for o in obs:
        est.update(o)
    return est.estimate(obs[-1].t_s)


def test_exact_rays_give_the_target_exactly_including_its_height():
    tr = orbit_truth(24.0, target0=HILL, wander_m=4.0)
    obs = observations(tr)  # no noise, no bias
    est = base.make_estimator("triangulation", {})
    np.testing.assert_allclose(_run(est, obs), HILL, rtol=0, atol=1e-9)
    assert np.all(est.weights == 1.0)
    # flat-ground geolocation puts each point on the datum, 24 m too low and 24 * 50 / 36 = 33 m
    # beyond the target (the circle of points averages out horizontally over the orbit, not in height)
    flat = _run(base.make_estimator("true_average", {}), obs)
    assert flat[2] == 0.0
    miss = np.linalg.norm(np.array([o.ground_ned_m[:2] for o in obs]) - HILL[:2], axis=1)
    np.testing.assert_allclose(miss, 24.0 * 50.0 / 36.0, rtol=1e-9)  # the UAV is 36 m above the target
    # the estimate is independent of the order the rays come in (closed form)
    est2 = base.make_estimator("triangulation", {})
    rev = [dataclasses.replace(o, t_s=float(i)) for i, o in enumerate(obs[::-1])]
    np.testing.assert_allclose(_run(est2, rev), HILL, rtol=0, atol=1e-9)


def _with_outliers(obs, idx, shift_px):
    out = list(obs)
    for i in idx:
        o = obs[i]
        tel = o.telemetry
        out[i] = base.observation_from(o.t_s, o.pixel_xy + shift_px, tel, K, MOUNT)
    return out


def test_huber_bounds_the_pull_of_gross_outlier_rays():
    tr = orbit_truth(24.0, target0=HILL)
    obs = observations(tr, np.random.default_rng(1), pixel_sigma=1.0)
    bad = _with_outliers(obs, [13, 40, 61, 77, 102], np.array([300.0, -200.0]))  # ~55 m misses
    clean = _run(base.make_estimator("triangulation", {}), obs)
    robust = _run(base.make_estimator("triangulation", {"huber_m": 3.0}), bad)
    plain = _run(base.make_estimator("triangulation", {"huber_m": None}), bad)
    assert np.linalg.norm(robust - clean) < 0.3
    assert np.linalg.norm(plain - clean) > 1.0  # what the outliers do without Huber


def test_covariance_is_consistent_over_seeds():
    tr = orbit_truth(24.0, target0=HILL, wander_m=3.0)
    errs, covs = [], []
    for seed in range(30):
        obs = observations(tr, np.random.default_rng(100 + seed), pixel_sigma=2.0, pos_sigma_m=0.3)
        est = base.make_estimator("triangulation", {})
        errs.append(_run(est, obs) - HILL)
        covs.append(est.covariance(obs[-1].t_s))
    m = nees(np.array(errs), np.array(covs)).mean()
    lo, hi = chi2_band(3, 30)
    assert lo < m < hi, (m, lo, hi)


def test_gate_rejects_a_false_detection_40m_off():
    tr = orbit_truth(24.0, target0=HILL)
    obs = observations(tr, np.random.default_rng(2), pixel_sigma=1.0)
    est = base.make_estimator("triangulation", {"gate_chi2": 13.8})
    _run(est, obs[:60])
    before = est.estimate(0.0)
    o = obs[60]
    tel = Tel(o.t_s, tr.uav[60], tr.att[60], tr.gimbal[60], float(tr.att[60, 2]))
    fake_px = project(HILL + np.array([40.0, 0.0, 0.0]), tel.pos_ned_m, tel.att_rad, tel.gimbal_rad, K, MOUNT)
    est.update(base.observation_from(o.t_s, fake_px.pixel_xy[0], tel, K, MOUNT))
    assert est.n_gated == 1
    np.testing.assert_array_equal(est.estimate(0.0), before)
    _run(est, obs[61:])
    assert est.n_gated == 1  # and honest rays pass
    assert np.linalg.norm(est.estimate(0.0) - HILL) < 0.5


def test_window_keeps_only_recent_rays():
    tr = orbit_truth(48.0, target0=HILL)
    obs = observations(tr, np.random.default_rng(4), pixel_sigma=1.0)
    est = base.make_estimator("triangulation", {"window_s": 24.0})
    _run(est, obs)
    n = est.n_rays
    assert n in (120, 121)  # 24 s at 5 Hz (the boundary ray is a float comparison)
    ref = _run(base.make_estimator("triangulation", {}), obs[-n:])
    np.testing.assert_allclose(est.estimate(0.0), ref, atol=1e-6)
