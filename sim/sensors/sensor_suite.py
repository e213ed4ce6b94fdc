"""Onboard sensors simulated from the true aircraft state, each at its own rate.

Inputs are :class:`sim.vehicle.fdm.AircraftState` (or anything with the same
fields). Every sensor adds an :class:`ErrorProcess` (white noise, per-run bias,
Gauss-Markov drift, random walk) built from its config (:class:`SensorSuiteConfig`, made by
:func:`sim.world.build` from the scenario's ``telemetry.sensors.sensors``); defaults and sources
are in docs/sensors.md.

- rate gyros: omega_body + e, e in rad/s (configured in deg/s);
- accelerometers: specific force ``accel_body_mps2`` + e; the state's specific
  force already holds the centripetal acceleration of a turn, so in a level
  coordinated turn they read about (0, 0, -g / cos(phi));
- GPS: position truth + Gauss-Markov error (Beard & McLain 7.5), velocity truth
  + noise, ground course atan2(v_e, v_n) of the *measured* velocity;
- pitot: Va_meas = sqrt(max(0, Va^2 + 2 e_pa / rho)) (e in Pa of dynamic pressure);
- barometric altimeter: altitude + e (m);
- magnetometer (optional): m_b = R_v^b m_ned + e (microtesla),
  m_ned = F [cos I cos D, cos I sin D, sin I].

Scheduling: call :meth:`SensorSuite.sample` at the simulation rate; a sensor
takes a sample when its period has elapsed (phase kept on ``k / rate_hz``).
An :class:`ImuReading` is emitted when the gyros or the accelerometers sample,
an :class:`AirData` when the pitot or the baro samples; the sensor that is not
due holds its last value (zero-order hold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from localization.geometry import R_body_from_vehicle
from sim.sensors.error_processes import ErrorProcess, ErrorProcessConfig

DEG = math.pi / 180.0
_EPS_S = 1e-9

__all__ = [
    "AccelConfig",
    "AirData",
    "BaroConfig",
    "GpsReading",
    "GpsReceiverConfig",
    "GyroConfig",
    "ImuReading",
    "MagReading",
    "MagnetometerConfig",
    "PitotConfig",
    "SensorFrame",
    "SensorSuite",
    "SensorSuiteConfig",
    "earth_field_ned_ut",
]


@dataclass(frozen=True)
class GyroConfig:
    """3-axis rate gyros: sample rate, error in deg/s per axis."""

    rate_hz: float
    error_dps: ErrorProcessConfig


@dataclass(frozen=True)
class AccelConfig:
    """3-axis accelerometers (specific force): sample rate, error in m/s^2 per axis."""

    rate_hz: float
    error_mps2: ErrorProcessConfig


@dataclass(frozen=True)
class GpsReceiverConfig:
    """GPS receiver: fix rate, position error per axis (m), velocity error per axis (m/s), and where
    their Gauss-Markov parts start (``initial``: ``stationary`` N(0, sigma^2), or ``zero``)."""

    rate_hz: float
    horizontal_error_m: ErrorProcessConfig
    vertical_error_m: ErrorProcessConfig
    velocity_error_mps: ErrorProcessConfig
    initial: Literal["stationary", "zero"] = "stationary"


@dataclass(frozen=True)
class PitotConfig:
    """Differential-pressure airspeed: sample rate, error in Pa of dynamic pressure, the air density assumed."""

    rate_hz: float
    error_pa: ErrorProcessConfig
    air_density_kgpm3: float


@dataclass(frozen=True)
class BaroConfig:
    """Barometric altimeter zeroed at home: sample rate, error in m of altitude."""

    rate_hz: float
    error_m: ErrorProcessConfig


@dataclass(frozen=True)
class MagnetometerConfig:
    """Optional 3-axis magnetometer: the earth field (declination, inclination, strength) and its error (microtesla)."""

    enabled: bool
    rate_hz: float
    declination_deg: float
    inclination_deg: float
    field_ut: float
    error_ut: ErrorProcessConfig


@dataclass(frozen=True)
class SensorSuiteConfig:
    """Every onboard sensor (the scenario's ``telemetry.sensors.sensors``, made by :func:`sim.world.frozen_config`)."""

    gyro: GyroConfig
    accel: AccelConfig
    gps: GpsReceiverConfig
    pitot: PitotConfig
    baro: BaroConfig
    magnetometer: MagnetometerConfig


def _ro(a) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, slots=True)
class ImuReading:
    """Gyro and accelerometer sample: gyro_rps (3,) body p, q, r in rad/s; accel_mps2 (3,) specific force, body axes."""

    t_s: float
    gyro_rps: np.ndarray
    accel_mps2: np.ndarray


@dataclass(frozen=True, slots=True)
class GpsReading:
    """GPS fix: pos_ned_m (3,) home NED, vel_ned_mps (3,), course_rad ground course atan2(v_e, v_n) in (-pi, pi]."""

    t_s: float
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    course_rad: float

    @property
    def groundspeed_mps(self) -> float:
        return math.hypot(float(self.vel_ned_mps[0]), float(self.vel_ned_mps[1]))


@dataclass(frozen=True, slots=True)
class AirData:
    """Pitot airspeed (m/s, true airspeed for the configured density) and barometric altitude above home (m)."""

    t_s: float
    airspeed_mps: float
    baro_altitude_m: float


@dataclass(frozen=True, slots=True)
class MagReading:
    """Magnetometer sample: field_body_ut (3,) earth field + error in body axes, microtesla."""

    t_s: float
    field_body_ut: np.ndarray


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """Readings taken at one call of :meth:`SensorSuite.sample`; None for a sensor not due."""

    t_s: float
    imu: ImuReading | None = None
    gps: GpsReading | None = None
    air: AirData | None = None
    mag: MagReading | None = None


def earth_field_ned_ut(mag: MagnetometerConfig) -> np.ndarray:
    """(3,) earth field in NED, microtesla: F [cos I cos D, cos I sin D, sin I]."""
    d, i = mag.declination_deg * DEG, mag.inclination_deg * DEG
    return mag.field_ut * np.array([math.cos(i) * math.cos(d), math.cos(i) * math.sin(d), math.sin(i)])


class _Schedule:
    """Sample instants k / rate_hz, k = 0, 1, ...; ``due(t)`` consumes every instant <= t."""

    def __init__(self, rate_hz: float):
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.period_s = 1.0 / float(rate_hz)
        self._k_next: int | None = None

    def due(self, t_s: float) -> bool:
        if self._k_next is None:
            self._k_next = math.floor(t_s / self.period_s + _EPS_S) + 1
            return True
        if t_s + _EPS_S >= self._k_next * self.period_s:
            self._k_next = math.floor(t_s / self.period_s + _EPS_S) + 1
            return True
        return False


class SensorSuite:
    """All onboard sensors of ``config``, drawing from ``rng`` (a numpy Generator).

    The per-run biases and Gauss-Markov initial states are drawn here, in a fixed
    order (gyro, accel, GPS horizontal, vertical, velocity, pitot, baro, magnetometer),
    whatever is enabled. Individual sensors: :meth:`gyro`, :meth:`accel`,
    :meth:`gps`, :meth:`airspeed`, :meth:`baro`, :meth:`mag` sample on demand.
    """

    def __init__(self, config: SensorSuiteConfig, rng: np.random.Generator):
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator (numpy.random.default_rng(seed))")  # noqa: TRY004 (project rule: bad input is a ValueError)
        self.config = c = config
        self._gyro_err = ErrorProcess.from_config(c.gyro.error_dps, 3, rng, scale=DEG)
        self._accel_err = ErrorProcess.from_config(c.accel.error_mps2, 3, rng)
        g0 = c.gps.initial  # the receiver's Gauss-Markov parts: stationary (default) or from zero
        self._gps_h_err = ErrorProcess.from_config(c.gps.horizontal_error_m, 2, rng, gm_initial=g0)
        self._gps_v_err = ErrorProcess.from_config(c.gps.vertical_error_m, 1, rng, gm_initial=g0)
        self._gps_vel_err = ErrorProcess.from_config(c.gps.velocity_error_mps, 3, rng, gm_initial=g0)
        self._pitot_err = ErrorProcess.from_config(c.pitot.error_pa, 1, rng)
        self._baro_err = ErrorProcess.from_config(c.baro.error_m, 1, rng)
        self._mag_err = ErrorProcess.from_config(c.magnetometer.error_ut, 3, rng)
        self.mag_field_ned_ut = earth_field_ned_ut(c.magnetometer)
        self._sched = {name: _Schedule(getattr(c, name).rate_hz) for name in ("gyro", "accel", "gps", "pitot", "baro", "magnetometer")}
        self._last_gyro: np.ndarray | None = None
        self._last_accel: np.ndarray | None = None
        self._last_airspeed: float | None = None
        self._last_baro: float | None = None

    def gps_horizontal_errors_before_first(self, lags_s, rng: np.random.Generator) -> np.ndarray:
        """(n, 2) the GPS's north/east error ``lags_s`` (n,) s before its first fix, the same process run
        backward (:meth:`ErrorProcess.before_first`), drawn from ``rng``."""
        return self._gps_h_err.before_first(lags_s, rng)

    # --- single sensors -----------------------------------------------------------

    def gyro(self, state) -> np.ndarray:
        """(3,) measured body rates, rad/s."""
        return np.asarray(state.omega_body_rps, float) + self._gyro_err.sample(state.t_s)

    def accel(self, state) -> np.ndarray:
        """(3,) measured specific force in body axes, m/s^2."""
        return np.asarray(state.accel_body_mps2, float) + self._accel_err.sample(state.t_s)

    def gps(self, state) -> GpsReading:
        t = float(state.t_s)
        pos = np.asarray(state.pos_ned_m, float) + np.concatenate([self._gps_h_err.sample(t), self._gps_v_err.sample(t)])
        vel = np.asarray(state.vel_ned_mps, float) + self._gps_vel_err.sample(t)
        return GpsReading(t_s=t, pos_ned_m=_ro(pos), vel_ned_mps=_ro(vel), course_rad=math.atan2(vel[1], vel[0]))

    def airspeed(self, state) -> float:
        """Pitot airspeed, m/s: sqrt(max(0, Va^2 + 2 e_pa / rho))."""
        e_pa = float(self._pitot_err.sample(state.t_s)[0])
        va2 = float(state.airspeed_mps) ** 2 + 2.0 * e_pa / self.config.pitot.air_density_kgpm3  # q = rho Va^2 / 2
        return math.sqrt(max(0.0, va2))

    def baro(self, state) -> float:
        """Barometric altitude above home, m."""
        return float(state.altitude_m) + float(self._baro_err.sample(state.t_s)[0])

    def mag(self, state) -> MagReading:
        e = np.asarray(state.euler_rad, float)
        r_bv = R_body_from_vehicle(e[0], e[1], e[2])[0]
        m_b = r_bv @ self.mag_field_ned_ut + self._mag_err.sample(state.t_s)  # m_b = R_v^b m_ned + e
        return MagReading(t_s=float(state.t_s), field_body_ut=_ro(m_b))

    # --- scheduled suite ----------------------------------------------------------

    def sample(self, state) -> SensorFrame:
        """Every reading due at ``state.t_s`` (call at the simulation rate, times non-decreasing)."""
        t = float(state.t_s)
        s = self._sched
        imu = air = gps = mag = None
        g_due, a_due = s["gyro"].due(t), s["accel"].due(t)
        if g_due:
            self._last_gyro = self.gyro(state)
        if a_due:
            self._last_accel = self.accel(state)
        if (g_due or a_due) and self._last_gyro is not None and self._last_accel is not None:
            imu = ImuReading(t_s=t, gyro_rps=_ro(self._last_gyro), accel_mps2=_ro(self._last_accel))
        p_due, b_due = s["pitot"].due(t), s["baro"].due(t)
        if p_due:
            self._last_airspeed = self.airspeed(state)
        if b_due:
            self._last_baro = self.baro(state)
        if (p_due or b_due) and self._last_airspeed is not None and self._last_baro is not None:
            air = AirData(t_s=t, airspeed_mps=self._last_airspeed, baro_altitude_m=self._last_baro)
        if s["gps"].due(t):
            gps = self.gps(state)
        if self.config.magnetometer.enabled and s["magnetometer"].due(t):
            mag = self.mag(state)
        return SensorFrame(t_s=t, imu=imu, gps=gps, air=air, mag=mag)
