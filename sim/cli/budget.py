"""`uavloc budget SCENARIO --seeds N [--workers 2] [--out DIR]`: the error budget of a scenario."""

from __future__ import annotations

import argparse
from pathlib import Path

from sim.config.errors import UavlocInputError

from sim.cli.common import add_resume_options, add_set_option, out_path, resume_rule


def add_parser(sub) -> None:
    p = sub.add_parser(
        "budget",
        help="error budget: final error with each error source alone, and with all but it",
        description="For each error source of SCENARIO (sim/experiments/budget.py: SOURCES), run the thesis "
        "pipeline with ONLY that source on and with everything BUT it, over --seeds; write budget.csv, "
        "budget.md, budget.png and runs.csv into --out (and budget_manifest.json, its settings, and runs.jsonl, one "
        "line per run). --out must be a new folder or an earlier budget's; a run, sweep, study or compare folder is "
        "refused. " + resume_rule("budget"),
    )
    p.add_argument("scenario", help="scenario YAML file, or the name of one in scenarios/ (e.g. thesis_orbit)")
    p.add_argument("--seeds", type=int, default=10, help="seeds per case (default 10)")
    p.add_argument("--seed-start", type=int, default=0, metavar="START", help="the first seed (default 0)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="seconds per run (default: the scenario's duration_s)")
    p.add_argument("--render", action="store_true", help="render and segment (default: analytic)")
    p.add_argument("--no-render", dest="render", action="store_false", help="analytic projection + pixel noise (the default)")
    p.add_argument("--workers", type=int, default=1, help="processes (at most 2 on a shared machine)")
    p.add_argument("--sources", default=None, help="comma-separated subset of the sources; every other source is off in every run")
    p.add_argument(
        "--floor",
        action="store_true",
        help="fly only the all-on and the GPS-floor runs (every source off but the GPS, and the wind when the station "
        "estimates it): the goal's two figures, without every source's pair",
    )
    add_set_option(p, "a fixed override for every run (repeatable)")
    p.add_argument("--out", type=out_path, default=None, help="output folder (default: a new folder runs/budget-<scenario>-<date>-<time>)")
    add_resume_options(p, "budget", "budget_manifest.json, runs.jsonl, budget.csv, budget.md, budget.png, runs.csv")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from rich.console import Console

    from sim.cli.common import default_out, run_progress
    from sim.output.outdir import check_out_dir
    from sim.experiments.budget import OWN_FILES, check_out_folder, markdown, run_budget, write_outputs

    if args.workers < 1:
        raise UavlocInputError(f"--workers must be >= 1, got {args.workers}")
    out = check_out_dir(default_out(args, "budget", Path(args.scenario).stem))
    force, resume = bool(getattr(args, "force", False)), bool(getattr(args, "resume", False))
    check_out_folder(out, force=force, resume=resume)  # before any run
    con = Console(stderr=True)
    # the same progress as `uavloc sweep` / `study`: a bar on a terminal, whole lines in a log
    with run_progress("budget", con) as bar:
        task = bar.add_task("budget", total=None)
        shown = 0

        def progress(done: int, total: int) -> None:
            nonlocal shown
            bar.update(task, total=total)
            bar.advance(task, done - shown)
            shown = done

        res = run_budget(
            args.scenario,
            seeds=args.seeds,
            seed_start=args.seed_start,
            duration_s=args.duration,
            render=args.render,
            workers=args.workers,
            sources=[s for s in args.sources.split(",") if s] if args.sources else None,
            fixed=tuple(args.overrides),
            progress=progress,
            out_dir=out,  # resumable: the runs in its runs.jsonl are not flown again (--force: its own files go first)
            force=force,
            resume=resume,
            floor_only=bool(getattr(args, "floor", False)),
        )
    dur = f", {args.duration:g} s" if args.duration else ""
    title = f"{Path(args.scenario).stem}: error budget ({_seeds(len(res.seeds))}{dur}, {'rendered' if args.render else 'analytic'})"
    if res.flown or force or not all((out / n).is_file() for n in OWN_FILES):  # a rerun of a complete budget writes nothing
        write_outputs(res, out, title)
    from sim.cli.common import markdown_tables, table_console

    con = table_console()
    for part in markdown_tables(markdown(res, title)):  # budget.md's table, as the other commands print theirs
        con.print(part, highlight=False, soft_wrap=isinstance(part, str))
    con.print(f"written: {out}/budget.csv, budget.md, budget.png, runs.csv", highlight=False, soft_wrap=True)
    return 0


def _seeds(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"
