"""Run outputs: ``metrics.json`` and ``samples.csv`` from a :class:`sim.loop.RunResult`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from sim.ground.sample import SAMPLE_COLUMNS, columns  # noqa: F401  (the samples.csv columns)

# error_m_after keys: seconds after the first localised sample.
ERROR_AFTER_S = (10, 50)


def samples_frame(result) -> pd.DataFrame:
    return pd.DataFrame(result.samples, columns=columns(result.estimator_names))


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
    return {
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
        "first_sample_t_s": result.first_sample_t_s,
        "stage_wall_s": {k: round(v, 4) for k, v in result.stage_s.items()},
        "events": [{"t_s": round(t, 3), "text": txt} for t, txt in result.events],
    }


def write_outputs(result, out_dir: Path) -> dict:
    """Write samples.csv and metrics.json into ``out_dir``; returns the metrics."""
    out_dir.mkdir(parents=True, exist_ok=True)
    samples_frame(result).to_csv(out_dir / "samples.csv", index=False, float_format="%.6f")
    metrics = compute_metrics(result)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics
