"""Short runs several to a Dask task (sim.experiments.sweep.task_chunks / task_runs / map_unordered)."""

from __future__ import annotations

import os

import pytest

from sim.experiments.sweep import MAX_RUNS_PER_TASK, TASK_FLIGHT_S, map_unordered, task_chunks, task_runs


@pytest.mark.parametrize("n, slots, most", [(40, 2, 4), (41, 2, 8), (7, 3, 4), (1, 2, 4), (0, 2, 4), (100, 1, 5), (13, 4, 1)])
def test_task_chunks_cover_every_run_once_in_order_and_shrink_to_single_runs(n, slots, most):
    chunks = task_chunks(n, slots, most)
    assert [i for c in chunks for i in c] == list(range(n))  # each run once, in order
    sizes = [len(c) for c in chunks]
    assert all(1 <= k <= most for k in sizes)
    assert sizes == sorted(sizes, reverse=True)  # the work left shrinks, so do the tasks
    left = n
    for k in sizes:  # guided: no task takes more than the work left over 2 slots (rounded up)
        assert k <= max(1, -(-left // (2 * slots)))
        left -= k
    if n >= 2 * slots:
        assert sizes[-slots:] == [1] * slots  # the last tasks are single runs: the workers end together


def test_task_chunks_of_forty_runs_on_two_workers():
    # k = min(4, ceil(left / 4)): 4 while 13 or more are left; 12 and 9 left: 3; 6: 2; then 1
    assert [len(c) for c in task_chunks(40, 2, 4)] == [4] * 7 + [3, 3, 2, 1, 1, 1, 1]


def test_task_runs_by_duration():
    assert task_runs(30.0, render=False) == int(TASK_FLIGHT_S // 30.0) == 4
    assert task_runs(240.0, render=False) == 1
    assert task_runs(TASK_FLIGHT_S / 2, render=False) == 2
    assert task_runs(1.0, render=False) == MAX_RUNS_PER_TASK
    assert task_runs(30.0, render=True) == 1  # a rendered run takes seconds
    assert task_runs(0.0, render=False) == 1


def _square_on_its_task(x: int):
    """x^2 and the key of the Dask task that ran it; 3 raises; 5 kills its worker."""
    from distributed import get_worker

    if x == 3:
        raise ValueError("three")
    if x == 5:
        os._exit(3)
    return x * x, get_worker().get_current_task()


def test_runs_share_tasks_and_one_that_kills_its_worker_takes_no_other_with_it():  # starts a local Dask cluster
    # Dask runs a task again on another worker when its worker dies, up to allowed-failures (3) times,
    # then fails it (KilledWorker); a local cluster's workers hold only the task they run
    n, most = 12, 4
    got = dict(map_unordered(_square_on_its_task, [(x,) for x in range(n)], workers=2, runs_per_task=most))
    assert sorted(got) == list(range(n))
    assert isinstance(got[3], ValueError) and str(got[3]) == "three"  # its chunk's other runs are unaffected
    assert isinstance(got[5], Exception)  # the run that killed its worker, run again alone: failed alone
    ok = {x: r for x, r in got.items() if x not in (3, 5)}
    assert all(r[0] == x * x for x, r in ok.items())
    keys = {}
    for x, (_, key) in ok.items():
        keys.setdefault(key, []).append(x)
    chunks = task_chunks(n, 2, most)
    five = next(c for c in chunks if 5 in c)
    expect = [[x for x in c if x != 3] for c in chunks if c is not five]
    expect = [c for c in expect if c]
    expect += [[x] for x in five if x not in (3, 5)]  # 5's task failed whole: its runs again one a task
    assert sorted(sorted(v) for v in keys.values()) == sorted(expect)


def test_a_sweep_on_two_workers_with_runs_grouped_into_tasks_gives_the_in_process_rows(tmp_path):  # a local Dask cluster
    import pandas as pd

    from sim.experiments.sweep import parse_grid, run_sweep

    fixed = ("duration_s=10",)  # 10 s runs: up to 8 to a task
    assert task_runs(10.0, render=False) == MAX_RUNS_PER_TASK
    grid = parse_grid(["wind.steady.speed_mps=0,2,4"])
    one = run_sweep("ideal", grid, [1, 2, 3, 4], tmp_path / "one", fixed=fixed, workers=1)
    two = run_sweep("ideal", grid, [1, 2, 3, 4], tmp_path / "two", fixed=fixed, workers=2)
    assert len(one) == 12 and not one["termination"].astype(str).str.startswith("error").any()
    timing = [c for c in one.columns if "wall" in c or "real_time" in c]  # (the machine's, not the run's)
    assert timing
    # the same runs, bit for bit, however they were grouped into tasks
    pd.testing.assert_frame_equal(one.drop(columns=timing), two.drop(columns=timing), check_exact=True)
