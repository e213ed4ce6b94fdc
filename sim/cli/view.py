"""`uavloc view DIR_OR_RRD`: open a run's recording in the rerun viewer."""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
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


def has_display(environ=None, platform: str | None = None) -> bool:
    """Whether a window can be opened: always on macOS and Windows; elsewhere (Linux, BSD) only with an
    X11 or Wayland display in the environment (what the rerun viewer needs)."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if platform == "darwin" or platform.startswith(("win", "cygwin")):
        return True
    return any(environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))


def check_display(recording: str | Path, environ=None, platform: str | None = None) -> None:
    """Raise :class:`UavlocInputError` (exit 2, one line) if there is no display to open the viewer on,
    instead of letting rerun fail with its own message."""
    if has_display(environ, platform):
        return
    rec = Path(recording)
    raise UavlocInputError(
        f"{rec}: no display to open the rerun viewer on (DISPLAY and WAYLAND_DISPLAY are not set); copy "
        f"{rec.name} to a machine with a display and run `rerun {shlex.quote(rec.name)}` there, or print the "
        f"viewer command with `uavloc view --dry-run {shlex.quote(str(rec))}`"
    )


def spawn_viewer(cmd: Sequence[str]) -> int:
    """Start the viewer (``cmd`` from :func:`viewer_command`, the recording last) once a display is known."""
    check_display(cmd[-1])
    return subprocess.call(cmd)


def run(args: argparse.Namespace, spawn: Callable[[Sequence[str]], int] = spawn_viewer) -> int:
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
