"""The comparison's statistics: bootstrap intervals, the paired test against the thesis cell, the
tuning and evaluation seeds (issue #21)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.cli import main
from sim.experiments import compare as C


def _cell(errors, seeds=None, method="m", row="r"):
    seeds = tuple(range(len(errors))) if seeds is None else tuple(seeds)
    return C.Cell(row, method, "true_average", (), True, errors_m=tuple(errors), seeds=seeds)


def test_the_bootstrap_interval_of_a_mean_matches_the_normal_closed_form():
    v = np.random.default_rng(4).normal(10.0, 2.0, 400)
    lo, hi = C.bootstrap_interval(v, "mean")  # sim.harness.stats, as the compare module uses it
    half = 1.96 * v.std(ddof=1) / math.sqrt(v.size)  # the CLT interval
    assert lo < v.mean() < hi
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.15)
    assert C.bootstrap_interval(v, "mean") == (lo, hi)  # seeded: the same errors, the same interval
    assert all(math.isnan(x) for x in C.bootstrap_interval([1.0, 2.0]))  # no interval from two seeds


def test_the_paired_test_has_the_exact_signed_rank_p_value():
    base = _cell([5.0 + 0.1 * k for k in range(10)], method="thesis")
    better = _cell([4.0 + 0.1 * k + 0.001 * k * k for k in range(10)])  # lower on every seed
    # every difference negative: the exact two-sided signed-rank p-value is 2 / 2^10
    assert C.paired_p_value(better, base) == pytest.approx(2 / 2**10)
    assert math.isnan(C.paired_p_value(base, base))  # no differences: no test
    shifted = _cell(list(better.errors_m), seeds=range(100, 110))
    assert math.isnan(C.paired_p_value(shifted, base))  # no common seeds: not paired, no test


def test_eval_flies_the_evaluation_seeds_and_says_so(tmp_path):
    out = tmp_path / "c"
    args = [
        "compare",
        "--rows",
        "thesis_orbit",
        "--methods",
        "thesis,wind_estimate",
        "--seeds",
        "6",
        "--duration",
        "40",
        "--no-all",
        "--out",
        str(out),
    ]
    assert main([*args, "--eval"]) == 0
    import pandas as pd

    runs = pd.read_csv(out / "runs.csv")
    assert sorted(set(runs["seed"])) == list(range(100_000, 100_006))
    md = (out / "comparison.md").read_text()
    assert "seeds 100000-100005" in md and "bootstrap interval" in md
    table = pd.read_csv(out / "comparison.csv")
    row = table[table.method == "wind_estimate"].iloc[0]
    assert row["median_ci95_low_m"] <= row["median_final_error_m"] <= row["median_ci95_high_m"]
    assert 0 < row["wilcoxon_p_vs_thesis"] <= 1
    # resuming it goes on with the stored evaluation seeds; the tuning seeds are another comparison
    assert main(["compare", "--out", str(out), "--resume"]) == 0
    assert (
        main(
            [
                "compare",
                "--out",
                str(out),
                "--resume",
                "--seeds",
                "6",
                "--rows",
                "thesis_orbit",
                "--methods",
                "thesis,wind_estimate",
                "--no-all",
                "--duration",
                "40",
            ]
        )
        == 0
    )


def test_more_tuning_seeds_than_the_tuning_range_is_refused(capsys):
    assert main(["compare", "--rows", "thesis_orbit", "--methods", "thesis", "--seeds", "101", "--no-all"]) == 2
    assert "--eval" in capsys.readouterr().err


def test_the_study_reports_each_filters_mean_with_its_interval():
    from sim.experiments.study import dumps_study, thesis_study

    res = thesis_study(seeds=4, duration_s=30)
    f = res.filters["true_average"]
    lo, hi = f["without_mean_ci95_m"]
    vals = [r["true_average_final_error_m"] for r in res.runs if r.get("reject_crosswind_deg") is None]
    assert min(vals) <= lo <= f["without"][0] <= hi <= max(vals)
    assert "without_mean_ci95_m" in dumps_study(res)


def test_a_sweep_writes_each_points_median_and_mean_with_their_intervals(tmp_path):
    import pandas as pd

    out = tmp_path / "s"
    assert (
        main(
            [
                "sweep",
                "thesis_orbit",
                "--grid",
                "wind.steady.speed_mps=0,3",
                "--seeds",
                "4",
                "--duration",
                "20",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    iv = pd.read_csv(out / "intervals.csv")
    results = pd.read_csv(out / "results.csv")
    row = iv[(iv["wind.steady.speed_mps"] == 3) & (iv.figure == "true_average_final_error_m")].iloc[0]
    v = results[results["wind.steady.speed_mps"] == 3]["true_average_final_error_m"]
    assert row.runs == 4 and row.median_m == pytest.approx(v.median()) and row.mean_m == pytest.approx(v.mean())
    assert v.min() <= row.median_ci95_low_m <= row.median_m <= row.median_ci95_high_m <= v.max()
