"""`uavloc figures [--out docs/img]`: the README's viewer screenshot, from the native rerun viewer, headless."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sim.cli.common import out_path

from sim.config.errors import UavlocInputError


def _size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if not sep or not w.isdigit() or not h.isdigit() or not (100 <= int(w) <= 8000 and 100 <= int(h) <= 8000):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 1600x900, got {text!r}")
    return int(w), int(h)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "figures",
        help="make the README's viewer screenshot (headless rerun viewer, needs a Vulkan driver)",
        description="Fly a short demo run (uavloc run thesis_orbit --duration 60, into --run-dir) and "
        "screenshot its recording in the native rerun viewer, headless (Vulkan: Debian's mesa-vulkan-drivers), "
        "into OUT/rerun_viewer.png (OUT: the run's folder unless --out is given). The run's folder is a run "
        "folder: uavloc report takes it, and embeds the screenshot.",
    )
    p.add_argument(
        "--out",
        type=out_path,
        default=None,
        help="folder for the PNGs (default: the run's folder, --run-dir; or the recording's folder with "
        "--recording); make docs-figures writes the README's copy into docs/img",
    )
    p.add_argument(
        "--run-dir",
        type=out_path,
        default=None,
        help="where the demo run goes (default: a new folder runs/figures-<scenario>-<date>-<time>; make figures: runs/figures)",
    )
    p.add_argument("--scenario", default="thesis_orbit", help="the demo run's scenario (default thesis_orbit)")
    p.add_argument("--duration", type=float, default=60.0, metavar="S", help="demo flight length (default 60)")
    p.add_argument("--recording", type=Path, default=None, help="screenshot this .rrd instead of flying")
    p.add_argument("--size", type=_size, default=(1600, 900), metavar="WxH", help="viewer size (default 1600x900)")
    p.add_argument("--check", action="store_true", help="only check that the headless viewer can run here")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from sim.output.figures import (
        FiguresUnavailable,
        check_headless_viewer,
        make_figures,
    )

    if not (args.duration > 0 and args.duration <= 36000):
        raise UavlocInputError(f"--duration must be in (0, 36000] s, got {args.duration}")
    from sim.output.outdir import check_out_dir

    if args.run_dir is None:
        from sim.output.outdir import command_out_dir

        args.run_dir = command_out_dir("figures", Path(args.scenario).stem)
    if args.out is None:  # next to what it shows: never the source tree unless asked (make docs-figures)
        args.out = args.recording.parent if args.recording is not None else args.run_dir
    if not args.check:
        check_out_dir(args.out)
        if args.recording is None:
            check_out_dir(args.run_dir, "--run-dir")
    try:
        if args.check:
            print(f"headless rerun viewer: ok ({check_headless_viewer()})")
            return 0
        written = make_figures(
            args.out, run_dir=args.run_dir, scenario=args.scenario, duration_s=args.duration, recording=args.recording, size=args.size
        )
    except FiguresUnavailable as exc:
        print(f"uavloc figures: cannot take the viewer screenshot here: {exc}", file=sys.stderr)
        return 1
    for p in written:
        print(f"wrote {p} ({p.stat().st_size} bytes)")
    return 0
