"""Kestrel-style autopilot: successive loop closure (Beard & McLain ch. 6).

Lateral:  course error -> PI -> roll command (+ guidance's roll feed-forward, slew-limited),
          roll error -> PID (derivative on the roll-rate gyro p) -> aileron.
Longitudinal: altitude error -> PI -> pitch command (about trim pitch + the reference's
          flight-path angle),
          pitch error -> PD (derivative on theta-dot) -> elevator (about trim elevator),
          airspeed error -> PI -> throttle (about trim throttle).

Course is the course over ground (atan2(v_east, v_north)), so in a crosswind
the aircraft crabs: heading differs from course by the wind-correction angle.
The altitude command reaches the loop through a rate-limited reference
(climb / sink limits), which keeps the pitch loop out of saturation on large
altitude changes. Every integrator uses conditional integration: it holds
while its loop output is saturated in the direction the error would push it
(anti-windup), and is clamped.

Sign conventions follow :mod:`sim.vehicle.fdm`: elevator + = trailing edge down (nose
down), aileron + = right wing down. Gains and their derivation: docs/aircraft.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.config import limits as L
from sim.config.errors import UavlocInputError
from sim.vehicle.fdm import AircraftState, ControlInputs, TrimResult

DEFAULT_AUTOPILOT_RATE_HZ = 50


@dataclass(frozen=True, slots=True)
class AutopilotCommands:
    """What guidance asks of the autopilot: course over ground (rad), altitude above home (m),
    true airspeed (m/s) and an optional roll feed-forward (rad, e.g. an orbit's steady bank)."""

    course_rad: float
    altitude_m: float
    airspeed_mps: float
    roll_ff_rad: float = 0.0


@dataclass(frozen=True)
class AutopilotGains:
    """Loop gains and limits (SI, rad). Derived for the Zagi at 13 m/s (docs/aircraft.md)."""

    # roll -> aileron: a_phi1 = 5.8 1/s, a_phi2 = 55 1/s^2 -> wn 5.8 rad/s, zeta 0.9
    kp_roll: float = 0.6
    kd_roll: float = 0.085
    ki_roll: float = 0.05
    aileron_limit_rad: float = math.radians(20.0)
    # course -> roll: bandwidth 1/8 of the roll loop, zeta 1 at Vg = 13 m/s
    kp_course: float = 1.6
    ki_course: float = 0.15
    roll_limit_rad: float = math.radians(L.ROLL_LIMIT_DEG)  # the schema's orbit radius check uses it too
    # slew limit on the roll command: a flying wing rolling fast about its body x axis at alpha ~ 8 deg
    # turns alpha into sideslip faster than its weak weathercock stability removes it
    roll_rate_limit_rps: float = math.radians(60.0)
    # pitch -> elevator: a_theta1 = 2.7 1/s, a_theta2 = 87, a_theta3 = -50 1/s^2 -> wn 11.7 rad/s, zeta 0.7
    kp_pitch: float = 1.0
    kd_pitch: float = 0.25
    elevator_limit_rad: float = math.radians(25.0)
    pitch_min_rad: float = math.radians(-15.0)
    pitch_max_rad: float = math.radians(25.0)
    # altitude -> pitch: bandwidth ~0.4 rad/s
    kp_altitude: float = 0.12
    ki_altitude: float = 0.03
    climb_rate_mps: float = 2.0
    sink_rate_mps: float = 2.0
    # airspeed -> throttle: a_V1 = 0.35 1/s, a_V2 = 5.2 m/s^2 -> wn 0.8 rad/s, zeta 1
    kp_airspeed: float = 0.24
    ki_airspeed: float = 0.12

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not math.isfinite(value):
                raise UavlocInputError(f"autopilot gains: {name} must be finite, got {value}")
            if name not in ("pitch_min_rad",) and value < 0:
                raise UavlocInputError(f"autopilot gains: {name} must be >= 0, got {value}")


_WRAP_PI, _WRAP_TWO_PI = math.pi, 2.0 * math.pi  # wrap_pi's constants, for its formula inlined on floats


def _sat(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class _PI:
    """PI with conditional-integration anti-windup and a clamped integrator."""

    __slots__ = ("kp", "ki", "lo", "hi", "dt", "integral", "i_limit")

    def __init__(self, kp: float, ki: float, lo: float, hi: float, dt: float) -> None:
        self.kp, self.ki, self.lo, self.hi, self.dt = kp, ki, lo, hi, dt
        self.integral = 0.0
        self.i_limit = (hi - lo) / ki if ki > 0 else 0.0

    def __call__(self, error: float, bias: float = 0.0, d_term: float = 0.0) -> float:
        """Output = sat(bias + kp e + ki I - d_term); I integrates e unless that deepens saturation."""
        u = bias + self.kp * error + self.ki * self.integral - d_term
        out = _sat(u, self.lo, self.hi)
        if self.ki > 0 and not ((u >= self.hi and error > 0) or (u <= self.lo and error < 0)):
            self.integral = _sat(self.integral + error * self.dt, -self.i_limit, self.i_limit)
        return out


class Autopilot:
    """Successive-loop-closure autopilot running at rate_hz, which must divide fdm_rate_hz.

    trim: the FDM's trim (elevator, throttle, pitch feed-forwards). Call :meth:`update` once per
    FDM step: it recomputes the controls on every ``decimation``-th call (the first call
    included) and holds them in between, like a sampled autopilot. :meth:`compute` runs one
    autopilot cycle directly (for callers that already run at the autopilot rate).
    """

    def __init__(
        self,
        trim: TrimResult,
        *,
        gains: AutopilotGains | None = None,
        rate_hz: int = DEFAULT_AUTOPILOT_RATE_HZ,
        fdm_rate_hz: int,
    ) -> None:
        if rate_hz <= 0 or fdm_rate_hz <= 0 or int(rate_hz) != rate_hz or int(fdm_rate_hz) != fdm_rate_hz:
            raise UavlocInputError(f"autopilot rate {rate_hz} Hz and FDM rate {fdm_rate_hz} Hz must be positive integers")
        if fdm_rate_hz % rate_hz != 0:
            divisors = [d for d in range(1, fdm_rate_hz + 1) if fdm_rate_hz % d == 0 and d >= 10]
            raise UavlocInputError(f"autopilot rate {rate_hz} Hz does not divide the FDM rate {fdm_rate_hz} Hz; use one of {divisors}")
        self.gains = g = gains or AutopilotGains()
        self.rate_hz = int(rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        self.decimation = int(fdm_rate_hz) // self.rate_hz
        self.trim = trim
        dt = self.dt_s
        self._roll = _PI(g.kp_roll, g.ki_roll, -g.aileron_limit_rad, g.aileron_limit_rad, dt)
        self._course = _PI(g.kp_course, g.ki_course, -g.roll_limit_rad, g.roll_limit_rad, dt)
        e_trim = trim.controls.elevator_rad
        self._altitude = _PI(g.kp_altitude, g.ki_altitude, g.pitch_min_rad, g.pitch_max_rad, dt)
        self._airspeed = _PI(g.kp_airspeed, g.ki_airspeed, 0.0, 1.0, dt)
        self._e_trim = e_trim
        # compute()'s constants, each the same expression of gains, trim and dt as written out there
        self._k = (
            g.roll_rate_limit_rps * dt, g.kd_roll, -g.sink_rate_mps * dt, g.climb_rate_mps * dt, g.kp_pitch,
            g.kd_pitch, -g.elevator_limit_rad, g.elevator_limit_rad, trim.pitch_rad, trim.controls.throttle,
        )  # aligned by hand # fmt: skip
        self._h_ref: float | None = None
        self._calls = 0
        self.controls = trim.controls
        self.roll_cmd_rad = 0.0
        self.pitch_cmd_rad = trim.pitch_rad
        self.altitude_ref_m = float("nan")

    def reset(self) -> None:
        """Clear integrators and the altitude reference."""
        for loop in (self._roll, self._course, self._altitude, self._airspeed):
            loop.integral = 0.0
        self._h_ref = None
        self._calls = 0
        self.roll_cmd_rad = 0.0

    def update(self, cmd: AutopilotCommands, state: AircraftState) -> ControlInputs:
        """Call every FDM step; recomputes every `decimation` calls, else returns the held controls."""
        if self._calls % self.decimation == 0:
            self.controls = self.compute(cmd, state)
        self._calls += 1
        return self.controls

    def compute(self, cmd: AutopilotCommands, state: AircraftState) -> ControlInputs:
        """One autopilot cycle (dt_s = 1 / rate_hz)."""
        dt = self.dt_s
        # g.roll_rate_limit_rps * dt, g.kd_roll, -g.sink_rate_mps * dt, g.climb_rate_mps * dt, g.kp_pitch,
        # g.kd_pitch, -/+ g.elevator_limit_rad, trim pitch and throttle (precomputed, the same values)
        roll_step, kd_roll, dh_lo, dh_hi, kp_pitch, kd_pitch, e_lo, e_hi, trim_pitch, trim_throttle = self._k
        # scalar reads (floats, the same values as the arrays' elements; no arrays are built)
        phi, theta = state.roll_rad, state.pitch_rad
        p, q, r = state.body_rates_rps
        airspeed = state.airspeed_mps

        # lateral: course -> roll -> aileron
        course_err = (cmd.course_rad - state.course_rad + _WRAP_PI) % _WRAP_TWO_PI - _WRAP_PI  # wrap_pi, inlined
        phi_prev = self.roll_cmd_rad
        phi_c = _sat(self._course(course_err, cmd.roll_ff_rad), phi_prev - roll_step, phi_prev + roll_step)
        aileron = self._roll(phi_c - phi, 0.0, kd_roll * p)

        # longitudinal: rate-limited altitude reference -> pitch -> elevator
        h = state.altitude_m
        h_ref = self._h_ref
        if h_ref is None:
            h_ref = h
        dh = _sat(cmd.altitude_m - h_ref, dh_lo, dh_hi)
        self._h_ref = h_ref = h_ref + dh
        # feed-forward: the flight-path angle of the reference's climb rate
        gamma_ff = math.asin(_sat(dh / dt / max(airspeed, 5.0), -0.5, 0.5))
        theta_c = self._altitude(h_ref - h, trim_pitch + gamma_ff)
        theta_dot = q * math.cos(phi) - r * math.sin(phi)
        # elevator + is nose down: a nose-up pitch error needs negative elevator
        elevator = _sat(self._e_trim - kp_pitch * (theta_c - theta) + kd_pitch * theta_dot, e_lo, e_hi)
        throttle = self._airspeed(cmd.airspeed_mps - airspeed, trim_throttle)

        self.roll_cmd_rad, self.pitch_cmd_rad, self.altitude_ref_m = phi_c, theta_c, h_ref
        return ControlInputs(elevator, aileron, throttle)
