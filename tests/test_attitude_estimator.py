"""Attitude estimator: steady states in coordinated turns and level flight against closed-form fixed points."""

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are
from scipy.optimize import fsolve

from sim.config.error_spec import (
    AttitudeEstimatorSpec,
    ErrorProcessSpec,
    MagnetometerSpec,
    SensorSuiteSpec,
)
from sim.sensors.attitude_estimator import AttitudeEstimator, AttitudeEstimatorConfig
from sim.sensors.sensor_suite import GpsReading, ImuReading, MagnetometerConfig, SensorSuite, SensorSuiteConfig
from sim.vehicle.fdm import AircraftState
from sim.world import frozen_config

G = 9.80665
DT = 0.01  # 100 Hz IMU
VA = 13.0


def _estimator(spec: AttitudeEstimatorSpec, magnetometer: MagnetometerSpec | None = None) -> AttitudeEstimator:
    """The estimator of a scenario's ``telemetry.sensors`` settings (as sim.world builds it)."""
    mag = None if magnetometer is None else frozen_config(MagnetometerConfig, magnetometer)
    return AttitudeEstimator(frozen_config(AttitudeEstimatorConfig, spec), magnetometer=mag)


def _suite(spec: SensorSuiteSpec, rng) -> SensorSuite:
    return SensorSuite(frozen_config(SensorSuiteConfig, spec), rng)


def turn_imu(phi_rad, va=VA, theta_rad=0.0):
    """Body rates and specific force of a steady level coordinated turn (closed form)."""
    psi_dot = G * math.tan(phi_rad) / va  # psi_dot = g tan(phi) / Va
    omega = np.array([0.0, psi_dot * math.sin(phi_rad) * math.cos(theta_rad), psi_dot * math.cos(phi_rad) * math.cos(theta_rad)])
    f = np.array([0.0, 0.0, -G / math.cos(phi_rad)])  # level coordinated turn: specific force along -z_b
    return omega, f, psi_dot


def run(est, omega, f, t_end_s=40.0, va=VA, t0=0.0):
    n = round(t_end_s / DT)
    for k in range(n):
        est.update_imu(ImuReading(t0 + k * DT, omega, f), va)
    return est.attitude_rad


def _f(x, w):
    phi, th = x
    p, q, r = w
    return np.array([p + q * math.sin(phi) * math.tan(th) + r * math.cos(phi) * math.tan(th), q * math.cos(phi) - r * math.sin(phi)])


def _A(x, w):
    phi, th = x
    _, q, r = w
    return np.array(
        [
            [(q * math.cos(phi) - r * math.sin(phi)) * math.tan(th), (q * math.sin(phi) + r * math.cos(phi)) / math.cos(th) ** 2],
            [-q * math.sin(phi) - r * math.cos(phi), 0.0],
        ]
    )


def _h_gravity(x):
    phi, th = x
    return G * np.array([math.sin(th), -math.cos(th) * math.sin(phi), -math.cos(th) * math.cos(phi)])


def _H_gravity(x):
    phi, th = x
    return G * np.array(
        [
            [0.0, math.cos(th)],
            [-math.cos(phi) * math.cos(th), math.sin(phi) * math.sin(th)],
            [math.sin(phi) * math.cos(th), math.cos(phi) * math.sin(th)],
        ]
    )


def ekf_fixed_point(omega, y, spec, guess=(0.1, 0.1)):
    """Steady state of the gravity-only discrete EKF: x = x- + K (y - h(x-)), x- = x + dt f(x),
    K from the a-priori Riccati (DARE) of Phi = I + dt A(x), H(x-), Qd = Q dt, R."""
    q = (math.radians(spec.process_noise_deg_per_sqrt_s)) ** 2 * DT * np.eye(2)
    R = spec.accel_noise_mps2**2 * np.eye(3)

    def resid(x):
        xm = x + DT * _f(x, omega)
        phi_m = np.eye(2) + DT * _A(x, omega)
        H = _H_gravity(xm)
        pm = solve_discrete_are(phi_m.T, H.T, q, R)
        K = pm @ H.T @ np.linalg.inv(H @ pm @ H.T + R)
        return xm + K @ (y - _h_gravity(xm)) - x

    return fsolve(resid, guess, xtol=1e-13)


def complementary_fixed_point(omega, x_acc, tau_s, guess=(0.1, 0.1)):
    """Steady state of x+ = x- + alpha (x_acc - x-), x- = x + dt f(x), alpha = 1 - e, e = exp(-dt/tau):
    x = x_acc + dt f(x) e / (1 - e)  (-> x_acc + tau f(x) for dt << tau)."""
    e = math.exp(-DT / tau_s)
    return fsolve(lambda x: np.asarray(x_acc) + DT * _f(x, omega) * e / (1 - e) - x, guess, xtol=1e-13)


@pytest.mark.parametrize("bank_deg", [10.0, 30.0])
def test_ekf_without_compensation_pulled_towards_wings_level(bank_deg):
    phi = math.radians(bank_deg)
    omega, f, _ = turn_imu(phi)
    spec = AttitudeEstimatorSpec(method="ekf", centripetal_compensation=False)
    att = run(_estimator(spec), omega, f)
    x_ss = ekf_fixed_point(omega, f, spec)
    np.testing.assert_allclose(att[:2], x_ss, atol=2e-5)
    # sign and size: the estimate sits between wings level and the true bank, the pitch estimate noses up
    assert 0.0 < att[0] < phi and att[1] > 0.0
    if bank_deg == 30.0:
        assert math.degrees(att[0] - phi) == pytest.approx(-23.7, abs=0.1)  # figure quoted in docs/sensors.md
        assert math.degrees(att[1]) == pytest.approx(12.8, abs=0.1)


@pytest.mark.parametrize("bank_deg", [10.0, 30.0])
def test_complementary_without_compensation_closed_form(bank_deg):
    phi = math.radians(bank_deg)
    omega, f, psi_dot = turn_imu(phi)
    tau = 2.0
    spec = AttitudeEstimatorSpec(method="complementary", centripetal_compensation=False, complementary_time_constant_s=tau)
    att = run(_estimator(spec), omega, f)
    # gravity-only accelerometer angles of (0, 0, -g/cos phi) are exactly (0, 0): "wings level"
    x_ss = complementary_fixed_point(omega, (0.0, 0.0), tau)
    np.testing.assert_allclose(att[:2], x_ss, atol=1e-6)
    assert 0.0 < att[0] < phi
    # continuous small-angle limit: theta = tau psi_dot sin(phi - phi_hat), phi_hat = tau psi_dot tan(theta) cos(phi - phi_hat)
    if bank_deg == 10.0:
        th = tau * psi_dot * math.sin(phi - att[0])
        assert att[0] == pytest.approx(tau * psi_dot * math.tan(th) * math.cos(phi - att[0]), rel=0.05)


@pytest.mark.parametrize("method", ["ekf", "complementary"])
@pytest.mark.parametrize("bank_deg", [10.0, 30.0, 45.0])
def test_with_compensation_turn_is_exact(method, bank_deg):
    phi = math.radians(bank_deg)
    omega, f, _ = turn_imu(phi)
    est = _estimator(AttitudeEstimatorSpec(method=method, centripetal_compensation=True))
    # start 15 deg off: first reading of a wings-level accelerometer, then the turn
    est.update_imu(ImuReading(-DT, np.zeros(3), np.array([0.0, 0.0, -G])), VA)
    att = run(est, omega, f, t_end_s=30.0)
    assert att[0] == pytest.approx(phi, abs=1e-6)
    assert att[1] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("method", ["ekf", "complementary"])
@pytest.mark.parametrize("comp", [False, True])
def test_straight_level_converges_to_truth(method, comp):
    theta = math.radians(4.0)  # level flight at 4 deg pitch (alpha = theta)
    f = np.array([G * math.sin(theta), 0.0, -G * math.cos(theta)])
    est = _estimator(AttitudeEstimatorSpec(method=method, centripetal_compensation=comp))
    bad = math.radians(20.0)
    est.update_imu(ImuReading(-DT, np.zeros(3), np.array([0.0, -G * math.sin(bad), -G * math.cos(bad)])), VA)
    assert est.attitude_rad[0] == pytest.approx(bad, abs=1e-9)  # initialised from that reading
    att = run(est, np.zeros(3), f, t_end_s=30.0)
    np.testing.assert_allclose(att[:2], [0.0, theta], atol=1e-6)


def test_gyro_bias_steady_error_and_calibration():
    b = math.radians(0.5)  # residual roll-rate bias, rad/s
    tau = 2.0
    f = np.array([0.0, 0.0, -G])
    spec = AttitudeEstimatorSpec(method="complementary", complementary_time_constant_s=tau)
    att = run(_estimator(spec), np.array([b, 0.0, 0.0]), f)
    e = math.exp(-DT / tau)
    assert att[0] == pytest.approx(b * DT * e / (1 - e), rel=1e-6)  # phi = b dt e/(1-e) ~ b tau
    assert att[0] == pytest.approx(b * tau, rel=0.01)
    # EKF: the same bias gives the DARE fixed point
    spec_e = AttitudeEstimatorSpec(method="ekf", centripetal_compensation=False)
    att_e = run(_estimator(spec_e), np.array([b, 0.0, 0.0]), f)
    np.testing.assert_allclose(att_e[:2], ekf_fixed_point(np.array([b, 0.0, 0.0]), f, spec_e, guess=(0.01, 0.0)), atol=2e-6)
    assert att_e[0] > 0.0
    # calibration at rest: noisy gyro readings around the bias, then flight with the bias gone
    rng = np.random.default_rng(0)
    bias = np.radians([0.5, -0.3, 0.2])
    rest = [ImuReading(k * DT, bias + rng.normal(0, math.radians(0.5), 3), f) for k in range(3000)]
    est = _estimator(spec_e)
    got = est.calibrate_gyro_bias(rest)
    np.testing.assert_allclose(got, bias, atol=4 * math.radians(0.5) / math.sqrt(3000))
    att_c = run(est, bias, f)
    assert abs(att_c[0]) < 0.02 * abs(att_e[0]) + 1e-5


def _state(t, euler, vel_ned, omega, accel_b, va=VA):
    v = np.asarray(vel_ned, float)
    return AircraftState(
        t_s=t,
        pos_ned_m=np.array([0.0, 0.0, -60.0]),
        vel_ned_mps=v,
        euler_rad=np.asarray(euler, float),
        omega_body_rps=np.asarray(omega, float),
        accel_body_mps2=np.asarray(accel_b, float),
        airspeed_mps=va,
        alpha_rad=0.0,
        beta_rad=0.0,
        course_rad=math.atan2(v[1], v[0]),
        wind_ned_mps=np.zeros(3),
        altitude_m=60.0,
    )


def test_noisy_sensors_compensated_turn_within_noise():
    # white noise only (no biases): the estimate is unbiased; its scatter is well below a degree
    zero = ErrorProcessSpec()
    spec = SensorSuiteSpec(
        gyro={"error_dps": {"white_sigma": 0.5}},
        accel={"error_mps2": {"white_sigma": 0.0245}},
        gps={"horizontal_error_m": zero, "vertical_error_m": zero},
        pitot={"error_pa": {"white_sigma": 2.0}},
        baro={"error_m": zero},
    )
    suite = _suite(spec, np.random.default_rng(11))
    phi = math.radians(30.0)
    omega, f, psi_dot = turn_imu(phi)
    est = _estimator(AttitudeEstimatorSpec())
    errs = []
    for k in range(6000):
        t = k * DT
        psi = psi_dot * t
        s = _state(t, [phi, 0.0, psi], [VA * math.cos(psi), VA * math.sin(psi), 0.0], omega, f)
        est.process_frame(suite.sample(s))
        if t > 20.0:
            errs.append(est.attitude_rad[0] - phi)
    errs = np.degrees(errs)
    assert abs(np.mean(errs)) < 0.2
    assert np.std(errs) < 1.0


def test_heading_from_gps_course_and_propagation():
    phi = math.radians(30.0)
    omega, f, psi_dot = turn_imu(phi)
    est = _estimator(AttitudeEstimatorSpec())
    est.update_imu(ImuReading(0.0, omega, f), VA)
    assert not est.heading_valid
    # crab: heading 0, crosswind -> course 0.2 rad; the GPS-course heading takes the course
    assert est.update_heading(GpsReading(0.0, np.zeros(3), np.array([13.0, 13.0 * math.tan(0.2), 0.0]), 0.2))
    assert est.attitude_rad[2] == pytest.approx(0.2)
    run(est, omega, f, t_end_s=0.5, t0=DT)  # 0.5 s of gyro propagation, exact attitude (compensated)
    assert est.attitude_rad[2] == pytest.approx(0.2 + psi_dot * 0.5, abs=2e-3)
    # slow GPS fixes are ignored, magnetometer readings too (no magnetometer configured)
    assert not est.update_heading(GpsReading(1.0, np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.0))


def test_heading_from_magnetometer_tilt_compensated():
    mag = MagnetometerSpec(enabled=True, error_ut=ErrorProcessSpec())
    suite = _suite(SensorSuiteSpec(magnetometer=mag), np.random.default_rng(0))
    est = _estimator(AttitudeEstimatorSpec(), magnetometer=mag)
    euler = np.radians([25.0, 8.0, -130.0])
    # feed the exact gravity of that attitude so roll/pitch are right
    cf, sf, ct, st = math.cos(euler[0]), math.sin(euler[0]), math.cos(euler[1]), math.sin(euler[1])
    est.update_imu(ImuReading(0.0, np.zeros(3), G * np.array([st, -ct * sf, -ct * cf])), VA)
    s = _state(0.0, euler, [10.0, 0.0, 0.0], np.zeros(3), np.zeros(3))
    rd = suite.mag(s)
    assert not est.update_heading(GpsReading(0.0, np.zeros(3), np.array([10.0, 0.0, 0.0]), 0.0))
    assert est.update_heading(rd)
    assert est.attitude_rad[2] == pytest.approx(euler[2], abs=1e-9)
    with pytest.raises(ValueError, match="GpsReading or a MagReading"):
        est.update_heading(object())


def test_compensation_needs_airspeed():
    est = _estimator(AttitudeEstimatorSpec(centripetal_compensation=True))
    with pytest.raises(ValueError, match="airspeed"):
        est.update_imu(ImuReading(0.0, np.zeros(3), np.array([0, 0, -G])))
