"""`uavloc sweep SCENARIO --grid key=v1,v2 --seeds N` or `uavloc sweep FILE.yaml`: wind / sensor-noise studies.

A ``.yaml``/``.yml`` argument whose top level has ``grid:`` or ``random:`` is a sweep file
(docs/sweeps.md, :mod:`sim.experiments.sweep_spec`); anything else is a scenario, swept by ``--grid``.
"""

from __future__ import annotations

from sim.cli.common import table_console

import argparse
import math
import sys
from pathlib import Path

from sim.config.errors import UavlocInputError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="sweep scenario keys (wind, sensor noise, ...) over seeds, locally or on a Dask cluster",
        description="Run SCENARIO over the cartesian product of --grid values and --seeds, or run a sweep file "
        "(FILE.yaml with grid: and/or random:, docs/sweeps.md; --duration and --seeds override the file); write "
        "results.csv, results.parquet, summary.csv and errors.png into --out.",
    )
    p.add_argument("scenario", help="a scenario (name or path) swept with --grid, or a sweep file FILE.yaml")
    p.add_argument("--grid", action="append", default=[], metavar="KEY.PATH=V1,V2,...",
                   help="a swept key and its values (repeatable), e.g. wind.steady.speed_mps=0,2.24,5")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="a fixed override for every run (repeatable)")
    p.add_argument("--seeds", type=int, default=None,
                   help="seeds START..START+N-1 per grid point (default 5, or the sweep file's seeds:)")
    p.add_argument("--seed-start", type=int, default=0, metavar="START", help="the first seed (default 0)")
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument("--render", action="store_true", help="render and segment (default: analytic, --no-render)")
    p.add_argument("--workers", type=int, default=1, help="local Dask worker processes (1: in-process)")
    p.add_argument("--scheduler", default=None, help="address of a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--out", type=Path, default=None, help="output folder (default sweeps/<scenario>-<time>); rerunning into the same folder resumes")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from sim.cli.common import check_run_options, run_progress
    from sim.cli.run import default_out_dir
    from sim.experiments.sweep import SweepFailedError, parse_grid, run_sweep, summarise
    from sim.experiments.sweep_spec import looks_like_sweep_file, prepare_sweep

    check_run_options(args)
    if args.seed_start < 0:
        raise UavlocInputError(f"--seed-start must be >= 0, got {args.seed_start}")
    from sim.cli.outdir import check_out_dir

    if args.out is not None:
        check_out_dir(args.out)
    if args.scheduler is not None:
        from sim.experiments.sweep import check_scheduler

        check_scheduler(args.scheduler)
    seeds = None if args.seeds is None else list(range(args.seed_start, args.seed_start + args.seeds))
    samples = None
    sweep_file = None
    if looks_like_sweep_file(args.scenario):
        if args.grid:
            raise UavlocInputError(f"{args.scenario}: a sweep file gives its grid itself; drop --grid "
                                   "(or add the key to the file's grid:)")
        prep = prepare_sweep(args.scenario, seeds=seeds, duration_s=args.duration,
                             extra_fixed=tuple(args.overrides), render=True if args.render else None)
        scenario, grid, seeds, fixed, render = (str(prep.scenario_path), prep.grid, prep.seeds, prep.fixed,
                                                prep.render)
        samples, sweep_file, keys, n_points = prep.samples or None, str(prep.sweep_path.resolve()), prep.keys, prep.n_runs
    else:
        grid = parse_grid(args.grid)
        fixed = tuple(args.overrides) + ((f"duration_s={args.duration}",) if args.duration else ())
        seeds = seeds or list(range(args.seed_start, args.seed_start + 5))
        scenario, render, keys = args.scenario, args.render, [k for k, _ in grid]
        n_points = len(seeds) * math.prod(len(v) for _, v in grid)
    out = args.out or check_out_dir(default_out_dir(Path(args.scenario).stem, parent="sweeps"))
    err = Console(stderr=True, quiet=args.quiet)
    with run_progress("sweep", err, disable=args.quiet) as bar:
        task = bar.add_task("sweep", total=n_points)
        try:
            df = run_sweep(scenario, grid, seeds, out, fixed=fixed, render=render, workers=args.workers,
                           scheduler=args.scheduler, on_row=lambda row: bar.advance(task), samples=samples,
                           sweep_file=sweep_file)
        except SweepFailedError as exc:
            print(f"uavloc sweep: {exc}", file=sys.stderr)
            return 1
    if not args.quiet:
        summary = summarise(df, keys)
        if keys and len(summary) > 40:  # many random samples: the overall mean and spread instead
            keys = []
            summary = summarise(df, keys)
        per = f"mean over {len(seeds)} seed(s)" if keys else "mean and std over all runs"
        t = Table(title=f"sweep of {args.scenario}: {len(df)} runs, {per}")
        cols = list(summary.reset_index().columns) if not keys else list(summary.columns)
        tab = summary.reset_index() if not keys else summary
        for c in cols:
            t.add_column(str(c), justify="right")
        for _, r in tab.iterrows():
            t.add_row(*[f"{v:.2f}" if isinstance(v, float) else str(v) for v in r.tolist()])
        table_console().print(t)
        from sim.experiments.sweep import flight_failed_mask

        failed = df["termination"].astype(str).str.startswith("error").sum() if "termination" in df else 0
        flights = int(flight_failed_mask(df).sum())
        table_console().print(f"results: {out}/results.csv, summary.csv, errors.png; failed runs: {failed}"
                        + (f" (rerun the same command with --out {out} to redo them)" if failed else "")
                        + f"; failed flights (left the envelope) left out of the summary: {flights}")
    return 0
