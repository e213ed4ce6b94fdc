"""Run outputs: ``metrics.json`` and ``samples.csv`` from a :class:`sim.loop.RunResult`."""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from sim.ground.sample import SAMPLE_COLUMNS, columns  # noqa: F401  (the samples.csv columns)
from sim.loop import envelope_failure

# error_m_after keys: seconds after the first localised sample.
ERROR_AFTER_S = (10, 50)


def samples_frame(result) -> pd.DataFrame:
    """samples.csv as a frame: the fixed and estimator columns, then any extra columns the
    ``localization`` options add (``wind_north_mps``, ``wind_east_mps``, ``airspeed_scale``,
    ``est_down_m``), in the order the rows give them."""
    cols = columns(result.estimator_names)
    known = set(cols)
    extra = [k for k in (result.samples[0] if result.samples else {}) if k not in known]
    n_fixed = len(SAMPLE_COLUMNS)
    return pd.DataFrame(result.samples, columns=cols[:n_fixed] + extra + cols[n_fixed:])


def wind_metrics(result, df: pd.DataFrame) -> dict | None:
    """The ``wind`` block of metrics.json (``localization.wind: estimate`` only): the last wind
    estimate the ground station held at a detection against the true steady wind (air-mass
    velocity north, east, m/s; turbulence and gusts are not in the truth)."""
    scn = result.scenario
    if scn.localization.wind != "estimate":
        return None
    from localization.wind import wind_from_meteo

    true = wind_from_meteo(scn.wind.steady.speed_mps, scn.wind.steady.from_deg)
    out = {"estimate_ne_mps": None, "true_ne_mps": [round(float(x), 6) for x in true], "error_mps": None,
           "airspeed_scale": None, "determined_t_s": None}
    if len(df) and "wind_north_mps" in df:
        have = df.dropna(subset=["wind_north_mps", "wind_east_mps"])
        if len(have):
            last = have.iloc[-1]
            w = np.array([last["wind_north_mps"], last["wind_east_mps"]], float)
            out.update(estimate_ne_mps=[round(float(x), 6) for x in w], error_mps=_finite(np.hypot(*(w - true))),
                       airspeed_scale=_finite(last["airspeed_scale"]), determined_t_s=_finite(have["t_s"].iloc[0]))
    return out


def _finite(x) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def compute_metrics(result) -> dict:
    """The metrics.json mapping (NaN-free: missing figures are null)."""
    df = samples_frame(result)
    used = df[df["used"].astype(bool)] if len(df) else df
    err = used["err_m"].dropna().to_numpy() if len(used) else np.array([])
    raw = {
        "rms_error_m": _finite(np.sqrt(np.mean(err**2))) if err.size else None,
        "median_error_m": _finite(np.median(err)) if err.size else None,
        "p95_error_m": _finite(np.percentile(err, 95)) if err.size else None,
    }
    estimators = {}
    t_first = result.first_sample_t_s
    for name in result.estimator_names:
        col = df[f"{name}_err_m"] if len(df) else pd.Series(dtype=float)
        good = col.dropna()
        after = {}
        for s in ERROR_AFTER_S:
            if t_first is None or not len(df):
                after[str(s)] = None
                continue
            sel = df[(df["t_s"] <= t_first + s)][f"{name}_err_m"].dropna()
            reached = len(df) and df["t_s"].iloc[-1] >= t_first + s
            after[str(s)] = _finite(sel.iloc[-1]) if len(sel) and reached else None
        estimators[name] = {"final_error_m": _finite(good.iloc[-1]) if len(good) else None, "error_m_after": after}
    r = np.asarray(result.orbit_radius_errors_m, float)
    scn = result.scenario
    metrics = {
        "scenario": scn.name,
        "seed": scn.seed,
        "sim_time_s": round(result.sim_time_s, 6),
        "wall_time_s": round(result.wall_time_s, 3),
        "real_time_factor": round(result.sim_time_s / result.wall_time_s, 3) if result.wall_time_s > 0 else None,
        "frames": result.frames,
        "detections": result.detections,
        "samples_used": int(df["used"].astype(bool).sum()) if len(df) else 0,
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
    tmp = out_dir / "samples.csv.tmp"
    samples_frame(result).to_csv(tmp, index=False, float_format="%.6f")
    os.replace(tmp, out_dir / "samples.csv")
    m = compute_metrics(result)
    if metrics:
        write_metrics(m, out_dir)
    return m


def write_metrics(metrics: dict, out_dir: Path) -> Path:
    """metrics.json, atomically (temporary file, fsync, rename): it is written last and marks a
    finished (or cleanly interrupted) run."""
    path = Path(out_dir) / "metrics.json"
    tmp = path.with_name("metrics.json.tmp")
    with open(tmp, "w") as f:
        f.write(json.dumps(metrics, indent=2) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


# Files a run writes into its folder; a folder holding any of them holds a run.
RUN_FILES = ("scenario.yaml", "metrics.json", "samples.csv", "recording.rrd", "estimates.png", "convergence.png",
             "metrics.json.tmp", "samples.csv.tmp")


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
    file with pandas, so the final file is exactly what it would have been."""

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
