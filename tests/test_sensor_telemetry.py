"""ProcessTelemetry (every source an ErrorProcess) and SensorTelemetry (sensors + attitude estimator)."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from sim.config.error_spec import (
    AttitudeEstimatorSpec,
    ErrorProcessSpec,
    GaussMarkovSpec,
    ProcessGpsSpec,
    ProcessTelemetrySpec,
    SensorTelemetrySpec,
)
from sim.config.scenario import load_scenario
from sim.sensors.faults import GpsOutage
from sim.sensors.sensor_telemetry import ProcessTelemetry, ProcessTelemetryConfig, SensorTelemetry, SensorTelemetryConfig
from sim.sensors.telemetry import TelemetryConfig, TelemetryModel, TelemetryRecord
from sim.world import frozen_config, process_telemetry_config


def _state(t, north=0.0, v_north=0.0):
    return SimpleNamespace(
        t_s=t,
        pos_ned_m=np.array([north, 0.0, -60.0]),
        vel_ned_mps=np.array([v_north, 0.0, 0.0]),
        euler_rad=np.zeros(3),
        omega_body_rps=np.zeros(3),
        accel_body_mps2=np.array([0, 0, -9.80665]),
    )


def test_process_gps_gauss_markov_autocorrelation_matches_closed_form():
    sigma, tau = 3.0, 5.0
    gm = ErrorProcessSpec(gauss_markov=GaussMarkovSpec(sigma=sigma, tau_s=tau))
    spec = ProcessTelemetrySpec(gps=ProcessGpsSpec(rate_hz=1.0, north_error_m=gm, east_error_m=gm, predict=False))
    tel = ProcessTelemetry.from_config(frozen_config(ProcessTelemetryConfig, spec), np.random.default_rng(11), rate_hz=1.0)
    n = 20000
    e = np.array([tel.sample(_state(float(k)), (0.0, 0.0)).pos_ned_m[:2] for k in range(n)])
    assert tel.fixes == n
    for axis in (0, 1):
        x = e[:, axis]
        assert np.var(x) == pytest.approx(sigma**2, rel=0.1)
        for lag in (1, 2, 5, 10):
            emp = float(np.mean(x[:-lag] * x[lag:]))
            assert emp == pytest.approx(sigma**2 * math.exp(-lag / tau), abs=0.08 * sigma**2), lag
    assert abs(np.corrcoef(e[:, 0], e[:, 1])[0, 1]) < 0.05  # north and east are independent processes


def test_table_4_1_is_one_process_instance_with_the_same_statistics():
    scn = load_scenario("thesis_orbit")
    proc = ProcessTelemetry(process_telemetry_config(scn.telemetry), np.random.default_rng(3))
    drawn = TelemetryModel(frozen_config(TelemetryConfig, scn.telemetry), np.random.default_rng(3))
    for tel in (proc, drawn):
        recs = [tel.sample(_state(0.1 * k), (0.0, 0.5)) for k in range(4000)]
        assert isinstance(recs[0], TelemetryRecord)
        roll = np.degrees([r.att_rad[0] for r in recs])
        alt = np.array([r.altitude_m for r in recs])
        assert np.std(roll) == pytest.approx(1.5, rel=0.1)  # Table 4.1 static white, deg
        assert np.std(alt) == pytest.approx(2.0, rel=0.1)  # baro white, m
        north = np.array([r.pos_ned_m[0] for r in recs[::10]])  # one per 1 Hz fix
        assert np.std(north) == pytest.approx(2.5, rel=0.15)
        np.testing.assert_allclose(recs[0].gimbal_rad, (0.0, 0.5))


def test_process_telemetry_dead_reckons_through_a_gps_outage():
    spec = ProcessTelemetrySpec(gps=ProcessGpsSpec(rate_hz=1.0))  # noise-free
    out = GpsOutage([(5.0, 10.0)])
    tel = ProcessTelemetry(frozen_config(ProcessTelemetryConfig, spec), np.random.default_rng(0), gps_outage=out)
    got = []
    for k in range(250):  # 10 Hz; velocity 13 m/s north until t = 8 s, then 10 m/s
        t = 0.1 * k
        v = 13.0 if t < 8.0 else 10.0
        north = 13.0 * min(t, 8.0) + 10.0 * max(t - 8.0, 0.0)
        got.append((t, north, tel.sample(_state(t, north, v), (0, 0)).pos_ned_m[0]))
    t, north, est = np.array(got).T
    inside = (t >= 5.0) & (t < 15.0 - 1e-9)
    np.testing.assert_allclose(est[inside], 13.0 * t[inside], atol=1e-9)  # last fix (t=4) + 13 m/s * dt
    assert np.all(np.abs(est[t >= 15.0] - north[t >= 15.0]) < 1e-9)  # fixes again from t = 15 s
    assert out.counts == {"gps_outage_windows": 1, "gps_fixes_lost": 10, "gps_dead_reckoned_records": 100}
    ev = out.drain_events()
    assert [round(e[0], 6) for e in ev] == [5.0, 15.0, 15.0] and "20.7 m" in ev[2][1]  # t = 14.9 s: 13*14.9 - (104+69)
    assert out.max_dead_reckoning_error_m == pytest.approx(20.7, abs=1e-6)


def _logging_steps(telemetry, log):
    """Wrap ``telemetry.step`` (the loop calls it after every FDM step) to log truth and estimate."""
    inner = telemetry.step

    def step(s):
        inner(s)
        est = telemetry.estimator.attitude_rad
        log.append((s.t_s, s.euler_rad[0], s.euler_rad[1], est[0], est[1]))

    telemetry.step = step
    return telemetry


def _closed_loop(compensate: bool, duration_s: float = 40.0):
    from sim.loop import simulate
    from sim.world import build

    scn = load_scenario("thesis_orbit", [f"duration_s={duration_s}"])
    c = build(scn, render=False)
    spec = SensorTelemetrySpec(attitude_estimator=AttitudeEstimatorSpec(centripetal_compensation=compensate))
    tel = SensorTelemetry.from_config(frozen_config(SensorTelemetryConfig, spec), np.random.default_rng(7), scn.telemetry.rate_hz)
    log: list = []
    res = simulate(dataclasses.replace(c, telemetry=_logging_steps(tel, log)))
    return res, tel, np.degrees(np.array(log)[:, 1:]), np.array(log)[:, 0]


@pytest.mark.parametrize("compensate", [False, True])
def test_sensor_telemetry_roll_errors_in_turns_have_the_predicted_sign(compensate):
    res, tel, deg, t = _closed_loop(compensate)
    assert tel.steps == len(t) and tel.steps_from_sample == 0 and tel.fixes >= 39
    roll, pitch, roll_est, pitch_est = deg.T
    turning = (t > 15.0) & (np.abs(roll) > 10.0)  # in the orbit
    assert turning.sum() > 1000
    err = (roll_est - roll)[turning] * np.sign(roll[turning])  # > 0: estimate outside the true bank
    if compensate:
        assert abs(np.mean(err)) < 3.0
    else:  # gravity-only model: the estimate sits well inside the bank (docs/sensors.md: -17 deg at 19 deg)
        assert np.mean(err) < -8.0 and np.all(np.abs(roll_est[turning]) < np.abs(roll[turning]))
        assert np.mean((pitch_est - pitch)[turning]) > 1.0  # and pitch is read high
    assert res.detections > 100 and math.isfinite(res.samples[-1]["true_average_err_m"])
