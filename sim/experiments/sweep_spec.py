"""Sweep files: a YAML document that describes a whole sweep (docs/sweeps.md).

::

    scenario: thesis_orbit            # a name from scenarios/, or a path relative to this file
    grid:                             # scenario key path -> list of values (cartesian product)
      wind.steady.speed_mps: [0, 2.24, 5]
    seeds: 5                          # seeds 0..4 per point, or a list: [1, 7, 9]
    duration_s: 120                   # optional: overrides the scenario's
    set: {telemetry.latency_s: 0.2}   # optional fixed overrides
    render: false                     # optional (default false: the analytic camera)
    random:                           # optional Monte Carlo points
      samples: 20
      method: lhs                     # lhs (scipy.stats.qmc.LatinHypercube) or uniform
      seed: 0
      keys:
        telemetry.attitude.static_deg.noise_sigma: {uniform: [0.5, 3.0]}
        camera.pixel_noise_px: {normal: [2.5, 0.5]}

The file is read with the strict YAML reader and validated with pydantic (unknown keys, wrong
types, bad ranges: errors naming the file and the key path). :func:`prepare_sweep` then builds the
scenario of EVERY point (grid combinations x random samples) before anything runs, so a grid value or
a sample the scenario would reject fails first, naming the sweep file and its key.

YAML values are typed; each becomes a ``key=value`` override written as YAML flow
(:func:`override_text`), which :func:`sim.config.scenario.apply_override` parses back to the same value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import Field, ValidationError, field_validator, model_validator

from sim.config.errors import UavlocInputError
from sim.config.schema_base import Strict, format_validation
from sim.config.yaml_io import read_yaml_mapping, reject_non_finite

# A YAML file with one of these at the top level is a sweep file (a scenario has none of them, so a
# sweep file with a typo, e.g. 'gird:', is still reported against the sweep schema, not the scenario's).
SWEEP_KEYS = ("grid", "random", "scenario")
MAX_POINTS = 100_000


def _check_key_path(k: str) -> str:
    parts = k.split(".")
    if not k or any(not p.strip() or p != p.strip() for p in parts):
        raise ValueError(f"key path {k!r} must be dotted scenario keys, e.g. wind.steady.speed_mps")
    if k == "seed":
        raise ValueError("'seed' is set per run from 'seeds:'; give the seeds there, not as a key")
    return k


class Distribution(Strict):
    """One sampled key: exactly one of ``uniform: [lo, hi]`` or ``normal: [mean, sigma]``."""

    uniform: tuple[float, float] | None = None
    normal: tuple[float, float] | None = None

    @field_validator("uniform", "normal", mode="before")
    @classmethod
    def _finite(cls, v):
        return reject_non_finite(v, "a bound")

    @model_validator(mode="after")
    def _one(self):
        given = [n for n in ("uniform", "normal") if getattr(self, n) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of uniform: [lo, hi] or normal: [mean, sigma]")
        if self.uniform is not None and not self.uniform[0] < self.uniform[1]:
            raise ValueError(f"uniform: [lo, hi] needs lo < hi, got {list(self.uniform)}")
        if self.normal is not None and not self.normal[1] > 0:
            raise ValueError(f"normal: [mean, sigma] needs sigma > 0, got {list(self.normal)}")
        return self

    def transform(self, u: np.ndarray) -> np.ndarray:
        """Map uniforms in [0, 1) onto this distribution (inverse CDF for the normal)."""
        if self.uniform is not None:
            lo, hi = self.uniform
            return lo + (hi - lo) * u
        from scipy.stats import norm

        mean, sigma = self.normal
        return norm.ppf(np.clip(u, 1e-12, 1 - 1e-12), loc=mean, scale=sigma)

    def cdf(self, x: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`transform` (for stratification checks)."""
        if self.uniform is not None:
            lo, hi = self.uniform
            return (np.asarray(x) - lo) / (hi - lo)
        from scipy.stats import norm

        return norm.cdf(x, loc=self.normal[0], scale=self.normal[1])


class RandomSpec(Strict):
    """Monte Carlo points: ``samples`` draws of ``keys``, Latin hypercube or independent uniform."""

    samples: int = Field(gt=0, le=MAX_POINTS)
    method: Literal["lhs", "uniform"] = "lhs"
    seed: int = Field(0, ge=0)
    keys: dict[str, Distribution] = Field(min_length=1)

    @field_validator("keys")
    @classmethod
    def _paths(cls, v: dict) -> dict:
        for k in v:
            _check_key_path(k)
        return v


class SweepSpec(Strict):
    scenario: str = Field(min_length=1, description="scenario name (scenarios/) or path relative to the sweep file")
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    seeds: int | list[int] = 5
    duration_s: float | None = Field(None, gt=0, le=36000)
    random: RandomSpec | None = None
    set: dict[str, Any] = Field(default_factory=dict)
    render: bool = False

    @field_validator("duration_s", mode="before")
    @classmethod
    def _finite_duration(cls, v):
        return reject_non_finite(v, "duration_s")

    @field_validator("seeds", mode="before")
    @classmethod
    def _seeds_not_bool(cls, v):
        if isinstance(v, bool) or (isinstance(v, list) and any(isinstance(s, bool) for s in v)):
            raise ValueError(f"seeds: a count or a list of seeds, not a yes/no ({v!r}); e.g. seeds: 5 or [1, 7, 9]")
        return v

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, v):
        if isinstance(v, int):
            if not 1 <= v <= MAX_POINTS:
                raise ValueError(f"seeds: a count must be 1..{MAX_POINTS}, got {v}")
            return v
        if not v:
            raise ValueError("seeds: the list is empty; give at least one seed")
        if any(s < 0 for s in v):
            raise ValueError("seeds must be >= 0")
        dup = sorted({s for s in v if v.count(s) > 1})
        if dup:
            raise ValueError(f"seeds {dup} listed twice")
        return v

    @field_validator("grid")
    @classmethod
    def _grid(cls, v: dict) -> dict:
        for k, vals in v.items():
            _check_key_path(k)
            if not vals:
                raise ValueError(f"grid key {k}: the list of values is empty")
            same = [
                float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else override_text(x) for x in vals
            ]  # 1 and 1.0 are the same value
            dup = sorted({override_text(x) for x, t in zip(vals, same) if same.count(t) > 1})
            if dup:
                raise ValueError(f"grid key {k}: value(s) {', '.join(dup)} listed twice")
        return v

    @field_validator("set")
    @classmethod
    def _set(cls, v: dict) -> dict:
        for k in v:
            _check_key_path(k)
        return v

    @model_validator(mode="after")
    def _shape(self):
        if not self.grid and self.random is None:
            raise ValueError("a sweep file needs 'grid:' (key path -> list of values) or 'random:' (or both)")
        owner: dict[str, str] = {}
        for where, keys in (("grid", self.grid), ("random.keys", self.random.keys if self.random else {}), ("set", self.set)):
            for k in keys:
                if k in owner:
                    raise ValueError(f"key {k} is given in both {owner[k]} and {where}; give it once")
                owner[k] = where
        if self.duration_s is not None and "duration_s" in owner:
            raise ValueError(f"duration_s is given at the top level and in {owner['duration_s']}; give it once")
        n = math.prod(len(v) for v in self.grid.values()) * (self.random.samples if self.random else 1)
        n *= self.seeds if isinstance(self.seeds, int) else len(self.seeds)
        if n > MAX_POINTS:
            raise ValueError(f"the sweep has {n} runs (more than {MAX_POINTS}); split it")
        return self

    def seed_list(self) -> list[int]:
        return list(range(self.seeds)) if isinstance(self.seeds, int) else list(self.seeds)


# --- values and samples ----------------------------------------------------------------------


def override_text(value: Any) -> str:
    """``value`` as YAML flow text: ``key=<text>`` parses back to ``value`` in apply_override."""
    text = yaml.dump(value, Dumper=_QuotingDumper, default_flow_style=True, width=1 << 30, sort_keys=False).strip()
    return text[:-4].rstrip() if text.endswith("\n...") else text  # a scalar's document-end marker


class _QuotingDumper(yaml.SafeDumper):
    """Strings that YAML 1.2 would read as something else (``1e3`` is a float there, as apply_override
    parses it) are double-quoted; others are written as PyYAML writes them."""


def _represent_str(dumper, v: str):
    from sim.config.yaml_io import loads_strict

    plain = yaml.safe_dump(v, default_flow_style=True).strip()
    plain = plain[:-4].rstrip() if plain.endswith("\n...") else plain
    try:
        same = loads_strict(plain) == v
    except yaml.YAMLError:
        same = False
    return dumper.represent_scalar("tag:yaml.org,2002:str", v, style=None if same else '"')


_QuotingDumper.add_representer(str, _represent_str)


def draw_samples(spec: RandomSpec) -> dict[str, np.ndarray]:
    """``{key: (samples,) values}``, reproducible for ``spec.seed``; keys in file order.

    ``lhs``: one ``scipy.stats.qmc.LatinHypercube`` design over all keys (each of the N strata of
    every key hit exactly once), then each column through its distribution's inverse CDF;
    ``uniform``: independent uniforms from ``numpy.random.default_rng(seed)``, transformed the same way.
    """
    keys = list(spec.keys)
    if spec.method == "lhs":
        from scipy.stats import qmc

        u = qmc.LatinHypercube(d=len(keys), rng=np.random.default_rng(spec.seed)).random(spec.samples)
    else:
        u = np.random.default_rng(spec.seed).random((spec.samples, len(keys)))
    return {k: spec.keys[k].transform(u[:, j]) for j, k in enumerate(keys)}


def sample_points(spec: RandomSpec) -> list[tuple[tuple[str, str], ...]]:
    """The samples as sweep points: per sample, ``(key, value text)`` for every sampled key."""
    drawn = draw_samples(spec)
    return [tuple((k, override_text(float(v[i]))) for k, v in drawn.items()) for i in range(spec.samples)]


# --- loading ---------------------------------------------------------------------------------


def looks_like_sweep_file(path: str | Path) -> bool:
    """A ``.yaml``/``.yml`` file whose top level has ``grid:``, ``random:`` or ``scenario:`` (a scenario
    file never does); an unreadable file is not (it is then reported as a scenario)."""
    p = Path(path)
    if p.suffix.lower() not in (".yaml", ".yml") or not p.is_file():
        return False
    try:
        data = read_yaml_mapping(p)
    except UavlocInputError:
        return False
    return any(k in data for k in SWEEP_KEYS)


def load_sweep_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file; UavlocInputError naming the file and the key path."""
    p = Path(path)
    if not p.is_file():
        raise UavlocInputError(f"{p}: no such sweep file")
    data = read_yaml_mapping(p, what="the top level must be a mapping with 'scenario:' and 'grid:' or 'random:'")
    return validate_sweep_spec(data, str(p))


def validate_sweep_spec(data: Mapping, source: str) -> SweepSpec:
    """A sweep file's mapping (e.g. given in Python) validated; UavlocInputError naming ``source`` and the key."""
    if not isinstance(data, Mapping):
        raise UavlocInputError(f"{source}: a sweep must be a mapping with 'scenario:' and 'grid:' or 'random:', got {type(data).__name__}")
    try:
        return SweepSpec.model_validate(dict(data))
    except ValidationError as exc:
        raise UavlocInputError(format_validation(source, exc, SweepSpec, what="the sweep file")) from None


# How a sweep given as a mapping is named in messages; its relative scenario paths are taken from the cwd.
SWEEP_MAPPING = "<sweep mapping>"


def find_sweep_file(name: str | Path) -> Path:
    """A sweep file given as a path, or by name as a shipped one (``scenarios/sweeps/NAME.yaml``);
    UavlocInputError naming what was looked for and the shipped files when there is none, or when
    the file is no sweep file (a scenario: no 'grid:', 'random:' or 'scenario:' at its top level)."""
    from sim.config.paths import SCENARIO_DIR

    p = Path(name)
    shipped = sorted(f.stem for f in (SCENARIO_DIR / "sweeps").glob("*.yaml"))
    found = next(
        (
            c
            for c in ([p] + ([SCENARIO_DIR / "sweeps" / f"{p.name}.yaml", SCENARIO_DIR / "sweeps" / p.name] if len(p.parts) == 1 else []))
            if c.is_file()
        ),
        None,
    )
    if found is None:
        from sim.config.scenario import resolve_scenario_path

        try:
            scenario = resolve_scenario_path(name)
        except FileNotFoundError:
            scenario = None
        if scenario is not None:
            raise UavlocInputError(
                f"{name}: not a sweep file but the scenario {scenario}; sweep it with a mapping "
                f"naming it, e.g. {{'scenario': '{name}', 'grid': {{'wind.steady.speed_mps': "
                "[0, 5]}, 'seeds': 5}"
            )
        raise UavlocInputError(
            f"{name}: no such sweep file (give a path, or the name of a shipped one in {SCENARIO_DIR / 'sweeps'}: {', '.join(shipped)})"
        )
    if not looks_like_sweep_file(found):
        raise UavlocInputError(
            f"{found}: not a sweep file (its top level has none of {', '.join(SWEEP_KEYS)}); "
            "a scenario is swept with a sweep file or mapping naming it under 'scenario:'"
        )
    return found


def resolve_sweep_scenario(spec: SweepSpec, sweep_path: Path) -> Path:
    """The scenario file: a path relative to the sweep file (or absolute), else a name from scenarios/."""
    from sim.config.scenario import resolve_scenario_path

    p = Path(spec.scenario)
    base = sweep_path.resolve().parent
    for c in [p] if p.is_absolute() else [base / p, base / f"{p}.yaml"]:
        if c.is_file():
            return c.resolve()
    if not p.is_absolute() and len(p.parts) == 1:
        try:
            return resolve_scenario_path(p.name if p.suffix else p)
        except FileNotFoundError as exc:
            raise UavlocInputError(f"{sweep_path}: key 'scenario': {exc}") from None
    raise UavlocInputError(
        f"{sweep_path}: key 'scenario': {spec.scenario!r} not found (looked relative to {base}; a bare name is looked up in scenarios/)"
    )


@dataclass(frozen=True)
class PreparedSweep:
    """Everything :func:`sim.experiments.sweep.run_sweep` needs, checked."""

    sweep_path: Path
    spec: SweepSpec
    scenario_path: Path
    grid: list[tuple[str, list[str]]]
    samples: list[tuple[tuple[str, str], ...]]
    seeds: list[int]
    fixed: tuple[str, ...]
    render: bool

    @property
    def n_runs(self) -> int:
        return math.prod(len(v) for _, v in self.grid) * max(1, len(self.samples)) * len(self.seeds)

    @property
    def keys(self) -> list[str]:
        return [k for k, _ in self.grid] + ([k for k, _ in self.samples[0]] if self.samples else [])


def prepare_sweep(
    path: str | Path | Mapping,
    *,
    seeds: list[int] | None = None,
    duration_s: float | None = None,
    extra_fixed: tuple[str, ...] = (),
    render: bool | None = None,
) -> PreparedSweep:
    """Load the sweep file (or validate a mapping of the same keys: messages name it
    :data:`SWEEP_MAPPING`, its relative scenario path is taken from the cwd), apply command-line
    overrides (``seeds``, ``duration_s``, extra ``--set``, ``render``) and validate EVERY point's
    scenario; UavlocInputError before anything runs."""
    from sim.experiments.sweep import (
        check_grid,
        check_samples,
        scenario_document,
        scenario_from_document,
    )

    if isinstance(path, Mapping):
        p = Path(SWEEP_MAPPING)
        spec = validate_sweep_spec(path, SWEEP_MAPPING)
    else:
        p = Path(path)
        spec = load_sweep_spec(p)
    scenario_path = resolve_sweep_scenario(spec, p)
    grid = [(k, [override_text(v) for v in vals]) for k, vals in spec.grid.items()]
    fixed = tuple(f"{k}={override_text(v)}" for k, v in spec.set.items()) + tuple(extra_fixed)
    dur = duration_s if duration_s is not None else spec.duration_s
    if dur is not None:
        if duration_s is not None and ("duration_s" in spec.set or "duration_s" in spec.grid):
            raise UavlocInputError(f"{p}: --duration given, but the file sets duration_s in 'set' or 'grid'")
        fixed += (f"duration_s={override_text(float(dur))}",)
    samples = sample_points(spec.random) if spec.random else []
    try:
        check_grid(grid, fixed)
        check_samples(samples, grid, fixed)
    except UavlocInputError as exc:
        raise UavlocInputError(f"{p}: {exc}") from None
    seeds = list(seeds) if seeds is not None else spec.seed_list()
    doc, _ = scenario_document(scenario_path)
    # Every combination (keys may constrain each other: the scenario is judged as a whole). When a
    # point fails, the message names the sweep file's key and value that fail on their own, if any.
    from sim.experiments.sweep import sweep_points

    def culprit() -> None:
        scenario_from_document(doc, fixed, f"{p}: key 'set' (scenario {scenario_path})")
        for k, vals in grid:
            for j, v in enumerate(vals):
                scenario_from_document(doc, fixed + (f"{k}={v}",), f"{p}: key 'grid.{k}' value {j + 1} ({v})")
        for i, smp in enumerate(samples):
            scenario_from_document(
                doc, fixed + tuple(f"{k}={v}" for k, v in smp), f"{p}: key 'random' sample {i} ({', '.join(f'{k}={v}' for k, v in smp)})"
            )

    for pt in sweep_points(grid, seeds[:1], fixed, samples):  # the seed never makes a point invalid
        try:
            scenario_from_document(doc, pt.overrides, f"{p}: point {pt.index}")
        except UavlocInputError as whole:
            try:
                culprit()
            except UavlocInputError as single:
                raise single from None
            raise whole from None
    return PreparedSweep(p, spec, scenario_path, grid, samples, seeds, fixed, spec.render if render is None else bool(render))


def run_sweep_file(
    path: str | Path,
    out_dir: Path,
    *,
    seeds: list[int] | None = None,
    duration_s: float | None = None,
    extra_fixed: tuple[str, ...] = (),
    render: bool | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    on_row=None,
):
    """Prepare (validate everything) and run (or resume) a sweep file into ``out_dir``."""
    from sim.experiments.sweep import run_sweep

    prep = prepare_sweep(path, seeds=seeds, duration_s=duration_s, extra_fixed=extra_fixed, render=render)
    return run_sweep(
        str(prep.scenario_path),
        prep.grid,
        prep.seeds,
        Path(out_dir),
        fixed=prep.fixed,
        render=prep.render,
        workers=workers,
        scheduler=scheduler,
        on_row=on_row,
        samples=prep.samples or None,
        sweep_file=str(prep.sweep_path.resolve()),
    )
