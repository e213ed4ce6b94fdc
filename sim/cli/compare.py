"""`uavloc compare`: scenarios x localization methods, median / p95 final error over seeds."""

from __future__ import annotations

import argparse
import csv as csv_module
from pathlib import Path

from sim.cli.common import FittedTable, add_resume_options, out_path, resume_rule, table_console


def add_parser(sub) -> None:
    p = sub.add_parser(
        "compare",
        help="methods comparison: thesis pipeline vs each method alone vs all together, over scenarios",
        description="Fly each scenario row with each method (scenario overrides and extra estimators, "
        "sim/experiments/compare.py) over --seeds seeds; write comparison.csv and comparison.md into --out "
        "(and comparison.json, its settings; runs.jsonl, one line per run as it finishes; runs.csv, the runs "
        "as a table, written from it, also when the comparison is stopped). "
        "Rows or methods not available yet are reported as n/a. " + resume_rule("comparison"),
    )
    p.add_argument("--seeds", type=int, default=None, help=f"seeds per cell (default {DEFAULT_SEEDS})")
    p.add_argument("--workers", type=int, default=1, help="processes (at most 2 on a shared machine)")
    p.add_argument("--out", type=out_path, default=None, help="output folder (default: a new folder runs/compare-<date>-<time>)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="seconds per run (default: scenario's)")
    from sim.experiments.compare import METHODS, ROWS

    opt = lambda table: ", ".join(t.name for t in table if t.opt_in)  # noqa: E731 (a local shorthand)
    p.add_argument(
        "--rows",
        default=None,
        help="comma-separated row names (default: all but "
        + opt(ROWS)
        + ", which are rendered: name them): "
        + ", ".join(r.name for r in ROWS),
    )
    p.add_argument(
        "--methods",
        default=None,
        help="comma-separated method names (default: all but " + opt(METHODS) + ", which need a row with the map "
        "registration: name them): " + ", ".join(m.name for m in METHODS),
    )
    p.add_argument("--no-all", action="store_true", default=None, help="leave out the all-methods column")
    p.add_argument(
        "--eval",
        action="store_true",
        default=None,
        help="fly the evaluation seeds (100000 on), which no tuning looks at, instead of the tuning seeds (0-99): for figures to report",
    )
    add_resume_options(
        p,
        "comparison",
        "comparison.json, runs.jsonl, runs.csv, comparison.csv, comparison.md",
        resume_extra="; with --resume the settings left out (--rows, --methods, --seeds, --duration, --no-all, --eval) "
        "are the ones stored in its comparison.json, and those given must be the same as stored",
    )
    p.set_defaults(func=main)


DEFAULT_SEEDS = 20


from sim.experiments.compare import RUNS_COLUMNS  # noqa: E402 (runs.csv's columns, named here as before)


def read_runs(path: Path) -> tuple[dict, list[list[str]]]:
    """({run key: final error m or None (failed)}, the rows to keep) of a runs.csv; rows without the
    overrides column (written before it existed) cannot be matched and are not kept."""
    done, kept = {}, []
    with open(path, newline="") as f:
        for r in csv_module.DictReader(f):
            if r.get("overrides") is None:
                continue
            key = (r["row"], r["method"], r["estimator"], int(r["seed"]), r["overrides"])
            done[key] = float(r["final_error_m"]) if r["final_error_m"] else None
            kept.append([r[c] for c in RUNS_COLUMNS])
    return done, kept


def legacy_runs(path: Path) -> list[tuple[list, dict, bool]]:
    """The runs of a runs.csv written before comparisons had a run log, as run log entries
    ``(run key, row, ok)`` (:mod:`sim.harness.resume`): a folder of the previous uavloc resumes from them."""
    from sim.experiments import compare as C

    _, kept = read_runs(path)
    out = []
    for row, method, estimator, seed, fe, failure, overrides in kept:
        ok = bool(fe) or C.failure_is_result(failure)
        out.append(([row, method, estimator, int(seed), overrides], {"final_error_m": float(fe) if fe else None, "failure": failure}, ok))
    return out


def _legacy_hint(path: Path) -> str:
    """The options a runs.csv written without a manifest seems to come from (what it holds so far)."""
    import re

    rows, methods, seeds, durations = {}, {}, set(), set()  # dicts: the names in their first order
    try:
        with open(path, newline="") as f:
            for r in csv_module.DictReader(f):
                rows[r["row"]] = methods[r["method"]] = None
                seeds.add(int(r["seed"]))
                m = re.match(r"duration_s=(\S+)", r.get("overrides") or "")
                durations.add(float(m.group(1)) if m else None)
    except (OSError, KeyError, ValueError, TypeError):
        return ""
    if not rows:
        return ""
    opts = [f"--rows {','.join(rows)}", f"--methods {','.join(m for m in methods if m != 'all')}", f"--seeds {max(seeds) + 1}"]
    if len(durations) == 1 and None not in durations:
        opts.append(f"--duration {next(iter(durations)):g}")
    if "all" not in methods:
        opts.append("--no-all")
    return f"; its runs.csv holds runs of {' '.join(opts)} (at least: a stopped comparison may not have reached every row, method or seed)"


def main(args: argparse.Namespace) -> int:
    import sys

    from rich.console import Console
    from rich.table import Table

    from sim.cli.common import check_run_options, default_out, run_progress
    from sim.config.errors import UavlocInputError
    from sim.experiments import compare as C

    check_run_options(args)
    # the run-defining options given on this command line (None: not given); unknown names fail first
    given = {
        "rows": args.rows.split(",") if args.rows else None,
        "methods": args.methods.split(",") if args.methods else None,
        "seeds": args.seeds,
        "duration_s": args.duration,
        "include_all": False if args.no_all else None,
        "seed_start": C.EVAL_SEED_START if args.eval else None,
    }
    given = {k: v for k, v in given.items() if v is not None}
    C.select(given.get("rows"), C.ROWS, "rows")
    C.select(given.get("methods"), C.METHODS, "methods")
    from sim.output.outdir import check_out_dir

    if args.resume and args.force:
        raise UavlocInputError("--resume and --force: choose one (--force starts the comparison afresh)")
    out = check_out_dir(default_out(args, "compare", "+".join(given["rows"]) if given.get("rows") else None))
    from sim.output.outdir import refuse_foreign_folder

    refuse_foreign_folder(out, "compare")

    from sim.harness.resume import LOG, ManifestDiffers, ResumableFolder

    stored = None if args.force else C.read_manifest(out)
    # a folder of an older uavloc: runs.csv without comparison.json (its settings unknown) or without runs.jsonl
    legacy = not args.force and (out / "runs.csv").is_file() and not (out / LOG).exists()
    if legacy and stored is None:
        if not args.resume:
            raise UavlocInputError(
                f"--out {out}: holds a comparison of an older uavloc (runs.csv, no {C.MANIFEST}), so its settings are not "
                "known: give --resume with the --rows, --methods, --seeds, --duration (and --no-all) it was made with "
                "to go on with it, --force to start afresh there, or another --out" + _legacy_hint(out / "runs.csv")
            )
        if not given:
            raise UavlocInputError(
                f"--resume --out {out}: it has no {C.MANIFEST} (made by an older uavloc), so its settings are not "
                "known: give the --rows, --methods, --seeds, --duration (and --no-all) it was made with" + _legacy_hint(out / "runs.csv")
            )
    if args.resume and stored is None and not legacy:
        raise UavlocInputError(
            f"--resume: --out {out} holds no comparison to go on with (no {C.MANIFEST}); leave out --resume to start a comparison there"
        )
    from_stored = args.resume and stored is not None  # --resume: the settings not given are the stored ones
    base = (
        stored
        if from_stored
        else {"rows": None, "methods": None, "seeds": DEFAULT_SEEDS, "duration_s": None, "include_all": True, "seed_start": 0}
    )
    settings = {k: given.get(k, base.get(k, 0 if k == "seed_start" else None)) for k in C.OPTIONS}
    pool = C.EVAL_SEEDS if settings["seed_start"] else C.TUNING_SEEDS
    if settings["seeds"] > len(pool):
        raise UavlocInputError(
            f"--seeds {settings['seeds']}: the {C.setting_text('seed_start', settings['seed_start'])} "
            f"are {pool.start}-{pool.stop - 1} ({len(pool)}); "
            + ("give at most 1000" if settings["seed_start"] else "give at most 100, or --eval for up to 1,000 evaluation seeds")
        )
    where = f" (stored in {out / C.MANIFEST})" if from_stored else ""
    try:
        rows = C.select(settings["rows"], C.ROWS, "rows")
        methods = C.select(settings["methods"], C.METHODS, "methods")
    except UavlocInputError as exc:
        raise UavlocInputError(f"{exc}{where}") from None
    man = C.manifest(
        rows,
        methods,
        seeds=settings["seeds"],
        duration_s=settings["duration_s"],
        include_all=settings["include_all"],
        seed_start=settings["seed_start"],
    )
    seeds, duration = man["seeds"], man["duration_s"]
    include_all = man["include_all"]
    keys = C.plan_keys(rows, methods, seeds=seeds, duration_s=duration, include_all=include_all, seed_start=man["seed_start"])
    try:
        folder = ResumableFolder.open(
            out,
            C.SPEC,
            man,
            keys=set(keys),
            force=args.force,
            resume=args.resume,
            legacy=(lambda: legacy_runs(out / "runs.csv")) if legacy else None,
        )
    except ManifestDiffers as exc:
        options, other = C.manifest_differences(exc.old, exc.new)
        if not (options or other):
            raise
        how = []
        if options and args.resume:
            how.append(
                f"leave out {', '.join(o.partition(':')[0] for o in options)} to resume it with its "
                f"stored settings (uavloc compare --out {out} --resume)"
            )
        elif options:
            how.append(f"give --resume alone to go on with it with its stored settings (uavloc compare --out {out} --resume)")
        if other or not args.resume:
            how.append(f"give --force{' instead of --resume' if args.resume else ''} to start it afresh")
        how.append("give another --out for a new comparison")
        raise UavlocInputError(
            f"{'--resume ' if args.resume else ''}--out {out}: holds a different comparison (it differs in: "
            f"{'; '.join(options + other)}; see {out / C.MANIFEST}); " + ", or ".join(how)
        ) from None
    if not folder.started:
        print(
            f"resuming {out}: {len(keys)} runs, {sum(k in folder.done for k in keys)} done "
            f"({C.settings_args(man)}{f'; the settings stored in {C.MANIFEST}' if from_stored else ''})",
            file=sys.stderr,
        )
    done = {k: row["final_error_m"] for k, row in folder.done.items()}
    complete = all(k in done for k in keys) and all((out / n).is_file() for n in C.SPEC.own_files)
    try:
        with run_progress("compare", Console(stderr=True)) as bar, folder:
            # every finished run into runs.jsonl at once (row, method, seed, final error), so a stopped comparison keeps them

            def on_result(cell, seed, r) -> None:
                row, ok = C.log_row(r)
                folder.append(C.run_key(cell, seed), row, ok)

            task = bar.add_task("runs", total=None)
            cells = C.run_comparison(
                seeds=seeds,
                workers=args.workers,
                duration_s=duration,
                rows=rows,
                methods=methods,
                include_all=include_all,
                on_plan=lambda n: bar.update(task, total=n),
                on_run=lambda: bar.advance(task),
                on_result=on_result,
                done=done,
                seed_start=man["seed_start"],
            )
    finally:  # runs.csv from the run log, also when the comparison is stopped
        if folder.appended or not (out / "runs.csv").is_file():
            C.write_runs_csv(out / "runs.csv", folder.rows(), keys)
    csv, md = out / "comparison.csv", out / "comparison.md"
    if not complete:  # a rerun into a complete comparison writes nothing
        C.write_outputs(cells, out, seeds, duration)
    heads = C.column_estimators(cells)
    cols = list(heads)
    t = Table(
        title=f"final error median [95 % bootstrap interval] / p95 over {seeds} seed(s) "
        f"({C.seed_range_text(cells)}), m (the estimator each column reports in brackets)"
    )
    t.add_column("scenario")
    for m, e in heads.items():
        t.add_column(f"{m}\n({e})", justify="right")
    by = {(c.row, c.method): c for c in cells}
    for r in dict.fromkeys(c.row for c in cells):
        t.add_row(
            r,
            *[
                by[(r, m)].text() + (f" ({by[(r, m)].estimator})" if m == C.ALL and by[(r, m)].available else "") if (r, m) in by else ""
                for m in cols
            ],
        )
    con = table_console()
    con.print(FittedTable(t))  # headers whole, or lettered with a legend on a narrow console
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
