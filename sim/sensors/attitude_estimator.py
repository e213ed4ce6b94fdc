"""Onboard attitude estimator: roll and pitch from gyros + accelerometers, heading from magnetometer or GPS.

Beard & McLain, "Small Unmanned Aircraft" (2012), ch. 8. State x = (phi, theta):

- propagation with the (bias-corrected) gyros, eq. (8.19)/(3.3)::

      phi_dot   = p + q sin(phi) tan(theta) + r cos(phi) tan(theta)
      theta_dot = q cos(phi) - r sin(phi)

- accelerometer model, eq. (8.23) with c = 1 (``centripetal_compensation``)
  or gravity only with c = 0::

      h(x) = [ c q Va sin(theta)                      + g sin(theta),
               c (r Va cos(theta) - p Va sin(theta))  - g cos(theta) sin(phi),
              -c q Va cos(theta)                      - g cos(theta) cos(phi) ]

  (it assumes body velocity (Va cos(theta), 0, Va sin(theta)), i.e. zero flight-path
  angle and sideslip, and no linear acceleration).

``method="ekf"`` (default): a discrete EKF run at every IMU sample, Phi = I + dt A,
P- = Phi P Phi^T + Q dt, update with the 3 accelerometer axes at once (Joseph form).
``method="complementary"``: x- = x + dt f(x); accelerometer angles
phi_a = atan2(-a_y, -a_z), theta_a = atan2(a_x, hypot(a_y, a_z)) of the
gravity part (the measurement minus the c-terms of h); x = x- + alpha (x_a - x-),
alpha = 1 - exp(-dt / tau).

Without compensation, in a steady coordinated turn the accelerometers read the
specific force along body -z only, (0, 0, -g / cos(phi)): the gravity model
takes that for wings level and pulls the roll estimate towards zero; the
gyros push back only through the pitch coupling, so the roll estimate sits
well inside the true bank (tests/test_attitude_estimator.py asserts the
closed-form fixed point of both methods).

Heading psi is propagated with psi_dot = (q sin(phi) + r cos(phi)) / cos(theta)
and corrected by each heading measurement with ``heading_gain``: the
magnetometer (tilt-compensated with the estimated roll and pitch, plus the
declination) when the estimator is given an enabled magnetometer config, else
the GPS ground course, as the thesis did (so crab angle in wind is a heading error).

Gyro biases are not estimated in flight: :meth:`AttitudeEstimator.calibrate_gyro_bias`
averages readings taken at rest before launch (what the Kestrel does when it
zeroes its gyros) and subtracts that. A residual roll-rate bias b leaves a
steady roll error of about b * tau (complementary) in level flight.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from localization.geometry import wrap_pi
from sim.sensors.sensor_suite import GpsReading, ImuReading, MagnetometerConfig, MagReading, SensorFrame

G_MPS2 = 9.80665
DEG = math.pi / 180.0

__all__ = ["AttitudeEstimator", "AttitudeEstimatorConfig", "accel_model", "accel_model_jacobian", "euler_rates", "euler_rates_jacobian"]


@dataclass(frozen=True)
class AttitudeEstimatorConfig:
    """The estimator's settings (the scenario's ``telemetry.sensors.attitude_estimator``, made by
    :func:`sim.world.frozen_config`; the schema documents and validates each)."""

    method: Literal["ekf", "complementary"]
    centripetal_compensation: bool
    process_noise_deg_per_sqrt_s: float  # EKF, continuous, per axis
    accel_noise_mps2: float  # EKF measurement noise per axis
    complementary_time_constant_s: float
    heading_gain: float  # 1 = take each heading measurement
    min_ground_speed_mps: float  # GPS course used at or above this ground speed
    initial_std_deg: float  # EKF initial 1-sigma of roll and pitch


def euler_rates(x: np.ndarray, omega_rps: np.ndarray) -> np.ndarray:
    """(2,) [phi_dot, theta_dot] rad/s from x = (phi, theta) rad and body rates (p, q, r) rad/s."""
    phi, theta = x
    p, q, r = omega_rps
    sf, cf, tt = math.sin(phi), math.cos(phi), math.tan(theta)
    return np.array([p + q * sf * tt + r * cf * tt, q * cf - r * sf])


def euler_rates_jacobian(x: np.ndarray, omega_rps: np.ndarray) -> np.ndarray:
    """(2, 2) d(euler_rates)/d(phi, theta)."""
    phi, theta = x
    _, q, r = omega_rps
    sf, cf, ct, tt = math.sin(phi), math.cos(phi), math.cos(theta), math.tan(theta)
    return np.array([[(q * cf - r * sf) * tt, (q * sf + r * cf) / ct**2], [-q * sf - r * cf, 0.0]])


def accel_model(x: np.ndarray, omega_rps: np.ndarray, airspeed_mps: float, compensate: bool, g: float = G_MPS2) -> np.ndarray:
    """(3,) expected specific force, m/s^2, B&M eq. (8.23); gravity only when ``compensate`` is False."""
    phi, theta = x
    p, q, r = omega_rps
    c = airspeed_mps if compensate else 0.0  # c * (rates) = Va-terms
    st, ct, sf, cf = math.sin(theta), math.cos(theta), math.sin(phi), math.cos(phi)
    return np.array([
        c * q * st + g * st,
        c * (r * ct - p * st) - g * ct * sf,
        -c * q * ct - g * ct * cf,
    ])  # aligned by hand # fmt: skip


def accel_model_jacobian(x: np.ndarray, omega_rps: np.ndarray, airspeed_mps: float, compensate: bool, g: float = G_MPS2) -> np.ndarray:
    """(3, 2) d(accel_model)/d(phi, theta)."""
    phi, theta = x
    p, q, r = omega_rps
    c = airspeed_mps if compensate else 0.0
    st, ct, sf, cf = math.sin(theta), math.cos(theta), math.sin(phi), math.cos(phi)
    return np.array([
        [0.0, c * q * ct + g * ct],
        [-g * cf * ct, c * (-r * st - p * ct) + g * sf * st],
        [g * sf * ct, (c * q + g * cf) * st],
    ])  # aligned by hand # fmt: skip


class AttitudeEstimator:
    """Roll, pitch (EKF or complementary filter) and heading from onboard sensor readings.

    ``config``: :class:`AttitudeEstimatorConfig`. ``magnetometer``: the suite's
    :class:`~sim.sensors.sensor_suite.MagnetometerConfig`; heading comes from it when given and enabled, otherwise
    from the GPS course. ``gyro_bias_rps`` (3,): bias subtracted from every gyro reading.
    """

    def __init__(
        self,
        config: AttitudeEstimatorConfig,
        *,
        magnetometer: MagnetometerConfig | None = None,
        gyro_bias_rps=(0.0, 0.0, 0.0),
        gravity_mps2: float = G_MPS2,
    ):
        self.config = c = config
        self.g_mps2 = float(gravity_mps2)
        self.heading_source = "magnetometer" if (magnetometer is not None and magnetometer.enabled) else "gps_course"
        self._declination_rad = magnetometer.declination_deg * DEG if magnetometer is not None else 0.0
        self.gyro_bias_rps = np.asarray(gyro_bias_rps, float).reshape(3).copy()
        self._x = np.zeros(2)  # (phi, theta), rad
        self._P = np.eye(2) * (c.initial_std_deg * DEG) ** 2  # rad^2
        self._Q = np.eye(2) * (c.process_noise_deg_per_sqrt_s * DEG) ** 2  # rad^2 / s, continuous
        self._R = np.eye(3) * c.accel_noise_mps2**2  # (m/s^2)^2 per sample
        self._psi = 0.0
        self.heading_valid = False
        self._t_prev_s: float | None = None
        self._airspeed_mps: float | None = None
        self.last_gain: np.ndarray | None = None  # (2, 3) EKF gain of the last update

    # --- outputs -------------------------------------------------------------------

    @property
    def attitude_rad(self) -> np.ndarray:
        """(3,) estimated roll, pitch, heading (rad, heading in (-pi, pi]; 0 until the first heading fix)."""
        return np.array([self._x[0], self._x[1], wrap_pi(self._psi)])

    @property
    def roll_pitch_cov_rad2(self) -> np.ndarray:
        """(2, 2) EKF covariance of (phi, theta), rad^2 (the initial value for the complementary filter)."""
        return self._P.copy()

    @property
    def initialized(self) -> bool:
        return self._t_prev_s is not None

    # --- inputs --------------------------------------------------------------------

    def calibrate_gyro_bias(self, readings: Iterable[ImuReading]) -> np.ndarray:
        """Set the gyro bias to the mean of readings taken at rest (true rates 0); returns it, (3,) rad/s."""
        g = np.array([r.gyro_rps for r in readings], float)
        if g.ndim != 2 or len(g) == 0:
            raise ValueError("calibrate_gyro_bias needs at least one ImuReading taken with the aircraft at rest")
        self.gyro_bias_rps = g.mean(axis=0)
        return self.gyro_bias_rps.copy()

    def update_imu(self, reading: ImuReading, airspeed_mps: float | None = None) -> None:
        """Propagate with the gyros over the time since the last reading, then correct with the accelerometers.

        ``airspeed_mps`` (pitot) is needed only with centripetal compensation.
        """
        t = float(reading.t_s)
        omega = np.asarray(reading.gyro_rps, float) - self.gyro_bias_rps
        y = np.asarray(reading.accel_mps2, float)
        comp = self.config.centripetal_compensation
        if comp:
            if airspeed_mps is None:
                raise ValueError(
                    "centripetal_compensation needs airspeed_mps (pitot) in update_imu; pass it or set centripetal_compensation: false"
                )
            va = float(airspeed_mps)
        else:
            va = 0.0
        if self._t_prev_s is None:
            self._x = self._accel_angles(y, omega, va, comp, theta_guess=0.0)  # level from the first sample
            self._t_prev_s = t
            return
        dt = t - self._t_prev_s
        if dt < 0.0:
            raise ValueError(f"IMU readings must come in time order: t_s={t} after {self._t_prev_s}")
        self._t_prev_s = t
        x0 = self._x
        f = euler_rates(x0, omega)
        xm = x0 + dt * f  # x- = x + dt f(x, omega)
        # heading propagation: psi_dot = (q sin(phi) + r cos(phi)) / cos(theta)
        self._psi += dt * (omega[1] * math.sin(x0[0]) + omega[2] * math.cos(x0[0])) / max(math.cos(x0[1]), 1e-3)
        if self.config.method == "ekf":
            phi_m = np.eye(2) + dt * euler_rates_jacobian(x0, omega)  # Phi = I + dt A
            pm = phi_m @ self._P @ phi_m.T + self._Q * dt  # P- = Phi P Phi^T + Q dt
            h = accel_model(xm, omega, va, comp, self.g_mps2)
            H = accel_model_jacobian(xm, omega, va, comp, self.g_mps2)
            S = H @ pm @ H.T + self._R
            K = np.linalg.solve(S, H @ pm).T  # K = P- H^T S^-1 (S symmetric)
            self._x = xm + K @ (y - h)
            ikh = np.eye(2) - K @ H
            self._P = ikh @ pm @ ikh.T + K @ self._R @ K.T  # Joseph form
            self.last_gain = K
        else:
            xa = self._accel_angles(y, omega, va, comp, theta_guess=xm[1])
            alpha = -math.expm1(-dt / self.config.complementary_time_constant_s)  # 1 - exp(-dt/tau)
            d = np.array([wrap_pi(xa[0] - xm[0]), xa[1] - xm[1]])
            self._x = xm + alpha * d
        self._x[0] = wrap_pi(self._x[0])

    def _accel_angles(self, y, omega, va, comp, theta_guess) -> np.ndarray:
        """(2,) roll, pitch of the gravity part of the specific force (measurement minus the Va-terms of h)."""
        p, q, r = omega
        c = va if comp else 0.0
        st, ct = math.sin(theta_guess), math.cos(theta_guess)
        gx = y[0] - c * q * st
        gy = y[1] - c * (r * ct - p * st)
        gz = y[2] + c * q * ct
        return np.array([math.atan2(-gy, -gz), math.atan2(gx, math.hypot(gy, gz))])

    def update_heading(self, reading: GpsReading | MagReading) -> bool:
        """Correct the heading with a GPS course or a magnetometer reading, whichever is the configured source.

        Returns True when the reading was used (a GPS fix below ``min_ground_speed_mps``
        or a reading of the other source is ignored).
        """
        if isinstance(reading, GpsReading):
            if self.heading_source != "gps_course" or reading.groundspeed_mps < self.config.min_ground_speed_mps:
                return False
            meas = float(reading.course_rad)
        elif isinstance(reading, MagReading):
            if self.heading_source != "magnetometer":
                return False
            meas = self.mag_heading_rad(reading)
        else:
            raise ValueError(f"update_heading takes a GpsReading or a MagReading, got {type(reading).__name__}")  # noqa: TRY004 (project rule: bad input is a ValueError)
        if not self.heading_valid:
            self._psi, self.heading_valid = meas, True
        else:
            self._psi = wrap_pi(self._psi + self.config.heading_gain * wrap_pi(meas - self._psi))
        return True

    def mag_heading_rad(self, reading: MagReading) -> float:
        """Tilt-compensated magnetic heading + declination: psi = D - atan2(m_l,y, m_l,x), m_l = R_y(theta)^T R_x(phi)^T m_b."""
        phi, theta = self._x
        m = np.asarray(reading.field_body_ut, float)
        cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
        # undo roll (R_x(phi)^T), then pitch (R_y(theta)^T), passive rotations of docs/frames.md
        my1 = cf * m[1] - sf * m[2]
        mz1 = sf * m[1] + cf * m[2]
        mx2 = ct * m[0] + st * mz1
        return wrap_pi(self._declination_rad - math.atan2(my1, mx2))

    def process_frame(self, frame: SensorFrame) -> None:
        """Feed one :class:`SensorFrame`: air data first (its airspeed is kept), then IMU, then heading readings."""
        if frame.air is not None:
            self._airspeed_mps = frame.air.airspeed_mps
        if frame.imu is not None:
            self.update_imu(frame.imu, self._airspeed_mps if self._airspeed_mps is not None else 0.0)
        for rd in (frame.gps, frame.mag):
            if rd is not None:
                self.update_heading(rd)
