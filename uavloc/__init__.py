"""uavloc as a Python library: load a scenario, fly it, sweep it (walk-through: docs/python_api.md).

::

    import uavloc

    scn = uavloc.load_scenario("thesis_orbit", {"wind.steady.speed_mps": 4.0})
    run = uavloc.run(scn, seed=7, duration_s=90, render=False)   # nothing written
    run.metrics["estimators"]["kalman"]["final_error_m"]          # metres, metrics.json's mapping
    run.samples                                                   # samples.csv as a pandas DataFrame
    table = uavloc.sweep("wind_attitude", workers=2)              # results.csv as a DataFrame

``uavloc.run(..., out=DIR)`` writes exactly the folder ``uavloc run`` writes. Nothing here prints or
exits: bad input raises :class:`UavlocInputError` (a ValueError naming the file, the key and the fix)
before anything is flown or written; a run that fails part-way is reported in its :class:`Run`.
Units follow the scenario files: metres, seconds, m/s, degrees where the key says ``_deg``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from sim.config.errors import UavlocInputError
from sim.config.scenario import Scenario
from sim.experiments.sweep import SweepFailedError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Run", "Scenario", "SweepFailedError", "UavlocInputError", "__version__", "load_scenario", "run", "sweep"]


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("uavloc")
    except PackageNotFoundError:
        pass
    try:
        import tomllib

        with open(Path(__file__).resolve().parents[1] / "pyproject.toml", "rb") as fh:
            return str(tomllib.load(fh)["project"]["version"])
    except (ImportError, OSError, KeyError, ValueError):
        return "unknown"


__version__: str = _version()

Overrides = Sequence[str] | Mapping[str, Any] | str | None


def _override_list(overrides: Overrides) -> list[str]:
    """``"key.path=value"`` strings from a list of them (or one), or from a mapping of dotted keys to values."""
    if overrides is None:
        return []
    if isinstance(overrides, str):
        return [overrides]
    if isinstance(overrides, Mapping):
        from sim.experiments.sweep_spec import override_text

        bad = [k for k in overrides if not isinstance(k, str) or not k.strip()]
        if bad:
            raise UavlocInputError(
                f"overrides: keys must be dotted scenario key paths (text), e.g. 'wind.steady.speed_mps'; got {bad[0]!r}"
            )
        try:
            return [f"{k}={override_text(v)}" for k, v in overrides.items()]
        except Exception as exc:  # noqa: BLE001 (a value YAML cannot write: numpy scalars, objects)
            raise UavlocInputError(
                f"overrides: a value cannot be written as YAML ({exc}); give plain numbers, "
                "text, booleans, lists or dicts (e.g. float(x) for a numpy number)"
            ) from None
    out = list(overrides)
    bad = [a for a in out if not isinstance(a, str)]
    if bad:
        raise UavlocInputError(f"overrides: expected 'key.path=value' strings or a dict of key paths to values; got {bad[0]!r}")
    return out


def _revalidated(scn: Scenario, overrides: list[str]) -> Scenario:
    """``scn`` with ``overrides`` applied and validated again (the same checks as a file's)."""
    if not overrides:
        return scn
    from sim.experiments.sweep import scenario_from_document

    return scenario_from_document(scn.model_dump(mode="json"), overrides, source=f"the scenario {scn.name!r}")


def load_scenario(path_or_name: str | Path | Scenario, overrides: Overrides = None) -> Scenario:
    """The validated scenario: a YAML file, the name of one in ``scenarios/`` (``"thesis_orbit"``), or a
    Scenario to copy, with ``overrides`` applied: ``["wind.steady.speed_mps=4", ...]`` (values read
    as YAML) or ``{"wind.steady.speed_mps": 4.0}``. UavlocInputError (or FileNotFoundError for a
    missing file) naming the file, the key and the fix."""
    ov = _override_list(overrides)
    if isinstance(path_or_name, Scenario):
        return _revalidated(path_or_name, ov)
    from sim.config.scenario import load_scenario as _load

    return _load(path_or_name, ov)


@dataclass(frozen=True)
class Run:
    """One flight's outcome.

    ``status``: ``"done"``, ``"flight_failed"`` (left the envelope: ground contact, loss of control,
    orbit not held, left the scene; its figures are no result) or ``"failed"`` (an exception part-way:
    ``error``, with the partial outputs and, with a folder, its ``error.log``). ``metrics``:
    metrics.json's mapping (errors in metres, times in seconds; None if nothing flew); ``out``: the
    run folder (None: nothing written); ``files``: the files in it; ``result``: the loop's
    :class:`sim.loop.RunResult` (samples as rows, events, stage times)."""

    status: str
    metrics: dict | None = field(repr=False)
    out: Path | None = None
    files: tuple[str, ...] = ()
    error: BaseException | None = field(default=None, compare=False)
    error_log: str = ""
    result: Any = field(default=None, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        """True when the run flew its whole course (``status == "done"``)."""
        return self.status == "done"

    @cached_property
    def samples(self) -> pd.DataFrame:
        """samples.csv as a pandas DataFrame: one row per detection (``t_s`` s, ``err_m`` m, ``<name>_err_m``
        per estimator, ...: docs/outputs.md); empty when nothing flew."""
        import pandas as pd

        if self.result is None:
            return pd.DataFrame()
        from sim.output.run_folder import samples_frame

        return samples_frame(self.result)

    def final_error_m(self, estimator: str) -> float | None:
        """The estimator's last horizontal error against the truth (m), None if it never estimated."""
        try:
            return (self.metrics or {})["estimators"][estimator]["final_error_m"]
        except KeyError:
            names = ", ".join((self.metrics or {}).get("estimators", {})) or "none"
            raise KeyError(f"no estimator {estimator!r} in this run (estimators: {names})") from None


def _run_overrides(seed: int | None, duration_s: float | None) -> list[str]:
    import math

    ov = []
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise UavlocInputError(f"seed must be a whole number >= 0, got {seed!r}")
        ov.append(f"seed={seed}")
    if duration_s is not None:
        if isinstance(duration_s, bool) or not isinstance(duration_s, (int, float)) or not (math.isfinite(duration_s) and duration_s > 0):
            raise UavlocInputError(f"duration_s must be a positive number of seconds, got {duration_s!r}")
        ov.append(f"duration_s={duration_s}")
    return ov


def run(
    scenario: Scenario | str | Path,
    *,
    seed: int | None = None,
    duration_s: float | None = None,
    render: bool = True,
    out: str | Path | None = None,
    force: bool = False,
    recording: bool = True,
    plots: bool = True,
    progress: Callable[[float, float], None] | None = None,
) -> Run:
    """Fly ``scenario`` (a Scenario, or a file or name as :func:`load_scenario` takes) closed loop.

    ``seed``, ``duration_s`` (s): override the scenario's; ``render``: the rendered camera (EGL),
    else the analytic one (faster, no GPU); ``out``: None writes nothing at all (no recording, no
    plots), a folder gets exactly what ``uavloc run --out`` writes (``recording``: recording.rrd,
    ``plots``: the PNGs; refused if it holds another run's files unless ``force``);
    ``progress(sim_time_s, duration_s)`` is called about once per simulated second.

    Input errors raise UavlocInputError before anything is written. Ctrl-C raises KeyboardInterrupt
    (a loop over seeds stops), with the folder's partial outputs written and the partial
    :class:`sim.loop.RunResult` as ``exc.uavloc_result``.
    """
    from sim.harness.run_folder import fly, fly_to_folder

    ov = _run_overrides(seed, duration_s)
    if isinstance(scenario, Scenario):
        scn, source = _revalidated(scenario, ov), None
    elif isinstance(scenario, (str, Path)):
        from sim.config.scenario import resolve_scenario_path

        scn = load_scenario(scenario, ov)
        source = str(resolve_scenario_path(scenario)) + (f" (with {', '.join(ov)})" if ov else "")
    else:
        raise UavlocInputError(
            f"scenario: expected a Scenario (uavloc.load_scenario) or a scenario file or name, got {type(scenario).__name__}"
        )
    if out is None:
        res = fly(scn, render=render, progress=progress, source=source)
    else:
        res = fly_to_folder(scn, Path(out), render=render, recording=recording, plots=plots, force=force, progress=progress, source=source)
    if res.status == "interrupted":
        exc = KeyboardInterrupt(
            f"uavloc.run: interrupted at t = {res.sim_time_s:.2f} s" + (f"; partial outputs in {res.out}" if res.out is not None else "")
        )
        exc.uavloc_result = res.result
        raise exc
    return Run(res.status, res.metrics, res.out, res.files, res.error, res.error_log, res.result)


def sweep(
    spec: str | Path | Mapping[str, Any],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    out: str | Path | None = None,
    seeds: int | Sequence[int] | None = None,
    duration_s: float | None = None,
    render: bool | None = None,
) -> pd.DataFrame:
    """Run a sweep; the results table (results.csv's rows as a pandas DataFrame, sorted by ``index``:
    the swept keys, ``seed``, ``termination``, ``raw_*_error_m`` and ``<estimator>_final_error_m`` in m).

    ``spec``: a sweep file (path, or the name of one in ``scenarios/sweeps/``) or a mapping of the same
    keys (``{"scenario": "thesis_orbit", "grid": {"wind.steady.speed_mps": [0, 5]}, "seeds": 2}``;
    a relative scenario path is taken from the working directory); docs/sweeps.md. ``workers``: local
    Dask worker processes (1: in this process); ``scheduler``: a running Dask scheduler's address;
    ``out``: None runs without writing anything (the run log, manifest and results files are not
    made, so nothing resumes), a folder gets what ``uavloc sweep --out`` writes (and resumes there).
    ``seeds`` (a count from 0, or a list), ``duration_s`` (s), ``render``: override the spec's.

    Bad input raises UavlocInputError before any run; :class:`SweepFailedError` (its ``results`` the
    table) when every run failed. A run that failed alone is a row whose ``termination`` starts with
    ``error:``.
    """
    from sim.experiments.sweep import check_scheduler, run_sweep
    from sim.experiments.sweep_spec import find_sweep_file, prepare_sweep

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise UavlocInputError(f"workers must be a whole number >= 1, got {workers!r}")
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        if seeds < 1:
            raise UavlocInputError(f"seeds must be >= 1, got {seeds}")
        seeds = list(range(seeds))
    elif seeds is not None:
        seeds = list(seeds)
    if duration_s is not None:
        _run_overrides(None, duration_s)
    source = spec if isinstance(spec, Mapping) else find_sweep_file(spec)
    prep = prepare_sweep(source, seeds=seeds, duration_s=duration_s, render=render)
    if out is not None:
        from sim.output.outdir import check_out_dir

        out = check_out_dir(Path(out), option="out")
    if scheduler is not None:
        check_scheduler(scheduler)
    return run_sweep(
        str(prep.scenario_path),
        prep.grid,
        prep.seeds,
        out,
        fixed=prep.fixed,
        render=prep.render,
        workers=workers,
        scheduler=scheduler,
        samples=prep.samples or None,
        sweep_file=None if isinstance(spec, Mapping) else str(prep.sweep_path.resolve()),
    )
