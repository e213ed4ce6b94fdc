"""Registration on relief in the closed loop (issue #24; docs/registration.md): hilly_map, the
registrar's pose gate, the map_registration estimator's median gate, the compare row and method."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from localization.estimators.base import make_estimator
from localization.geometry import CameraIntrinsics, MountGeometry
from localization.registration import OrthoMap
from localization.terrain import HeightGrid
from sim.config.scenario import load_scenario
from sim.ground.registrar import MapRegistrar, RegistrarConfig

from registration_obs import base_observation


def _feed(est, base, fixes):
    for ne in fixes:
        est.update(dataclasses.replace(base, registered_ne_m=np.array(ne, float), registered_cov_m2=np.eye(2) * 0.5**2))


def test_the_median_gate_is_not_locked_by_a_wrong_first_fix():
    """A fix 12 m off comes first, then nine good ones scattered 0.3 m about (1, 2). The running-mean
    gate (the default) takes the first three, then gates every good fix against their biased
    average; the median gate leaves the wrong one alone and ends at the good fixes' mean."""
    rng = np.random.default_rng(3)
    good = np.array([1.0, 2.0]) + rng.normal(0.0, 0.3, (9, 2))
    fixes = [np.array([13.0, 2.0])] + list(good)
    base = base_observation()
    mean_gate = make_estimator("map_registration")
    median_gate = make_estimator("map_registration", {"gate_center": "median"})
    _feed(mean_gate, base, fixes)
    _feed(median_gate, base, fixes)
    # the three accepted first include the wrong fix: their mean is ~4 m off, every later good fix is > 5 sigma away
    assert mean_gate.n_gated == 7
    assert np.linalg.norm(mean_gate.estimate(1.0)[:2] - [1.0, 2.0]) > 2.0
    # the median gate: the wrong fix was taken while there were no others to judge it by (the first
    # min_fixes + 1), the rest judged against the running median
    w = 1.0 / (0.5**2 + 0.1**2)
    want = (fixes[0] * w + good.sum(0) * w) / (10 * w)
    assert median_gate.n_gated == 0
    np.testing.assert_allclose(median_gate.estimate(1.0)[:2], want, atol=1e-9)
    # a wrong fix later is gated
    _feed(median_gate, base, [np.array([9.0, -6.0])])
    assert median_gate.n_gated == 1
    np.testing.assert_allclose(median_gate.estimate(1.0)[:2], want, atol=1e-9)


def test_gate_center_is_checked():
    with pytest.raises(ValueError, match="gate_center"):
        make_estimator("map_registration", {"gate_center": "mode"})


def test_the_registrar_rejects_a_pose_far_from_the_telemetry():
    """pose_gate_sigma 3 with sigmas 6 m, 4 m, 4 deg: 18 m per horizontal axis, 12 m down, 12 deg per angle."""
    o = OrthoMap(np.zeros((8, 8, 3), np.uint8), 0.3, (0.0, 0.0))
    r = MapRegistrar(RegistrarConfig(pose_gate_sigma=3.0), o, CameraIntrinsics(), MountGeometry())
    pos, att = np.array([10.0, 20.0, -60.0]), np.deg2rad([5.0, 2.0, 179.0])
    assert not r._off_prior(pos, att, pos + [17.9, -17.9, 11.9], att + np.deg2rad([11.9, -11.9, 11.9]))
    assert r._off_prior(pos, att, pos + [18.1, 0.0, 0.0], att)
    assert r._off_prior(pos, att, pos + [0.0, 0.0, -12.1], att)
    assert r._off_prior(pos, att, pos, att + np.deg2rad([0.0, 12.1, 0.0]))
    # the heading wraps: 179 deg -> -170 deg is 11 deg
    assert not r._off_prior(pos, att, pos, np.array([att[0], att[1], math.radians(-170.0)]))
    assert not r.relief  # no DEM
    flat = OrthoMap(np.zeros((8, 8, 3), np.uint8), 0.3, (0.0, 0.0), HeightGrid.from_flat((-5.0, 5.0, -5.0, 5.0), 1.0, height_m=3.0))
    assert not MapRegistrar(RegistrarConfig(), flat, CameraIntrinsics(), MountGeometry()).relief  # a flat DEM: the planar path


def test_hilly_map_is_hilly_with_the_map_and_relief_settings():
    s = load_scenario("hilly_map")
    h = load_scenario("hilly")
    assert s.scene == h.scene and s.telemetry == h.telemetry and s.duration_s == 240
    r = s.localization.registration
    assert r.enabled and r.fallback == "dense" and r.pose_gate_sigma == 3.0
    assert (r.dense_patches, r.dense_min_patch_px) == (80, 16)
    assert (r.dense_turn_deg, r.dense_scale_max, r.dense_candidates) == (12.0, 1.23, 10)
    assert {e.name: e.params for e in s.estimators}["map_registration"] == {"gate_center": "median"}


def test_compare_has_the_hilly_map_row_and_the_registered_pose_terrain_method():
    from sim.experiments import compare as C

    rows = C.select(["hilly", "hilly_map"], C.ROWS, "rows")
    methods = C.select(["thesis", "map_registration", "registered_pose_terrain", "registered_pose_terrain_drop"], C.METHODS, "methods")
    cells = {(c.row, c.method): c for c in C.plan_cells(rows, methods)}
    assert [r.render for r in rows] == [False, True]
    assert not cells[("hilly", "registered_pose_terrain")].available
    assert cells[("hilly_map", "registered_pose_terrain")].available
    assert cells[("hilly_map", "registered_pose_terrain")].overrides == ("localization.registered_pose=true", "localization.ground=terrain")
    assert not cells[("hilly", "registered_pose_terrain_drop")].available
    assert cells[("hilly_map", "registered_pose_terrain_drop")].overrides[-1] == "localization.registration.unregistered=drop"
    # the row's own map_registration entry (its median gate) is what the method flies
    assert "gate_center" in cells[("hilly_map", "map_registration")].overrides[0]
    defaults = C.select(None, C.ROWS, "rows"), C.select(None, C.METHODS, "methods")
    assert "hilly_map" not in {r.name for r in defaults[0]}
    assert not {"registered_pose_terrain", "registered_pose_terrain_drop"} & {m.name for m in defaults[1]}


@pytest.mark.slow
def test_a_rendered_hilly_map_run_registers_on_relief_and_the_registered_pose_beats_the_telemetry():
    """60 s of hilly_map, seed 3 (a development seed), registered_pose + terrain: every registered
    pose's position is compared with the aircraft's true one at the frame's capture, and so is the
    telemetry's that it replaced. The registered poses' median horizontal error is under half the
    telemetry's (whose GPS noise is 2.5 m per axis), and the registered target fixes (the PnP pose's
    ray met with the DEM) end under 2 m."""
    import sim.ground.registrar as R
    from sim.loop import simulate
    from sim.output.run_folder import compute_metrics
    from sim.world import build

    c = build(load_scenario("hilly_map", ["duration_s=60", "seed=3", "logging.recording=false"]), render=True)
    log = []
    reg = c.station.registrar
    orig = reg.register

    def spy(frame, tel, pixel):
        out = orig(frame, tel, pixel)
        if out is not None and out.ok:
            log.append((round(frame.capture_t_s, 6), np.asarray(out.pos_ned_m, float), np.asarray(tel.pos_ned_m, float)))
        return out

    reg.register = spy
    assert isinstance(reg, R.MapRegistrar) and reg.relief
    res = simulate(c)
    m = compute_metrics(res)
    truth = {round(float(r["capture_t_s"]), 6): np.array([r["true_uav_north_m"], r["true_uav_east_m"]], float) for r in res.samples}
    pairs = [(np.linalg.norm(p[:2] - truth[t]), np.linalg.norm(q[:2] - truth[t])) for t, p, q in log if t in truth]
    assert len(pairs) >= 10, m["registration"]
    e_reg, e_tel = np.median(np.array(pairs), axis=0)
    assert e_reg < 0.5 * e_tel, (e_reg, e_tel)
    assert m["estimators"]["map_registration"]["final_error_m"] < 2.0
