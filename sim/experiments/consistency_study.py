"""Consistency (NEES) of every estimator that reports a covariance, over seeds.

For each seed the scenario is built (:func:`sim.world.build`, analytic camera unless ``render``)
and flown (:func:`sim.loop.simulate`) in-process; after the run each estimator's final estimate
``estimate(t_end)`` and its reported ``covariance(t_end)`` are read from
``components.station.estimators`` (the estimator objects stay readable after the components are
closed). The error is taken against the target truth of the samples (``true_north_m``,
``true_east_m``, ``true_down_m`` of the last sample, the same as the scene's target), in 2-D
(north, east) or 3-D (with down) as the covariance is (2, 2) or (3, 3). The NEES
``e^T P^-1 e`` is averaged over the seeds and compared with
:func:`localization.estimators.consistency.chi2_band` for ``dof`` and the number of seeds.

The built-in estimators report the consider covariance of the scenario's declared errors
(:mod:`localization.consider`: the per-run biases, the GPS error, the crab angle that every sample
shares, not only the samples' scatter); an estimator whose covariance ignores what its samples
share (a plug-in's S / N, say) is overconfident, its mean NEES far above the band.

Beside the NEES each row gives the 95 % horizontal radius of the covariances (``r95_m``, as
metrics.json's, :func:`sim.output.run_folder.r95_of`) against the horizontal error: their medians
over the seeds with 95 % bootstrap intervals (:func:`sim.harness.stats.bootstrap_interval`) and how
many of the runs' errors lie within their r95 (an honest covariance: about 95 %).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from localization.estimators.consistency import chi2_band, nees


@dataclass(frozen=True)
class NeesRow:
    estimator: str
    kind: str
    dof: int
    runs: int  # seeds whose estimator gave an estimate and a covariance
    mean_nees: float
    median_nees: float
    band: tuple[float, float]
    mean_error_m: float  # mean |error| over the seeds (in the estimator's dof)
    mean_sigma_m: float  # mean sqrt(trace P)
    invalid: tuple = ()  # (seed, why) of covariances that are no covariance (wrong shape, not finite, not
    #                      symmetric positive definite): left out of the figures, never a verdict
    r95_m: tuple = ()  # per run: the 95 % horizontal radius of its covariance (m)
    horizontal_error_m: tuple = ()  # per run: the horizontal error (m)

    @property
    def median_r95_m(self) -> float:
        return float(np.median(self.r95_m)) if self.r95_m else math.nan

    @property
    def median_horizontal_error_m(self) -> float:
        return float(np.median(self.horizontal_error_m)) if self.horizontal_error_m else math.nan

    @property
    def within_r95(self) -> int:
        """How many runs' horizontal errors lie within their r95."""
        return int(sum(e <= r for e, r in zip(self.horizontal_error_m, self.r95_m)))

    def interval(self, which: str) -> tuple[float, float]:
        """The 95 % bootstrap interval of the median of ``r95_m`` or ``horizontal_error_m``."""
        from sim.harness.stats import bootstrap_interval

        return bootstrap_interval(getattr(self, which), "median")

    @property
    def verdict(self) -> str:
        if self.runs == 0 or not math.isfinite(self.mean_nees):
            return "n/a"
        lo, hi = self.band
        if self.mean_nees > hi:
            return "outside (overconfident)"
        if self.mean_nees < lo:
            return "outside (conservative)"
        return "inside"


@dataclass(frozen=True)
class NeesStudy:
    scenario: str
    seeds: int
    rows: list
    failed: list  # (seed, message)
    skipped: list  # estimators without a covariance


def covariance_problem(P) -> str | None:
    """Why ``P`` is no position covariance (None if it is one): not a (2, 2) or (3, 3) array, not finite,
    not symmetric, or not positive definite."""
    try:
        a = np.asarray(P, float)
    except (TypeError, ValueError):
        return f"not a numeric array ({type(P).__name__})"
    if a.ndim != 2 or a.shape not in ((2, 2), (3, 3)):
        return f"shape {a.shape}, not (2, 2) or (3, 3)"
    if not np.all(np.isfinite(a)):
        return "not finite"
    if not np.allclose(a, a.T, rtol=1e-6, atol=1e-9 * max(1.0, float(np.abs(a).max()))):
        return "not symmetric"
    if np.linalg.eigvalsh(0.5 * (a + a.T)).min() <= 0.0:
        return "not positive definite (singular or negative)"
    return None


def nees_run(doc: dict, overrides: tuple, render: bool = False) -> dict:
    """Fly one seed in-process; per estimator with a covariance: (error vector, covariance)."""
    from localization.estimators.base import has_covariance
    from sim.experiments.sweep import scenario_from_document
    from sim.loop import simulate
    from sim.world import build

    scn = scenario_from_document(doc, overrides)
    c = build(scn, render=render)
    res = simulate(c)
    if res.samples:
        last = res.samples[-1]
        truth = np.array([last["true_north_m"], last["true_east_m"], last["true_down_m"]], float)
    else:
        truth = np.asarray(c.target_ned_m, float)
    t_end = res.sim_time_s
    out, skipped = {}, []
    for name, est in c.station.estimators.items():
        if not has_covariance(est):
            skipped.append(name)
            continue
        x, P = est.estimate(t_end), est.covariance(t_end)
        if x is None or P is None:
            out[name] = None
            continue
        why = covariance_problem(P)
        if why is not None:  # a plug-in's wrong covariance: counted and said, not a crash after every seed
            out[name] = {"invalid": why}
            continue
        P = np.asarray(P, float)
        k = P.shape[0]
        out[name] = {"error": (np.asarray(x, float)[:k] - truth[:k]).tolist(), "cov": P.tolist()}
    return {
        "seed": scn.seed,
        "estimators": out,
        "skipped": skipped,
        "kinds": {e.name: e.kind for e in scn.estimators},
        "termination": res.termination,
    }


def summarise(runs: list[dict], confidence: float = 0.95) -> tuple[list, list]:
    names: list[str] = []
    for r in runs:
        names += [n for n in r["estimators"] if n not in names]
    rows = []
    for name in names:
        errs, covs, kind, invalid = [], [], "", []
        for r in runs:
            kind = r["kinds"].get(name, kind)
            v = r["estimators"].get(name)
            if v is not None and "invalid" in v:
                invalid.append((r["seed"], v["invalid"]))
            elif v is not None:
                errs.append(v["error"])
                covs.append(v["cov"])
        if not errs:
            rows.append(NeesRow(name, kind, 0, 0, math.nan, math.nan, (math.nan, math.nan), math.nan, math.nan, tuple(invalid)))
            continue
        from sim.output.run_folder import r95_of

        e, P = np.asarray(errs, float), np.asarray(covs, float)
        k = e.shape[1]
        q = nees(e, P)
        r95 = tuple(float(r95_of(p) or math.nan) for p in P)
        herr = tuple(float(np.hypot(x[0], x[1])) for x in e)
        rows.append(
            NeesRow(
                name,
                kind,
                k,
                len(q),
                float(q.mean()),
                float(np.median(q)),
                chi2_band(k, len(q), confidence),
                float(np.linalg.norm(e, axis=1).mean()),
                float(np.sqrt(np.trace(P, axis1=1, axis2=2)).mean()),
                tuple(invalid),
                r95,
                herr,
            )
        )
    skipped = sorted({n for r in runs for n in r["skipped"]})
    return rows, skipped


def nees_study(
    scenario: str,
    seeds: int = 20,
    *,
    overrides: tuple = (),
    render: bool = False,
    workers: int = 1,
    seed_start: int = 0,
    on_run: Callable[[], None] | None = None,
    confidence: float = 0.95,
    duration_s: float | None = None,
) -> NeesStudy:
    from sim.experiments.sweep import (
        experiment_inputs,
        map_unordered,
        run_status,
        scenario_from_document,
    )

    doc, source, fixed = experiment_inputs(scenario, seeds, overrides, duration_s)
    jobs = []
    for s in range(seed_start, seed_start + seeds):
        ov = fixed + (f"seed={s}",)
        scenario_from_document(doc, ov, str(source))  # every job valid before the first flight
        jobs.append((doc, ov, render))
    runs, failed = [], []
    for i, r in map_unordered(nees_run, jobs, workers=workers):
        if isinstance(r, BaseException):
            failed.append((seed_start + i, f"{type(r).__name__}: {r}"))
        elif run_status(r["termination"]) != "ok":  # raised, or the flight left its envelope: no verdict
            failed.append((r["seed"], r["termination"]))
        else:
            runs.append(r)
        if on_run is not None:
            on_run()
    runs.sort(key=lambda r: r["seed"])  # in seed order, whatever order the workers finished in (the bootstrap intervals)
    rows, skipped = summarise(runs, confidence)
    return NeesStudy(str(doc.get("name", scenario)), seeds, rows, failed, skipped)
