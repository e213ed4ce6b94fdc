"""``scoring.truth: gps_survey`` (#21 section 4): the target's position as a receiver of the flown GPS
model surveyed it, the aircraft's own error process continued backward from the flight's first fix,
averaged over ``scoring.survey_s``; drawn from the run's own survey stream (world stream 11)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config.error_spec import SensorTelemetrySpec
from sim.config.errors import UavlocInputError
from sim.config.scenario import load_scenario
from sim.harness.scoring import gps_survey_ne_m, survey_lags_s
from sim.sensors.sensor_telemetry import SensorTelemetry, SensorTelemetryConfig
from sim.world import N_STREAMS, frozen_config


def _sensor_telemetry(seed: int, gps: dict) -> SensorTelemetry:
    spec = SensorTelemetrySpec.model_validate({"sensors": {"gps": gps}})
    return SensorTelemetry.from_config(frozen_config(SensorTelemetryConfig, spec), np.random.default_rng(seed), 10.0)


def _mean_var_ar1(sigma: float, phi: float, n: int) -> float:
    """Variance of the mean of n consecutive samples of a stationary AR(1) of std sigma, coefficient phi."""
    k = np.arange(1, n)
    return sigma**2 / n**2 * (n + 2.0 * float(np.sum((n - k) * phi**k)))


def test_a_long_survey_has_the_models_averaged_sigma():
    """Survey time 600 s against a correlation time of 10 s: survey minus truth has, per axis, the
    variance of the bias plus the mean of 600 Gauss-Markov fixes plus white noise / 600."""
    bias, white, sigma, tau = 1.0, 2.0, 3.0, 10.0
    gps = {"horizontal_error_m": {"bias_sigma": bias, "white_sigma": white, "gauss_markov": {"sigma": sigma, "tau_s": tau}}}
    n_seeds, survey_s = 500, 600.0
    off = np.array([gps_survey_ne_m(_sensor_telemetry(s, gps), np.random.default_rng(10_000 + s), survey_s, 0.0) for s in range(n_seeds)])
    n = len(survey_lags_s(1.0, survey_s, 0.0))
    assert n == 600
    expect = bias**2 + _mean_var_ar1(sigma, math.exp(-1.0 / tau), n) + white**2 / n
    assert expect == pytest.approx(1.0 + 2 * sigma**2 * tau / survey_s, rel=0.05)  # ~ the continuous-time 2 sigma^2 tau / T
    var = off.var(axis=0, ddof=1)  # two axes, each n_seeds draws: relative sd of a variance sqrt(2 / n_seeds) = 6 %
    assert var == pytest.approx([expect, expect], rel=4 * math.sqrt(2.0 / n_seeds))
    assert abs(float(np.corrcoef(off.T)[0, 1])) < 4 / math.sqrt(n_seeds)  # north and east independent


@pytest.mark.parametrize("lead_s, corr_min, corr_max", [(0.0, 0.95, 1.0), (3000.0, -0.2, 0.25)])
def test_the_survey_shares_the_aircrafts_gps_error_as_the_model_says(lead_s, corr_min, corr_max):
    """B&M's receiver (tau 1100 s): a minute's survey just before launch has nearly the aircraft's error at
    the first fix (correlation from the closed form ~0.99); one ended 50 min earlier shares almost none
    (exp(-3000/1100) = 0.07)."""
    sigma, tau = 4.927, 1100.0
    gps = {"horizontal_error_m": {"gauss_markov": {"sigma": sigma, "tau_s": tau}}}
    first, survey = [], []
    for s in range(400):
        tel = _sensor_telemetry(s, gps)
        first.append(tel.suite._gps_h_err.gm_first[0])  # the aircraft's north error at its first fix
        survey.append(gps_survey_ne_m(tel, np.random.default_rng(50_000 + s), 60.0, lead_s)[0])
    lags = survey_lags_s(1.0, 60.0, lead_s)
    phi = math.exp(-1.0 / tau)
    cov = sigma**2 * float(np.mean(np.exp(-lags / tau)))
    closed = cov / (sigma * math.sqrt(_mean_var_ar1(sigma, phi, len(lags))))
    r = float(np.corrcoef(first, survey)[0, 1])
    assert corr_min <= closed <= corr_max
    assert r == pytest.approx(closed, abs=4 * (1 - closed**2) / math.sqrt(400) + 0.02)


def test_the_survey_changes_no_flight_and_no_default_result():
    from sim.loop import run_scenario
    from sim.output.run_folder import compute_metrics, samples_frame

    base = ["duration_s=30", "seed=4"]
    a = run_scenario(load_scenario("kestrel_2005", base), render=False)
    b = run_scenario(load_scenario("kestrel_2005", [*base, "scoring.truth=gps_survey"]), render=False)
    ma, mb = compute_metrics(a), compute_metrics(b)
    assert "scoring" not in ma and "scoring" in mb
    fa, fb = samples_frame(a), samples_frame(b)
    truthy = [c for c in fa.columns if c.endswith("err_m") or c in ("true_north_m", "true_east_m")]
    assert truthy and fa.drop(columns=truthy).equals(fb.drop(columns=truthy))  # the same flight, the same estimates
    survey = b.truths["gps_survey"]
    assert fb["true_north_m"].iloc[0] == survey[0] and np.array_equal(a.truths["true"], b.truths["true"])
    block = mb["scoring"]
    for name, f in mb["estimators"].items():
        assert block["final_error_m"]["gps_survey"][name] == f["final_error_m"]  # scored against the survey
        assert block["final_error_m"]["true"][name] == ma["estimators"][name]["final_error_m"]  # bit for bit
    off = np.asarray(block["gps_survey_minus_true_ne_m"])
    assert np.allclose(off, survey[:2] - a.truths["true"][:2])
    assert np.hypot(*off) > 0.1  # kestrel's GM error is metres


def test_the_survey_stream_is_appended_after_the_older_ones():
    assert N_STREAMS >= 12  # 11: the survey (12: the orthophoto's georeferencing error, after it)
    old, new = np.random.SeedSequence(5).spawn(11), np.random.SeedSequence(5).spawn(N_STREAMS)[:11]
    assert all(np.array_equal(np.random.default_rng(a).random(4), np.random.default_rng(b).random(4)) for a, b in zip(old, new))


def test_input_errors_and_yaml_true():
    with pytest.raises(UavlocInputError, match="gps_survey surveys a stationary target"):
        load_scenario("moving_target", ["scoring.truth=gps_survey"])
    assert load_scenario("thesis_orbit", ["scoring.truth=true"]).scoring.truth == "true"  # YAML's bare true
    with pytest.raises(UavlocInputError, match="survey_s"):
        load_scenario("thesis_orbit", ["scoring.survey_s=0"])


def test_table_4_1_survey_is_the_bias_plus_averaged_white_noise():
    """Table 4.1's GPS (white + per-run bias): the survey keeps the run's bias, averages the white noise."""
    from sim.sensors.telemetry import TelemetryConfig, TelemetryModel

    scn = load_scenario("thesis_orbit", ["telemetry.gps.horizontal_m={noise_sigma: 2.5, bias_sigma: 3.0}"])
    cfg = frozen_config(TelemetryConfig, scn.telemetry)
    d = []
    for s in range(300):
        tel = TelemetryModel(cfg, np.random.default_rng(s))
        d.append(gps_survey_ne_m(tel, np.random.default_rng(9_000 + s), 60.0, 0.0) - tel.gps_bias_m)
    assert np.std(d, axis=0, ddof=1) == pytest.approx([2.5 / math.sqrt(60)] * 2, rel=4 / math.sqrt(2 * 300))
