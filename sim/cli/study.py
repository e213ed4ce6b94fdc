"""`uavloc study`: thesis_orbit over many seeds, against the thesis's chapter 4 and Table 5.1."""

from __future__ import annotations

from sim.cli.common import FittedTable, add_resume_options, out_path, resume_rule, table_console

import argparse
import sys

from sim.config.errors import UavlocInputError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "study",
        help="thesis reproduction: thesis_orbit over N seeds vs the Monte Carlo r95 and Table 5.1",
        description="Fly SCENARIO (default thesis_orbit) for --seeds seeds without and with the crosswind rejection "
        "of thesis ch. 5; compare pooled raw errors with the Monte Carlo 95% radius and filter errors with Table 5.1. "
        "Writes runs.csv and study.json into --out (and study_manifest.json, its settings, and runs.jsonl, one line "
        "per run). " + resume_rule("study"),
    )
    p.add_argument("--scenario", default="thesis_orbit", help="scenario YAML file or name (default thesis_orbit)")
    p.add_argument("--seeds", type=int, default=20, help="seeds, each flown without and with the rejection (default 20)")
    p.add_argument(
        "--seed-start", type=int, default=0, metavar="START", help="the first seed (default 0; the evaluation seeds start at 100000)"
    )
    p.add_argument(
        "--reject-crosswind-deg",
        type=float,
        default=30.0,
        metavar="DEG",
        help="the second arm's crosswind rejection: samples within +-DEG of the crosswind legs left out (default 30)",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="seconds per run (default: the scenario's duration_s)")
    p.add_argument(
        "--render", action=argparse.BooleanOptionalAction, default=False, help="render and segment, or not (default: analytic projection)"
    )
    p.add_argument("--workers", type=int, default=1, help="local Dask worker processes (1: in-process)")
    p.add_argument("--scheduler", default=None, help="address of a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--json", action="store_true", help="print machine-readable results")
    p.add_argument(
        "--out",
        type=out_path,
        default=None,
        help="output folder for runs.csv and study.json (default: a new folder runs/study-<scenario>-<date>-<time>)",
    )
    add_resume_options(p, "study", "study_manifest.json, runs.jsonl, runs.csv, study.json")
    p.set_defaults(func=main)


def _write_csv(frame, path) -> None:
    from sim.harness.resume import atomic_write

    atomic_write(path, lambda tmp: frame.to_csv(tmp, index=False))


def main(args: argparse.Namespace) -> int:
    import pandas as pd
    from rich.console import Console
    from rich.table import Table

    from pathlib import Path

    from sim.cli.common import check_run_options, default_out, run_progress
    from sim.experiments.study import StudyFailedError, thesis_study

    check_run_options(args)
    if args.seeds < 2:
        raise UavlocInputError(f"--seeds must be >= 2 (spread over seeds is reported), got {args.seeds}")
    if not (0 <= args.reject_crosswind_deg <= 90):
        raise UavlocInputError(f"--reject-crosswind-deg must be in 0..90, got {args.reject_crosswind_deg}")
    args.out = default_out(args, "study", Path(args.scenario).stem)
    from sim.output.outdir import check_out_dir, refuse_foreign_folder

    check_out_dir(args.out)  # before the runs, not after them
    refuse_foreign_folder(args.out, "study")  # e.g. a comparison's runs.csv (its resume state) is not replaced
    if args.scheduler is not None:
        from sim.experiments.sweep import check_scheduler

        check_scheduler(args.scheduler)
    from sim.config.scenario import load_scenario

    load_scenario(args.scenario)  # a bad scenario is an input error before any run
    err = Console(stderr=True, quiet=args.json)
    with run_progress("study", err, disable=args.json) as bar:
        task = bar.add_task("runs", total=2 * args.seeds)
        try:
            res = thesis_study(
                args.seeds,
                scenario=args.scenario,
                reject_crosswind_deg=args.reject_crosswind_deg,
                render=args.render,
                duration_s=args.duration,
                workers=args.workers,
                scheduler=args.scheduler,
                on_run=lambda r: bar.advance(task),
                seed_start=args.seed_start,
                out_dir=args.out,  # resumable: the runs in its runs.jsonl are not flown again
                force=args.force,
                resume=args.resume,
            )
        except StudyFailedError as exc:  # no figure; what was flown is kept
            where = ""
            if args.out is not None:
                args.out.mkdir(parents=True, exist_ok=True)
                _write_csv(pd.DataFrame(exc.runs), args.out / "runs.csv")
                where = f"; the runs are in {args.out / 'runs.csv'}"
            print(f"uavloc {exc}{where}", file=sys.stderr)
            return 1
    from sim.experiments.study import dumps_study

    text = dumps_study(res)  # strict JSON: NaN figures are null
    if args.out is not None:  # from the run log (the figures of the runs it holds)
        from sim.harness.resume import write_text

        args.out.mkdir(parents=True, exist_ok=True)
        _write_csv(pd.DataFrame(res.runs), args.out / "runs.csv")
        write_text(args.out / "study.json", text)
    if res.interrupted:
        hint = getattr(args, "resume_hint", None)  # (a default folder's: a rerun without --out would start afresh)
        print(
            f"uavloc study: interrupted after {len(res.runs)} finished runs; figures are over those" + (f"; {hint}" if hint else ""),
            file=sys.stderr,
        )
    if res.failed:
        print(f"uavloc study: {len(res.failed)} run(s) failed and are left out of the figures", file=sys.stderr)
    if res.flight_failed:
        print(
            f"uavloc study: {res.flight_failed} flight(s) failed (left the envelope; see runs.csv termination) "
            "and are left out of the figures",
            file=sys.stderr,
        )
    written = f"wrote {args.out / 'runs.csv'} and {args.out / 'study.json'}"
    if args.json:
        print(text, end="")
        print(written, file=sys.stderr)
        return 130 if res.interrupted else 0
    con = table_console()
    excl = f"; {res.flight_failed} failed flight(s) left out" if res.flight_failed else ""
    n_wo, n_w = res.runs_in_figures.get("without", res.seeds), res.runs_in_figures.get("with", res.seeds)
    over = (
        f"{res.seeds} seeds" if n_wo == n_w == res.seeds else f"{n_wo} (no rejection) and {n_w} (rejection) of {res.seeds} seeds"
    ) + f" ({args.seed_start}-{args.seed_start + res.seeds - 1})"  # interrupted or failed runs
    t = Table(
        title=f"{args.scenario}: final filter error (m) over {over}{excl}, against the true position and against its GPS "
        "survey (the thesis's truth: scoring.truth gps_survey), beside thesis Table 5.1 (one flight); each cell the median "
        "[95 % bootstrap interval] / mean ± sd [95 % interval], and where the median's interval lies against the thesis "
        "(below / above / undecided: it spans it)"
    )
    for c in (
        "filter",
        "truth",
        "thesis, no wind corr.",
        "ours, no rejection",
        "thesis, wind corr.",
        f"ours, reject ±{res.reject_crosswind_deg:g}° crosswind",
    ):
        t.add_column(c, justify="right")

    def ci(pair) -> str:
        lo, hi = pair
        return f" [{lo:.2f}, {hi:.2f}]" if lo == lo else ""

    def cell(c: dict) -> str:
        if not c or not c.get("n"):
            return "-"
        return (
            f"{c['median_m']:.2f}{ci(c['median_ci95_m'])} / {c['mean_m']:.2f} ± {c['sd_m']:.2f}{ci(c['mean_ci95_m'])}; "
            f"{c['vs_thesis']} (n {c['n']})"
        )

    for name, f in res.filters.items():
        for truth, cells in f.get("by_truth", {}).items():
            label = "true position" if truth == "true" else "GPS survey"
            t.add_row(name, label, f"{f['thesis'][0]:.1f}", cell(cells["without"]), f"{f['thesis'][1]:.1f}", cell(cells["with"]))
    con.print(FittedTable(t))
    n = res.mc_nominal
    con.print(
        f"raw per-sample errors, pooled: p95 = {res.raw_p95_m['without']:.2f} m (with rejection "
        f"{res.raw_p95_m['with']:.2f} m); Monte Carlo r95 at the flown geometry (az {n.gimbal_az_deg:.1f}°, "
        f"el {n.gimbal_el_deg:.1f}°, roll {n.roll_deg:.1f}°, pitch {n.pitch_deg:.1f}°) = {res.mc_r95_m:.2f} m; "
        f"ratio {res.p95_over_r95:.2f}"
    )
    con.print(written, highlight=False)
    return 130 if res.interrupted else 0
