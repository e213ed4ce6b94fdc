"""Beyond the thesis: the ``localization`` options against the thesis pipeline, on the same seeds.

:func:`compare_methods` runs a scenario with and without a set of overrides
(analytic camera, i.e. ``--no-render``) for several seeds, two processes at
most, and returns per-seed and median figures. :data:`CASES` holds the three
measurements of docs/localization_methods.md; run them with

    python -m sim.experiments.methods [CASE ...] [--seeds 1-12] [--jobs 2]
"""

from __future__ import annotations

import argparse
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Optional


@dataclass(frozen=True)
class Case:
    """``scenario`` with ``overrides`` (the method) against ``baseline`` (scenario, overrides)."""

    name: str
    scenario: str
    overrides: tuple[str, ...]
    baseline: tuple[str, tuple[str, ...]]
    figure: str  # "final:<estimator>" (final error of that estimator) or "raw_median"
    goal: Optional[str] = None


CASES = {
    "wind_orbit": Case("wind_orbit", "thesis_orbit", ("localization.wind=estimate",), ("thesis_orbit", ()),
                       "final:true_average", "median <= 1.0 m"),
    "wind_crosswind": Case("wind_crosswind", "crosswind", ("localization.wind=estimate",), ("crosswind", ()),
                           "final:true_average", "median <= 1.5 m"),
    # orbit_weighting: angle against the wind estimate alone (docs/localization_methods.md)
    "wind_orbit_angle": Case("wind_orbit_angle", "thesis_orbit",
                             ("localization.wind=estimate", "localization.orbit_weighting=angle"),
                             ("thesis_orbit", ("localization.wind=estimate",)), "final:true_average", "median <= 1.0 m"),
    "wind_crosswind_angle": Case("wind_crosswind_angle", "crosswind",
                                 ("localization.wind=estimate", "localization.orbit_weighting=angle"),
                                 ("crosswind", ("localization.wind=estimate",)), "final:true_average", "median <= 1.5 m"),
    "terrain_hilly": Case("terrain_hilly", "hilly", ("localization.ground=terrain",), ("thesis_orbit", ()),
                          "raw_median", "ratio to flat <= 1.25"),
}  # aligned by hand # fmt: skip


def run_one(scenario: str, overrides: tuple[str, ...], seed: int, duration_s: float = 240.0) -> dict:
    """metrics.json of one analytic-camera run."""
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario
    from sim.output.run_folder import compute_metrics

    scn = load_scenario(scenario, [f"seed={seed}", f"duration_s={duration_s}", *overrides])
    return compute_metrics(run_scenario(scn, render=False))


def figure_of(metrics: dict, figure: str) -> Optional[float]:
    if figure == "raw_median":
        return metrics["raw"]["median_error_m"]
    kind, _, name = figure.partition(":")
    if kind == "final":
        return metrics["estimators"][name]["final_error_m"]
    raise ValueError(f"unknown figure {figure!r}: 'raw_median' or 'final:<estimator>'")


@dataclass
class Comparison:
    case: Case
    seeds: list[int]
    method: list[Optional[float]] = field(default_factory=list)
    baseline: list[Optional[float]] = field(default_factory=list)
    wind_error_mps: list[Optional[float]] = field(default_factory=list)
    method_metrics: list[dict] = field(default_factory=list)

    @staticmethod
    def _median(xs) -> Optional[float]:
        xs = [x for x in xs if x is not None]
        return statistics.median(xs) if xs else None

    @property
    def method_median(self) -> Optional[float]:
        return self._median(self.method)

    @property
    def baseline_median(self) -> Optional[float]:
        return self._median(self.baseline)

    @property
    def ratio(self) -> Optional[float]:
        m, b = self.method_median, self.baseline_median
        return None if m is None or not b else m / b

    def report(self) -> str:
        c = self.case
        lines = [
            f"{c.name}: {c.scenario} {' '.join(c.overrides)} vs {c.baseline[0]} {' '.join(c.baseline[1])}"
            f" ({c.figure}, seeds {self.seeds[0]}..{self.seeds[-1]}, goal {c.goal})"
        ]
        fmt = lambda x: "   n/a" if x is None else f"{x:6.2f}"  # noqa: E731 (a local shorthand)
        for s, m, b, w in zip(self.seeds, self.method, self.baseline, self.wind_error_mps):
            lines.append(f"  seed {s:3d}: method {fmt(m)} m   baseline {fmt(b)} m   wind error {fmt(w)} m/s")
        lines.append(f"  median: method {fmt(self.method_median)} m   baseline {fmt(self.baseline_median)} m   ratio {fmt(self.ratio)}")
        return "\n".join(lines)


def compare_methods(case: Case | str, seeds=range(1, 13), *, jobs: int = 2, duration_s: float = 240.0) -> Comparison:
    """Run ``case`` (a :class:`Case` or a :data:`CASES` key) and its baseline on ``seeds``."""
    c = CASES[case] if isinstance(case, str) else case
    seeds = list(seeds)
    tasks = [(c.scenario, c.overrides, s, duration_s) for s in seeds]
    tasks += [(c.baseline[0], c.baseline[1], s, duration_s) for s in seeds]
    if jobs <= 1:
        results = [run_one(*t) for t in tasks]
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            results = list(pool.map(run_one, *zip(*tasks)))
    meth, base = results[: len(seeds)], results[len(seeds) :]
    out = Comparison(c, seeds, method_metrics=meth)
    out.method = [figure_of(m, c.figure) for m in meth]
    out.baseline = [figure_of(m, c.figure) for m in base]
    out.wind_error_mps = [(m.get("wind") or {}).get("error_mps") for m in meth]
    return out


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim.experiments.methods", description=__doc__.splitlines()[0])
    p.add_argument("cases", nargs="*", default=list(CASES), help=f"of {', '.join(CASES)}")
    p.add_argument("--seeds", default="1-12", help="e.g. 1-12 or 1,4,7")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--duration", type=float, default=240.0)
    a = p.parse_args(argv)
    for name in a.cases:
        print(compare_methods(name, _seeds(a.seeds), jobs=a.jobs, duration_s=a.duration).report(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
