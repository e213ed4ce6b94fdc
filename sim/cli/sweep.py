"""`uavloc sweep SCENARIO --grid key=v1,v2 --seeds N`: wind / sensor-noise studies."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from sim.config.errors import UavlocInputError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="sweep scenario keys (wind, sensor noise, ...) over seeds, locally or on a Dask cluster",
        description="Run SCENARIO over the cartesian product of --grid values and --seeds; write results.csv, "
        "results.parquet, summary.csv and errors.png into --out.",
    )
    p.add_argument("scenario")
    p.add_argument("--grid", action="append", default=[], metavar="KEY.PATH=V1,V2,...",
                   help="a swept key and its values (repeatable), e.g. wind.steady.speed_mps=0,2.24,5")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="a fixed override for every run (repeatable)")
    p.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 per grid point (default 5)")
    p.add_argument("--seed-start", type=int, default=0)
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument("--render", action="store_true", help="render and segment (default: analytic, --no-render)")
    p.add_argument("--workers", type=int, default=1, help="local Dask worker processes (1: in-process)")
    p.add_argument("--scheduler", default=None, help="address of a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--out", type=Path, default=None, help="output folder (default sweeps/<scenario>-<time>); rerunning into the same folder resumes")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )
    from rich.table import Table

    from sim.cli.run import default_out_dir
    from sim.experiments.sweep import SweepFailedError, parse_grid, run_sweep, summarise

    if args.seeds < 1:
        raise UavlocInputError(f"--seeds must be >= 1, got {args.seeds}")
    if args.workers < 1:
        raise UavlocInputError(f"--workers must be >= 1, got {args.workers}")
    grid = parse_grid(args.grid)
    fixed = tuple(args.overrides) + ((f"duration_s={args.duration}",) if args.duration else ())
    seeds = list(range(args.seed_start, args.seed_start + args.seeds))
    out = args.out or default_out_dir(Path(args.scenario).stem, parent="sweeps")
    n_points = len(seeds) * math.prod(len(v) for _, v in grid)
    err = Console(stderr=True, quiet=args.quiet)
    with Progress(TextColumn("[bold]sweep"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  console=err, transient=True, disable=args.quiet) as bar:
        task = bar.add_task("sweep", total=n_points)
        try:
            df = run_sweep(args.scenario, grid, seeds, out, fixed=fixed, render=args.render, workers=args.workers,
                           scheduler=args.scheduler, on_row=lambda row: bar.advance(task))
        except SweepFailedError as exc:
            print(f"uavloc sweep: {exc}", file=sys.stderr)
            return 1
    if not args.quiet:
        keys = [k for k, _ in grid]
        summary = summarise(df, keys)
        t = Table(title=f"sweep of {args.scenario}: {len(df)} runs, mean over {len(seeds)} seed(s)")
        cols = list(summary.reset_index().columns) if not keys else list(summary.columns)
        tab = summary.reset_index() if not keys else summary
        for c in cols:
            t.add_column(str(c), justify="right")
        for _, r in tab.iterrows():
            t.add_row(*[f"{v:.2f}" if isinstance(v, float) else str(v) for v in r.tolist()])
        Console().print(t)
        failed = df["termination"].astype(str).str.startswith("error").sum() if "termination" in df else 0
        Console().print(f"results: {out}/results.csv, summary.csv, errors.png; failed runs: {failed}"
                        + (f" (rerun the same command with --out {out} to redo them)" if failed else ""))
    return 0
