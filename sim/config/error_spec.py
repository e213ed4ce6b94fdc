"""Pydantic schema of sensor error processes, the sensor suite and the onboard attitude estimator.

Every default value, its source and a plausible range are in docs/sensors.md.
Units are in the field names: an ``ErrorProcessSpec`` has no unit of its own;
it takes the unit of the field holding it (``error_dps`` -> deg/s, the random
walk then in deg/s per sqrt(s)). White sigmas are per sample at the sensor's
``rate_hz`` (a datasheet noise density N in unit/sqrt(Hz) gives
N * sqrt(noise bandwidth in Hz)).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from sim.config.gauss_markov import gauss_markov_driving_sigma, gauss_markov_from_driving  # noqa: F401 (re-exported)
from sim.config.schema_base import Strict

G_MPS2 = 9.80665


class GaussMarkovSpec(Strict):
    """First-order Gauss-Markov process: stationary std ``sigma`` (0 = off) and time constant ``tau_s``."""

    sigma: float = Field(0.0, ge=0, description="stationary 1-sigma, unit of the parent field")
    tau_s: float = Field(1.0, gt=0, description="correlation time constant, s")


class ErrorProcessSpec(Strict):
    """White + per-run bias + Gauss-Markov + random walk; every part defaults to 0 (off).

    Beard & McLain's GPS recursion nu[n+1] = exp(-k Ts) nu[n] + eta is a
    Gauss-Markov part with ``sigma, tau_s = gauss_markov_from_driving(sigma_eta, k, Ts)``.
    """

    white_sigma: float = Field(0.0, ge=0, description="1-sigma per sample")
    bias_sigma: float = Field(0.0, ge=0, description="1-sigma of the constant drawn once per run")
    gauss_markov: GaussMarkovSpec = GaussMarkovSpec()
    random_walk_sigma_per_sqrt_s: float = Field(0.0, ge=0, description="std growth per sqrt(s)")


def _gm(sigma: float, tau_s: float) -> GaussMarkovSpec:
    return GaussMarkovSpec(sigma=sigma, tau_s=tau_s)


# Beard & McLain (2012) sec. 7.5: k = 1/1100 s^-1, Ts = 1 s, eta 0.21 m (N, E), 0.40 m (D).
_GPS_H_SIGMA_M, _GPS_TAU_S = gauss_markov_from_driving(0.21, 1.0 / 1100.0, 1.0)
_GPS_V_SIGMA_M, _ = gauss_markov_from_driving(0.40, 1.0 / 1100.0, 1.0)
_GPS_INITIAL = (
    "where the receiver's Gauss-Markov errors start at the first fix: stationary, drawn from N(0, sigma^2) "
    "(a receiver that has been on for longer than tau, as one is by launch); zero, from 0 (Beard & McLain's "
    "simulator; the error then grows as sigma sqrt(1 - exp(-2 t / tau)): averaged over a 240 s flight with "
    "tau 1100 s, 0.35 sigma RMS per axis against 0.96 sigma from stationary). docs/sensors.md"
)


class GyroSpec(Strict):
    """3-axis rate gyros (ADXRS150/300 class); errors in deg/s per axis."""

    rate_hz: float = Field(100.0, gt=0, le=2000)
    error_dps: ErrorProcessSpec = ErrorProcessSpec(white_sigma=0.5, bias_sigma=0.1, gauss_markov=_gm(0.05, 300.0))


class AccelSpec(Strict):
    """3-axis accelerometers (ADXL202 class) reading specific force; errors in m/s^2 per axis."""

    rate_hz: float = Field(100.0, gt=0, le=2000)
    error_mps2: ErrorProcessSpec = ErrorProcessSpec(
        white_sigma=0.0025 * G_MPS2, bias_sigma=0.01 * G_MPS2, gauss_markov=_gm(0.005 * G_MPS2, 600.0)
    )


class GpsSpec(Strict):
    """GPS receiver (u-blox / Furuno class, 1 Hz): position error per axis, velocity noise; course from velocity."""

    rate_hz: float = Field(1.0, gt=0, le=20)
    horizontal_error_m: ErrorProcessSpec = ErrorProcessSpec(gauss_markov=_gm(_GPS_H_SIGMA_M, _GPS_TAU_S))
    vertical_error_m: ErrorProcessSpec = ErrorProcessSpec(gauss_markov=_gm(_GPS_V_SIGMA_M, _GPS_TAU_S))
    velocity_error_mps: ErrorProcessSpec = ErrorProcessSpec(white_sigma=0.05)
    initial: Literal["stationary", "zero"] = Field("stationary", description=_GPS_INITIAL)


class PitotSpec(Strict):
    """Differential-pressure airspeed (MPXV5004DP class): error in Pa of dynamic pressure.

    Reading: Va_meas = sqrt(max(0, Va^2 + 2 e / rho)) with ``air_density_kgpm3`` rho.
    """

    rate_hz: float = Field(20.0, gt=0, le=1000)
    error_pa: ErrorProcessSpec = ErrorProcessSpec(white_sigma=2.0, bias_sigma=5.0, gauss_markov=_gm(3.0, 600.0))
    air_density_kgpm3: float = Field(1.07, gt=0, le=1.5, description="ISA at 1387 m (BYU field)")


class BaroSpec(Strict):
    """Absolute-pressure altimeter (MPX4115A class) zeroed at home: error in m of altitude."""

    rate_hz: float = Field(20.0, gt=0, le=1000)
    error_m: ErrorProcessSpec = ErrorProcessSpec(white_sigma=1.0, bias_sigma=2.0, gauss_markov=_gm(3.0, 600.0))


class MagnetometerSpec(Strict):
    """Optional 3-axis magnetometer (Honeywell HMC100x/HMC2003 class): earth field + error in microtesla.

    Earth field in NED: F [cos I cos D, cos I sin D, sin I] (D declination east of
    north, I inclination, down positive); defaults: Provo, UT, about 2005 (WMM2005).
    """

    enabled: bool = False
    rate_hz: float = Field(50.0, gt=0, le=1000)
    declination_deg: float = Field(12.0, ge=-180, le=180)
    inclination_deg: float = Field(65.8, ge=-90, le=90)
    field_ut: float = Field(52.0, gt=0, le=70)
    error_ut: ErrorProcessSpec = ErrorProcessSpec(white_sigma=0.1, bias_sigma=0.4)


class SensorSuiteSpec(Strict):
    """Every onboard sensor; each samples the true state at its own rate."""

    gyro: GyroSpec = GyroSpec()
    accel: AccelSpec = AccelSpec()
    gps: GpsSpec = GpsSpec()
    pitot: PitotSpec = PitotSpec()
    baro: BaroSpec = BaroSpec()
    magnetometer: MagnetometerSpec = MagnetometerSpec()


class AttitudeEstimatorSpec(Strict):
    """Onboard roll/pitch/heading estimator (Beard & McLain ch. 8).

    ``method`` "ekf": continuous-discrete EKF on (phi, theta), gyro propagation,
    accelerometer update with model (8.23); process noise ``process_noise_deg_per_sqrt_s``
    (continuous, per axis), measurement noise ``accel_noise_mps2`` (per axis;
    larger than the sensor noise to cover unmodelled accelerations).
    ``method`` "complementary": first-order blend of gyro propagation and the
    accelerometer's gravity angles with time constant ``complementary_time_constant_s``.
    ``centripetal_compensation``: model the accelerometer as gravity plus
    Va x omega (eq. 8.23) instead of gravity only.
    Heading: propagated with the gyros, corrected by each heading measurement
    with ``heading_gain`` (1 = take the measurement); from the magnetometer
    when one is enabled, else the GPS course when ground speed >= ``min_ground_speed_mps``.
    """

    method: Literal["ekf", "complementary"] = "ekf"
    centripetal_compensation: bool = True
    process_noise_deg_per_sqrt_s: float = Field(0.2, gt=0)
    accel_noise_mps2: float = Field(0.5, gt=0)
    complementary_time_constant_s: float = Field(2.0, gt=0)
    heading_gain: float = Field(1.0, gt=0, le=1)
    min_ground_speed_mps: float = Field(3.0, ge=0)
    initial_std_deg: float = Field(10.0, gt=0, description="EKF initial 1-sigma of roll and pitch")


# --- telemetry models built on the sensors / on error processes ------------------------


class SensorTelemetrySpec(Strict):
    """Telemetry as the autopilot computes it (:class:`sim.sensors.sensor_telemetry.SensorTelemetry`).

    The sensor suite samples the true state at every FDM step, the attitude
    estimator runs on its IMU samples; each telemetry record carries the last
    GPS fix (predicted to first order between fixes when ``gps_predict``), the
    baro altitude, the estimator's roll and pitch, and a heading from
    ``heading``: ``estimator`` (its gyro-propagated heading, corrected by the
    magnetometer if enabled, else by the GPS course), ``gps_course`` (the last
    fix's course, predicted with the measured yaw rate, as the thesis did) or
    ``magnetometer`` (tilt-compensated with the estimated roll and pitch; needs
    ``sensors.magnetometer.enabled``).
    """

    sensors: SensorSuiteSpec = SensorSuiteSpec()
    attitude_estimator: AttitudeEstimatorSpec = AttitudeEstimatorSpec()
    heading: Literal["gps_course", "magnetometer", "estimator"] = "estimator"
    gps_predict: bool = Field(True, description="first-order prediction between fixes (thesis 1.3.1)")

    @model_validator(mode="after")
    def _mag_needed(self):
        if self.heading == "magnetometer" and not self.sensors.magnetometer.enabled:
            raise ValueError("heading: magnetometer needs sensors.magnetometer.enabled: true (or choose heading: estimator / gps_course)")
        return self


class ProcessGpsSpec(Strict):
    """GPS of :class:`ProcessTelemetrySpec`: errors drawn at each fix, per axis, in m (velocity in m/s)."""

    rate_hz: float = Field(1.0, ge=0.2, le=20)
    north_error_m: ErrorProcessSpec = ErrorProcessSpec()
    east_error_m: ErrorProcessSpec = ErrorProcessSpec()
    velocity_error_mps: ErrorProcessSpec = ErrorProcessSpec()  # north and east, each its own process
    predict: bool = Field(True, description="first-order prediction between fixes (thesis 1.3.1)")
    initial: Literal["stationary", "zero"] = Field("stationary", description=_GPS_INITIAL)


class AttitudeAxesSpec(Strict):
    """One error process per attitude axis, in degrees."""

    roll_error_deg: ErrorProcessSpec = ErrorProcessSpec()
    pitch_error_deg: ErrorProcessSpec = ErrorProcessSpec()
    heading_error_deg: ErrorProcessSpec = ErrorProcessSpec()


class ProcessAttitudeSpec(Strict):
    """Static processes, and optionally others for turns / accelerations (``dynamic``; null = static always).

    Both sets are sampled at every record (so the regime never shifts the random
    stream and each Gauss-Markov / random-walk part evolves continuously); the
    record reports the set of the current regime.
    """

    static: AttitudeAxesSpec = AttitudeAxesSpec()
    dynamic: AttitudeAxesSpec | None = None
    dynamic_roll_rate_dps: float = Field(15.0, gt=0, description="|p| above this counts as dynamic")
    dynamic_accel_g: float = Field(0.25, gt=0, description="|specific force - 1 g| above this is dynamic")


class ProcessTelemetrySpec(Strict):
    """The drawn telemetry model with every source an :class:`ErrorProcessSpec`
    (:class:`sim.sensors.sensor_telemetry.ProcessTelemetry`).

    Table 4.1 (white + bias per source, static/dynamic attitude) is one instance:
    :meth:`from_table_4_1` of a scenario ``telemetry`` section.
    """

    gps: ProcessGpsSpec = ProcessGpsSpec()
    baro_altitude_error_m: ErrorProcessSpec = ErrorProcessSpec()
    attitude: ProcessAttitudeSpec = ProcessAttitudeSpec()
    heading_source: Literal["true", "ahrs", "gps_course"] = "ahrs"
    airspeed_error_mps: ErrorProcessSpec = Field(
        ErrorProcessSpec(),
        description="the pitot's airspeed error, m/s (for localization.wind: estimate); drawn from the air-data "
        "stream, so it changes no other draw",
    )
    airspeed_scale_error: float = Field(0.0, ge=-0.5, le=0.5, description="the pitot reads (1 + this) Va plus its error")

    @field_validator("heading_source", mode="before")
    @classmethod
    def _yaml_true(cls, v):
        return "true" if v is True else v  # bare `true` in YAML is a boolean

    @classmethod
    def from_table_4_1(cls, tel) -> ProcessTelemetrySpec:
        """The same error model as :class:`sim.sensors.telemetry.TelemetryModel` for the scenario
        ``telemetry`` section ``tel`` (noise_sigma -> white_sigma, bias_sigma -> bias_sigma), the
        GPS velocity (``gps.velocity_mps``) and the pitot (``airspeed_mps``) included."""

        def ep(src) -> ErrorProcessSpec:
            return ErrorProcessSpec(white_sigma=src.noise_sigma, bias_sigma=src.bias_sigma)

        def axes(src) -> AttitudeAxesSpec:
            return AttitudeAxesSpec(roll_error_deg=ep(src), pitch_error_deg=ep(src), heading_error_deg=ep(src))

        a = tel.attitude
        return cls(
            gps=ProcessGpsSpec(rate_hz=tel.gps.rate_hz, north_error_m=ep(tel.gps.horizontal_m),
                               east_error_m=ep(tel.gps.horizontal_m), velocity_error_mps=ep(tel.gps.velocity_mps),
                               predict=tel.gps.predict),
            baro_altitude_error_m=ep(tel.baro_altitude_m),
            attitude=ProcessAttitudeSpec(static=axes(a.static_deg), dynamic=axes(a.dynamic_deg),
                                         dynamic_roll_rate_dps=a.dynamic_roll_rate_dps, dynamic_accel_g=a.dynamic_accel_g),
            heading_source=tel.heading_source,
            airspeed_error_mps=ep(tel.airspeed_mps), airspeed_scale_error=tel.airspeed_mps.scale_error,
        )  # aligned by hand # fmt: skip


__all__ = [
    "AccelSpec",
    "AttitudeAxesSpec",
    "AttitudeEstimatorSpec",
    "BaroSpec",
    "ErrorProcessSpec",
    "GaussMarkovSpec",
    "GpsSpec",
    "GyroSpec",
    "MagnetometerSpec",
    "PitotSpec",
    "ProcessAttitudeSpec",
    "ProcessGpsSpec",
    "ProcessTelemetrySpec",
    "SensorSuiteSpec",
    "SensorTelemetrySpec",
]
