"""Flight-path selection: predict an estimator's error over candidate orbits (radius x altitude).

The prediction is the thesis's chapter-4 machinery (:mod:`localization.sensitivity`) evaluated
at the geometry each candidate orbit is flown with, and the scenario's own error budget:

Geometry of an orbit of radius R (m) at altitude h (m), airspeed Va, around the target:

- bank of the coordinated turn ``phi = atan(Va^2 / (g R))`` (in wind the ground speed varies
  from Va - w to Va + w; the feasibility check uses the largest, ``atan((Va + w)^2 / (g R))``);
- pitch: the trim pitch of the orbit (``pitch_deg``, default 10 deg: the median pitch flown in
  ``uavloc study``, 10.4 deg);
- gimbal az / el: the angles whose optical axis meets the target from the orbit at that bank and
  pitch (the line of sight in body axes, ``az = atan2(y_b, x_b)``, ``el = atan2(z_b, |x_b, y_b|)``;
  thesis 3.2.3), so the target sits at the principal point.

Error budget: :func:`sim.experiments.study.uncertainty_of` (U = 2 sigma, noise and bias combined)
for the raw error; for averaging the same sources split into white noise and per-run constant
biases. Above a load factor of ``1 + telemetry.attitude.dynamic_accel_g`` (banks steeper than
acos(1 / (1 + 0.25)) = 36.9 deg by default) the telemetry draws attitude errors from the
*dynamic* model, so the budget switches to ``dynamic_deg`` there.

Predicted errors:

- ``raw``: the Monte Carlo 95 % horizontal radius r95 (:func:`localization.sensitivity.monte_carlo`)
  at that geometry and budget: the per-sample error.
- averaging estimators (``true_average``, ``rls``: the mean of every used sample; ``kalman`` and
  ``moving_average`` over the last orbit, modelled the same, with the last orbit as the window):
  the final error is the root sum of squares of

  1. **what averages out, noise**: the per-sample white-noise covariance ``J diag(s_noise^2) J^T``
     (J the (2, 10) Jacobian of :func:`localization.sensitivity.jacobian`) divided by the number of
     independent samples (camera frames; GPS fixes for the GPS noise);
  2. **what averages out, rotating biases**: each constant roll, pitch, heading (AHRS), gimbal
     az/el and baro bias displaces every estimate by the same vector *in the body frame*, which
     turns once per orbit; averaged over an angle Theta = Va T / R (T the averaging time) the
     remainder is ``|J b| * |2 sin(Theta / 2)| / Theta`` (zero after whole orbits), with
     ``E|J b|^2 = trace(J diag(s_bias^2) J^T)``;
  3. **what does not average out**: a GPS position bias (a constant world-frame shift,
     ``sqrt(2) s_gps_bias``), and, with the GPS ground course reported as heading, the crab angle
     ``c(theta) = asin(w_perp(theta) / Va)``: it rotates each estimate about the UAV, and over the
     orbit that leaves the bias ``-(R / 2 pi) oint c(theta) t(theta) dtheta`` (``t`` the cw
     tangent; the integral is weighted by the time spent at each theta, 1 / Vg(theta)). It is
     proportional to R and does not depend on altitude; a ccw orbit gives the opposite vector,
     so ``mission.orbit_pattern: cw_then_ccw`` cancels it in proportion to the time flown each way.

Constraints (a candidate failing any is infeasible, with the reason): bank (at the largest ground
speed) within the autopilot's roll limit (:class:`sim.vehicle.autopilot.AutopilotGains`,
40 deg); gimbal elevation within ``gimbal.el_limits_deg``; the cloth's projected area
``(fx size / range)^2 sin(depression)`` (px^2, range the slant range) at least
``detector.min_area_px``; the line of sight meeting the ground.

:func:`check_plan` flies a radius x altitude grid (analytic camera) and compares the ranking of
predicted and measured errors (Spearman's rho).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from localization.sensitivity import (
    SOURCES,
    Nominal,
    Uncertainty,
    jacobian,
    monte_carlo,
)
from sim.config.errors import UavlocInputError
from sim.config.scenario import Scenario

GRAVITY_MPS2 = 9.80665
DEFAULT_RADII_M = (30.0, 40.0, 50.0, 70.0, 100.0, 150.0)
DEFAULT_ALTITUDES_M = (40.0, 60.0, 80.0, 120.0, 160.0)
DEFAULT_PITCH_DEG = 10.0
AVERAGING = ("true_average", "rls", "kalman", "moving_average")
ESTIMATOR_MODELS = ("raw",) + AVERAGING


@dataclass(frozen=True)
class Geometry:
    radius_m: float
    altitude_m: float
    bank_deg: float  # coordinated turn at the airspeed
    bank_max_deg: float  # at the largest ground speed (Va + w)
    pitch_deg: float
    gimbal_az_deg: float
    gimbal_el_deg: float
    slant_range_m: float
    depression_deg: float


@dataclass(frozen=True)
class Candidate:
    """One orbit: its geometry, the predicted errors (m) and feasibility."""

    geometry: Geometry
    raw_r95_m: float
    noise_m: float  # averaged white noise (part 1)
    rotating_m: float  # remainder of the rotating biases (part 2)
    fixed_m: float  # what does not average out (part 3): crab and GPS bias
    crab_bias_ne_m: tuple[float, float]
    dynamic_attitude: bool
    target_area_px: float
    feasible: bool
    reasons: tuple[str, ...] = ()
    estimator: str = "true_average"

    @property
    def averaged_m(self) -> float:
        return float(math.sqrt(self.noise_m**2 + self.rotating_m**2 + self.fixed_m**2))

    @property
    def predicted_m(self) -> float:
        """The predicted error of the chosen estimator (raw: r95; averaging: final error)."""
        return self.raw_r95_m if self.estimator == "raw" else self.averaged_m


@dataclass(frozen=True)
class Plan:
    scenario: str
    estimator: str
    candidates: tuple[Candidate, ...]
    best: Candidate | None
    notes: tuple[str, ...] = field(default_factory=tuple)


# --- geometry --------------------------------------------------------------------------------


def _wind_ne(scn: Scenario) -> np.ndarray:
    to = math.radians(scn.wind.steady.from_deg + 180.0)
    return scn.wind.steady.speed_mps * np.array([math.cos(to), math.sin(to)])


def orbit_geometry(
    radius_m: float, altitude_m: float, airspeed_mps: float, wind_mps: float = 0.0, pitch_deg: float = DEFAULT_PITCH_DEG, direction: int = 1
) -> Geometry:
    """The flown geometry of a steady orbit around the target (see the module docstring)."""
    from localization.geometry import R_body_from_vehicle

    if not (radius_m > 0 and altitude_m > 0 and airspeed_mps > 0):
        raise UavlocInputError(f"orbit radius ({radius_m}), altitude ({altitude_m}) and airspeed ({airspeed_mps}) must be > 0")
    phi = direction * math.atan(airspeed_mps**2 / (GRAVITY_MPS2 * radius_m))
    phi_max = math.atan((airspeed_mps + wind_mps) ** 2 / (GRAVITY_MPS2 * radius_m))
    # UAV at the origin flying north (yaw 0); a clockwise orbit has the target on the right (east)
    d_ned = np.array([0.0, direction * radius_m, altitude_m])
    R = R_body_from_vehicle(phi, math.radians(pitch_deg), 0.0)[0]
    d_b = R @ d_ned
    az = math.degrees(math.atan2(d_b[1], d_b[0]))
    el = math.degrees(math.atan2(d_b[2], math.hypot(d_b[0], d_b[1])))
    return Geometry(
        float(radius_m),
        float(altitude_m),
        math.degrees(abs(phi)),
        math.degrees(phi_max),
        float(pitch_deg),
        az,
        el,
        float(np.linalg.norm(d_ned)),
        math.degrees(math.atan2(altitude_m, radius_m)),
    )


def nominal_of(g: Geometry, scn: Scenario, direction: int = 1) -> Nominal:
    return Nominal(
        gimbal_az_deg=g.gimbal_az_deg,
        gimbal_el_deg=g.gimbal_el_deg,
        roll_deg=direction * g.bank_deg,
        pitch_deg=g.pitch_deg,
        yaw_deg=0.0,
        north_m=0.0,
        east_m=0.0,
        altitude_m=g.altitude_m,
        pixel_x=scn.camera.width_px / 2.0,
        pixel_y=scn.camera.height_px / 2.0,
        focal_px=scn.camera.fx_px,
    )


# --- error budget ---------------------------------------------------------------------------


def _hyp(e) -> float:
    return math.hypot(e.noise_sigma, e.bias_sigma)


def is_dynamic(scn: Scenario, bank_deg: float) -> bool:
    """Does a steady turn at this bank count as dynamic for the telemetry's attitude errors?"""
    return 1.0 / math.cos(math.radians(bank_deg)) - 1.0 > scn.telemetry.attitude.dynamic_accel_g


def budget(scn: Scenario, dynamic: bool = False) -> tuple[Uncertainty, np.ndarray, np.ndarray]:
    """(U for the raw error, white-noise sigmas, per-run bias sigmas), both (10,) in SOURCES order.

    Static attitude errors are :func:`sim.experiments.study.uncertainty_of` exactly; ``dynamic``
    uses ``telemetry.attitude.dynamic_deg`` instead. With ``gps_course`` the heading error (the crab)
    is neither noise nor a rotating bias: it is handled by :func:`crab_bias_ne_m`. GPS bias is left
    out too (a world-frame shift, added to what does not average out).
    """
    from sim.experiments.study import uncertainty_of

    t = scn.telemetry
    U = uncertainty_of(scn)
    att = t.attitude.dynamic_deg if dynamic else t.attitude.static_deg
    if dynamic:
        a2 = max(2 * _hyp(att), 1e-9)
        yaw = a2 if t.heading_source == "ahrs" else U.yaw_deg
        U = Uncertainty(**{**U.__dict__, "roll_deg": a2, "pitch_deg": a2, "yaw_deg": yaw})
    ahrs = t.heading_source == "ahrs"
    noise = {
        "gimbal_az": 0.0,
        "gimbal_el": 0.0,
        "roll": att.noise_sigma,
        "pitch": att.noise_sigma,
        "yaw": att.noise_sigma if ahrs else 0.0,
        "north": t.gps.horizontal_m.noise_sigma,
        "east": t.gps.horizontal_m.noise_sigma,
        "altitude": t.baro_altitude_m.noise_sigma,
        "pixel_x": scn.camera.pixel_noise_px,
        "pixel_y": scn.camera.pixel_noise_px,
    }
    bias = {
        "gimbal_az": scn.gimbal.bias_sigma_deg,
        "gimbal_el": scn.gimbal.bias_sigma_deg,
        "roll": att.bias_sigma,
        "pitch": att.bias_sigma,
        "yaw": att.bias_sigma if ahrs else 0.0,
        "north": 0.0,
        "east": 0.0,
        "altitude": t.baro_altitude_m.bias_sigma,
        "pixel_x": 0.0,
        "pixel_y": 0.0,
    }
    names = [s.name for s in SOURCES]
    return U, np.array([noise[n] for n in names]), np.array([bias[n] for n in names])


def crab_bias_ne_m(scn: Scenario, radius_m: float, direction: int = 1, n: int = 3600) -> np.ndarray:
    """(2,) north/east bias of the orbit average from the GPS-course crab angle (zero unless
    ``heading_source: gps_course``): ``-(R / 2 pi) oint c t dtheta``, time-weighted (1 / Vg)."""
    if scn.telemetry.flown_heading_source != "gps_course" or scn.wind.steady.speed_mps == 0:
        return np.zeros(2)
    va = scn.mission.airspeed_mps
    w = _wind_ne(scn)
    th = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)  # bearing of the UAV from the target
    tangent = np.stack([-np.sin(th), np.cos(th)], 1)  # clockwise travel
    inward = -np.stack([np.cos(th), np.sin(th)], 1)  # right-hand normal of a clockwise orbit
    w_perp = np.clip(inward @ w / va, -1.0, 1.0)
    crab = np.arcsin(w_perp)
    vg = tangent @ w + np.sqrt(np.maximum(va**2 - (inward @ w) ** 2, 1e-9))
    wt = 1.0 / np.maximum(vg, 0.5)
    cw = (-radius_m * crab[:, None] * tangent * wt[:, None]).sum(0) / wt.sum()
    return direction * cw


def _rotating_remainder(theta_rad: float) -> float:
    """|mean of exp(i a)| over a in [0, theta]: what is left of a vector that turns with the orbit."""
    if theta_rad <= 1e-9:
        return 1.0
    return abs(2.0 * math.sin(theta_rad / 2.0)) / theta_rad


# --- prediction --------------------------------------------------------------------------------


def _roll_limit_deg() -> float:
    from sim.vehicle.autopilot import AutopilotGains

    return math.degrees(AutopilotGains().roll_limit_rad)


def _directions(scn: Scenario) -> list[tuple[int, float]]:
    """[(direction, fraction of the averaging time)]: one way, or cw then ccw."""
    d0 = 1 if scn.mission.orbit.direction == "cw" else -1
    if scn.mission.orbit_pattern == "one_way":
        return [(d0, 1.0)]
    period = scn.orbit_period_s
    first = min(1.0, (scn.mission.orbit.settle_s + period) / scn.duration_s)
    return [(d0, first), (-d0, 1.0 - first)]


def evaluate(
    scn: Scenario,
    radius_m: float,
    altitude_m: float,
    *,
    estimator: str = "true_average",
    pitch_deg: float = DEFAULT_PITCH_DEG,
    mc_samples: int = 20_000,
    seed: int = 0,
) -> Candidate:
    """Predicted errors and feasibility of one orbit for ``scn`` (its wind, budget, camera, duration)."""
    if estimator not in ESTIMATOR_MODELS:
        raise UavlocInputError(
            f"--estimator {estimator!r}: the planner has an error model for {', '.join(ESTIMATOR_MODELS)}; choose one of them"
        )
    va, w = scn.mission.airspeed_mps, scn.wind.steady.speed_mps
    d0 = 1 if scn.mission.orbit.direction == "cw" else -1
    g = orbit_geometry(radius_m, altitude_m, va, w, pitch_deg, d0)
    reasons = []
    limit = _roll_limit_deg()
    if g.bank_max_deg > limit:
        reasons.append(
            f"bank {g.bank_max_deg:.0f} deg at Vg {va + w:.1f} m/s > roll limit {limit:.0f} deg "
            f"(radius >= {(va + w) ** 2 / (GRAVITY_MPS2 * math.tan(math.radians(limit))):.0f} m)"
        )
    lo, hi = scn.gimbal.el_limits_deg
    if not lo <= g.gimbal_el_deg <= hi:
        reasons.append(f"gimbal el {g.gimbal_el_deg:.0f} deg outside gimbal.el_limits_deg [{lo:g}, {hi:g}]")
    from sim.world import target_size_of

    area = (scn.camera.fx_px * target_size_of(scn) / g.slant_range_m) ** 2 * math.sin(math.radians(g.depression_deg))
    if area < scn.detector.min_area_px:
        reasons.append(f"target {area:.1f} px^2 < detector.min_area_px {scn.detector.min_area_px}")
    dynamic = is_dynamic(scn, g.bank_deg)
    U, s_noise, s_bias = budget(scn, dynamic)
    nom = nominal_of(g, scn, d0)
    try:
        r95 = float(monte_carlo(nom, U, samples=mc_samples, seed=seed).r95_m)
        J = jacobian(nom)
    except ValueError as exc:
        reasons.append(f"line of sight misses the ground ({exc})")
        return Candidate(g, math.inf, math.inf, math.inf, math.inf, (math.nan, math.nan), dynamic, area, False, tuple(reasons), estimator)
    # 1. white noise, over the independent samples in the averaging time
    window = scn.orbit_period_s if estimator in ("kalman", "moving_average") else scn.duration_s
    n_frames = max(1.0, window * min(scn.camera.rate_hz, scn.telemetry.rate_hz))
    n_fixes = max(1.0, window * scn.telemetry.gps.rate_hz)
    counts = np.full(len(SOURCES), n_frames)
    counts[[5, 6]] = n_fixes
    noise = math.sqrt(max(0.0, float(np.trace(J @ np.diag(s_noise**2 / counts) @ J.T))))
    # 2. constant biases turning with the orbit: the remainder of the last partial orbit
    turn = _rotating_remainder(va * window / radius_m) if estimator not in ("kalman", "moving_average") else 0.0
    rotating = turn * math.sqrt(float(np.trace(J @ np.diag(s_bias**2) @ J.T)))
    # 3. what does not average out: crab (per direction, time-weighted) and a GPS bias
    crab = (
        sum(frac * crab_bias_ne_m(scn, radius_m, d) for d, frac in _directions(scn))
        if estimator not in ("kalman", "moving_average")
        else crab_bias_ne_m(scn, radius_m, _directions(scn)[-1][0])
    )
    fixed = math.hypot(float(np.linalg.norm(crab)), math.sqrt(2.0) * scn.telemetry.gps.horizontal_m.bias_sigma)
    return Candidate(
        g, r95, noise, rotating, fixed, (float(crab[0]), float(crab[1])), dynamic, area, not reasons, tuple(reasons), estimator
    )


def plan(
    scn: Scenario,
    *,
    estimator: str | None = None,
    radii_m: Iterable[float] = DEFAULT_RADII_M,
    altitudes_m: Iterable[float] = DEFAULT_ALTITUDES_M,
    pitch_deg: float = DEFAULT_PITCH_DEG,
    mc_samples: int = 20_000,
) -> Plan:
    """Evaluate every radius x altitude and pick the feasible one with the least predicted error."""
    est = estimator or scn.mission.center_estimator
    if est not in ESTIMATOR_MODELS:
        kinds = {e.name: e.kind for e in scn.estimators}
        est = kinds.get(est, est)
    if estimator is None and est not in ESTIMATOR_MODELS:  # the user never typed --estimator: say where it came from
        raise UavlocInputError(
            f"{scn.name}: mission.center_estimator is {scn.mission.center_estimator!r} (kind "
            f"{est!r}), which the planner has no error model for; pass --estimator with one of "
            f"{', '.join(ESTIMATOR_MODELS)} (e.g. --estimator true_average)"
        )
    radii, alts = [float(r) for r in radii_m], [float(a) for a in altitudes_m]
    if not radii or not alts:
        raise UavlocInputError("--radii and --altitudes need at least one value each")
    cands = tuple(evaluate(scn, r, a, estimator=est, pitch_deg=pitch_deg, mc_samples=mc_samples) for r in radii for a in alts)
    ok = [c for c in cands if c.feasible]
    best = min(ok, key=lambda c: c.predicted_m) if ok else None
    notes = []
    if scn.telemetry.flown_heading_source == "gps_course" and scn.wind.steady.speed_mps > 0:
        if scn.mission.orbit_pattern == "cw_then_ccw":
            notes.append(
                "GPS course as heading: the crab bias grows with the radius; flying cw then ccw "
                "(mission.orbit_pattern, as set) cancels it in proportion to the time flown each way"
            )
        else:
            notes.append(
                "GPS course as heading: the crab bias grows with the radius and does not average out "
                "(mission.orbit_pattern=cw_then_ccw cancels it)"
            )
    missing = unmodelled_errors(scn)
    if missing:
        notes.append("not in the prediction (it is a lower bound here; `uavloc plan --check` flies the candidates): " + "; ".join(missing))
    return Plan(scn.name, est, cands, best, tuple(notes))


def unmodelled_errors(scn: Scenario, scene=None) -> list[str]:
    """The error sources ``scn`` switches on that the planner's model (module docstring) leaves out,
    each as a short phrase naming its scenario key."""
    out = []
    t = scn.telemetry
    if t.model != "table_4_1":
        out.append(f"telemetry.model {t.model} (the prediction uses the telemetry.* Table 4.1 budget, not this model's GPS/IMU/EKF errors)")
    if scn.scene.target.motion.kind != "stationary":
        out.append(f"scene.target.motion {scn.scene.target.motion.kind} (the planner's target stays put)")
    if t.clock.offset_s or t.clock.jitter_sigma_s:
        out.append("telemetry.clock (image time-stamp offset and jitter)")
    if any(scn.gimbal.mount_misalignment_deg):
        out.append("gimbal.mount_misalignment_deg")
    cal = scn.camera.calibration_error
    if any((cal.fx_px, cal.fy_px, cal.ox_px, cal.oy_px)):
        out.append("camera.calibration_error")
    dist = scn.camera.distortion
    if any(dist.lens_k1_k2_p1_p2_k3) and tuple(dist.calibrated_k1_k2_p1_p2_k3 or ()) != tuple(dist.lens_k1_k2_p1_p2_k3):
        out.append("camera.distortion (lens distortion not calibrated out)")
    if scn.localization.ground == "flat":
        from sim.world import build_scene

        terrain = (scene or build_scene(scn)).terrain
        if not terrain.is_flat:
            h = terrain.heights_m
            out.append(
                f"terrain relief of {float(h.max() - h.min()):.0f} m under the flat ground of thesis eq. 3.13 "
                "(localization.ground: terrain intersects the map)"
            )
    if _faults_on(scn.faults):
        out.append("faults")
    return out


def _faults_on(spec) -> bool:
    """Any fault switched on: a non-zero probability or a window anywhere in the faults: section."""
    for v in spec.model_dump().values():
        for k, x in v.items():
            if (
                (k.endswith("_windows_s") and x)
                or (k.endswith("_probability_per_frame") and x)
                or (k.endswith("_probability_per_record") and x)
            ):
                return True
    return False


# --- check against flights ---------------------------------------------------------------------


@dataclass(frozen=True)
class CheckResult:
    estimator: str
    points: list  # dicts: radius_m, altitude_m, predicted_m, measured_m (mean), measured_mean_ci95_m,
    #               measured_median_m, measured_median_ci95_m, seeds, vs_predicted, raw_r95_m, raw_p95_m, runs
    spearman: float  # predicted vs measured for the estimator
    spearman_raw: float  # r95 vs pooled measured raw p95
    seeds: int
    duration_s: float
    failed: int
    seed_start: int = 0  # the seeds flown: seed_start .. seed_start + seeds - 1 (evaluation seeds: 100000 on)


def _check_job(doc: dict, overrides: tuple, index: int) -> dict:
    from sim.experiments.sweep import SweepPoint, run_point

    return run_point(doc, SweepPoint(index, overrides, (), 0), False)


def check_plan(
    scenario: str,
    *,
    radii_m=(40.0, 60.0, 90.0),
    altitudes_m=(45.0, 70.0, 110.0),
    seeds: int = 4,
    seed_start: int = 0,
    duration_s: float = 180.0,
    estimator: str | None = None,
    workers: int = 1,
    pitch_deg: float = DEFAULT_PITCH_DEG,
    overrides: tuple = (),
    on_run: Callable[[], None] | None = None,
) -> CheckResult:
    """Fly every radius x altitude for ``seeds`` seeds (analytic camera) and rank-correlate. Each point
    has the measured mean (``measured_m``, what is ranked) and median with their 95 % bootstrap intervals,
    the seed count, and where the median's interval lies against the prediction (``vs_predicted``)."""
    from scipy.stats import spearmanr

    from sim.harness.stats import bootstrap_interval, side_of

    from sim.experiments.sweep import (
        experiment_inputs,
        map_unordered,
        run_status,
        scenario_from_document,
    )

    doc, source, fixed = experiment_inputs(scenario, seeds, overrides, duration_s)
    base = scenario_from_document(doc, fixed, str(source))
    est = estimator or base.mission.center_estimator
    if est != "raw" and est not in [e.name for e in base.estimators]:
        raise UavlocInputError(f"--estimator {est!r} is not an estimators entry of {scenario}")
    kind = "raw" if est == "raw" else {e.name: e.kind for e in base.estimators}[est]
    jobs, keys = [], []
    for r in radii_m:
        for a in altitudes_m:
            for s in range(seed_start, seed_start + seeds):
                ov = fixed + (f"mission.orbit.radius_m={r}", f"mission.altitude_m={a}", f"initial.altitude_m={a}", f"seed={s}")
                scenario_from_document(doc, ov, str(source))  # every job valid before the first flight
                jobs.append((doc, ov, len(jobs)))
                keys.append((float(r), float(a)))
    rows: dict = {k: [] for k in keys}
    failed = 0
    for i, row in map_unordered(_check_job, jobs, workers=workers):
        if isinstance(row, BaseException) or run_status(row.get("termination")) != "ok":  # raised or left the envelope
            failed += 1
        else:
            rows[keys[i]].append(row)
        if on_run is not None:
            on_run()
    points = []
    for (r, a), rs in rows.items():
        if not rs:
            continue
        scn = scenario_from_document(doc, fixed + (f"mission.orbit.radius_m={r}", f"mission.altitude_m={a}"))
        c = evaluate(scn, r, a, estimator=kind, pitch_deg=pitch_deg)
        col = "raw_p95_error_m" if est == "raw" else f"{est}_final_error_m"
        meas = [x[col] for x in rs if x.get(col) is not None]
        raw = [x["raw_p95_error_m"] for x in rs if x.get("raw_p95_error_m") is not None]
        med_ci = bootstrap_interval(meas, "median")
        points.append(
            {
                "radius_m": r,
                "altitude_m": a,
                "predicted_m": c.predicted_m,
                "measured_m": float(np.mean(meas)) if meas else math.nan,  # the mean (the ranking is of means)
                "measured_mean_ci95_m": bootstrap_interval(meas, "mean"),
                "measured_median_m": float(np.median(meas)) if meas else math.nan,
                "measured_median_ci95_m": med_ci,
                "seeds": len(meas),
                # where the measured median's interval lies against the prediction: below, above, undecided
                "vs_predicted": side_of(med_ci, c.predicted_m),
                "raw_r95_m": c.raw_r95_m,
                "raw_p95_m": float(np.mean(raw)) if raw else math.nan,
                "runs": len(rs),
                "feasible": c.feasible,
            }
        )
    ok = [p for p in points if np.isfinite(p["measured_m"])]
    if len(ok) < 3:
        raise RuntimeError(f"plan check: only {len(ok)} grid points produced a result ({failed} runs failed)")
    rho = float(spearmanr([p["predicted_m"] for p in ok], [p["measured_m"] for p in ok]).statistic)
    rho_raw = float(spearmanr([p["raw_r95_m"] for p in ok], [p["raw_p95_m"] for p in ok]).statistic)
    return CheckResult(est, points, rho, rho_raw, seeds, duration_s, failed, seed_start)
