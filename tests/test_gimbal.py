"""Gimbal servos: rate limit, first-order lag, limits, constant command error."""

from __future__ import annotations

import numpy as np
import pytest
from sim.sensors.gimbal import Gimbal, GimbalConfig


def _euler_reference(a0, goal, rate, tau, t_end, dt=1e-5):
    """Independent check: explicit Euler of da/dt = clip((goal - a) / tau, -rate, rate)."""
    a = np.array(a0, float)
    for _ in range(int(round(t_end / dt))):
        a = a + dt * np.clip((goal - a) / tau, -rate, rate) if tau > 0 else a + np.clip(goal - a, -rate * dt, rate * dt)
    return a


def test_pure_rate_limit_thesis_servo():
    # Thesis: about 5 ms per degree -> a 90 deg step takes 0.45 s.
    g = Gimbal(GimbalConfig(rate_limit_dps=200.0, time_constant_s=0.0, initial_deg=(0.0, 0.0)))
    g.command(np.radians(90.0), np.radians(-5.0))
    g.step(0.2)
    np.testing.assert_allclose(np.degrees(g.actual_rad), [40.0, -5.0], atol=1e-12)
    g.step(0.25)
    np.testing.assert_allclose(np.degrees(g.actual_rad), [90.0, -5.0], atol=1e-12)
    g.step(1.0)  # no overshoot
    np.testing.assert_allclose(np.degrees(g.actual_rad), [90.0, -5.0], atol=1e-12)


@pytest.mark.parametrize("tau", [0.0, 0.02, 0.05, 0.3])
def test_exact_step_matches_fine_integration(tau):
    cfg = GimbalConfig(rate_limit_dps=200.0, time_constant_s=tau, initial_deg=(10.0, 30.0))
    g = Gimbal(cfg)
    g.command(np.radians(-60.0), np.radians(32.0))  # big az step (rate-limited), small el step (lag)
    t_end = 0.4
    g.step(t_end)
    ref = _euler_reference(np.radians([10.0, 30.0]), np.radians([-60.0, 32.0]), np.radians(200.0), tau, t_end)
    np.testing.assert_allclose(g.actual_rad, ref, atol=np.radians(0.01))


def test_result_independent_of_step_size():
    cfg = GimbalConfig(time_constant_s=0.05, initial_deg=(0.0, 0.0))
    a, b = Gimbal(cfg), Gimbal(cfg)
    for g in (a, b):
        g.command(np.radians(70.0), np.radians(20.0))
    a.step(0.5)
    for _ in range(50):
        b.step(0.01)
    np.testing.assert_allclose(a.actual_rad, b.actual_rad, atol=1e-12)


def test_first_order_lag_time_constant():
    # small step: never rate-limited, so one time constant leaves e^-1 of the error
    g = Gimbal(GimbalConfig(time_constant_s=0.1, rate_limit_dps=200.0, initial_deg=(0.0, 0.0)))
    g.command(np.radians(2.0), 0.0)
    g.step(0.1)
    np.testing.assert_allclose(np.degrees(g.actual_rad[0]), 2.0 * (1 - np.exp(-1.0)), atol=1e-12)


def test_limits_and_constant_error():
    cfg = GimbalConfig(az_limits_deg=(-90.0, 90.0), el_limits_deg=(0.0, 90.0), bias_deg=(0.5, -0.3), initial_deg=(0.0, 45.0))
    g = Gimbal(cfg)
    g.command(np.radians(30.0), np.radians(60.0))
    g.step(5.0)
    np.testing.assert_allclose(np.degrees(g.commanded_rad), [30.0, 60.0], atol=1e-12)  # what the GCS knows
    np.testing.assert_allclose(np.degrees(g.actual_rad), [30.5, 59.7], atol=1e-9)  # what the camera sees
    g.command(np.radians(120.0), np.radians(-20.0))
    g.step(5.0)
    np.testing.assert_allclose(np.degrees(g.commanded_rad), [90.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.degrees(g.actual_rad), [90.0, 0.0], atol=1e-9)  # stopped by the limits
    with pytest.raises(ValueError):
        g.command(np.nan, 0.0)


def test_config_validation():
    with pytest.raises(ValueError, match="el_limits_deg"):
        GimbalConfig(el_limits_deg=(90.0, 0.0))
    with pytest.raises(TypeError):
        GimbalConfig(rate_limit_dsp=10.0)  # typo: unknown key


def test_config_defaults_are_the_scenario_sections():
    """The runtime config and the scenario's gimbal section default alike (the schema holds them)."""
    from sim.config.scenario import GimbalSpec
    from sim.world import frozen_config

    spec = GimbalSpec()
    assert frozen_config(GimbalConfig, spec, bias_deg=(0.0, 0.0), initial_deg=(0.0, 45.0)) == GimbalConfig()
