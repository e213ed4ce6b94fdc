"""`uavloc budget --sources`: sources outside the subset are off in every run, "(none)" and "only X" are the
full budget's runs; sources already off in the scenario are "not in this scenario"; --out refuses folders
holding other outputs (and an earlier budget without --force)."""

from __future__ import annotations

import math

import pytest

from sim import cli
from sim.config.scenario import load_scenario
from sim.experiments import budget as B

SEEDS, DURATION = 1, 5.0  # short: the full budget of thesis_orbit is 18 runs of 5 s (a few seconds)


def _by_source(res: B.BudgetResult) -> dict[str, dict]:
    return {r["source"]: r for r in res.rows}


@pytest.fixture(scope="module")
def full():
    return B.run_budget("thesis_orbit", seeds=SEEDS, duration_s=DURATION)


@pytest.fixture(scope="module")
def subset():
    return B.run_budget("thesis_orbit", seeds=SEEDS, duration_s=DURATION, sources=["gps", "latency"])


# ---------------------------------------------------------------------- the cases (no runs)


def test_subset_cases_switch_every_source_outside_the_subset_off():
    table = B.sources_for(load_scenario("thesis_orbit"))
    full = {c.label: c.overrides for c in B.budget_cases(table)}
    sub = {c.label: c.overrides for c in B.budget_cases(table, ["gps", "latency"])}
    assert set(sub) == {"all", "none", "only:gps", "all_but:gps", "only:latency", "all_but:latency", "floor"}
    assert sub["floor"] == sub["only:gps"] == full["floor"]  # no wind estimate: the GPS floor is the GPS alone
    # everything off, and X alone: the very override tuples of the full budget
    assert sub["none"] == full["none"]
    assert sub["only:gps"] == full["only:gps"] and sub["only:latency"] == full["only:latency"]
    # (all) = the subset on, every other source off; "all but X" = the subset without X
    outside = [n for n in table if n not in ("gps", "latency")]
    assert set(sub["all"]) == {o for n in outside for o in table[n]}
    assert not set(sub["all"]) & set(table["gps"] + table["latency"])
    assert sub["all_but:gps"] == full["only:latency"] and sub["all_but:latency"] == full["only:gps"]
    # the full budget is what it was: all = nothing off, all but X = X's overrides
    assert full["all"] == () and full["all_but:gps"] == table["gps"]


def test_sources_already_off_are_not_in_the_scenario():
    from sim.experiments.sweep import scenario_document

    doc, _ = scenario_document("thesis_orbit")
    table = B.sources_for(load_scenario("thesis_orbit"))
    assert B.not_in_scenario(doc, (), table) == ["calibration", "distortion", "mount", "clock"]
    # a fixed override that switches a source off takes it out of the scenario too
    assert "wind_crab" in B.not_in_scenario(doc, ("wind.steady.speed_mps=0",), table)
    cases = {c.label for c in B.budget_cases(table, skip=("calibration",))}
    assert "only:calibration" not in cases and "all_but:calibration" not in cases and "only:mount" in cases


def test_unknown_source_is_an_input_error_before_any_run():
    from sim.config.errors import UavlocInputError

    with pytest.raises(UavlocInputError, match="unknown"):
        B.run_budget("thesis_orbit", seeds=1, duration_s=DURATION, sources=["nope"])


# ---------------------------------------------------------------------- runs


def test_subset_none_and_only_x_are_the_full_budgets_bit_for_bit(full, subset):
    f, s = _by_source(full), _by_source(subset)
    assert list(s) == ["(all)", "(none)", "gps", "latency", "(floor)"]
    assert s["(floor)"]["only_mean_m"] == s["gps"]["only_mean_m"]  # the same runs (flown once)
    assert s["(none)"]["only_mean_m"] == f["(none)"]["only_mean_m"]  # both everything off: the same runs
    for x in ("gps", "latency"):
        assert s[x]["only_mean_m"] == f[x]["only_mean_m"], x  # X alone
    # "all but X" within {gps, latency} is the other one alone
    assert s["gps"]["all_but_mean_m"] == f["latency"]["only_mean_m"]
    assert s["latency"]["all_but_mean_m"] == f["gps"]["only_mean_m"]
    # (all) of the subset is not the scenario with everything on (the bug: the rest stayed on)
    assert s["(all)"]["only_mean_m"] != f["(all)"]["only_mean_m"]
    assert subset.subset == ["gps", "latency"] and full.subset is None


def test_one_source_subset_rows_are_labelled_what_they_are(full):
    res = B.run_budget("thesis_orbit", seeds=SEEDS, duration_s=DURATION, sources=["latency"])
    f, s = _by_source(full), _by_source(res)
    assert s["(none)"]["only_mean_m"] == f["(none)"]["only_mean_m"]
    assert s["latency"]["only_mean_m"] == f["latency"]["only_mean_m"] == s["(all)"]["only_mean_m"]
    assert s["latency"]["all_but_mean_m"] == f["(none)"]["only_mean_m"]  # the subset without latency: none
    assert {r["case"] for r in res.runs} == {"all", "none", "only:latency", "all_but:latency"}
    assert len({(r["case"], r[B.FIGURE]) for r in res.runs}) == 4


def test_markdown_names_the_subset_and_drops_the_table_5_1_comparison(full, subset, tmp_path):
    md = B.markdown(subset, "t")
    assert "subset: gps, latency, every other source off" in md and "Table 5.1" not in md
    assert "| (none) | " in md and "| gps | " in md and "| latency | " in md
    assert "Table 5.1: 11.5 m" in B.markdown(full, "t") and "subset" not in B.markdown(full, "t")
    paths = B.write_outputs(subset, tmp_path, "t")
    assert all(p.is_file() for p in paths.values())


def test_sources_not_in_the_scenario_are_said_so_not_shown_as_zero(full, tmp_path):
    import pandas as pd

    absent = ["calibration", "distortion", "mount", "clock"]
    assert full.not_in_scenario == absent
    rows = _by_source(full)
    for n in absent:
        assert rows[n]["in_scenario"] is False and math.isnan(rows[n]["only_mean_m"]) and rows[n]["n"] == 0
        assert not any(r["case"].endswith(f":{n}") for r in full.runs)  # not run
    assert all(rows[n]["in_scenario"] for n in ("gps", "latency", "wind_crab"))
    md = B.markdown(full, "t")
    assert "not in this scenario" in md and "calibration, distortion, mount, clock" in md
    assert not any(line.startswith(f"| {n} |") for n in absent for line in md.splitlines())
    assert "+0.00" not in md
    df = pd.read_csv(B.write_outputs(full, tmp_path, "t")["csv"]).set_index("source")
    assert not df.loc[absent, "in_scenario"].any() and df.loc["gps", "in_scenario"]


def test_cli_subset_prints_the_subset_rows(tmp_path, capsys, full):
    out = tmp_path / "b"
    assert cli.main(["budget", "thesis_orbit", "--seeds", "1", "--duration", "5", "--sources", "latency", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    none = _by_source(full)["(none)"]["only_mean_m"]
    rows = [[c.strip() for c in line.strip("│").split("│")] for line in text.splitlines() if line.startswith("│")]
    assert ["(none)", f"{none:.2f}", "", ""] in rows and "subset: latency" in text  # budget.md's table, as a rich table


# ---------------------------------------------------------------------- --out


def _no_runs(monkeypatch):
    def run_budget(*a, **kw):
        raise AssertionError("a run started")

    monkeypatch.setattr(B, "run_budget", run_budget)


def _fake_runs(monkeypatch):
    def run_budget(scenario, *, seeds, progress=None, **kw):
        progress(1, 1)
        rows = [
            {"source": s, "only_mean_m": 1.0, "only_sd_m": 0.0, "all_but_mean_m": 1.0, "all_but_sd_m": 0.0, "n": 1, "in_scenario": True}
            for s in ("(all)", "(none)", "latency")
        ]
        runs = [{"case": "all", "seed": 0, B.FIGURE: 1.0, "raw_median_error_m": 1.0, "termination": "duration"}]
        return B.BudgetResult(rows, runs, [0])

    monkeypatch.setattr(B, "run_budget", run_budget)


@pytest.mark.parametrize(
    "name", ["metrics.json", "samples.csv", "results.csv", "study.json", "comparison.csv", "sweep.json", "summary.csv"]
)
@pytest.mark.parametrize("force", [False, True])
def test_out_folder_of_another_command_is_refused_even_with_force(tmp_path, capsys, monkeypatch, name, force):
    _no_runs(monkeypatch)
    out = tmp_path / "o"
    out.mkdir()
    (out / name).write_text("x\n")
    (out / "runs.csv").write_text("case,seed\n")  # (a budget's runs.csv beside it changes nothing)
    argv = ["budget", "thesis_orbit", "--seeds", "1", "--out", str(out)] + (["--force"] if force else [])
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert name in err and "another command's files" in err and "new folder" in err
    assert sorted(p.name for p in out.iterdir()) == sorted([name, "runs.csv"])  # nothing touched


def test_runs_csv_of_a_study_or_compare_is_not_a_budgets(tmp_path, capsys, monkeypatch):
    _no_runs(monkeypatch)
    out = tmp_path / "o"
    out.mkdir()
    (out / "runs.csv").write_text("seed,reject_crosswind_deg,x\n0,,1\n")
    assert cli.main(["budget", "thesis_orbit", "--seeds", "1", "--force", "--out", str(out)]) == 2
    assert "runs.csv (not a budget's" in capsys.readouterr().err


def test_an_earlier_budget_is_refused_without_force_and_replaced_with_it(tmp_path, capsys, monkeypatch):
    out = tmp_path / "o"
    out.mkdir()
    for n in ("budget.csv", "budget.md", "budget.png"):
        (out / n).write_text("old\n")
    (out / "runs.csv").write_text("case,seed,x\nall,0,1\n")
    (out / "notes.txt").write_text("mine\n")
    _no_runs(monkeypatch)
    assert cli.main(["budget", "thesis_orbit", "--seeds", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "earlier budget (budget.csv, budget.md, budget.png, runs.csv)" in err and "--force" in err
    assert (out / "budget.md").read_text() == "old\n"
    _fake_runs(monkeypatch)
    assert cli.main(["budget", "thesis_orbit", "--seeds", "1", "--force", "--out", str(out)]) == 0
    assert "| latency | 1.00 | 1.00 | +0.00 |" in (out / "budget.md").read_text()
    assert (out / "budget.png").read_bytes().startswith(b"\x89PNG")
    assert (out / "notes.txt").read_text() == "mine\n"  # only the budget's own files are replaced


def test_a_new_or_empty_folder_is_fine(tmp_path, monkeypatch):
    _fake_runs(monkeypatch)
    (tmp_path / "empty").mkdir()
    for out in (tmp_path / "empty", tmp_path / "new" / "sub"):
        assert cli.main(["budget", "thesis_orbit", "--seeds", "1", "--out", str(out)]) == 0
        assert (out / "budget.csv").is_file()
