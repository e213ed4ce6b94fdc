"""Verdicts against goals (#21 sections 1 and 4): a cell whose 95 % interval spans the goal says
"undecided"; met / missed only when the whole interval is on one side. The study against Table 5.1,
`plan --check` against its prediction, the budget's GPS floor against its 1.0 m goal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.harness.stats import MET, MISSED, UNDECIDED, bootstrap_interval, paired_difference_interval, side_of, verdict


def test_verdict_is_undecided_when_the_interval_spans_the_goal():
    assert verdict((0.4, 1.6), 1.0) == UNDECIDED  # straddles
    assert verdict((0.2, 0.9), 1.0) == MET
    assert verdict((1.1, 2.0), 1.0) == MISSED
    assert verdict((math.nan, math.nan), 1.0) == UNDECIDED  # fewer than 3 seeds: no interval
    assert verdict((1.1, 2.0), 1.0, better="above") == MET and verdict((0.4, 1.6), 1.0, better="above") == UNDECIDED
    assert side_of((11.6, 13.0), 11.5) == "above" and side_of((3.0, 4.0), 11.5) == "below" and side_of((10, 12), 11.5) == UNDECIDED
    with pytest.raises(ValueError):
        verdict((0, 1), 1.0, better="under")


def test_an_interval_wider_than_the_goals_margin_is_never_met():
    """Three seeds spread over 2 m against a 1.0 m goal: the interval spans it, whatever the median."""
    vals = [0.1, 0.8, 2.1]
    lo, hi = bootstrap_interval(vals, "median")
    assert hi - lo > 1.0 and verdict((lo, hi), 1.0) == UNDECIDED


def test_paired_difference_interval():
    rng = np.random.default_rng(3)
    b = rng.normal(5.0, 2.0, 40)  # a seed-to-seed spread much larger than the difference
    a = b + 0.5 + rng.normal(0.0, 0.05, 40)
    lo, hi = paired_difference_interval(a, b, "median")
    assert lo < 0.5 < hi and hi - lo < 1.0  # pairing removes the common spread
    assert paired_difference_interval(a, b, "median") == (lo, hi)  # seeded: deterministic
    u_lo, u_hi = bootstrap_interval(a, "median")
    assert u_hi - u_lo > hi - lo  # unpaired, the seed spread is in the interval
    assert all(math.isnan(x) for x in paired_difference_interval([1.0, 2.0], [1.0, 2.0]))
    with pytest.raises(ValueError, match="same length"):
        paired_difference_interval([1, 2, 3], [1, 2])


def test_the_study_cell_against_table_5_1():
    from sim.experiments.study import cell_stats

    c = cell_stats([10.0, 11.0, 12.0, 12.5, 11.2, 10.4], 11.5)
    assert c["vs_thesis"] == UNDECIDED and c["n"] == 6
    lo, hi = c["median_ci95_m"]
    assert lo <= c["median_m"] <= hi and lo <= 11.5 <= hi
    assert cell_stats([3.0, 3.5, 4.0, 3.2, 3.9], 11.5)["vs_thesis"] == "below"
    assert cell_stats([None, 3.0], 11.5)["vs_thesis"] == UNDECIDED  # one seed: no interval


def _budget(all_on, floor):
    from sim.experiments import budget as B

    runs = []
    for case, vals in (("all", all_on), ("floor", floor)):
        for s, v in enumerate(vals):
            runs.append({"case": case, "seed": s, B.FIGURE: v, B.FIGURE_BY_TRUTH["true"]: v,
                         B.FIGURE_BY_TRUTH["gps_survey"]: v / 4, "termination": "duration"})  # aligned by hand # fmt: skip
    rows = B.summarise(runs, [], floor=True)
    return B.BudgetResult(rows, runs, list(range(len(all_on))), floor_keeps=["gps", "wind_crab"], floor_only=True)


def test_the_budget_floor_goal_met_missed_or_undecided():
    from sim.experiments import budget as B

    rng = np.random.default_rng(0)
    floor = rng.normal(6.0, 3.0, 20).clip(0.5)
    near = _budget(floor + 0.2 + rng.normal(0, 0.05, 20), floor)
    far = _budget(floor + 3.0 + rng.normal(0, 0.05, 20), floor)
    spans = _budget(floor + 1.0 + rng.normal(0, 0.5, 20), floor)
    assert B.floor_comparison(near)["true"]["verdict"] == MET
    assert B.floor_comparison(far)["true"]["verdict"] == MISSED
    f = B.floor_comparison(spans)["true"]
    lo, hi = f["difference_ci95_m"]
    assert lo < B.FLOOR_GOAL_M < hi and f["verdict"] == UNDECIDED
    md = B.markdown(spans, "t")
    assert "| true position |" in md and "undecided (n 20)" in md and "GPS floor: the same flight" in md
    assert "| GPS floor |" in md  # the medians against both truths


def test_the_floor_case_keeps_the_wind_when_the_station_estimates_it():
    from sim.config.scenario import load_scenario
    from sim.experiments import budget as B

    table = B.sources_for(load_scenario("kestrel_2005"))
    est = {c.label: c.overrides for c in B.budget_cases(table, wind_estimated=True)}
    off = {c.label: c.overrides for c in B.budget_cases(table)}
    assert not set(est["floor"]) & set(table["gps"] + table["wind_crab"])  # GPS and wind on
    assert set(est["floor"]) == {o for n, ovs in table.items() if n not in ("gps", "wind_crab") for o in ovs}
    assert off["floor"] == off["only:gps"]  # no wind estimate: nothing removes the crab, the floor flies without wind
    only = B.budget_cases(table, wind_estimated=True, floor_only=True)
    assert [c.label for c in only] == ["all", "floor"]
    for c in only:
        load_scenario("kestrel_2005", ["localization.wind=estimate", *c.overrides])
    from sim.config.errors import UavlocInputError

    with pytest.raises(UavlocInputError, match="no GPS source"):
        B.budget_cases(table, ["latency"], floor_only=True)


def test_plan_check_cells_carry_median_mean_intervals_seeds_and_a_verdict(monkeypatch):
    from sim.experiments import plan as P
    from sim.experiments import sweep

    values = {40.0: [30.0, 31.0, 32.0, 33.0], 60.0: [0.1, 20.0, 0.2, 19.0], 90.0: [0.01, 0.02, 0.03, 0.04]}

    def fake_map(fn, jobs, workers=1, **kw):
        for i, (doc, ov, idx) in enumerate(jobs):
            r = float(next(o for o in ov if o.startswith("mission.orbit.radius_m=")).split("=")[1])
            seed = int(next(o for o in ov if o.startswith("seed=")).split("=")[1])
            yield i, {"termination": "duration", "true_average_final_error_m": values[r][seed], "raw_p95_error_m": 10.0 + r / 10}

    monkeypatch.setattr(sweep, "map_unordered", fake_map)
    res = P.check_plan("thesis_orbit", radii_m=(40.0, 60.0, 90.0), altitudes_m=(60.0,), seeds=4, duration_s=10.0)
    by_r = {p["radius_m"]: p for p in res.points}
    assert all(p["seeds"] == 4 for p in res.points)
    assert by_r[40.0]["vs_predicted"] == "above" and by_r[90.0]["vs_predicted"] == "below"
    assert by_r[60.0]["vs_predicted"] == UNDECIDED  # the interval spans the prediction
    p = by_r[40.0]
    assert p["measured_median_m"] == 31.5 and p["measured_m"] == 31.5
    assert p["measured_median_ci95_m"][0] <= 31.5 <= p["measured_median_ci95_m"][1]
    assert p["measured_mean_ci95_m"][0] <= 31.5 <= p["measured_mean_ci95_m"][1]
