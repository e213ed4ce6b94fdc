"""Error budget: the thesis pipeline's final error with ONE error source on, and with all BUT it.

Every source is switched off by scenario overrides (``key.path=value``); the mapping is the data
table :data:`SOURCES` (per ``telemetry.model``, plus the camera / mount / clock / wind sources common
to all). For each source X and seed:

- ``only X``: the overrides of every other source applied (X alone on);
- ``all but X``: X's overrides applied (every other source on);
- plus ``all`` (nothing switched off) and ``none`` (everything switched off: what the pipeline
  does by itself, e.g. GPS prediction between fixes, servo lag, the analytic camera's quantisation-free pixel).

With ``sources`` a subset, every source outside it is OFF in every run: ``all`` is the subset on
(the rest off), ``none`` is still everything off (the same runs as the full budget's), ``only X`` is X
alone (the same runs as the full budget's), ``all but X`` the subset without X.

A source whose overrides do not change the scenario (it is off in it already, e.g. ``calibration``
in ``thesis_orbit``) is "not in this scenario": it is not run and its row has no figures
(``in_scenario`` false); its overrides still go into the other runs, where they change nothing.

Runs with identical override sets are run once (with two sources "only A" is "all but B").
The figure is ``true_average`` final error (the thesis's Table 5.1 row, ``mission.center_estimator``
as in the scenario), mean and sd over seeds. Nothing is tuned.

With ``out_dir`` the budget's folder is resumable (:mod:`sim.harness.resume`): ``budget_manifest.json``
(the scenario document, the fixed overrides, seeds, duration, camera, source subset, versions) and
``runs.jsonl`` (one line per distinct run, keyed by its override set and seed); a rerun with the same
settings flies only the runs not in the log, and its tables equal an uninterrupted budget's.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from sim.config.errors import UavlocInputError
from sim.harness.resume import LOG, Resumable, ResumableFolder, atomic_write, scene_hashes, versions, write_text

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
        "gps": (
            "telemetry.process.gps.north_error_m={}",
            "telemetry.process.gps.east_error_m={}",
            "telemetry.process.gps.velocity_error_mps={}",
        ),
        "baro": ("telemetry.process.baro_altitude_error_m={}",),
        "roll": ("telemetry.process.attitude.static.roll_error_deg={}",),
        "pitch": ("telemetry.process.attitude.static.pitch_error_deg={}",),
        "heading": ("telemetry.process.attitude.static.heading_error_deg={}",),
    },
    "sensors": {
        "gps": (f"{_SENS}.gps.horizontal_error_m={{}}", f"{_SENS}.gps.vertical_error_m={{}}", f"{_SENS}.gps.velocity_error_mps={{}}"),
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

FIGURE = "true_average_final_error_m"  # against the scored truth (scoring.truth; the true position by default)
# the same figure against each truth of the harness (sim.harness.scoring), whatever scoring.truth says
FIGURE_BY_TRUTH = {"true": "true_average_final_error_true_m", "gps_survey": "true_average_final_error_gps_survey_m"}
TRUTH_LABEL = {"true": "true position", "gps_survey": "GPS survey"}
# issue #21's goal: with the wind estimated and every correction, the median final error within 1.0 m of its
# GPS floor (the same flight with a perfect estimator of everything but the GPS error)
FLOOR_GOAL_M = 1.0


def sources_for(scn, names: Optional[list[str]] = None) -> dict[str, tuple[str, ...]]:
    """The source table of ``scn`` (its telemetry model's rows + the common ones), optionally only ``names``.

    Sources that are already off in ``scn`` stay in the table (:func:`not_in_scenario` finds them; the
    budget does not run them), except ``magnetometer`` when the magnetometer is disabled."""
    if scn.telemetry.model == "process" and scn.telemetry.process is None:
        raise UavlocInputError(
            "budget: telemetry.model process with telemetry.process null uses the Table 4.1 keys; "
            "write telemetry.process out (its rows switch off its blocks), or use model table_4_1"
        )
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


def floor_keeps(names, skip=(), wind_estimated: bool = False) -> Optional[set]:
    """The sources the GPS floor keeps on (None: no floor, the budget has no GPS source on): the GPS;
    and, when the station estimates the wind (``localization.wind: estimate``), the wind itself
    (``wind_crab``), so that the floor is the same flight: its wind estimate then rests on the GPS
    velocity and a perfect pitot, its crab correction on that estimate, all as good as the GPS allows.
    Without a wind estimate no estimator removes the crab of a GPS-course heading, and the floor flies
    without wind (it is then ``only:gps``)."""
    if "gps" not in names or "gps" in skip:
        return None
    keep = {"gps"}
    if wind_estimated and "wind_crab" in names and "wind_crab" not in skip:
        keep.add("wind_crab")
    return keep


def budget_cases(
    table: dict[str, tuple[str, ...]],
    subset: Optional[list[str]] = None,
    skip: tuple[str, ...] = (),
    *,
    wind_estimated: bool = False,
    floor_only: bool = False,
) -> list[BudgetCase]:
    """The runs of a budget over ``table`` (every source of the scenario); ``subset``: the sources
    budgeted (default all of ``table``), every other source of ``table`` off in every case; ``skip``:
    sources of the subset with no only / all-but cases (not in the scenario). ``floor`` (when the GPS is
    budgeted): every source off but those of :func:`floor_keeps`; ``floor_only``: only ``all`` and
    ``floor`` (the goal's two figures, without every source's pair of runs).

    A case is the set of sources switched off; its overrides are theirs, in ``table`` order (so the
    ``none`` and ``only X`` runs of a subset are the full budget's, override for override)."""
    names = list(table) if subset is None else list(subset)
    unknown = [n for n in names if n not in table]
    if unknown:
        raise UavlocInputError(f"budget: sources {unknown} are not in the table {sorted(table)}")
    outside = set(table) - set(names)

    def off(sources: set) -> tuple[str, ...]:
        return tuple(o for n, ovs in table.items() if n in sources for o in ovs)

    keep = floor_keeps(names, skip, wind_estimated)
    floor = [] if keep is None else [BudgetCase("floor", off(set(table) - keep))]
    if floor_only:
        if not floor:
            raise UavlocInputError("budget --floor: the budget has no GPS source on, so there is no GPS floor to fly")
        return [BudgetCase("all", off(outside)), *floor]
    cases = [BudgetCase("all", off(outside)), BudgetCase("none", off(set(table)))]
    for name in names:
        if name in skip:
            continue
        cases.append(BudgetCase(f"only:{name}", off(set(table) - {name})))
        cases.append(BudgetCase(f"all_but:{name}", off(outside | {name})))
    return cases + floor


def _dump(scn) -> str:
    import json

    return json.dumps(scn.model_dump(mode="json"), sort_keys=True, default=str)


def not_in_scenario(
    doc: dict, fixed: tuple[str, ...], table: dict[str, tuple[str, ...]], names: Optional[list[str]] = None, source: str = "scenario"
) -> list[str]:
    """The sources (of ``names``, default all of ``table``) whose overrides leave the scenario (with
    ``fixed``) unchanged: already off in it, so switching them off or on changes nothing."""
    from sim.experiments.sweep import scenario_from_document

    base = _dump(scenario_from_document(doc, fixed, source=source))
    return [
        n
        for n in (list(table) if names is None else names)
        if _dump(scenario_from_document(doc, tuple(fixed) + table[n], source=f"{source} [budget {n}]")) == base
    ]


def _run(doc: dict, overrides: tuple[str, ...], seed: int, duration_s: Optional[float], render: bool) -> dict:
    from sim.experiments.sweep import SweepPoint, run_overrides, run_point

    ovs = run_overrides(tuple(overrides) + (f"seed={seed}",), duration_s)
    return run_point(doc, SweepPoint(0, ovs, (), seed), render, truths=True)


@dataclass
class BudgetResult:
    rows: list[dict]  # one per source: source, only mean/sd, all_but mean/sd, n, in_scenario (+ all, none rows)
    runs: list[dict]  # every run: label, seed, figure, termination
    seeds: list[int]
    subset: Optional[list[str]] = None  # --sources: the sources budgeted (every other one off in every run)
    not_in_scenario: list[str] = field(default_factory=list)  # sources already off in the scenario (not run)
    flown: int = 0  # runs flown by this call (the others were in the folder's run log)
    floor_keeps: Optional[list[str]] = None  # the sources the GPS floor keeps on (None: no floor flown)
    floor_only: bool = False  # --floor: only the all-on and floor runs


def run_budget(
    scenario: str,
    *,
    seeds: int = 10,
    seed_start: int = 0,
    duration_s: Optional[float] = None,
    render: bool = False,
    workers: int = 1,
    sources: Optional[list[str]] = None,
    fixed: tuple[str, ...] = (),
    table: Optional[dict[str, tuple[str, ...]]] = None,
    progress: Optional[Callable[[int, int], None]] = None,
    out_dir: Optional[Path] = None,
    force: bool = False,
    resume: bool = False,
    floor_only: bool = False,
) -> BudgetResult:
    """Run the budget of ``scenario`` (name or path); ``sources``: a subset (every other source off in
    every run); ``fixed``: overrides for every run; ``table``: a source table to use instead of
    :func:`sources_for` (all of it, or ``sources`` of it). ``out_dir``: the budget's resumable folder
    (its manifest and run log; the runs logged there are not flown again; ``force``: its own files
    deleted first; ``resume``: refused unless it holds a budget to go on with). ``progress(done, total)``
    counts the runs logged earlier as done. ``floor_only``: fly only the all-on and GPS-floor runs."""
    from sim.experiments.sweep import (
        experiment_inputs,
        map_unordered,
        scenario_from_document,
    )

    doc, path, _ = experiment_inputs(scenario, seeds)
    scn = scenario_from_document(doc, fixed, source=str(path))
    if table is None:
        table = sources_for(scn)
        names = list(sources_for(scn, sources)) if sources else list(table)  # (unknown names raise)
    else:
        names = list(dict.fromkeys(sources)) if sources else list(table)
        unknown = [n for n in names if n not in table]
        if unknown:
            raise UavlocInputError(f"--sources: unknown {unknown}; choose from {sorted(table)}")
    subset = names if set(names) != set(table) else None
    absent = not_in_scenario(doc, tuple(fixed), table, names, source=str(path))
    wind_estimated = scn.localization.wind == "estimate"
    cases = budget_cases(table, names, skip=tuple(absent), wind_estimated=wind_estimated, floor_only=floor_only)
    keeps = floor_keeps(names, tuple(absent), wind_estimated)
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
    keys = list(unique)  # the run key of each task (its override set and seed)
    folder = None
    if out_dir is not None:
        man = _manifest(doc, path, fixed, seed_list, duration_s, render, names if subset else None, floor_only)
        man["scenes"] = scene_hashes([scn.scene.file])
        folder = ResumableFolder.open(out_dir, SPEC, man, keys=set(keys), force=force, resume=resume, where=str(path))
    results: dict[int, dict] = {i: folder.done[k] for i, k in enumerate(keys) if k in folder.done} if folder else {}
    todo = [i for i in range(len(tasks)) if i not in results]
    if progress is not None and results:
        progress(len(results), len(tasks))
    from sim.experiments.sweep import row_failed
    from sim.harness.resume import json_safe

    try:
        for done, (j, res) in enumerate(map_unordered(_run, [tasks[i] for i in todo], workers=workers), len(results) + 1):
            if isinstance(res, BaseException):
                res = {"termination": f"error: {type(res).__name__}: {res}"}
            i = todo[j]
            results[i] = folder.append(keys[i], res, ok=not row_failed(res)) if folder is not None else json_safe(res)
            if progress is not None:
                progress(done, len(tasks))
    finally:
        if folder is not None:
            folder.close()
    runs = []
    for c in cases:
        for s in seed_list:
            r = results[unique[(tuple(sorted(set(fixed + c.overrides))), s)]]
            runs.append(
                {
                    "case": c.label,
                    "seed": s,
                    FIGURE: r.get(FIGURE, math.nan),
                    **{f: r.get(f, math.nan) for f in FIGURE_BY_TRUTH.values()},
                    "raw_median_error_m": r.get("raw_median_error_m", math.nan),
                    "termination": r.get("termination", ""),
                }
            )
    rows = summarise(runs, [] if floor_only else names, absent, floor=keeps is not None)
    return BudgetResult(
        rows,
        runs,
        seed_list,
        subset,
        absent,
        flown=len(todo),
        floor_keeps=None if keeps is None else [n for n in table if n in keeps],
        floor_only=floor_only,
    )


def _values(runs: list[dict], case: str, figure: str = FIGURE) -> list[float]:
    """``figure`` of ``case``'s runs that gave one (runs that raised and flights that left their envelope
    give none; markdown() counts the latter)."""
    from sim.experiments.sweep import run_status

    return [r.get(figure, math.nan) for r in runs if r["case"] == case and run_status(r["termination"]) == "ok"]


def _stats(runs: list[dict], case: str) -> tuple[float, float, int]:
    v = np.array(_values(runs, case), float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan, 0
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, int(v.size)


def _ci(runs: list[dict], case: str) -> tuple[float, float]:
    """The 95 % bootstrap interval of ``case``'s mean figure (the runs :func:`_stats` averages)."""
    from sim.harness.stats import bootstrap_interval

    return bootstrap_interval(_values(runs, case), "mean")


def _medians(runs: list[dict], case: str, prefix: str) -> dict:
    """``{prefix}median_m``, ``{prefix}median_ci95_m`` of the figure (against the scored truth) and the same
    against each truth, ``{prefix}median_true_m``, ``{prefix}median_gps_survey_m`` (with ``_ci95_m``; NaN
    without runs)."""
    from sim.harness.stats import bootstrap_interval

    out = {}
    for tag, figure in (("", FIGURE), *((f"_{t}", f) for t, f in FIGURE_BY_TRUTH.items())):
        v = np.array(_values(runs, case, figure), float)
        v = v[np.isfinite(v)]
        out[f"{prefix}median{tag}_m"] = float(np.median(v)) if v.size else math.nan
        out[f"{prefix}median{tag}_ci95_m"] = bootstrap_interval(v, "median")
    return out


def summarise(runs: list[dict], sources: list[str], not_in: list[str] = (), floor: bool = False) -> list[dict]:
    """One row per source: the mean, sd and 95 % bootstrap interval of the mean with only it on and with
    all but it (``only_ci95_m`` / ``all_but_ci95_m``, (low, high) m), over the seeds; the medians with
    their intervals, against the scored truth and against the GPS survey (``only_median_m``,
    ``only_median_gps_survey_m``, ...). ``floor``: a last row ``(floor)``, the GPS floor."""
    rows = []
    labels = ("all", "none") if sources or not floor else ("all",)
    for label in labels + (("floor",) if floor else ()):
        m, sd, n = _stats(runs, label)
        ci = _ci(runs, label)
        med = _medians(runs, label, "only_")
        rows.append(
            {
                "source": f"({label})",
                "only_mean_m": m,
                "only_sd_m": sd,
                "all_but_mean_m": m,
                "all_but_sd_m": sd,
                "n": n,
                "in_scenario": True,
                "only_ci95_m": ci,
                "all_but_ci95_m": ci,
                **med,
                **{k.replace("only_", "all_but_", 1): v for k, v in med.items()},
            }
        )
    floor_row = rows.pop() if floor else None
    for s in sources:
        if s in not_in:
            rows.append(
                {
                    "source": s,
                    "only_mean_m": math.nan,
                    "only_sd_m": math.nan,
                    "all_but_mean_m": math.nan,
                    "all_but_sd_m": math.nan,
                    "n": 0,
                    "in_scenario": False,
                }
            )
            continue
        m1, sd1, n1 = _stats(runs, f"only:{s}")
        m2, sd2, n2 = _stats(runs, f"all_but:{s}")
        rows.append(
            {
                "source": s,
                "only_mean_m": m1,
                "only_sd_m": sd1,
                "all_but_mean_m": m2,
                "all_but_sd_m": sd2,
                "n": min(n1, n2),
                "in_scenario": True,
                "only_ci95_m": _ci(runs, f"only:{s}"),
                "all_but_ci95_m": _ci(runs, f"all_but:{s}"),
                **_medians(runs, f"only:{s}", "only_"),
                **_medians(runs, f"all_but:{s}", "all_but_"),
            }
        )
    if floor_row is not None:  # last: the rows of the sources keep their places
        rows.append(floor_row)
    return rows


def floor_comparison(res: BudgetResult) -> Optional[dict]:
    """The goal of issue #21 against each truth: the medians of the all-on and the GPS-floor runs with
    their 95 % bootstrap intervals, the difference of the medians with its paired interval (the same
    seeds, resampled together) and the verdict against :data:`FLOOR_GOAL_M` (met, missed, or undecided
    when the interval spans it). None without floor runs."""
    from sim.harness.stats import bootstrap_interval, paired_difference_interval, verdict
    from sim.experiments.sweep import run_status

    if getattr(res, "floor_keeps", None) is None:
        return None
    out = {}
    for truth in FIGURE_BY_TRUTH:
        figure = FIGURE_BY_TRUTH[truth]
        by_case: dict[str, dict[int, float]] = {"all": {}, "floor": {}}
        for r in res.runs:
            if r["case"] in by_case and run_status(r["termination"]) == "ok":
                by_case[r["case"]][r["seed"]] = float(r.get(figure, math.nan))
        seeds = sorted(set(by_case["all"]) & set(by_case["floor"]))
        a = np.array([by_case["all"][s] for s in seeds], float)
        f = np.array([by_case["floor"][s] for s in seeds], float)
        ok = np.isfinite(a) & np.isfinite(f)
        a, f = a[ok], f[ok]
        diff_ci = paired_difference_interval(a, f, "median")
        out[truth] = {
            "n": int(a.size),
            "all_median_m": float(np.median(a)) if a.size else math.nan,
            "all_median_ci95_m": bootstrap_interval(a, "median"),
            "floor_median_m": float(np.median(f)) if f.size else math.nan,
            "floor_median_ci95_m": bootstrap_interval(f, "median"),
            "difference_m": float(np.median(a) - np.median(f)) if a.size else math.nan,
            "difference_ci95_m": diff_ci,
            "verdict": verdict(diff_ci, FLOOR_GOAL_M, "below"),
        }
    return out


NOT_IN_SCENARIO = "not in this scenario"


def _in(r: dict) -> bool:
    return bool(r.get("in_scenario", True))


def markdown(res: BudgetResult, title: str) -> str:
    """The budget table as Markdown; with one seed there is no spread, so no "± sd"."""
    all_m = res.rows[0]["only_mean_m"]
    one = len(res.seeds) == 1
    over = (
        "from 1 seed (no spread; --seeds N for mean ± sd)"
        if one
        else f"mean ± sd [95 % bootstrap interval of the mean] over {len(res.seeds)} seeds ({_seed_range(res.seeds)})"
    )
    subset = getattr(res, "subset", None)
    absent = list(getattr(res, "not_in_scenario", []) or [])

    def cell(mean: float, sd: float, ci=None) -> str:
        if one:
            return f"{mean:.2f}"
        lo, hi = ci if ci is not None else (math.nan, math.nan)
        return f"{mean:.2f} ± {sd:.2f}" + (f" [{lo:.2f}, {hi:.2f}]" if math.isfinite(lo) else "")

    if subset:
        head = (
            f"subset: {', '.join(subset)}, every other source off in every row; "
            f"'(all)' = the subset on = {all_m:.2f} m, '(none)' = everything off"
        )
        cols = "| source | only this source on (m) | the subset but this source (m) | subset on minus subset-but (m) |"
    else:
        head = f"'all on' = {all_m:.2f} m (thesis Table 5.1: 11.5 m, 10.9 m with crosswind rejection)"
        cols = "| source | only this source on (m) | all but this source (m) | all on minus all-but (m) |"
    lines = [f"### {title}", "", f"true_average final error (m), {over}; {head}", "", cols, "|---|---|---|---|"]
    for r in res.rows:
        if r["source"] == "(floor)":
            continue  # in the floor section below
        if r["source"].startswith("("):
            lines.append(f"| {r['source']} | {cell(r['only_mean_m'], r['only_sd_m'], r.get('only_ci95_m'))} | | |")
        elif _in(r):
            lines.append(
                f"| {r['source']} | {cell(r['only_mean_m'], r['only_sd_m'], r.get('only_ci95_m'))} | "
                f"{cell(r['all_but_mean_m'], r['all_but_sd_m'], r.get('all_but_ci95_m'))} | "
                f"{all_m - r['all_but_mean_m']:+.2f} |"
            )
    if absent:
        lines += ["", f"{NOT_IN_SCENARIO} (already off in it, so not run; switching them off changes nothing): {', '.join(absent)}"]
    lines += _truths_and_floor(res, subset)
    from sim.experiments.sweep import run_status

    ff = [r for r in getattr(res, "runs", []) if run_status(r.get("termination")) == "flight_failed"]
    if ff:
        lines += [
            "",
            f"{len(ff)} flight(s) left the envelope and are left out of the means: "
            + "; ".join(f"{r['case']} seed {r['seed']}: {r['termination']}" for r in ff[:5])
            + (" ..." if len(ff) > 5 else ""),
        ]
    return "\n".join(lines) + "\n"


def _seed_range(seeds) -> str:
    s = list(seeds)
    if not s:
        return "no seeds"
    return f"seed {s[0]}" if len(s) == 1 else f"seeds {s[0]}-{s[-1]}" if s == list(range(s[0], s[-1] + 1)) else f"seeds {s}"


def _median_cell(median: float, ci) -> str:
    if not math.isfinite(median):
        return "-"
    lo, hi = ci if ci is not None else (math.nan, math.nan)
    return f"{median:.2f}" + (f" [{lo:.2f}, {hi:.2f}]" if math.isfinite(lo) else "")


def _truths_and_floor(res: BudgetResult, subset) -> list[str]:
    """The all-on figure's median against both truths beside Table 5.1, and the GPS floor with the goal
    (markdown lines; none when the runs carry no figure against the survey and there is no floor)."""
    runs = getattr(res, "runs", []) or []
    survey = [r.get(FIGURE_BY_TRUTH["gps_survey"], math.nan) for r in runs if r.get("case") == "all"]
    floor = floor_comparison(res)
    if floor is None and not any(v is not None and math.isfinite(v) for v in survey):
        return []
    lines = [
        "",
        "#### Medians against both truths",
        "",
        f"true_average final error (m), median [95 % bootstrap interval] over {_seed_range(res.seeds)}, against the true "
        "position and against the "
        "target's GPS survey (the thesis's truth: the GPS error common to aircraft and survey cancels; docs/scoring.md)"
        + ("" if subset else ", beside thesis Table 5.1 (one flight against its GPS survey)"),
        "",
        "| case | true position | GPS survey |",
        "|---|---|---|",
    ]
    for label, case in (("all on", "(all)"), ("GPS floor", "(floor)"), ("all off", "(none)")):
        row = next((r for r in res.rows if r["source"] == case), None)
        if row is None or not row.get("n"):
            continue
        t = _median_cell(row.get("only_median_true_m", math.nan), row.get("only_median_true_ci95_m"))
        g = _median_cell(row.get("only_median_gps_survey_m", math.nan), row.get("only_median_gps_survey_ci95_m"))
        lines.append(f"| {label} | {t} | {g} |")
    if not subset:
        lines.append("| thesis Table 5.1 (no wind correction / crosswind rejected) | | 11.5 / 10.9 |")
    if floor is not None:
        keeps = ", ".join(res.floor_keeps or [])
        lines += [
            "",
            f"GPS floor: the same flight with every source off but {keeps} (a perfect estimator of everything but the "
            "GPS error"
            + ("; the wind as flown, estimated from the GPS velocity and a perfect pitot" if "wind_crab" in keeps else "")
            + f"). Goal (issue #21): the all-on median within {FLOOR_GOAL_M:.1f} m of the floor's, i.e. at most that much above "
            "it (a floor: below it is no miss); met when the whole "
            "95 % interval of the difference (paired over the seeds) is below it, missed when it is above, undecided "
            "when it spans it.",
            "",
            "| truth | all on | floor | all on minus floor | goal |",
            "|---|---|---|---|---|",
        ]
        for truth, f in floor.items():
            lo, hi = f["difference_ci95_m"]
            diff = (
                "-"
                if not math.isfinite(f["difference_m"])
                else f"{f['difference_m']:+.2f}" + (f" [{lo:+.2f}, {hi:+.2f}]" if math.isfinite(lo) else "")
            )
            lines.append(
                f"| {TRUTH_LABEL[truth]} | {_median_cell(f['all_median_m'], f['all_median_ci95_m'])} | "
                f"{_median_cell(f['floor_median_m'], f['floor_median_ci95_m'])} | {diff} | {f['verdict']} (n {f['n']}) |"
            )
    return lines


# What `uavloc budget` writes into --out; the files other commands write there (never replaced).
OWN_FILES = ("budget.csv", "budget.md", "budget.png", "runs.csv")
MANIFEST = "budget_manifest.json"  # (sim.output.report.BUDGET_MANIFEST)
MANIFEST_FORMAT = 2  # 2: each run's figure against both truths (true, gps_survey) in the log; the GPS floor
_BUDGET_RUNS_HEAD = ["case", "seed"]  # the head of a budget's runs.csv (as sim.output.report tells it)

# The budget's resumable folder (sim.harness.resume): its manifest, the settings that define its runs and
# the option that sets each, its outputs (what --force deletes). A folder with the outputs and no
# manifest is an older uavloc's budget: it has no run log to resume from.
SPEC = Resumable(
    kind="budget",
    manifest=MANIFEST,
    compared=("version", "scenario", "fixed", "seeds", "duration_s", "render", "sources", "floor_only", "scenes"),
    set_by={
        "scenes": "the scene file or its heightmap changed since; restore it to resume",
        "scenario": "SCENARIO, its file's contents",
        "fixed": "--set",
        "seeds": "--seeds / --seed-start",
        "duration_s": "--duration",
        "render": "--render / --no-render",
        "sources": "--sources",
        "floor_only": "--floor",
    },
    defaults={"floor_only": False},
    own_files=OWN_FILES,
    older=OWN_FILES,
    opaque=("scenario", "version", "scenes"),
)


def _manifest(doc: dict, source, fixed, seeds: list[int], duration_s, render: bool, sources, floor_only: bool = False) -> dict:
    return {
        "floor_only": bool(floor_only),
        "version": versions(MANIFEST_FORMAT),
        "scenario_source": str(source),
        "scenario": doc,
        "fixed": list(fixed),
        "seeds": list(seeds),
        "duration_s": duration_s,
        "render": bool(render),
        "sources": None if sources is None else list(sources),
    }


def _other_files() -> tuple[str, ...]:
    from sim.output import report
    from sim.output.run_folder import RUN_FILES

    names = (
        RUN_FILES
        + report.SWEEP_RESULTS
        + report.SWEEP_MARKERS
        + ("summary.csv", "errors.png")
        + (report.STUDY_FILE, report.STUDY_MANIFEST, report.COMPARE_MANIFEST)
        + report.COMPARE_FILES
    )
    return tuple(dict.fromkeys(n for n in names if n not in SPEC.files))


def _runs_csv_is_budgets(out: Path) -> bool:
    try:
        with open(out / "runs.csv", encoding="utf-8", errors="replace") as fh:
            head = [c.strip() for c in fh.readline().strip().split(",")]
    except OSError:
        return False
    return head[: len(_BUDGET_RUNS_HEAD)] == _BUDGET_RUNS_HEAD


def check_out_folder(out: Path, force: bool = False, resume: bool = False) -> list[str]:
    """Before any run: :class:`UavlocInputError` if ``out`` holds another command's files (a run,
    sweep, study or compare folder; even with ``force``), or an earlier budget's files that cannot be
    resumed (an older uavloc's: no budget_manifest.json) without ``force``, or (``resume``) no budget to
    go on with. Returns the budget's own files there (what ``force`` deletes before the first run)."""
    from sim.output.outdir import refuse_foreign_folder

    out = Path(out)
    if resume and force:
        raise UavlocInputError("--resume and --force: choose one (--force starts the budget afresh)")
    from sim.output.report import folder_owner

    if folder_owner(out) == "files":  # only files no uavloc command wrote: the rule of every command
        refuse_foreign_folder(out, "budget")
    if not out.is_dir():
        mine: list[str] = []
    else:
        other = [n for n in _other_files() if (out / n).exists()]
        if (out / "runs.csv").exists() and not _runs_csv_is_budgets(out):
            other.append("runs.csv (not a budget's: its header is not case,seed,...)")
        if (out / LOG).exists() and not (out / MANIFEST).exists():
            other.append(f"{LOG} (not a budget's: no {MANIFEST} beside it)")
        if other:
            raise UavlocInputError(
                f"--out {out}: the folder holds another command's files ({', '.join(other)}); "
                "uavloc budget does not write there (not even with --force): give a new folder"
            )
        mine = [n for n in SPEC.files if (out / n).exists()]
        older = [n for n in OWN_FILES if (out / n).exists()]
        if older and not (out / MANIFEST).exists() and not force:
            raise UavlocInputError(
                f"--out {out}: the folder holds an earlier budget ({', '.join(older)}) written by an older uavloc "
                f"(no {MANIFEST}), which cannot be resumed; give a new folder, or add --force to replace those files"
            )
    if resume and not (out / MANIFEST).is_file():
        raise UavlocInputError(
            f"--resume: --out {out} holds no budget to go on with (no {MANIFEST}); leave out --resume to start one there"
        )
    return mine


def write_outputs(res: BudgetResult, out: Path, title: str) -> dict[str, Path]:
    """budget.csv, budget.md, budget.png and runs.csv into ``out``, each to a temporary name, then renamed."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / "budget.csv", "md": out / "budget.md", "png": out / "budget.png", "runs": out / "runs.csv"}

    def table(rows: list[dict]) -> Callable[[Path], None]:
        def write(tmp: Path) -> None:
            with open(tmp, "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)

        return write

    atomic_write(paths["csv"], table(res.rows))
    atomic_write(paths["runs"], table(res.runs))
    write_text(paths["md"], markdown(res, title))
    plot(res, paths["png"], title)
    return paths


def plot(res: BudgetResult, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in res.rows if not r["source"].startswith("(") and _in(r)]
    subset = getattr(res, "subset", None)
    y = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(7.5, 0.45 * len(rows) + 1.8))
    h = 0.38
    ax.barh(y - h / 2, [r["only_mean_m"] for r in rows], h, xerr=[r["only_sd_m"] for r in rows], label="only this source on")
    ax.barh(
        y + h / 2,
        [r["all_but_mean_m"] for r in rows],
        h,
        xerr=[r["all_but_sd_m"] for r in rows],
        label="the subset but this source" if subset else "all but this source",
    )
    all_m, none_m = res.rows[0]["only_mean_m"], res.rows[1]["only_mean_m"]
    ax.axvline(all_m, color="k", lw=1, label=f"{'the subset' if subset else 'all'} on ({all_m:.1f} m)")
    ax.axvline(none_m, color="grey", lw=1, ls=":", label=f"all off ({none_m:.1f} m)")
    if not subset:  # with a subset the other sources are off: no comparison with the thesis's flight
        ax.axvline(11.5, color="r", lw=1, ls="--", label="thesis Table 5.1 (11.5 m)")
    ax.set_yticks(y, [r["source"] for r in rows])
    ax.invert_yaxis()
    ax.set_xlabel("true_average final error (m)")
    absent = list(getattr(res, "not_in_scenario", []) or [])
    note = ([f"subset: {', '.join(subset)} (every other source off)"] if subset else []) + (
        [f"{NOT_IN_SCENARIO}: {', '.join(absent)}"] if absent else []
    )
    ax.set_title("\n".join([title] + note), fontsize=10 if not note else 8)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)
    return path
