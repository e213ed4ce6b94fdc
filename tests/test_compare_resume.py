"""`uavloc compare --resume` goes on with the comparison stored in the folder's comparison.json.

One tiny comparison (1 seed, thesis_orbit, thesis + wind_estimate + all: 3 runs of 8 s, analytic camera)
is flown once; each test copies it, stops it (drops the last line of runs.jsonl and of runs.csv and the
tables, as an interrupted comparison leaves it; or, as the previous uavloc left it, without runs.jsonl)
and resumes it."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pytest

from sim.cli import main
from sim.experiments import compare as C

OPTIONS = ["--seeds", "1", "--rows", "thesis_orbit", "--methods", "thesis,wind_estimate", "--duration", "8"]


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    d = tmp_path_factory.mktemp("compare") / "full"
    assert main(["compare", *OPTIONS, "--out", str(d)]) == 0
    return d


def _stopped(full, d, older: bool = False):
    """A copy of ``full`` as a comparison stopped before its last run leaves it (``older``: as the previous
    uavloc left it, with runs.csv its only record of the runs)."""
    shutil.copytree(full, d)
    for name in ("runs.jsonl", "runs.csv"):
        lines = (d / name).read_text().splitlines(keepends=True)
        assert len(lines) == (0 if name == "runs.jsonl" else 1) + 3
        (d / name).write_text("".join(lines[:-1]))
    for n in ("comparison.csv", "comparison.md") + (("runs.jsonl",) if older else ()):
        (d / n).unlink()
    return d


def _files(d):
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(d.iterdir())}


@pytest.fixture
def no_runs(monkeypatch):
    """Fail if anything is flown."""

    def boom(*a, **k):
        raise AssertionError("a run was started")

    monkeypatch.setattr(C, "run_comparison", boom)


def test_the_manifest_holds_the_settings_and_the_scenario_documents(full):
    from sim.experiments.sweep import scenario_document

    man = json.loads((full / C.MANIFEST).read_text())
    assert man["rows"] == ["thesis_orbit"] and man["methods"] == ["thesis", "wind_estimate"]
    assert man["seeds"] == 1 and man["duration_s"] == 8.0 and man["include_all"] is True and man["render"] is False
    doc, source = scenario_document("thesis_orbit")
    assert man["scenarios"]["thesis_orbit"] == json.loads(json.dumps({"source": str(source), "document": doc}))
    assert man["version"]["manifest_format"] == C.MANIFEST_FORMAT and man["version"]["uavloc"]


@pytest.mark.parametrize("older", [False, True], ids=["stopped", "stopped-by-the-previous-uavloc"])
def test_resume_without_options_finishes_it_with_the_stored_settings(full, tmp_path, capsys, older):
    part = _stopped(full, tmp_path / "part", older)
    capsys.readouterr()
    assert main(["compare", "--out", str(part), "--resume"]) == 0
    err = capsys.readouterr().err
    assert f"resuming {part}: 3 runs, 2 done" in err and "stored in comparison.json" in err
    assert "compare: 1/1 runs" in err  # the missing run only, not the defaults' 1,240
    # the same runs, in the same order, as the unbroken comparison (runs.csv has no wall-clock column)
    assert (part / "runs.csv").read_text() == (full / "runs.csv").read_text()
    assert (part / "runs.jsonl").read_text().splitlines()[:2] == (full / "runs.jsonl").read_text().splitlines()[:2]
    pd.testing.assert_frame_equal(pd.read_csv(part / "comparison.csv"), pd.read_csv(full / "comparison.csv"))
    assert (part / "comparison.md").read_text() == (full / "comparison.md").read_text()
    assert (part / C.MANIFEST).read_text() == (full / C.MANIFEST).read_text()


def test_rerunning_the_same_command_resumes_without_resume(full, tmp_path, capsys):
    part = _stopped(full, tmp_path / "part")
    capsys.readouterr()
    assert main(["compare", *OPTIONS, "--out", str(part)]) == 0
    err = capsys.readouterr().err
    assert f"resuming {part}: 3 runs, 2 done" in err and "compare: 1/1 runs" in err
    for n in ("runs.csv", "comparison.md", C.MANIFEST):
        assert (part / n).read_text() == (full / n).read_text(), n


def test_resume_with_other_options_is_refused_before_anything_is_written(full, tmp_path, capsys, no_runs):
    part = _stopped(full, tmp_path / "part")
    before = _files(part)
    capsys.readouterr()
    assert main(["compare", "--out", str(part), "--resume", "--methods", "imm"]) == 2
    err = capsys.readouterr().err
    assert "--methods: thesis,wind_estimate -> imm" in err
    assert "leave out --methods" in err and "another --out" in err
    assert _files(part) == before
    # the options given are each compared with the stored ones; those not given are taken from it
    assert main(["compare", "--out", str(part), "--resume", "--seeds", "2", "--duration", "5", "--no-all"]) == 2
    err = capsys.readouterr().err
    assert "--seeds: 1 -> 2" in err and "--duration: 8 s -> 5 s" in err and "--no-all: all column included" in err
    assert "--methods" not in err and "--rows" not in err.split("differs in:")[1].split("see ")[0]
    assert _files(part) == before


def test_resume_with_the_same_options_as_stored_goes_on(full, tmp_path, capsys):
    part = _stopped(full, tmp_path / "part")
    assert main(["compare", *OPTIONS, "--out", str(part), "--resume"]) == 0
    assert f"resuming {part}: 3 runs, 2 done" in capsys.readouterr().err
    assert (part / "runs.csv").read_text() == (full / "runs.csv").read_text()


def test_a_changed_scenario_document_is_refused(full, tmp_path, capsys, no_runs):
    part = _stopped(full, tmp_path / "part")
    man = json.loads((part / C.MANIFEST).read_text())
    man["scenarios"]["thesis_orbit"]["document"]["duration_s"] = 1  # as if the file had been edited since
    (part / C.MANIFEST).write_text(json.dumps(man))
    before = _files(part)
    assert main(["compare", "--out", str(part), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "scenario thesis_orbit:" in err and "changed since the comparison started" in err and "--force" in err
    assert _files(part) == before


def test_an_older_folder_without_a_manifest_needs_the_options(full, tmp_path, capsys):
    part = _stopped(full, tmp_path / "part", older=True)
    (part / C.MANIFEST).unlink()
    before = _files(part)
    capsys.readouterr()
    assert main(["compare", "--out", str(part), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "no comparison.json" in err
    assert "--rows thesis_orbit --methods thesis,wind_estimate --seeds 1 --duration 8" in err  # what runs.csv holds
    assert _files(part) == before
    # without --resume its settings are not taken on trust: refused, with the way to go on
    assert main(["compare", *OPTIONS, "--out", str(part)]) == 2
    err = capsys.readouterr().err
    assert "older uavloc" in err and "--resume" in err and "--force" in err and "another --out" in err
    assert _files(part) == before
    # given explicitly: resumed as before manifests existed, and the manifest written from now on
    assert main(["compare", *OPTIONS, "--out", str(part), "--resume"]) == 0
    assert (part / "runs.csv").read_text() == (full / "runs.csv").read_text()
    assert (part / C.MANIFEST).read_text() == (full / C.MANIFEST).read_text()


def test_a_folder_stopped_before_its_first_run_resumes_and_another_comparison_needs_force(full, tmp_path, capsys):
    d = tmp_path / "d"
    d.mkdir()
    (d / C.MANIFEST).write_text((full / C.MANIFEST).read_text())  # a comparison stopped before its first run
    assert main(["compare", *OPTIONS, "--out", str(d)]) == 0
    for n in ("runs.csv", "comparison.md"):
        assert (d / n).read_text() == (full / n).read_text(), n
    other = ["compare", "--seeds", "1", "--rows", "thesis_orbit", "--methods", "thesis", "--no-all", "--duration", "8", "--out", str(d)]
    before = _files(d)
    capsys.readouterr()
    assert main(other) == 2
    err = capsys.readouterr().err
    assert "holds a different comparison" in err and "--methods: thesis,wind_estimate -> thesis" in err
    assert "--no-all: all column included -> all column left out" in err and "--force" in err
    assert _files(d) == before
    assert main([*other, "--force"]) == 0
    man = json.loads((d / C.MANIFEST).read_text())
    assert man["methods"] == ["thesis"] and man["include_all"] is False
    assert pd.read_csv(d / "runs.csv")["method"].tolist() == ["thesis"]
    assert len((d / "runs.jsonl").read_text().splitlines()) == 1  # the earlier run log went with --force


def test_manifest_differences_names_old_and_new_values():
    a = {
        "rows": ["thesis_orbit"],
        "methods": ["thesis"],
        "seeds": 1,
        "duration_s": None,
        "include_all": True,
        "render": False,
        "scenarios": {"thesis_orbit": {"source": "x.yaml", "document": {"a": 1}}},
        "version": {"manifest_format": 1, "uavloc": "1"},
    }
    assert C.manifest_differences(a, json.loads(json.dumps(a))) == ([], [])
    b = json.loads(json.dumps(a))
    b.update(duration_s=20.0, rows=["thesis_orbit", "hilly"])
    b["scenarios"]["thesis_orbit"]["source"] = "elsewhere/x.yaml"  # the path is recorded, not compared
    assert C.manifest_differences(a, b) == (["--rows: thesis_orbit -> thesis_orbit,hilly", "--duration: the scenario's -> 20 s"], [])


def test_a_scenario_path_recorded_elsewhere_is_no_difference(full, tmp_path, capsys):
    part = _stopped(full, tmp_path / "part")
    man = json.loads((part / C.MANIFEST).read_text())
    man["scenarios"]["thesis_orbit"]["source"] = "/another/checkout/scenarios/thesis_orbit.yaml"  # the same document
    (part / C.MANIFEST).write_text(json.dumps(man))
    assert main(["compare", *OPTIONS, "--out", str(part)]) == 0
    assert f"resuming {part}: 3 runs, 2 done" in capsys.readouterr().err
    assert (part / "runs.csv").read_text() == (full / "runs.csv").read_text()
