"""Wind from the wind triangle (localization.wind): exact recovery, covariance consistency,
pitot scale, streaming, crab angle, degenerate input."""

from __future__ import annotations

import numpy as np
import pytest

from localization.wind import (
    WindEstimator,
    course_spread_rad,
    crab_angle_rad,
    estimate_wind,
    heading_from_wind,
    wind_from_meteo,
)

VA = 13.0


def orbit(wind_ne_mps, va=VA, n=360, turns=1.0, psi0=0.3):
    """Exact ground velocities around a circle of headings: v_g = Va [cos psi, sin psi] + w."""
    psi = psi0 + np.linspace(0.0, 2 * np.pi * turns, n, endpoint=False)
    vg = va * np.column_stack([np.cos(psi), np.sin(psi)]) + np.asarray(wind_ne_mps)
    return psi, vg


def test_meteorological_convention_matches_the_simulator():
    np.testing.assert_allclose(wind_from_meteo(2.0, 270.0), [0.0, 2.0], atol=1e-12)  # westerly: air moves east
    np.testing.assert_allclose(wind_from_meteo(2.0, 0.0), [-2.0, 0.0], atol=1e-12)
    assert estimate_wind(orbit(wind_from_meteo(5.0, 45.0))[1], np.full(360, VA)).from_deg == pytest.approx(45.0)


@pytest.mark.parametrize("speed,from_deg", [(2.24, 270.0), (5.0, 45.0), (0.0, 0.0)])
@pytest.mark.parametrize("fit_k", [True, False])
def test_exact_orbit_recovers_the_wind(speed, from_deg, fit_k):
    w = wind_from_meteo(speed, from_deg)
    _, vg = orbit(w, n=200)
    est = estimate_wind(vg, np.full(200, VA), fit_airspeed_scale=fit_k)
    np.testing.assert_allclose(est.wind_ne_mps, w, atol=1e-6)
    assert est.airspeed_scale == pytest.approx(1.0, abs=1e-6)
    assert est.residual_rms_mps < 1e-6
    assert est.n == 200
    assert est.covariance.shape == ((3, 3) if fit_k else (2, 2))


def test_partial_turn_with_exact_data_is_enough():
    w = wind_from_meteo(5.0, 45.0)
    _, vg = orbit(w, n=50, turns=0.25)  # a 90 deg arc
    np.testing.assert_allclose(estimate_wind(vg, np.full(50, VA)).wind_ne_mps, w, atol=1e-6)


@pytest.mark.parametrize("fit_k", [True, False])
def test_noisy_fit_is_consistent_with_its_covariance(fit_k):
    """NEES of the 2-D wind error, averaged over 60 seeds, is ~2 (chi-square with 2 dof)."""
    w = wind_from_meteo(5.0, 45.0)
    psi, vg0 = orbit(w, n=300, turns=1.5)
    nees = []
    for seed in range(60):
        rng = np.random.default_rng(seed)
        vg = vg0 + rng.normal(0.0, 0.2, vg0.shape)
        va = VA + rng.normal(0.0, 0.3, psi.shape)
        est = estimate_wind(vg, va, fit_airspeed_scale=fit_k)
        e = est.wind_ne_mps - w
        nees.append(e @ np.linalg.solve(est.wind_covariance, e))
        # reported residual ~ sqrt(0.2^2 + 0.3^2) (radial velocity noise plus airspeed noise)
        assert est.residual_rms_mps == pytest.approx(np.hypot(0.2, 0.3), rel=0.15)
    nees = np.asarray(nees)
    assert 1.4 < nees.mean() < 2.8
    assert np.mean(nees < 11.8) > 0.95  # 3-sigma (chi2_2 99.7 %) bound holds for nearly every seed
    # and the covariance is not inflated: the sigma it reports is a few cm at these noise levels
    assert 0.005 < np.sqrt(est.wind_covariance[0, 0]) < 0.05


def test_pitot_scale_error_is_recovered():
    w = wind_from_meteo(2.24, 270.0)
    _, vg = orbit(w, n=240)
    va_measured = np.full(240, VA * 1.05)  # pitot reads 5 % high
    est = estimate_wind(vg, va_measured)
    assert est.airspeed_scale == pytest.approx(1.0 / 1.05, abs=1e-9)
    np.testing.assert_allclose(est.wind_ne_mps, w, atol=1e-6)
    # with noise: still within its 3-sigma of the truth
    rng = np.random.default_rng(3)
    est = estimate_wind(vg + rng.normal(0, 0.2, vg.shape), va_measured + rng.normal(0, 0.3, 240))
    assert abs(est.airspeed_scale - 1 / 1.05) < 3 * np.sqrt(est.covariance[2, 2])
    # not fitting k on a full orbit leaves the wind right but the residual shows the 0.65 m/s radius error
    est_fixed = estimate_wind(vg, va_measured, fit_airspeed_scale=False)
    assert est_fixed.residual_rms_mps == pytest.approx(0.05 * VA, rel=1e-6)


def test_varying_airspeed_is_used_sample_by_sample():
    w = np.array([1.5, -3.0])
    rng = np.random.default_rng(0)
    psi = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    va = rng.uniform(11.0, 16.0, 100)
    vg = va[:, None] * np.column_stack([np.cos(psi), np.sin(psi)]) + w
    est = estimate_wind(vg, va)
    np.testing.assert_allclose(est.wind_ne_mps, w, atol=1e-6)
    assert est.airspeed_scale == pytest.approx(1.0, abs=1e-9)


def test_degenerate_input_raises_a_helpful_error():
    w = wind_from_meteo(3.0, 90.0)
    _, vg = orbit(w, n=100, turns=10.0 / 360.0)  # a 10 deg arc
    with pytest.raises(ValueError, match=r"span only .* at least 30 deg of turning"):
        estimate_wind(vg, np.full(100, VA))
    with pytest.raises(ValueError, match="at least 4 finite samples"):
        estimate_wind(orbit(w, n=3)[1], np.full(3, VA))
    with pytest.raises(ValueError, match="at least 3 finite samples"):
        estimate_wind(orbit(w, n=2)[1], np.full(2, VA), fit_airspeed_scale=False)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        estimate_wind(np.zeros((5, 3)), np.full(5, VA))
    with pytest.raises(ValueError, match="airspeed_mps must be"):
        estimate_wind(orbit(w, n=10)[1], np.full(9, VA))
    # NaN rows are dropped, not propagated
    _, vg = orbit(w, n=50)
    vg[5] = np.nan
    np.testing.assert_allclose(estimate_wind(vg, np.full(50, VA)).wind_ne_mps, w, atol=1e-6)
    assert estimate_wind(vg, np.full(50, VA)).n == 49


def test_course_spread():
    _, vg = orbit([0.0, 0.0], n=36, turns=0.25, psi0=np.radians(170))  # 170..257.5 deg: wraps through 180
    assert np.degrees(course_spread_rad(vg)) == pytest.approx(87.5)
    assert course_spread_rad(np.tile([[1.0, 1.0]], (5, 1))) == 0.0


def test_streaming_estimator_waits_for_turning_then_matches_the_batch_fit():
    rng = np.random.default_rng(11)
    w = wind_from_meteo(5.0, 45.0)
    dt, rate = 0.1, np.radians(12.0)  # 12 deg/s turn at 10 Hz: 30 s per orbit
    t = np.arange(0, 60.0, dt)
    psi = 0.5 + rate * t
    vg = VA * np.column_stack([np.cos(psi), np.sin(psi)]) + w + rng.normal(0, 0.2, (t.size, 2))
    va = VA + rng.normal(0, 0.3, t.size)
    est = WindEstimator(window_s=40.0, min_samples=20, min_course_spread_deg=90.0)
    assert est.estimate() is None
    first = None
    for i in range(t.size):
        est.add(t[i], vg[i], va[i])
        e = est.estimate()
        if e is not None and first is None:
            first = i
        if np.degrees(course_spread_rad(vg[: i + 1])) < 90.0:  # not enough turning yet
            assert e is None
    # determinable within one refit period (10 samples) of the courses first spanning 90 deg
    ready = next(i for i in range(t.size) if np.degrees(course_spread_rad(vg[: i + 1])) >= 90.0)
    assert ready <= first <= ready + 10
    final = est.estimate()
    assert len(est) in (400, 401)  # the 40 s window at 10 Hz (whether its oldest end stays is down to rounding)
    # the cached fit is the batch fit over the window ending at its fit time
    assert t[-1] - 1.0 < est.fit_t_s <= t[-1]
    sel = (t <= est.fit_t_s) & (t >= est.fit_t_s - 40.0)
    batch = estimate_wind(vg[sel], va[sel])
    np.testing.assert_allclose(final.wind_ne_mps, batch.wind_ne_mps, atol=1e-9)
    np.testing.assert_allclose(final.covariance, batch.covariance, rtol=1e-6)
    assert np.linalg.norm(final.wind_ne_mps - w) < 0.1


def test_streaming_refits_at_most_once_per_period_and_checks_time():
    w = np.array([2.0, 1.0])
    est = WindEstimator(min_samples=10, min_course_spread_deg=90.0, refit_period_s=1.0)
    for i in range(100):
        psi = 0.2 * i
        est.add(0.1 * i, VA * np.array([np.cos(psi), np.sin(psi)]) + w, VA)
    a = est.estimate()
    est.add(9.95, VA * np.array([1.0, 0.0]), VA)  # a wildly wrong sample, 0.05 s later
    assert est.estimate() is a  # cached: no refit within the period
    est.add(11.0, VA * np.array([1.0, 0.0]), VA)
    assert est.estimate() is not a
    with pytest.raises(ValueError, match="must not decrease"):
        est.add(10.0, [0.0, 0.0], VA)
    with pytest.raises(ValueError, match="min_samples"):
        WindEstimator(min_samples=2)


def test_crab_angle_closed_form_on_a_straight_crosswind_leg():
    w = wind_from_meteo(5.0, 45.0)  # air moves towards the south-west
    course = np.radians(np.array([0.0, 90.0, 135.0, 200.0, -60.0]))
    crab = crab_angle_rad(course, w, VA)
    heading = course + crab
    vg = VA * np.column_stack([np.cos(heading), np.sin(heading)]) + w
    # the ground velocity really is along the course ...
    np.testing.assert_allclose(np.arctan2(vg[:, 1], vg[:, 0]), np.angle(np.exp(1j * course)), atol=1e-12)
    # ... and heading_from_wind gets the heading back from it
    np.testing.assert_allclose(np.angle(np.exp(1j * (heading_from_wind(vg, w) - heading))), 0.0, atol=1e-12)
    # northbound in a wind from the north-east: it comes from the right, the nose points right
    assert crab[0] > 0 and crab[0] == pytest.approx(np.arcsin(5.0 * np.sin(np.pi / 4) / VA))
    # flying straight into it (course 45 deg): no crab; a wind stronger than Va cannot be crabbed
    assert crab_angle_rad(np.radians(45.0), w, VA) == pytest.approx(0.0, abs=1e-12)
    assert np.isnan(crab_angle_rad(0.0, [0.0, -20.0], VA))
