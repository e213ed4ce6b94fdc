"""Statistics every experiment reports with its figures (issue #21): bootstrap intervals.

A figure over seeds carries its uncertainty: :func:`bootstrap_interval` gives the 95 % percentile
bootstrap interval of a median or a mean (scipy.stats.bootstrap), from a Generator seeded
:data:`BOOTSTRAP_SEED`, so the same values always give the same interval.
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
    from scipy.stats import bootstrap

    fn = np.median if statistic == "median" else np.mean
    res = bootstrap(
        (v,),
        fn,
        n_resamples=BOOTSTRAP_RESAMPLES,
        confidence_level=confidence,
        method="percentile",
        random_state=np.random.default_rng(BOOTSTRAP_SEED),
        vectorized=True,
        axis=-1,
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)
