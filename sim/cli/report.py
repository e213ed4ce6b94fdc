"""`uavloc report DIR`: one self-contained HTML page (DIR/report.html) for a run, sweep or study folder."""

from __future__ import annotations

import argparse
from pathlib import Path

from sim.cli.common import out_path


def add_parser(sub) -> None:
    p = sub.add_parser(
        "report",
        help="write DIR/report.html for a run, sweep or study folder (tables and embedded figures)",
        description="Write one self-contained HTML report for DIR: a run folder (metrics.json + samples.csv), a "
        "sweep folder (results.csv) or a study folder (study.json), told by the files that define each. A uavloc "
        "compare folder (comparison.md) or budget folder (budget.md, budget.png) is refused (exit 2): those "
        "commands write their own tables (and budget its bar chart).",
    )
    p.add_argument("dir", type=Path, help="run, sweep or study folder")
    p.add_argument(
        "--scenario",
        default=None,
        help="the scenario a sweep/study flew (file or name), for the sensitivity predictions, when the folder does not record it",
    )
    p.add_argument("--out", type=out_path, default=None, help="output file (default DIR/report.html)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from sim.output.report import folder_kind, write_report

    if args.out is not None:
        from sim.output.outdir import check_out_file

        check_out_file(args.out)
    kind = folder_kind(args.dir)
    path = write_report(args.dir, scenario=args.scenario, out=args.out)
    if not args.quiet:
        print(f"{kind} report: {path}")
    return 0
