"""Statistics every experiment reports with its figures (issue #21): bootstrap intervals and verdicts.

A figure over seeds carries its uncertainty: :func:`bootstrap_interval` gives the 95 % percentile
bootstrap interval of a median or a mean (scipy.stats.bootstrap), from a Generator seeded
:data:`BOOTSTRAP_SEED`, so the same values always give the same interval;
:func:`paired_difference_interval` the interval of a difference of medians (or means) on the same
seeds. :func:`verdict` says what an interval makes of a goal (met, missed, or undecided when the
interval spans it), :func:`side_of` where it lies against a reference that is no goal.
"""

from __future__ import annotations

import math

import numpy as np

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0  # the intervals are deterministic: the same errors, the same interval


def bootstrap_interval(values, statistic: str = "median", confidence: float = 0.95) -> tuple[float, float]:
    """(low, high) of the ``confidence`` percentile-bootstrap interval of the median (or the mean) of
    ``values`` (scipy.stats.bootstrap, BOOTSTRAP_RESAMPLES resamples from a Generator seeded
    BOOTSTRAP_SEED); NaN for fewer than 3 values (no interval from 1 or 2 seeds)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if v.size < 3:
        return math.nan, math.nan
    if np.all(v == v[0]):
        return float(v[0]), float(v[0])
    return _percentile_bootstrap((v,), np.median if statistic == "median" else np.mean, confidence)


def paired_difference_interval(a, b, statistic: str = "median", confidence: float = 0.95) -> tuple[float, float]:
    """(low, high) of the percentile-bootstrap interval of ``statistic(a) - statistic(b)`` for paired
    values (the same seeds: the pairs are resampled together; scipy.stats.bootstrap with ``paired=True``,
    BOOTSTRAP_RESAMPLES resamples, Generator seeded BOOTSTRAP_SEED). Pairs with a non-finite member are
    left out; NaN for fewer than 3 pairs."""
    x, y = np.asarray(a, float).reshape(-1), np.asarray(b, float).reshape(-1)
    if x.shape != y.shape:
        raise ValueError(f"paired values must have the same length, got {x.size} and {y.size}")
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if x.size < 3:
        return math.nan, math.nan
    fn = np.median if statistic == "median" else np.mean
    if np.all(x == x[0]) and np.all(y == y[0]):
        d = float(x[0] - y[0])
        return d, d

    def stat(u, v, axis=-1):
        return fn(u, axis=axis) - fn(v, axis=axis)

    return _percentile_bootstrap((x, y), stat, confidence, paired=True)


def _percentile_bootstrap(data: tuple, stat, confidence: float, paired: bool = False) -> tuple[float, float]:
    """(low, high) of scipy.stats.bootstrap's percentile interval of ``stat`` over ``data``, with the
    module's resample count and seeded Generator (the same figures every time)."""
    from scipy.stats import bootstrap

    res = bootstrap(
        data,
        stat,
        n_resamples=BOOTSTRAP_RESAMPLES,
        confidence_level=confidence,
        method="percentile",
        random_state=np.random.default_rng(BOOTSTRAP_SEED),
        vectorized=True,
        paired=paired,
        axis=-1,
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


# What a figure's interval says against a goal (README: "a goal is met when the whole interval is on its
# side, undecided when the interval spans it"). An interval wider than the goal's margin cannot lie wholly
# on its side of it: such a cell is never "met" on too few seeds.
MET, MISSED, UNDECIDED = "met", "missed", "undecided"


def verdict(interval, goal: float, better: str = "below") -> str:
    """``met`` when the whole ``interval`` (low, high) is on the good side of ``goal`` (``better``:
    ``below``, the figure should be at most the goal; ``above``: at least), ``missed`` when the whole of
    it is on the other side, ``undecided`` when it spans the goal or there is no interval (NaN: fewer
    than 3 seeds)."""
    if better not in ("below", "above"):
        raise ValueError(f"better must be 'below' or 'above', got {better!r}")
    lo, hi = (float(v) for v in interval)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return UNDECIDED
    if better == "below":
        return MET if hi <= goal else MISSED if lo > goal else UNDECIDED
    return MET if lo >= goal else MISSED if hi < goal else UNDECIDED


def side_of(interval, reference: float) -> str:
    """Where a figure lies against a reference value that is no goal (the thesis's one flight, a
    prediction): ``below`` / ``above`` when the whole interval is on that side, ``undecided`` when it
    spans the value or there is no interval."""
    v = verdict(interval, reference, "below")
    return {MET: "below", MISSED: "above"}.get(v, UNDECIDED)
