"""``localization.wind: estimate`` with every telemetry model (#21 section 4): the sensor model's pitot
and GPS velocity, and the process model's, reach the station's wind triangle; the estimate converges to
the true steady wind within what the sensors' noise allows. Before, those records carried no air data
and the wind estimate stayed null, silently."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config.errors import UavlocInputError
from sim.config.scenario import load_scenario
from sim.loop import run_scenario
from sim.output.run_folder import compute_metrics

DURATION_S = 60.0  # two and a half orbits: the window (120 s) holds every fix, N = 60


def _wind(name: str, overrides: list[str]) -> dict:
    scn = load_scenario(name, [f"duration_s={DURATION_S:g}", "localization.wind=estimate", *overrides])
    return compute_metrics(run_scenario(scn, render=False))["wind"]


def _tolerance_mps(white_airspeed_mps: float, white_velocity_mps: float, drift_airspeed_mps: float = 0.0, n: int = 40) -> float:
    """3 sigma of the fitted wind (per axis, taken for the magnitude): the white errors of the triangle
    |v_g - w| = k Va averaged over the ``n`` fixes round the orbit (variance 2 sigma^2 / n for the two wind
    components), and the slow airspeed error's change over the window, which the fitted scale k absorbs
    only in part (taken whole)."""
    return 3.0 * math.sqrt(2.0 / n * (white_airspeed_mps**2 + white_velocity_mps**2) + drift_airspeed_mps**2)


def test_sensor_model_wind_estimate_converges_to_the_true_wind():
    from sim.config.error_spec import PitotSpec

    pitot = PitotSpec()
    rho, va = pitot.air_density_kgpm3, 13.0
    per_pa = 1.0 / (rho * va)  # d Va / d e_pa of Va = sqrt(Va^2 + 2 e / rho)
    gm = pitot.error_pa.gauss_markov
    drift = gm.sigma * math.sqrt(2.0 * -math.expm1(-DURATION_S / gm.tau_s)) * per_pa  # GM change over the flight
    tol = _tolerance_mps(pitot.error_pa.white_sigma * per_pa, 0.05, drift)
    for seed in (0, 1):
        w = _wind("kestrel_2005", [f"seed={seed}"])
        assert w["estimate_ne_mps"] is not None, "the sensor model's records must carry the air data"
        assert w["error_mps"] < tol, (w, tol)
        assert w["determined_t_s"] < 30.0


def _flown_wind(name: str, overrides: list[str]):
    """(the station's last wind estimate, the true wind, the fixes it fitted as (N, 3): v_n, v_e, Va)."""
    from localization.wind import wind_from_meteo
    from sim.loop import simulate
    from sim.world import build

    scn = load_scenario(name, [f"duration_s={DURATION_S:g}", "localization.wind=estimate", *overrides])
    c = build(scn, render=False)
    try:
        simulate(c)
    finally:
        c.close()
    est = c.station.wind_estimator
    fixes = np.asarray(est._buf, float)[:, 1:]
    return c.station.wind, np.asarray(wind_from_meteo(scn.wind.steady.speed_mps, scn.wind.steady.from_deg)), fixes


def _mahalanobis_sq(wind, true_ne, fixes, sigma_r: float) -> float:
    """The wind error against the least-squares covariance of the triangle fit with the residual noise
    ``sigma_r`` (m/s; the sensors' white airspeed and radial GPS velocity errors) at the flown fixes:
    ``sigma_r^2 (J^T J)^-1``, J the fit's Jacobian (radial direction, airspeed)."""
    d = fixes[:, :2] - wind.wind_ne_mps
    u = d / np.hypot(d[:, 0], d[:, 1])[:, None]
    j = np.column_stack([-u, -fixes[:, 2]])
    cov = sigma_r**2 * np.linalg.inv(j.T @ j)[:2, :2]
    e = np.asarray(wind.wind_ne_mps) - true_ne
    return float(e @ np.linalg.solve(cov, e))


def test_process_model_wind_estimate_reads_the_table_4_1_air_keys():
    """Over 20 seeds the squared Mahalanobis distance of the wind error (under the fit's covariance with
    the sensors' noise) is a chi-square with 2 degrees of freedom: median 1.39. Its sample median over 20
    seeds exceeds 4.0 only if 10 of 20 draws exceed 4.0, each with probability exp(-2) = 0.135: p = 3e-4.
    (Single seeds reach 18: one seed in a thousand is beyond 13.8, as it should be.)"""
    noise_va, noise_v = 0.3, 0.1
    m2 = []
    for seed in range(20):
        wind, true_ne, fixes = _flown_wind(
            "thesis_orbit",
            [f"seed={seed}", "telemetry.model=process", f"telemetry.airspeed_mps.noise_sigma={noise_va}",
             f"telemetry.gps.velocity_mps.noise_sigma={noise_v}"],
        )  # aligned by hand # fmt: skip
        assert wind is not None and len(fixes) >= 50
        m2.append(_mahalanobis_sq(wind, true_ne, fixes, math.hypot(noise_va, noise_v)))
    assert float(np.median(m2)) < 4.0, np.round(m2, 2)


def test_process_section_pitot_and_its_scale():
    """A pitot reading 5 % high, without noise: the fitted scale is 1 / 1.05 and the wind exact (the
    flown geometry alone leaves 2 mm/s)."""
    wind, true_ne, fixes = _flown_wind(
        "thesis_orbit", ["seed=2", "telemetry.model=process", "telemetry.process={heading_source: gps_course, airspeed_scale_error: 0.05}"]
    )
    assert float(np.hypot(*(wind.wind_ne_mps - true_ne))) < 0.02
    assert wind.airspeed_scale == pytest.approx(1.0 / 1.05, abs=1e-3)  # |v_g - w| = k Va_meas: the scale error found


def test_records_carry_the_air_data_and_the_outage_wrapper_keeps_the_last_fix():
    from sim.world import build

    for model in ("sensors", "process", "table_4_1"):
        c = build(load_scenario("thesis_orbit", [f"telemetry.model={model}", "duration_s=5"]), render=False)
        try:
            from sim.loop import simulate

            seen = []
            inner = c.telemetry.sample

            def spy(state, cmd, inner=inner, seen=seen):
                rec = inner(state, cmd)
                seen.append(rec)
                return rec

            c.telemetry.sample = spy  # type: ignore[method-assign]
            simulate(c)
        finally:
            c.close()
        rec = seen[-1]
        assert math.isfinite(rec.airspeed_mps) and abs(rec.airspeed_mps - 13.0) < 3.0, model
        assert np.all(np.isfinite(rec.gps_vel_ne_mps)) and np.all(np.isfinite(rec.gps_fix_ne_m)), model
        assert rec.t_s - 1.0 <= rec.gps_fix_t_s <= rec.t_s, model


def test_outage_gives_the_wind_estimate_no_fix_of_the_outage():
    """Table 4.1's model with a GPS outage (wrapped): the records inside it carry the last good fix."""
    import dataclasses

    from sim.sensors.faults import GpsOutageTelemetry
    from sim.sensors.telemetry import TelemetryRecord

    class Inner:
        cfg = None
        _fix_t_s = None

        def sample(self, state, cmd):
            t = state.t_s
            self._fix_t_s = float(math.floor(t))
            return TelemetryRecord(t_s=t, pos_ned_m=np.zeros(3), att_rad=np.zeros(3), gimbal_rad=np.zeros(2), course_rad=0.0,
                                   dynamic=False, airspeed_mps=13.0, gps_vel_ne_mps=np.array([t, 0.0]),
                                   gps_fix_t_s=self._fix_t_s, gps_fix_ne_m=np.array([t, 1.0]))  # aligned by hand # fmt: skip

    class Outage:
        def active(self, t):
            return 2.0 <= t < 4.0

        def gps_blocked(self, t):
            return self.active(t)

        def dead_reckoning(self, t, err):
            pass

    @dataclasses.dataclass
    class S:
        t_s: float
        pos_ned_m: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
        euler_rad: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
        omega_body_rps: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))

    w = GpsOutageTelemetry(Inner(), Outage())
    recs = [w.sample(S(t), None) for t in (0.0, 1.0, 1.5, 2.0, 3.0, 3.5, 4.0)]
    assert [r.gps_fix_t_s for r in recs] == [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 4.0]
    assert recs[4].gps_vel_ne_mps[0] == 1.5  # the last good record's fix velocity


def test_yaw_from_bank_and_arc_prediction_need_a_gps_course_heading():
    for key in ("yaw_from_bank", "arc_prediction"):
        with pytest.raises(UavlocInputError, match=rf"localization\.{key}.*GPS-course heading"):
            load_scenario("thesis_orbit", ["localization.wind=estimate", f"localization.{key}=true", "telemetry.model=sensors"])
        load_scenario("kestrel_2005", ["localization.wind=estimate", f"localization.{key}=true"])  # its heading is the GPS course
