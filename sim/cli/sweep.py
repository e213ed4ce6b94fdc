"""`uavloc sweep SCENARIO --grid key=v1,v2 --seeds N` or `uavloc sweep FILE.yaml`: wind / sensor-noise studies.

A ``.yaml``/``.yml`` argument whose top level has ``grid:`` or ``random:`` is a sweep file
(docs/sweeps.md, :mod:`sim.experiments.sweep_spec`); anything else is a scenario, swept by ``--grid``.
"""

from __future__ import annotations

from sim.cli.common import add_resume_options, add_set_option, out_path, resume_rule, table_console

import argparse
import math
import re
import sys
from pathlib import Path

from sim.config.errors import UavlocInputError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="sweep scenario keys (wind, sensor noise, ...) over seeds, locally or on a Dask cluster",
        description="Run SCENARIO over the cartesian product of --grid values and --seeds, or run a sweep file "
        "(FILE.yaml with grid: and/or random:, docs/sweeps.md; --duration and --seeds override the file); write "
        "results.csv, results.parquet, summary.csv, intervals.csv and errors.png into --out (and sweep.json, its "
        "settings, and runs.jsonl, one line per run). " + resume_rule("sweep"),
    )
    p.add_argument("scenario", help="a scenario (name or path) swept with --grid, or a sweep file FILE.yaml")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY.PATH=V1,V2,...",
        help="a swept key and its values (repeatable), e.g. wind.steady.speed_mps=0,2.24,5",
    )
    add_set_option(p, "a fixed override for every run (repeatable)")
    p.add_argument("--seeds", type=int, default=None, help="seeds START..START+N-1 per grid point (default 5, or the sweep file's seeds:)")
    p.add_argument(
        "--seed-start",
        type=int,
        default=0,
        metavar="START",
        help="the first seed (default 0; with a sweep file and no --seeds, the file's seed count from START)",
    )
    p.add_argument(
        "--duration", type=float, default=None, metavar="S", help="seconds per run (default: the sweep file's, else the scenario's)"
    )
    p.add_argument(
        "--render",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="render and segment, or not (default: a sweep file's render:, else analytic)",
    )
    p.add_argument("--workers", type=int, default=1, help="local Dask worker processes (1: in-process)")
    p.add_argument("--scheduler", default=None, help="address of a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument(
        "--out",
        type=out_path,
        default=None,
        help="output folder (default: a new folder runs/sweep-<name>-<date>-<time>); rerunning into the same folder resumes",
    )
    add_resume_options(p, "sweep", "sweep.json, runs.jsonl, results.csv, results.parquet, summary.csv, intervals.csv, errors.png")
    p.add_argument("--quiet", action="store_true", help="no progress bar, summary table or results line")
    p.set_defaults(func=main)


COUNT_COLUMNS = ("runs", "flight_failed_excluded")  # counts in :func:`sim.experiments.sweep.summarise`


def _number(v, fmt: str = ".2f") -> str:
    """A figure for the table: ``fmt`` for numbers, '-' where it is undefined (NaN: no run, or not measured)."""
    if v is None or (isinstance(v, (float, int)) and not isinstance(v, bool) and math.isnan(v)):
        return "-"
    if isinstance(v, (float, int)) and not isinstance(v, bool):
        return format(v, fmt)
    return str(v)


def _grid_value(v) -> str:
    """A swept value as it would be written in --grid (0, 2.24, 1e-05, rls), not rounded to 2 decimals."""
    if isinstance(v, float):
        return "-" if math.isnan(v) else format(v, "g")
    return str(v)


def _count(v) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else str(int(v))


def _header_tokens(name: str) -> list[str]:
    """``wind.steady.speed_mps`` -> ``wind.`` ``steady.`` ``speed_`` ``mps``: where a header may break."""
    return re.findall(r"[^._]*[._]|[^._]+$", name) or [name]


def wrap_header(name: str, width: int) -> str:
    """``name`` on lines of at most ``width`` characters, broken after a '.' or '_' (a part longer than
    ``width`` is folded)."""
    lines, cur = [], ""
    for tok in _header_tokens(name):
        while len(tok) > width:
            if cur:
                lines.append(cur)
                cur = ""
            lines.append(tok[:width])
            tok = tok[width:]
        if cur and len(cur) + len(tok) > width:
            lines.append(cur)
            cur = ""
        cur += tok
    if cur:
        lines.append(cur)
    return "\n".join(lines)


_WORD = 12  # a header part ('horizontal_', 'speed_') up to this long is kept on one line


class _Layout:
    """Widths of a table's columns: a column is as wide as its widest cell, and its header is wrapped
    (:func:`wrap_header`) at ``limit`` characters but never below its widest cell nor its longest part
    (up to ``_WORD`` characters)."""

    def __init__(self, headers: list[str], cells: list[list[str]]):
        self.headers = headers
        self.cell_w = [max((len(c) for c in col), default=0) for col in cells]
        self.floor = [max(c, min(_WORD, max(len(t) for t in _header_tokens(h)))) for h, c in zip(headers, self.cell_w)]

    def wrapped(self, idx: list[int], limit: int) -> list[str]:
        return [self.headers[i] if limit >= len(self.headers[i]) else wrap_header(self.headers[i], max(limit, self.floor[i])) for i in idx]

    def width(self, idx: list[int], limit: int) -> int:
        heads = self.wrapped(idx, limit)
        return 3 * len(idx) + 1 + sum(max(self.cell_w[i], *(len(line) for line in h.split("\n"))) for i, h in zip(idx, heads))

    def limit(self, idx: list[int], width: int) -> int:
        """The widest wrap limit at which columns ``idx`` fit in ``width`` (0 if they never do: rich folds)."""
        for limit in range(max(len(self.headers[i]) for i in idx), 0, -1):
            if self.width(idx, limit) <= width:
                return limit
        return 0

    def chunks(self, n_keys: int, width: int) -> list[list[int]]:
        """The columns split into tables that each fit in ``width`` (the first ``n_keys`` in every one):
        one table if all fit."""
        keys, rest = list(range(n_keys)), list(range(n_keys, len(self.headers)))
        if self.width(keys + rest, 0) <= width or not rest:
            return [keys + rest]
        greedy, cur = [], []
        for i in rest:
            if cur and self.width(keys + cur + [i], 0) > width:
                greedy.append(cur)
                cur = []
            cur.append(i)
        greedy.append(cur)
        per = -(-len(rest) // len(greedy))  # as many tables, with the columns shared out evenly if they fit
        even = [rest[j : j + per] for j in range(0, len(rest), per)]
        best = even if len(even) == len(greedy) and all(self.width(keys + c, 0) <= width for c in even) else greedy
        return [keys + c for c in best]


def summary_table(summary, keys: list[str], title: str, n_seeds: int):
    """The sweep summary (``summarise(df, keys)``) as rich tables as wide as the console at most:
    one row per grid point, the swept values as given, figures to 2 decimals ('-' where undefined),
    ``runs`` and ``flight_failed_excluded`` as whole numbers, and headers whole (wrapped after a '.' or
    '_' when the table would not fit, never cut short with an ellipsis). A table too wide even so is
    split into several, each repeating the swept keys.

    Without keys (no --grid, or too many random samples) the summary is one row over all runs: each
    figure as ``mean ± std``, or the mean alone when the std is undefined (a single run)."""
    if keys:
        title = f"{title}, mean over {n_seeds} seed{'' if n_seeds == 1 else 's'}"
        headers = [str(c) for c in summary.columns]
        rows = [
            [_grid_value(rec[c]) if c in keys else _count(rec[c]) if c in COUNT_COLUMNS else _number(rec[c]) for c in summary.columns]
            for rec in summary.to_dict("records")
        ]  # per column: counts stay ints (iterrows makes floats)
    else:
        runs = int(summary.loc["runs", "mean"]) if "runs" in summary.index else 0
        spread = runs > 1
        title += ", mean ± std over all runs" if spread else " (one run summarised, so no std)" if runs == 1 else " (no run to summarise)"
        figures = [f for f in summary.index if f not in COUNT_COLUMNS]
        counts = [c for c in COUNT_COLUMNS if c in summary.index]
        row = []
        for f in figures:
            m, sd = summary.loc[f, "mean"], summary.loc[f, "std"]
            cell = _number(m)
            if spread and cell != "-" and not math.isnan(sd):
                cell += f" ± {sd:.2f}"
            row.append(cell)
        row += [_count(summary.loc[c, "mean"]) for c in counts]
        headers, rows = [str(f) for f in figures + counts], [row]
    return _FittedTables(title, headers, rows, len(keys))


class _FittedTables:
    """Rich tables of ``headers`` and ``rows`` laid out for the console they are printed on (its width
    is known only then): one table if it fits, headers wrapped (:class:`_Layout`) as little as needed,
    else several tables, each with the first ``n_keys`` columns."""

    def __init__(self, title: str, headers: list[str], rows: list[list[str]], n_keys: int):
        self.title, self.headers, self.rows, self.n_keys = title, headers, rows, n_keys

    def __rich_console__(self, console, options):
        from rich.table import Table

        width = options.max_width
        layout = _Layout(self.headers, [[r[i] for r in self.rows] for i in range(len(self.headers))])
        chunks = layout.chunks(self.n_keys, width)
        limit = min(layout.limit(idx, width) for idx in chunks)  # the same wrapping in every table
        for k, idx in enumerate(chunks):
            t = Table(title=self.title if k == 0 else None)
            for h in layout.wrapped(idx, limit):
                t.add_column(h, justify="right", overflow="fold")
            for r in self.rows:
                t.add_row(*[r[i] for i in idx])
            yield t


def _shipped_sweep(arg: str) -> str:
    """``arg``, or the shipped sweep file ``scenarios/sweeps/ARG.yaml`` when ``arg`` is a bare name that
    is no file here and no scenario (``uavloc sweep wind_attitude``)."""
    from sim.config.paths import SCENARIO_DIR

    p = Path(arg)
    shipped = SCENARIO_DIR / "sweeps" / f"{p.name}.yaml"
    if p.suffix or p.exists() or len(p.parts) != 1 or (SCENARIO_DIR / f"{p.name}.yaml").is_file():
        return arg
    return str(shipped) if shipped.is_file() else arg


def _scenario_exists(arg: str) -> None:
    """FileNotFoundError unless ``arg`` names a scenario; a missing ``.yaml`` path may have meant a sweep
    file, so the shipped sweep files are listed beside the scenarios."""
    from sim.config.paths import SCENARIO_DIR
    from sim.config.scenario import resolve_scenario_path

    try:
        resolve_scenario_path(arg)
    except FileNotFoundError as exc:
        if Path(arg).suffix.lower() not in (".yaml", ".yml") and len(Path(arg).parts) != 1:
            raise
        sweeps = ", ".join(f.stem for f in sorted((SCENARIO_DIR / "sweeps").glob("*.yaml")))
        raise FileNotFoundError(
            f"{arg}: no such sweep file or scenario (shipped sweep files, by name or as "
            f"{SCENARIO_DIR / 'sweeps'}/NAME.yaml: {sweeps}); {exc}"
        ) from None


def main(args: argparse.Namespace) -> int:
    from rich.console import Console

    from sim.cli.common import check_run_options, default_out, run_progress
    from sim.experiments.sweep import SweepFailedError, parse_grid, run_sweep, summarise
    from sim.experiments.sweep_spec import looks_like_sweep_file, prepare_sweep

    check_run_options(args)
    if args.seed_start < 0:
        raise UavlocInputError(f"--seed-start must be >= 0, got {args.seed_start}")
    from sim.output.outdir import check_out_dir

    if args.out is not None:
        from sim.output.outdir import refuse_foreign_folder

        check_out_dir(args.out)
        refuse_foreign_folder(args.out, "sweep")
    if args.scheduler is not None:
        from sim.experiments.sweep import check_scheduler

        check_scheduler(args.scheduler)
    seeds = None if args.seeds is None else list(range(args.seed_start, args.seed_start + args.seeds))
    samples = None
    sweep_file = None
    args.scenario = _shipped_sweep(args.scenario)
    out = default_out(args, "sweep", Path(args.scenario).stem)
    if looks_like_sweep_file(args.scenario):
        if args.grid:
            raise UavlocInputError(f"{args.scenario}: a sweep file gives its grid itself; drop --grid (or add the key to the file's grid:)")
        extra = tuple(args.overrides)
        prep = prepare_sweep(args.scenario, seeds=seeds, duration_s=args.duration, extra_fixed=extra, render=args.render)
        if seeds is None and args.seed_start:  # --seed-start without --seeds: the file's seed count, from START
            if list(prep.seeds) != list(range(len(prep.seeds))):
                raise UavlocInputError(
                    f"{args.scenario}: the file lists its seeds ({', '.join(map(str, prep.seeds))}); --seed-start shifts "
                    "seeds 0..N-1 only: give --seeds N with it"
                )
            seeds = list(range(args.seed_start, args.seed_start + len(prep.seeds)))
            prep = prepare_sweep(args.scenario, seeds=seeds, duration_s=args.duration, extra_fixed=extra, render=args.render)
        scenario, grid, seeds, fixed, render = (str(prep.scenario_path), prep.grid, prep.seeds, prep.fixed, prep.render)
        samples, sweep_file, keys, n_points = prep.samples or None, str(prep.sweep_path.resolve()), prep.keys, prep.n_runs
    else:
        _scenario_exists(args.scenario)
        grid = parse_grid(args.grid)
        fixed = tuple(args.overrides) + ((f"duration_s={args.duration}",) if args.duration else ())
        seeds = seeds or list(range(args.seed_start, args.seed_start + 5))
        scenario, render, keys = args.scenario, bool(args.render), [k for k, _ in grid]
        n_points = len(seeds) * math.prod(len(v) for _, v in grid)
    check_out_dir(out)
    err = Console(stderr=True, quiet=args.quiet)
    with run_progress("sweep", err, disable=args.quiet) as bar:
        task = bar.add_task("sweep", total=n_points)
        try:
            df = run_sweep(
                scenario,
                grid,
                seeds,
                out,
                fixed=fixed,
                render=render,
                workers=args.workers,
                scheduler=args.scheduler,
                on_row=lambda row: bar.advance(task),
                samples=samples,
                sweep_file=sweep_file,
                force=args.force,
                resume=args.resume,
            )
        except SweepFailedError as exc:
            print(f"uavloc sweep: {exc}", file=sys.stderr)
            return 1
    if not args.quiet:
        summary = summarise(df, keys)
        if keys and len(summary) > 40:  # many random samples: the overall mean and spread instead
            keys = []
            summary = summarise(df, keys)
        title = f"sweep of {args.scenario}: {len(df)} run{'' if len(df) == 1 else 's'}"
        table_console().print(summary_table(summary, keys, title, n_seeds=len(seeds)))
        from sim.experiments.sweep import flight_failed_mask

        failed = df["termination"].astype(str).str.startswith("error").sum() if "termination" in df else 0
        flights = int(flight_failed_mask(df).sum())
        table_console().print(
            f"results: {out}/results.csv, summary.csv, errors.png; failed runs: {failed}"
            + (f" (rerun the same command with --out {out} to redo them)" if failed else "")
            + f"; failed flights (left the envelope) left out of the summary: {flights}"
        )
    from sim.experiments.sweep import run_status

    if len(df) and "termination" in df and (df["termination"].map(run_status) != "ok").all():
        print(
            f"uavloc sweep: no run of the sweep gave a result (every run failed or its flight left the envelope; "
            f"see the termination column of {out}/results.csv)",
            file=sys.stderr,
        )
        return 1
    return 0
