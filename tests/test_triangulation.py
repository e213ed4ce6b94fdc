"""Triangulation of lines of sight: exactness, robustness, consistency, gating."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from localization.estimators import base
from localization.estimators.consistency import chi2_band, nees
from localization.geometry import MountGeometry, project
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


# --- heading model: the crab angle of a GPS course as heading --------------------------------

ORBIT_S = 2 * np.pi * 50.0 / 13.0  # one orbit of orbit_truth (50 m at 13 m/s)
CRAB = np.deg2rad([1.0, 8.0, -3.0])  # c_0, a_1, b_1 of h(course) = c_0 + a_1 cos(course) + b_1 sin(course)


def _crabbed(tr, coeffs=CRAB, mount=MOUNT, rng=None, pixel_sigma=0.0):
    """Observations whose reported heading is the course chi, wrong by h(chi) = c_0 + a cos chi + b sin
    chi (reported = true + h, solved for chi by fixed point); pixels of the true pose with ``mount``."""
    c0, a, b = coeffs
    psi = tr.att[:, 2]
    chi = psi.copy()
    for _ in range(60):  # contraction: |dh/dchi| <= |(a, b)| < 1
        chi = psi + c0 + a * np.cos(chi) + b * np.sin(chi)
    att = tr.att.copy()
    att[:, 2] = chi
    pix = project(tr.target, tr.uav, tr.att, tr.gimbal, K, mount).pixel_xy
    if rng is not None:
        pix = pix + rng.normal(0.0, pixel_sigma, pix.shape)
    return [
        base.observation_from(float(tr.t[i]), pix[i], Tel(float(tr.t[i]), tr.uav[i], att[i], tr.gimbal[i], float(chi[i])), K, mount)
        for i in range(tr.t.shape[0])
    ]


def test_a_course_dependent_heading_error_moves_plain_triangulation_by_the_cone_factor():
    # cw orbit, bearing beta of the UAV, heading beta + 90 deg: h = c_0 - a sin(beta) + b cos(beta) rotates
    # each ray about the vertical, shifting it by R h (sin beta, -cos beta) at the target; the mean shift
    # is R (-a/2, -b/2) and the cone of rays (depression delta) amplifies it by 1 / (1 - cos^2(delta) / 2)
    tr = orbit_truth(5 * ORBIT_S, target0=HILL)
    est = base.make_estimator("triangulation", {"huber_m": None})
    err = _run(est, _crabbed(tr)) - HILL
    delta = np.arctan2(60.0 - 24.0, 50.0)
    expected = 50.0 * np.array([-CRAB[1], -CRAB[2]]) / 2 / (1 - np.cos(delta) ** 2 / 2)
    np.testing.assert_allclose(err[:2], expected, rtol=0.05)  # first order in h (8 deg)
    assert np.linalg.norm(err[:2]) > 5.0


@pytest.mark.parametrize("k", [1, 2])
def test_heading_harmonics_recover_the_target_and_the_crab_exactly(k):
    tr = orbit_truth(3 * ORBIT_S, target0=HILL, wander_m=4.0)
    est = base.make_estimator("triangulation", {"heading_harmonics": k})
    np.testing.assert_allclose(_run(est, _crabbed(tr)), HILL, rtol=0, atol=1e-6)
    np.testing.assert_allclose(est.heading_coeffs_rad[:3], CRAB, rtol=0, atol=1e-9)
    np.testing.assert_allclose(est.heading_coeffs_rad[3:], 0.0, atol=1e-9)  # no second harmonic in the data


def test_heading_model_rotates_the_lever_arm_too():
    mount = MountGeometry(gimbal_offset_b_m=(0.4, 0.1, 0.3), camera_offset_g_m=(0.05, 0.0, 0.1))
    tr = orbit_truth(2 * ORBIT_S, target0=HILL)
    obs = _crabbed(tr, mount=mount)
    assert np.linalg.norm(obs[0].ray_origin_ned_m - obs[0].telemetry.pos_ned_m) > 0.3
    est = base.make_estimator("triangulation", {"heading_harmonics": 1})
    np.testing.assert_allclose(_run(est, obs), HILL, rtol=0, atol=1e-6)


def test_heading_model_waits_for_the_course_to_go_round():
    tr = orbit_truth(0.6 * ORBIT_S, target0=HILL)  # 216 deg of course: a target offset and the crab alike
    obs = _crabbed(tr)
    plain = base.make_estimator("triangulation", {})
    model = base.make_estimator("triangulation", {"heading_harmonics": 1})
    for o in obs:
        plain.update(o)
        model.update(o)
        if plain.estimate(0.0) is not None:
            np.testing.assert_array_equal(model.estimate(0.0), plain.estimate(0.0))
    assert not model.heading_coeffs_rad.any()


def test_heading_model_covariance_is_consistent_over_seeds():
    tr = orbit_truth(2 * ORBIT_S, target0=HILL, wander_m=3.0)
    errs, covs = [], []
    for seed in range(30):
        obs = _crabbed(tr, rng=np.random.default_rng(200 + seed), pixel_sigma=2.0)
        est = base.make_estimator("triangulation", {"heading_harmonics": 1})
        errs.append(_run(est, obs) - HILL)
        covs.append(est.covariance(obs[-1].t_s))
    m = nees(np.array(errs), np.array(covs)).mean()
    lo, hi = chi2_band(3, 30)
    assert lo < m < hi, (m, lo, hi)


@pytest.mark.parametrize("k", [-1, 1.5, 4])
def test_bad_heading_harmonics_say_what_is_allowed(k):
    with pytest.raises(ValueError, match="heading_harmonics must be a whole number from 0"):
        base.make_estimator("triangulation", {"heading_harmonics": k})


def test_heading_model_is_not_fitted_on_two_opposite_straight_legs():
    # north then south: the mean of exp(i chi) is 0 (the coverage check passes), but two courses give h
    # only two values for three coefficients (the sin column is zero): the normal matrix is singular and
    # the estimate stays plain triangulation's, with no coefficients
    t = np.arange(200) / 5.0
    leg = np.where(t < 20.0, 1.0, -1.0)
    north = np.where(t < 20.0, -60.0 + 13.0 * t, 200.0 - 13.0 * (t - 20.0))
    uav = np.c_[north, np.where(t < 20.0, -40.0, 40.0), np.full_like(t, -60.0)]
    att = np.c_[np.zeros_like(t), np.zeros_like(t), np.where(leg > 0, 0.0, np.pi)]
    tr = orbit_synth_truth(t, uav, att)
    obs = _crabbed(tr)
    plain = _run(base.make_estimator("triangulation", {}), obs)
    model = base.make_estimator("triangulation", {"heading_harmonics": 1})
    np.testing.assert_array_equal(_run(model, obs), plain)
    assert not model.heading_coeffs_rad.any()


def orbit_synth_truth(t, uav, att):
    """A Truth for given UAV positions and attitudes, the gimbal on the target HILL."""
    from localization.geometry import look_at_gimbal

    from orbit_synth import Truth

    tgt = np.tile(HILL, (t.shape[0], 1))
    gim = look_at_gimbal(tgt, uav, att, MOUNT)
    return Truth(t, uav, att, gim, tgt, project(tgt, uav, att, gim, K, MOUNT).pixel_xy)
