"""Flight-path selection (sim/experiments/plan.py): constraints and the response of the predictions."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from localization.geometry import geolocate
from sim.config.errors import UavlocInputError
from sim.config.scenario import load_scenario
from sim.experiments import plan as P


@pytest.fixture(scope="module")
def thesis():
    return load_scenario("thesis_orbit")


def test_geometry_points_the_camera_at_the_target_and_banks_for_a_coordinated_turn():
    g = P.orbit_geometry(50.0, 60.0, 13.0, 0.0, pitch_deg=10.0)
    assert g.bank_deg == pytest.approx(math.degrees(math.atan(13.0**2 / (9.80665 * 50.0))))  # 19.0 deg
    assert g.slant_range_m == pytest.approx(math.hypot(50, 60))
    # the image centre geolocates onto the target: 50 m to the right of a UAV flying north
    geo = geolocate(
        np.array([320.0, 240.0]),
        np.array([0.0, 0.0, -60.0]),
        np.radians([g.bank_deg, 10.0, 0.0]),
        np.radians([g.gimbal_az_deg, g.gimbal_el_deg]),
    )
    np.testing.assert_allclose(geo.target_ned_m[0], [0.0, 50.0, 0.0], atol=1e-9)
    # thesis Table 4.2 geometry: depression 50 deg minus about 20 deg of roll -> el about 30 deg
    assert 28 < g.gimbal_el_deg < 33


def test_raw_error_grows_with_altitude_above_the_thesis_height(thesis):
    r95 = [P.evaluate(thesis, 50.0, h, estimator="raw", mc_samples=5000).raw_r95_m for h in (60, 100, 160, 250)]
    assert all(b > a for a, b in itertools.pairwise(r95)), r95


def test_crab_bias_is_the_closed_form_proportional_to_radius_and_cancelled_by_cw_then_ccw(thesis):
    a = P.evaluate(thesis, 50.0, 60.0, mc_samples=2000)
    b = P.evaluate(thesis, 100.0, 60.0, mc_samples=2000)
    # asin(w/Va) ~ 9.9 deg crosswind on two legs: about R * mean|c| ... independently: small-angle
    # -(R/2pi) oint (w_perp/Va) t dtheta = R w / (2 Va) across the wind (ignoring the 1/Vg weights)
    small_angle = 50.0 * 2.24 / (2 * 13.0)
    assert np.linalg.norm(a.crab_bias_ne_m) == pytest.approx(small_angle, rel=0.05)
    assert np.linalg.norm(b.crab_bias_ne_m) == pytest.approx(2 * np.linalg.norm(a.crab_bias_ne_m), rel=1e-6)
    # wind from the west, cw orbit: the bias is across the wind (north-south), nothing along it
    assert abs(a.crab_bias_ne_m[1]) < 1e-6 * abs(a.crab_bias_ne_m[0])
    assert a.predicted_m < b.predicted_m
    # flown both ways for equal times the crab cancels; ahrs heading has none
    both = load_scenario(
        "thesis_orbit", ["mission.orbit_pattern=cw_then_ccw", "duration_s=108.5", "mission.orbit.settle_s=30"]
    )  # 30 + 24.2 = half of 108.5 s
    assert np.linalg.norm(P.evaluate(both, 50.0, 60.0, mc_samples=2000).crab_bias_ne_m) < 0.01
    ahrs = load_scenario("thesis_orbit", ["telemetry.heading_source=ahrs"])
    assert P.evaluate(ahrs, 50.0, 60.0, mc_samples=2000).fixed_m == 0.0


def test_infeasible_orbits_are_flagged_with_the_reason(thesis):
    tight = P.evaluate(thesis, 20.0, 60.0, mc_samples=2000)
    assert not tight.feasible and "roll limit 40 deg" in tight.reasons[0]
    # (13 + 2.24)^2 / (g tan 40 deg) = 28.2 m is the smallest radius
    assert P.evaluate(thesis, 28.5, 60.0, mc_samples=2000).feasible
    assert not P.evaluate(thesis, 28.0, 60.0, mc_samples=2000).feasible
    far = P.evaluate(thesis, 50.0, 400.0, mc_samples=2000)
    assert not far.feasible and any("min_area_px" in r for r in far.reasons)
    assert far.target_area_px == pytest.approx((500 * 2.0 / math.hypot(50, 400)) ** 2 * 400 / math.hypot(50, 400))
    low = load_scenario("thesis_orbit", ["gimbal.el_limits_deg=[40, 100]"])
    c = P.evaluate(low, 50.0, 60.0, mc_samples=2000)
    assert not c.feasible and "el_limits_deg" in c.reasons[0]


def test_steep_banks_switch_to_the_dynamic_attitude_budget(thesis):
    assert not P.is_dynamic(thesis, 36.0) and P.is_dynamic(thesis, 38.0)  # acos(1/1.25) = 36.87 deg
    U_s, _, b_s = P.budget(thesis, dynamic=False)
    U_d, _, b_d = P.budget(thesis, dynamic=True)
    assert U_s.roll_deg == pytest.approx(2 * math.hypot(1.5, 2.0)) and U_d.roll_deg == pytest.approx(10.0)
    assert b_d[2] == 4.0 and b_s[2] == 2.0


def test_plan_recommends_the_best_feasible_orbit(thesis):
    p = P.plan(thesis, radii_m=(20, 40, 80), altitudes_m=(60, 400), mc_samples=2000)
    assert len(p.candidates) == 6 and p.best is not None and p.best.feasible
    assert p.best.predicted_m == min(c.predicted_m for c in p.candidates if c.feasible)
    assert p.best.geometry.radius_m == 40  # 20 m needs too much bank; the crab bias grows with radius
    with pytest.raises(UavlocInputError, match="estimator"):
        P.plan(thesis, estimator="magic")


def test_cli_plan_prints_the_table_and_the_recommendation(capsys, monkeypatch):
    from sim.cli import main

    monkeypatch.setenv("COLUMNS", "300")  # one line per row

    assert main(["plan", "thesis_orbit", "--radii", "20,50", "--altitudes", "60"]) == 0
    out = capsys.readouterr().out
    assert "roll limit" in out and "recommended: radius 50 m, altitude 60 m" in out
    assert main(["plan", "thesis_orbit", "--radii", "abc"]) == 2
    capsys.readouterr()
    assert main(["plan", "thesis_orbit", "--seeds", "2", "--duration", "30"]) == 2  # check options without --check
    assert "--seeds, --duration: only with --check" in capsys.readouterr().err


def test_recommendation_keeps_the_users_overrides_and_the_note_follows_the_pattern(capsys, monkeypatch):
    from sim.cli import main

    monkeypatch.setenv("COLUMNS", "400")
    assert (
        main(
            [
                "plan",
                "thesis_orbit",
                "--radii",
                "50",
                "--altitudes",
                "60",
                "--set",
                "mission.orbit_pattern=cw_then_ccw",
                "--set",
                "mission.orbit.radius_m=80",
            ]
        )
        == 0
    )
    out = " ".join(capsys.readouterr().out.split())
    cmd = out.split("fly it with: ", 1)[1]
    assert cmd.startswith("uavloc run thesis_orbit --set mission.orbit_pattern=cw_then_ccw --set mission.orbit.radius_m=50 ")
    assert "radius_m=80" not in cmd  # the recommendation replaces the user's radius
    assert "as set" in out and "cw_then_ccw cancels it)" not in out


def test_centre_estimator_without_a_model_names_where_it_came_from(capsys):
    from sim.cli import main

    assert main(["plan", "moving_target"]) == 2
    err = capsys.readouterr().err
    assert "mission.center_estimator is 'cv_kalman'" in err and "--estimator true_average" in err
    with pytest.raises(UavlocInputError, match="--estimator 'cv_kalman'"):
        P.plan(load_scenario("moving_target"), estimator="cv_kalman")


@pytest.mark.slow
def test_predicted_ranking_agrees_with_flights():
    """3 x 3 orbits x 3 seeds x 150 s, analytic camera (about 3 minutes on one core)."""
    res = P.check_plan("thesis_orbit", seeds=3, duration_s=150.0)
    assert res.failed == 0 and len(res.points) == 9
    assert res.spearman >= 0.8
    assert res.spearman_raw >= 0.6


def test_the_plan_names_the_error_sources_its_model_leaves_out():
    from sim.config.scenario import load_scenario
    from sim.experiments.plan import plan, unmodelled_errors

    assert unmodelled_errors(load_scenario("thesis_orbit")) == []  # Table 4.1 on flat ground: all modelled
    k = " ".join(unmodelled_errors(load_scenario("kestrel_2005")))
    for key in (
        "telemetry.model sensors",
        "telemetry.clock",
        "gimbal.mount_misalignment_deg",
        "camera.calibration_error",
        "camera.distortion",
    ):
        assert key in k
    hilly = unmodelled_errors(load_scenario("hilly"))
    assert len(hilly) == 1 and hilly[0].startswith("terrain relief of 40 m")  # scenes/hilly.yaml: relief_m 40
    assert unmodelled_errors(load_scenario("hilly", ["localization.ground=terrain"])) == []
    faulty = load_scenario("thesis_orbit", ["faults.detection.drop_probability_per_frame=0.1"])
    assert unmodelled_errors(faulty) == ["faults"]
    notes = plan(load_scenario("hilly"), radii_m=(50,), altitudes_m=(60,), mc_samples=2000).notes
    assert any(n.startswith("not in the prediction") and "terrain relief" in n for n in notes)
    assert not any(
        n.startswith("not in the prediction")
        for n in plan(load_scenario("thesis_orbit"), radii_m=(50,), altitudes_m=(60,), mc_samples=2000).notes
    )


def test_check_flies_the_evaluation_seeds_with_eval(monkeypatch):
    """`plan --check --eval` flies seeds 100000 on (the figures to report); --eval and --seed-start are check options."""
    from sim.cli import main
    from sim.experiments import plan as P

    seen = {}

    def fake_check_plan(scenario, **kw):
        seen.update(kw)
        raise SystemExit(0)

    monkeypatch.setattr(P, "check_plan", fake_check_plan)
    assert main(["plan", "thesis_orbit", "--eval"]) == 2  # the prediction flies nothing
    assert main(["plan", "thesis_orbit", "--check", "--eval", "--seed-start", "5"]) == 2
    with pytest.raises(SystemExit):
        main(["plan", "thesis_orbit", "--check", "--eval"])
    assert seen["seed_start"] == 100_000
