"""`uavloc compare`: scenarios x localization methods, median / p95 final error over seeds."""

from __future__ import annotations

import argparse
import csv as csv_module
from pathlib import Path

from sim.cli.common import table_console


def add_parser(sub) -> None:
    p = sub.add_parser(
        "compare",
        help="methods comparison: thesis pipeline vs each method alone vs all together, over scenarios",
        description="Fly each scenario row with each method (scenario overrides and extra estimators, "
        "sim/experiments/compare.py) over --seeds seeds; write comparison.csv and comparison.md into --out "
        "(and runs.csv, one line per run as it finishes, so a stopped comparison keeps what it flew). "
        "Rows or methods not available yet are reported as n/a.",
    )
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--workers", type=int, default=1, help="processes (at most 2 on a shared machine)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default comparisons/<time>)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="seconds per run (default: scenario's)")
    from sim.experiments.compare import METHODS, ROWS

    p.add_argument("--rows", default=None,
                   help="comma-separated row names (default: all): " + ", ".join(r.name for r in ROWS))
    p.add_argument("--methods", default=None,
                   help="comma-separated method names (default: all): " + ", ".join(m.name for m in METHODS))
    p.add_argument("--no-all", action="store_true", help="leave out the all-methods column")
    p.add_argument("--force", action="store_true", help="overwrite an earlier comparison in --out")
    p.add_argument("--resume", action="store_true",
                   help="go on with a stopped comparison in --out: the runs in its runs.csv with the same row, "
                   "method, seed and overrides are kept, the rest flown")
    p.set_defaults(func=main)


RUNS_COLUMNS = ["row", "method", "estimator", "seed", "final_error_m", "failure", "overrides"]


def read_runs(path: Path) -> tuple[dict, list[list[str]]]:
    """({run key: final error m or None (failed)}, the rows to keep) of an earlier runs.csv; rows
    without the overrides column (written before it existed) cannot be matched and are not kept."""
    done, kept = {}, []
    with open(path, newline="") as f:
        for r in csv_module.DictReader(f):
            if r.get("overrides") is None:
                continue
            key = (r["row"], r["method"], r["estimator"], int(r["seed"]), r["overrides"])
            done[key] = float(r["final_error_m"]) if r["final_error_m"] else None
            kept.append([r[c] for c in RUNS_COLUMNS])
    return done, kept


def main(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from sim.cli.common import check_run_options, run_progress
    from sim.cli.run import default_out_dir
    from sim.experiments import compare as C

    check_run_options(args)
    rows = C.select(args.rows.split(",") if args.rows else None, C.ROWS, "rows")
    methods = C.select(args.methods.split(",") if args.methods else None, C.METHODS, "methods")
    from sim.cli.outdir import check_out_dir

    out = check_out_dir(args.out or default_out_dir("compare", parent="comparisons"))
    from sim.config.errors import UavlocInputError

    if args.resume and args.force:
        raise UavlocInputError("--resume and --force: choose one (--force starts the comparison afresh)")
    earlier = [n for n in ("comparison.csv", "comparison.md", "runs.csv") if (out / n).exists()]
    if earlier and not (args.force or args.resume):
        raise UavlocInputError(f"--out {out}: holds an earlier comparison ({', '.join(earlier)}); give another "
                               "--out, --resume to go on with it, or --force to overwrite it")
    done, kept_rows = {}, []
    if args.resume:
        if not (out / "runs.csv").is_file():
            raise UavlocInputError(f"--resume: {out / 'runs.csv'} does not exist (nothing to go on with); "
                                   "leave out --resume to start a comparison there")
        done, kept_rows = read_runs(out / "runs.csv")
    out.mkdir(parents=True, exist_ok=True)
    with run_progress("compare", Console(stderr=True)) as bar, open(out / "runs.csv", "w", newline="") as f:
        # every finished run at once (row, method, seed, final error), so a stopped comparison keeps them
        w = csv_module.writer(f)
        w.writerow(RUNS_COLUMNS)
        w.writerows(kept_rows)
        f.flush()

        def on_result(cell, seed, r) -> None:
            bad = isinstance(r, BaseException) or r is None
            w.writerow([cell.row, cell.method, cell.estimator, seed, "" if bad else repr(float(r)),
                        (f"{type(r).__name__}: {r}" if isinstance(r, BaseException) else "no estimate") if bad else "",
                        " ".join(cell.overrides)])
            f.flush()

        task = bar.add_task("runs", total=None)
        cells = C.run_comparison(seeds=args.seeds, workers=args.workers, duration_s=args.duration, rows=rows,
                                 methods=methods, include_all=not args.no_all,
                                 on_plan=lambda n: bar.update(task, total=n), on_run=lambda: bar.advance(task),
                                 on_result=on_result, done=done)
    csv, md = C.write_outputs(cells, out, args.seeds, args.duration)
    heads = C.column_estimators(cells)
    cols = list(heads)
    t = Table(title=f"final error median / p95 over {args.seeds} seed(s), m (the estimator each column reports "
                    "in brackets)")
    t.add_column("scenario")
    for m, e in heads.items():
        t.add_column(f"{m}\n({e})", justify="right")
    by = {(c.row, c.method): c for c in cells}
    for r in dict.fromkeys(c.row for c in cells):
        t.add_row(r, *[by[(r, m)].text() + (f" ({by[(r, m)].estimator})" if m == C.ALL and by[(r, m)].available
                                             else "") if (r, m) in by else "" for m in cols])
    con = table_console()
    con.print(t)
    for c in cells:
        if not c.available and c.method == cols[0]:
            con.print(f"{c.row}: {c.note}")
    notes = {c.method: c.note for c in cells if not c.available and c.note.startswith("key")}
    for m, n in notes.items():
        con.print(f"{m}: {n}")
    for c in cells:
        if c.method == C.ALL and c.available and c.note:
            con.print(f"{c.row}, all: {c.note}")
    con.print(f"wrote {csv} and {md}")
    failed = sum(c.failed for c in cells)
    return 1 if failed and not any(c.errors_m for c in cells) else 0
