"""`uavloc report DIR`: one self-contained HTML page (DIR/report.html) for the folder of any uavloc command."""

from __future__ import annotations

import argparse
from pathlib import Path

from sim.cli.common import out_path


def add_parser(sub) -> None:
    p = sub.add_parser(
        "report",
        help="write DIR/report.html for the folder of a run, sweep, study, compare, budget or snapshot",
        description="Write one self-contained HTML report for DIR, told by the files that define each kind: a run "
        "folder (metrics.json + samples.csv; with the viewer's picture of its recording when the headless viewer "
        "runs here), a sweep folder (results.csv: heat maps with the seed spread, the measured error beside the "
        "chapter-4 prediction, the failed runs; an interrupted sweep is said to be incomplete), a study folder "
        "(study.json), a compare folder (comparison.csv), a budget folder (budget.csv) or a snapshot folder "
        "(camera.png + top.png).",
    )
    p.add_argument("dir", type=Path, help="the folder a uavloc command wrote (its --out, or its default under runs/)")
    p.add_argument(
        "--scenario",
        default=None,
        help="the scenario a sweep/study flew (file or name), for the sensitivity predictions, when the folder does not record it",
    )
    p.add_argument("--out", type=out_path, default=None, help="output file (default DIR/report.html)")
    p.add_argument(
        "--no-screenshot",
        dest="screenshot",
        action="store_false",
        help="a run report without the viewer's picture of the recording (taken headless otherwise, a few seconds)",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from sim.output.report import folder_kind, write_report

    if args.out is not None:
        from sim.output.outdir import check_out_file

        check_out_file(args.out)
    kind = folder_kind(args.dir)
    path = write_report(args.dir, scenario=args.scenario, out=args.out, screenshot=args.screenshot)
    if not args.quiet:
        print(f"{kind} report: {path}")
    return 0
