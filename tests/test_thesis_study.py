"""Acceptance of the thesis reproduction: raw errors against the chapter-4 Monte Carlo prediction."""

import math

import pytest

from localization.sensitivity import Uncertainty
from sim.config.scenario import load_scenario
from sim.experiments.study import THESIS_TABLE_5_1, thesis_study, uncertainty_of


def test_error_budget_of_thesis_orbit_is_table_4_1():
    u = uncertainty_of(load_scenario("thesis_orbit"))
    t41 = Uncertainty()
    for f in ("gimbal_az_deg", "gimbal_el_deg", "roll_deg", "pitch_deg", "north_m", "east_m", "altitude_m", "pixel_x", "pixel_y"):
        assert getattr(u, f) == pytest.approx(getattr(t41, f), rel=0.01), f
    # GPS course as heading: the yaw error is the crab angle (5 mph wind at 13 m/s)
    assert u.yaw_deg == pytest.approx(2 * math.degrees(math.asin(2.24 / 13.0)) / math.sqrt(2), rel=1e-3)


@pytest.mark.slow
def test_thesis_orbit_20_seeds_p95_within_30_percent_of_monte_carlo_r95():
    res = thesis_study(20)
    assert abs(res.p95_over_r95 - 1.0) <= 0.30, (res.raw_p95_m, res.mc_r95_m)
    assert set(res.filters) == set(THESIS_TABLE_5_1)
    # the thesis's correction helps: rejecting crosswind legs lowers the pooled raw p95
    assert res.raw_p95_m["with"] < res.raw_p95_m["without"]
