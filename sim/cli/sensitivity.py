"""`uavloc sensitivity`: the thesis's chapter-4 error analysis (Table 4.3, Gamma) plus Monte Carlo."""

from __future__ import annotations

import dataclasses
import json
import sys

from sim.config.errors import UavlocInputError

NOMINAL_HELP = "gimbal_az_deg, gimbal_el_deg, roll_deg, pitch_deg, yaw_deg, north_m, east_m, altitude_m, pixel_x, pixel_y, focal_px"


MAX_SAMPLES = 10_000_000  # Monte Carlo draws: about 0.8 GB of float64 at the bound


def _count(text: str) -> int:
    """A whole number of draws; ``1e6`` is accepted when it is whole."""
    import argparse
    import math

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v) or v != int(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number")
    return int(v)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sensitivity",
        help="reproduce the thesis's sensitivity study (Table 4.3, Gamma) with a Monte Carlo r95",
        description=(
            "Partial derivatives of the horizontal localization error by the slope method and by sequential "
            "perturbation at the nominal conditions of Table 4.2 with the uncertainties of Table 4.1, the RSS "
            "total Gamma (eq. 4.3), and a Monte Carlo propagation (sigma = U/2) giving the 95% error radius."
        ),
    )
    p.add_argument(
        "--set",
        dest="nominal",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help=f"override a nominal condition (repeatable); NAME is one of: {NOMINAL_HELP}",
    )
    p.add_argument(
        "--uncertainty",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a +-U bound of Table 4.1 (repeatable); NAME as for --set, without focal_px",
    )
    p.add_argument("--samples", type=_count, default=100_000, help="Monte Carlo draws (default 100000)")
    p.add_argument("--seed", type=int, default=0, help="Monte Carlo seed (default 0)")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON instead of the table")
    p.set_defaults(func=main)


def parse_assignments(items: list[str], cls, option: str) -> dict[str, float]:
    """NAME=VALUE strings -> {field: float}, checked against the dataclass ``cls``'s fields."""
    valid = [f.name for f in dataclasses.fields(cls)]
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            raise UavlocInputError(f"{option} {item!r}: expected NAME=VALUE, e.g. {option} {valid[0]}=1.5")
        if name not in valid:
            import difflib

            close = difflib.get_close_matches(name, valid, n=1, cutoff=0.5) or [v for v in valid if v.startswith(name)][:1]
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UavlocInputError(f"{option} {item!r}: unknown name {name!r}{hint}; valid names: {', '.join(valid)}")
        try:
            out[name] = float(value)
        except ValueError:
            raise UavlocInputError(f"{option} {item!r}: {value!r} is not a number") from None
    return out


def study_from_args(args):
    from localization.sensitivity import Nominal, Uncertainty, run_study

    if not 2 <= args.samples <= MAX_SAMPLES:
        raise UavlocInputError(f"--samples must be in 2..{MAX_SAMPLES} (each draw holds 10 numbers), got {args.samples}")
    if args.seed < 0:
        raise UavlocInputError(f"--seed must be >= 0, got {args.seed}")
    try:
        nominal = Nominal(**parse_assignments(args.nominal, Nominal, "--set"))
        uncertainty = Uncertainty(**parse_assignments(args.uncertainty, Uncertainty, "--uncertainty"))
        return run_study(nominal, uncertainty, samples=args.samples, seed=args.seed)
    except UavlocInputError:
        raise
    except ValueError as exc:
        raise UavlocInputError(str(exc)) from None


def to_json(study) -> dict:
    from localization.sensitivity import SOURCES, THESIS_GAMMA_M

    mc = study.monte_carlo
    thesis = {s.name: s for s in SOURCES}
    return {
        "partials": {
            p.name: {
                "slope": p.slope,
                "sp": p.sp,
                "unit": p.unit,
                "uncertainty": p.uncertainty,
                "slope_plus": p.slope_plus,
                "slope_minus": p.slope_minus,
                "share": mc.shares[p.name],
                "thesis_slope": thesis[p.name].thesis_slope,
                "thesis_sp": thesis[p.name].thesis_sp,
            }
            for p in study.partials
        },
        "gamma_m": {"slope": study.gamma_slope_m, "sp": study.gamma_sp_m, "thesis": dict(THESIS_GAMMA_M)},
        "monte_carlo": {
            "r95_m": mc.r95_m,
            "samples": mc.samples,
            "valid": mc.valid,
            "seed": mc.seed,
            "rms_m": mc.rms_m,
            "linearised_r95_m": study.linearised_r95_m,
            "shares": mc.shares,
        },
        "nominal": dataclasses.asdict(study.nominal),
        "uncertainty": dataclasses.asdict(study.uncertainty),
        "target_ne_m": [float(v) for v in study.target_ne_m],
        "lambda_m": study.lam_m,
    }


def render(study) -> None:
    from rich.console import Console
    from rich.table import Table

    from localization.sensitivity import SOURCES, THESIS_GAMMA_M

    mc = study.monte_carlo
    t = Table(title="Estimated partial derivatives dF/d* (thesis Table 4.3)")
    for col in ("source", "thesis slope", "ours slope", "thesis SP", "ours SP", "unit", "U", "share"):
        t.add_column(col, justify="left" if col in ("source", "unit") else "right", no_wrap=True)
    for s, p in zip(SOURCES, study.partials):
        t.add_row(p.name, f"{s.thesis_slope:.2f}", f"{p.slope:.3f}", f"{s.thesis_sp:.2f}", f"{p.sp:.3f}", p.unit,
                  f"{p.uncertainty:g}", f"{100 * mc.shares[p.name]:.1f}%")  # aligned by hand # fmt: skip
    t.add_section()
    t.add_row("Gamma (m)", f"{THESIS_GAMMA_M['slope']:.1f}", f"{study.gamma_slope_m:.2f}",
              f"{THESIS_GAMMA_M['sp']:.1f}", f"{study.gamma_sp_m:.2f}", "m", "", "")  # aligned by hand # fmt: skip
    con = Console()
    if not con.is_terminal:
        con = Console(width=100)  # pipes and captured output: no wrapping at 80 columns
    from sim.cli.common import FittedTable

    con.print(FittedTable(t))
    n, e = study.target_ne_m
    con.print(f"nominal target: north {n:.3f} m, east {e:.3f} m, lambda {study.lam_m:.3f} m")
    con.print(
        f"Monte Carlo (sigma = U/2, {mc.valid}/{mc.samples} valid draws, seed {mc.seed}): "
        f"r95 = {mc.r95_m:.2f} m, rms = {mc.rms_m:.2f} m\n"
        f"linearised (numeric Jacobian) r95 = {study.linearised_r95_m:.2f} m; "
        "share = each source's part of the mean squared error, one source at a time"
    )


def main(args) -> int:
    study = study_from_args(args)
    if args.json:
        json.dump(to_json(study), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        render(study)
    return 0
