"""Run outputs: ``metrics.json`` and ``samples.csv`` from a :class:`sim.loop.RunResult`."""

from __future__ import annotations

import csv
import json
import math
import numbers
import os
import time
from pathlib import Path

import numpy as np

from sim.harness.sample import SAMPLE_COLUMNS, columns  # noqa: F401  (the samples.csv columns)
from sim.loop import envelope_failure

# error_m_after keys: seconds after the first localised sample.
ERROR_AFTER_S = (10, 50)


def sample_columns(result) -> list[str]:
    """samples.csv's columns: the fixed and estimator columns, then any extra columns the
    ``localization`` options add (``wind_north_mps``, ``wind_east_mps``, ``airspeed_scale``,
    ``est_down_m``), in the order the rows give them."""
    cols = columns(result.estimator_names)
    known = set(cols)
    extra = [k for k in (result.samples[0] if result.samples else {}) if k not in known]
    n_fixed = len(SAMPLE_COLUMNS)
    return cols[:n_fixed] + extra + cols[n_fixed:]


def samples_frame(result):
    """samples.csv as a pandas DataFrame (pandas is imported here, for the callers that want a frame)."""
    import pandas as pd

    return pd.DataFrame(result.samples, columns=sample_columns(result))


_FLOAT_CELLS = {float, type(None)}


def _missing(v) -> bool:
    return v is None or (isinstance(v, float) and v != v)


class _Table:
    """The samples as columns of Python values (what :func:`samples_frame` holds, without pandas):
    ``col(name)`` a list with None for missing cells; ``floats(name)`` the column as float64."""

    def __init__(self, result):
        self.names = sample_columns(result)
        rows = result.samples
        self.n = len(rows)
        self._cols = {c: [r.get(c) for r in rows] for c in self.names}

    def __len__(self) -> int:
        return self.n

    def __contains__(self, name) -> bool:
        return name in self._cols

    def col(self, name: str) -> list:
        return self._cols[name]

    def floats(self, name: str) -> np.ndarray:
        return np.array([np.nan if v is None else v for v in self._cols[name]], float)

    def csv_cells(self, name: str) -> list[str]:
        """The column as pandas' ``to_csv(float_format="%.6f")`` writes it: the column's dtype is
        inferred as pandas does (bools -> bool, ints -> int64, numbers -> float64 with NaN for
        missing cells, else object) and formatted by it (float64: "%.6f", NaN: "")."""
        vals = self._cols[name]
        types = set(map(type, vals))
        if types <= _FLOAT_CELLS and float in types:  # the common column (floats, NaN or None missing): float64
            return ["" if v is None or v != v else "%.6f" % v for v in vals]  # (NaN != NaN)
        present = [v for v in vals if not _missing(v)]
        n_missing = len(vals) - len(present)
        if present and all(isinstance(v, (bool, np.bool_)) for v in present):
            kind = "bool" if not n_missing else "object"
        elif present and all(isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_)) for v in present):
            kind = "int" if not n_missing else "float"
        elif all(isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) for v in present):
            kind = "float"  # (an all-missing column too: float64 NaN)
        else:
            kind = "object"
        if kind == "float":
            return ["" if _missing(v) else "%.6f" % float(v) for v in vals]
        if kind == "int":
            return [str(int(v)) for v in vals]
        if kind == "bool":
            return [str(bool(v)) for v in vals]
        return ["" if _missing(v) else str(v) for v in vals]


def write_samples_csv(result, path: Path, table: "_Table | None" = None) -> None:
    """samples.csv, byte for byte what ``samples_frame(result).to_csv(path, index=False,
    float_format="%.6f")`` writes, with the csv module (no pandas)."""
    t = _Table(result) if table is None else table
    cells = [t.csv_cells(c) for c in t.names]
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(t.names)
        w.writerows(zip(*cells))


def wind_metrics(result, df) -> dict | None:
    """The ``wind`` block of metrics.json (``localization.wind: estimate`` only): the last wind
    estimate the ground station held at a detection against the true steady wind (air-mass
    velocity north, east, m/s; turbulence and gusts are not in the truth). ``df``: the samples
    (:func:`samples_frame`, or the table :func:`compute_metrics` builds)."""
    scn = result.scenario
    if scn.localization.wind != "estimate":
        return None
    from localization.wind import wind_from_meteo

    if not isinstance(df, _Table):
        df = _Table(result)
    true = wind_from_meteo(scn.wind.steady.speed_mps, scn.wind.steady.from_deg)
    out = {
        "estimate_ne_mps": None,
        "true_ne_mps": [round(float(x), 6) for x in true],
        "error_mps": None,
        "airspeed_scale": None,
        "determined_t_s": None,
    }
    if len(df) and "wind_north_mps" in df:
        wn, we = df.floats("wind_north_mps"), df.floats("wind_east_mps")
        have = np.nonzero(~np.isnan(wn) & ~np.isnan(we))[0]
        if len(have):
            last = have[-1]
            w = np.array([wn[last], we[last]], float)
            out.update(
                estimate_ne_mps=[round(float(x), 6) for x in w],
                error_mps=_finite(np.hypot(*(w - true))),
                airspeed_scale=_finite(df.floats("airspeed_scale")[last]),
                determined_t_s=_finite(df.floats("t_s")[have[0]]),
            )
    return out


def _finite(x) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def estimates_height(scn, name: str) -> bool:
    """Does estimator ``name`` estimate the target's height (class attribute ``estimates_height``)?"""
    from localization.estimators.base import resolve_kind

    kind = next((e.kind for e in scn.estimators if e.name == name), None)
    try:
        return kind is not None and bool(getattr(resolve_kind(kind), "estimates_height", False))
    except ValueError:
        return False


R95_COVERAGE = 0.95


def r95_of(cov) -> float | None:
    """The 95 % horizontal radius (m) of an estimator's final covariance: R with P(|e_ne| <= R) = 0.95 for
    e_ne ~ N(0, P_ne), P_ne its (north, east) block (:func:`localization.sensitivity.gaussian_radius_quantile`;
    sqrt(-2 ln 0.05) sigma = 2.448 sigma for sigma^2 I). None without one, or for one that is no
    symmetric positive semi-definite matrix."""
    if cov is None:
        return None
    from localization.sensitivity import gaussian_radius_quantile

    a = np.asarray(cov, float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 2 or not np.all(np.isfinite(a)):
        return None
    p = a[:2, :2]
    scale = max(1.0, float(np.abs(p).max()))
    if abs(p[0, 1] - p[1, 0]) > 1e-6 * scale or np.linalg.eigvalsh(0.5 * (p + p.T)).min() < -1e-9 * scale:
        return None
    return _finite(gaussian_radius_quantile(0.5 * (p + p.T), R95_COVERAGE))


def estimator_outputs(result, df: "_Table", name: str) -> dict:
    """The per-estimator keys beyond ``final_error_m``: ``rms_error_m`` (RMS of ``<name>_err_m`` over
    the rows with ``t_s`` in the second half of the run, ``t_s >= sim_time_s / 2``), ``estimate_ned_m``
    (its last estimate: ``<name>_north_m``, ``_east_m``, ``_down_m``), ``error_3d_m`` (that
    estimate's 3-D error against the truth at its ``t_s``; only for estimators that estimate height,
    else null) and ``r95_m`` (:func:`r95_of` its covariance at the end of the run; null without one)."""
    out = {
        "rms_error_m": None,
        "estimate_ned_m": None,
        "error_3d_m": None,
        "r95_m": r95_of((getattr(result, "final_covariances", None) or {}).get(name)),
    }
    if not len(df) or f"{name}_err_m" not in df:
        return out
    if not isinstance(df, _Table):
        df = _Table(result)
    err = df.floats(f"{name}_err_m")
    late = err[(df.floats("t_s") >= result.sim_time_s / 2.0) & ~np.isnan(err)]
    if late.size:
        out["rms_error_m"] = _finite(np.sqrt(np.mean(late**2)))
    n_, e_ = df.floats(f"{name}_north_m"), df.floats(f"{name}_east_m")
    have = np.nonzero(~np.isnan(n_) & ~np.isnan(e_))[0]
    if len(have):
        i = have[-1]
        d_ = df.floats(f"{name}_down_m")[i] if f"{name}_down_m" in df else math.nan
        p = np.array([n_[i], e_[i], d_], float)
        out["estimate_ned_m"] = [_finite(v) for v in p]
        if estimates_height(result.scenario, name):
            now = "true_now_" if "true_now_north_m" in df else "true_"  # truth at t_s (moving targets)
            truth = np.array([df.floats(f"{now}{c}")[i] for c in ("north_m", "east_m", "down_m")], float)
            out["error_3d_m"] = _finite(np.linalg.norm(p - truth))
    return out


# (reason, the samples.csv flag column, the value that marks it) for the detections a run did not use
_NOT_USED = (
    ("ray_missed", "ray_status", None),
    ("crosswind_rejected", "crosswind_rejected", True),
    ("gimbal_settling", "gimbal_settling", True),
    ("orbit_thinned", "orbit_thinned", True),
)


def not_used_reasons(df, used_mask: np.ndarray) -> dict[str, int]:
    """Why detections did not enter the filters: count of not-used rows per flag (a row can carry
    several), flags that never occurred left out; ``ray_missed`` is any ``ray_status`` other than 0."""
    out: dict[str, int] = {}
    if not len(df):
        return out
    unused = ~used_mask
    for reason, col, value in _NOT_USED:
        if col not in df:
            continue
        vals = df.col(col)
        if value is None:
            hit = np.array([v is not None and int(v) != 0 for v in vals], bool)
        else:
            hit = np.array([bool(v) is value if v is not None else False for v in vals], bool)
        k = int((hit & unused).sum())
        if k:
            out[reason] = k
    return out


def _median(x: np.ndarray) -> float:
    """np.median of a 1-D float array without NaN, by the same arithmetic (the middle value, or the mean
    of the two middle ones), without np.median's check for masked arrays, which imports numpy.ma (~10 ms
    of every run's start-up)."""
    s = np.sort(x)
    m = s.size // 2
    return float(s[m]) if s.size % 2 else float(np.mean(s[m - 1 : m + 1]))


def compute_metrics(result, table: "_Table | None" = None) -> dict:
    """The metrics.json mapping (NaN-free: missing figures are null)."""
    df = _Table(result) if table is None else table
    n = len(df)
    used_mask = np.array([bool(True if v is None else v) for v in df.col("used")], bool) if n else np.zeros(0, bool)
    err_all = df.floats("err_m") if n else np.array([])
    err = err_all[used_mask] if n else err_all
    err = err[~np.isnan(err)]
    raw = {
        "rms_error_m": _finite(np.sqrt(np.mean(err**2))) if err.size else None,
        "median_error_m": _finite(_median(err)) if err.size else None,
        "p95_error_m": _finite(np.percentile(err, 95)) if err.size else None,
    }
    estimators = {}
    t_first = result.first_sample_t_s
    t = df.floats("t_s") if n else np.array([])
    for name in result.estimator_names:
        col = df.floats(f"{name}_err_m") if n else np.array([])
        good = col[~np.isnan(col)]
        after = {}
        for s in ERROR_AFTER_S:
            if t_first is None or not n:
                after[str(s)] = None
                continue
            sel = col[(t <= t_first + s) & ~np.isnan(col)]
            reached = n and t[-1] >= t_first + s
            after[str(s)] = _finite(sel[-1]) if len(sel) and reached else None
        # the error of the LAST sample: an estimator whose final estimate is missing or NaN (it diverged, or
        # stopped answering) has no final error, and says so, rather than keep an older finite one
        final = _finite(col[-1]) if len(col) else None
        estimators[name] = {"final_error_m": final, "error_m_after": after}
        if final is None and len(good):
            estimators[name]["no_final_estimate"] = True  # it had estimates, the last one is missing or NaN
        estimators[name].update(estimator_outputs(result, df, name))
    r = np.asarray(result.orbit_radius_errors_m, float)
    scn = result.scenario
    metrics = {
        "scenario": scn.name,
        "seed": scn.seed,
        "camera": getattr(result, "camera", "") or None,  # "rendered" or "analytic" (--no-render)
        "sim_time_s": round(result.sim_time_s, 6),
        "wall_time_s": round(result.wall_time_s, 3),
        "real_time_factor": round(result.sim_time_s / result.wall_time_s, 3) if result.wall_time_s > 0 else None,
        "frames": result.frames,
        "detections": result.detections,
        "samples_used": int(used_mask.sum()) if n else 0,
        "samples_not_used": not_used_reasons(df, used_mask),
        "raw": raw,
        "estimators": estimators,
        "orbit": {"radius_rms_error_m": _finite(np.sqrt(np.mean(r**2))) if r.size else None},
        "termination": result.termination,
        "flight_failed": envelope_failure(result.termination),
        "faults": getattr(result, "faults", {}) or {},
        "analytic_camera_dropped": getattr(result, "analytic_dropped", {}) or {},
        "first_sample_t_s": result.first_sample_t_s,
        "stage_wall_s": {k: round(v, 4) for k, v in result.stage_s.items()},
        "events": [{"t_s": round(t, 3), "text": txt} for t, txt in result.events],
    }
    from sim.harness.scoring import scoring_metrics

    survey = scoring_metrics(result)  # scoring.truth gps_survey: the final errors against both truths
    if survey is not None:
        metrics["scoring"] = survey
    reg = getattr(result, "registration", {}) or {}
    if reg:  # map registration: tries, successes, failures by reason (only when it is on)
        keys = list(metrics)
        at = keys.index("analytic_camera_dropped") + 1
        metrics = {k: metrics[k] for k in keys[:at]} | {"registration": dict(reg)} | {k: metrics[k] for k in keys[at:]}
    wind = wind_metrics(result, df)
    if wind is not None:  # after "estimators"
        keys = list(metrics)
        at = keys.index("estimators") + 1
        metrics = {k: metrics[k] for k in keys[:at]} | {"wind": wind} | {k: metrics[k] for k in keys[at:]}
    return metrics


def write_outputs(result, out_dir: Path, *, metrics: bool = True) -> dict:
    """Write samples.csv and (``metrics``) metrics.json into ``out_dir``, each to a temporary name
    then renamed; returns the metrics. ``metrics=False``: the caller writes them last
    (:func:`write_metrics`), so a folder without metrics.json is an unfinished run."""
    out_dir.mkdir(parents=True, exist_ok=True)
    table = _Table(result)
    tmp = out_dir / "samples.csv.tmp"
    try:
        write_samples_csv(result, tmp, table)
        os.replace(tmp, out_dir / "samples.csv")
    except OSError:
        tmp.unlink(missing_ok=True)  # (a full disk) the streamed samples.csv is kept as it was
        raise
    m = compute_metrics(result, table)
    if metrics:
        write_metrics(m, out_dir)
    return m


def write_metrics(metrics: dict, out_dir: Path) -> Path:
    """metrics.json, atomically (temporary file, fsync, rename): it is written last and marks a
    finished (or cleanly interrupted) run."""
    path = Path(out_dir) / "metrics.json"
    tmp = path.with_name("metrics.json.tmp")
    try:
        with open(tmp, "w") as f:
            f.write(json.dumps(metrics, indent=2) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
    return path


# Files a run writes into its folder; a folder holding any of them holds a run.
RUN_FILES = (
    "scenario.yaml",
    "metrics.json",
    "samples.csv",
    "recording.rrd",
    "estimates.png",
    "convergence.png",
    "metrics.json.tmp",
    "samples.csv.tmp",
    "report.html",
    "error.log",
    "rerun_viewer.png",  # uavloc figures' screenshot of the run's recording
)


def run_files_in(out_dir: Path) -> list[str]:
    """The run files already in ``out_dir`` (empty if it does not exist)."""
    out_dir = Path(out_dir)
    return [n for n in RUN_FILES if (out_dir / n).exists()] if out_dir.is_dir() else []


def clear_run_files(out_dir: Path) -> None:
    """Delete the run files of an earlier run in ``out_dir`` (nothing else)."""
    for n in run_files_in(out_dir):
        p = Path(out_dir) / n
        if p.is_dir():
            import shutil

            shutil.rmtree(p)
        else:
            p.unlink()


class SampleStream:
    """samples.csv written while the run flies: rows go to disk at least once a second of wall
    time (flushed and fsync'd), so a killed run keeps what was sampled. The columns are fixed by the
    first row (as :func:`samples_frame` orders them); at the end :func:`write_outputs` rewrites the
    file whole, so the final file is exactly what it would have been."""

    def __init__(self, path: Path, estimator_names: list[str], every_s: float = 1.0):
        self.path = Path(path)
        self.estimator_names = list(estimator_names)
        self.every_s = float(every_s)
        self._f = None
        self._cols: list[str] | None = None
        self._buf: list[dict] = []
        self._last = 0.0
        self._closed = False

    def __call__(self, row: dict) -> None:
        self._buf.append(row)
        self.tick()

    def tick(self) -> None:
        """Flush if the last flush is ``every_s`` of wall time ago (call it often)."""
        if self._buf and time.monotonic() - self._last >= self.every_s:
            self.flush()

    def flush(self) -> None:
        import csv

        self._last = time.monotonic()
        if not self._buf or self._closed:
            return
        if self._f is None:
            cols = columns(self.estimator_names)
            n_fixed = len(SAMPLE_COLUMNS)
            extra = [k for k in self._buf[0] if k not in set(cols)]
            self._cols = cols[:n_fixed] + extra + cols[n_fixed:]
            self._f = open(self.path, "w", newline="")
            self._w = csv.writer(self._f, lineterminator="\n")
            self._w.writerow(self._cols)
        for row in self._buf:
            self._w.writerow([_cell(row.get(c)) for c in self._cols])
        self._buf.clear()
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        """Flush and close; later rows and flushes are ignored (write_outputs owns the file then)."""
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._closed = True
            if self._f is not None:
                self._f.close()
                self._f = None


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        return "" if not math.isfinite(v) else f"{v:.6f}"
    return str(v)
