"""Stochastic error processes for simulated sensors.

An error source is any sum of four independent parts, each ``(dim,)`` and
independent per axis:

- white noise, drawn afresh at every call (``white_sigma``, 1 sigma per sample);
- a constant bias, drawn once per run (``bias_sigma``);
- a first-order Gauss-Markov (GM) process with stationary std ``gm_sigma`` and
  time constant ``gm_tau_s``, discretised exactly for any step dt::

      x[k+1] = exp(-dt/tau) x[k] + sqrt(1 - exp(-2 dt/tau)) sigma w[k],   w ~ N(0, 1)

  and initialised from its stationary distribution N(0, sigma^2), so its
  autocovariance is sigma^2 exp(-|lag|/tau) from the first sample on
  (``gm_initial="stationary"``, the default), or from 0 (``gm_initial="zero"``,
  as Beard & McLain's simulator starts its GPS: the variance then grows as
  sigma^2 (1 - exp(-2 (t - t0)/tau)));
- a random walk started at 0 at the first sample, growing as
  ``rw_sigma_per_sqrt_s * sqrt(dt) * w`` per step (variance sigma^2 (t - t0)).

Beard & McLain's GPS model ("Small Unmanned Aircraft", 2012, sec. 7.5),
``nu[n+1] = exp(-k Ts) nu[n] + eta[n]`` with eta ~ N(0, sigma_eta^2), is the
GM process above with ``tau = 1/k`` and stationary std
``sigma_eta / sqrt(1 - exp(-2 k Ts))``: see :func:`gauss_markov_from_driving`.
Sampled at Ts it reproduces their recursion exactly; sampled at any other
rate it is the same continuous-time process.

:meth:`ErrorProcess.before_first` draws the same process *before* its first
sample (a stationary Gauss-Markov process reversed in time has the same law):
what the same receiver would have read earlier, e.g. when it surveyed the target
(:mod:`sim.harness.scoring`), from a Generator of the caller's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.config.gauss_markov import gauss_markov_driving_sigma, gauss_markov_from_driving  # noqa: F401 (re-exported)

__all__ = [
    "GM_INITIAL",
    "ErrorProcess",
    "ErrorProcessConfig",
    "GaussMarkovConfig",
    "gauss_markov_driving_sigma",
    "gauss_markov_from_driving",
]

GM_INITIAL = ("stationary", "zero")  # where a Gauss-Markov part starts: N(0, sigma^2), or 0


@dataclass(frozen=True)
class GaussMarkovConfig:
    """A first-order Gauss-Markov part: stationary std ``sigma`` (0 = off, the unit of the parent) and ``tau_s``."""

    sigma: float
    tau_s: float


@dataclass(frozen=True)
class ErrorProcessConfig:
    """An error source's parts, 1 sigma in the unit of the field holding it (a scenario's
    ``ErrorProcessSpec``, made by :func:`sim.world.frozen_config`): white per sample, per-run bias,
    Gauss-Markov, random walk per sqrt(s)."""

    white_sigma: float
    bias_sigma: float
    gauss_markov: GaussMarkovConfig
    random_walk_sigma_per_sqrt_s: float


def _check_sigma(name: str, value: float) -> float:
    v = float(value)
    if not (v >= 0.0 and math.isfinite(v)):
        raise ValueError(f"{name} must be a finite number >= 0 (0 turns that part off), got {value}")
    return v


class ErrorProcess:
    """White + bias + Gauss-Markov + random-walk error of dimension ``dim``, per axis independent.

    Parameters (all 1 sigma, in the unit of the quantity the error adds to):
    ``white_sigma`` per sample; ``bias_sigma`` of the per-run constant;
    ``gm_sigma`` the GM process's stationary std, ``gm_tau_s`` its time
    constant (s, > 0; ignored when gm_sigma is 0); ``rw_sigma_per_sqrt_s`` the
    random walk's std growth (unit / sqrt(s)). ``rng`` supplies every draw.

    The bias and the GM initial state are drawn at construction; each
    :meth:`sample` draws 3*dim standard normals whatever parts are on, so
    switching a part on or off never shifts the rest of the run's random stream.
    ``gm_initial``: ``"stationary"`` (the GM part starts from N(0, gm_sigma^2)) or ``"zero"``
    (from 0; the initial state is still drawn, and multiplied by 0, so the stream is the same).
    """

    def __init__(
        self,
        dim: int,
        *,
        white_sigma: float = 0.0,
        bias_sigma: float = 0.0,
        gm_sigma: float = 0.0,
        gm_tau_s: float = 1.0,
        rw_sigma_per_sqrt_s: float = 0.0,
        rng: np.random.Generator,
        gm_initial: str = "stationary",
    ):
        if int(dim) != dim or dim < 1:
            raise ValueError(f"dim must be a positive integer, got {dim}")
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator (e.g. numpy.random.default_rng(seed))")  # noqa: TRY004 (project rule: bad input is a ValueError)
        self.dim = int(dim)
        self.white_sigma = _check_sigma("white_sigma", white_sigma)
        self.bias_sigma = _check_sigma("bias_sigma", bias_sigma)
        self.gm_sigma = _check_sigma("gm_sigma", gm_sigma)
        self.rw_sigma_per_sqrt_s = _check_sigma("rw_sigma_per_sqrt_s", rw_sigma_per_sqrt_s)
        if not (float(gm_tau_s) > 0.0 and math.isfinite(gm_tau_s)):
            raise ValueError(f"gm_tau_s must be a finite time constant > 0 s, got {gm_tau_s}")
        self.gm_tau_s = float(gm_tau_s)
        if gm_initial not in GM_INITIAL:
            raise ValueError(f"gm_initial must be one of {', '.join(GM_INITIAL)}, got {gm_initial!r}")
        self.gm_initial = gm_initial
        self._rng = rng
        z = rng.standard_normal((2, self.dim))
        self.bias = self.bias_sigma * z[0]  # (dim,) constant for the run
        start = self.gm_sigma if gm_initial == "stationary" else 0.0
        self._gm = start * z[1]  # (dim,) initial state: N(0, sigma^2) (stationary) or 0
        self.gm_first = self._gm.copy()  # the GM part at the first sample (the initial state)
        self._rw = np.zeros(self.dim)
        self._t_prev_s: float | None = None

    @classmethod
    def from_config(
        cls, config: ErrorProcessConfig, dim: int, rng: np.random.Generator, scale: float = 1.0, gm_initial: str = "stationary"
    ) -> ErrorProcess:
        """Build from an :class:`ErrorProcessConfig`; every sigma is multiplied by ``scale``
        (e.g. ``math.radians(1.0)`` for a config written in degrees); tau is not scaled."""
        scale = float(scale)
        if not (scale >= 0.0 and math.isfinite(scale)):
            raise ValueError(f"scale must be finite and >= 0, got {scale}")
        return cls(
            dim,
            white_sigma=config.white_sigma * scale,
            bias_sigma=config.bias_sigma * scale,
            gm_sigma=config.gauss_markov.sigma * scale,
            gm_tau_s=config.gauss_markov.tau_s,
            rw_sigma_per_sqrt_s=config.random_walk_sigma_per_sqrt_s * scale,
            rng=rng,
            gm_initial=gm_initial,
        )

    @property
    def is_zero(self) -> bool:
        """True when every part is off (the process always returns zeros)."""
        return self.white_sigma == self.bias_sigma == self.gm_sigma == self.rw_sigma_per_sqrt_s == 0.0

    @property
    def slow_error(self) -> np.ndarray:
        """(dim,) bias + GM + random walk at the last sample (the error without its white part)."""
        return self.bias + self._gm + self._rw

    def sample(self, t_s: float) -> np.ndarray:
        """(dim,) error at time ``t_s`` (s). Times must not decrease; dt is taken from the previous call,
        so irregular sampling is exact. A repeated time keeps the slow parts and redraws the white part."""
        t = float(t_s)
        if not math.isfinite(t):
            raise ValueError(f"t_s must be finite, got {t_s}")
        z = self._rng.standard_normal((3, self.dim))
        if self._t_prev_s is not None:
            dt = t - self._t_prev_s
            if dt < 0.0:
                raise ValueError(
                    f"sample times must not decrease: got t_s={t} after {self._t_prev_s}; use one ErrorProcess per time stream"
                )
            if dt > 0.0:
                phi = math.exp(-dt / self.gm_tau_s)  # exp(-dt/tau)
                self._gm = phi * self._gm + math.sqrt(-math.expm1(-2.0 * dt / self.gm_tau_s)) * self.gm_sigma * z[1]
                self._rw = self._rw + self.rw_sigma_per_sqrt_s * math.sqrt(dt) * z[2]  # var grows sigma^2 dt
        self._t_prev_s = t
        return self.bias + self._gm + self._rw + self.white_sigma * z[0]

    def before_first(self, lags_s, rng: np.random.Generator) -> np.ndarray:
        """(n, dim) the error ``lags_s`` (n,) seconds BEFORE the first sample, drawn from ``rng``
        (not the process's own stream, which this leaves untouched).

        The same process, run backward from its state at the first sample: the same bias; the
        Gauss-Markov part from ``gm_first`` with the same exact transition per step (a stationary
        Gauss-Markov process reversed in time has the same law, so ``(x(-lag), x(0))`` have
        correlation ``exp(-lag/tau)``; with ``gm_initial="zero"`` it runs back from 0); the random
        walk back from 0 (variance ``sigma^2 lag``); fresh white noise per element. Lags >= 0, in any
        order (drawn from the shortest on)."""
        lags = np.asarray(lags_s, float).reshape(-1)
        if lags.size and not (np.all(np.isfinite(lags)) and np.all(lags >= 0.0)):
            raise ValueError(f"lags_s must be finite and >= 0 (seconds before the first sample), got {lags_s}")
        order = np.argsort(lags, kind="stable")
        out = np.empty((lags.size, self.dim))
        gm, rw, prev = self.gm_first.copy(), np.zeros(self.dim), 0.0
        for i in order:
            lag = float(lags[i])
            z = rng.standard_normal((3, self.dim))
            step = lag - prev
            if step > 0.0:
                phi = math.exp(-step / self.gm_tau_s)
                gm = phi * gm + math.sqrt(-math.expm1(-2.0 * step / self.gm_tau_s)) * self.gm_sigma * z[1]
                rw = rw + self.rw_sigma_per_sqrt_s * math.sqrt(step) * z[2]
            prev = lag
            out[i] = self.bias + gm + rw + self.white_sigma * z[0]
        return out
