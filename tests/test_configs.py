"""One config boundary (#20): sim.world makes each component's small frozen config from its scenario
section (:func:`sim.world.frozen_config`); the component reads only that config, never a schema object."""

from __future__ import annotations

import dataclasses

import pytest
from pydantic import BaseModel

from sim.config.camera_error_spec import CalibrationErrorSpec, ClockSpec, DistortionSpec
from sim.config.error_spec import AttitudeEstimatorSpec, ErrorProcessSpec, ProcessTelemetrySpec, SensorSuiteSpec, SensorTelemetrySpec
from sim.config.faults_spec import FaultsSpec
from sim.config.motion_spec import TargetMotionSpec
from sim.config.scenario import (
    DetectorSpec,
    EnvelopeSpec,
    ImageEffectsSpec,
    MissionSpec,
    OrbitSpec,
    SearchSpec,
    TelemetrySpec,
    TrackerSpec,
    load_scenario,
)
from sim.ground.config import MissionConfig, OrbitConfig, SearchConfig, TrackerConfig
from sim.ground.detector import ColourDetectorConfig
from sim.scene.motion import TargetMotionConfig
from sim.sensors.attitude_estimator import AttitudeEstimatorConfig
from sim.sensors.camera_errors import CalibrationErrorConfig, ClockConfig, DistortionConfig
from sim.sensors.error_processes import ErrorProcessConfig
from sim.sensors.faults import FaultsConfig, WindowConfig
from sim.sensors.rendered_camera import ImageEffectsConfig
from sim.sensors.sensor_suite import SensorSuiteConfig
from sim.sensors.sensor_telemetry import ProcessTelemetryConfig, SensorTelemetryConfig
from sim.sensors.telemetry import TelemetryConfig
from sim.sensors.video_link import VideoLinkConfig
from sim.vehicle.envelope import EnvelopeLimits
from sim.world import frozen_config, process_telemetry_config, video_link_config_of

PAIRS = [
    (EnvelopeLimits, EnvelopeSpec()),
    (TargetMotionConfig, TargetMotionSpec(kind="waypoints", speed_mps=2.0, waypoints_ne_m=[(10.0, 0.0), (0.0, 10.0)])),
    (TelemetryConfig, TelemetrySpec()),
    (ErrorProcessConfig, ErrorProcessSpec(gauss_markov={"sigma": 1.0, "tau_s": 5.0})),
    (SensorSuiteConfig, SensorSuiteSpec()),
    (AttitudeEstimatorConfig, AttitudeEstimatorSpec()),
    (ProcessTelemetryConfig, ProcessTelemetrySpec()),
    (SensorTelemetryConfig, SensorTelemetrySpec()),
    (ColourDetectorConfig, DetectorSpec(min_area_px=20, max_area_px=900, reject_border=False)),
    (ClockConfig, ClockSpec(offset_s=0.05, jitter_sigma_s=0.01)),
    (CalibrationErrorConfig, CalibrationErrorSpec(fx_px=8.0, oy_px=-3.0)),
    (ImageEffectsConfig, ImageEffectsSpec(noise_sigma=2.0, gain=1.2, blur_sigma_px=0.8)),
    (
        DistortionConfig,
        DistortionSpec(lens_k1_k2_p1_p2_k3=[-0.2, 0.05, 0.001, -0.001, 0.0], calibrated_k1_k2_p1_p2_k3=[-0.19, 0.05, 0, 0, 0]),
    ),
    (FaultsConfig, FaultsSpec(gps={"outage_windows_s": [{"start_s": 2.0, "duration_s": 3.0}]})),
]  # (the faults last)
PAIRS_BY_CLASS = dict(PAIRS)
# configs whose every field has a default: the same defaults as their section's
DEFAULTS = [
    (EnvelopeLimits, EnvelopeSpec),
    (ColourDetectorConfig, DetectorSpec),
    (ClockConfig, ClockSpec),
    (CalibrationErrorConfig, CalibrationErrorSpec),
    (DistortionConfig, DistortionSpec),
    (ImageEffectsConfig, ImageEffectsSpec),
    (TrackerConfig, TrackerSpec),
    (OrbitConfig, OrbitSpec),
    (SearchConfig, SearchSpec),
    (MissionConfig, MissionSpec),
]


def _values(x):
    yield x
    if dataclasses.is_dataclass(x):
        for f in dataclasses.fields(x):
            yield from _values(getattr(x, f.name))
    elif isinstance(x, (tuple, list)):
        for v in x:
            yield from _values(v)


@pytest.mark.parametrize(("cls", "spec"), PAIRS, ids=lambda v: v.__name__ if isinstance(v, type) else "")
def test_every_config_is_frozen_plain_data_made_from_its_section(cls, spec):
    cfg = frozen_config(cls, spec)
    assert isinstance(cfg, cls)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(cfg, dataclasses.fields(cls)[0].name, None)
    inside = list(_values(cfg))
    assert not [v for v in inside if isinstance(v, (BaseModel, list))]  # no schema object, no mutable list
    hash(cfg)  # tuples all the way down
    for f in dataclasses.fields(cls):  # the same values as the section, field by field
        got, want = getattr(cfg, f.name), getattr(spec, f.name)
        if not isinstance(want, BaseModel) and not (isinstance(want, list) and want and isinstance(want[0], BaseModel)):
            assert got == (tuple(want) if isinstance(want, list) else want), f.name


@pytest.mark.parametrize(("cls", "spec"), DEFAULTS, ids=lambda v: v.__name__)
def test_defaults_are_the_sections(cls, spec):
    assert cls() == frozen_config(cls, spec())


DISTORTIONS = [
    DistortionSpec(),
    DistortionSpec(lens_k1_k2_p1_p2_k3=[-0.2, 0, 0, 0, 0]),
    DistortionSpec(lens_k1_k2_p1_p2_k3=[-0.2, 0, 0, 0, 0], calibrated_k1_k2_p1_p2_k3=[0, 0, 0, 0, 0]),  # undistortion off
    PAIRS_BY_CLASS[DistortionConfig],
]


@pytest.mark.parametrize("spec", DISTORTIONS)
def test_camera_error_configs_say_what_their_sections_say(spec):
    def said(d):
        return d.lens, d.believed, d.lens_distorts, d.station_undistorts

    assert said(frozen_config(DistortionConfig, spec)) == said(spec)
    for cal in (CalibrationErrorSpec(), PAIRS_BY_CLASS[CalibrationErrorConfig]):
        assert frozen_config(CalibrationErrorConfig, cal).any == cal.any
    for clock in (ClockSpec(), ClockSpec(offset_s=0.1), ClockSpec(jitter_sigma_s=0.01)):
        assert frozen_config(ClockConfig, clock).any == clock.any


def test_video_link_config_is_the_telemetry_sections():
    assert video_link_config_of(TelemetrySpec()) == VideoLinkConfig()
    tel = TelemetrySpec(rate_hz=20.0, latency_s=0.3, compensate_latency=True, clock={"offset_s": -0.1, "jitter_sigma_s": 0.02})
    assert video_link_config_of(tel) == VideoLinkConfig(0.3, True, 20.0, ClockConfig(-0.1, 0.02))


def test_nested_optional_and_windows():
    scn = load_scenario("thesis_orbit")
    proc = process_telemetry_config(scn.telemetry)  # Table 4.1 as one process instance: a dynamic set
    assert proc.attitude.dynamic is not None
    assert proc.gps.north_error_m.white_sigma == scn.telemetry.gps.horizontal_m.noise_sigma
    assert frozen_config(ProcessTelemetryConfig, ProcessTelemetrySpec()).attitude.dynamic is None
    f = frozen_config(FaultsConfig, PAIRS[-1][1])
    assert f.gps.outage_windows_s == (WindowConfig(2.0, 3.0),) and f.detection.drop_windows_s == ()
    wp = frozen_config(*PAIRS[1])
    assert wp.waypoints_ne_m == ((10.0, 0.0), (0.0, 10.0))
