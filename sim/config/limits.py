"""Limits the schema checks and the runtime enforces, written once.

``sim/config/scenario.py`` puts them into the ``Field`` bounds (and so into docs/scenarios.md);
``sim/vehicle/fdm.py`` and ``sim/vehicle/autopilot.py`` raise with the same numbers, so a value
the schema accepts is never refused at build time.
"""

from __future__ import annotations

import math

# JSBSim integration rate the Zagi model is flown at (an integer number of Hz). Measured: JSBSim's
# longitudinal trim of the model (with its elevon servo lag) succeeds from 20 to 120 Hz and fails from
# 150 Hz on (tests/test_schema_limits.py flies both ends).
FDM_RATE_HZ_MIN = 20
FDM_RATE_HZ_MAX = 120
# True airspeeds at which the Zagi trims level (the initial state, and what the autopilot is asked to
# hold). Measured at 60 m above homes from -500 to 5000 m: 12 and 20 m/s trim everywhere; below 10-11
# or above 21 m/s the trim fails (at 3000 m already at 10 m/s).
TRIM_AIRSPEED_MPS_MIN = 12.0
TRIM_AIRSPEED_MPS_MAX = 20.0
# The aircraft starts airborne: initial altitude above home must exceed this.
MIN_INITIAL_ALTITUDE_M = 1.0
# The autopilot's bank limit (sim/vehicle/autopilot.py, AutopilotGains.roll_limit_rad). A coordinated
# turn at ground speed Vg and bank phi has radius Vg^2 / (g tan phi): no tighter orbit can be held.
ROLL_LIMIT_DEG = 40.0
GRAVITY_MPS2 = 9.80665
# scene.target.motion: a walking / slowly driven target; faster ones are out of scope (the random walk's cap too).
MAX_TARGET_SPEED_MPS = 5.0


def min_orbit_radius_m(airspeed_mps: float, wind_mps: float = 0.0) -> float:
    """The tightest orbit (m) the autopilot can hold: at ground speed airspeed + wind (the downwind
    side), banked at :data:`ROLL_LIMIT_DEG`. 13 m/s in still air: 20.5 m."""
    return (airspeed_mps + wind_mps) ** 2 / (GRAVITY_MPS2 * math.tan(math.radians(ROLL_LIMIT_DEG)))


def check_limits_ordered(gimbal, prefix: str = "") -> None:
    """ValueError unless both of ``gimbal``'s angle limits are (low, high) with low < high (the schema's
    gimbal section and the servo's own config share this rule)."""
    for key in ("az_limits_deg", "el_limits_deg"):
        lo, hi = getattr(gimbal, key)
        if not lo < hi:
            raise ValueError(f"{prefix}{key}: the low limit ({lo}) must be below the high one ({hi})")


def divides(fast_hz: float, slow_hz: float, tol: float = 1e-6) -> bool:
    """True when ``slow_hz`` ticks every whole number (>= 1) of ``fast_hz`` steps."""
    r = fast_hz / slow_hz
    return abs(r - round(r)) <= tol and round(r) >= 1


def divisors_hint(fast_hz: float, slow_hz: float) -> str:
    """A rate near ``slow_hz`` that divides ``fast_hz``, for the error message."""
    if fast_hz == int(fast_hz):
        n = int(fast_hz)
        divs = [d for d in range(1, n + 1) if n % d == 0]
        near = sorted(divs, key=lambda d: abs(d - slow_hz))[:2]
        return " or ".join(f"{d:g} Hz" for d in sorted(near))
    return f"{fast_hz / max(1, round(fast_hz / slow_hz)):g} Hz"
