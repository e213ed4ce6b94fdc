"""bias_ls: observability of the biases over one orbit and cw + ccw; recovery of injected biases."""

from __future__ import annotations

import numpy as np
import pytest

from localization.estimators import base
from localization.estimators.bias_ls import observability, stack_observations
from orbit_synth import K, MOUNT, concat, observations, orbit_truth

BIAS = dict(roll=3.0, el=1.0, alt=5.0)
NAMES = ("north", "east", "roll", "pitch", "heading", "az", "el", "alt")


def _plan(dirs, wander_m):
    return concat(*[orbit_truth(120.0, direction=d, t0=120.0 * i, wander_m=wander_m) for i, d in enumerate(dirs)])


def _obs(tr):
    return stack_observations(observations(tr))


@pytest.mark.parametrize("dirs, wander, rank", [((1,), 0.0, 4), ((1, -1), 0.0, 6), ((1,), 10.0, 5), ((1, -1), 10.0, 7)])
def test_jacobian_rank(dirs, wander, rank):
    ob = observability(_obs(_plan(dirs, wander)), np.zeros(8), K, MOUNT)
    assert ob.names == NAMES
    assert ob.rank == rank
    s = ob.singular_values
    assert s[rank - 1] > 1.0 and (rank == 8 or s[rank] < 1e-3)  # a clear gap (px per deg or m)
    null = ob.null_space
    assert np.all(np.abs(null[:, :2]) < 1e-3)  # the target position is never in the null space


def test_both_directions_separate_roll_from_elevation_but_not_heading_from_azimuth():
    one = observability(_obs(_plan((1,), 0.0)), np.zeros(8), K, MOUNT)
    two = observability(_obs(_plan((1, -1), 0.0)), np.zeros(8), K, MOUNT)
    i = {n: k for k, n in enumerate(NAMES)}
    assert one.sigma[i["roll"]] > 3.0 and two.sigma[i["roll"]] < 0.2  # prior 5 deg -> 0.1 deg
    assert two.sigma[i["pitch"]] < 0.3
    # what stays unobservable with one geometry flown both ways: heading ~ az, el ~ alt
    null = two.null_space
    assert null.shape == (2, 8)
    hz = np.abs(null[:, [i["heading"], i["az"]]]).sum(1)
    ea = np.abs(null[:, [i["el"], i["alt"]]]).sum(1)
    assert sorted(np.round(np.maximum(hz, ea), 0)) == [1.0, 1.0]
    assert np.all(np.minimum(hz, ea) < 0.05)  # each null direction is one of those two pairs
    # with the target wandering over the image (tracking error) el and alt separate too
    wand = observability(_obs(_plan((1, -1), 10.0)), np.zeros(8), K, MOUNT)
    assert wand.sigma[i["el"]] < 0.1 and wand.sigma[i["alt"]] < 0.2
    assert wand.sigma[i["heading"]] > 3.0  # still the prior


def _fit(tr, rng, **params):
    obs = observations(tr, rng, bias=BIAS, pixel_sigma=1.0 if rng is not None else 0.0)
    est = base.make_estimator("bias_ls", {"sigma_px": 1.0, "refit_period_s": 1e9, **params})
    for o in obs:
        est.update(o)  # fits once after min_frames frames
    assert est.n_fits == 1
    est.refit()  # over every frame, warm-started
    return est


@pytest.mark.parametrize("seed", [1, 2])
def test_cw_then_ccw_recovers_roll_elevation_and_altitude_biases(seed):
    est = _fit(_plan((1, -1), 10.0), np.random.default_rng(seed))
    b = est.biases
    assert b["roll_deg"] == pytest.approx(3.0, rel=0.2)
    assert b["el_deg"] == pytest.approx(1.0, rel=0.2)
    assert b["alt_m"] == pytest.approx(5.0, rel=0.2)
    assert abs(b["pitch_deg"]) < 0.1
    assert np.linalg.norm(est.estimate(0.0)[:2]) < 0.05
    assert 0.8 < est.fit.reduced_chi2 < 1.2


def test_one_direction_recovers_the_target_but_not_the_biases():
    est = _fit(_plan((1,), 10.0), np.random.default_rng(1))
    assert np.linalg.norm(est.estimate(0.0)[:2]) < 0.05  # constant biases average out over the orbit
    b, s = est.biases, est.bias_sigmas
    assert s["roll_deg"] > 3.0 and s["alt_m"] > 5.0  # the covariance says so
    assert abs(b["roll_deg"] - 3.0) > 1.0  # and the roll is indeed wrong


def test_noise_free_recovery_is_close_and_flat_ground_estimate_is_not():
    tr = _plan((1, -1), 10.0)
    est = _fit(tr, None)
    b = est.biases
    np.testing.assert_allclose([b["roll_deg"], b["el_deg"], b["alt_m"]], [3.0, 1.0, 5.0], rtol=0.03)
    # per-frame flat-ground points with these biases are metres off (the thesis's circle of points)
    obs = observations(tr, bias=BIAS)
    miss = np.linalg.norm(np.array([o.ground_ned_m[:2] for o in obs if o.ground_ned_m is not None]), axis=1)
    assert np.median(miss) > 5.0


# --- crab: the reported heading is the GPS course ----------------------------------------------


def test_crab_heading_agrees_with_the_wind_triangle():
    from localization.estimators.bias_ls import crab_heading_rad
    from localization.wind import heading_from_wind

    va, w = 13.0, np.array([1.0, 4.0])  # air-mass velocity, m/s
    chi = np.linspace(-np.pi, np.pi, 73)
    u = np.stack([np.cos(chi), np.sin(chi)], axis=1)
    # ground speed along chi: |Vg u - w| = Va, Vg > 0
    wu = u @ w
    vg = wu + np.sqrt(va**2 - (w @ w - wu**2))
    want = heading_from_wind(vg[:, None] * u, w)  # the air velocity's direction
    got = crab_heading_rad(chi, w / va)
    np.testing.assert_allclose(np.angle(np.exp(1j * (got - want))), 0.0, atol=1e-12)
    # flying north with the air moving east (wind from the west): nose to the west of north
    assert crab_heading_rad(np.array([0.0]), (0.0, 0.2))[0] == pytest.approx(-np.arcsin(0.2))


def _course_reported(tr, crab_ne, iters=60):
    """The truth's orbit with the reported heading replaced by the ground course chi that a crab of
    ``crab_ne`` = w / Va turns into the true heading: solve psi = chi + asin(c_n sin chi - c_e cos chi)."""
    psi = tr.att[:, 2]
    chi = psi.copy()
    for _ in range(iters):
        chi = psi - np.arcsin(crab_ne[0] * np.sin(chi) - crab_ne[1] * np.cos(chi))
    return chi


@pytest.mark.parametrize("legs", [((1, 120.0),), ((1, 120.0), (-1, 60.0))])
def test_crab_unknowns_remove_a_course_dependent_heading_error(legs):
    from orbit_synth import Tel
    from localization.estimators.base import observation_from

    c_true = np.array([0.0, 2.24 / 13.0])  # thesis_orbit: 5 mph from the west, 13 m/s
    # cw (then less time ccw: the crab's error, which changes sign with the direction, would cancel
    # between equal times each way)
    t0 = np.cumsum([0.0] + [d for _, d in legs])
    tr = concat(*[orbit_truth(d, direction=s, t0=t, wander_m=10.0) for (s, d), t in zip(legs, t0)])
    chi = _course_reported(tr, c_true)
    obs = []
    for i in range(tr.t.shape[0]):
        att = tr.att[i].copy()
        att[2] = chi[i]
        obs.append(
            observation_from(float(tr.t[i]), tr.pixel[i], Tel(float(tr.t[i]), tr.uav[i], att, tr.gimbal[i], float(chi[i])), K, MOUNT)
        )
    plain = base.make_estimator("bias_ls", {"sigma_px": 1.0, "refit_period_s": 1e9})
    crab = base.make_estimator("bias_ls", {"sigma_px": 1.0, "refit_period_s": 1e9, "crab": True, "max_nfev": 300})
    for est in (plain, crab):
        for o in obs:
            est.update(o)
        est.refit()
    # the crab of up to 9.9 deg as heading error: metres without the model, exact with it
    assert np.linalg.norm(plain.estimate(0.0)[:2]) > 1.0
    assert np.linalg.norm(crab.estimate(0.0)[:2]) < 0.02
    np.testing.assert_allclose(crab.crab_ne, c_true, atol=2e-3)
    assert crab.fit.names[-2:] == ("crab_n", "crab_e")


def test_adapt_sigma_scales_the_residuals_to_their_scatter():
    tr = _plan((1, -1), 10.0)
    obs = observations(tr, np.random.default_rng(3), bias=BIAS, pixel_sigma=1.0, att_sigma_deg=1.0)
    fixed = base.make_estimator("bias_ls", {"sigma_px": 1.0, "refit_period_s": 1e9})
    adapt = base.make_estimator("bias_ls", {"sigma_px": 1.0, "refit_period_s": 1e9, "adapt_sigma": True})
    for est in (fixed, adapt):
        for o in obs:
            est.update(o)
    # 1 deg of attitude noise is ~10 px: the fixed 1 px sigma gives a reduced chi2 of ~100
    assert fixed.fit.reduced_chi2 > 30.0
    assert adapt.fit.reduced_chi2 == pytest.approx(1.0, abs=0.05)
    assert adapt._sigma_fit_px > 5.0


def test_the_zero_mount_pixel_columns_equal_project():
    """bias_ls's written-out chain (pixels_zero_mount) against the thesis chain of ``project``, on poses
    all round the sphere (some with the target behind the camera: NaN in both)."""
    from localization.estimators.bias_ls import pixels_zero_mount
    from localization.geometry import CameraIntrinsics, MountGeometry, project

    rng = np.random.default_rng(3)
    n = 2000
    pos = np.c_[rng.uniform(-80, 80, (n, 2)), -rng.uniform(20, 120, n)]
    att = np.c_[rng.uniform(-0.8, 0.8, n), rng.uniform(-0.5, 0.5, n), rng.uniform(-np.pi, np.pi, n)]
    gim = np.c_[rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.2, 1.5, n)]
    K = CameraIntrinsics(fx_px=610.0, fy_px=590.0, ox_px=331.0, oy_px=229.0)
    tgt = np.array([7.0, -4.0, 0.5])
    want = project(tgt, pos, att, gim, K, MountGeometry()).pixel_xy
    got = pixels_zero_mount(tgt, pos, att, gim, K)
    behind = np.isnan(want[:, 0])
    assert 0.1 * n < behind.sum() < 0.9 * n  # both cases are exercised
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    scale = np.maximum(1.0, np.abs(want[~behind]))
    assert np.max(np.abs(got[~behind] - want[~behind]) / scale) < 1e-12


@pytest.mark.parametrize("estimate_down, crab", [(False, False), (True, False), (False, True)])
def test_hypotheses_at_once_are_each_hypothesis_alone_to_the_bit(estimate_down, crab):
    """reprojection_residuals of an (H, P) stack (the solver's finite differences, one pass) against
    H single calls: the same doubles, row by row, on frames of every length."""
    from localization.estimators.bias_ls import reprojection_residuals

    frames = _obs(_plan((1, -1), 10.0))
    rng = np.random.default_rng(8)
    p = (3 if estimate_down else 2) + 6 + (2 if crab else 0)
    for n in (1, 7, 64, len(frames)):
        sub = type(frames)(frames.t[:n], frames.pixel[:n], frames.pos[:n], frames.att[:n], frames.gimbal[:n])
        thetas = np.c_[rng.normal(0, 3, (p, 3 if estimate_down else 2)), rng.normal(0, 0.05, (p, p - (3 if estimate_down else 2)))]
        batch = reprojection_residuals(thetas, sub, K, MOUNT, 2.5, estimate_down, 0.5, crab)
        assert batch.shape == (p, 2 * n)
        for row, theta in zip(batch, thetas):
            assert row.tobytes() == reprojection_residuals(theta, sub, K, MOUNT, 2.5, estimate_down, 0.5, crab).tobytes()


def test_a_fit_with_its_differences_at_once_is_the_fit_one_by_one(monkeypatch):
    """BiasLS hands least_squares its finite differences as one batch (``workers``): the fit, its
    covariance and its cost are those of scipy's own one-by-one evaluations, to the bit."""
    import localization.estimators.bias_ls as bl

    def fitted():
        est = _fit(_plan((1, -1), 10.0), np.random.default_rng(4))
        return est.fit.theta.tobytes(), est.fit.covariance.tobytes(), est.fit.cost

    batched = fitted()
    monkeypatch.setattr(bl, "_all_at_once", lambda fun: None)  # scipy's default: map, one call each
    assert fitted() == batched
