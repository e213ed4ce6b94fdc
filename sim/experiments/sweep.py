"""Parameter sweeps: a grid of scenario overrides x seeds, run in-process or on Dask.

A sweep point is a list of ``key.path=value`` overrides plus a seed; each runs
:func:`sim.loop.run_scenario` (no recording) and yields one row of figures.
Rows come back in completion order and are written as they arrive, so an
interrupted sweep keeps every finished run.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Optional

import pandas as pd

from sim.config.errors import UavlocInputError


@dataclass(frozen=True)
class SweepPoint:
    index: int
    overrides: tuple[str, ...]
    params: tuple[tuple[str, str], ...]  # (key, value text) of the swept keys only
    seed: int


def parse_grid(specs: list[str]) -> list[tuple[str, list[str]]]:
    """``["wind.steady.speed_mps=0,2,4", ...]`` -> [(key, [values])]."""
    grid = []
    for spec in specs:
        key, sep, values = spec.partition("=")
        vals = [v.strip() for v in values.split(",") if v.strip()]
        if not sep or not key.strip() or not vals:
            raise UavlocInputError(f"--grid {spec!r}: expected key.path=v1,v2,..., e.g. wind.steady.speed_mps=0,2.24,5")
        grid.append((key.strip(), vals))
    return grid


def sweep_points(grid: list[tuple[str, list[str]]], seeds: list[int], fixed: tuple[str, ...] = ()) -> list[SweepPoint]:
    keys = [k for k, _ in grid]
    points = []
    for combo in itertools.product(*(v for _, v in grid)) if grid else [()]:
        params = tuple(zip(keys, combo))
        for seed in seeds:
            ov = fixed + tuple(f"{k}={v}" for k, v in params) + (f"seed={seed}",)
            points.append(SweepPoint(len(points), ov, params, seed))
    return points


def run_point(scenario_path: str, point: SweepPoint, render: bool) -> dict:
    """Run one sweep point and flatten its metrics into a row (also used on Dask workers)."""
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario
    from sim.output.run_folder import compute_metrics

    scn = load_scenario(scenario_path, list(point.overrides))
    row: dict = {"index": point.index, "seed": point.seed, **{k: _num(v) for k, v in point.params}}
    try:
        m = compute_metrics(run_scenario(scn, render=render))
    except Exception as exc:  # one failed point must not sink the sweep
        row["termination"] = f"error: {type(exc).__name__}: {exc}"
        return row
    row.update(
        detections=m["detections"], samples_used=m["samples_used"], termination=m["termination"],
        raw_rms_error_m=m["raw"]["rms_error_m"], raw_median_error_m=m["raw"]["median_error_m"],
        raw_p95_error_m=m["raw"]["p95_error_m"], orbit_radius_rms_error_m=m["orbit"]["radius_rms_error_m"],
        real_time_factor=m["real_time_factor"],
    )
    for name, f in m["estimators"].items():
        row[f"{name}_final_error_m"] = f["final_error_m"]
    return row


def _num(v: str):
    try:
        return float(v)
    except ValueError:
        return v


def map_unordered(fn: Callable, args_list: list[tuple], *, workers: int = 1, scheduler: Optional[str] = None) -> Iterator:
    """Yield ``fn(*args)`` for each args tuple as runs finish: in-process, a local Dask cluster, or ``scheduler``."""
    if workers <= 1 and scheduler is None:
        for args in args_list:
            yield fn(*args)
        return
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        # One single-threaded process per worker: JSBSim and the renderer are per-process.
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(scheduler or cluster)
    try:
        futures = [client.submit(fn, *args, pure=False) for args in args_list]
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def iter_results(
    scenario_path: str,
    points: list[SweepPoint],
    *,
    render: bool = False,
    workers: int = 1,
    scheduler: Optional[str] = None,
) -> Iterator[dict]:
    """Yield result rows of ``points`` as runs finish."""
    yield from map_unordered(run_point, [(scenario_path, p, render) for p in points], workers=workers,
                             scheduler=scheduler)


def summarise(df: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """Mean over seeds of every error figure, per grid point."""
    figures = [c for c in df.columns if c.endswith("_error_m")]
    if not keys:
        return df[figures].agg(["mean", "std"]).T
    return df.groupby(keys)[figures].mean().reset_index()


def plot(df: pd.DataFrame, keys: list[str], path: Path) -> Optional[Path]:
    """Error versus the first swept key (one line per filter); None if nothing to plot."""
    if not keys or df.empty:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = keys[0]
    figs = ["raw_p95_error_m", "raw_median_error_m"] + [c for c in df.columns if c.endswith("_final_error_m")]
    g = df.groupby(x)[[c for c in figs if c in df]].mean()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for c in g.columns:
        ax.plot(g.index, g[c], marker="o", label=c.replace("_error_m", ""))
    ax.set_xlabel(x)
    ax.set_ylabel("horizontal error (m), mean over seeds" + (f" and {', '.join(keys[1:])}" if keys[1:] else ""))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_sweep(
    scenario_path: str,
    grid: list[tuple[str, list[str]]],
    seeds: list[int],
    out_dir: Path,
    *,
    fixed: tuple[str, ...] = (),
    render: bool = False,
    workers: int = 1,
    scheduler: Optional[str] = None,
    on_row: Callable[[dict], None] | None = None,
) -> pd.DataFrame:
    """Run the grid, writing ``results.csv`` after every finished run, then parquet, summary and plot."""
    from sim.config.scenario import load_scenario

    points = sweep_points(grid, seeds, fixed)
    load_scenario(scenario_path, list(points[0].overrides))  # fail fast: bad file, override or grid key
    out_dir.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    try:
        for row in iter_results(scenario_path, points, render=render, workers=workers, scheduler=scheduler):
            rows.append(row)
            pd.DataFrame(rows).sort_values("index").to_csv(out_dir / "results.csv", index=False)
            if on_row is not None:
                on_row(row)
    finally:
        if rows:
            df = pd.DataFrame(rows).sort_values("index").reset_index(drop=True)
            df.to_parquet(out_dir / "results.parquet", index=False)
            keys = [k for k, _ in grid]
            summarise(df, keys).to_csv(out_dir / "summary.csv", index=bool(not keys))
            plot(df, keys, out_dir / "errors.png")
    return pd.DataFrame(rows).sort_values("index").reset_index(drop=True)
