"""`uavloc run SCENARIO.yaml`: fly one scenario headless and write its run folder
(:func:`sim.harness.run_folder.fly_to_folder` owns the folder; this module parses and prints)."""

from __future__ import annotations

import argparse
import sys

from sim.cli.common import add_set_option, out_path
from sim.harness.run_folder import EXIT_CODES
from sim.output.outdir import command_out_dir, default_out_dir  # noqa: F401  (tests import default_out_dir from here)

# A run that left the flight envelope (ground contact, loss of control, orbit not held, left the
# scene) wrote its outputs but is not a result.
EXIT_FLIGHT_FAILED = EXIT_CODES["flight_failed"]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "run",
        help="fly a scenario closed loop, headless, writing recording.rrd, metrics.json, samples.csv, plots",
        description="Fly SCENARIO closed loop and write recording.rrd, metrics.json and samples.csv into --out.",
    )
    p.add_argument("scenario", help="scenario YAML file, or the name of one in scenarios/ (e.g. thesis_orbit)")
    p.add_argument("--out", type=out_path, default=None, help="output folder (default: a new folder runs/run-<scenario>-<date>-<time>)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario seed")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="override duration_s")
    p.add_argument("--no-render", action="store_true", help="analytic projection + pixel noise instead of rendering")
    add_set_option(p)
    p.add_argument("--no-recording", action="store_true", help="skip the rerun recording")
    p.add_argument("--no-plots", action="store_true", help="skip estimates.png and convergence.png")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary table")
    p.add_argument(
        "--force", action="store_true", help="--out holds an earlier run's files: delete them (only those) and write this run there"
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from sim.cli.common import print_run_summary, scenario_with_options
    from sim.harness.run_folder import fly_to_folder

    scn, source = scenario_with_options(args)
    out = args.out if args.out is not None else command_out_dir("run", scn.name)
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:.0f}/{task.total:.0f} sim s"),
        TimeRemainingColumn(),
        console=Console(stderr=True, quiet=args.quiet),
        transient=True,
        disable=args.quiet,
    ) as bar:
        task = bar.add_task(f"{scn.name} seed {scn.seed}", total=scn.duration_s)
        res = fly_to_folder(
            scn,
            out,
            render=not args.no_render,
            recording=not args.no_recording,
            plots=not args.no_plots,
            force=args.force,
            sigterm=True,
            source=source,
            option="--out",
            force_option="--force",
            progress=lambda t, total: bar.update(task, completed=t),
        )
    t, err = res.sim_time_s, sys.stderr
    if res.status == "interrupted":  # said once, here (the top level would add its own "interrupted" line)
        print(f"uavloc run: interrupted at t = {t:.2f} s; partial outputs in {out}" if res.result else "uavloc run: interrupted", file=err)
    elif res.status == "failed":
        why = f"{type(res.error).__name__}: {res.error}{res.error_at}"
        print(
            f"uavloc run: {scn.name} failed at t = {t:.2f} s: {why}\n  partial outputs written to {out}; traceback in {res.error_log}",
            file=err,
        )
    else:
        if not args.quiet:
            print_run_summary(res.metrics, out)
        if res.status == "flight_failed":
            what = f"the flight failed ({res.result.termination}) at t = {t:.2f} s"
            print(f"uavloc run: {what}; its figures are not a result (exit code {EXIT_FLIGHT_FAILED})", file=err)
    return res.exit_code
