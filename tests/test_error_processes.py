"""ErrorProcess: closed-form statistics of white, bias, Gauss-Markov and random-walk parts."""

import math

import numpy as np
import pytest
from pydantic import ValidationError

from sim.config.error_spec import ErrorProcessSpec, GaussMarkovSpec, GpsSpec
from sim.sensors.error_processes import (
    ErrorProcess,
    ErrorProcessConfig,
    gauss_markov_driving_sigma,
    gauss_markov_from_driving,
)
from sim.world import frozen_config


def _from_spec(spec: ErrorProcessSpec, dim: int, rng, scale: float = 1.0) -> ErrorProcess:
    """The process of a scenario's error-process section (as sim.world builds it)."""
    return ErrorProcess.from_config(frozen_config(ErrorProcessConfig, spec), dim, rng, scale=scale)


def _series(proc: ErrorProcess, times) -> np.ndarray:
    return np.array([proc.sample(t) for t in times])


def _autocov(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.mean(x[: len(x) - lag] * x[lag:])) if lag else float(np.mean(x * x))


def test_bm_gps_model_conversion_closed_form():
    sigma, tau = gauss_markov_from_driving(0.21, 1.0 / 1100.0, 1.0)
    assert tau == pytest.approx(1100.0)
    assert sigma == pytest.approx(0.21 / math.sqrt(1.0 - math.exp(-2.0 / 1100.0)), rel=1e-12)
    assert sigma == pytest.approx(4.927, abs=1e-3)
    assert gauss_markov_from_driving(0.40, 1.0 / 1100.0, 1.0)[0] == pytest.approx(9.385, abs=1e-3)
    assert gauss_markov_driving_sigma(sigma, tau, 1.0) == pytest.approx(0.21, rel=1e-12)
    # the default GPS spec is exactly that model
    g = GpsSpec()
    assert g.horizontal_error_m.gauss_markov.sigma == pytest.approx(sigma)
    assert g.horizontal_error_m.gauss_markov.tau_s == pytest.approx(1100.0)
    with pytest.raises(ValueError, match="k_per_s"):
        gauss_markov_from_driving(0.21, 0.0, 1.0)


def test_gm_autocorrelation_matches_closed_form():
    # 200k samples, dt = 0.1 s, tau = 2 s: ~10k correlation times
    sigma, tau, dt, n = 1.5, 2.0, 0.1, 200_000
    proc = ErrorProcess(1, gm_sigma=sigma, gm_tau_s=tau, rng=np.random.default_rng(1))
    x = _series(proc, np.arange(n) * dt)[:, 0]
    n_eff = n * dt / (2.0 * tau)  # effective independent samples for the variance
    for lag in (0, 5, 10, 20, 40):
        expect = sigma**2 * math.exp(-lag * dt / tau)
        # sampling std of a lag covariance of an AR(1) is about sigma^2 / sqrt(n_eff); 4 sigma tolerance
        assert _autocov(x, lag) == pytest.approx(expect, abs=4.0 * sigma**2 / math.sqrt(n_eff))
    # the one-step regression coefficient is exp(-dt/tau), much tighter
    phi_hat = np.dot(x[:-1], x[1:]) / np.dot(x[:-1], x[:-1])
    assert phi_hat == pytest.approx(math.exp(-dt / tau), abs=4.0 * math.sqrt((1 - math.exp(-2 * dt / tau)) / n))


def test_bm_gps_recursion_at_ts_matches_driving_sigma():
    # At Ts = 1 s the increments nu[n+1] - exp(-k) nu[n] have std eta = 0.21 m (B&M 7.5)
    sigma, tau = gauss_markov_from_driving(0.21, 1.0 / 1100.0, 1.0)
    proc = ErrorProcess(2, gm_sigma=sigma, gm_tau_s=tau, rng=np.random.default_rng(2))
    x = _series(proc, np.arange(50_000, dtype=float))
    eta = x[1:] - math.exp(-1.0 / 1100.0) * x[:-1]
    assert np.std(eta, axis=0) == pytest.approx([0.21, 0.21], rel=0.02)
    assert np.mean(eta, axis=0) == pytest.approx([0.0, 0.0], abs=0.01)


def test_gm_starts_stationary():
    # Across many independent runs the first sample already has variance sigma^2
    sigma = 3.0
    first = [ErrorProcess(1, gm_sigma=sigma, gm_tau_s=100.0, rng=np.random.default_rng(s)).sample(0.0)[0] for s in range(4000)]
    assert np.var(first) == pytest.approx(sigma**2, rel=0.1)


def test_random_walk_variance_grows_linearly():
    s, runs = 0.7, 3000
    rng = np.random.default_rng(3)
    times = np.array([0.0, 1.0, 4.0, 9.0, 25.0])
    vals = np.array([[p.sample(t)[0] for t in times] for p in (ErrorProcess(1, rw_sigma_per_sqrt_s=s, rng=rng) for _ in range(runs))])
    assert np.all(vals[:, 0] == 0.0)  # starts at 0
    for j, t in enumerate(times[1:], start=1):
        assert np.var(vals[:, j]) == pytest.approx(s**2 * t, rel=0.1)  # 10 % ~ 4 sigma for 3000 runs


def test_white_plus_bias_statistics():
    white, bias, runs, n = 0.3, 2.0, 1500, 200
    rng = np.random.default_rng(4)
    means, stds = [], []
    for _ in range(runs):
        p = ErrorProcess(1, white_sigma=white, bias_sigma=bias, rng=rng)
        x = _series(p, np.arange(n) * 0.01)[:, 0]
        means.append(x.mean())
        stds.append(x.std(ddof=1))
        assert x.mean() == pytest.approx(p.bias[0], abs=5 * white / math.sqrt(n))
    # within-run spread is the white sigma; the run means spread by the bias sigma
    assert np.mean(stds) == pytest.approx(white, rel=0.02)
    assert np.std(means) == pytest.approx(math.sqrt(bias**2 + white**2 / n), rel=0.06)
    assert np.mean(means) == pytest.approx(0.0, abs=4 * bias / math.sqrt(runs))


def test_irregular_dt_matches_regular_statistics():
    # GM + RW sampled at random times: the transition laws are exact for any dt
    sigma, tau, rw = 1.0, 0.5, 0.2
    rng = np.random.default_rng(5)
    dts = rng.uniform(0.01, 0.6, 100_000)
    t = np.concatenate([[0.0], np.cumsum(dts)])
    p = ErrorProcess(1, gm_sigma=sigma, gm_tau_s=tau, rng=np.random.default_rng(6))
    x = _series(p, t)[:, 0]
    phi = np.exp(-dts / tau)
    innov = (x[1:] - phi * x[:-1]) / (sigma * np.sqrt(1.0 - phi**2))  # must be iid N(0, 1)
    assert np.mean(innov) == pytest.approx(0.0, abs=0.02)
    assert np.var(innov) == pytest.approx(1.0, abs=0.02)
    assert np.var(x) == pytest.approx(sigma**2, rel=0.05)
    q = ErrorProcess(1, rw_sigma_per_sqrt_s=rw, rng=np.random.default_rng(7))
    y = _series(q, t)[:, 0]
    z = np.diff(y) / (rw * np.sqrt(dts))
    assert np.var(z) == pytest.approx(1.0, abs=0.02)


def test_same_dt_path_irregular_vs_regular_in_distribution():
    # Sampling a GM at every 0.1 s or at every other 0.05 s step gives the same 0.1 s law
    sigma, tau = 1.0, 1.0
    a = ErrorProcess(1, gm_sigma=sigma, gm_tau_s=tau, rng=np.random.default_rng(8))
    b = ErrorProcess(1, gm_sigma=sigma, gm_tau_s=tau, rng=np.random.default_rng(9))
    xa = _series(a, np.arange(40_000) * 0.1)[:, 0]
    xb = _series(b, np.arange(80_000) * 0.05)[::2, 0]
    ca = np.dot(xa[:-1], xa[1:]) / np.dot(xa[:-1], xa[:-1])
    cb = np.dot(xb[:-1], xb[1:]) / np.dot(xb[:-1], xb[:-1])
    assert ca == pytest.approx(math.exp(-0.1), abs=0.004)
    assert cb == pytest.approx(math.exp(-0.1), abs=0.004)


def test_determinism_and_repeated_time():
    spec = ErrorProcessSpec(
        white_sigma=0.1, bias_sigma=1.0, gauss_markov=GaussMarkovSpec(sigma=0.5, tau_s=3.0), random_walk_sigma_per_sqrt_s=0.2
    )
    times = [0.0, 0.1, 0.35, 1.0, 1.0, 2.5]
    x1 = _series(_from_spec(spec, 3, np.random.default_rng(42)), times)
    x2 = _series(_from_spec(spec, 3, np.random.default_rng(42)), times)
    x3 = _series(_from_spec(spec, 3, np.random.default_rng(43)), times)
    np.testing.assert_array_equal(x1, x2)
    assert not np.allclose(x1, x3)
    # scale multiplies every sigma (degrees -> radians)
    xd = _series(_from_spec(spec, 3, np.random.default_rng(42), scale=math.pi / 180), times)
    np.testing.assert_allclose(xd, x1 * math.pi / 180, rtol=1e-12)
    p = _from_spec(spec, 2, np.random.default_rng(1))
    p.sample(1.0)
    slow = p.slow_error.copy()
    p.sample(1.0)  # same time: slow parts unchanged
    np.testing.assert_array_equal(p.slow_error, slow)
    with pytest.raises(ValueError, match="must not decrease"):
        p.sample(0.5)


def test_all_off_is_zero_and_bad_inputs_raise():
    p = _from_spec(ErrorProcessSpec(), 3, np.random.default_rng(0))
    assert p.is_zero
    assert np.all(_series(p, [0.0, 1.0, 2.0]) == 0.0)
    with pytest.raises(ValueError, match="Generator"):
        ErrorProcess(1, white_sigma=1.0, rng=np.random.RandomState(0))
    with pytest.raises(ValueError, match="gm_tau_s"):
        ErrorProcess(1, gm_sigma=1.0, gm_tau_s=0.0, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="white_sigma"):
        ErrorProcess(1, white_sigma=-1.0, rng=np.random.default_rng(0))
    with pytest.raises(ValidationError):
        ErrorProcessSpec(white_sigma=-0.1)
    with pytest.raises(ValidationError):
        ErrorProcessSpec(gauss_markov={"sigma": 1.0, "tau_s": 0.0})
    with pytest.raises(ValidationError):
        ErrorProcessSpec(noise_sigma=1.0)  # extra key forbidden
    s = ErrorProcessSpec()
    with pytest.raises(ValidationError):
        s.white_sigma = 1.0  # frozen
