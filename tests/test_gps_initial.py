"""``telemetry.sensors.sensors.gps.initial`` / ``telemetry.process.gps.initial`` (#21 section 4): where
the GPS's Gauss-Markov error starts. ``stationary`` (the default): N(0, sigma^2) from the first fix on;
``zero`` (Beard & McLain's simulator): 0 at the first fix, variance sigma^2 (1 - exp(-2 t / tau))."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config.error_spec import ErrorProcessSpec, GaussMarkovSpec, ProcessGpsSpec, ProcessTelemetrySpec, SensorSuiteSpec
from sim.config.scenario import load_scenario
from sim.sensors.error_processes import ErrorProcess
from sim.sensors.sensor_suite import SensorSuite, SensorSuiteConfig
from sim.sensors.sensor_telemetry import ProcessTelemetry, ProcessTelemetryConfig
from sim.world import frozen_config

SIGMA, TAU = 4.927, 1100.0


def _gm(initial: str, seed: int, white: float = 0.0) -> ErrorProcess:
    return ErrorProcess(2, white_sigma=white, gm_sigma=SIGMA, gm_tau_s=TAU, rng=np.random.default_rng(seed), gm_initial=initial)


def test_zero_start_first_sample_is_zero_and_variance_grows_as_the_closed_form():
    n = 3000  # runs; the variance estimate of 2n normals has a relative sd of sqrt(2 / (2n)) = 1.8 %
    times = (0.0, 30.0, 120.0, 600.0, 3000.0)
    x = np.empty((n, len(times), 2))
    for k in range(n):
        p = _gm("zero", k)
        x[k] = [p.sample(t) for t in times]
    assert np.all(x[:, 0] == 0.0)  # the first fix's error is 0
    for j, t in enumerate(times[1:], 1):
        expect = SIGMA**2 * -math.expm1(-2.0 * t / TAU)
        assert float(np.mean(x[:, j] ** 2)) == pytest.approx(expect, rel=4 * math.sqrt(1.0 / n))


def test_stationary_start_has_the_full_spread_at_the_first_fix():
    x = np.array([_gm("stationary", k).sample(0.0) for k in range(3000)])
    assert float(np.mean(x**2)) == pytest.approx(SIGMA**2, rel=4 * math.sqrt(1.0 / 3000))


def test_zero_start_draws_the_same_stream():
    """The initial state is still drawn (and multiplied by 0): the white draws, and every other process
    built after it from the same Generator, are the stationary run's."""
    a, b = _gm("stationary", 7, white=1.0), _gm("zero", 7, white=1.0)
    da = np.array([a.sample(t) for t in (0.0, 1.0, 2.0)])
    db = np.array([b.sample(t) for t in (0.0, 1.0, 2.0)])
    gm0 = a.gm_first
    phi = math.exp(-1.0 / TAU)
    assert np.allclose(da[0] - db[0], gm0)  # the same white draw, the GM part offset by its start
    assert np.allclose(da[2] - db[2], gm0 * phi**2)  # the offset decays as the model says
    with pytest.raises(ValueError, match="gm_initial"):
        ErrorProcess(1, rng=np.random.default_rng(0), gm_initial="cold")


def _suite(initial: str, seed: int) -> SensorSuite:
    spec = SensorSuiteSpec.model_validate({"gps": {"initial": initial, "velocity_error_mps": {}}})
    return SensorSuite(frozen_config(SensorSuiteConfig, spec), np.random.default_rng(seed))


class _State:
    def __init__(self, t):
        self.t_s = t
        self.pos_ned_m = np.array([10.0, -5.0, -60.0])
        self.vel_ned_mps = np.array([13.0, 0.0, 0.0])


def test_sensor_suite_gps_zero_start_first_fix_exact():
    for seed in range(5):
        fix = _suite("zero", seed).gps(_State(0.0))
        assert np.allclose(fix.pos_ned_m, [10.0, -5.0, -60.0], atol=0.0)  # horizontal and vertical: 0 error
        moved = _suite("stationary", seed).gps(_State(0.0))
        assert not np.allclose(moved.pos_ned_m[:2], [10.0, -5.0])


def test_process_model_gps_zero_start():
    gm = ErrorProcessSpec(gauss_markov=GaussMarkovSpec(sigma=SIGMA, tau_s=TAU))
    spec = ProcessTelemetrySpec(gps=ProcessGpsSpec(north_error_m=gm, east_error_m=gm, initial="zero"))
    tel = ProcessTelemetry(frozen_config(ProcessTelemetryConfig, spec), np.random.default_rng(3))
    st = _State(0.0)
    st.euler_rad, st.omega_body_rps = np.zeros(3), np.zeros(3)
    rec = tel.sample(st, np.zeros(2))
    assert rec.pos_ned_m[:2] == pytest.approx([10.0, -5.0], abs=0.0)


def test_the_key_validates_and_defaults_to_stationary():
    assert load_scenario("kestrel_2005").telemetry.sensors.sensors.gps.initial == "stationary"
    scn = load_scenario("kestrel_2005", ["telemetry.sensors.sensors.gps.initial=zero"])
    assert scn.telemetry.sensors.sensors.gps.initial == "zero"
    from sim.config.errors import UavlocInputError

    with pytest.raises(UavlocInputError, match="initial"):
        load_scenario("kestrel_2005", ["telemetry.sensors.sensors.gps.initial=cold"])
