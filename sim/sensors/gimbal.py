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

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator


class GimbalConfig(BaseModel):
    """Servo parameters (frozen). Defaults: thesis rate, 50 ms lag, no error."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    rate_limit_dps: float = Field(200.0, gt=0, description="thesis servos: about 5 ms per degree")
    time_constant_s: float = Field(0.05, ge=0, description="first-order lag; 0 = pure rate limit")
    az_limits_deg: tuple[float, float] = (-180.0, 180.0)
    el_limits_deg: tuple[float, float] = (-10.0, 100.0)
    bias_deg: tuple[float, float] = Field((0.0, 0.0), description="actual minus commanded (az, el), constant")
    initial_deg: tuple[float, float] = Field((0.0, 45.0), description="actual angles at start (az, el)")

    @model_validator(mode="after")
    def _ordered(self):
        for name in ("az_limits_deg", "el_limits_deg"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name} must be (low, high) with low < high, got {[lo, hi]}")
        return self


class Gimbal:
    """Azimuth/elevation servo pair. ``command()`` sets the target, ``step(dt)`` advances.

    ``commanded_rad`` (2,): the last command, clipped to the limits (what the
    ground station knows). ``actual_rad`` (2,): the servo angles now (what the
    camera sees with).
    """

    def __init__(self, config: GimbalConfig = GimbalConfig()):
        self.config = config
        self._lo = np.radians([config.az_limits_deg[0], config.el_limits_deg[0]])
        self._hi = np.radians([config.az_limits_deg[1], config.el_limits_deg[1]])
        self._bias = np.radians(config.bias_deg)
        self._rate = np.radians(config.rate_limit_dps)
        self._tau = float(config.time_constant_s)
        start = np.clip(np.radians(config.initial_deg), self._lo, self._hi)
        self._actual = start.copy()
        # The initial command is what would hold the initial actual angle.
        self._commanded = np.clip(start - self._bias, self._lo, self._hi)

    @classmethod
    def from_spec(cls, spec, rng: np.random.Generator, initial_deg: tuple[float, float]) -> "Gimbal":
        """From the scenario's ``gimbal`` section; the servo error source lives here: a constant
        actual-minus-commanded bias per axis, drawn once per run with 1 sigma ``bias_sigma_deg``."""
        bias = rng.normal(0.0, spec.bias_sigma_deg, 2)
        return cls(
            GimbalConfig(
                rate_limit_dps=spec.rate_limit_dps,
                time_constant_s=spec.time_constant_s,
                az_limits_deg=spec.az_limits_deg,
                el_limits_deg=spec.el_limits_deg,
                bias_deg=(float(bias[0]), float(bias[1])),
                initial_deg=initial_deg,
            )
        )

    @property
    def commanded_rad(self) -> np.ndarray:
        return self._commanded.copy()

    @property
    def actual_rad(self) -> np.ndarray:
        return self._actual.copy()

    @property
    def settle_rad(self) -> np.ndarray:
        """(2,) angles the servos settle at for the current command."""
        return np.clip(self._commanded + self._bias, self._lo, self._hi)

    def command(self, az_rad: float, el_rad: float) -> None:
        """New angle command (rad); clipped to the limits, non-finite values rejected."""
        cmd = np.array([az_rad, el_rad], dtype=float)
        if not np.all(np.isfinite(cmd)):
            raise ValueError(f"gimbal command must be finite, got {cmd}")
        self._commanded = np.clip(cmd, self._lo, self._hi)

    def reset(self, actual_rad) -> None:
        """Put the servos at ``actual_rad`` (2,) with the command that holds them there."""
        a = np.clip(np.asarray(actual_rad, float), self._lo, self._hi)
        self._actual = a
        self._commanded = np.clip(a - self._bias, self._lo, self._hi)

    def step(self, dt_s: float) -> np.ndarray:
        """Advance by dt_s seconds (exact for a constant command); returns ``actual_rad``."""
        if dt_s < 0:
            raise ValueError(f"dt_s must be >= 0, got {dt_s}")
        self._actual = _servo_flow(self._actual, self.settle_rad, self._rate, self._tau, float(dt_s))
        return self.actual_rad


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
