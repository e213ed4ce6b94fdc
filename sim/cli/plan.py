"""`uavloc plan SCENARIO`: choose the orbit (radius x altitude) with the least predicted error."""

from __future__ import annotations

import argparse
import math
import shlex

from sim.cli.common import FittedTable, add_set_option, table_console
from sim.config.errors import UavlocInputError


def _floats(text: str, opt: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UavlocInputError(f"{opt} {text!r}: expected comma-separated numbers, e.g. {opt} 30,50,80") from None
    if not vals or any(not (math.isfinite(v) and v > 0) for v in vals):
        raise UavlocInputError(f"{opt} {text!r}: give positive numbers (m), e.g. {opt} 30,50,80")
    return vals


def _without_orbit(overrides: list[str]) -> list[str]:
    """The user's --set overrides, less the two the recommendation replaces."""
    return [o for o in overrides if o.split("=", 1)[0].strip() not in ("mission.orbit.radius_m", "mission.altitude_m")]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "plan",
        help="flight-path selection: predicted error over orbit radius x altitude, best feasible orbit",
        description="Predict the error of an estimator over candidate orbits from the thesis's ch.-4 error model "
        "and the scenario's error budget; flag infeasible orbits (roll limit, gimbal elevation, target size); "
        "with --check fly a radius x altitude grid and compare rankings (Spearman).",
    )
    p.add_argument("scenario", help="scenario YAML file, or the name of one in scenarios/ (e.g. thesis_orbit)")
    p.add_argument("--estimator", default=None, help="raw, true_average, rls, kalman or moving_average (default: mission.center_estimator)")
    p.add_argument("--radii", default=None, metavar="R1,R2,...", help="orbit radii, m")
    p.add_argument("--altitudes", default=None, metavar="H1,H2,...", help="orbit altitudes, m")
    p.add_argument("--pitch-deg", type=float, default=None, help="trim pitch in the orbit (default 10)")
    add_set_option(p, "a scenario override (repeatable)")
    p.add_argument("--check", action="store_true", help="fly the grid and rank-correlate predicted vs measured")
    p.add_argument("--seeds", type=int, default=None, help="--check: seeds per grid point (default 4)")
    p.add_argument(
        "--seed-start", type=int, default=None, metavar="START", help="--check: the first seed (default 0, or 100000 with --eval)"
    )
    p.add_argument(
        "--eval",
        action="store_true",
        help="--check: fly the evaluation seeds (100000 on), which no tuning looks at, instead of the tuning seeds (0-99): "
        "for figures to report",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="--check: seconds per run (180)")
    p.add_argument("--workers", type=int, default=None, help="--check: processes (at most 2 on a shared machine)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from rich.table import Table

    from sim.config.scenario import load_scenario
    from sim.experiments import plan as P

    pitch = P.DEFAULT_PITCH_DEG if args.pitch_deg is None else args.pitch_deg
    if not (math.isfinite(pitch) and -30.0 <= pitch <= 45.0):  # 90 deg is no orbit the Zagi can fly
        raise UavlocInputError(
            f"--pitch-deg must be a trim pitch in -30..45 deg (the Zagi trims near 8-10 deg at 13 m/s), got {args.pitch_deg}"
        )
    check_only = [f"--{k}" for k in ("seeds", "duration", "workers") if getattr(args, k) is not None]
    check_only += [f"--{k.replace('_', '-')}" for k in ("seed_start", "eval") if getattr(args, k) not in (None, False)]
    if args.check:
        args.seeds = 4 if args.seeds is None else args.seeds
        args.duration = 180.0 if args.duration is None else args.duration
        args.workers = 1 if args.workers is None else args.workers
        return _check(args, pitch)
    if check_only:  # the prediction flies nothing: these would be silently ignored
        raise UavlocInputError(
            f"{', '.join(check_only)}: only with --check (which flies the grid); the plan itself is a prediction and flies nothing"
        )
    radii = _floats(args.radii, "--radii") if args.radii else P.DEFAULT_RADII_M
    alts = _floats(args.altitudes, "--altitudes") if args.altitudes else P.DEFAULT_ALTITUDES_M
    scn = load_scenario(args.scenario, args.overrides)
    res = P.plan(scn, estimator=args.estimator, radii_m=radii, altitudes_m=alts, pitch_deg=pitch)
    t = Table(
        title=f"orbit plan for {scn.name}: predicted error of {res.estimator} "
        f"({scn.duration_s:g} s, {scn.mission.airspeed_mps:g} m/s, wind {scn.wind.steady.speed_mps:g} m/s)"
    )
    for c in (
        "radius m",
        "alt m",
        "bank deg",
        "el deg",
        "target px^2",
        "raw r95 m",
        "noise m",
        "rotating m",
        "fixed m",
        "predicted m",
        "feasible",
    ):
        t.add_column(c, justify="right" if c != "feasible" else "left")
    for c in res.candidates:
        g = c.geometry
        mark = "[bold green]best[/]" if c is res.best else ("yes" if c.feasible else "[red]no: " + "; ".join(c.reasons) + "[/]")
        if c.dynamic_attitude and c.feasible:
            mark += " (dynamic attitude errors)"
        t.add_row(
            f"{g.radius_m:g}",
            f"{g.altitude_m:g}",
            f"{g.bank_deg:.1f}",
            f"{g.gimbal_el_deg:.1f}",
            f"{c.target_area_px:.0f}",
            f"{c.raw_r95_m:.2f}",
            f"{c.noise_m:.2f}",
            f"{c.rotating_m:.2f}",
            f"{c.fixed_m:.2f}",
            f"{c.predicted_m:.2f}",
            mark,
        )
    con = table_console()
    con.print(FittedTable(t))
    for n in res.notes:
        con.print(f"note: {n}")
    if res.best is None:
        con.print("[red]no feasible orbit among the candidates[/]")
        return 1
    b = res.best
    con.print(
        f"recommended: radius {b.geometry.radius_m:g} m, altitude {b.geometry.altitude_m:g} m: predicted "
        f"{res.estimator} error {b.predicted_m:.2f} m (raw r95 {b.raw_r95_m:.2f} m); "
        f"fly it with: uavloc run {args.scenario} "
        + " ".join(f"--set {shlex.quote(o)}" for o in _without_orbit(args.overrides))
        + (" " if _without_orbit(args.overrides) else "")
        + f"--set mission.orbit.radius_m={b.geometry.radius_m:g} --set mission.altitude_m={b.geometry.altitude_m:g}"
    )
    return 0


def _check(args: argparse.Namespace, pitch: float) -> int:
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )
    from rich.table import Table

    from sim.experiments.plan import check_plan

    from sim.experiments.compare import EVAL_SEED_START, EVAL_SEEDS

    if args.workers < 1 or args.workers > 2:
        raise UavlocInputError(f"--workers must be 1 or 2, got {args.workers}")
    if args.eval and args.seed_start is not None:
        raise UavlocInputError("--eval flies the evaluation seeds from 100000 on: give --eval or --seed-start, not both")
    if args.eval and args.seeds > len(EVAL_SEEDS):
        raise UavlocInputError(
            f"--seeds {args.seeds}: the evaluation seeds are {EVAL_SEEDS.start}-{EVAL_SEEDS.stop - 1}; give at most {len(EVAL_SEEDS)}"
        )
    if args.seed_start is not None and args.seed_start < 0:
        raise UavlocInputError(f"--seed-start must be >= 0, got {args.seed_start}")
    seed_start = EVAL_SEED_START if args.eval else (args.seed_start or 0)
    radii = _floats(args.radii, "--radii") if args.radii else (40.0, 60.0, 90.0)
    alts = _floats(args.altitudes, "--altitudes") if args.altitudes else (45.0, 70.0, 110.0)
    n = len(radii) * len(alts) * args.seeds
    with Progress(
        TextColumn("[bold]plan --check"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as bar:
        task = bar.add_task("runs", total=n)
        res = check_plan(
            args.scenario,
            radii_m=radii,
            altitudes_m=alts,
            seeds=args.seeds,
            seed_start=seed_start,
            duration_s=args.duration,
            estimator=args.estimator,
            workers=args.workers,
            pitch_deg=pitch,
            overrides=tuple(args.overrides),
            on_run=lambda: bar.advance(task),
        )
    t = Table(
        title=f"plan check, {args.scenario}: {res.seeds} seed{'' if res.seeds == 1 else 's'} "
        f"({res.seed_start}-{res.seed_start + res.seeds - 1}) x "
        f"{res.duration_s:g} s per orbit (analytic camera); measured: median [95 % bootstrap interval] / mean [95 % "
        "interval] over the seeds, and where the median's interval lies against the prediction (below / above / "
        "undecided: it spans it)"
    )
    for c in (
        "radius m",
        "alt m",
        f"{res.estimator} predicted m",
        f"{res.estimator} measured m",
        "vs predicted",
        "raw r95 m",
        "raw p95 measured m (mean)",
        "seeds",
    ):
        t.add_column(c, justify="right")

    def ci(pair) -> str:
        lo, hi = pair if pair is not None else (float("nan"),) * 2
        return f" [{lo:.2f}, {hi:.2f}]" if lo == lo else ""

    for p in sorted(res.points, key=lambda p: (p["radius_m"], p["altitude_m"])):
        measured = (
            f"{p.get('measured_median_m', float('nan')):.2f}{ci(p.get('measured_median_ci95_m'))} / "
            f"{p['measured_m']:.2f}{ci(p.get('measured_mean_ci95_m'))}"
        )
        t.add_row(
            f"{p['radius_m']:g}",
            f"{p['altitude_m']:g}",
            f"{p['predicted_m']:.2f}",
            measured,
            str(p.get("vs_predicted", "undecided")),
            f"{p['raw_r95_m']:.2f}",
            f"{p['raw_p95_m']:.2f}",
            str(p.get("seeds", p["runs"])),
        )
    con = table_console()
    con.print(FittedTable(t))
    ok = res.spearman >= 0.8 - 1e-9  # a rank correlation of few points is exactly 0.8 but for rounding
    con.print(
        f"Spearman rho, {res.estimator} predicted vs measured: {res.spearman:.3f} "
        f"({'agrees' if ok else 'DISAGREES'}: threshold 0.8); raw r95 vs raw p95: {res.spearman_raw:.3f}; "
        f"failed runs: {res.failed}"
    )
    return 0 if ok else 1
