"""Error budget: the thesis pipeline's final error with ONE error source on, and with all BUT it.

Every source is switched off by scenario overrides (``key.path=value``); the mapping is the data
table :data:`SOURCES` (per ``telemetry.model``, plus the camera / mount / clock / wind sources common
to all). For each source X and seed:

- ``only X``: the overrides of every other source applied (X alone on);
- ``all but X``: X's overrides applied (every other source on);
- plus ``all`` (nothing switched off) and ``none`` (everything switched off: what the pipeline
  does by itself, e.g. GPS prediction between fixes, servo lag, the analytic camera's quantisation-free pixel).

Runs with identical override sets are run once (with two sources "only A" is "all but B").
The figure is ``true_average`` final error (the thesis's Table 5.1 row, ``mission.center_estimator``
as in the scenario), mean and sd over seeds. Nothing is tuned.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from sim.config.errors import UavlocInputError

_SENS = "telemetry.sensors.sensors"

# source -> overrides that switch it off. Per telemetry model, then common to all.
SOURCES: dict[str, dict[str, tuple[str, ...]]] = {
    "table_4_1": {
        "gps": ("telemetry.gps.horizontal_m={}", "telemetry.gps.velocity_mps={}"),
        "baro": ("telemetry.baro_altitude_m={}",),
        "attitude": ("telemetry.attitude.static_deg={}", "telemetry.attitude.dynamic_deg={}"),
        "heading_crab": ("telemetry.heading_source=true",),
    },
    "process": {
        "gps": ("telemetry.process.gps.north_error_m={}", "telemetry.process.gps.east_error_m={}",
                "telemetry.process.gps.velocity_error_mps={}"),
        "baro": ("telemetry.process.baro_altitude_error_m={}",),
        "roll": ("telemetry.process.attitude.static.roll_error_deg={}",),
        "pitch": ("telemetry.process.attitude.static.pitch_error_deg={}",),
        "heading": ("telemetry.process.attitude.static.heading_error_deg={}",),
    },
    "sensors": {
        "gps": (f"{_SENS}.gps.horizontal_error_m={{}}", f"{_SENS}.gps.vertical_error_m={{}}",
                f"{_SENS}.gps.velocity_error_mps={{}}"),
        "baro": (f"{_SENS}.baro.error_m={{}}",),
        "gyro": (f"{_SENS}.gyro.error_dps={{}}",),
        "accel": (f"{_SENS}.accel.error_mps2={{}}",),
        "pitot": (f"{_SENS}.pitot.error_pa={{}}",),
        "magnetometer": (f"{_SENS}.magnetometer.error_ut={{}}",),
    },
    "common": {
        "wind_crab": ("wind.steady.speed_mps=0",),  # the crab angle's cause (GPS course as heading)
        "gimbal_bias": ("gimbal.bias_sigma_deg=0",),
        "pixel_noise": ("camera.pixel_noise_px=0",),  # --no-render only (rendered: the image itself)
        "latency": ("telemetry.latency_s=0",),
        "calibration": ("camera.calibration_error={}",),
        "distortion": ("camera.distortion={}",),
        "mount": ("gimbal.mount_misalignment_deg=[0,0,0]",),
        "clock": ("telemetry.clock={}",),
    },
}

FIGURE = "true_average_final_error_m"


def sources_for(scn, names: Optional[list[str]] = None) -> dict[str, tuple[str, ...]]:
    """The source table of ``scn`` (its telemetry model's rows + the common ones), optionally only ``names``.

    Sources that are already off in ``scn`` stay in the table (their rows then show no effect), except
    ``magnetometer`` when the magnetometer is disabled."""
    if scn.telemetry.model == "process" and scn.telemetry.process is None:
        raise UavlocInputError("budget: telemetry.model process with telemetry.process null uses the Table 4.1 keys; "
                               "write telemetry.process out (its rows switch off its blocks), or use model table_4_1")
    table = dict(SOURCES[scn.telemetry.model])
    if scn.telemetry.model == "sensors" and not scn.telemetry.sensors.sensors.magnetometer.enabled:
        table.pop("magnetometer", None)
    table.update(SOURCES["common"])
    if names:
        unknown = [n for n in names if n not in table]
        if unknown:
            raise UavlocInputError(f"--sources: unknown {unknown}; choose from {sorted(table)}")
        table = {n: table[n] for n in names}
    return table


@dataclass(frozen=True)
class BudgetCase:
    label: str  # "all", "none", "only:X", "all_but:X"
    overrides: tuple[str, ...]


def budget_cases(sources: dict[str, tuple[str, ...]]) -> list[BudgetCase]:
    every = tuple(o for ovs in sources.values() for o in ovs)
    cases = [BudgetCase("all", ()), BudgetCase("none", every)]
    for name, ovs in sources.items():
        cases.append(BudgetCase(f"only:{name}", tuple(o for n, v in sources.items() if n != name for o in v)))
        cases.append(BudgetCase(f"all_but:{name}", tuple(ovs)))
    return cases


def _run(doc: dict, overrides: tuple[str, ...], seed: int, duration_s: Optional[float], render: bool) -> dict:
    from sim.experiments.sweep import SweepPoint, run_overrides, run_point

    ovs = run_overrides(tuple(overrides) + (f"seed={seed}",), duration_s)
    return run_point(doc, SweepPoint(0, ovs, (), seed), render)


@dataclass
class BudgetResult:
    rows: list[dict]  # one per source: source, only mean/sd, all_but mean/sd (+ all, none rows)
    runs: list[dict]  # every run: label, seed, figure, termination
    seeds: list[int]


def run_budget(scenario: str, *, seeds: int = 10, seed_start: int = 0, duration_s: Optional[float] = None,
               render: bool = False, workers: int = 1, sources: Optional[list[str]] = None,
               fixed: tuple[str, ...] = (), table: Optional[dict[str, tuple[str, ...]]] = None,
               progress: Optional[Callable[[int, int], None]] = None) -> BudgetResult:
    """Run the budget of ``scenario`` (name or path); ``fixed``: overrides for every run; ``table``:
    a source table to use instead of :func:`sources_for`."""
    from sim.experiments.sweep import (
        experiment_inputs,
        map_unordered,
        scenario_from_document,
    )

    doc, path, _ = experiment_inputs(scenario, seeds)
    scn = scenario_from_document(doc, fixed, source=str(path))
    if table is None:
        table = sources_for(scn, sources)
    cases = budget_cases(table)
    for c in cases:  # every override set must validate before anything runs
        scenario_from_document(doc, tuple(fixed) + c.overrides, source=f"{path} [budget {c.label}]")
    seed_list = list(range(seed_start, seed_start + seeds))
    unique: dict[tuple, int] = {}
    tasks = []
    for c in cases:
        for s in seed_list:
            key = (tuple(sorted(set(fixed + c.overrides))), s)
            if key not in unique:
                unique[key] = len(tasks)
                tasks.append((doc, tuple(fixed) + c.overrides, s, duration_s, render))
    results: dict[int, dict] = {}
    for done, (i, res) in enumerate(map_unordered(_run, tasks, workers=workers), 1):
        if isinstance(res, BaseException):
            res = {"termination": f"error: {type(res).__name__}: {res}"}
        results[i] = res
        if progress is not None:
            progress(done, len(tasks))
    runs = []
    for c in cases:
        for s in seed_list:
            r = results[unique[(tuple(sorted(set(fixed + c.overrides))), s)]]
            runs.append({"case": c.label, "seed": s, FIGURE: r.get(FIGURE, math.nan),
                         "raw_median_error_m": r.get("raw_median_error_m", math.nan),
                         "termination": r.get("termination", "")})
    return BudgetResult(summarise(runs, list(table)), runs, seed_list)


def _stats(runs: list[dict], case: str) -> tuple[float, float, int]:
    v = np.array([r[FIGURE] for r in runs if r["case"] == case and not str(r["termination"]).startswith("error")],
                 float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan, 0
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, int(v.size)


def summarise(runs: list[dict], sources: list[str]) -> list[dict]:
    rows = []
    for label in ("all", "none"):
        m, sd, n = _stats(runs, label)
        rows.append({"source": f"({label})", "only_mean_m": m, "only_sd_m": sd, "all_but_mean_m": m,
                     "all_but_sd_m": sd, "n": n})
    for s in sources:
        m1, sd1, n1 = _stats(runs, f"only:{s}")
        m2, sd2, n2 = _stats(runs, f"all_but:{s}")
        rows.append({"source": s, "only_mean_m": m1, "only_sd_m": sd1, "all_but_mean_m": m2, "all_but_sd_m": sd2,
                     "n": min(n1, n2)})
    return rows


def markdown(res: BudgetResult, title: str) -> str:
    """The budget table as Markdown; with one seed there is no spread, so no "± sd"."""
    all_m = res.rows[0]["only_mean_m"]
    one = len(res.seeds) == 1
    over = "from 1 seed (no spread; --seeds N for mean ± sd)" if one else f"mean ± sd over {len(res.seeds)} seeds"

    def cell(mean: float, sd: float) -> str:
        return f"{mean:.2f}" if one else f"{mean:.2f} ± {sd:.2f}"

    lines = [f"### {title}", "", f"true_average final error (m), {over}; "
             f"'all on' = {all_m:.2f} m (thesis Table 5.1: 11.5 m, 10.9 m with crosswind rejection)", "",
             "| source | only this source on (m) | all but this source (m) | all on minus all-but (m) |",
             "|---|---|---|---|"]
    for r in res.rows:
        if r["source"].startswith("("):
            lines.append(f"| {r['source']} | {cell(r['only_mean_m'], r['only_sd_m'])} | | |")
        else:
            lines.append(f"| {r['source']} | {cell(r['only_mean_m'], r['only_sd_m'])} | "
                         f"{cell(r['all_but_mean_m'], r['all_but_sd_m'])} | {all_m - r['all_but_mean_m']:+.2f} |")
    return "\n".join(lines) + "\n"


def write_outputs(res: BudgetResult, out: Path, title: str) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / "budget.csv", "md": out / "budget.md", "png": out / "budget.png", "runs": out / "runs.csv"}
    with open(paths["csv"], "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(res.rows[0]))
        w.writeheader()
        w.writerows(res.rows)
    with open(paths["runs"], "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(res.runs[0]))
        w.writeheader()
        w.writerows(res.runs)
    paths["md"].write_text(markdown(res, title))
    plot(res, paths["png"], title)
    return paths


def plot(res: BudgetResult, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in res.rows if not r["source"].startswith("(")]
    y = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(7.5, 0.45 * len(rows) + 1.8))
    h = 0.38
    ax.barh(y - h / 2, [r["only_mean_m"] for r in rows], h, xerr=[r["only_sd_m"] for r in rows], label="only this source on")
    ax.barh(y + h / 2, [r["all_but_mean_m"] for r in rows], h, xerr=[r["all_but_sd_m"] for r in rows],
            label="all but this source")
    all_m, none_m = res.rows[0]["only_mean_m"], res.rows[1]["only_mean_m"]
    ax.axvline(all_m, color="k", lw=1, label=f"all on ({all_m:.1f} m)")
    ax.axvline(none_m, color="grey", lw=1, ls=":", label=f"all off ({none_m:.1f} m)")
    ax.axvline(11.5, color="r", lw=1, ls="--", label="thesis Table 5.1 (11.5 m)")
    ax.set_yticks(y, [r["source"] for r in rows])
    ax.invert_yaxis()
    ax.set_xlabel("true_average final error (m)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
