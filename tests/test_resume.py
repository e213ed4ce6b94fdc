"""One resume mechanism (sim/harness/resume.py, issue #20) for sweep, compare, budget and study.

The mechanism on its own (torn, failed and foreign lines, kept lines byte for byte, a different
manifest refused naming the setting, old -> new, and its option; --force and --resume); then each of
the four commands, stopped after k runs (Ctrl-C raised in the run function, or a killed process whose
run log ends in a torn line) and rerun with the same arguments: it flies only the runs not finished and
writes the same files, byte for byte, as an uninterrupted run. Tiny settings (5 s flights, 1-2 seeds)."""

from __future__ import annotations

import json
import shutil

import pytest

from sim.cli import main
from sim.config.errors import UavlocInputError
from sim.harness.resume import LOG, ManifestDiffers, Resumable, ResumableFolder

SPEC = Resumable(
    kind="thing",
    manifest="thing.json",
    compared=("version", "seeds", "duration_s", "doc"),
    set_by={"seeds": "--seeds", "duration_s": "--duration", "doc": "the scenario file's contents"},
    own_files=("table.csv",),
    older=("table.csv",),
    opaque=("doc", "version"),
    defaults={"duration_s": None},
)
MAN = {"version": {"manifest_format": 1}, "seeds": [0, 1], "duration_s": 5.0, "doc": {"a": 1}, "note": "not compared"}


def _files(d):
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(d.iterdir())}


def _open(d, man=MAN, **kw):
    kw.setdefault("keys", {0, 1, 2, 3})
    return ResumableFolder.open(d, SPEC, man, **kw)


def test_a_new_folder_gets_the_manifest_and_a_rerun_keeps_the_finished_lines_byte_for_byte(tmp_path):
    d = tmp_path / "f"
    with _open(d) as f:
        assert f.started and f.done == {}
        assert f.append(0, {"x": 1.5, "nan": float("nan")}) == {"x": 1.5, "nan": None}  # as the log holds it
        f.append(1, {"x": 2.0})
    assert json.loads((d / "thing.json").read_text()) == MAN
    lines = (d / LOG).read_bytes()
    assert lines.count(b"\n") == 2 and json.loads(lines.splitlines()[0]) == {"key": 0, "status": "ok", "row": {"x": 1.5, "nan": None}}
    before = _files(d)
    f = _open(d)
    assert not f.started and f.done == {0: {"x": 1.5, "nan": None}, 1: {"x": 2.0}} and f.kept == 2 and f.appended == 0
    f.close()
    assert _files(d) == before  # reopening writes nothing
    # a line written by another writer (other spacing, key order) is kept as it is, never re-serialised
    (d / LOG).write_bytes(lines + b'{"row": {"x": 3},   "status": "ok", "key": 2}\n')
    odd = (d / LOG).read_bytes()
    assert _open(d).done[2] == {"x": 3} and (d / LOG).read_bytes() == odd


def test_torn_failed_foreign_and_repeated_lines_are_dropped_and_the_rest_kept_exactly(tmp_path):
    d = tmp_path / "f"
    with _open(d) as f:
        f.append(0, {"x": 0})
        f.append(1, {"x": "boom"}, ok=False)  # a run that raised: flown again by the next rerun
        f.append(2, {"x": 2})
    good = (d / LOG).read_bytes().splitlines(keepends=True)
    extra = [
        b'{"key": 9, "status": "ok", "row": {}}\n',  # no run of this manifest
        b'{"key": 0, "status": "ok", "row": {"x": "again"}}\n',  # repeated: the first one counts
        b"not json at all\n",
        b'{"key": 3, "status": "ok", "row": {"x": 3}, "tr',  # a power cut in the middle of the last line
    ]
    (d / LOG).write_bytes(b"".join(good) + b"".join(extra))
    f = _open(d)
    assert f.done == {0: {"x": 0}, 2: {"x": 2}}  # 1 failed, 3 torn: both flown again
    assert (d / LOG).read_bytes() == good[0] + good[2]  # rewritten with exactly the finished lines' bytes
    f.append(1, {"x": 1})
    f.append(3, {"x": 3})
    f.close()
    assert (d / LOG).read_bytes().startswith(good[0] + good[2]) and len(_open(d).done) == 4


def test_a_different_manifest_is_refused_naming_the_setting_old_new_and_its_option(tmp_path):
    d = tmp_path / "f"
    with _open(d) as f:
        f.append(0, {"x": 0})
    before = _files(d)
    with pytest.raises(ManifestDiffers) as exc:
        _open(d, {**MAN, "seeds": [0, 1, 2], "duration_s": 8.0, "doc": {"a": 2}})
    msg = str(exc.value)
    assert f"{d}: holds a different thing" in msg
    assert "seeds (--seeds): [0, 1] -> [0, 1, 2]" in msg and "duration_s (--duration): 5.0 -> 8.0" in msg
    assert "doc (the scenario file's contents)" in msg and '{"a"' not in msg  # a document by name only
    assert "--force" in msg and "another --out" in msg and exc.value.keys == ["seeds", "duration_s", "doc"]
    assert isinstance(exc.value, UavlocInputError)
    assert _files(d) == before  # not a byte, not a time stamp
    _open(d, {**MAN, "note": "other"}).close()  # a setting that is not compared is no difference
    # a setting an older manifest lacks is compared as its default (what such a folder flew)
    old = {k: v for k, v in MAN.items() if k != "duration_s"}
    (d / "thing.json").write_text(json.dumps(old))
    _open(d, {**old, "duration_s": None}).close()
    with pytest.raises(ManifestDiffers, match=r"duration_s \(--duration\): null -> 5.0"):
        _open(d)


def test_force_resume_older_folders_and_a_log_without_its_manifest(tmp_path):
    d = tmp_path / "f"
    d.mkdir()
    (d / "mine.txt").write_text("the user's\n")
    with pytest.raises(UavlocInputError, match=r"--resume: --out .* holds no thing to go on with \(no thing.json\)"):
        _open(d, resume=True)
    (d / "table.csv").write_text("an older uavloc's\n")
    with pytest.raises(UavlocInputError, match=r"older uavloc \(table.csv; no thing.json\).*another --out, or --force"):
        _open(d)
    assert sorted(p.name for p in d.iterdir()) == ["mine.txt", "table.csv"]
    with _open(d, force=True) as f:  # --force: the command's own files go, nothing else
        f.append(0, {"x": 0})
    assert sorted(p.name for p in d.iterdir()) == ["mine.txt", "runs.jsonl", "thing.json"]
    with pytest.raises(UavlocInputError, match="--resume and --force: choose one"):
        _open(d, resume=True, force=True)
    _open(d, resume=True).close()
    with _open(d, {**MAN, "seeds": [5]}, force=True) as f:
        assert f.started and f.done == {}
        f.append(1, {"x": 1})
    assert (d / "mine.txt").read_text() == "the user's\n"
    (d / "thing.json").unlink()
    with pytest.raises(UavlocInputError, match=r"holds runs.jsonl but no thing.json.*another --out, or --force"):
        _open(d)


def test_legacy_runs_become_the_log_and_an_unstorable_manifest_writes_nothing(tmp_path):
    d = tmp_path / "f"
    f = _open(d, legacy=lambda: [(0, {"x": 0}, True), (1, {"x": None}, False), (7, {"x": 7}, True)])
    assert f.done == {0: {"x": 0}}  # the failed one is flown again, a foreign one dropped
    assert [json.loads(x)["key"] for x in (d / LOG).read_text().splitlines()] == [0]
    with pytest.raises(UavlocInputError, match="cannot be stored as JSON"):
        _open(tmp_path / "g", {**MAN, "doc": {"a": float("nan")}})
    assert not (tmp_path / "g").exists()


def test_compared_as_says_what_of_a_setting_counts(tmp_path):
    import dataclasses

    spec = dataclasses.replace(SPEC, compared=("doc",), compared_as={"doc": lambda v: v["a"]})
    ResumableFolder.open(tmp_path, spec, {**MAN, "doc": {"a": 1, "path": "here"}}).close()
    ResumableFolder.open(tmp_path, spec, {**MAN, "doc": {"a": 1, "path": "elsewhere"}}).close()
    with pytest.raises(ManifestDiffers):
        ResumableFolder.open(tmp_path, spec, {**MAN, "doc": {"a": 2, "path": "here"}})


def test_keys_may_be_tuples_read_back_from_json_lists(tmp_path):
    key = (("a=1", "b=2"), 3)
    with ResumableFolder.open(tmp_path, SPEC, MAN, keys={key}) as f:
        f.append(key, {"x": 1})
    assert ResumableFolder.open(tmp_path, SPEC, MAN, keys={key}).done == {key: {"x": 1}}


@pytest.mark.parametrize("signum", ["SIGINT", "SIGTERM"])
def test_a_signal_while_a_run_is_logged_comes_after_the_log_and_rows_agree(tmp_path, monkeypatch, signum):
    """Ctrl-C (or SIGTERM) landing while append writes its line: the line and rows() both hold the run,
    and the signal reaches its handler once, after (a sweep writes results.csv from rows() when it
    stops, so the table and the log hold the same runs)."""
    import os
    import signal

    sig = getattr(signal, signum)
    seen: list = []

    def handler(n, frame):
        seen.append(n)
        raise KeyboardInterrupt(signum)

    old = signal.signal(sig, handler)
    real_fsync = os.fsync

    def fsync_then_signal(fd):
        real_fsync(fd)
        os.kill(os.getpid(), sig)  # delivered at the next bytecode: between the line and rows() without the deferral
        os.kill(os.getpid(), sig)  # (twice: one request)
        for _ in range(1000):
            pass

    try:
        with _open(tmp_path) as f:
            f.append(0, {"x": 0})
            monkeypatch.setattr(os, "fsync", fsync_then_signal)
            with pytest.raises(KeyboardInterrupt, match=signum):
                f.append(1, {"x": 1})
            monkeypatch.setattr(os, "fsync", real_fsync)
            assert f.rows() == {0: {"x": 0}, 1: {"x": 1}}
        assert seen == [sig]
        assert signal.getsignal(sig) is handler  # restored
        assert [json.loads(x)["row"] for x in (tmp_path / LOG).read_text().splitlines()] == [{"x": 0}, {"x": 1}]
    finally:
        signal.signal(sig, old)


# --- each command, stopped and resumed ----------------------------------------------------------------

COMMANDS = {
    "sweep": ["sweep", "thesis_orbit", "--grid", "wind.steady.speed_mps=0,2", "--seeds", "2", "--duration", "5", "--quiet"],
    "compare": ["compare", "--rows", "thesis_orbit", "--methods", "thesis,wind_estimate", "--seeds", "1", "--duration", "5"],
    "budget": ["budget", "thesis_orbit", "--seeds", "2", "--duration", "5", "--sources", "latency"],
    "study": ["study", "--seeds", "2", "--duration", "5", "--json"],
}
FLIGHTS = {"sweep": 4, "compare": 2, "budget": 4, "study": 4}  # flights of each (compare: all flies with wind_estimate)
RUNS = {"sweep": 4, "compare": 3, "budget": 4, "study": 4}  # runs (run log lines) of each
MANIFESTS = {"sweep": "sweep.json", "compare": "comparison.json", "budget": "budget_manifest.json", "study": "study_manifest.json"}


def _flights(monkeypatch, command: str, stop_after: int | None = None) -> list:
    """Count the flights ``command`` starts (and raise KeyboardInterrupt, as a Ctrl-C would, when the one
    after ``stop_after`` starts)."""
    import sim.experiments.budget as B
    import sim.experiments.compare as C
    import sim.experiments.study as S
    import sim.experiments.sweep as W

    module, name = {"sweep": (W, "run_point"), "compare": (C, "_group_job"), "budget": (B, "_run"), "study": (S, "_run")}[command]
    real, calls = getattr(module, name), []

    def counted(*a):
        if stop_after is not None and len(calls) == stop_after:
            raise KeyboardInterrupt
        calls.append(1)
        return real(*a)

    monkeypatch.setattr(module, name, counted)
    return calls


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    root = tmp_path_factory.mktemp("whole")
    for command, args in COMMANDS.items():
        assert main([*args, "--out", str(root / command)]) == 0, command
    return root


WALL_CLOCK = "real_time_factor"  # a sweep's rows (and the run log's rows of sweep and budget) hold it: no result


def _log(d) -> dict:
    recs = [json.loads(x) for x in (d / LOG).read_text().splitlines()]
    return {json.dumps(r.get("key", r.get("index"))): {**r, "row": {k: v for k, v in r["row"].items() if k != WALL_CLOCK}} for r in recs}


def _assert_same_files(got, want):
    """The same files with the same bytes; results.csv / results.parquet (a sweep's) and the run log
    the same but for the wall-clock column, the run log's lines in any order (the resumed ones last)."""
    import pandas as pd

    names = sorted(p.name for p in got.iterdir())
    assert names == sorted(p.name for p in want.iterdir())
    for name in names:
        if name == LOG:
            assert _log(got) == _log(want)
        elif name in ("results.csv", "results.parquet"):
            read = pd.read_csv if name.endswith(".csv") else pd.read_parquet
            a, b = (read(d / name).drop(columns=WALL_CLOCK) for d in (got, want))
            pd.testing.assert_frame_equal(a, b, check_exact=True)
        else:
            assert (got / name).read_bytes() == (want / name).read_bytes(), name


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_command_stopped_by_ctrl_c_and_rerun_flies_only_the_rest_and_writes_the_same_files(command, uninterrupted, tmp_path, monkeypatch):
    out, k = tmp_path / command, 1
    _flights(monkeypatch, command, stop_after=k)
    code = main([*COMMANDS[command], "--out", str(out)])
    assert code == 130  # interrupted (study writes what it has, marked interrupted; the others their run log)
    finished = (out / LOG).read_bytes()
    assert finished.count(b"\n") == 1  # the first flight's run (compare's first flight serves one cell)
    monkeypatch.undo()
    calls = _flights(monkeypatch, command)
    assert main([*COMMANDS[command], "--out", str(out)]) == 0
    assert len(calls) == FLIGHTS[command] - k  # only the runs not finished
    assert (out / LOG).read_bytes().startswith(finished)  # the finished lines, byte for byte
    _assert_same_files(out, uninterrupted / command)
    # and once complete, a rerun flies nothing
    calls.clear()
    assert main([*COMMANDS[command], "--out", str(out), "--resume"]) == 0 and calls == []
    _assert_same_files(out, uninterrupted / command)


TABLES = {"sweep": "results.csv", "compare": "runs.csv"}  # the per-run table a stopped command writes from its log


@pytest.mark.parametrize("command", sorted(TABLES))
def test_a_command_stopped_while_it_logs_a_run_writes_a_table_holding_every_logged_run(command, uninterrupted, tmp_path, monkeypatch):
    """Ctrl-C landing while the second run's line is written (ResumableFolder.append holds it back until
    the line and the in-memory row are both there): the table the stopped command writes holds the
    same runs as its log, that one included, and a rerun flies only the rest."""
    import os
    import signal

    import pandas as pd

    out, real_fsync, lines = tmp_path / command, os.fsync, []

    def fsync_then_ctrl_c(fd):
        real_fsync(fd)
        if os.readlink(f"/proc/self/fd/{fd}").endswith(LOG):
            lines.append(1)
            if len(lines) == 2:
                os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(os, "fsync", fsync_then_ctrl_c)
    assert main([*COMMANDS[command], "--out", str(out)]) == 130
    monkeypatch.setattr(os, "fsync", real_fsync)
    logged = (out / LOG).read_text().splitlines()
    assert len(logged) == 2
    assert len(pd.read_csv(out / TABLES[command])) == 2
    calls = _flights(monkeypatch, command)
    assert main([*COMMANDS[command], "--out", str(out)]) == 0
    assert len(calls) < FLIGHTS[command]  # the logged runs are not flown again
    _assert_same_files(out, uninterrupted / command)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_killed_command_whose_log_ends_in_a_torn_line_resumes_to_the_same_files(command, uninterrupted, tmp_path, monkeypatch):
    """A killed process (SIGKILL, a power cut): only the manifest and part of the run log survive, the
    last line half written."""
    out = tmp_path / command
    shutil.copytree(uninterrupted / command, out)
    lines = (out / LOG).read_bytes().splitlines(keepends=True)
    kept = lines[:1]
    (out / LOG).write_bytes(kept[0] + lines[1][: len(lines[1]) // 2])
    for p in out.iterdir():
        if p.name not in (LOG, MANIFESTS[command]):
            p.unlink()
    calls = _flights(monkeypatch, command)
    assert main([*COMMANDS[command], "--out", str(out)]) == 0
    assert len(calls) == FLIGHTS[command] - 1
    assert (out / LOG).read_bytes().startswith(kept[0])  # the finished line, byte for byte
    _assert_same_files(out, uninterrupted / command)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_another_run_into_a_commands_folder_is_refused_naming_what_differs_and_force_replaces_it(
    command, uninterrupted, tmp_path, monkeypatch, capsys
):
    out = tmp_path / command
    shutil.copytree(uninterrupted / command, out)
    (out / "notes.txt").write_text("mine\n")
    before = _files(out)
    args = [*COMMANDS[command], "--out", str(out)]
    other = [a if a != "5" else "6" for a in args]  # another --duration
    calls = _flights(monkeypatch, command)
    capsys.readouterr()
    assert main(other) == 2 and calls == []
    err = capsys.readouterr().err
    assert "--duration" in err and "5" in err and "6" in err and "--force" in err and "another --out" in err
    assert _files(out) == before
    assert main([*other, "--force"]) == 0 and len(calls) == FLIGHTS[command]
    assert (out / "notes.txt").read_text() == "mine\n"  # --force replaces only the command's own files
    assert len((out / LOG).read_text().splitlines()) == RUNS[command]  # the new run's log alone
    assert main([*other, "--resume"]) == 0 and len(calls) == FLIGHTS[command]  # now it is that run's folder


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_resume_into_a_folder_with_nothing_to_resume_is_refused(command, tmp_path, monkeypatch, capsys):
    calls = _flights(monkeypatch, command)
    (tmp_path / "empty").mkdir()
    assert main([*COMMANDS[command], "--out", str(tmp_path / "empty"), "--resume"]) == 2 and calls == []
    assert "to go on with" in capsys.readouterr().err
    assert list((tmp_path / "empty").iterdir()) == []


def test_older_budget_and_study_folders_are_named_with_the_fix(tmp_path, capsys):
    budget, study = tmp_path / "budget", tmp_path / "study"
    budget.mkdir()
    study.mkdir()
    (budget / "budget.csv").write_text("source,only_mean_m\n")
    (budget / "runs.csv").write_text("case,seed\n")
    (study / "study.json").write_text("{}\n")
    (study / "runs.csv").write_text("seed,reject_crosswind_deg\n")
    assert main([*COMMANDS["budget"], "--out", str(budget)]) == 2
    err = capsys.readouterr().err
    assert str(budget) in err and "older uavloc" in err and "cannot be resumed" in err and "--force" in err
    assert main([*COMMANDS["study"], "--out", str(study)]) == 2
    err = capsys.readouterr().err
    assert str(study) in err and "older uavloc" in err and "cannot be resumed" in err and "another --out" in err and "--force" in err
