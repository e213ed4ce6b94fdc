"""Gauss-Markov conversions, pure math shared by the schema (its defaults) and the sensors.

Not a schema module: it holds no pydantic model, so runtime modules may import it
(tests/test_layout.py lists the schema modules they may not).
"""

from __future__ import annotations

import math

__all__ = ["gauss_markov_driving_sigma", "gauss_markov_from_driving"]


def gauss_markov_from_driving(driving_sigma: float, k_per_s: float, ts_s: float) -> tuple[float, float]:
    """Stationary std and time constant of ``nu[n+1] = exp(-k Ts) nu[n] + eta``, eta ~ N(0, driving_sigma^2).

    Returns ``(sigma_stationary, tau_s)`` with ``tau_s = 1/k`` and
    ``sigma_stationary = driving_sigma / sqrt(1 - exp(-2 k Ts))`` (the fixed
    point of var = exp(-2kTs) var + driving_sigma^2). Beard & McLain's GPS
    (k = 1/1100 s^-1, Ts = 1 s, driving sigma 0.21 m north/east, 0.40 m down)
    gives (4.93 m, 1100 s) and (9.38 m, 1100 s).
    """
    if not (driving_sigma >= 0.0 and math.isfinite(driving_sigma)):
        raise ValueError(f"driving_sigma must be a finite number >= 0, got {driving_sigma}")
    if not (k_per_s > 0.0 and ts_s > 0.0 and math.isfinite(k_per_s) and math.isfinite(ts_s)):
        raise ValueError(f"k_per_s and ts_s must be finite and > 0, got k_per_s={k_per_s}, ts_s={ts_s}")
    return driving_sigma / math.sqrt(-math.expm1(-2.0 * k_per_s * ts_s)), 1.0 / k_per_s


def gauss_markov_driving_sigma(sigma_stationary: float, tau_s: float, ts_s: float) -> float:
    """Inverse of :func:`gauss_markov_from_driving`: the per-step driving std at step ts_s."""
    return sigma_stationary * math.sqrt(-math.expm1(-2.0 * ts_s / tau_s))
