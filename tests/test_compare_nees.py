"""Methods comparison (compare.py) and the NEES study (consistency_study.py), short runs."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from localization.estimators.consistency import chi2_band
from localization.sensitivity import gaussian_radius_quantile
from sim.experiments import compare as C
from sim.experiments.consistency_study import NeesRow, nees_run, summarise
from sim.experiments.sweep import scenario_document


def test_schema_has_knows_existing_and_missing_keys():
    assert C.schema_has("telemetry.compensate_latency") and C.schema_has("mission.orbit_pattern")
    assert C.schema_has("estimators")
    assert not C.schema_has("telemetry.no_such_key") and not C.schema_has("no_section.key")


def test_missing_rows_and_keys_are_not_available_instead_of_errors():
    rows = (C.Row("thesis_orbit", "thesis_orbit"), C.Row("nowhere", "no_such_scenario_file"))
    methods = (
        C.Method("thesis"),
        C.Method("future", ("localization.future_key=1",)),
        C.Method("latency_comp", ("telemetry.compensate_latency=true",)),
    )
    cells = {(c.row, c.method): c for c in C.plan_cells(rows, methods)}
    assert cells[("thesis_orbit", "thesis")].available
    assert not cells[("thesis_orbit", "future")].available
    assert "localization.future_key" in cells[("thesis_orbit", "future")].note
    assert cells[("thesis_orbit", "future")].text() == C.NA
    assert all(not cells[("nowhere", m)].available for m in ("thesis", "future", "latency_comp", "all"))
    # 'all' takes only the available methods' overrides
    assert "telemetry.compensate_latency=true" in cells[("thesis_orbit", "all")].overrides
    assert not any("future" in o for o in cells[("thesis_orbit", "all")].overrides)


def test_compare_short_run_writes_csv_and_markdown(tmp_path, monkeypatch, capsys):
    from sim.cli import main

    monkeypatch.setenv("COLUMNS", "300")
    rc = main(
        [
            "compare",
            "--seeds",
            "2",
            "--duration",
            "20",
            "--rows",
            "thesis_orbit,moving_target",
            "--methods",
            "thesis,latency_comp,triangulation",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 0
    df = pd.read_csv(tmp_path / "comparison.csv")
    assert set(df["method"]) == {"thesis", "latency_comp", "triangulation", "all"}
    t = df[df["row"] == "thesis_orbit"].set_index("method")
    assert (t["runs"] == 2).all() and (t["failed"] == 0).all()
    # thesis_orbit's 0.1 s latency: compensation pairs each image with its own telemetry; a change,
    # not the same number (the runs differ only in that key)
    assert t.loc["thesis", "median_final_error_m"] != t.loc["latency_comp", "median_final_error_m"]
    assert np.isfinite(t["p95_final_error_m"]).all() and (t["p95_final_error_m"] >= t["median_final_error_m"]).all()
    mt = df[df["row"] == "moving_target"]
    if not mt["available"].any():  # moving_target.yaml not merged yet
        assert (mt["cell"] == C.NA).all()
    md = (tmp_path / "comparison.md").read_text()
    assert md.count("\n| ") >= 3 and "thesis (true_average)" in md and "triangulation (triangulation)" in md
    out = capsys.readouterr().out
    # the terminal table names each column's estimator, and says when 'all' fell back to true_average
    assert "(triangulation)" in out and "(true_average)" in out
    assert "thesis_orbit, all: reports true_average" in out
    # every run was streamed to runs.csv as it finished: the cells are their medians
    runs = pd.read_csv(tmp_path / "runs.csv")
    assert len(runs) == df["runs"].sum() + df["failed"].sum()
    med = runs.dropna(subset=["final_error_m"]).groupby(["row", "method"])["final_error_m"].median()
    for (r, m), v in med.items():
        assert v == df[(df["row"] == r) & (df["method"] == m)]["median_final_error_m"].item()


def test_nees_of_a_known_error_and_the_band():
    # hand-made runs: errors drawn exactly from the reported covariance -> mean NEES near dof
    rng = np.random.default_rng(3)
    P = np.diag([4.0, 1.0])
    runs = [
        {
            "seed": i,
            "kinds": {"a": "x"},
            "skipped": ["m"],
            "estimators": {"a": {"error": rng.multivariate_normal([0, 0], P).tolist(), "cov": P.tolist()}},
        }
        for i in range(400)
    ]
    (row,), skipped = summarise(runs)
    assert row.dof == 2 and row.runs == 400 and skipped == ["m"]
    assert row.band == chi2_band(2, 400)
    assert row.band[0] < row.mean_nees < row.band[1] and row.verdict == "inside"
    over = NeesRow("b", "x", 2, 20, 50.0, 40.0, chi2_band(2, 20), 5.0, 0.5)
    assert over.verdict == "outside (overconfident)"
    # r95 against the error: for errors drawn from P about 95 % lie within r95 (380 of 400)
    assert row.r95_m[0] == pytest.approx(gaussian_radius_quantile(P, 0.95)) and 360 <= row.within_r95 <= 395
    lo, hi = row.interval("r95_m")
    assert lo == hi == row.median_r95_m  # the same covariance in every run


def test_nees_eval_flies_the_evaluation_seeds(monkeypatch, capsys):
    from sim import cli
    from sim.experiments import consistency_study

    seen = {}

    def fake(scenario, seeds, **kw):
        seen.update(kw, seeds=seeds)
        return consistency_study.NeesStudy(scenario, seeds, [], [], [])

    monkeypatch.setattr(consistency_study, "nees_study", fake)
    assert cli.main(["nees", "thesis_orbit", "--eval", "--seeds", "3"]) == 0
    assert seen["seed_start"] == 100_000 and seen["seeds"] == 3
    assert "seeds 100000-100002" in capsys.readouterr().out
    assert cli.main(["nees", "thesis_orbit", "--seed-start", "7", "--seeds", "2"]) == 0 and seen["seed_start"] == 7
    assert cli.main(["nees", "thesis_orbit", "--eval", "--seed-start", "7"]) == 2


def test_nees_run_reads_covariances_after_the_run():
    doc, _ = scenario_document("thesis_orbit")
    est = "estimators=[{name: true_average, kind: true_average}, {name: triangulation, kind: triangulation}]"
    ov = ("duration_s=30", "seed=2", est)
    r = nees_run(doc, ov)
    ta, tri = r["estimators"]["true_average"], r["estimators"]["triangulation"]
    assert np.shape(ta["cov"]) == (2, 2) and np.shape(tri["cov"]) == (3, 3)
    assert len(ta["error"]) == 2 and len(tri["error"]) == 3
    # the consider covariance of the declared errors (Table 4.1's biases and the crab), not the samples'
    # S / N (which is tiny against the error, the crab's 4 m): metres, not centimetres
    assert math.sqrt(np.trace(ta["cov"])) > 0.3 and math.sqrt(np.trace(tri["cov"])) > 0.3


def test_compare_method_estimators_with_params_become_scenario_entries():
    import yaml

    from sim.experiments import compare as C

    assert C._estimator_entry("bias_ls") == ("bias_ls", "{name: bias_ls, kind: bias_ls}")
    kind, entry = C._estimator_entry("tri_heading=triangulation {heading_harmonics: 1}")
    assert kind == "triangulation"
    assert yaml.safe_load(entry) == {"name": "tri_heading", "kind": "triangulation", "params": {"heading_harmonics": 1}}
    cells = C.plan_cells(
        C.select(["hilly"], C.ROWS, "rows"), C.select(["triangulation_wind", "triangulation_heading"], C.METHODS, "methods")
    )
    by = {c.method: c for c in cells}
    assert by["triangulation_heading"].available and by["triangulation_heading"].estimator == "tri_heading"
    assert "localization.wind=estimate" in by["triangulation_wind"].overrides
    assert not any(o.startswith("localization.wind") for o in by["triangulation_heading"].overrides)
    assert "heading_harmonics: 1" in by["all"].overrides[-1]  # 'all' flies it too


def test_compare_keeps_a_moving_rows_orbit_estimator_and_reports_named_all_estimators():
    """A row whose orbit follows its own tracker (moving_target_fast: imm) stays valid when a method
    replaces the estimators: the tracker is kept, so the orbit still follows it; the 'all' column
    reports the row's estimator by its entry name (bias_ls_crab is a named bias_ls)."""
    import yaml

    from sim.experiments import compare as C

    rows = C.select(["moving_target_5mps", "thesis_orbit"], C.ROWS, "rows")
    methods = C.select(["triangulation", "bias_ls_crab", "cv_kalman", "imm"], C.METHODS, "methods")
    cells = {(c.row, c.method): c for c in C.plan_cells(rows, methods)}
    cvk = cells[("moving_target_5mps", "cv_kalman")]
    assert cvk.available, cvk.note
    entries = yaml.safe_load(cvk.overrides[-1].partition("=")[2])
    assert [e["name"] for e in entries] == ["true_average", "cv_kalman", "imm"]
    assert entries[2]["params"]["r_m2"] == 400.0  # the scenario's own imm, not the default one
    # the method of the row's own tracker is that tuned tracker, once (not a default one in its place)
    entries = yaml.safe_load(cells[("moving_target_5mps", "imm")].overrides[-1].partition("=")[2])
    assert [e["name"] for e in entries] == ["true_average", "imm"] and entries[1]["params"]["r_m2"] == 400.0
    # a fixed-point estimator on a moving target is n/a, and stays out of the row's 'all'
    for m in ("triangulation", "bias_ls_crab"):
        c = cells[("moving_target_5mps", m)]
        assert not c.available and "stationary target" in c.note and c.text() == C.NA
    assert "bias_ls" not in cells[("moving_target_5mps", "all")].overrides[-1]
    assert "cw_then_ccw" not in " ".join(cells[("moving_target_5mps", "all")].overrides)
    assert cells[("thesis_orbit", "triangulation")].available
    # a stationary row's orbit follows true_average: nothing is added
    entries = yaml.safe_load(cells[("thesis_orbit", "triangulation")].overrides[-1].partition("=")[2])
    assert [e["name"] for e in entries] == ["true_average", "triangulation"]
    assert cells[("thesis_orbit", "all")].estimator == "bias_ls_crab"
    assert cells[("moving_target_5mps", "all")].estimator == "imm"
    without = {(c.row, c.method): c for c in C.plan_cells(rows, C.select(["cv_kalman"], C.METHODS, "methods"))}
    assert without[("moving_target_5mps", "all")].estimator == "true_average"  # imm is not among these methods
    assert "imm is not among the chosen methods" in without[("moving_target_5mps", "all")].note
    assert cells[("thesis_orbit", "all")].note == ""


def test_compare_refuses_to_overwrite_an_earlier_comparison(tmp_path, capsys):
    from sim.cli import main

    (tmp_path / "comparison.csv").write_text("row,method\n")
    rc = main(
        ["compare", "--seeds", "1", "--duration", "5", "--rows", "thesis_orbit", "--methods", "thesis", "--no-all", "--out", str(tmp_path)]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert "earlier comparison" in err and "--force" in err
    assert (tmp_path / "comparison.csv").read_text() == "row,method\n"  # untouched


def test_a_stopped_comparison_resumes_with_the_runs_it_kept(tmp_path, capsys):
    """--resume flies only the runs missing from runs.csv, and ends with the table of an unbroken run."""
    from sim.cli import main

    args = ["compare", "--seeds", "2", "--duration", "8", "--rows", "thesis_orbit", "--methods", "thesis,latency_comp", "--no-all"]
    assert main(args + ["--out", str(tmp_path / "full")]) == 0
    full = pd.read_csv(tmp_path / "full" / "comparison.csv")
    runs = (tmp_path / "full" / "runs.csv").read_text().splitlines()
    assert len(runs) == 1 + 4 and runs[0].endswith(",overrides")
    part = tmp_path / "part"
    part.mkdir()
    (part / "runs.csv").write_text("\n".join(runs[:3]) + "\n")  # stopped after two runs
    capsys.readouterr()
    assert main(args + ["--out", str(part)]) == 2  # without --resume: refused, nothing touched
    assert "--resume" in capsys.readouterr().err
    assert main(args + ["--out", str(part), "--resume"]) == 0
    resumed = pd.read_csv(part / "comparison.csv")
    pd.testing.assert_frame_equal(resumed, full)
    kept = pd.read_csv(part / "runs.csv")
    assert len(kept) == 4 and not kept.duplicated(["row", "method", "seed"]).any()
    # another duration is another run: nothing of the earlier file matches, all four are flown again
    from sim.cli.compare import read_runs
    from sim.experiments import compare as C

    done, _ = read_runs(part / "runs.csv")
    cells = C.plan_cells(
        C.select(["thesis_orbit"], C.ROWS, "rows"),
        C.select(["thesis", "latency_comp"], C.METHODS, "methods"),
        include_all=False,
        fixed=("duration_s=9.0",),
    )
    assert not any(C.run_key(c, s) in done for c in cells for s in range(2))
