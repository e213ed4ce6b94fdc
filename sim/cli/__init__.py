"""`uavloc` command line. The only place that prints for users and sets exit codes.

Each subcommand lives in its own module ``sim/cli/<name>.py`` exposing
``add_parser(subparsers)`` (which sets ``func`` on its parser) so that parts
of the testbed add commands without editing one shared file. Exit codes: 0 done,
1 a run failed or uavloc has a bug (the traceback goes to a log file), 2 bad
input (the message names the file, the key and the fix), 130 interrupted.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import sys

# Subcommand modules, in the order `uavloc --help` lists them.
COMMAND_MODULES = (
    "run",
    "study",
    "sweep",
    "view",
    "report",
    "figures",
    "sensitivity",
    "plan",
    "compare",
    "nees",
    "snapshot",
    "flight_check",
    "budget",
)


def version() -> str:
    """uavloc's version: the installed package's metadata, else ``pyproject.toml`` next to ``sim/``."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version("uavloc")
    except PackageNotFoundError:
        pass
    from pathlib import Path

    try:
        import tomllib  # Python 3.11+
    except ImportError:
        return "unknown"
    try:
        with open(Path(__file__).resolve().parents[2] / "pyproject.toml", "rb") as fh:
            return str(tomllib.load(fh)["project"]["version"])
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return "unknown"


class SubcommandParser(argparse.ArgumentParser):
    """A subcommand's parser that rejects arguments it does not know itself, so that the message and the
    usage are the subcommand's (``uavloc run: error: unrecognized arguments: --no-rendr (did you mean
    --no-render?)``) rather than the top-level ``usage: uavloc [-h] COMMAND ...``. (argparse hands a
    subparser's leftovers up to the top-level parser, which reports them with its own usage.)"""

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(self.unrecognized_message(extras))
        return namespace, extras

    def unrecognized_message(self, extras: list[str]) -> str:
        options = [s for a in self._actions for s in a.option_strings]
        hints = []
        for arg in extras:
            if arg.startswith("-"):
                close = difflib.get_close_matches(arg.split("=", 1)[0], options, n=1)
                if close:
                    hints.append((arg, close[0]))
        msg = "unrecognized arguments: " + " ".join(extras)
        if len(hints) == 1 and len(extras) == 1:
            msg += f" (did you mean {hints[0][1]}?)"
        elif hints:
            msg += " (did you mean " + ", ".join(f"{c} for {a}" for a, c in hints) + "?)"
        return msg


class _VersionAction(argparse.Action):
    """``--version``: the version looked up when asked for (importlib.metadata costs ~15 ms to import,
    on every command otherwise)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        parser._print_message(f"uavloc {version()}\n", sys.stdout)
        parser.exit()


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole command line; ``only``: just that subcommand's parser (the others' modules not imported:
    what ``main`` builds when the command is named, ~0.1 s less start-up for ``uavloc run``)."""
    parser = argparse.ArgumentParser(
        prog="uavloc",
        description="Closed-loop flight simulation testbed for vision-based target localization (Redding 2005).",
    )
    parser.add_argument("--version", action=_VersionAction, help="print uavloc's version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=SubcommandParser)
    for name in COMMAND_MODULES if only is None else (only,):
        try:
            mod = importlib.import_module(f"sim.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"sim.cli.{name}":
                continue  # command not built yet
            raise
        mod.add_parser(sub)
    return parser


# One BLAS / OpenMP thread per uavloc process. The numerical work is small matrices (bias_ls's Jacobians
# at most), which gain nothing from a second thread, while two sweep workers with two OpenBLAS threads
# each on the two cores spin against each other: a bias_ls run took 8.4 s instead of 2.2 s, two at once
# (benchmarks/README.md, round 7). Set before numpy is imported, so workers inherit it;
# sim.experiments.sweep.single_threaded_blas covers processes where numpy came first.
_BLAS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def main(argv: list[str] | None = None) -> int:
    import os

    for name in _BLAS_ENV:
        os.environ.setdefault(name, "1")
    argv = sys.argv[1:] if argv is None else list(argv)
    # The named command's parser alone (the first argument, when it is one): the full parser for
    # --help, --version, a misspelt command (its "did you mean") and no command.
    named = {m.replace("_", "-"): m for m in COMMAND_MODULES}  # command -> module (flight-check: flight_check)
    parser = build_parser(named.get(argv[0]) if argv else None)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its message (bad option or value: 2; --help: 0)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from sim.config.errors import UavlocInputError

    try:
        return int(args.func(args) or 0)
    except (UavlocInputError, FileNotFoundError) as exc:  # the user's mistake: exit 2, say how to fix it
        print(f"uavloc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        hint = getattr(args, "resume_hint", None)  # a command that writes a resumable folder says how to go on
        print(f"uavloc {args.command}: interrupted" + (f"; {hint}" if hint else ""), file=sys.stderr)
        return 130
    except Exception as exc:  # a bug in uavloc: one line, and the traceback in a log file
        log = _write_traceback(args.command)
        print(f"uavloc {args.command}: internal error: {type(exc).__name__}: {exc} (traceback in {log}; please report it)", file=sys.stderr)
        return 1


def _write_traceback(command: str) -> str:
    import datetime
    import tempfile
    import traceback
    from pathlib import Path

    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    path = Path(tempfile.gettempdir()) / f"uavloc-{command}-{stamp}.log"
    try:
        path.write_text(traceback.format_exc())
    except OSError:
        return "(could not write a log)"
    return str(path)


if __name__ == "__main__":
    sys.exit(main())
