"""SensorSuite: each reading's error statistics match its spec; rates; the accelerometers see the turn."""

import math

import numpy as np
import pytest

from localization.geometry import R_body_from_vehicle
from sim.config.error_spec import (
    ErrorProcessSpec,
    GpsSpec,
    MagnetometerSpec,
    SensorSuiteSpec,
)
from sim.sensors.sensor_suite import MagnetometerConfig, SensorSuite, SensorSuiteConfig, earth_field_ned_ut
from sim.vehicle.fdm import AircraftState
from sim.world import frozen_config

G = 9.80665
ZERO = ErrorProcessSpec()


def _suite(spec: SensorSuiteSpec, rng) -> SensorSuite:
    """The suite of a scenario's ``telemetry.sensors.sensors`` section (as sim.world builds it)."""
    return SensorSuite(frozen_config(SensorSuiteConfig, spec), rng)


def state(t=0.0, euler=(0.1, 0.05, 0.3), vel=(12.0, 3.0, 0.5), omega=(0.01, -0.02, 0.03), accel=(0.2, -0.1, -9.7), va=13.0, alt=60.0):
    v = np.asarray(vel, float)
    return AircraftState(
        t_s=t,
        pos_ned_m=np.array([100.0, -50.0, -alt]),
        vel_ned_mps=v,
        euler_rad=np.asarray(euler, float),
        omega_body_rps=np.asarray(omega, float),
        accel_body_mps2=np.asarray(accel, float),
        airspeed_mps=va,
        alpha_rad=0.05,
        beta_rad=0.0,
        course_rad=math.atan2(v[1], v[0]),
        wind_ned_mps=np.zeros(3),
        altitude_m=alt,
    )


def wb(white, bias):
    return ErrorProcessSpec(white_sigma=white, bias_sigma=bias)


SPEC = SensorSuiteSpec(
    gyro={"error_dps": wb(0.5, 0.2)},
    accel={"error_mps2": wb(0.025, 0.1)},
    gps={"horizontal_error_m": wb(1.5, 3.0), "vertical_error_m": wb(2.5, 4.0), "velocity_error_mps": wb(0.05, 0.02)},
    pitot={"error_pa": wb(2.0, 5.0)},
    baro={"error_m": wb(1.0, 2.0)},
    magnetometer=MagnetometerSpec(enabled=True, error_ut=wb(0.1, 0.4)),
)


def errors_one_run(seed, n=60):
    """(n, k) errors of every measured quantity for one run (constant truth, 100 Hz steps)."""
    suite = _suite(SPEC, np.random.default_rng(seed))
    s0 = state()
    m_true = R_body_from_vehicle(*s0.euler_rad)[0] @ suite.mag_field_ned_ut
    rows = []
    for k in range(n):
        s = state(t=k * 0.01)
        g = suite.gps(s)
        pitot_pa = (suite.airspeed(s) ** 2 - s.airspeed_mps**2) * SPEC.pitot.air_density_kgpm3 / 2.0  # e = rho (Vm^2 - V^2) / 2
        rows.append(np.concatenate([
            np.degrees(suite.gyro(s) - s.omega_body_rps), suite.accel(s) - s.accel_body_mps2,
            g.pos_ned_m - s.pos_ned_m, g.vel_ned_mps - s.vel_ned_mps, [pitot_pa], [suite.baro(s) - s.altitude_m],
            suite.mag(s).field_body_ut - m_true,
        ]))  # aligned by hand # fmt: skip
    return np.array(rows)


def test_every_reading_matches_white_and_bias_spec():
    runs = [errors_one_run(seed) for seed in range(300)]
    e = np.stack(runs)  # (runs, n, k)
    white = np.array([0.5] * 3 + [0.025] * 3 + [1.5, 1.5, 2.5] + [0.05] * 3 + [2.0, 1.0] + [0.1] * 3)
    bias = np.array([0.2] * 3 + [0.1] * 3 + [3.0, 3.0, 4.0] + [0.02] * 3 + [5.0, 2.0] + [0.4] * 3)
    within_std = e.std(axis=1, ddof=1).mean(axis=0)
    run_means = e.mean(axis=1)
    np.testing.assert_allclose(within_std, white, rtol=0.03)  # 300 x 59 dof: ~0.6 % sampling error
    spread = np.sqrt(bias**2 + white**2 / e.shape[1])
    np.testing.assert_allclose(run_means.std(axis=0), spread, rtol=0.17)  # 300 runs: ~4 % per sigma; 4 sigma
    assert np.all(np.abs(run_means.mean(axis=0)) < 4 * spread / math.sqrt(len(runs)))


def test_gps_gauss_markov_autocorrelation_through_the_suite():
    sigma, tau, dt, n = 2.0, 1.0, 0.5, 60_000
    spec = SensorSuiteSpec(
        gps=GpsSpec(
            rate_hz=1.0 / dt,
            horizontal_error_m={"gauss_markov": {"sigma": sigma, "tau_s": tau}},
            vertical_error_m=ZERO,
            velocity_error_mps=ZERO,
        )
    )
    suite = _suite(spec, np.random.default_rng(5))
    s = state()
    x = np.array([suite.gps(state(t=k * dt)).pos_ned_m[:2] for k in range(n)]) - s.pos_ned_m[:2]
    n_eff = n * dt / (2 * tau)
    for lag in (0, 1, 2, 4, 8):
        for axis in (0, 1):
            xa = x[:, axis] - x[:, axis].mean()
            c = np.mean(xa[: n - lag] * xa[lag:])
            assert c == pytest.approx(sigma**2 * math.exp(-lag * dt / tau), abs=4 * sigma**2 / math.sqrt(n_eff))


def test_default_gps_is_bm_model_stationary_std():
    # Across runs the first fix's error has the stationary std of B&M's model: 4.93 m N/E, 9.39 m D
    s = state()
    e = np.array([_suite(SensorSuiteSpec(), np.random.default_rng(i)).gps(s).pos_ned_m - s.pos_ned_m for i in range(3000)])
    np.testing.assert_allclose(e.std(axis=0), [4.927, 4.927, 9.385], rtol=0.06)


def test_gps_course_from_measured_velocity():
    suite = _suite(SPEC, np.random.default_rng(1))
    g = suite.gps(state())
    assert g.course_rad == pytest.approx(math.atan2(g.vel_ned_mps[1], g.vel_ned_mps[0]), abs=1e-15)
    assert g.course_rad != pytest.approx(state().course_rad, abs=1e-6)  # the velocity noise reaches the course
    with pytest.raises(ValueError):
        g.pos_ned_m[0] = 1.0  # read-only arrays in a frozen reading


def test_accelerometers_read_the_centripetal_term_of_a_turn():
    phi, va = math.radians(30.0), 13.0
    psi_dot = G * math.tan(phi) / va
    spec = SensorSuiteSpec(accel={"error_mps2": {"white_sigma": 0.025}})
    suite = _suite(spec, np.random.default_rng(2))
    readings, n = [], 4000
    for k in range(n):
        t = k * 0.01
        psi = psi_dot * t
        v = va * np.array([math.cos(psi), math.sin(psi), 0.0])
        a_ned = np.array([-psi_dot * v[1], psi_dot * v[0], 0.0])  # omega x v, omega = (0, 0, psi_dot)
        f_b = R_body_from_vehicle(phi, 0.0, psi)[0] @ (a_ned - np.array([0.0, 0.0, G]))  # specific force = a - g
        s = state(t=t, euler=(phi, 0.0, psi), vel=v, omega=(0.0, psi_dot * math.sin(phi), psi_dot * math.cos(phi)), accel=f_b)
        readings.append(suite.accel(s))
    mean = np.mean(readings, axis=0)
    np.testing.assert_allclose(mean, [0.0, 0.0, -G / math.cos(phi)], atol=4 * 0.025 / math.sqrt(n))
    # i.e. 1.155 g along -z_b, not the 1 g a gravity-only model predicts
    assert -mean[2] - G == pytest.approx(G * (1 / math.cos(phi) - 1), abs=0.01)


def test_rates_and_hold():
    spec = SensorSuiteSpec(magnetometer={"enabled": True})
    suite = _suite(spec, np.random.default_rng(3))
    counts = {"imu": 0, "gps": 0, "air": 0, "mag": 0}
    for k in range(1000):  # 10 s at 100 Hz
        fr = suite.sample(state(t=k * 0.01))
        for name in counts:
            counts[name] += getattr(fr, name) is not None
    assert counts == {"imu": 1000, "gps": 10, "air": 200, "mag": 500}
    off = _suite(SensorSuiteSpec(), np.random.default_rng(3))
    assert all(off.sample(state(t=k * 0.01)).mag is None for k in range(100))
    # determinism for a seed
    a = [_suite(spec, np.random.default_rng(9)).sample(state(t=0.0)) for _ in range(2)]
    np.testing.assert_array_equal(a[0].imu.gyro_rps, a[1].imu.gyro_rps)
    np.testing.assert_array_equal(a[0].gps.pos_ned_m, a[1].gps.pos_ned_m)


def test_earth_field_and_magnetometer_rotation():
    m = MagnetometerSpec(declination_deg=12.0, inclination_deg=65.8, field_ut=52.0)
    f = earth_field_ned_ut(frozen_config(MagnetometerConfig, m))
    assert np.linalg.norm(f) == pytest.approx(52.0)
    assert math.degrees(math.atan2(f[1], f[0])) == pytest.approx(12.0)
    assert math.degrees(math.atan2(f[2], math.hypot(f[0], f[1]))) == pytest.approx(65.8)
    suite = _suite(SensorSuiteSpec(magnetometer=MagnetometerSpec(enabled=True, error_ut=ZERO)), np.random.default_rng(0))
    rd = suite.mag(state(euler=(0.0, 0.0, math.radians(12.0))))  # nose on magnetic north: no field along y_b
    assert rd.field_body_ut[1] == pytest.approx(0.0, abs=1e-12)
    assert rd.field_body_ut[0] > 0 and rd.field_body_ut[2] > 0


def test_pitot_error_scales_with_airspeed_and_clips_at_zero():
    spec = SensorSuiteSpec(pitot={"error_pa": {"white_sigma": 2.0}})
    suite = _suite(spec, np.random.default_rng(4))
    rho = spec.pitot.air_density_kgpm3
    for va in (8.0, 20.0):
        vm = np.array([suite.airspeed(state(t=k * 0.01 + va * 1000, va=va)) for k in range(5000)])
        # dVa ~ e / (rho Va): the airspeed noise shrinks as airspeed grows
        assert vm.std() == pytest.approx(2.0 / (rho * va), rel=0.05)
    assert suite.airspeed(state(t=1e6, va=0.0)) >= 0.0


def test_bad_rng_raises():
    with pytest.raises(ValueError, match="Generator"):
        _suite(SensorSuiteSpec(), rng=None)
