"""Two-axis gimbal servos: azimuth and elevation driven by angle commands.

Each axis is a first-order lag (time constant ``time_constant_s``) whose rate
is clipped at ``rate_limit_dps`` (the thesis's hobby servos take about 5 ms per
degree: 200 deg/s), stopped by the angle limits, with a constant error
``bias_deg`` between command and actual angle. The thesis has no servo
feedback: the COMMANDED angle is what the ground station knows and uses for
localization; the renderer uses the ACTUAL angle.

Per axis, with ``c`` the command clipped to the limits and
``a* = clip(c + bias, limits)`` the angle the servo settles at,
``da/dt = clip((a* - a) / tau, -rate, rate)``. :meth:`Gimbal.step` integrates
this exactly (a rate-limited ramp, then the exponential), so the result does
not depend on how a time span is split into steps. Angles are not wrapped:
a servo swings through its range, it does not take the short way round.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.config.limits import check_limits_ordered


@dataclass(frozen=True)
class GimbalConfig:
    """Servo parameters. Defaults: the scenario's ``gimbal`` section's (thesis rate, 50 ms lag), no error.

    :func:`sim.world.build` makes it from that section (the schema validates it); the checks here
    only keep a hand-made config sane."""

    rate_limit_dps: float = 200.0  # about 5 ms per degree
    time_constant_s: float = 0.05  # first-order lag; 0 = pure rate limit
    az_limits_deg: tuple[float, float] = (-180.0, 180.0)
    el_limits_deg: tuple[float, float] = (-10.0, 100.0)
    bias_deg: tuple[float, float] = (0.0, 0.0)  # actual minus commanded (az, el), constant
    initial_deg: tuple[float, float] = (0.0, 45.0)  # actual angles at start (az, el)

    def __post_init__(self) -> None:
        for name in ("az_limits_deg", "el_limits_deg", "bias_deg", "initial_deg"):
            pair = tuple(float(v) for v in getattr(self, name))
            if len(pair) != 2:
                raise ValueError(f"GimbalConfig.{name} must be (az, el) or (low, high), got {getattr(self, name)}")
            object.__setattr__(self, name, pair)
        if not self.rate_limit_dps > 0 or not self.time_constant_s >= 0:
            raise ValueError(f"GimbalConfig: need rate_limit_dps > 0 and time_constant_s >= 0, got {self}")
        check_limits_ordered(self, "GimbalConfig.")


def draw_bias_deg(rng: np.random.Generator, bias_sigma_deg: float) -> tuple[float, float]:
    """The servo error source: a constant actual-minus-commanded bias (az, el), deg, drawn once per
    run with 1 sigma ``bias_sigma_deg`` (the scenario's ``gimbal.bias_sigma_deg``)."""
    bias = rng.normal(0.0, bias_sigma_deg, 2)
    return float(bias[0]), float(bias[1])


class Gimbal:
    """Azimuth/elevation servo pair. ``command()`` sets the target, ``step(dt)`` advances.

    ``commanded_rad`` (2,): the last command, clipped to the limits (what the
    ground station knows). ``actual_rad`` (2,): the servo angles now (what the
    camera sees with).

    The state is kept as Python floats and advanced with scalar arithmetic that
    reproduces the former numpy formulation operation by operation (same IEEE
    results); ``np.exp`` is kept for the exponential because ``math.exp`` differs
    from numpy's SIMD exp in the last bit for a few percent of arguments.
    """

    def __init__(self, config: GimbalConfig = GimbalConfig()):
        self.config = config
        lo = np.radians([config.az_limits_deg[0], config.el_limits_deg[0]])
        hi = np.radians([config.az_limits_deg[1], config.el_limits_deg[1]])
        bias = np.radians(config.bias_deg)
        self._lo = lo
        self._hi = hi
        self._bias = bias
        self._rate = float(np.radians(config.rate_limit_dps))
        self._tau = float(config.time_constant_s)
        self._lo0, self._lo1 = float(lo[0]), float(lo[1])
        self._hi0, self._hi1 = float(hi[0]), float(hi[1])
        self._b0, self._b1 = float(bias[0]), float(bias[1])
        self._decay: dict[float, float] = {}  # dt -> exp(-dt / tau), the pure-lag step factor
        start = np.clip(np.radians(config.initial_deg), lo, hi)
        self._a0, self._a1 = float(start[0]), float(start[1])
        # The initial command is what would hold the initial actual angle.
        self._set_command(float(start[0]) - self._b0, float(start[1]) - self._b1)

    def _set_command(self, az: float, el: float) -> None:
        """Clip and store a command; also the angles it settles at (clip(command + bias))."""
        c0 = min(max(az, self._lo0), self._hi0)
        c1 = min(max(el, self._lo1), self._hi1)
        self._c0, self._c1 = c0, c1
        self._g0 = min(max(c0 + self._b0, self._lo0), self._hi0)
        self._g1 = min(max(c1 + self._b1, self._lo1), self._hi1)

    @property
    def commanded_rad(self) -> np.ndarray:
        return np.array([self._c0, self._c1])

    @property
    def actual_rad(self) -> np.ndarray:
        return np.array([self._a0, self._a1])

    @property
    def settle_rad(self) -> np.ndarray:
        """(2,) angles the servos settle at for the current command."""
        return np.array([self._g0, self._g1])

    def command(self, az_rad: float, el_rad: float) -> None:
        """New angle command (rad); clipped to the limits, non-finite values rejected."""
        az, el = float(az_rad), float(el_rad)
        if not (math.isfinite(az) and math.isfinite(el)):
            raise ValueError(f"gimbal command must be finite, got {np.array([az_rad, el_rad], dtype=float)}")
        self._set_command(az, el)

    def reset(self, actual_rad) -> None:
        """Put the servos at ``actual_rad`` (2,) with the command that holds them there."""
        a = np.clip(np.asarray(actual_rad, float), self._lo, self._hi)
        self._a0, self._a1 = float(a[0]), float(a[1])
        self._set_command(self._a0 - self._b0, self._a1 - self._b1)

    def _advance(self, dt: float) -> None:
        if dt < 0:
            raise ValueError(f"dt_s must be >= 0, got {dt}")
        rate, tau = self._rate, self._tau
        decay = None
        if tau > 0.0:
            decay = self._decay.get(dt)
            if decay is None:
                decay = self._decay[dt] = float(np.exp(-(dt - 0.0) / tau))
        self._a0 = _servo_flow_1(self._a0, self._g0, rate, tau, dt, decay)
        self._a1 = _servo_flow_1(self._a1, self._g1, rate, tau, dt, decay)

    def step(self, dt_s: float) -> np.ndarray:
        """Advance by dt_s seconds (exact for a constant command); returns ``actual_rad``."""
        self._advance(float(dt_s))
        return np.array([self._a0, self._a1])

    def advance(self, dt_s: float) -> None:
        """Advance by dt_s seconds in one exact step (constant command); returns nothing.

        Over a whole interval (e.g. up to the next camera frame or command) this is the
        exact servo solution, equal to many short :meth:`step` calls only up to rounding."""
        self._advance(float(dt_s))

    def advance_steps(self, n_steps: int, dt_s: float) -> None:
        """``n_steps`` successive steps of dt_s: bit-identical to n_steps :meth:`step` calls, cheaper."""
        dt, n = float(dt_s), int(n_steps)
        if n <= 0:
            return
        self._advance(dt)  # the first step checks dt and caches the decay, as every step would
        if n == 1:
            return
        # the remaining steps: _advance's two _servo_flow_1 calls with its arguments held in locals
        rate, tau, flow = self._rate, self._tau, _servo_flow_1
        decay = self._decay.get(dt) if tau > 0.0 else None
        a0, a1, g0, g1 = self._a0, self._a1, self._g0, self._g1
        for _ in range(n - 1):
            a0 = flow(a0, g0, rate, tau, dt, decay)
            a1 = flow(a1, g1, rate, tau, dt, decay)
        self._a0, self._a1 = a0, a1


def _servo_flow_1(a: float, goal: float, rate: float, tau: float, dt: float, decay: float | None) -> float:
    """One axis of :func:`_servo_flow` in scalar arithmetic, operation for operation the same.

    ``decay`` = exp(-dt / tau) computed with np.exp (used when there is no ramp: t_ramp == 0)."""
    err = goal - a
    if err > 0.0:
        mag, sgn = err, 1.0
    elif err < 0.0:
        mag, sgn = -err, -1.0
    elif err == 0.0:
        mag, sgn = 0.0, 0.0
    else:  # nan: as numpy
        return float(_servo_flow(np.array([a]), np.array([goal]), rate, tau, dt)[0])
    if tau <= 0.0:
        r = mag - rate * dt
        return goal - sgn * (r if r > 0.0 else 0.0)
    knee = rate * tau
    x = mag - knee
    t_ramp = (x if x > 0.0 else 0.0) / rate
    if dt <= t_ramp:
        return goal - sgn * (mag - rate * dt)
    m = mag if mag < knee else knee
    if t_ramp == 0.0:
        return goal - sgn * (m * decay)
    return goal - sgn * (m * float(np.exp(-(dt - t_ramp) / tau)))


def _servo_flow(a: np.ndarray, goal: np.ndarray, rate: float, tau: float, dt: float) -> np.ndarray:
    """Exact solution of da/dt = clip((goal - a) / tau, -rate, rate) after dt, per element."""
    err = goal - a
    mag, sgn = np.abs(err), np.sign(err)
    if tau <= 0.0:
        return goal - sgn * np.maximum(mag - rate * dt, 0.0)
    knee = rate * tau  # below this error the lag is slower than the rate limit
    t_ramp = np.maximum(mag - knee, 0.0) / rate  # time spent on the rate-limited ramp
    on_ramp = dt <= t_ramp
    ramp_err = mag - rate * dt
    exp_err = np.minimum(mag, knee) * np.exp(-(dt - t_ramp) / tau)
    return goal - sgn * np.where(on_ramp, ramp_err, exp_err)
