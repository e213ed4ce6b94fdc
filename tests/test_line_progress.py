"""Progress of long commands in a log (not a terminal): plain lines, throttled, with the count."""

import io

from rich.console import Console

from sim.cli.common import LineProgress, run_progress


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_lines_are_throttled_and_count_runs_with_the_remaining_time():
    out, clock = io.StringIO(), Clock()
    con = Console(file=out, width=200)
    with LineProgress("sweep", con, every_s=30.0, clock=clock) as bar:
        task = bar.add_task("runs", total=None)
        bar.update(task, total=10)
        for _ in range(4):  # 4 runs in 20 s: no line yet
            clock.t += 5.0
            bar.advance(task)
        assert out.getvalue() == ""
        clock.t += 10.0  # 30 s, 5 runs done: 6 s per run, 5 runs left
        bar.advance(task)
        assert out.getvalue().splitlines() == ["sweep: 5/10 runs, 30 s, about 30 s left"]
        clock.t += 1.0
        bar.advance(task)  # throttled
    lines = out.getvalue().splitlines()
    assert lines[-1] == "sweep: 6/10 runs, 31 s, about 21 s left" and len(lines) == 2  # the closing line


def test_a_terminal_gets_the_bar_and_a_log_gets_lines():
    assert isinstance(run_progress("x", Console(file=io.StringIO())), LineProgress)
    assert not isinstance(run_progress("x", Console(file=io.StringIO(), force_terminal=True)), LineProgress)
    assert not isinstance(run_progress("x", Console(file=io.StringIO()), disable=True), LineProgress)
