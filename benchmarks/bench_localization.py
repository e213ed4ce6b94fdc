"""Localization core: geolocation throughput and per-update filter cost."""

from __future__ import annotations

import time

import numpy as np

from localization.estimators.filters import make_filter
from localization.geometry import geolocate, geolocate_htm
from localization.sensitivity import run_study

BATCH = 1_000_000
FILTER_UPDATES = 2_000


def _batch(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    pix = np.c_[rng.uniform(0, 640, n), rng.uniform(0, 480, n)]
    pos = np.c_[rng.normal(0, 50, (n, 2)), -rng.uniform(40, 100, n)]
    att = np.deg2rad(rng.normal(0, 10, (n, 3)))
    gim = np.deg2rad(np.c_[rng.uniform(-180, 180, n), rng.uniform(20, 80, n)])
    return pix, pos, att, gim


def _best_of(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run() -> list[tuple[str, float, str]]:
    rows: list[tuple[str, float, str]] = []
    args = _batch(BATCH)
    rate = BATCH / _best_of(lambda: geolocate(*args), 3)
    rows.append(("geolocate, batch of 1e6", rate, "samples/s"))
    rate_htm = BATCH / _best_of(lambda: geolocate_htm(*args), 1)
    rows.append(("geolocate_htm (literal 4x4 chain), batch of 1e6", rate_htm, "samples/s"))
    one = tuple(a[:1] for a in args)
    n_single = 2_000
    per_call = _best_of(lambda: [geolocate(*one) for _ in range(n_single)], 2) / n_single
    rows.append(("geolocate, one sample per call", per_call * 1e6, "us/call"))

    z = np.random.default_rng(1).normal([5.0, 50.0], 10.0, (FILTER_UPDATES, 2))
    t = np.arange(FILTER_UPDATES) * 0.2  # 5 Hz images, as in the thesis
    specs = [
        ("true_average", {}),
        ("moving_average", {"window": 50}),
        ("moving_average", {"window_s": 60.0}),  # one 60 s orbit at 5 Hz: 300 samples
        ("rls", {}),
        ("kalman", {}),
    ]
    for name, params in specs:
        f = make_filter(name, **params)

        def feed(f=f):
            f.reset()
            for k in range(FILTER_UPDATES):
                f.update(z[k], t_s=t[k])

        label = name + "".join(f" {k}={v:g}" for k, v in params.items())
        per_update = _best_of(feed, 2) / FILTER_UPDATES
        rows.append((f"{label}: update, mean of {FILTER_UPDATES}", per_update * 1e6, "us/update"))

    rows.append(("sensitivity study (partials + 1e5-draw Monte Carlo)", _best_of(run_study, 1), "s/study"))
    return rows
