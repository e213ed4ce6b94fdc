"""`uavloc` command line. The only place that prints for users and sets exit codes.

Each subcommand lives in its own module ``sim/cli_<name>.py`` exposing
``add_parser(subparsers)`` (which sets ``func`` on its parser) so that parts
of the testbed add commands without editing one shared file.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Subcommand modules, in the order `uavloc --help` lists them.
COMMAND_MODULES = ("run", "study", "sweep", "view", "sensitivity", "snapshot", "flight_check", "report")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uavloc",
        description="Closed-loop flight simulation testbed for vision-based target localization (Redding 2005).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(f"sim.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"sim.cli.{name}":
                continue  # command not built yet
            raise
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from pydantic import ValidationError

    from sim.config.errors import UavlocInputError

    try:
        return int(args.func(args) or 0)
    except (UavlocInputError, FileNotFoundError, ValidationError, ValueError) as exc:
        print(f"uavloc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"uavloc {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
