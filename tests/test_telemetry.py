"""Telemetry error model and the gimbal tracker."""

import math
from dataclasses import dataclass

import numpy as np
import pytest

from localization.geometry import CameraIntrinsics, project, wrap_pi
from sim.config.scenario import TelemetrySpec, TrackerSpec, load_scenario
from sim.ground.tracker import GimbalTracker, pixel_to_gimbal_angles
from sim.sensors.telemetry import TelemetryConfig, TelemetryModel
from sim.world import frozen_config


@dataclass(frozen=True)
class _State:
    t_s: float
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    euler_rad: np.ndarray
    omega_body_rps: np.ndarray


def _model(spec: TelemetrySpec, rng) -> TelemetryModel:
    """The Table 4.1 model of a scenario ``telemetry`` section (as sim.world builds it)."""
    return TelemetryModel(frozen_config(TelemetryConfig, spec), rng)


def _straight(t, v=(13.0, 0.0, 0.0), yaw=0.0):
    v = np.asarray(v)
    return _State(t, np.array([0.0, 0.0, -60.0]) + v * t, v, np.array([0.0, 0.0, yaw]), np.zeros(3))


def test_perfect_telemetry_is_truth():
    tm = _model(TelemetrySpec(heading_source="true"), np.random.default_rng(0))
    s = _straight(2.3, yaw=0.4)
    rec = tm.sample(s, [1.0, 0.5])
    np.testing.assert_allclose(rec.pos_ned_m, s.pos_ned_m, atol=1e-12)
    np.testing.assert_allclose(rec.att_rad, s.euler_rad, atol=1e-12)
    np.testing.assert_allclose(rec.gimbal_rad, [1.0, 0.5])


def test_first_order_prediction_between_fixes_is_exact_for_straight_flight():
    cfg = TelemetrySpec.model_validate({"gps": {"rate_hz": 1.0}, "heading_source": "gps_course"})
    tm = _model(cfg, np.random.default_rng(0))
    v = np.array([9.0, 5.0, 0.0])
    for t in np.arange(0.0, 3.0, 0.1):
        rec = tm.sample(_straight(t, v), [0, 0])
        np.testing.assert_allclose(rec.pos_ned_m[:2], (_straight(t, v).pos_ned_m)[:2], atol=1e-9)
        assert rec.att_rad[2] == pytest.approx(math.atan2(5.0, 9.0))  # ground course, not yaw


def test_gps_course_heading_is_wrong_by_the_crab_angle():
    # Flying north with yaw crabbed 10 deg into a west wind: GPS course reads 0, truth is -10 deg.
    cfg = TelemetrySpec(heading_source="gps_course")
    tm = _model(cfg, np.random.default_rng(0))
    s = _State(0.0, np.array([0.0, 0, -60]), np.array([13.0, 0, 0]), np.radians([0, 0, -10.0]), np.zeros(3))
    rec = tm.sample(s, [0, 0])
    assert math.degrees(rec.att_rad[2] - s.euler_rad[2]) == pytest.approx(10.0)


def test_noise_and_bias_statistics_match_configuration():
    cfg = load_scenario("thesis_orbit").telemetry
    biases, errs = [], []
    for seed in range(300):
        tm = _model(cfg.model_copy(update={"heading_source": "ahrs"}), np.random.default_rng(seed))
        biases.append(tm.att_bias_static_rad[0])
        rec = tm.sample(_straight(0.0), [0, 0])
        errs.append(rec.att_rad[0])
    total = math.radians(math.hypot(cfg.attitude.static_deg.noise_sigma, cfg.attitude.static_deg.bias_sigma))
    assert np.std(biases) == pytest.approx(math.radians(cfg.attitude.static_deg.bias_sigma), rel=0.15)
    assert np.std(errs) == pytest.approx(total, rel=0.15)


def test_same_seed_same_numbers():
    cfg = load_scenario("thesis_orbit").telemetry
    a = [_model(cfg, np.random.default_rng(5)).sample(_straight(t), [0, 0]).pos_ned_m for t in (0, 1)]
    b = [_model(cfg, np.random.default_rng(5)).sample(_straight(t), [0, 0]).pos_ned_m for t in (0, 1)]
    np.testing.assert_array_equal(a, b)


def test_dynamic_attitude_model_in_fast_roll():
    tm = _model(load_scenario("thesis_orbit").telemetry, np.random.default_rng(0))
    s = _State(0.0, np.zeros(3), np.array([13.0, 0, 0]), np.zeros(3), np.array([math.radians(40), 0, 0]))
    assert tm.sample(s, [0, 0]).dynamic
    assert not tm.sample(_straight(0.1), [0, 0]).dynamic


def test_pixel_to_gimbal_angles_centres_the_target():
    k = CameraIntrinsics()
    rng = np.random.default_rng(1)
    for _ in range(50):
        gim = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(0.2, 1.4)])
        tgt = np.array([rng.uniform(-30, 30), rng.uniform(-30, 30), 0.0])
        pose = (np.array([0, 0, -60.0]), np.zeros(3))
        px = project(tgt, pose[0], pose[1], gim, k)
        if not px.in_image[0]:
            continue
        new = pixel_to_gimbal_angles(px.pixel_xy[0], gim, k)
        np.testing.assert_allclose(project(tgt, pose[0], pose[1], new, k).pixel_xy[0], [320, 240], atol=1e-6)


def test_the_trackers_float_ray_is_the_numpy_chain():
    """pixel_to_gimbal_angles in floats against the numpy chain it writes out (R_b^g^T R_g^c^T C^-1),
    and on_detection's servo step against its array form, to 1e-15 rad."""
    from localization.geometry import R_CAM_FROM_GIMBAL, R_gimbal_from_body, wrap_pi

    k = CameraIntrinsics(fx_px=480.0, fy_px=520.0, ox_px=310.0, oy_px=250.0)
    rng = np.random.default_rng(5)
    tr = GimbalTracker(TrackerSpec(), k)
    for _ in range(500):
        gim = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-0.3, 1.5)])
        x, y = rng.uniform(0, 640), rng.uniform(0, 480)
        ray_c = np.array([-(y - k.oy_px) / k.fy_px, (x - k.ox_px) / k.fx_px, 1.0])
        ray_b = R_gimbal_from_body(gim[0], gim[1])[0].T @ (R_CAM_FROM_GIMBAL.T @ ray_c)
        want = np.array([math.atan2(ray_b[1], ray_b[0]), math.atan2(ray_b[2], math.hypot(ray_b[0], ray_b[1]))])
        np.testing.assert_allclose(pixel_to_gimbal_angles([x, y], gim, k), want, rtol=0, atol=1e-15)
        before = tr.command_rad.copy()
        step = before + tr.cfg.gain * wrap_pi(pixel_to_gimbal_angles([x, y], before, k) - before)
        step[0] = wrap_pi(float(step[0]))
        np.testing.assert_allclose(tr.on_detection(0.0, [x, y]), step, rtol=0, atol=1e-15)


def test_tracker_states_lost_then_search():
    tr = GimbalTracker(TrackerSpec(lost_timeout_s=2.0), CameraIntrinsics())
    assert tr.state == "searching"
    tr.on_detection(0.0, [330.0, 250.0])
    assert tr.state == "tracking"

    class Tel:
        pos_ned_m = np.array([0.0, 0.0, -60.0])
        att_rad = np.zeros(3)

    cmd = tr.on_miss(1.0, Tel(), np.array([0.0, 50.0, 0.0]))
    assert tr.state == "lost"
    assert math.degrees(cmd[0]) == pytest.approx(90.0) and math.degrees(cmd[1]) == pytest.approx(50.19, abs=0.01)
    cmd = tr.on_miss(3.5, Tel(), np.array([0.0, 50.0, 0.0]))
    assert tr.state == "searching"
    # with an estimate the search scans the azimuth around it: +-15 deg over 6 s
    scan = 15.0 * math.sin(2 * math.pi * 3.5 / 6.0)
    np.testing.assert_allclose(np.degrees(cmd), [90.0 + scan, 50.194], atol=1e-3)
    # with nothing known it holds the fixed search pointing
    np.testing.assert_allclose(np.degrees(tr.on_miss(4.0)), [0.0, 60.0])
    assert [e.to_state for e in tr.events] == ["tracking", "lost", "searching"]


@pytest.mark.parametrize("source, predict", [("gps_course", True), ("gps_course", False), ("true", True), ("ahrs", True)])
def test_a_records_float_arithmetic_is_the_array_arithmetic_to_the_bit(source, predict):
    """TelemetryModel.sample works in floats; the numpy arithmetic on (2,) and (3,) arrays it writes
    out, from the same draws (a copy of the generator), gives the same doubles, fixes and turns included."""
    spec = TelemetrySpec.model_validate(
        {
            "heading_source": source,
            "gps": {"rate_hz": 2.0, "predict": predict, "horizontal_m": {"noise_sigma": 2.5, "bias_sigma": 1.0}},
            "baro_altitude_m": {"noise_sigma": 2.0, "bias_sigma": 3.0},
            "attitude": {"static_deg": {"noise_sigma": 1.5, "bias_sigma": 2.0}, "dynamic_deg": {"noise_sigma": 3.0, "bias_sigma": 4.0}},
        }
    )
    tm = _model(spec, np.random.default_rng(3))
    rng = np.random.default_rng(9)
    for k in range(60):
        t = 0.1 * k
        euler = np.array([0.6 * math.sin(t), 0.1 * math.cos(t), 3.0 * math.sin(0.3 * t)])
        s = _State(t, rng.normal(0, 50, 3), rng.normal(0, 10, 3), euler, rng.normal(0, 0.5, 3))
        twin = np.random.default_rng()
        twin.bit_generator.state = tm.rng.bit_generator.state
        fix_due = tm._fix_t_s is None or t - tm._fix_t_s >= 1.0 / tm.cfg.gps.rate_hz - 1e-9
        if fix_due:
            twin.normal(0.0, tm.cfg.gps.horizontal_m.noise_sigma, 2)  # the fix's draw (its value is the model's)
        rec = tm.sample(s, [0.3, 0.7])
        dt = t - tm._fix_t_s
        ne = tm._fix_ne_m + tm._fix_vel_ne_mps * dt if predict else tm._fix_ne_m.copy()
        altitude = -float(s.pos_ned_m[2]) + tm.baro_bias_m + float(twin.normal(0.0, tm.cfg.baro_altitude_m.noise_sigma))
        a = tm.cfg.attitude
        src, bias = (a.dynamic_deg, tm.att_bias_dynamic_rad) if rec.dynamic else (a.static_deg, tm.att_bias_static_rad)
        att_err = bias + twin.normal(0.0, src.noise_sigma, 3) * (math.pi / 180.0)
        heading = {"gps_course": rec.course_rad, "true": euler[2], "ahrs": euler[2] + att_err[2]}[source]
        assert rec.pos_ned_m.tobytes() == np.array([ne[0], ne[1], -altitude]).tobytes()
        want_att = np.array([euler[0] + att_err[0], euler[1] + att_err[1], wrap_pi(float(heading))])
        assert rec.att_rad.tobytes() == want_att.tobytes()
