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


@pytest.mark.parametrize("dirs, wander, rank", [((1,), 0.0, 4), ((1, -1), 0.0, 6), ((1,), 10.0, 5),
                                                ((1, -1), 10.0, 7)])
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
