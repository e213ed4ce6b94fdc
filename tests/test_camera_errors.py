"""Camera, mount and clock errors (camera.calibration_error, camera.distortion,
gimbal.mount_misalignment_deg, telemetry.clock): each moves the estimate as the geometry predicts."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from localization.geometry import CameraIntrinsics, MountGeometry, R_body_from_vehicle, geolocate, project
from sim.config.camera_error_spec import ClockSpec, DistortionSpec
from sim.config.scenario import load_scenario
from sim.ground.station import GroundStation
from sim.sensors.analytic_camera import AnalyticCamera
from sim.sensors.base import Frame
from sim.sensors.camera_errors import (
    CalibrationErrorConfig,
    ClockConfig,
    DistortionConfig,
    FrameClock,
    believed_intrinsics,
    misaligned_attitude,
    station_undistorter,
)
from sim.sensors.telemetry import TelemetryRecord
from sim.sensors.video_link import VideoLink
from sim.world import _camera_errors, frozen_config, intrinsics_of, video_link_config_of

H_M = 60.0
NADIR = np.array([0.0, math.pi / 2])  # az 0, el 90 deg: looking straight down from a level UAV
POS = np.array([0.0, 0.0, -H_M])


def _state(att=(0.0, 0.0, 0.0)):
    return SimpleNamespace(pos_ned_m=POS, euler_rad=np.asarray(att, float))


def test_distorted_then_undistorted_pixel_returns_through_the_station_path():
    scn = load_scenario("thesis_orbit", ["camera.distortion.lens_k1_k2_p1_p2_k3=[-0.25,0.08,0.001,-0.001,0.0]"])
    err = _camera_errors(scn, intrinsics_of(scn))
    assert err["undistort"] is not None and err["maps"] is not None and err["believed"] == intrinsics_of(scn)
    u, v = np.meshgrid(np.linspace(5, 634, 12), np.linspace(5, 474, 9))
    ideal = np.stack([u.ravel(), v.ravel()], axis=1)
    distorted = err["distorter"](ideal)
    assert np.max(np.linalg.norm(distorted - ideal, axis=1)) > 20.0  # the lens does move the corners
    # the station's own path: GroundStation._detect undistorts what the detector returns
    back = []
    for px in distorted:
        stub = SimpleNamespace(
            detector=SimpleNamespace(detect=lambda f, p, px=px: px.copy()), prior_px=None, sw=None, undistort=err["undistort"]
        )
        back.append(GroundStation._detect(stub, Frame(0.0, None, px, POS, np.eye(3))))
    assert np.max(np.linalg.norm(np.array(back) - ideal, axis=1)) < 0.05


def test_no_distortion_means_no_undistortion_and_believed_coefficients_default_to_the_lens():
    assert station_undistorter(CameraIntrinsics(), frozen_config(DistortionConfig, DistortionSpec())) is None
    d = frozen_config(DistortionConfig, DistortionSpec(lens_k1_k2_p1_p2_k3=(-0.1, 0, 0, 0, 0)))
    assert d.believed == d.lens == (-0.1, 0, 0, 0, 0)
    spec = DistortionSpec(lens_k1_k2_p1_p2_k3=(-0.1, 0, 0, 0, 0), calibrated_k1_k2_p1_p2_k3=(0, 0, 0, 0, 0))
    ignored = frozen_config(DistortionConfig, spec)
    assert (ignored.lens, ignored.believed) == (spec.lens, spec.believed) and ignored.lens_distorts
    assert station_undistorter(CameraIntrinsics(), ignored) is None  # the thesis: distortion ignored


def test_misaligned_attitude_composes_the_rotations():
    e, mis = np.radians([20.0, 5.0, 130.0]), np.radians([1.0, -2.0, 1.5])
    got = misaligned_attitude(e, mis)
    want = R_body_from_vehicle(*mis)[0] @ R_body_from_vehicle(*e)[0]
    np.testing.assert_allclose(R_body_from_vehicle(*got)[0], want, atol=1e-12)
    assert misaligned_attitude(e, np.zeros(3)) is not None and np.array_equal(misaligned_attitude(e, np.zeros(3)), e)


@pytest.mark.parametrize("pitch_deg", [1.0, -2.0])
def test_mount_pitch_misalignment_shifts_a_nadir_ground_point_by_h_tan(pitch_deg):
    intr, mis = CameraIntrinsics(), np.radians([0.0, pitch_deg, 0.0])
    # the target where the TRUE (misaligned) optical axis meets the ground: geolocate with the rotated attitude
    target = geolocate(np.array([intr.ox_px, intr.oy_px]), POS, misaligned_attitude(np.zeros(3), mis), NADIR, intr).target_ned_m[0]
    cam = AnalyticCamera(target, 2.0, intr, MountGeometry(), 0.0, np.random.default_rng(0), misalignment_rad=mis)
    frame = cam.capture(0.0, _state(), NADIR)
    np.testing.assert_allclose(frame.pixel_xy, [intr.ox_px, intr.oy_px], atol=1e-9)  # it sees it on its axis
    est = geolocate(frame.pixel_xy, POS, np.zeros(3), NADIR, intr).target_ned_m[0]  # the station: no misalignment
    shift = target[:2] - est[:2]
    assert abs(np.hypot(*shift) - H_M * math.tan(math.radians(abs(pitch_deg)))) < 1e-6
    assert abs(shift[1]) < 1e-9 and math.copysign(1, shift[0]) == math.copysign(1, pitch_deg)  # nose up: ahead
    # without the misalignment the camera would put it off-centre by f tan(angle), to first order
    off = AnalyticCamera(target, 2.0, intr, MountGeometry(), 0.0, np.random.default_rng(0)).capture(0.0, _state(), NADIR)
    assert abs(np.hypot(*(off.pixel_xy - [intr.ox_px, intr.oy_px])) - intr.fx_px * math.tan(math.radians(abs(pitch_deg)))) < 0.05


def test_focal_length_error_scales_the_off_centre_ground_offset():
    true = CameraIntrinsics()
    believed = believed_intrinsics(true, CalibrationErrorConfig(fx_px=25.0, fy_px=25.0))  # 5 % long
    assert believed.fx_px == 525.0 and believed.ox_px == true.ox_px
    below = POS.copy()
    below[2] = 0.0
    for offset_ne in ([12.0, 0.0], [0.0, -9.0], [7.0, 5.0]):
        target = below + np.array([*offset_ne, 0.0])
        px = project(target, POS, np.zeros(3), NADIR, true).pixel_xy[0]
        est = geolocate(px, POS, np.zeros(3), NADIR, believed).target_ned_m[0]
        np.testing.assert_allclose(est[:2] - below[:2], np.array(offset_ne) * true.fx_px / believed.fx_px, atol=1e-9)


def test_principal_point_error_shifts_the_nadir_point_by_h_times_offset_over_f():
    true = CameraIntrinsics()
    believed = believed_intrinsics(true, CalibrationErrorConfig(ox_px=10.0))
    est = geolocate(np.array([true.ox_px, true.oy_px]), POS, np.zeros(3), NADIR, believed).target_ned_m[0]
    assert abs(np.hypot(*est[:2]) - H_M * 10.0 / 500.0) < 1e-9


def _tel(t):
    return TelemetryRecord(t, POS, np.zeros(3), NADIR, 0.0, False)


@pytest.mark.parametrize("offset_s", [0.3, -0.2])
def test_clock_offset_shifts_compensated_pairing_and_not_arrival(offset_s):
    link = VideoLink(0.5, True, 10.0, FrameClock(offset_s))
    for k in range(31):  # telemetry 0.0 .. 3.0 s
        link.telemetry(_tel(0.1 * k))
    link.send(Frame(2.0, None, None, POS, np.eye(3)))
    assert link.arrivals(2.49) == []  # arrival is physical: capture + latency
    [(frame, tel)] = link.arrivals(2.5)
    assert frame.capture_t_s == pytest.approx(2.0 + offset_s)
    assert tel.t_s == pytest.approx(2.0 + offset_s)  # paired with the record nearest the STAMPED time
    plain = VideoLink(0.5, True, 10.0)
    for k in range(31):
        plain.telemetry(_tel(0.1 * k))
    plain.send(Frame(2.0, None, None, POS, np.eye(3)))
    assert plain.arrivals(2.5)[0][1].t_s == pytest.approx(2.0)


def test_clock_jitter_has_its_sigma_and_off_is_none():
    assert FrameClock.from_config(frozen_config(ClockConfig, ClockSpec()), None) is None
    c = FrameClock.from_config(frozen_config(ClockConfig, ClockSpec(offset_s=0.05, jitter_sigma_s=0.01)), np.random.default_rng(3))
    s = np.array([c.stamp(1.0) for _ in range(4000)]) - 1.0
    assert abs(s.mean() - 0.05) < 1e-3 and abs(s.std() - 0.01) < 1e-3


def test_errors_off_by_default():
    scn = load_scenario("thesis_orbit")
    err = _camera_errors(scn, intrinsics_of(scn))
    assert err["believed"] == intrinsics_of(scn)
    assert err["undistort"] is None and err["distorter"] is None and err["maps"] is None
    assert err["misalignment_rad"] is None
    assert VideoLink.from_config(video_link_config_of(scn.telemetry)).clock is None
