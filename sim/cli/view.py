"""`uavloc view DIR_OR_RRD`: open a run's recording in the rerun viewer."""

from __future__ import annotations

import argparse
import shlex
import subprocess
from collections.abc import Callable, Sequence
from pathlib import Path

from sim.config.errors import UavlocInputError
from sim.output.viewer import rerun_executable  # noqa: F401 (part of this command's API)

RECORDING_NAME = "recording.rrd"


def resolve_recording(target: str | Path) -> Path:
    """The .rrd file named by ``target``: the file itself, or DIR/recording.rrd (or DIR's only .rrd)."""
    p = Path(target)
    if p.is_dir():
        default = p / RECORDING_NAME
        if default.is_file():
            return default
        found = sorted(p.glob("*.rrd"))
        if len(found) == 1:
            return found[0]
        if not found:
            raise UavlocInputError(
                f"{p}: no {RECORDING_NAME} (nor any .rrd) in this directory; pass a run directory written by `uavloc run`"
            )
        names = ", ".join(f.name for f in found)
        raise UavlocInputError(f"{p}: several recordings ({names}); pass one of them explicitly")
    if p.is_file():
        if p.suffix != ".rrd":
            raise UavlocInputError(f"{p}: not a .rrd recording; pass a run directory or its {RECORDING_NAME}")
        return p
    raise UavlocInputError(f"{p}: no such file or directory; pass a run directory or a .rrd file")


def viewer_command(target: str | Path) -> list[str]:
    """argv that opens ``target`` (run directory or .rrd) in the viewer."""
    return [str(rerun_executable()), str(resolve_recording(target))]


def run(args: argparse.Namespace, spawn: Callable[[Sequence[str]], int] = subprocess.call) -> int:
    cmd = viewer_command(args.path)
    if args.dry_run:
        print(shlex.join(cmd))
        return 0
    return int(spawn(cmd) or 0)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("view", help="open a run's recording in the rerun viewer")
    p.add_argument("path", help=f"run directory (containing {RECORDING_NAME}) or a .rrd file")
    p.add_argument("--dry-run", action="store_true", help="print the viewer command instead of running it")
    p.set_defaults(func=run)
