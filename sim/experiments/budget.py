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

FIGURE = "true_average_final_error_m"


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


def budget_cases(table: dict[str, tuple[str, ...]], subset: Optional[list[str]] = None, skip: tuple[str, ...] = ()) -> list[BudgetCase]:
    """The runs of a budget over ``table`` (every source of the scenario); ``subset``: the sources
    budgeted (default all of ``table``), every other source of ``table`` off in every case; ``skip``:
    sources of the subset with no only / all-but cases (not in the scenario).

    A case is the set of sources switched off; its overrides are theirs, in ``table`` order (so the
    ``none`` and ``only X`` runs of a subset are the full budget's, override for override)."""
    names = list(table) if subset is None else list(subset)
    unknown = [n for n in names if n not in table]
    if unknown:
        raise UavlocInputError(f"budget: sources {unknown} are not in the table {sorted(table)}")
    outside = set(table) - set(names)

    def off(sources: set) -> tuple[str, ...]:
        return tuple(o for n, ovs in table.items() if n in sources for o in ovs)

    cases = [BudgetCase("all", off(outside)), BudgetCase("none", off(set(table)))]
    for name in names:
        if name in skip:
            continue
        cases.append(BudgetCase(f"only:{name}", off(set(table) - {name})))
        cases.append(BudgetCase(f"all_but:{name}", off(outside | {name})))
    return cases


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
    return run_point(doc, SweepPoint(0, ovs, (), seed), render)


@dataclass
class BudgetResult:
    rows: list[dict]  # one per source: source, only mean/sd, all_but mean/sd, n, in_scenario (+ all, none rows)
    runs: list[dict]  # every run: label, seed, figure, termination
    seeds: list[int]
    subset: Optional[list[str]] = None  # --sources: the sources budgeted (every other one off in every run)
    not_in_scenario: list[str] = field(default_factory=list)  # sources already off in the scenario (not run)
    flown: int = 0  # runs flown by this call (the others were in the folder's run log)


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
) -> BudgetResult:
    """Run the budget of ``scenario`` (name or path); ``sources``: a subset (every other source off in
    every run); ``fixed``: overrides for every run; ``table``: a source table to use instead of
    :func:`sources_for` (all of it, or ``sources`` of it). ``out_dir``: the budget's resumable folder
    (its manifest and run log; the runs logged there are not flown again; ``force``: its own files
    deleted first; ``resume``: refused unless it holds a budget to go on with). ``progress(done, total)``
    counts the runs logged earlier as done."""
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
    cases = budget_cases(table, names, skip=tuple(absent))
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
        man = _manifest(doc, path, fixed, seed_list, duration_s, render, names if subset else None)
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
                    "raw_median_error_m": r.get("raw_median_error_m", math.nan),
                    "termination": r.get("termination", ""),
                }
            )
    return BudgetResult(summarise(runs, names, absent), runs, seed_list, subset, absent, flown=len(todo))


def _stats(runs: list[dict], case: str) -> tuple[float, float, int]:
    from sim.experiments.sweep import run_status

    # runs that raised and flights that left their envelope give no figure (markdown() counts the latter)
    v = np.array([r[FIGURE] for r in runs if r["case"] == case and run_status(r["termination"]) == "ok"], float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan, 0
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, int(v.size)


def _ci(runs: list[dict], case: str) -> tuple[float, float]:
    """The 95 % bootstrap interval of ``case``'s mean figure (the runs :func:`_stats` averages)."""
    from sim.experiments.sweep import run_status
    from sim.harness.stats import bootstrap_interval

    return bootstrap_interval([r[FIGURE] for r in runs if r["case"] == case and run_status(r["termination"]) == "ok"], "mean")


def summarise(runs: list[dict], sources: list[str], not_in: list[str] = ()) -> list[dict]:
    """One row per source: the mean, sd and 95 % bootstrap interval of the mean with only it on and with
    all but it (``only_ci95_m`` / ``all_but_ci95_m``, (low, high) m), over the seeds."""
    rows = []
    for label in ("all", "none"):
        m, sd, n = _stats(runs, label)
        ci = _ci(runs, label)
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
            }
        )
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
            }
        )
    return rows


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
        else f"mean ± sd [95 % bootstrap interval of the mean] over {len(res.seeds)} seeds"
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


# What `uavloc budget` writes into --out; the files other commands write there (never replaced).
OWN_FILES = ("budget.csv", "budget.md", "budget.png", "runs.csv")
MANIFEST = "budget_manifest.json"  # (sim.output.report.BUDGET_MANIFEST)
MANIFEST_FORMAT = 1
_BUDGET_RUNS_HEAD = ["case", "seed"]  # the head of a budget's runs.csv (as sim.output.report tells it)

# The budget's resumable folder (sim.harness.resume): its manifest, the settings that define its runs and
# the option that sets each, its outputs (what --force deletes). A folder with the outputs and no
# manifest is an older uavloc's budget: it has no run log to resume from.
SPEC = Resumable(
    kind="budget",
    manifest=MANIFEST,
    compared=("version", "scenario", "fixed", "seeds", "duration_s", "render", "sources", "scenes"),
    set_by={
        "scenes": "the scene file or its heightmap changed since; restore it to resume",
        "scenario": "SCENARIO, its file's contents",
        "fixed": "--set",
        "seeds": "--seeds / --seed-start",
        "duration_s": "--duration",
        "render": "--render / --no-render",
        "sources": "--sources",
    },
    own_files=OWN_FILES,
    older=OWN_FILES,
    opaque=("scenario", "version", "scenes"),
)


def _manifest(doc: dict, source, fixed, seeds: list[int], duration_s, render: bool, sources) -> dict:
    return {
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
