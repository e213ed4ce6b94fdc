"""`uavloc nees SCENARIO --seeds N`: consistency of each estimator's reported covariance."""

from __future__ import annotations

from sim.cli.common import FittedTable, add_set_option, table_console

import argparse
import math

from sim.config.errors import UavlocInputError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "nees",
        help="consistency study: NEES of every estimator's final estimate over seeds vs its chi-square band",
        description="Fly SCENARIO for --seeds seeds in-process; for every estimator that reports a covariance, the "
        "mean NEES of its final estimate against the truth, with the two-sided chi-square band.",
    )
    p.add_argument("scenario", help="scenario YAML file, or the name of one in scenarios/ (e.g. thesis_orbit)")
    p.add_argument("--seeds", type=int, default=20, help="how many seeds (default 20)")
    p.add_argument("--seed-start", type=int, default=None, metavar="START", help="the first seed (default 0, or 100000 with --eval)")
    p.add_argument(
        "--eval",
        action="store_true",
        help="fly the evaluation seeds (100000 on), which no tuning looks at, instead of the tuning seeds (0-99): for figures to report",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="seconds per run (default: the scenario's duration_s)")
    add_set_option(
        p,
        "a scenario override (value is YAML), repeatable; e.g. --set 'estimators=[{name: tri, kind: "
        "triangulation}]' --set mission.center_estimator=tri (the orbit centre must follow an entry)",
    )
    p.add_argument(
        "--render", action=argparse.BooleanOptionalAction, default=False, help="render and segment, or not (default: analytic projection)"
    )
    p.add_argument("--workers", type=int, default=1, help="processes (at most 2 on a shared machine)")
    p.add_argument("--confidence", type=float, default=0.95, help="the chi-square band's two-sided confidence (default 0.95)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from sim.cli.common import check_run_options, run_progress
    from sim.experiments.consistency_study import nees_study

    from sim.experiments.compare import EVAL_SEED_START, EVAL_SEEDS

    check_run_options(args)
    if not 0 < args.confidence < 1:
        raise UavlocInputError(f"--confidence must be in (0, 1), got {args.confidence}")
    if args.eval and args.seed_start is not None:
        raise UavlocInputError("--eval flies the evaluation seeds from 100000 on: give --eval or --seed-start, not both")
    if args.eval and args.seeds > len(EVAL_SEEDS):
        raise UavlocInputError(
            f"--seeds {args.seeds}: the evaluation seeds are {EVAL_SEEDS.start}-{EVAL_SEEDS.stop - 1}; give at most {len(EVAL_SEEDS)}"
        )
    seed_start = EVAL_SEED_START if args.eval else (args.seed_start or 0)
    if args.seed_start is not None and args.seed_start < 0:
        raise UavlocInputError(f"--seed-start must be >= 0, got {args.seed_start}")
    with run_progress("nees", Console(stderr=True)) as bar:
        task = bar.add_task("runs", total=args.seeds)
        res = nees_study(
            args.scenario,
            args.seeds,
            overrides=tuple(args.overrides),
            render=args.render,
            workers=args.workers,
            seed_start=seed_start,
            duration_s=args.duration,
            confidence=args.confidence,
            on_run=lambda: bar.advance(task),
        )
    seeds = f"seed {seed_start}" if args.seeds == 1 else f"seeds {seed_start}-{seed_start + args.seeds - 1}"
    t = Table(
        title=f"NEES of the final estimate, {res.scenario}: {args.seeds} seed{'' if args.seeds == 1 else 's'} ({seeds}), "
        f"{args.confidence:.0%} chi-square band of the mean"
    )
    for c in ("estimator", "kind", "dof", "runs", "mean NEES", "median NEES", "band", "mean |error| m", "mean sigma m", "verdict"):
        t.add_column(c, justify="left" if c in ("estimator", "kind", "verdict") else "right")
    for r in res.rows:
        t.add_row(
            r.estimator,
            r.kind,
            str(r.dof),
            str(r.runs),
            f"{r.mean_nees:.3g}",
            f"{r.median_nees:.3g}",
            f"({r.band[0]:.2f}, {r.band[1]:.2f})",
            f"{r.mean_error_m:.2f}",
            f"{r.mean_sigma_m:.2f}",
            r.verdict,
        )
    con = table_console()
    con.print(FittedTable(t))
    r = Table(
        title=f"95 % horizontal radius of the final covariance (r95) against the horizontal error, {res.scenario}, {seeds}: "
        "medians [95 % bootstrap interval]"
    )
    for c in ("estimator", "runs", "median r95 m", "median error m", "error <= r95"):
        r.add_column(c, justify="left" if c == "estimator" else "right")

    def med(row, which, value):
        lo, hi = row.interval(which)
        return f"{value:.2f} [{lo:.2f}, {hi:.2f}]" if math.isfinite(lo) else f"{value:.2f}"

    for row in res.rows:
        if row.runs:
            r.add_row(
                row.estimator,
                str(row.runs),
                med(row, "r95_m", row.median_r95_m),
                med(row, "horizontal_error_m", row.median_horizontal_error_m),
                f"{row.within_r95} of {row.runs}",
            )
    con.print(FittedTable(r))
    if res.skipped:
        con.print(f"no covariance reported (skipped): {', '.join(res.skipped)}")
    for r in res.rows:
        if r.invalid:
            con.print(
                f"{r.estimator}: {len(r.invalid)} covariance(s) that are no covariance, left out (seed "
                + "; seed ".join(f"{s}: {why}" for s, why in r.invalid[:3])
                + (" ..." if len(r.invalid) > 3 else "")
                + ")"
            )
    if res.failed:
        con.print(f"[red]{len(res.failed)} run(s) failed[/]: " + "; ".join(f"seed {s}: {m}" for s, m in res.failed))
    return 1 if res.failed and not res.rows else 0
