"""Consider covariances (localization/consider.py) and the r95 of metrics.json.

The consistency tests fly no aircraft: a synthetic orbit (one and a half turns of a 50 m circle at
60 m, 5 frames per second, the cloth on the optical axis) whose reported telemetry carries errors
drawn from an :class:`ErrorModel`, fed through ``observation_from`` to the estimators as the ground
station feeds them. With the errors declared as drawn, the mean NEES over the Monte Carlo runs lies
inside its 95 % chi-square band; with per-run biases twice the declared size it leaves the band.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate, stats

from localization.consider import (
    ErrorModel,
    FrameErrors,
    RecursiveConsider,
    Terms,
    batch_terms,
    block_samples,
    ground_jacobian,
    jacobians_of,
    point_samples,
    ray_displacement_jacobian,
    ray_displacement_jacobians,
    ray_jacobian,
    sample_of,
    stack,
)
from localization.estimators.base import make_estimator, observation_from
from localization.estimators.consistency import chi2_band, nees
from localization.geometry import CameraIntrinsics, MountGeometry, look_at_gimbal, project
from localization.sensitivity import Nominal, gaussian_radius_quantile, jacobian
from sim.output.run_folder import r95_of

from orbit_synth import Tel

DEG = math.pi / 180.0
INTR = CameraIntrinsics()
MOUNT = MountGeometry()
TARGET = np.array([80.0, 60.0, 0.0])


# --- r95 ---------------------------------------------------------------------------------------------


def test_r95_of_an_isotropic_covariance_is_the_rayleigh_quantile():
    for sigma in (0.3, 1.0, 7.5):
        assert r95_of(sigma**2 * np.eye(2)) == pytest.approx(math.sqrt(-2.0 * math.log(0.05)) * sigma, rel=1e-9)
    assert math.sqrt(-2.0 * math.log(0.05)) == pytest.approx(2.4477, abs=1e-4)


def _radius_cdf(r: float, l1: float, l2: float) -> float:
    """P(l1 Z1^2 + l2 Z2^2 <= r^2), Z standard normal: a chi-square(1) density against its CDF."""
    f = stats.chi2(1)
    val, _ = integrate.quad(lambda t: f.pdf(t) * f.cdf((r * r - l1 * t) / l2), 0.0, r * r / l1, limit=200)
    return val


def test_r95_of_an_anisotropic_covariance_against_the_integral_and_a_monte_carlo():
    c, s = math.cos(0.6), math.sin(0.6)
    Rot = np.array([[c, -s], [s, c]])
    l1, l2 = 9.0, 0.49
    P = Rot @ np.diag([l1, l2]) @ Rot.T
    r = r95_of(P)
    assert r is not None
    from scipy.optimize import brentq

    root = brentq(lambda x: _radius_cdf(x, l1, l2) - 0.95, 0.1, 20.0, xtol=1e-10)
    assert r == pytest.approx(root, rel=1e-6)
    e = np.random.default_rng(3).multivariate_normal([0.0, 0.0], P, size=400_000)
    assert r == pytest.approx(float(np.quantile(np.hypot(e[:, 0], e[:, 1]), 0.95)), rel=5e-3)


def test_r95_of_a_3d_covariance_takes_its_horizontal_block_and_refuses_non_covariances():
    P = np.diag([4.0, 1.0, 100.0])
    P[0, 2] = P[2, 0] = 3.0
    assert r95_of(P) == pytest.approx(gaussian_radius_quantile(np.diag([4.0, 1.0]), 0.95))
    assert r95_of(None) is None
    assert r95_of([[1.0, 0.0], [0.0, float("nan")]]) is None
    assert r95_of([[1.0, 2.0], [0.0, 1.0]]) is None  # not symmetric
    assert r95_of([[1.0, 0.0], [0.0, -1.0]]) is None  # negative variance
    assert r95_of([1.0, 2.0]) is None


def test_metrics_report_r95_of_each_final_covariance(run, user_plugin):
    user_plugin(
        "no_cov_est",
        "import numpy as np\n"
        "class NoCov:\n"
        "    def update(self, obs): self.p = None if obs.ground_ned_m is None else obs.ground_ned_m\n"
        "    def estimate(self, t): return getattr(self, 'p', None)\n"
        "    def reset(self): self.p = None\n",
    )
    res, m = run(
        "thesis_orbit",
        "duration_s=20",
        "estimators=[{name: true_average, kind: true_average}, {name: kalman, kind: kalman}, {name: nocov, kind: 'no_cov_est:NoCov'}]",
    )
    est = m["estimators"]
    for name in ("true_average", "kalman"):
        assert est[name]["r95_m"] == pytest.approx(r95_of(res.final_covariances[name]), rel=1e-12)
        assert 0.1 < est[name]["r95_m"] < 50.0
    assert est["nocov"]["r95_m"] is None and res.final_covariances["nocov"] is None


# --- the partial derivatives --------------------------------------------------------------------


def test_ground_jacobian_is_the_sensitivity_studys_at_the_thesis_nominal():
    """Table 4.2's nominal: the partials of localization/sensitivity.py (per deg, m, px) are those of
    ray_jacobian + ground_jacobian (per rad, m, px) with the angles converted."""
    nom = Nominal()
    J = jacobian(nom)  # (2, 10) in SOURCES order: az, el, roll, pitch, yaw, north, east, altitude, px, py
    tel = Tel(0.0, np.array([0.0, 0.0, -60.0]), np.radians([20.0, 5.0, 0.0]), np.radians([90.0, 30.0]), 0.0)
    G = ground_jacobian(*ray_jacobian(np.array([320.0, 240.0]), tel, nom.intrinsics, MOUNT), 0.0)
    # consider TERMS: north, east, down, roll, pitch, yaw, az, el, px, py (rad); altitude = -down
    mine = np.column_stack([G[:, 6] * DEG, G[:, 7] * DEG, G[:, 3] * DEG, G[:, 4] * DEG, G[:, 5] * DEG,
                            G[:, 0], G[:, 1], -G[:, 2], G[:, 8], G[:, 9]])  # aligned by hand # fmt: skip
    np.testing.assert_allclose(mine, J, rtol=1e-5, atol=1e-7)


# --- a synthetic orbit ---------------------------------------------------------------------------

TABLE_4_1 = ErrorModel(
    gps_bias_ne_m=(2.0, 2.0),
    altitude_bias_m=3.46,
    attitude_bias_rad=(2.0 * DEG, 2.0 * DEG, 2.0 * DEG),
    gimbal_bias_rad=(0.25 * DEG, 0.25 * DEG),
    gps_white_ne_m=(1.5, 1.5),
    altitude_white_m=2.0,
    attitude_white_rad=(1.5 * DEG, 1.5 * DEG, 1.5 * DEG),
    pixel_white_px=2.5,
)


def _fly(rng, drawn: ErrorModel, declared: ErrorModel | None, kinds: dict, frames: int = 180, bias_scale: float = 1.0):
    """One synthetic run: the estimators' final errors and covariances (name -> (e, P))."""
    ests = {name: make_estimator(kind, params) for name, (kind, params) in kinds.items()}
    b = rng.standard_normal(11) * drawn.bias_sigmas() * bias_scale  # BIASES order
    gps_w = np.asarray(drawn.gps_white_ne_m)
    radius, height, speed = 50.0, 60.0, 13.0
    omega = speed / radius
    bank = math.atan(speed * speed / (9.80665 * radius))
    theta0 = rng.uniform(0.0, 2.0 * math.pi)
    fix_err = np.zeros(2)
    for i in range(frames):
        t = 0.2 * i
        th = theta0 + omega * t
        pos = TARGET + np.array([radius * math.cos(th), radius * math.sin(th), -height])
        psi = th + math.pi / 2.0
        att = np.array([bank, 0.05, psi])
        gim = look_at_gimbal(TARGET, pos, att)[0]
        pix = project(TARGET, pos, att, gim, INTR).pixel_xy[0]
        if i % 5 == 0:  # a GPS fix per second, held between fixes
            fix_err = rng.standard_normal(2) * gps_w
        rep_pos = pos + np.array([b[0] + fix_err[0], b[1] + fix_err[1], -(b[2] + rng.standard_normal() * drawn.altitude_white_m)])
        rep_att = att + b[3:6] + rng.standard_normal(3) * np.asarray(drawn.attitude_white_rad)
        rep_gim = gim + b[9:11]
        rep_pix = pix + rng.standard_normal(2) * drawn.pixel_white_px
        tel = Tel(t, rep_pos, rep_att, rep_gim, float(psi), gps_fix_t_s=0.2 * (i - i % 5))
        fe = None if declared is None else FrameErrors(declared)
        obs = observation_from(t, rep_pix, tel, INTR, MOUNT, errors=fe)
        for est in ests.values():
            est.update(obs)
    out = {}
    for name, est in ests.items():
        P = np.asarray(est.covariance(0.2 * frames), float)
        k = P.shape[0]
        out[name] = (np.asarray(est.estimate(0.2 * frames), float)[:k] - TARGET[:k], P)
    return out


KINDS = {
    "true_average": ("true_average", {}),
    "kalman": ("kalman", {}),
    "moving_average": ("moving_average", {"window": 100}),
    "triangulation": ("triangulation", {}),
}


def _mean_nees(runs: list[dict], name: str) -> tuple[float, tuple[float, float]]:
    e = np.array([r[name][0] for r in runs])
    P = np.array([r[name][1] for r in runs])
    return float(nees(e, P).mean()), chi2_band(e.shape[1], len(runs))


@pytest.fixture(scope="module")
def declared_runs():
    rng = np.random.default_rng(20240)
    return [_fly(rng, TABLE_4_1, TABLE_4_1, KINDS) for _ in range(100)]


@pytest.mark.parametrize("name", list(KINDS))
def test_with_the_errors_declared_as_drawn_the_mean_nees_is_inside_the_band(declared_runs, name):
    mean, (lo, hi) = _mean_nees(declared_runs, name)
    assert lo < mean < hi, f"{name}: mean NEES {mean:.2f} outside ({lo:.2f}, {hi:.2f})"


def test_biases_twice_the_declared_size_leave_the_band():
    rng = np.random.default_rng(77)
    runs = [_fly(rng, TABLE_4_1, TABLE_4_1, KINDS, bias_scale=2.0) for _ in range(40)]
    for name in KINDS:
        mean, (lo, hi) = _mean_nees(runs, name)
        assert mean > hi, f"{name}: mean NEES {mean:.2f} with biases of twice the declared size, band ({lo:.2f}, {hi:.2f})"


def test_without_declared_errors_the_covariance_is_the_estimators_own():
    rng = np.random.default_rng(5)
    kinds = {
        "true_average": ("true_average", {}),
        "triangulation": ("triangulation", {}),
        "median": ("localization.estimators.template:MedianEstimator", {}),
    }
    own = _fly(np.random.default_rng(5), TABLE_4_1, None, kinds, frames=60)
    with_errors = _fly(rng, TABLE_4_1, TABLE_4_1, kinds, frames=60)
    for name in kinds:  # the same draws, so the same estimates
        np.testing.assert_allclose(own[name][0], with_errors[name][0], rtol=0, atol=1e-12)
    # a plug-in does not read obs.errors: its covariance is unchanged
    np.testing.assert_allclose(own["median"][1], with_errors["median"][1], rtol=0, atol=0)
    # the built-ins' own covariance without errors: the true average's S / N, the triangulation's s^2 A^-1
    assert np.trace(own["true_average"][1]) < 0.1 * np.trace(with_errors["true_average"][1])
    assert np.trace(own["triangulation"][1]) < 0.1 * np.trace(with_errors["triangulation"][1])


def test_gps_white_noise_is_shared_by_the_samples_of_one_fix():
    """A true average of n samples of one fix keeps all of the fix's error; of n fixes, 1 / n of it."""
    model = ErrorModel(gps_white_ne_m=(2.0, 2.0))
    pos, att, gim = np.array([0.0, 0.0, -60.0]), np.array([0.3, 0.0, 0.0]), np.radians([90.0, 40.0])
    for same_fix, want in ((True, 4.0), (False, 4.0 / 10)):
        ta = make_estimator("true_average")
        for i in range(10):
            tel = Tel(0.1 * i, pos, att, gim, 0.0, gps_fix_t_s=0.0 if same_fix else float(i))
            ta.update(observation_from(0.1 * i, np.array([320.0, 240.0]), tel, INTR, MOUNT, errors=FrameErrors(model)))
        np.testing.assert_allclose(ta.covariance(1.0), want * np.eye(2), rtol=1e-9, atol=1e-12)


def test_the_crab_of_an_uncorrected_gps_course_is_the_considered_offset():
    """Heading = the GPS course in a wind the operator forecast: the true average's offset is the crab's,
    which the covariance carries as a term of its own size (the linearised crab, within 3 %), beside
    the wind triangle's model error (6 % of the wind)."""
    wind = np.array([0.0, 2.24])  # 2.24 m/s blowing east (from the west)
    va, radius, height = 13.0, 50.0, 60.0
    model = ErrorModel(heading_from_course=True, wind_forecast_ne_mps=(0.0, 2.24), airspeed_mps=va, crab_model_fraction=0.06)
    ta = make_estimator("true_average")
    n = 600
    for i in range(n):  # two orbits, sampled evenly in angle (the crab's offset, not the ground speed's)
        th = 2.0 * math.pi * i / 300
        pos = TARGET + np.array([radius * math.cos(th), radius * math.sin(th), -height])
        course = th + math.pi / 2.0
        crab = math.asin((wind[0] * math.sin(course) - wind[1] * math.cos(course)) / va)
        att = np.array([0.3, 0.0, course + crab])  # the nose into the wind
        gim = look_at_gimbal(TARGET, pos, att)[0]
        pix = project(TARGET, pos, att, gim, INTR).pixel_xy[0]
        tel = Tel(float(i), pos, np.array([0.3, 0.0, course]), gim, course)  # reported heading: the course
        ta.update(observation_from(float(i), pix, tel, INTR, MOUNT, errors=FrameErrors(model)))
    e = ta.estimate(0.0)[:2] - TARGET[:2]
    terms = ta._consider.terms()
    offset = terms.M_u @ wind
    assert np.hypot(*e) > 3.0
    np.testing.assert_allclose(offset, e, rtol=0, atol=0.03 * np.hypot(*e))
    P = ta.covariance(0.0)
    assert float(e @ np.linalg.solve(P, e)) < 2.0  # considered: about one sigma of its own size


# --- what sim/world.py declares ----------------------------------------------------------------------


def test_the_declared_model_is_the_scenarios_documented_one_never_its_draw():
    from sim.config.scenario import load_scenario
    from sim.world import error_model_of

    a, b = (error_model_of(load_scenario("thesis_orbit", [f"seed={s}"])) for s in (1, 2))
    assert a == b  # the sigmas, not a run's draws
    assert a.gps_bias_ne_m == (0.0, 0.0) and a.gps_white_ne_m == (2.5, 2.5)
    assert a.altitude_bias_m == 3.46 and a.altitude_white_m == 2.0
    np.testing.assert_allclose(a.attitude_bias_rad, np.radians([2.0] * 3))
    np.testing.assert_allclose(a.attitude_bias_dynamic_rad, np.radians([4.0] * 3))
    np.testing.assert_allclose(a.attitude_white_rad, np.radians([1.5] * 3))
    np.testing.assert_allclose(a.gimbal_bias_rad, np.radians([0.25] * 2))
    assert a.pixel_white_px == 2.5 and a.heading_from_course and a.wind_forecast_ne_mps is None
    f = error_model_of(load_scenario("thesis_orbit", ["operator.wind_forecast={speed_mps: 2.24, from_deg: 270}"]))
    np.testing.assert_allclose(f.wind_forecast_ne_mps, (0.0, 2.24), atol=1e-12)  # from the west: blowing east
    k = error_model_of(load_scenario("kestrel_2005"))  # the sensor model: B&M's GPS Gauss-Markov, stationary sigma
    np.testing.assert_allclose(k.gps_bias_ne_m, (4.927, 4.927), atol=1e-3)
    assert k.altitude_bias_m == pytest.approx(math.hypot(2.0, 3.0)) and k.gps_white_ne_m == (0.0, 0.0)
    assert k.heading_from_course and 0.3 * DEG < k.attitude_bias_rad[0] < 2.0 * DEG
    t = error_model_of(load_scenario("thesis_orbit", ["telemetry.heading_source=true"]))
    assert t.attitude_bias_rad[2] == 0.0 and t.attitude_white_rad[2] == 0.0 and not t.heading_from_course


# --- the deferred, vectorised terms against the per-sample reference ----------------------------------

WIND_MODEL = dataclasses.replace(
    TABLE_4_1,
    attitude_bias_dynamic_rad=(3.0 * DEG, 3.0 * DEG, 1.0 * DEG),
    attitude_white_dynamic_rad=(2.5 * DEG, 2.5 * DEG, 2.0 * DEG),
    heading_from_course=True,
    wind_forecast_ne_mps=(1.0, -2.0),
    crab_model_fraction=0.06,
)
LEVER = MountGeometry(gimbal_offset_b_m=(0.1, 0.0, 0.05), camera_offset_g_m=(0.02, 0.0, 0.0))


def _mixed_observations(rng, n: int, model: ErrorModel, mount: MountGeometry = LEVER) -> list:
    """n observations of an orbit with every case of the terms: dynamic and static records, fixes
    shared by several frames, headings corrected with a wind estimate or not, known systematic errors,
    fix velocities present or not, a lever-armed mount."""
    out = []
    for i in range(n):
        th = 0.1 * i
        pos = TARGET + np.array([50.0 * math.cos(th), 50.0 * math.sin(th), -60.0 + rng.normal()])
        psi = th + math.pi / 2.0 + rng.normal(0.0, 0.05)
        att = np.array([0.35 + rng.normal(0.0, 0.05), 0.05, psi])
        gim = look_at_gimbal(TARGET, pos, att)[0] + rng.normal(0.0, 0.01, 2)
        pix = np.array([320.0, 240.0]) + rng.normal(0.0, 20.0, 2)
        vel = np.array([-13.0 * math.sin(th), 13.0 * math.cos(th)]) if i % 3 else np.full(2, np.nan)
        tel = Tel(0.2 * i, pos, att, gim, float(psi), dynamic=bool(i % 4 == 0), gps_fix_t_s=float(i // 5),
                  gps_vel_ne_mps=vel, airspeed_mps=13.0 if i % 2 else math.nan)  # aligned by hand # fmt: skip
        fe = FrameErrors(model)
        if i % 7 >= 3:  # corrected with a wind estimate
            fe = FrameErrors(model, wind_ne_mps=np.array([1.2, -1.8]), wind_cov=np.array([[0.3, 0.05], [0.05, 0.2]]),
                             airspeed_mps=12.5 if i % 2 else None)  # aligned by hand # fmt: skip
        if i % 5 == 1:
            fe.systematic = rng.normal(0.0, 0.01, 10)
        out.append(observation_from(0.2 * i, pix, tel, INTR, mount, errors=fe))
    return out


def _fresh(obs_list: list) -> list:
    """The same observations with empty caches (each computation starts from nothing)."""
    return [dataclasses.replace(o, errors=dataclasses.replace(o.errors, _cache={})) for o in obs_list]


def _assert_samples_equal(got, want) -> None:
    for a, b in zip(got, want, strict=True):
        for name in ("GB", "R", "Gpos", "Cu", "CL", "D", "Cc"):
            x, y = getattr(a, name), getattr(b, name)
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12 * max(1.0, float(np.abs(y).max())), err_msg=name)
        assert a.fix == b.fix or (math.isnan(a.fix) and math.isnan(b.fix))


@pytest.mark.parametrize("mount", [MOUNT, LEVER], ids=["zero_mount", "lever_arms"])
def test_block_terms_are_the_per_sample_terms(mount):
    """point_samples / block_samples (one vectorised pass) give each sample's terms as sample_of does
    one at a time, for the ground point and for the ray miss at a range."""
    obs = _mixed_observations(np.random.default_rng(3), 40, WIND_MODEL, mount)
    ref = [sample_of(ground_jacobian(*ray_jacobian(o.pixel_xy, o.telemetry, INTR, mount), float(o.ground_ned_m[2])), o, o.errors)
           for o in _fresh(obs)]  # aligned by hand # fmt: skip
    _assert_samples_equal(point_samples(_fresh(obs)), ref)
    rng_m = np.linspace(40.0, 120.0, len(obs))
    ref_ray = []
    for o, r in zip(_fresh(obs), rng_m):
        ref_ray.append(sample_of(ray_displacement_jacobian(*ray_jacobian(o.pixel_xy, o.telemetry, INTR, mount), float(r)), o, o.errors))
    fresh = _fresh(obs)
    _assert_samples_equal(block_samples(ray_displacement_jacobians(*jacobians_of(fresh), rng_m), fresh), ref_ray)


def _terms_equal(a: Terms, b: Terms) -> None:
    for name in ("S_b", "P_white", "P_gps", "M_u", "S_c", "P_prior", "v_sys", "M_c"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-12 * max(1.0, float(np.abs(y).max())), err_msg=name)


def test_deferred_sums_are_the_sample_by_sample_sums():
    """RecursiveConsider.defer (gains k I summed in blocks with their final weights, full gains one by one,
    flushed at random points) sums what add() does sample by sample: every term, the GPS fixes that
    span a flush included."""
    rng = np.random.default_rng(11)
    obs = _mixed_observations(rng, 120, WIND_MODEL)
    gains = []
    for i in range(len(obs)):
        if i % 9 == 8:  # a full gain now and then (an anisotropic Kalman filter's)
            gains.append(np.array([[0.05, 0.01], [0.02, 0.04]]) + 0.01 * rng.random((2, 2)))
        else:
            gains.append(np.eye(2) * (1.0 / (i + 1) if i < 60 else 0.03))
    eager = RecursiveConsider(WIND_MODEL, 2, np.eye(2) * 25.0)
    for o, K in zip(_fresh(obs), gains):
        eager.add(
            K,
            sample_of(ground_jacobian(*ray_jacobian(o.pixel_xy, o.telemetry, INTR, LEVER), float(o.ground_ned_m[2])), o, o.errors),
            o.errors,
        )
    lazy = RecursiveConsider(WIND_MODEL, 2, np.eye(2) * 25.0)
    flush_at = set(rng.choice(len(obs), 8, replace=False).tolist()) | {0, 1, 2}  # blocks of one and of many
    for i, (o, K) in enumerate(zip(_fresh(obs), gains)):
        lazy.defer(K, o)
        if i in flush_at:
            lazy.terms()
    assert lazy.n == eager.n == len(obs)
    _terms_equal(lazy.terms(), eager.terms())
    assert lazy._last is not None and lazy._last.wind_ne_mps is not None
    np.testing.assert_allclose(lazy.covariance(), eager.covariance(), rtol=1e-10)


@pytest.mark.parametrize("kind", ["true_average", "kalman", "moving_average", "triangulation"])
def test_a_covariance_asked_every_frame_is_the_one_asked_at_the_end(kind):
    """A recorded run asks for the covariance every frame (blocks of one sample), a --no-render run at
    its end (one block of all): the same covariance."""
    obs = _mixed_observations(np.random.default_rng(5), 150, WIND_MODEL)
    params = {"window": 60} if kind == "moving_average" else {}
    every, end = make_estimator(kind, params), make_estimator(kind, params)
    for o in _fresh(obs):
        every.update(o)
        every.covariance(o.t_s)
    for o in _fresh(obs):
        end.update(o)
    np.testing.assert_allclose(end.estimate(30.0), every.estimate(30.0), rtol=0, atol=0)
    np.testing.assert_allclose(end.covariance(30.0), every.covariance(30.0), rtol=1e-10)


def test_the_moving_windows_running_sums_are_the_batch_sums_of_its_samples():
    """SampleWindow keeps its sums as samples enter and leave; they equal batch_terms over the window's
    own samples (weights 1 / n), the GPS fixes cut by the window's edge included."""
    obs = _mixed_observations(np.random.default_rng(8), 140, WIND_MODEL)
    ma = make_estimator("moving_average", {"window": 47})
    for o in _fresh(obs):
        ma.update(o)
        if o.t_s > 10.0:
            ma.covariance(o.t_s)
    last = _fresh(obs)[-47:]
    want = batch_terms(np.eye(2) / 47, np.ones(47), stack(point_samples(last)), WIND_MODEL.gps_white_ne_m)
    _terms_equal(ma._consider.terms(), want)


def test_analytic_ray_jacobian_equals_central_differences():
    """The analytic ray Jacobian (no lever arms; forward derivatives through the five rotations) against
    the central differences of geolocate's line of sight (ray_jacobian_numeric, accurate to ~1e-9),
    over random attitudes, gimbal angles and pixels; the batched form equals the one-sample form."""
    from types import SimpleNamespace

    from localization.consider import ray_jacobian_numeric, ray_jacobians

    rng = np.random.default_rng(4)
    cams = [INTR, CameraIntrinsics(width_px=800, height_px=600, fx_px=650.0, fy_px=610.0, ox_px=401.5, oy_px=297.0)]
    for k in range(300):
        intr = cams[k % 2]
        tel = SimpleNamespace(
            pos_ned_m=rng.uniform(-200, 200, 3), att_rad=rng.uniform(-1, 1, 3) * [0.7, 0.5, 3.1], gimbal_rad=rng.uniform(-1.5, 1.5, 2)
        )
        px = rng.uniform(0, [intr.width_px, intr.height_px])
        got, ref = ray_jacobian(px, tel, intr, MOUNT), ray_jacobian_numeric(px, tel, intr, MOUNT)
        np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=1e-14)
        np.testing.assert_allclose(got[2], ref[2], rtol=0, atol=1e-9)
        np.testing.assert_allclose(got[3], ref[3], rtol=0, atol=1e-8)  # unit direction per rad / px
        batch = ray_jacobians(px[None], tel.pos_ned_m[None], tel.att_rad[None], tel.gimbal_rad[None], intr, MOUNT)
        for a, b in zip(batch, got):
            assert a[0].tobytes() == b.tobytes()
    # many samples at once (the vectorised form, as a run's final covariances use it): row by row the
    # same bits as the one-sample form
    for intr in cams:
        n = 257
        px, pos = rng.uniform(0, [intr.width_px, intr.height_px], (n, 2)), rng.uniform(-200, 200, (n, 3))
        att, gim = rng.uniform(-1, 1, (n, 3)) * [0.7, 0.5, 3.1], rng.uniform(-1.5, 1.5, (n, 2))
        batch = ray_jacobians(px, pos, att, gim, intr, MOUNT)
        assert [b.shape for b in batch] == [(n, 3), (n, 3), (n, 3, 10), (n, 3, 10)]
        for j in range(n):
            one = ray_jacobian(px[j], SimpleNamespace(pos_ned_m=pos[j], att_rad=att[j], gimbal_rad=gim[j]), intr, MOUNT)
            for a, b in zip(batch, one):
                assert a[j].tobytes() == b.tobytes()
