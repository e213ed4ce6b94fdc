"""Telemetry sources beyond Table 4.1: drop-in TelemetrySource components.

Both produce :class:`sim.sensors.telemetry.TelemetryRecord`, so the video link
and the ground station are unchanged.

- :class:`ProcessTelemetry`: the drawn model generalised. Every source (GPS
  north, east, GPS velocity north/east, baro altitude, roll, pitch, heading;
  static and optionally dynamic attitude sets) is an
  :class:`~sim.sensors.error_processes.ErrorProcess` (white + bias +
  Gauss-Markov + random walk). GPS errors are drawn at each fix, the others at
  each record. ``sim.world.process_telemetry_config(scn.telemetry)`` without a
  ``telemetry.process`` section is the Table 4.1 model of
  :class:`~sim.sensors.telemetry.TelemetryModel` (same distributions, not the
  same random draws).
- :class:`SensorTelemetry`: telemetry as the autopilot computes it: the
  :class:`~sim.sensors.sensor_suite.SensorSuite` sampled at EVERY FDM step
  (:meth:`SensorTelemetry.step`), its IMU samples driving the
  :class:`~sim.sensors.attitude_estimator.AttitudeEstimator`; each record
  (:meth:`SensorTelemetry.sample`, at the telemetry rate) carries the last GPS
  fix predicted to first order between fixes, the baro altitude, the
  estimator's roll and pitch, a heading from the configured source, and the
  commanded gimbal angles.

Both records carry the air data of the wind triangle (``localization.wind: estimate``): the
fix's ground velocity, time and position (``gps_vel_ne_mps``, ``gps_fix_t_s``, ``gps_fix_ne_m``)
and the pitot's airspeed (``airspeed_mps``: the sensor suite's pitot; for the process model
``(1 + airspeed_scale_error) Va`` plus its ``airspeed_error_mps`` process, drawn from the
air-data stream, which this model uses for nothing else).

GPS outages (``gps_outage``: a :class:`sim.sensors.faults.GpsOutage`, or
anything with ``gps_blocked(t_s) -> bool`` and ``dead_reckoning(t_s, err_m)``)
are built in: inside an outage no fix is used, and the first-order prediction
simply continues from the last fix with its velocity (dead reckoning); the
estimator gets no GPS course meanwhile.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from localization.geometry import wrap_pi
from sim.sensors.attitude_estimator import AttitudeEstimator, AttitudeEstimatorConfig
from sim.sensors.error_processes import ErrorProcess, ErrorProcessConfig
from sim.sensors.sensor_suite import GpsReading, SensorSuite, SensorSuiteConfig
from sim.sensors.telemetry import TelemetryRecord

G_MPS2 = 9.80665
DEG = math.pi / 180.0

__all__ = [
    "AttitudeAxesConfig",
    "ProcessAttitudeConfig",
    "ProcessGpsConfig",
    "ProcessTelemetry",
    "ProcessTelemetryConfig",
    "SensorTelemetry",
    "SensorTelemetryConfig",
]


@dataclass(frozen=True)
class ProcessGpsConfig:
    """GPS of :class:`ProcessTelemetryConfig`: fix rate, errors per axis drawn at each fix (m; velocity m/s)."""

    rate_hz: float
    north_error_m: ErrorProcessConfig
    east_error_m: ErrorProcessConfig
    velocity_error_mps: ErrorProcessConfig  # north and east, each its own process
    predict: bool  # first-order prediction between fixes
    initial: Literal["stationary", "zero"] = "stationary"  # where the Gauss-Markov parts start


@dataclass(frozen=True)
class AttitudeAxesConfig:
    """One error process per attitude axis, in degrees."""

    roll_error_deg: ErrorProcessConfig
    pitch_error_deg: ErrorProcessConfig
    heading_error_deg: ErrorProcessConfig


@dataclass(frozen=True)
class ProcessAttitudeConfig:
    """Static processes, and optionally others for turns / accelerations (``dynamic``; None = static always)."""

    static: AttitudeAxesConfig
    dynamic: AttitudeAxesConfig | None
    dynamic_roll_rate_dps: float  # |p| above this counts as dynamic
    dynamic_accel_g: float  # |specific force - 1 g| above this is dynamic


@dataclass(frozen=True)
class ProcessTelemetryConfig:
    """What :class:`ProcessTelemetry` reads (the scenario's ``telemetry.process``, or its Table 4.1
    keys as one: :func:`sim.world.process_telemetry_config`)."""

    gps: ProcessGpsConfig
    baro_altitude_error_m: ErrorProcessConfig
    attitude: ProcessAttitudeConfig
    heading_source: Literal["true", "ahrs", "gps_course"]
    airspeed_error_mps: ErrorProcessConfig  # the pitot: (1 + airspeed_scale_error) Va + this error
    airspeed_scale_error: float


@dataclass(frozen=True)
class SensorTelemetryConfig:
    """What :meth:`SensorTelemetry.from_config` reads (the scenario's ``telemetry.sensors``, made by
    :func:`sim.world.frozen_config`)."""

    sensors: SensorSuiteConfig
    attitude_estimator: AttitudeEstimatorConfig
    heading: Literal["gps_course", "magnetometer", "estimator"]
    gps_predict: bool  # first-order prediction between fixes


def _psi_dot(phi: float, theta: float, q: float, r: float) -> float:
    """Heading rate from body rates: (q sin(phi) + r cos(phi)) / cos(theta)."""
    return (q * math.sin(phi) + r * math.cos(phi)) / max(math.cos(theta), 1e-3)


def _is_dynamic(p_rps: float, accel_body_mps2, roll_rate_dps: float, accel_g: float) -> bool:
    load_dev_g = 0.0 if accel_body_mps2 is None else abs(float(np.linalg.norm(accel_body_mps2)) / G_MPS2 - 1.0)
    return abs(p_rps) / DEG > roll_rate_dps or load_dev_g > accel_g


class ProcessTelemetry:
    """Drawn telemetry with every source an :class:`ErrorProcess`. Call ``sample`` at the telemetry rate.

    ``state`` needs ``t_s, pos_ned_m, vel_ned_mps, euler_rad, omega_body_rps``
    and optionally ``accel_body_mps2``. Processes are built from ``rng`` in a
    fixed order: GPS north, east, velocity (2), baro, static roll, pitch,
    heading, dynamic roll, pitch, heading (the dynamic set always, a copy of
    the static config when ``attitude.dynamic`` is None); the pitot's error from ``rng_air``.
    """

    wants_every_state = False  # its processes are advanced per record

    def step(self, state) -> None:
        pass

    def __init__(
        self, config: ProcessTelemetryConfig, rng: np.random.Generator, gps_outage=None, rng_air: np.random.Generator | None = None
    ):
        self.config = config
        # the pitot's error from the air-data stream (as Table 4.1's model draws it), so that the
        # processes drawn from ``rng`` (and every result without it) are unchanged
        self._airspeed = ErrorProcess.from_config(config.airspeed_error_mps, 1, np.random.default_rng(0) if rng_air is None else rng_air)
        self.gps_outage = gps_outage
        g, a = config.gps, config.attitude
        self._north = ErrorProcess.from_config(g.north_error_m, 1, rng, gm_initial=g.initial)
        self._east = ErrorProcess.from_config(g.east_error_m, 1, rng, gm_initial=g.initial)
        self._vel = ErrorProcess.from_config(g.velocity_error_mps, 2, rng, gm_initial=g.initial)
        self._baro = ErrorProcess.from_config(config.baro_altitude_error_m, 1, rng)
        dyn = a.dynamic if a.dynamic is not None else a.static
        self._att = {
            regime: [ErrorProcess.from_config(getattr(axes, k), 1, rng, scale=DEG)
                     for k in ("roll_error_deg", "pitch_error_deg", "heading_error_deg")]
            for regime, axes in (("static", a.static), ("dynamic", dyn))
        }  # aligned by hand # fmt: skip
        self._fix_t_s: float | None = None  # last fix used
        self._due_t_s: float | None = None  # last fix the receiver made (used or lost)
        self._fix_ne_m = np.zeros(2)
        self._fix_vel_ne_mps = np.zeros(2)
        self._fix_course_rad = 0.0
        self.fixes = 0

    @classmethod
    def from_config(
        cls,
        config: ProcessTelemetryConfig,
        rng: np.random.Generator,
        rate_hz: float | None = None,
        gps_outage=None,
        rng_air: np.random.Generator | None = None,
    ) -> ProcessTelemetry:
        """``rate_hz`` (the telemetry rate) is accepted for symmetry with :class:`SensorTelemetry`;
        this model samples its processes at the call times, whatever the rate. ``rng_air``: the
        pitot's error stream (default: a Generator seeded 0)."""
        return cls(config, rng, gps_outage=gps_outage, rng_air=rng_air)

    @property
    def last_fix_velocity_ne_mps(self) -> np.ndarray:
        return self._fix_vel_ne_mps.copy()

    @property
    def gps_rate_hz(self) -> float:
        return float(self.config.gps.rate_hz)

    def gps_errors_before_first_fix_ne_m(self, lags_s, rng: np.random.Generator) -> np.ndarray:
        """(n, 2) the north/east error ``lags_s`` (n,) s before the first fix: each axis's process run
        backward (:meth:`ErrorProcess.before_first`), drawn from ``rng`` (north first, then east)."""
        return np.column_stack([self._north.before_first(lags_s, rng)[:, 0], self._east.before_first(lags_s, rng)[:, 0]])

    def _fix_due(self, t: float) -> bool:
        return self._due_t_s is None or t - self._due_t_s >= 1.0 / self.config.gps.rate_hz - 1e-9

    def _take_fix(self, state, t: float) -> None:
        self._due_t_s = t  # the receiver's schedule goes on through an outage
        err = np.array([self._north.sample(t)[0], self._east.sample(t)[0]])
        vel = np.asarray(state.vel_ned_mps[:2], float) + self._vel.sample(t)
        if self._fix_t_s is not None and self.gps_outage is not None and self.gps_outage.gps_blocked(t):
            return  # no fix: keep predicting from the last one (the draws above keep the stream)
        self._fix_t_s = t
        self._fix_ne_m = np.asarray(state.pos_ned_m[:2], float) + err
        self._fix_vel_ne_mps = vel
        self._fix_course_rad = math.atan2(vel[1], vel[0])
        self.fixes += 1

    def sample(self, state, gimbal_cmd_rad) -> TelemetryRecord:
        t = float(state.t_s)
        if self._fix_due(t):
            self._take_fix(state, t)
        dt = t - self._fix_t_s
        phi, theta = float(state.euler_rad[0]), float(state.euler_rad[1])
        if self.config.gps.predict:
            ne = self._fix_ne_m + self._fix_vel_ne_mps * dt
            psi_dot = _psi_dot(phi, theta, float(state.omega_body_rps[1]), float(state.omega_body_rps[2]))
            course = wrap_pi(self._fix_course_rad + psi_dot * dt)
        else:
            ne, course = self._fix_ne_m.copy(), self._fix_course_rad
        if self.gps_outage is not None and self.gps_outage.active(t):
            self.gps_outage.dead_reckoning(t, float(np.hypot(*(ne - np.asarray(state.pos_ned_m[:2], float)))))
        altitude = -float(state.pos_ned_m[2]) + float(self._baro.sample(t)[0])
        a = self.config.attitude
        dynamic = _is_dynamic(
            float(state.omega_body_rps[0]), getattr(state, "accel_body_mps2", None), a.dynamic_roll_rate_dps, a.dynamic_accel_g
        )
        errs = {k: np.array([p.sample(t)[0] for p in procs]) for k, procs in self._att.items()}
        va = float(getattr(state, "airspeed_mps", math.nan))
        airspeed = (1.0 + self.config.airspeed_scale_error) * va + float(self._airspeed.sample(t)[0])
        att_err = errs["dynamic" if dynamic else "static"]
        true_att = np.asarray(state.euler_rad, float)
        heading = {
            "true": lambda: true_att[2],
            "ahrs": lambda: true_att[2] + att_err[2],
            "gps_course": lambda: course,
        }[self.config.heading_source]()
        return TelemetryRecord(
            t_s=t,
            pos_ned_m=np.array([ne[0], ne[1], -altitude]),
            att_rad=np.array([true_att[0] + att_err[0], true_att[1] + att_err[1], wrap_pi(float(heading))]),
            gimbal_rad=np.asarray(gimbal_cmd_rad, float).copy(),
            course_rad=course,
            dynamic=dynamic,
            airspeed_mps=airspeed,
            gps_vel_ne_mps=self._fix_vel_ne_mps.copy(),
            gps_fix_t_s=float(self._fix_t_s),
            gps_fix_ne_m=self._fix_ne_m.copy(),
        )


class SensorTelemetry:
    """Telemetry from the onboard sensors and attitude estimator.

    Call :meth:`step` with the true state after EVERY FDM step (the IMU and the
    estimator run at the sensor rates), and :meth:`sample` at the telemetry
    rate. If ``sample`` gets a state newer than the last ``step``, it steps
    first (and counts it in ``steps_from_sample``): the model then still works
    without the per-step call, but its IMU runs at the telemetry rate only.

    The heading source (``heading``): ``estimator``, ``gps_course`` (the last
    fix's course predicted with the measured, bias-corrected yaw rate and the
    estimated roll/pitch) or ``magnetometer`` (the estimator's tilt-compensated
    heading of the last magnetometer reading). ``dynamic`` in a record: the
    measured roll rate above 15 deg/s or the measured load factor off 1 g by
    more than 0.25 (the Table 4.1 model's default thresholds; informative only).
    """

    wants_every_state = True  # the IMU and the attitude estimator integrate every FDM state (step)

    DYNAMIC_ROLL_RATE_DPS = 15.0
    DYNAMIC_ACCEL_G = 0.25

    def __init__(
        self,
        suite: SensorSuite,
        estimator: AttitudeEstimator,
        *,
        heading: str = "estimator",
        gps_predict: bool = True,
        rate_hz: float = 10.0,
        gps_outage=None,
    ):
        if heading not in ("estimator", "gps_course", "magnetometer"):
            raise ValueError(f"heading must be estimator, gps_course or magnetometer, got {heading!r}")
        if heading == "magnetometer" and not suite.config.magnetometer.enabled:
            raise ValueError("heading 'magnetometer' needs an enabled magnetometer in the sensor suite")
        self.suite = suite
        self.estimator = estimator
        self.heading = heading
        self.gps_predict = bool(gps_predict)
        self.rate_hz = float(rate_hz)
        self.gps_outage = gps_outage
        self._t_step_s: float | None = None
        self._fix: GpsReading | None = None
        self._imu = None
        self._air = None
        self._mag = None
        self.steps = 0
        self.steps_from_sample = 0
        self.fixes = 0

    @classmethod
    def from_config(cls, config: SensorTelemetryConfig, rng: np.random.Generator, rate_hz: float, gps_outage=None) -> SensorTelemetry:
        """Sensors drawn from ``rng`` (SensorSuite order), the estimator of ``config.attitude_estimator``
        (heading from the magnetometer if the suite has one enabled); ``rate_hz`` the telemetry rate."""
        suite = SensorSuite(config.sensors, rng)
        est = AttitudeEstimator(config.attitude_estimator, magnetometer=config.sensors.magnetometer)
        return cls(suite, est, heading=config.heading, gps_predict=config.gps_predict, rate_hz=rate_hz, gps_outage=gps_outage)

    @property
    def last_fix_velocity_ne_mps(self) -> np.ndarray:
        return np.zeros(2) if self._fix is None else np.asarray(self._fix.vel_ned_mps[:2], float).copy()

    @property
    def gps_rate_hz(self) -> float:
        return float(self.suite.config.gps.rate_hz)

    def gps_errors_before_first_fix_ne_m(self, lags_s, rng: np.random.Generator) -> np.ndarray:
        """(n, 2) the receiver's horizontal error ``lags_s`` (n,) s before its first fix (its Gauss-Markov
        process run backward), drawn from ``rng``."""
        return self.suite.gps_horizontal_errors_before_first(lags_s, rng)

    def step(self, state) -> None:
        """One FDM step: every sensor due samples the true state; the estimator takes the readings."""
        t = float(state.t_s)
        if self._t_step_s is not None and t <= self._t_step_s + 1e-12:
            return  # this state was seen already
        self._t_step_s = t
        self.steps += 1
        frame = self.suite.sample(state)
        if frame.gps is not None and self._fix is not None and self.gps_outage is not None and self.gps_outage.gps_blocked(t):
            frame = dataclasses.replace(frame, gps=None)  # outage: the fix never arrives
        self.estimator.process_frame(frame)
        if frame.gps is not None:
            self._fix = frame.gps
            self.fixes += 1
        if frame.imu is not None:
            self._imu = frame.imu
        if frame.air is not None:
            self._air = frame.air
        if frame.mag is not None:
            self._mag = frame.mag

    def sample(self, state, gimbal_cmd_rad) -> TelemetryRecord:
        t = float(state.t_s)
        if self._t_step_s is None or t > self._t_step_s + 1e-12:
            self.step(state)
            self.steps_from_sample += 1
        est = self.estimator
        phi, theta, psi_est = (float(v) for v in est.attitude_rad)
        fix = self._fix
        dt = t - fix.t_s
        omega = np.asarray(self._imu.gyro_rps, float) - est.gyro_bias_rps if self._imu is not None else np.zeros(3)
        if self.gps_predict:
            ne = np.asarray(fix.pos_ned_m[:2], float) + np.asarray(fix.vel_ned_mps[:2], float) * dt
            course = wrap_pi(fix.course_rad + _psi_dot(phi, theta, omega[1], omega[2]) * dt)
        else:
            ne, course = np.asarray(fix.pos_ned_m[:2], float).copy(), float(fix.course_rad)
        if self.gps_outage is not None and self.gps_outage.active(t):
            self.gps_outage.dead_reckoning(t, float(np.hypot(*(ne - np.asarray(state.pos_ned_m[:2], float)))))
        if self.heading == "estimator":
            heading = psi_est
        elif self.heading == "gps_course":
            heading = course
        else:
            heading = est.mag_heading_rad(self._mag) if self._mag is not None else psi_est
        altitude = float(self._air.baro_altitude_m) if self._air is not None else -float(fix.pos_ned_m[2])
        accel = None if self._imu is None else self._imu.accel_mps2
        dynamic = _is_dynamic(float(omega[0]), accel, self.DYNAMIC_ROLL_RATE_DPS, self.DYNAMIC_ACCEL_G)
        return TelemetryRecord(
            t_s=t,
            pos_ned_m=np.array([ne[0], ne[1], -altitude]),
            att_rad=np.array([phi, theta, wrap_pi(heading)]),
            gimbal_rad=np.asarray(gimbal_cmd_rad, float).copy(),
            course_rad=course,
            dynamic=dynamic,
            # the air data of the wind triangle (localization.wind: estimate): the pitot's last reading
            # and the fix the position comes from
            airspeed_mps=float(self._air.airspeed_mps) if self._air is not None else math.nan,
            gps_vel_ne_mps=np.asarray(fix.vel_ned_mps[:2], float).copy(),
            gps_fix_t_s=float(fix.t_s),
            gps_fix_ne_m=np.asarray(fix.pos_ned_m[:2], float).copy(),
        )
