"""What the ground station receives: telemetry with the errors of thesis Table 4.1.

Each source is white noise plus a per-run constant bias, both drawn from the
run's ``numpy.random.Generator``. GPS fixes arrive at their own rate; in
between, position (and GPS-course heading) are predicted to first order
(thesis 1.3.1). Gimbal angles are reported as commanded: the servos have no
feedback (thesis 4.1).

Air data for the wind triangle: the pitot's airspeed (scale error, bias,
noise) and the fix's GPS ground velocity (bias, noise). Their errors come
from a second Generator (``rng_air``) so that the telemetry Generator's draw
order, and hence every older result, is unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from localization.geometry import wrap_pi

G_MPS2 = 9.80665


@dataclass(frozen=True)
class ErrorSourceConfig:
    """White noise (1 sigma) plus a per-run constant bias drawn once (1 sigma), in the unit of the field holding it."""

    noise_sigma: float
    bias_sigma: float


@dataclass(frozen=True)
class GpsErrorConfig:
    """The GPS fixes: rate, horizontal position error (m per axis), velocity error (m/s per axis), prediction."""

    rate_hz: float
    horizontal_m: ErrorSourceConfig
    velocity_mps: ErrorSourceConfig  # drawn from the air-data stream
    predict: bool  # first-order prediction between fixes


@dataclass(frozen=True)
class AttitudeErrorConfig:
    """Roll/pitch/yaw errors (deg), static and in turns or accelerations, and what counts as dynamic."""

    static_deg: ErrorSourceConfig
    dynamic_deg: ErrorSourceConfig
    dynamic_roll_rate_dps: float  # |p| above this counts as dynamic
    dynamic_accel_g: float  # |specific force - 1 g| above this is dynamic


@dataclass(frozen=True)
class AirspeedErrorConfig:
    """The pitot's reading, ``(1 + scale_error) * Va + bias + noise`` (m/s; drawn from the air-data stream)."""

    noise_sigma: float
    bias_sigma: float
    scale_error: float


@dataclass(frozen=True)
class TelemetryConfig:
    """What :class:`TelemetryModel` reads of the scenario's ``telemetry`` section (Table 4.1's keys;
    made by :func:`sim.world.build`, validated and documented by the schema)."""

    gps: GpsErrorConfig
    airspeed_mps: AirspeedErrorConfig
    baro_altitude_m: ErrorSourceConfig
    attitude: AttitudeErrorConfig
    heading_source: Literal["true", "ahrs", "gps_course"]


@dataclass(frozen=True)
class TelemetryRecord:
    """One telemetry sample as the ground station sees it (angles in rad, NED in m)."""

    t_s: float
    pos_ned_m: np.ndarray  # (3,) GPS north/east (+prediction), down = -baro altitude
    att_rad: np.ndarray  # (3,) roll, pitch, heading from the configured heading source
    gimbal_rad: np.ndarray  # (2,) commanded azimuth, elevation
    course_rad: float  # GPS ground course (predicted between fixes)
    dynamic: bool  # attitude error drawn from the dynamic (turn/acceleration) model
    airspeed_mps: float = math.nan  # pitot true airspeed, m/s (with its errors)
    gps_vel_ne_mps: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))  # (2,) ground velocity of the fix
    gps_fix_t_s: float = math.nan  # time of the GPS fix that position and velocity come from, s
    gps_fix_ne_m: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))  # (2,) that fix's position

    @property
    def altitude_m(self) -> float:
        return -float(self.pos_ned_m[2])


def _norm(v) -> float:
    """float(np.linalg.norm(v)): for a float64 vector that is sqrt(v.dot(v)), computed here without
    norm()'s dispatch (the same dot, the same correctly rounded sqrt)."""
    x = np.asarray(v)
    if x.dtype == np.float64 and x.ndim == 1:
        return math.sqrt(x.dot(x))
    return float(np.linalg.norm(x))


class TelemetryModel:
    """Turns true aircraft states into telemetry records. Call ``sample`` at the telemetry rate.

    ``state`` needs ``t_s``, ``pos_ned_m``, ``vel_ned_mps``, ``euler_rad``,
    ``omega_body_rps`` and optionally ``accel_body_mps2`` (specific force).
    """

    wants_every_state = False  # (Table 4.1 draws its errors per record: no per-step integration)

    def step(self, state) -> None:
        pass

    def __init__(self, cfg: TelemetryConfig, rng: np.random.Generator, rng_air: np.random.Generator | None = None):
        self.cfg = cfg
        self.rng = rng
        # Air-data errors (pitot, GPS velocity) from their own stream (default: a Generator seeded 0).
        self.rng_air = np.random.default_rng(0) if rng_air is None else rng_air
        self.airspeed_bias_mps = float(self.rng_air.normal(0.0, cfg.airspeed_mps.bias_sigma))
        self.gps_vel_bias_mps = self.rng_air.normal(0.0, cfg.gps.velocity_mps.bias_sigma, 2)
        deg = math.pi / 180.0
        a = cfg.attitude
        # Per-run constant biases, drawn once.
        self.gps_bias_m = rng.normal(0.0, cfg.gps.horizontal_m.bias_sigma, 2)
        self.baro_bias_m = float(rng.normal(0.0, cfg.baro_altitude_m.bias_sigma))
        self.att_bias_static_rad = rng.normal(0.0, a.static_deg.bias_sigma, 3) * deg
        self.att_bias_dynamic_rad = rng.normal(0.0, a.dynamic_deg.bias_sigma, 3) * deg
        self._fix_t_s: float | None = None
        self._fix_ne_m = np.zeros(2)
        self._fix_vel_ne_mps = np.zeros(2)
        self._fix_course_rad = 0.0

    @property
    def gps_rate_hz(self) -> float:
        return float(self.cfg.gps.rate_hz)

    def gps_errors_before_first_fix_ne_m(self, lags_s, rng: np.random.Generator) -> np.ndarray:
        """(n, 2) the horizontal error this receiver would have had ``lags_s`` (n,) s before its first fix
        (the GPS survey of the target, :mod:`sim.harness.scoring`): the run's bias plus fresh white noise,
        drawn from ``rng`` (the model's own streams are untouched)."""
        lags = np.asarray(lags_s, float).reshape(-1)
        return self.gps_bias_m + rng.normal(0.0, self.cfg.gps.horizontal_m.noise_sigma, (lags.size, 2))

    def _gps_fix(self, state) -> None:
        g = self.cfg.gps
        self._fix_t_s = float(state.t_s)
        self._fix_ne_m = np.asarray(state.pos_ned_m[:2], float) + self.gps_bias_m + self.rng.normal(0.0, g.horizontal_m.noise_sigma, 2)
        # The ground velocity the GPS reports (with zero velocity errors: exactly the true one);
        # the prediction between fixes and the GPS course use it.
        self._fix_vel_ne_mps = (
            np.asarray(state.vel_ned_mps[:2], float) + self.gps_vel_bias_mps
            + self.rng_air.normal(0.0, g.velocity_mps.noise_sigma, 2)
        )  # aligned by hand # fmt: skip
        self._fix_course_rad = math.atan2(self._fix_vel_ne_mps[1], self._fix_vel_ne_mps[0])

    def is_dynamic(self, state) -> bool:
        a = self.cfg.attitude
        p_dps = abs(float(state.omega_body_rps[0])) * 180.0 / math.pi
        accel = getattr(state, "accel_body_mps2", None)
        load_dev_g = 0.0 if accel is None else abs(_norm(accel) / G_MPS2 - 1.0)
        return p_dps > a.dynamic_roll_rate_dps or load_dev_g > a.dynamic_accel_g

    def sample(self, state, gimbal_cmd_rad) -> TelemetryRecord:
        """Telemetry at ``state.t_s``; takes a GPS fix when one is due."""
        t = float(state.t_s)
        if self._fix_t_s is None or t - self._fix_t_s >= 1.0 / self.cfg.gps.rate_hz - 1e-9:
            self._gps_fix(state)
        dt = t - self._fix_t_s
        cfg = self.cfg
        # Floats from here on: numpy's elementwise operations on these (2,) and (3,) arrays, written
        # out (the same IEEE operations, so the same doubles; the draws are the same calls).
        euler = state.euler_rad
        if cfg.gps.predict:
            (f0, f1), (v0, v1) = self._fix_ne_m.tolist(), self._fix_vel_ne_mps.tolist()
            ne0, ne1 = f0 + v0 * dt, f1 + v1 * dt  # fix + velocity dt
            # First-order course prediction from the yaw-rate gyro: psi_dot = (q sin(phi) + r cos(phi)) / cos(theta).
            phi, theta = float(euler[0]), float(euler[1])
            q, r = float(state.omega_body_rps[1]), float(state.omega_body_rps[2])
            psi_dot = (q * math.sin(phi) + r * math.cos(phi)) / max(math.cos(theta), 1e-3)
            course = wrap_pi(self._fix_course_rad + psi_dot * dt)
        else:
            (ne0, ne1), course = self._fix_ne_m.tolist(), self._fix_course_rad
        baro = cfg.baro_altitude_m
        altitude = -float(state.pos_ned_m[2]) + self.baro_bias_m + float(self.rng.normal(0.0, baro.noise_sigma))

        dynamic = self.is_dynamic(state)
        a = cfg.attitude
        src, bias = (a.dynamic_deg, self.att_bias_dynamic_rad) if dynamic else (a.static_deg, self.att_bias_static_rad)
        (b0, b1, b2), (d0, d1, d2) = bias.tolist(), self.rng.normal(0.0, src.noise_sigma, 3).tolist()
        deg = math.pi / 180.0
        e0, e1, e2 = b0 + d0 * deg, b1 + d1 * deg, b2 + d2 * deg  # att_err = bias + noise deg
        true_roll, true_pitch, true_heading = np.asarray(euler, float).tolist()
        roll, pitch = true_roll + e0, true_pitch + e1
        source = cfg.heading_source
        if source == "gps_course":
            heading = course
        elif source == "true":
            heading = true_heading
        elif source == "ahrs":
            heading = true_heading + e2
        else:
            raise KeyError(source)
        p = cfg.airspeed_mps
        airspeed = (
            (1.0 + p.scale_error) * float(getattr(state, "airspeed_mps", math.nan))
            + self.airspeed_bias_mps
            + float(self.rng_air.normal(0.0, p.noise_sigma))
        )
        return TelemetryRecord(
            t_s=t,
            pos_ned_m=np.array([ne0, ne1, -altitude]),
            att_rad=np.array([roll, pitch, wrap_pi(float(heading))]),
            gimbal_rad=np.asarray(gimbal_cmd_rad, float).copy(),
            course_rad=course,
            dynamic=dynamic,
            airspeed_mps=airspeed,
            gps_vel_ne_mps=self._fix_vel_ne_mps.copy(),
            gps_fix_ne_m=self._fix_ne_m.copy(),
            gps_fix_t_s=float(self._fix_t_s),
        )
