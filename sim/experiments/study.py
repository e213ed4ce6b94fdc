"""The thesis reproduction study: many seeds of ``thesis_orbit`` against chapters 4 and 5.

For each seed the flight is run twice, without and with the crosswind
rejection of thesis ch. 5 (``mission.reject_crosswind_deg``). Raw per-sample
errors are pooled over seeds and their 95th percentile is set beside the
Monte Carlo 95 % radius of :mod:`localization.sensitivity` evaluated at the
flown geometry (median gimbal and attitude of the pooled samples) with the
scenario's own error budget (U = 2 sigma). Filtered final errors are set
beside Table 5.1. Nothing here is tuned to match the thesis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from localization.sensitivity import Nominal, Uncertainty, monte_carlo
from sim.config.scenario import Scenario, load_scenario
from sim.experiments.sweep import map_unordered

# Thesis Table 5.1: converged error (m) without / with wind correction.
THESIS_TABLE_5_1 = {
    "true_average": (11.5, 10.9),
    "moving_average": (12.0, 11.9),
    "rls": (11.5, 10.9),
    "kalman": (12.2, 11.6),
}


def _total(e) -> float:
    return math.hypot(e.noise_sigma, e.bias_sigma)


def uncertainty_of(scn: Scenario) -> Uncertainty:
    """The scenario's error budget as Table 4.1 bounds (U = 2 sigma, noise and bias combined).

    Heading: with ``gps_course`` the reported heading is the ground course, so
    its error is the crab angle, asin(w_perp / Va), which over an orbit has an
    RMS of asin(w / Va) / sqrt(2); with ``true`` it is zero.
    """
    t = scn.telemetry
    att = 2 * _total(t.attitude.static_deg)
    crab_rms_deg = math.degrees(math.asin(min(1.0, scn.wind.steady.speed_mps / scn.mission.airspeed_mps))) / math.sqrt(2)
    yaw = {"ahrs": att, "true": 0.0, "gps_course": 2 * crab_rms_deg}[t.heading_source]
    gim = 2 * scn.gimbal.bias_sigma_deg
    gps = 2 * _total(t.gps.horizontal_m)
    pix = 2 * scn.camera.pixel_noise_px
    return Uncertainty(
        gimbal_az_deg=max(gim, 1e-9), gimbal_el_deg=max(gim, 1e-9), roll_deg=max(att, 1e-9),
        pitch_deg=max(att, 1e-9), yaw_deg=max(yaw, 1e-9), north_m=max(gps, 1e-9), east_m=max(gps, 1e-9),
        altitude_m=max(2 * _total(t.baro_altitude_m), 1e-9), pixel_x=max(pix, 1e-9), pixel_y=max(pix, 1e-9),
    )  # fmt: skip


def _run(scenario: str, overrides: tuple[str, ...], render: bool) -> dict:
    from sim.loop import run_scenario
    from sim.output.run_folder import compute_metrics, samples_frame

    scn = load_scenario(scenario, list(overrides))
    res = run_scenario(scn, render=render)
    df = samples_frame(res)
    used = df[df["used"].astype(bool)]
    return {
        "seed": scn.seed,
        "reject": scn.mission.reject_crosswind_deg,
        "metrics": compute_metrics(res),
        "err_m": used["err_m"].dropna().to_numpy(),
        "geometry": used[["gimbal_az_deg", "gimbal_el_deg", "roll_deg", "pitch_deg"]].to_numpy(),
    }


@dataclass(frozen=True)
class StudyResult:
    seeds: int
    reject_crosswind_deg: float
    raw_p95_m: dict  # {"without": x, "with": x}: pooled 95th percentile of raw errors
    mc_r95_m: float  # Monte Carlo 95 % radius at the flown geometry
    mc_nominal: Nominal
    filters: dict  # name -> {"without": (mean, std), "with": (mean, std), "thesis": (without, with)}
    runs: list  # per-run metrics rows

    @property
    def p95_over_r95(self) -> float:
        return self.raw_p95_m["without"] / self.mc_r95_m


def thesis_study(
    seeds: int = 20,
    *,
    scenario: str = "thesis_orbit",
    reject_crosswind_deg: float = 30.0,
    render: bool = False,
    duration_s: Optional[float] = None,
    workers: int = 1,
    scheduler: Optional[str] = None,
    on_run: Callable[[dict], None] | None = None,
    mc_samples: int = 100_000,
) -> StudyResult:
    base = load_scenario(scenario)
    extra = (f"duration_s={duration_s}",) if duration_s else ()
    jobs = []
    for seed in range(seeds):
        for reject in (None, reject_crosswind_deg):
            ov = extra + (f"seed={seed}", f"mission.reject_crosswind_deg={'null' if reject is None else reject}")
            jobs.append((scenario, ov, render))
    out = []
    for r in map_unordered(_run, jobs, workers=workers, scheduler=scheduler):
        out.append(r)
        if on_run is not None:
            on_run(r)
    without = [r for r in out if r["reject"] is None]
    with_ = [r for r in out if r["reject"] is not None]
    pooled = {k: np.concatenate([r["err_m"] for r in rs]) for k, rs in (("without", without), ("with", with_))}
    geom = np.median(np.concatenate([r["geometry"] for r in without]), axis=0)
    nominal = Nominal(gimbal_az_deg=float(geom[0]), gimbal_el_deg=float(geom[1]), roll_deg=float(geom[2]),
                      pitch_deg=float(geom[3]), yaw_deg=0.0, altitude_m=base.mission.altitude_m,
                      pixel_x=base.camera.width_px / 2, pixel_y=base.camera.height_px / 2, focal_px=base.camera.fx_px)
    mc = monte_carlo(nominal, uncertainty_of(base), samples=mc_samples, seed=0)
    filters = {}
    for name in [e.name for e in base.estimators]:
        row = {}
        for key, rs in (("without", without), ("with", with_)):
            vals = np.array([r["metrics"]["estimators"][name]["final_error_m"] for r in rs], float)
            vals = vals[np.isfinite(vals)]
            row[key] = (float(vals.mean()), float(vals.std(ddof=1)) if vals.size > 1 else 0.0) if vals.size else (math.nan, math.nan)
        row["thesis"] = THESIS_TABLE_5_1.get(name, (math.nan, math.nan))
        filters[name] = row
    runs = [{"seed": r["seed"], "reject_crosswind_deg": r["reject"], **{
        "raw_p95_error_m": r["metrics"]["raw"]["p95_error_m"],
        **{f"{n}_final_error_m": f["final_error_m"] for n, f in r["metrics"]["estimators"].items()}}} for r in out]
    return StudyResult(
        seeds=seeds,
        reject_crosswind_deg=reject_crosswind_deg,
        raw_p95_m={k: float(np.percentile(v, 95)) if v.size else math.nan for k, v in pooled.items()},
        mc_r95_m=float(mc.r95_m),
        mc_nominal=nominal,
        filters=filters,
        runs=sorted(runs, key=lambda r: (r["seed"], r["reject_crosswind_deg"] is not None)),
    )
