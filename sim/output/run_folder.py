"""Run outputs: ``metrics.json`` and ``samples.csv`` from a :class:`sim.loop.RunResult`."""

from __future__ import annotations

import json
import math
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


def estimates_height(scn, name: str) -> bool:
    """Does estimator ``name`` estimate the target's height (class attribute ``estimates_height``)?"""
    from localization.estimators.base import resolve_kind

    kind = next((e.kind for e in scn.estimators if e.name == name), None)
    try:
        return kind is not None and bool(getattr(resolve_kind(kind), "estimates_height", False))
    except ValueError:
        return False


def estimator_outputs(result, df: pd.DataFrame, name: str) -> dict:
    """The per-estimator keys beyond ``final_error_m``: ``rms_error_m`` (RMS of ``<name>_err_m`` over
    the rows with ``t_s`` in the second half of the run, ``t_s >= sim_time_s / 2``), ``estimate_ned_m``
    (its last estimate: ``<name>_north_m``, ``_east_m``, ``_down_m``) and ``error_3d_m`` (that
    estimate's 3-D error against the truth at its ``t_s``; only for estimators that estimate height,
    else null)."""
    out = {"rms_error_m": None, "estimate_ned_m": None, "error_3d_m": None}
    if not len(df) or f"{name}_err_m" not in df:
        return out
    late = df.loc[df["t_s"] >= result.sim_time_s / 2.0, f"{name}_err_m"].dropna().to_numpy(float)
    if late.size:
        out["rms_error_m"] = _finite(np.sqrt(np.mean(late**2)))
    have = df.dropna(subset=[f"{name}_north_m", f"{name}_east_m"])
    if len(have):
        last = have.iloc[-1]
        p = np.array([last[f"{name}_north_m"], last[f"{name}_east_m"], last.get(f"{name}_down_m", math.nan)], float)
        out["estimate_ned_m"] = [_finite(v) for v in p]
        if estimates_height(result.scenario, name):
            now = "true_now_" if "true_now_north_m" in df else "true_"  # truth at t_s (moving targets)
            truth = np.array([last[f"{now}north_m"], last[f"{now}east_m"], last[f"{now}down_m"]], float)
            out["error_3d_m"] = _finite(np.linalg.norm(p - truth))
    return out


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
        estimators[name].update(estimator_outputs(result, df, name))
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


def write_outputs(result, out_dir: Path) -> dict:
    """Write samples.csv and metrics.json into ``out_dir``; returns the metrics."""
    out_dir.mkdir(parents=True, exist_ok=True)
    samples_frame(result).to_csv(out_dir / "samples.csv", index=False, float_format="%.6f")
    metrics = compute_metrics(result)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics
