"""What several commands share: checks of the run-count options, a progress bar over runs, and the
resume options of the commands that fly many runs into a folder."""

from __future__ import annotations

import math

from sim.config.errors import UavlocInputError


def out_path(text: str):
    """argparse type of every ``--out``: a path, never the empty string (which would mean the working
    folder, so that a run's files land among the user's)."""
    import argparse
    from pathlib import Path

    if not str(text).strip():
        raise argparse.ArgumentTypeError("an empty path means the working folder; give a folder name, e.g. runs/x")
    return Path(text)


def add_set_option(p, help_text: str = "override a scenario key, e.g. --set wind.steady.speed_mps=4 (repeatable)") -> None:
    """The ``--set KEY.PATH=VALUE`` option (repeatable; ``args.overrides``) of every command that flies a scenario."""
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE", help=help_text)


def scenario_with_options(args) -> tuple:
    """(the scenario ``args.scenario`` with ``--seed``, ``--duration`` and ``--set`` applied, where it came
    from for messages)."""
    from sim.config.errors import UavlocInputError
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


def check_run_options(args, *, min_seeds: int = 1, max_seeds: int = 100_000) -> None:
    """``--workers`` >= 1, ``--duration`` > 0 (if given), ``--seeds`` in range (if the command has them)."""
    workers = getattr(args, "workers", None)
    if workers is not None and workers < 1:
        raise UavlocInputError(f"--workers must be >= 1, got {workers}")
    duration = getattr(args, "duration", None)
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise UavlocInputError(f"--duration must be a positive number of seconds, got {duration}")
    seeds = getattr(args, "seeds", None)
    if isinstance(seeds, int) and not min_seeds <= seeds <= max_seeds:
        raise UavlocInputError(f"--seeds must be in {min_seeds}..{max_seeds}, got {seeds}")


def resume_rule(command: str, cli_name: str | None = None) -> str:
    """The resume rule of ``uavloc sweep``, ``compare``, ``budget`` and ``study`` (sim/harness/resume.py),
    for their --help: one behaviour for all four."""
    return (
        f"Without --out the outputs go to a new folder runs/{cli_name or command}-<name>-<date>-<time>, a new one at "
        f"each run. Rerunning the same command into the same --out resumes it (so give a stopped {command}'s folder "
        f"as --out to go on with it): the runs finished (runs.jsonl, one line per run, "
        f"fsync'd as it ends) are kept and only the others flown, and the outputs are the same as an uninterrupted "
        f"{command}'s; a different {command} there is refused, naming each setting that differs (old -> new) and the "
        "option that sets it. --resume insists on resuming, --force starts afresh."
    )


def default_out(args, command: str, name: str | None = None):
    """``args.out``, or the command's new default folder (:func:`sim.output.outdir.command_out_dir`);
    --resume or --force without --out is an input error (a default folder is new at each run: there is
    nothing in it to go on with or to replace). For a default folder, sets ``args.resume_hint``, which
    the top level prints when the command is stopped (a rerun of the same command would start afresh
    elsewhere; with --out given, it resumes)."""
    from sim.output.outdir import command_out_dir, resume_hint

    if args.out is None:
        for opt in ("resume", "force"):
            if getattr(args, opt, False):
                raise UavlocInputError(
                    f"--{opt} needs --out: without it uavloc {command} writes into a new folder each time, so there is "
                    f"nothing to {'go on with' if opt == 'resume' else 'replace'}; give the folder of the {command} as --out"
                )
    if args.out is not None:
        return args.out
    out = command_out_dir(command, name)
    args.resume_hint = resume_hint(command, out)
    return out


def add_resume_options(p, command: str, files: str, resume_extra: str = "") -> None:
    """``--resume`` and ``--force`` of a command with a resumable folder (:func:`resume_rule`)."""
    p.add_argument(
        "--resume",
        action="store_true",
        help=f"go on with the stopped {command} in --out, refused if --out holds none (rerunning the same command "
        f"resumes it even without --resume){resume_extra}",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help=f"start afresh: delete the {command}'s own files in --out ({files}) before the first run, nothing else; "
        "a folder of another command is refused even so",
    )


class LineProgress:
    """Progress as plain lines for a console that is not a terminal (a log file, CI, nohup): the same
    ``add_task`` / ``update`` / ``advance`` calls as rich's bar; one line at most every ``every_s``
    seconds of wall time (and at the end): ``label: k/n runs, elapsed, remaining``."""

    def __init__(self, label: str, console, every_s: float = 30.0, clock=None):
        import time

        self.label, self.console, self.every_s = label, console, every_s
        self._clock = clock or time.monotonic
        self.total: int | None = None
        self.done = 0
        self._t0 = self._last = self._clock()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        if self.done:
            self._print()

    def add_task(self, _description: str, total=None) -> int:
        self.total = total
        return 0

    def update(self, _task: int, total=None) -> None:
        if total is not None:
            self.total = total

    def advance(self, _task: int, n: int = 1) -> None:
        self.done += n
        if self._clock() - self._last >= self.every_s:
            self._print()

    def _print(self) -> None:
        now = self._last = self._clock()
        elapsed = now - self._t0
        line = f"{self.label}: {self.done}" + (f"/{self.total}" if self.total else "") + f" runs, {elapsed:.0f} s"
        if self.total and 0 < self.done < self.total:
            line += f", about {elapsed * (self.total - self.done) / self.done:.0f} s left"
        self.console.print(line, highlight=False)


def run_progress(label: str, console, disable: bool = False):
    """A rich progress bar counting finished runs (``bar.add_task(label, total=n)``, ``bar.advance``);
    plain lines every 30 s when ``console`` is not a terminal (:class:`LineProgress`)."""
    if not disable and not console.is_terminal:
        return LineProgress(label, console)
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn(f"[bold]{label}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=True,
        disable=disable,
    )


def table_console(**kwargs):
    """A rich Console for result tables: a log or a pipe gets 200 columns (rich's 80 would truncate the
    headers and wrap every row); a terminal or an explicit ``COLUMNS`` keeps its own width."""
    import os

    from rich.console import Console

    con = Console(**kwargs)
    if not con.is_terminal and "COLUMNS" not in os.environ and "width" not in kwargs:
        con = Console(width=200, **kwargs)
    return con


def run_summary_table(metrics: dict, out):
    """``uavloc run``'s summary: the raw samples' rms / median / p95 error and each estimator's final
    error and its error 10 s and 50 s after the first sample (m)."""
    from rich.table import Table

    t = Table(title=f"{metrics['scenario']} (seed {metrics['seed']}): {out}")
    t.add_column("estimate")
    t.add_column("final error (m)", justify="right")
    t.add_column("after 10 s", justify="right")
    t.add_column("after 50 s", justify="right")
    fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731 (a local shorthand)
    raw = metrics["raw"]
    t.add_row(
        "raw samples (rms / median / p95)", f"{fmt(raw['rms_error_m'])} / {fmt(raw['median_error_m'])} / {fmt(raw['p95_error_m'])}", "", ""
    )
    for name, f in metrics["estimators"].items():
        t.add_row(name, fmt(f["final_error_m"]), fmt(f["error_m_after"]["10"]), fmt(f["error_m_after"]["50"]))
    return t


def print_run_summary(metrics: dict, out) -> None:
    """The summary table of a finished run, its counts and, when it has a recording, how to view it."""
    con = table_console()
    con.print(FittedTable(run_summary_table(metrics, out)))
    sc = metrics.get("scoring")
    if sc:  # scoring.truth gps_survey: the table is against the survey; the true position's figures beside it
        off = sc.get("gps_survey_minus_true_ne_m") or [float("nan")] * 2
        true = ", ".join(f"{n} {'-' if e is None else f'{e:.2f}'}" for n, e in sc["final_error_m"]["true"].items())
        con.print(
            f"errors against the target's GPS survey (scoring.truth gps_survey; the survey minus the true position "
            f"{off[0]:+.2f} m north, {off[1]:+.2f} m east); final errors against the true position: {true}"
        )
    r = metrics["orbit"]["radius_rms_error_m"]
    why = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in metrics["samples_not_used"].items())
    con.print(
        f"frames {metrics['frames']}, detections {metrics['detections']}, samples used "
        f"{metrics['samples_used']}{f' (not used: {why})' if why else ''}, orbit radius rms error "
        f"{'- (no orbit flown past mission.orbit.settle_s)' if r is None else f'{r:.2f} m'}, "
        f"real-time factor {metrics['real_time_factor']:.1f}x, termination: {metrics['termination']}"
    )
    from pathlib import Path

    if not (Path(out) / "estimates.png").exists() and not metrics["detections"]:
        con.print(
            f"no plots: no frame had the target detected ({metrics['frames']} frames, 0 detections), so there "
            "is no estimate to draw; the recording shows what the camera saw"
        )
    elif not (Path(out) / "estimates.png").exists() and not metrics["samples_used"] and metrics["detections"]:
        con.print(f"no plots: none of the {metrics['detections']} detections was localised (see samples.csv's ray_status)")
    if (Path(out) / "recording.rrd").exists():
        con.print(f"open the recording with: {uavloc_command()} view {out}")


def uavloc_command() -> str:
    """How to type ``uavloc`` here: the bare name when it is on PATH, else the path it was started by
    (e.g. ``.venv/bin/uavloc`` without an activated virtual environment)."""
    import os
    import shutil
    import sys

    argv0 = sys.argv[0] if sys.argv and sys.argv[0] else ""
    if shutil.which("uavloc") or os.path.basename(argv0) != "uavloc":
        return "uavloc"
    return os.path.relpath(argv0) if not os.path.isabs(argv0) or argv0.startswith(os.getcwd()) else argv0


# ---------------------------------------------------------------------- tables that keep their words


def _cell_width(value) -> int:
    """Widest line of a table cell or header (plain text or rich markup), in terminal cells."""
    from rich.text import Text

    text = value if isinstance(value, Text) else Text.from_markup(str(value)) if isinstance(value, str) else None
    if text is None:
        return 0
    return max((Text(line).cell_len for line in text.plain.split("\n")), default=0)


def _longest_word(value) -> int:
    from rich.text import Text

    plain = value.plain if isinstance(value, Text) else Text.from_markup(str(value)).plain
    return max((len(w) for w in plain.split()), default=0)


class FittedTable:
    """A rich Table that never breaks a header mid-word: on a console too narrow for every header's
    longest word beside its widest cell, the widest headers are replaced by letters (A, B, ...) and a
    legend under the table spells them out (``A: wind_estimate (true_average)``), as few as needed.
    Headers still wrap between words."""

    def __init__(self, table):
        self.table = table

    @staticmethod
    def _cells_word(col) -> int:
        """The longest word among a column's cells: how narrow rich can wrap it without breaking one."""
        return max((_longest_word(c) for c in col._cells if isinstance(c, str)), default=0)

    @classmethod
    def width_needed(cls, table, headers: list) -> int:
        """The narrowest the table can be with no word broken, in a header or a cell (rich's box: one
        border per column and one more, padding 1 on each side)."""
        inner = [max(_longest_word(h), cls._cells_word(col)) for h, col in zip(headers, table.columns)]
        return sum(w + 3 for w in inner) + 1

    def layout(self, width: int) -> tuple[list, list[tuple[str, str]]]:
        """(headers, legend) for a console ``width`` columns wide."""
        from rich.text import Text

        heads = [c.header for c in self.table.columns]
        legend: list[tuple[str, str]] = []
        order = sorted(range(len(heads)), key=lambda i: -_longest_word(heads[i]))
        for i in order:
            if self.width_needed(self.table, heads) <= width:
                break
            if _longest_word(heads[i]) <= max(2, self._cells_word(self.table.columns[i])):
                continue  # its cells are as wide: a letter would not make the table narrower
            code = chr(ord("A") + len(legend)) if len(legend) < 26 else f"H{len(legend) + 1}"
            plain = heads[i].plain if isinstance(heads[i], Text) else Text.from_markup(str(heads[i])).plain
            legend.append((code, " ".join(plain.split())))
            heads[i] = code
        return heads, legend

    def __rich_console__(self, console, options):
        import copy
        import dataclasses

        heads, legend = self.layout(options.max_width)
        cols = self.table.columns
        lo = [max(_longest_word(h), self._cells_word(c)) for h, c in zip(heads, cols)]  # no word broken
        hi = [max(w, _cell_width(h), max((_cell_width(x) for x in c._cells), default=0)) for w, h, c in zip(lo, heads, cols)]
        room = options.max_width - (3 * len(cols) + 1)
        t = copy.copy(self.table)
        if sum(hi) <= room:  # it fits as it is
            t.columns = [dataclasses.replace(c, header=h) for c, h in zip(cols, heads)]
        else:  # rich would shrink the widest columns below their longest word: the widths are given here
            spare, want = max(0, room - sum(lo)), [b - a for a, b in zip(lo, hi)]
            total = sum(want) or 1
            widths = [a + (spare * w) // total for a, w in zip(lo, want)]
            t.columns = [dataclasses.replace(c, header=h, width=w) for c, h, w in zip(cols, heads, widths)]
        yield t
        if legend:
            yield "headers: " + "; ".join(f"{code}: {text}" for code, text in legend)


def markdown_tables(md: str, **table_kw):
    """The lines of a Markdown text as rich renderables: each pipe table (``| a | b |`` with its ``|---|``
    line) becomes a :class:`FittedTable` (numbers right-aligned), ``### title`` its title, other lines
    text, as printed."""
    from rich.table import Table

    out, title, lines = [], None, md.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("### "):
            title = line[4:].strip()
        elif line.startswith("|") and i + 1 < len(lines) and set(lines[i + 1].replace("|", "").strip()) <= {"-", ":"}:
            head = [c.strip() for c in line.strip().strip("|").split("|")]
            t = Table(title=title, **table_kw)
            title = None
            i += 2
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                rows.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            for k, h in enumerate(head):
                t.add_column(h, justify="left" if k == 0 else "right")
            for r in rows:
                t.add_row(*(r + [""] * (len(head) - len(r)))[: len(head)])
            out.append(FittedTable(t))
            continue
        elif line.strip():
            out.append(line)
        i += 1
    return out
