"""Fault wrappers: scheduled faults happen when scheduled, are counted, and a faulty closed loop still ends well."""

from __future__ import annotations

import itertools
import math
from types import SimpleNamespace

import numpy as np
import pytest
from pydantic import ValidationError

from sim.config.faults_spec import FaultsSpec
from sim.config.scenario import load_scenario
from sim.sensors.base import Frame
from sim.sensors.faults import (
    FaultyDetector,
    FaultyLink,
    GimbalLimit,
    GpsOutage,
    GpsOutageTelemetry,
)
from sim.sensors.telemetry import TelemetryConfig, TelemetryModel
from sim.sensors.video_link import VideoLink
from sim.world import frozen_config


def _frame(t, px=(320.0, 240.0)):
    return Frame(t, None, None if px is None else np.array(px), np.zeros(3), np.eye(3))


class _Always:
    def detect(self, frame, prior_xy=None):
        return frame.pixel_xy


def test_detector_drop_window_and_probabilities():
    det = FaultyDetector(_Always(), np.random.default_rng(1), width_px=640, height_px=480, drop_windows=[(2.0, 1.0)])
    out = [(0.2 * k, det.detect(_frame(0.2 * k))) for k in range(25)]  # 5 Hz for 5 s
    missing = [round(t, 6) for t, px in out if px is None]
    assert missing == [2.0, 2.2, 2.4, 2.6, 2.8]
    assert det.counts == {"detection_drop_windows": 1, "frames_dropped_out": 5, "detections_dropped": 5}
    assert [round(e[0], 6) for e in det.drain_events()] == [2.0, 3.0] and det.events == []

    det = FaultyDetector(
        _Always(), np.random.default_rng(2), width_px=640, height_px=480, drop_probability=0.3, false_blob_probability=0.05
    )
    px = [det.detect(_frame(0.2 * k)) for k in range(20000)]
    c = det.counts
    assert c["frames_dropped_out"] / 20000 == pytest.approx(0.3, abs=0.015)
    assert c["false_blobs"] / 20000 == pytest.approx(0.7 * 0.05, abs=0.005)
    false = [p for p in px if p is not None and not np.array_equal(p, (320.0, 240.0))]
    assert len(false) == c["false_blobs"]
    f = np.array(false)
    assert f.min() >= 0 and f[:, 0].max() <= 639 and f[:, 1].max() <= 479 and f[:, 0].std() > 150


def test_link_loses_duplicates_and_drops_when_drawn_and_in_windows():
    link = FaultyLink(
        VideoLink(0.0, False, 10.0),
        np.random.default_rng(3),
        lost_probability=0.1,
        duplicated_probability=0.1,
        frame_drop_probability=0.2,
        frame_drop_windows=[(10.0, 2.0)],
    )
    delivered = []
    link.inner.telemetry = lambda r, _orig=link.inner.telemetry: (delivered.append(r), _orig(r))
    arrived = []
    for k in range(2000):  # telemetry 10 Hz, frames 5 Hz
        t = 0.1 * k
        link.telemetry(SimpleNamespace(t_s=t))
        if k % 2 == 0:
            link.send(_frame(t))
        arrived += [f.capture_t_s for f, _ in link.arrivals(t)]
    c = link.counts
    assert delivered[0].t_s == 0.0  # the first record always arrives
    assert len(delivered) == 2000 - c["telemetry_lost"]
    assert c["telemetry_lost"] / 2000 == pytest.approx(0.1, abs=0.03)
    assert c["telemetry_duplicated"] / 2000 == pytest.approx(0.1, abs=0.03)
    assert sum(1 for a, b in itertools.pairwise(delivered) if a is b) == c["telemetry_duplicated"]
    assert not [t for t in arrived if 10.0 - 1e-9 <= t < 12.0 - 1e-9]  # window: every frame dropped
    assert len(arrived) == 1000 - c["frames_dropped"]
    assert (c["frames_dropped"] - 10) / 990 == pytest.approx(0.2, abs=0.04)
    assert c["frame_drop_windows"] == 1 and [round(e[0], 6) for e in link.drain_events()] == [10.0, 12.0]
    assert link.latency_s == 0.0  # other attributes pass through


def test_gimbal_limit_clamps_only_inside_its_window():
    sent = []
    g = GimbalLimit(
        lambda t, cmd: sent.append((t, np.degrees(cmd))), windows=[(5.0, 5.0)], az_limits_deg=(-30.0, 30.0), el_limits_deg=(20.0, 20.0)
    )
    for t in (0.0, 4.9, 5.0, 7.0, 9.9, 10.0):
        g(t, np.radians([90.0, 60.0]))
    assert [tuple(np.round(c, 6)) for _, c in sent] == [(90, 60), (90, 60), (30, 20), (30, 20), (30, 20), (90, 60)]
    assert g.counts == {"gimbal_limit_windows": 1, "gimbal_commands_clamped": 3}


def _moving(t, v_east):
    east = 13.0 * min(t, 8.0) + v_east * max(t - 8.0, 0.0)
    return SimpleNamespace(
        t_s=t,
        pos_ned_m=np.array([0.0, east, -60.0]),
        vel_ned_mps=np.array([0.0, 13.0 if t < 8 else v_east, 0.0]),
        euler_rad=np.zeros(3),
        omega_body_rps=np.zeros(3),
        accel_body_mps2=np.array([0, 0, -9.80665]),
    )


def test_gps_outage_wrapper_dead_reckons_todays_model():
    cfg = load_scenario("ideal").telemetry.model_copy(update={"heading_source": "gps_course"})
    inner = TelemetryModel(frozen_config(TelemetryConfig, cfg), np.random.default_rng(0))
    out = GpsOutage([(5.0, 10.0)])
    tel = GpsOutageTelemetry(inner, out)
    rows = [(0.1 * k, tel.sample(_moving(0.1 * k, 5.0), (0, 0))) for k in range(200)]
    for t, r in rows:
        truth = _moving(t, 5.0).pos_ned_m[1]
        if 5.0 <= t < 15.0 - 1e-9:
            assert r.pos_ned_m[1] == pytest.approx(13.0 * t, abs=1e-6)  # last good + 13 m/s * dt
            assert r.att_rad[2] == pytest.approx(math.pi / 2, abs=1e-9)  # course held (no yaw rate)
        else:
            assert r.pos_ned_m[1] == pytest.approx(truth, abs=1e-6)
    # ideal.yaml's GPS gives 5 fixes a second: 50 lost in the 10 s outage
    assert out.counts == {"gps_outage_windows": 1, "gps_fixes_lost": 50, "gps_dead_reckoned_records": 100}
    assert out.max_dead_reckoning_error_m == pytest.approx(13 * 14.9 - (104 + 5 * 6.9), abs=1e-6)


def test_faults_spec_limits_and_default_off():
    assert not FaultsSpec().any
    with pytest.raises(ValidationError):
        FaultsSpec(detection={"drop_probability_per_frame": 1.5})
    with pytest.raises(ValidationError):
        FaultsSpec(telemetry_link={"lost_probability_per_record": 0.6, "duplicated_probability_per_record": 0.6})
    with pytest.raises(ValidationError):
        FaultsSpec(gps={"outage_windows_s": [{"start_s": 1.0, "duration_s": 0.0}]})
    with pytest.raises(ValidationError):
        FaultsSpec(gimbal={"el_limits_deg": [30.0, 20.0]})


FAULTS = FaultsSpec(
    detection={"drop_probability_per_frame": 0.3, "false_blob_probability_per_frame": 0.05},
    gps={"outage_windows_s": [{"start_s": 20.0, "duration_s": 10.0}]},
    telemetry_link={"lost_probability_per_record": 0.1, "duplicated_probability_per_record": 0.05},
    video_link={"frame_drop_probability_per_frame": 0.2},
    gimbal={"limit_windows_s": [{"start_s": 35.0, "duration_s": 3.0}], "el_limits_deg": [10.0, 10.0]},
)


def _faulty(model: str, duration_s: float = 50.0):
    """thesis_orbit with FAULTS and ``telemetry.model`` ``model``, built (sim.world wraps as it builds)."""
    from sim.world import build

    scn = load_scenario("thesis_orbit", [f"duration_s={duration_s:g}", f"telemetry.model={model}"])
    return build(scn.model_copy(update={"faults": FAULTS}), render=False)


def test_build_wraps_each_part_before_it_is_built_in():
    from sim.sensors.sensor_telemetry import SensorTelemetry
    from sim.world import build

    c = _faulty("table_4_1")
    assert isinstance(c.station.detector, FaultyDetector) and isinstance(c.station.command_gimbal, GimbalLimit)
    assert isinstance(c.telemetry, GpsOutageTelemetry) and isinstance(c.link, FaultyLink)
    assert [f.name for f in c.faults.faults] == ["detection", "gimbal", "gps", "link"]  # the FaultSet's order
    assert c.telemetry.outage is c.faults.faults[2]
    c.close()
    c = _faulty("sensors", 10.0)  # a model with built-in outages gets its GpsOutage when it is made
    assert isinstance(c.telemetry, SensorTelemetry) and c.telemetry.gps_outage is c.faults.faults[2]
    c.close()
    c = build(load_scenario("thesis_orbit", ["duration_s=10"]), render=False)
    assert c.faults is None and not isinstance(c.link, FaultyLink) and not isinstance(c.station.command_gimbal, GimbalLimit)
    c.close()


@pytest.mark.parametrize("model", ["table_4_1", "process", "sensors"])
def test_faulty_closed_loop_ends_with_finite_figures(model):
    from sim.loop import simulate

    c = _faulty(model)  # the loop calls a sensors model's step(state) every FDM step
    faults = c.faults
    res = simulate(c)
    counts = faults.counts
    for key in (
        "frames_dropped_out",
        "false_blobs",
        "gps_fixes_lost",
        "gps_dead_reckoned_records",
        "telemetry_lost",
        "telemetry_duplicated",
        "frames_dropped",
        "gimbal_commands_clamped",
    ):
        assert counts.get(key, 0) > 0, key
    assert counts["gps_fixes_lost"] == 10 and counts["gps_dead_reckoned_records"] == 100
    assert res.frames == 250 and res.termination == "duration"
    assert 0.1 < counts["frames_dropped"] / res.frames < 0.3
    events = [e for e in res.events if e[1].startswith("fault")]  # the loop drained them into the run's events
    assert res.faults["counts"] == counts  # and summarised them for metrics.json
    starts = {e[1].split(" window")[0]: e[0] for e in events if e[1].endswith("started")}
    # logged at the first record (10 Hz) / gimbal command (per frame, 5 Hz) inside the window
    assert 20.0 <= starts["fault: gps_outage"] <= 20.1 and 35.0 <= starts["fault: gimbal_limit"] <= 35.2
    assert any("GPS back" in e[1] and abs(e[0] - 30.0) < 0.11 for e in events)
    last = res.samples[-1]
    for name in res.estimator_names:
        assert math.isfinite(last[f"{name}_err_m"]), name
    # the estimators did not diverge; the sensor model's GPS Gauss-Markov error (4.9 m per axis) and
    # baro drift alone leave 14.2 m in this run without faults (18.1 m with them)
    assert last["true_average_err_m"] < (40.0 if model == "sensors" else 20.0)
    # constant-velocity dead reckoning on a 50 m orbit (~0.26 rad/s): the straight line leaves the
    # circle, ~140 m off after 10 s; the estimators survive it
    assert 20.0 < faults.summary()["max_dead_reckoning_error_m"] < 250.0
