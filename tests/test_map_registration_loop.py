"""Map registration in the closed loop (#24): the configuration's input errors, the operator's map
(the claimed georeference, never the truth), the map_registration estimator, and rendered runs of
kestrel_2005_map (slow): most tries register, map_registration beats the thesis pipeline, and a map
claimed a known offset away moves the estimate by that offset."""

from __future__ import annotations

import numpy as np
import pytest

from localization.estimators.base import make_estimator
from localization.terrain import HeightGrid
from sim.config.errors import UavlocInputError
from sim.config.scenario import load_scenario
from sim.scene.map import GeoMap, Georef, with_georef_error
from sim.world import build, ortho_map_of, preflight

from registration_obs import base_observation

pytestmark = pytest.mark.render


def test_registration_with_the_analytic_camera_is_an_input_error():
    scn = load_scenario("kestrel_2005_map", ["duration_s=5"])
    with pytest.raises(UavlocInputError, match="no-render"):
        build(scn, render=False)
    from sim.harness.run_folder import fly

    with pytest.raises(UavlocInputError, match="rendered frames"):
        fly(scn, render=False)


def test_registration_on_a_scene_without_a_landscape_is_an_input_error():
    scn = load_scenario("kestrel_2005_map", ["duration_s=5", "scene.file=flat_field"])
    with pytest.raises(UavlocInputError, match="no landscape"):
        preflight(scn)


@pytest.mark.parametrize(
    "overrides",
    [["localization.registered_pose=true"], ["estimators=[{name: m, kind: map_registration}]", "mission.center_estimator=m"]],
)
def test_registered_pose_and_map_registration_need_registration(overrides):
    with pytest.raises(UavlocInputError, match="registration.enabled"):
        load_scenario("kestrel_2005", overrides)


def test_the_operators_map_is_the_claimed_georeference():
    img = np.zeros((40, 60, 3), np.uint8)
    dem = HeightGrid(np.arange(3.0), np.arange(3.0), np.zeros((3, 3)))
    m = with_georef_error(GeoMap(img, 0.5, (10.0, -20.0), dem, 0.0, Georef((10.0, -20.0))), (1.5, -2.0), 0.02)
    ortho = ortho_map_of(m)
    px = np.array([[0.0, 0.0], [59.0, 39.0], [12.5, 30.0]])
    np.testing.assert_allclose(ortho.ne_from_px(px), m.pixel_to_ne(px[:, 0], px[:, 1]), atol=1e-9)
    np.testing.assert_allclose(ortho.px_from_ne(ortho.ne_from_px(px)), px, atol=1e-9)
    assert not np.allclose(ortho.ne_from_px(px), m.pixel_to_ne(px[:, 0], px[:, 1], true=True))  # not the truth


def test_map_registration_weights_fixes_and_gates_an_outlier():
    est = make_estimator("map_registration")
    assert est.estimate(0.0) is None
    base = base_observation()
    import dataclasses

    fixes = [((1.0, 2.0), 1.0), ((3.0, 2.0), 1.0), ((2.0, 5.0), 3.0), ((1.5, 2.5), 0.5)]
    for (n, e), sig in fixes:
        est.update(dataclasses.replace(base, registered_ne_m=np.array([n, e]), registered_cov_m2=np.eye(2) * sig**2))
    w = np.array([1 / (s**2 + 0.01) for _, s in fixes])
    want = (np.array([f for f, _ in fixes]) * w[:, None]).sum(0) / w.sum()
    np.testing.assert_allclose(est.estimate(1.0)[:2], want, atol=1e-9)
    est.update(dataclasses.replace(base, registered_ne_m=np.array([60.0, 2.0]), registered_cov_m2=np.eye(2)))  # a wrong match
    np.testing.assert_allclose(est.estimate(1.0)[:2], want, atol=1e-9)
    assert est.n_gated == 1
    est.update(base)  # a frame without a registered fix changes nothing
    np.testing.assert_allclose(est.estimate(1.0)[:2], want, atol=1e-9)


def _fly(overrides, offset_ne_m=None):
    from sim.loop import simulate
    from sim.output.run_folder import compute_metrics

    c = build(load_scenario("kestrel_2005_map", overrides), render=True)
    if offset_ne_m is not None:  # the map as claimed, a known offset off the truth (no rotation)
        ortho = ortho_map_of(with_georef_error(c.scene.map(), offset_ne_m, 0.0))
        c.station.registrar.ortho = ortho
    est = c.station.estimators["map_registration"]
    res = simulate(c)
    return compute_metrics(res), est.estimate(res.sim_time_s), c.target_ned_m


@pytest.mark.slow
def test_a_rendered_kestrel_2005_map_run_registers_and_beats_the_thesis_pipeline():
    """60 s, seed 1 (a development seed): about 87 % of the tries register with the dense fallback
    (76 % with SIFT alone; the approach's first seconds fail more), asserted >= 70 %; the registered
    fixes' average ends far under the thesis pipeline, whose GPS error (about 10 m on this seed) no
    averaging removes."""
    m, _, _ = _fly(["duration_s=60"])
    reg = m["registration"]
    assert reg["tried"] >= 45
    assert reg["ok"] + sum(reg["failures"].values()) == reg["tried"]  # every failure counted by reason
    assert reg["ok_share"] >= 0.7, reg
    e = m["estimators"]
    assert e["map_registration"]["final_error_m"] < 2.0
    assert e["map_registration"]["final_error_m"] < e["true_average"]["final_error_m"]


@pytest.mark.slow
def test_a_map_claimed_a_known_offset_away_moves_the_estimate_by_that_offset():
    offset = np.array([4.0, -3.0])
    _, est, truth = _fly(["duration_s=40"], offset)
    got = est[:2] - truth[:2]
    assert np.linalg.norm(got - offset) < 1.0, got  # within the registration's own error (well under a metre)


def test_compare_has_the_map_rows_and_methods_and_keeps_the_other_rows():
    from sim.experiments import compare as C
    from sim.experiments.sweep import scenario_document

    rows = C.select(["thesis_orbit", "kestrel_2005", "kestrel_2005_map"], C.ROWS, "rows")
    methods = C.select(["thesis", "map_registration", "registered_pose"], C.METHODS, "methods")
    cells = {(c.row, c.method): c for c in C.plan_cells(rows, methods)}
    assert [r.render for r in rows] == [False, False, True]
    for row in ("thesis_orbit", "kestrel_2005"):
        assert not cells[(row, "map_registration")].available and not cells[(row, "registered_pose")].available
        assert cells[(row, "all")].available
        assert not any("registered_pose" in o or "map_registration" in o for o in cells[(row, "all")].overrides)
    for m in ("thesis", "map_registration", "registered_pose", "all"):
        assert cells[("kestrel_2005_map", m)].available, m
    jobs, _ = C._flights(
        list(cells.values()), {r.name: scenario_document(r.scenario)[0] for r in rows}, range(1), {}, frozenset({"kestrel_2005_map"})
    )
    assert {j[0]["name"]: len(j) == 6 and j[5] for j in jobs} == {"thesis_orbit": False, "kestrel_2005": False, "kestrel_2005_map": True}


def test_the_default_comparison_leaves_the_rendered_row_and_the_registration_methods_out():
    """A rendered row costs minutes a flight (and the registration methods are n/a elsewhere): they are
    flown when named, so the default 20-seed table keeps its time."""
    from sim.experiments import compare as C

    rows, methods = C.select(None, C.ROWS, "rows"), C.select(None, C.METHODS, "methods")
    assert "kestrel_2005_map" not in {r.name for r in rows} and not any(r.render for r in rows)
    assert not {"map_registration", "registered_pose"} & {m.name for m in methods}
    named = C.select(["kestrel_2005_map"], C.ROWS, "rows")
    assert named[0].render  # named, it is flown


@pytest.mark.parametrize("unregistered", ["telemetry", "drop"])
def test_registered_pose_drops_the_frames_without_one_when_asked(unregistered):
    """registered_pose with ``unregistered: drop``: only frames within hold_s of a registered pose are
    used (the others carry the telemetry pose and its GPS error); with ``telemetry`` they are used too.
    The registrar is a stub that registers every 10th try (at the telemetry pose)."""
    from sim.ground.registrar import RegistrationOutcome
    from sim.loop import simulate

    scn = load_scenario(
        "kestrel_2005_map",
        ["duration_s=12", "logging.recording=false", "localization.registered_pose=true",
         f"localization.registration.unregistered={unregistered}"],
    )  # aligned by hand # fmt: skip
    c = build(scn, render=True)
    real = c.station.registrar
    ok_t: list[float] = []

    class Stub:
        cfg = real.cfg
        tries = 0

        def register(self, frame, tel, pixel):
            self.tries += 1
            if self.tries % 10:
                return RegistrationOutcome("too_few_matches")
            ok_t.append(frame.capture_t_s)
            return RegistrationOutcome("ok", 30, pos_ned_m=np.asarray(tel.pos_ned_m, float), att_rad=np.asarray(tel.att_rad, float))

        def __getattr__(self, name):
            return getattr(real, name)

    assert real.cfg.unregistered == unregistered
    c.station.registrar = Stub()
    res = simulate(c)
    used_t = [float(r["capture_t_s"]) for r in res.samples if r["used"]]
    fresh = [t for t in used_t if any(0.0 <= t - t0 <= real.cfg.hold_s + 1e-9 for t0 in ok_t)]
    assert ok_t and fresh
    if unregistered == "drop":
        assert fresh == used_t  # every used frame had a registered pose
    else:
        assert len(used_t) > len(fresh)  # frames with the telemetry pose were used too
