"""Sweeps: grid parsing, in-process and Dask execution give the same rows, outputs written."""

from pathlib import Path

import pandas as pd
import pytest

from sim.cli import main as cli_main
from sim.config.errors import UavlocInputError
from sim.experiments.sweep import parse_grid, run_sweep, sweep_points


def test_grid_parsing_and_points():
    grid = parse_grid(["wind.steady.speed_mps=0,2.24,5", "telemetry.latency_s=0,0.2"])
    assert grid == [("wind.steady.speed_mps", ["0", "2.24", "5"]), ("telemetry.latency_s", ["0", "0.2"])]
    pts = sweep_points(grid, seeds=[0, 1])
    assert len(pts) == 3 * 2 * 2 and len({p.overrides for p in pts}) == 12
    with pytest.raises(UavlocInputError, match="key.path=v1,v2"):
        parse_grid(["wind.steady.speed_mps"])


@pytest.mark.slow
def test_sweep_in_process_and_on_dask_agree(tmp_path):  # starts a local Dask cluster
    grid = parse_grid(["wind.steady.speed_mps=0,4"])
    kw = dict(fixed=("duration_s=20",))
    local = run_sweep("thesis_orbit", grid, [3], tmp_path / "local", **kw)
    dask = run_sweep("thesis_orbit", grid, [3], tmp_path / "dask", workers=2, **kw)
    cols = ["wind.steady.speed_mps", "seed", "raw_median_error_m", "true_average_final_error_m"]
    pd.testing.assert_frame_equal(local[cols], dask[cols])
    assert local["raw_median_error_m"].notna().all()
    for f in ("results.csv", "results.parquet", "summary.csv", "errors.png"):
        assert (tmp_path / "local" / f).stat().st_size > 0


def test_bad_grid_key_fails_before_running(tmp_path):
    with pytest.raises(UavlocInputError, match="wind.steady.sped"):
        run_sweep("thesis_orbit", parse_grid(["wind.steady.sped=1,2"]), [0], tmp_path)
    assert cli_main(["sweep", "thesis_orbit", "--grid", "wind.steady.sped=1,2", "--out", str(tmp_path)]) == 2


def test_study_and_sweep_commands_end_to_end(tmp_path, capsys):
    import json

    assert cli_main(["study", "--seeds", "2", "--duration", "20", "--json", "--out", str(tmp_path / "st")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["estimators"]) == {"true_average", "moving_average", "rls", "kalman"}
    assert out["mc_r95_m"] > 0 and out["raw_p95_m"]["without"] > 0
    assert (tmp_path / "st" / "runs.csv").read_text().count("\n") == 1 + 2 * 2
    assert (
        cli_main(
            ["sweep", "ideal", "--grid", "wind.steady.speed_mps=0,3", "--seeds", "1", "--duration", "15", "--out", str(tmp_path / "sw")]
        )
        == 0
    )
    table = capsys.readouterr().out
    assert "2 runs" in table and "failed runs: 0" in table
    assert cli_main(["study", "--seeds", "1"]) == 2


# --- reliability: manifest, resume, refusal, validation, failures ----------------------------------------

import json  # noqa: E402 (the second block of tests, with its own imports)
import math  # noqa: E402 (the second block of tests, with its own imports)

import sim.experiments.sweep as sweep_mod  # noqa: E402 (the second block of tests, with its own imports)
from sim.experiments.sweep import SweepFailedError, run_point, scenario_document  # noqa: E402 (the second block of tests, with its own imports)

FAST = ("duration_s=6",)


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_manifest_holds_document_grid_seeds_and_duration(tmp_path):
    grid = parse_grid(["wind.steady.speed_mps=0,3"])
    df = run_sweep("ideal", grid, [1], tmp_path, fixed=FAST)
    man = json.loads((tmp_path / "sweep.json").read_text())
    doc, _ = scenario_document("ideal")
    assert man["scenario"] == doc and man["scenario"]["name"] == "ideal" and "base" not in man["scenario"]
    assert man["grid"] == [["wind.steady.speed_mps", ["0", "3"]]] and man["seeds"] == [1]
    assert man["duration_s"] == 6.0 and man["fixed"] == ["duration_s=6"] and man["version"]["manifest_format"] == 1
    lines = (tmp_path / "runs.jsonl").read_text().splitlines()
    assert sorted(json.loads(ln)["index"] for ln in lines) == [0, 1]
    assert all(json.loads(ln)["status"] == "ok" for ln in lines)
    assert list(df["index"]) == [0, 1] and df["raw_median_error_m"].notna().all()


def test_resume_keeps_finished_runs_and_redoes_failed_and_missing(tmp_path, monkeypatch):
    grid = parse_grid(["wind.steady.speed_mps=0,2,4"])
    real = sweep_mod.run_point
    calls = []

    def flaky(doc, point, render):
        calls.append(point.index)
        if point.index == 1:
            return {**sweep_mod._base_row(point), "termination": "error: RuntimeError: injected"}
        if point.index == 2:
            raise KeyboardInterrupt  # Ctrl-C during the third run
        return real(doc, point, render)

    monkeypatch.setattr(sweep_mod, "run_point", flaky)
    with pytest.raises(KeyboardInterrupt):
        run_sweep("ideal", grid, [0], tmp_path, fixed=FAST)
    first_lines = (tmp_path / "runs.jsonl").read_bytes().splitlines(keepends=True)
    assert [json.loads(x)["status"] for x in first_lines] == ["ok", "failed"]
    csv = pd.read_csv(tmp_path / "results.csv")  # written before the interruption
    assert list(csv["index"]) == [0, 1] and csv["termination"].iloc[1].startswith("error")

    monkeypatch.setattr(sweep_mod, "run_point", lambda d, p, r: (calls.append(p.index), real(d, p, r))[1])
    calls.clear()
    df = run_sweep("ideal", grid, [0], tmp_path, fixed=FAST)
    assert sorted(calls) == [1, 2]  # the finished run is skipped; the failed and the interrupted are redone
    lines = (tmp_path / "runs.jsonl").read_bytes().splitlines(keepends=True)
    assert lines[0] == first_lines[0]  # byte for byte
    assert len(lines) == 3 and all(json.loads(x)["status"] == "ok" for x in lines)
    assert list(df["index"]) == [0, 1, 2] and not df["termination"].str.startswith("error").any()


def test_rerun_into_a_complete_folder_changes_nothing(tmp_path, monkeypatch):
    grid = parse_grid(["wind.steady.speed_mps=0,3"])
    df1 = run_sweep("ideal", grid, [0], tmp_path, fixed=FAST)
    before = _snapshot(tmp_path)
    assert {"sweep.json", "runs.jsonl", "results.csv", "results.parquet", "summary.csv", "errors.png"} <= set(before)
    monkeypatch.setattr(sweep_mod, "run_point", lambda *a: pytest.fail("a finished run was run again"))
    seen = []
    df2 = run_sweep("ideal", grid, [0], tmp_path, fixed=FAST, on_row=seen.append)
    assert _snapshot(tmp_path) == before and len(seen) == 2
    pd.testing.assert_frame_equal(df1, df2, check_dtype=False)


def test_torn_last_line_is_dropped_and_redone(tmp_path):
    grid = parse_grid(["wind.steady.speed_mps=0,3"])
    run_sweep("ideal", grid, [0], tmp_path, fixed=FAST)
    path = tmp_path / "runs.jsonl"
    lines = path.read_bytes().splitlines(keepends=True)
    path.write_bytes(lines[0] + lines[1][:20])  # power cut in the middle of the second line
    df = run_sweep("ideal", grid, [0], tmp_path, fixed=FAST)
    new = path.read_bytes().splitlines(keepends=True)
    assert new[0] == lines[0] and len(new) == 2 and json.loads(new[1])["status"] == "ok"
    assert len(df) == 2


def test_a_different_sweep_into_the_same_folder_is_refused(tmp_path):
    grid = parse_grid(["wind.steady.speed_mps=0,3"])
    run_sweep("ideal", grid, [0], tmp_path, fixed=FAST)
    before = _snapshot(tmp_path)
    with pytest.raises(UavlocInputError, match=r"different sweep .*differs in: seeds \(--seeds\): \[0\] -> \[0, 1\]"):
        run_sweep("ideal", grid, [0, 1], tmp_path, fixed=FAST)
    with pytest.raises(UavlocInputError, match=r"differs in: .*grid"):
        run_sweep("ideal", parse_grid(["wind.steady.speed_mps=0,4"]), [0], tmp_path, fixed=FAST)
    with pytest.raises(UavlocInputError, match=r"differs in: .*scenario"):
        run_sweep("thesis_orbit", grid, [0], tmp_path, fixed=FAST)
    assert _snapshot(tmp_path) == before


def test_every_grid_value_is_validated_before_the_first_run(tmp_path, monkeypatch):
    monkeypatch.setattr(sweep_mod, "run_point", lambda *a: pytest.fail("ran before validating"))
    # the LAST value of the second key is out of range (speed <= 30): found before anything runs
    grid = parse_grid(["telemetry.latency_s=0,0.1", "wind.steady.speed_mps=0,3,99"])
    with pytest.raises(UavlocInputError, match=r"(?s)wind.steady.speed_mps=99.*key 'wind.steady.speed_mps'.*less than or equal to 30"):
        run_sweep("ideal", grid, [0], tmp_path / "a", fixed=FAST)
    assert not (tmp_path / "a").exists()
    with pytest.raises(UavlocInputError, match=r"--grid wind.steady.speed_mps=\[1: the value '\[1' is not valid YAML"):
        run_sweep("ideal", [("wind.steady.speed_mps", ["[1"])], [0], tmp_path / "b", fixed=FAST)
    with pytest.raises(UavlocInputError, match=r"--set 'seed=\{': the value"):
        run_sweep("ideal", [], [0], tmp_path / "b", fixed=("seed={",))
    assert not (tmp_path / "b").exists()


def test_grid_key_given_twice_is_an_error():
    with pytest.raises(UavlocInputError, match="wind.steady.speed_mps: the key is given twice"):
        parse_grid(["wind.steady.speed_mps=0,1", "wind.steady.speed_mps=3"])
    with pytest.raises(UavlocInputError, match="also fixed by --set"):
        run_sweep("ideal", parse_grid(["seed=1,2"]), [0], Path("unused"), fixed=("seed=3",))
    with pytest.raises(UavlocInputError, match="listed twice"):
        parse_grid(["wind.steady.speed_mps=1,1"])


def test_all_runs_failed_raises_after_writing_rows(tmp_path, monkeypatch):
    monkeypatch.setattr(sweep_mod, "run_point", lambda d, p, r: {**sweep_mod._base_row(p), "termination": "error: RuntimeError: boom"})
    with pytest.raises(SweepFailedError, match=r"all 2 runs failed .*boom") as e:
        run_sweep("ideal", parse_grid(["wind.steady.speed_mps=0,3"]), [0], tmp_path, fixed=FAST)
    assert len(e.value.results) == 2
    assert pd.read_csv(tmp_path / "results.csv")["termination"].str.startswith("error").all()


def test_a_task_that_raises_becomes_a_failed_row(tmp_path, monkeypatch):
    real = sweep_mod.run_point

    def crash_one(d, p, r):
        if p.index == 0:
            raise MemoryError("worker died")
        return real(d, p, r)

    monkeypatch.setattr(sweep_mod, "run_point", crash_one)
    df = run_sweep("ideal", parse_grid(["wind.steady.speed_mps=0,3"]), [0], tmp_path, fixed=FAST)
    assert df["termination"].iloc[0] == "error: MemoryError: worker died"
    assert df["raw_median_error_m"].iloc[1] > 0


def test_workers_get_the_document_not_a_path(tmp_path, monkeypatch):
    # A scenario given by a path relative to the cwd: a worker elsewhere must not need that cwd.
    (tmp_path / "mine.yaml").write_text("base: ideal\nname: mine\nwind: {steady: {speed_mps: 1.5}}\n")
    monkeypatch.chdir(tmp_path)
    doc, _ = scenario_document("mine.yaml")
    monkeypatch.chdir("/")
    with pytest.raises(TypeError, match="scenario document"):
        run_point("mine.yaml", sweep_points([], [0], FAST)[0], False)
    row = run_point(doc, sweep_points([], [0], FAST)[0], False)
    assert not str(row["termination"]).startswith("error") and row["raw_median_error_m"] > 0


@pytest.mark.slow
def test_dask_sweep_from_a_relative_path_and_resume(tmp_path, monkeypatch):
    (tmp_path / "mine.yaml").write_text("base: ideal\nname: mine\n")
    monkeypatch.chdir(tmp_path)
    grid = parse_grid(["wind.steady.speed_mps=0,3"])
    df = run_sweep("mine.yaml", grid, [0], tmp_path / "out", fixed=FAST, workers=2)
    assert not df["termination"].str.startswith("error").any()
    before = _snapshot(tmp_path / "out")
    run_sweep("mine.yaml", grid, [0], tmp_path / "out", fixed=FAST, workers=2)
    assert _snapshot(tmp_path / "out") == before


def test_study_keeps_finished_runs_on_ctrl_c_and_writes_no_nan(tmp_path, monkeypatch):
    import sim.experiments.study as study_mod

    real = study_mod._run
    n = []

    def interrupt_third(doc, ov, render):
        n.append(1)
        if len(n) == 3:
            raise KeyboardInterrupt
        return real(doc, ov, render)

    monkeypatch.setattr(study_mod, "_run", interrupt_third)
    res = study_mod.thesis_study(2, duration_s=8, mc_samples=2000, out_dir=tmp_path)
    assert res.interrupted and len(res.runs) == 2
    logged = [json.loads(x) for x in (tmp_path / "runs.jsonl").read_text().splitlines()]
    assert [r["key"][0] for r in logged] == [0, 0] and len(logged) == 2 and all(r["status"] == "ok" for r in logged)
    # only seed 0 without/with rejection: "with" has one run, its std over seeds is 0, no NaN anywhere
    text = study_mod.dumps_study(res)
    assert "NaN" not in text and "Infinity" not in text
    payload = json.loads(text)
    assert payload["interrupted"] is True and payload["runs_finished"] == 2
    res2 = study_mod.StudyResult(**{**res.__dict__, "raw_p95_m": {"without": math.nan, "with": 1.0}})
    assert json.loads(study_mod.dumps_study(res2))["raw_p95_m"]["without"] is None


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc (Linux)")
def test_a_study_stopped_while_it_logs_a_run_counts_that_run(tmp_path, monkeypatch):
    """Ctrl-C landing while a run's line is written (ResumableFolder.append delivers it after the
    line): the interrupted study's figures are over every run its log holds, that one included."""
    import os
    import signal

    import sim.experiments.study as study_mod

    real_fsync, n = os.fsync, []

    def fsync_then_ctrl_c(fd):
        real_fsync(fd)
        if os.readlink(f"/proc/self/fd/{fd}").endswith("runs.jsonl"):
            n.append(1)
            if len(n) == 2:  # the second run's line
                os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(os, "fsync", fsync_then_ctrl_c)
    res = study_mod.thesis_study(2, duration_s=8, mc_samples=2000, out_dir=tmp_path)
    logged = [json.loads(x) for x in (tmp_path / "runs.jsonl").read_text().splitlines()]
    assert res.interrupted and len(logged) == 2
    assert len(res.runs) == 2
    assert {(r["seed"], r["reject_crosswind_deg"]) for r in res.runs} == {tuple(r["key"]) for r in logged}


def test_interrupted_study_command_exits_130_and_names_the_runs_its_table_is_over(tmp_path, monkeypatch, capsys):
    import sim.experiments.study as study_mod

    real, n = study_mod._run, []

    def interrupt_fourth(doc, ov, render):
        n.append(1)
        if len(n) == 4:  # seed 0 without and with rejection, seed 1 without: then Ctrl-C
            raise KeyboardInterrupt
        return real(doc, ov, render)

    monkeypatch.setattr(study_mod, "_run", interrupt_fourth)
    rc = cli_main(["study", "--seeds", "3", "--duration", "8", "--out", str(tmp_path / "st")])
    cap = capsys.readouterr()
    assert rc == 130, cap.err
    assert "interrupted after 3 finished runs" in cap.err
    title = " ".join(cap.out.split())  # the table title, however rich wraps it
    assert "over 2 (no rejection) and 1 (rejection) of 3 seeds" in title, cap.out
    payload = json.loads((tmp_path / "st" / "study.json").read_text())
    assert payload["runs_in_figures"] == {"without": 2, "with": 1} and payload["interrupted"] is True
    assert len(pd.read_csv(tmp_path / "st" / "runs.csv")) == 3


def test_local_workers_start_warm_by_fork(monkeypatch):
    import importlib
    import multiprocessing

    from sim.experiments.sweep import WARM_MODULES, start_method

    for name in WARM_MODULES:  # a renamed module would silently leave the workers cold
        importlib.import_module(name)
    monkeypatch.delenv("UAVLOC_DASK_START", raising=False)
    assert start_method() == ("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
    monkeypatch.setenv("UAVLOC_DASK_START", "spawn")
    assert start_method() == "spawn"
    monkeypatch.setenv("UAVLOC_DASK_START", "vfork")
    with pytest.raises(UavlocInputError, match="UAVLOC_DASK_START='vfork'"):
        start_method()


@pytest.mark.slow
def test_local_cluster_workers_are_forked_single_threaded_and_unprofiled():  # starts a local Dask cluster
    import os

    from dask.distributed import Client

    from sim.experiments.sweep import local_cluster

    def probe():
        import sys

        import dask

        return (os.getppid(), "sim.loop" in sys.modules, dask.config.get("distributed.worker.profile.enabled"), gc.get_freeze_count())

    import gc

    cluster = local_cluster(2)
    assert gc.get_freeze_count() == 0  # the parent's objects unfrozen after the fork
    try:
        with Client(cluster) as client:
            info = client.run(probe)
            threads = {w["nthreads"] for w in client.scheduler_info()["workers"].values()}
    finally:
        cluster.close()
    assert len(info) == 2 and threads == {1}
    for ppid, warm, profiled, frozen in info.values():
        assert ppid == os.getpid()  # the nanny lives in this process
        assert warm and not profiled  # forked with the simulator imported; no statistical profiler
        assert frozen > 10_000  # the inherited objects frozen: the worker's collector leaves them alone


def test_objects_frozen_only_while_the_workers_fork():
    import gc

    from sim.experiments.sweep import _frozen_for_fork

    assert gc.get_freeze_count() == 0
    with _frozen_for_fork(True):
        assert gc.get_freeze_count() > 10_000
    assert gc.get_freeze_count() == 0
    with _frozen_for_fork(False):  # spawn, forkserver: nothing inherited
        assert gc.get_freeze_count() == 0
    gc.freeze()  # frozen by someone else: left as it is
    try:
        n = gc.get_freeze_count()
        with _frozen_for_fork(True):
            pass
        assert gc.get_freeze_count() == n
    finally:
        gc.unfreeze()


def test_nanny_polls_fast_only_while_the_cluster_starts(monkeypatch):
    """_nanny_polls_fast lowers Dask's 50 ms start-up poll inside its block and restores it after (also
    when the block raises); a Dask without the attribute is left as it is."""
    from distributed.nanny import WorkerProcess

    from sim.experiments.sweep import _nanny_polls_fast

    before = WorkerProcess._init_msg_interval
    assert before > 0.005
    with _nanny_polls_fast():
        assert WorkerProcess._init_msg_interval == 0.005
    assert WorkerProcess._init_msg_interval == before
    with pytest.raises(KeyboardInterrupt):
        with _nanny_polls_fast():
            raise KeyboardInterrupt
    assert WorkerProcess._init_msg_interval == before
    monkeypatch.delattr(WorkerProcess, "_init_msg_interval")
    with _nanny_polls_fast():
        assert not hasattr(WorkerProcess, "_init_msg_interval")


def _blas_threads() -> list[int]:
    from threadpoolctl import threadpool_info

    return [i["num_threads"] for i in threadpool_info() if i.get("user_api") == "blas"]


def _bias_like_fit(seed: int) -> bytes:
    """A least-squares fit of bias_ls's size (2400 x 11 Jacobian, J^T J), its solution's bytes."""
    import numpy as np
    from scipy.optimize import least_squares

    rng = np.random.default_rng(seed)
    A = rng.normal(size=(2400, 11))
    y = A @ rng.normal(size=11) + 0.01 * rng.normal(size=2400)
    res = least_squares(lambda x: np.sin(A @ x) - np.sin(y), np.zeros(11), method="trf")
    return res.x.tobytes() + (res.jac.T @ res.jac).tobytes()


def test_sweep_workers_run_one_blas_thread_and_it_changes_no_result():  # starts a local Dask cluster
    pytest.importorskip("threadpoolctl")
    from threadpoolctl import threadpool_limits

    from sim.experiments.sweep import map_unordered

    threads = dict(map_unordered(_blas_threads, [()] * 4, workers=2))
    assert all(t and set(t) == {1} for t in threads.values()), threads
    with threadpool_limits(2):
        two = _bias_like_fit(3)
    with threadpool_limits(1):
        one = _bias_like_fit(3)
    assert one == two  # the same bytes: the thread count is no input of the results
