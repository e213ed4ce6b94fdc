"""The thesis reproduction study: many seeds of ``thesis_orbit`` against chapters 4 and 5.

For each seed the flight is run twice, without and with the crosswind
rejection of thesis ch. 5 (``mission.reject_crosswind_deg``). Raw per-sample
errors are pooled over seeds and their 95th percentile is set beside the
Monte Carlo 95 % radius of :mod:`localization.sensitivity` evaluated at the
flown geometry (median gimbal and attitude of the pooled samples) with the
scenario's own error budget (U = 2 sigma). Filtered final errors are set
beside Table 5.1. Nothing here is tuned to match the thesis.

Reliability: every finished run is kept. With ``out_dir`` the study's folder is resumable
(:mod:`sim.harness.resume`): ``study_manifest.json`` (the scenario document, seeds, rejection angle,
duration, camera, versions) and ``runs.jsonl``, one line per run (keyed by seed and rejection; its
pooled errors and geometry with it) appended (flush + fsync) as it finishes; a rerun with the same
settings flies only the runs not in the log, and its figures equal an uninterrupted study's. On Ctrl-C
the study stops, and returns what it has with ``interrupted=True`` (or re-raises KeyboardInterrupt if
no run finished). Runs that failed (``termination: error: ...``) are counted in ``failed`` and left
out of the statistics (and flown again by a rerun). :func:`study_payload` is the JSON form with every
NaN as null.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from sim.harness.stats import bootstrap_interval

from localization.sensitivity import Nominal, Uncertainty, monte_carlo
from sim.config.scenario import Scenario
from sim.experiments.sweep import (
    map_unordered,
    run_overrides,
    scenario_document,
    scenario_from_document,
)
from sim.harness.resume import Resumable, ResumableFolder, scene_hashes, versions
from sim.harness.resume import json_safe as _json_safe

MANIFEST = "study_manifest.json"  # (sim.output.report.STUDY_MANIFEST)
MANIFEST_FORMAT = 2  # 2: each run's final errors against both truths (true, gps_survey) in the log
# The study's resumable folder (sim.harness.resume). A study.json without the manifest is an older
# uavloc's study: it has no run log to resume from.
SPEC = Resumable(
    kind="study",
    manifest=MANIFEST,
    compared=("version", "scenario", "seeds", "seed_start", "reject_crosswind_deg", "duration_s", "render", "scenes"),
    set_by={
        "scenes": "the scene file or its heightmap changed since; restore it to resume",
        "scenario": "--scenario, its file's contents",
        "seeds": "--seeds",
        "seed_start": "--seed-start",
        "reject_crosswind_deg": "--reject-crosswind-deg",
        "duration_s": "--duration",
        "render": "--render / --no-render",
    },
    own_files=("runs.csv", "study.json"),
    defaults={"seed_start": 0},
    older=("study.json", "runs.csv"),
    opaque=("scenario", "version", "scenes"),
)

TRUTHS = ("true", "gps_survey")  # the truths every run is scored against (sim.harness.scoring)

# Thesis Table 5.1: converged error (m) without / with wind correction.
THESIS_TABLE_5_1 = {
    "true_average": (11.5, 10.9),
    "moving_average": (12.0, 11.9),
    "rls": (11.5, 10.9),
    "kalman": (12.2, 11.6),
}


def _total(e) -> float:
    return math.hypot(e.noise_sigma, e.bias_sigma)


def uncertainty_of(scn: Scenario) -> Uncertainty:
    """The scenario's error budget as Table 4.1 bounds (U = 2 sigma, noise and bias combined).

    Heading: with ``gps_course`` the reported heading is the ground course, so
    its error is the crab angle, asin(w_perp / Va), which over an orbit has an
    RMS of asin(w / Va) / sqrt(2); with ``true`` it is zero.
    """
    t = scn.telemetry
    att = 2 * _total(t.attitude.static_deg)
    crab_rms_deg = math.degrees(math.asin(min(1.0, scn.wind.steady.speed_mps / scn.mission.airspeed_mps))) / math.sqrt(2)
    yaw = {"ahrs": att, "true": 0.0, "gps_course": 2 * crab_rms_deg}[t.heading_source]
    gim = 2 * scn.gimbal.bias_sigma_deg
    gps = 2 * _total(t.gps.horizontal_m)
    pix = 2 * scn.camera.pixel_noise_px
    return Uncertainty(
        gimbal_az_deg=max(gim, 1e-9), gimbal_el_deg=max(gim, 1e-9), roll_deg=max(att, 1e-9),
        pitch_deg=max(att, 1e-9), yaw_deg=max(yaw, 1e-9), north_m=max(gps, 1e-9), east_m=max(gps, 1e-9),
        altitude_m=max(2 * _total(t.baro_altitude_m), 1e-9), pixel_x=max(pix, 1e-9), pixel_y=max(pix, 1e-9),
    )  # aligned by hand # fmt: skip


def cell_stats(values, thesis_m: float) -> dict:
    """One study cell over its seeds: the median and the mean with their 95 % bootstrap intervals, the
    sd, the seed count, and where the median's interval lies against the thesis's one flight
    (``vs_thesis``: below, above, or undecided when the interval spans it)."""
    from sim.harness.stats import side_of

    v = np.array([x for x in values if x is not None], float)
    v = v[np.isfinite(v)]
    med_ci = bootstrap_interval(v, "median")
    return {
        "n": int(v.size),
        "median_m": float(np.median(v)) if v.size else math.nan,
        "median_ci95_m": med_ci,
        "mean_m": float(v.mean()) if v.size else math.nan,
        "sd_m": float(v.std(ddof=1)) if v.size > 1 else (0.0 if v.size else math.nan),
        "mean_ci95_m": bootstrap_interval(v, "mean"),
        "vs_thesis": side_of(med_ci, thesis_m) if math.isfinite(thesis_m) else "undecided",
    }


def _estimators(metrics: dict) -> dict:
    return metrics.get("estimators", metrics.get("filters")) or {}


def _run(scenario_doc: dict, overrides: tuple[str, ...], render: bool) -> dict:
    """One study flight of the scenario document (a dict, also on Dask workers)."""
    from sim.loop import run_scenario
    from sim.output.run_folder import compute_metrics, samples_frame

    from sim.harness.scoring import final_errors_by_truth

    scn = scenario_from_document(scenario_doc, overrides)
    res = run_scenario(scn, render=render)
    df = samples_frame(res)
    metrics = compute_metrics(res)
    by_truth = final_errors_by_truth(res)  # every filter's final error against the true position and its GPS survey
    if len(df) and "used" in df:
        used = df[df["used"].astype(bool)]
        err = used["err_m"].dropna().to_numpy()
        geom = used[["gimbal_az_deg", "gimbal_el_deg", "roll_deg", "pitch_deg"]].to_numpy()
    else:
        err, geom = np.empty(0), np.empty((0, 4))
    return {
        "seed": scn.seed,
        "reject": scn.mission.reject_crosswind_deg,
        "metrics": metrics,
        "err_m": err,
        "geometry": geom,
        "failed": str(metrics.get("termination", "")).startswith("error"),
        "flight_failed": bool(metrics.get("flight_failed", False)),
        "by_truth": by_truth,
    }


def _log_row(r: dict) -> dict:
    """What the run log keeps of one study flight (:func:`_run`): what the figures and runs.csv are made of."""
    m = r["metrics"]
    return {
        "seed": r["seed"],
        "reject": r["reject"],
        "metrics": {
            "termination": m.get("termination"),
            "flight_failed": bool(m.get("flight_failed", False)),
            "raw": {"p95_error_m": (m.get("raw") or {}).get("p95_error_m")},
            "estimators": {n: {"final_error_m": f["final_error_m"]} for n, f in _estimators(m).items()},
        },
        "err_m": r["err_m"],
        "geometry": r["geometry"],
        "failed": bool(r["failed"]),
        "flight_failed": bool(r["flight_failed"]),
        "by_truth": r.get("by_truth", {}),
    }


def _from_log(row: dict) -> dict:
    """A study flight as :func:`_run` gives it, from its run log row (:func:`_log_row`, read back)."""
    return {
        **row,
        "err_m": np.asarray(row["err_m"], float),
        "geometry": np.asarray(row["geometry"], float).reshape(-1, 4),
    }


def _run_row(r: dict) -> dict:
    m = r["metrics"]
    return {
        "seed": r["seed"],
        "reject_crosswind_deg": r["reject"],
        "termination": m.get("termination"),
        "flight_failed": bool(m.get("flight_failed", False)),
        "raw_p95_error_m": (m.get("raw") or {}).get("p95_error_m"),
        **{f"{n}_final_error_m": f["final_error_m"] for n, f in _estimators(m).items()},
        **{f"{n}_final_error_{t}_m": e for t, errs in (r.get("by_truth") or {}).items() for n, e in errs.items()},
    }


class StudyFailedError(RuntimeError):
    """No run of the study gave a figure; ``runs`` holds the rows of every run that finished or failed
    (the CLI writes them, so nothing flown is lost)."""

    def __init__(self, message: str, runs: list):
        super().__init__(message)
        self.runs = runs


@dataclass(frozen=True)
class StudyResult:
    seeds: int
    reject_crosswind_deg: float
    raw_p95_m: dict  # {"without": x, "with": x}: pooled 95th percentile of raw errors
    mc_r95_m: float  # Monte Carlo 95 % radius at the flown geometry
    mc_nominal: Nominal
    filters: dict  # name -> {"without": (mean, std), "with": (mean, std), "thesis": (without, with),
    #                         "without_mean_ci95_m": (low, high), "with_mean_ci95_m": (low, high),
    #                         "by_truth": {truth: {"without"|"with": cell_stats(...)}}}: the first keys
    #                         against the scored truth (scoring.truth), by_truth against both
    runs: list  # per-run metrics rows
    interrupted: bool = False  # Ctrl-C: the figures are over the runs that finished
    failed: list = field(default_factory=list)  # rows of runs that ended in an error (left out of the figures)
    flight_failed: int = 0  # runs whose flight left the envelope (in ``runs``, left out of the figures)
    runs_in_figures: dict = field(default_factory=dict)  # {"without": n, "with": n}: the runs each column is over

    @property
    def p95_over_r95(self) -> float:
        return self.raw_p95_m["without"] / self.mc_r95_m if self.mc_r95_m > 0 else math.nan


def study_payload(res: StudyResult) -> dict:
    """The JSON form of a study (``uavloc study --json`` / study.json): every NaN and inf as null."""
    return _json_safe(
        {
            "seeds": res.seeds,
            "reject_crosswind_deg": res.reject_crosswind_deg,
            "raw_p95_m": res.raw_p95_m,
            "mc_r95_m": res.mc_r95_m,
            "p95_over_r95": res.p95_over_r95,
            "mc_nominal": asdict(res.mc_nominal),
            "estimators": res.filters,
            "runs_finished": len(res.runs),
            "runs_failed": len(res.failed),
            "runs_flight_failed_excluded": res.flight_failed,
            "runs_in_figures": res.runs_in_figures,
            "interrupted": res.interrupted,
        }
    )


def dumps_study(res: StudyResult) -> str:
    """``study_payload`` as strict JSON text (``allow_nan=False``: a NaN would be a bug, not a figure)."""
    return json.dumps(study_payload(res), indent=2, allow_nan=False) + "\n"


def thesis_study(
    seeds: int = 20,
    *,
    scenario: str = "thesis_orbit",
    reject_crosswind_deg: float = 30.0,
    render: bool = False,
    duration_s: Optional[float] = None,
    workers: int = 1,
    scheduler: Optional[str] = None,
    on_run: Callable[[dict], None] | None = None,
    mc_samples: int = 100_000,
    out_dir: Optional[Path] = None,
    force: bool = False,
    resume: bool = False,
    seed_start: int = 0,
) -> StudyResult:
    """Run the study. ``out_dir``: its resumable folder (the manifest and the run log, one line per
    finished run; the runs logged there are not flown again; ``force``: its own files deleted first;
    ``resume``: refused unless it holds a study to go on with; ``seed_start``: the first seed, e.g. the
    evaluation seeds' 100000). ``on_run(run)`` is called for each run,
    logged earlier or flown now, as the run log holds it."""
    doc, source = scenario_document(scenario)
    base = scenario_from_document(doc, (), str(source))
    extra = run_overrides((), duration_s)
    # The rejection needs the wind the operator knows. As in the thesis, whose operators knew the wind
    # they flew in, the study gives them a perfect forecast, the scenario's steady wind, unless the
    # scenario gives its own forecast (operator.wind_forecast): the harness says so, the station never
    # reads the true wind.
    w = base.wind.steady
    forecast = (
        ()
        if base.operator.wind_forecast is not None
        else (f"operator.wind_forecast={{speed_mps: {w.speed_mps!r}, from_deg: {w.from_deg!r}}}",)
    )
    jobs, keys = [], []
    scene_files: set = set()
    for seed in range(seed_start, seed_start + seeds):  # (the evaluation seeds: seed_start 100000)
        for reject in (None, reject_crosswind_deg):
            ov = extra + (f"seed={seed}", f"mission.reject_crosswind_deg={'null' if reject is None else reject}")
            if reject is not None:
                ov += forecast
            scene_files.add(scenario_from_document(doc, ov, str(source)).scene.file)  # every job valid before the first flight
            jobs.append((doc, ov, render))
            keys.append((seed, None if reject is None else float(reject)))
    folder = None
    if out_dir is not None:
        man = {
            "version": versions(MANIFEST_FORMAT),
            "scenario_source": str(source),
            "scenario": doc,
            "seeds": int(seeds),
            "seed_start": int(seed_start),
            "reject_crosswind_deg": float(reject_crosswind_deg),
            "duration_s": duration_s,
            "render": bool(render),
            "scenes": scene_hashes(scene_files),
        }
        folder = ResumableFolder.open(Path(out_dir), SPEC, man, keys=set(keys), force=force, resume=resume, where=str(source))
    out: dict[int, dict] = {i: _from_log(folder.done[k]) for i, k in enumerate(keys) if k in folder.done} if folder else {}
    failed: dict[int, dict] = {}
    if on_run is not None:
        for i in sorted(out):
            on_run(out[i])
    todo = [i for i in range(len(jobs)) if i not in out]
    interrupted = False

    def take(i: int, logged: dict) -> dict | None:
        """Job ``i``'s logged row into ``out`` or ``failed``; the flight (None for a job that raised)."""
        if "job" in logged:  # the row of a job that raised
            failed[i] = logged
            return None
        r = _from_log(logged)  # the same figures from a fresh run as from a resumed one
        if r["failed"]:
            failed[i] = _run_row(r)
        else:
            out[i] = r
        return r

    try:
        for j, r in map_unordered(_run, [jobs[i] for i in todo], workers=workers, scheduler=scheduler):
            i = todo[j]
            if isinstance(r, BaseException):
                row = {"job": list(jobs[i][1]), "termination": f"error: {type(r).__name__}: {r}"}
                take(i, folder.append(keys[i], row, ok=False) if folder is not None else _json_safe(row))
                continue
            flown = take(i, folder.append(keys[i], _log_row(r), ok=not r["failed"]) if folder is not None else _json_safe(_log_row(r)))
            if on_run is not None and flown is not None:
                on_run(flown)
    except KeyboardInterrupt:
        if folder is not None:  # a run logged as Ctrl-C came (append delivers it after the line): counted too
            for i in todo:
                k = keys[i]
                if i not in out and i not in failed and (k in folder.done or k in folder.failed):
                    take(i, folder.done[k] if k in folder.done else folder.failed[k])
        if not out:
            raise
        interrupted = True
    finally:
        if folder is not None:
            folder.close()
    runs, fails = [out[i] for i in sorted(out)], [failed[i] for i in sorted(failed)]  # in job order, however they finished
    return _summarise(base, runs, fails, seeds, reject_crosswind_deg, mc_samples, interrupted)


def _summarise(
    base: Scenario, out: list, failed: list, seeds: int, reject_crosswind_deg: float, mc_samples: int, interrupted: bool
) -> StudyResult:
    all_out, out = out, [r for r in out if not r.get("flight_failed")]  # failed flights: no figures
    without = [r for r in out if r["reject"] is None]
    with_ = [r for r in out if r["reject"] is not None]
    pooled = {k: np.concatenate([r["err_m"] for r in rs] or [np.empty(0)]) for k, rs in (("without", without), ("with", with_))}
    flown = np.concatenate([r["geometry"] for r in without] or [np.empty((0, 4))])
    if not len(flown):
        flown = np.concatenate([r["geometry"] for r in out] or [np.empty((0, 4))])
    if not len(flown):
        raise StudyFailedError(
            f"study: no run produced a used sample ({len(failed)} failed, {len(all_out) - len(out)} flights failed); nothing to compare",
            sorted((_run_row(r) for r in all_out), key=lambda r: r["seed"]) + list(failed),
        )
    geom = np.median(flown, axis=0)
    nominal = Nominal(
        gimbal_az_deg=float(geom[0]),
        gimbal_el_deg=float(geom[1]),
        roll_deg=float(geom[2]),
        pitch_deg=float(geom[3]),
        yaw_deg=0.0,
        altitude_m=base.mission.altitude_m,
        pixel_x=base.camera.width_px / 2,
        pixel_y=base.camera.height_px / 2,
        focal_px=base.camera.fx_px,
    )
    mc = monte_carlo(nominal, uncertainty_of(base), samples=mc_samples, seed=0)
    filters = {}
    for name in [e.name for e in base.estimators]:
        row = {}
        for key, rs in (("without", without), ("with", with_)):
            vals = np.array([_estimators(r["metrics"]).get(name, {}).get("final_error_m") for r in rs], float)
            vals = vals[np.isfinite(vals)]
            row[key] = (float(vals.mean()), float(vals.std(ddof=1)) if vals.size > 1 else 0.0) if vals.size else (math.nan, math.nan)
            row[f"{key}_mean_ci95_m"] = bootstrap_interval(vals, "mean")  # the mean's 95 % bootstrap interval
        row["thesis"] = THESIS_TABLE_5_1.get(name, (math.nan, math.nan))
        row["by_truth"] = {
            truth: {
                key: cell_stats(
                    [((r.get("by_truth") or {}).get(truth) or {}).get(name) for r in rs], row["thesis"][0 if key == "without" else 1]
                )
                for key, rs in (("without", without), ("with", with_))
            }
            for truth in TRUTHS
        }
        filters[name] = row
    runs = [_run_row(r) for r in all_out]
    return StudyResult(
        seeds=seeds,
        reject_crosswind_deg=reject_crosswind_deg,
        raw_p95_m={k: float(np.percentile(v, 95)) if v.size else math.nan for k, v in pooled.items()},
        mc_r95_m=float(mc.r95_m),
        mc_nominal=nominal,
        filters=filters,
        runs=sorted(runs, key=lambda r: (r["seed"], r["reject_crosswind_deg"] is not None)),
        interrupted=interrupted,
        failed=failed,
        flight_failed=len(all_out) - len(out),
        runs_in_figures={"without": len(without), "with": len(with_)},
    )
