"""`uavloc run SCENARIO.yaml`: fly one scenario headless and write its run folder
(:func:`sim.harness.run_folder.fly_to_folder` owns the folder; this module parses and prints)."""

from __future__ import annotations

import argparse
import sys

from sim.cli.common import out_path
from sim.config.errors import UavlocInputError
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
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY.PATH=VALUE",
        help="override a scenario key, e.g. --set wind.steady.speed_mps=4 (repeatable)",
    )
    p.add_argument("--no-recording", action="store_true", help="skip the rerun recording")
    p.add_argument("--no-plots", action="store_true", help="skip estimates.png and convergence.png")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary table")
    p.add_argument(
        "--force", action="store_true", help="--out holds an earlier run's files: delete them (only those) and write this run there"
    )
    p.set_defaults(func=main)


def prepare(args) -> tuple:
    """(the scenario with --seed, --duration and --set applied, where it came from for messages)."""
    from sim.config.scenario import load_scenario, resolve_scenario_path

    overrides = list(args.overrides)
    if args.seed is not None:
        if args.seed < 0:
            raise UavlocInputError(f"--seed must be >= 0, got {args.seed}")
        overrides.append(f"seed={args.seed}")
    if args.duration is not None:
        if not args.duration > 0:
            raise UavlocInputError(f"--duration must be positive seconds, got {args.duration}")
        overrides.append(f"duration_s={args.duration}")
    scn = load_scenario(args.scenario, overrides)
    with_set = f" (with --set {', '.join(overrides)})" if overrides else ""
    return scn, str(resolve_scenario_path(args.scenario)) + with_set


def main(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from sim.cli.common import print_run_summary
    from sim.harness.run_folder import fly_to_folder

    scn, source = prepare(args)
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
    t = res.sim_time_s
    if res.status == "interrupted":  # said once, here (the top level would add its own "interrupted" line)
        print(
            f"uavloc run: interrupted at t = {t:.2f} s; partial outputs in {out}" if res.result is not None else "uavloc run: interrupted",
            file=sys.stderr,
        )
    elif res.status == "failed":
        print(
            f"uavloc run: {scn.name} failed at t = {t:.2f} s: {type(res.error).__name__}: {res.error}"
            f"{res.error_at}\n  partial outputs written to {out}; traceback in {res.error_log}",
            file=sys.stderr,
        )
    else:
        if not args.quiet:
            print_run_summary(res.metrics, out)
        if res.status == "flight_failed":
            print(
                f"uavloc run: the flight failed ({res.result.termination}) at t = {t:.2f} s; its figures "
                f"are not a result (exit code {EXIT_FLIGHT_FAILED})",
                file=sys.stderr,
            )
    return res.exit_code
