"""What several commands share: checks of the run-count options and a progress bar over runs."""

from __future__ import annotations

import math

from sim.config.errors import UavlocInputError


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


def run_progress(label: str, console, disable: bool = False):
    """A rich progress bar counting finished runs (``bar.add_task(label, total=n)``, ``bar.advance``)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn(f"[bold]{label}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                    console=console, transient=True, disable=disable)
