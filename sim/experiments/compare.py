"""The methods comparison: scenarios (rows) x localization methods (columns), final error over seeds.

Rows and methods are small data tables (:data:`ROWS`, :data:`METHODS`): add an entry to extend
the comparison. A method is a set of scenario overrides plus, optionally, extra estimators, and
names the estimator whose final error fills its cell. ``all`` switches every *available* method
on together (all overrides, all extra estimators) and reports the row's ``all_estimator``
(``true_average`` if that estimator is not among the methods compared).

Availability: a row whose scenario file does not exist, or a method whose override keys are not
in the scenario schema yet (or do not validate), gives ``n/a (not available)`` cells instead of
an error; the reason is kept in ``comparison.csv``'s ``note`` column.

Each cell is the median and 95th percentile of the final horizontal error (m) of its estimator
over the seeds (analytic camera; the rows of :attr:`Row.render`, e.g. kestrel_2005_map: rendered).

The comparison's folder is resumable (:mod:`sim.harness.resume`, :data:`SPEC`): ``comparison.json``
(:func:`manifest`) and ``runs.jsonl``, one line per cell run keyed by :func:`run_key`
(:func:`log_row`); runs.csv (:func:`write_runs_csv`), comparison.csv and comparison.md are written
from it (``uavloc compare``, sim/cli/compare.py).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim.config.errors import UavlocInputError
from sim.harness.resume import Resumable, manifest_text, scene_hashes, versions
from sim.harness.stats import bootstrap_interval

NA = "n/a (not available)"


@dataclass(frozen=True)
class Row:
    name: str
    scenario: str
    overrides: tuple[str, ...] = ()
    all_estimator: str = "bias_ls_crab"  # the estimator the ``all`` column reports
    moving: bool = False  # a moving target: the methods whose estimator assumes a fixed point are n/a
    render: bool = False  # flown with the rendered camera (registration needs images); else analytic

    @property
    def opt_in(self) -> bool:
        """Flown only when named (``--rows``): a rendered row is minutes a flight, not part of the default table."""
        return self.render


@dataclass(frozen=True)
class Method:
    name: str
    overrides: tuple[str, ...] = ()
    estimator: str = "true_average"  # whose final error the cell reports
    # extra estimators flown beside true_average: a kind (name = kind), or "name=kind {params}" with
    # params a YAML flow mapping, e.g. "tri_heading=triangulation {heading_harmonics: 1}"
    estimators: tuple[str, ...] = ()
    stationary_only: bool = False  # its estimator models a fixed target point (n/a on a moving row)
    registration_only: bool = False  # needs the map registration (a rendered row whose scenario has it)

    @property
    def opt_in(self) -> bool:
        """Flown only when named (``--methods``): n/a on every row of the default table."""
        return self.registration_only


ROWS: tuple[Row, ...] = (
    Row("thesis_orbit", "thesis_orbit"),
    Row("crosswind", "crosswind"),
    Row("hilly", "hilly"),
    Row("moving_target", "moving_target", all_estimator="cv_kalman", moving=True),
    Row("moving_target_5mps", "moving_target_fast", all_estimator="imm", moving=True),  # the orbit follows its imm
    Row("latency_0.5s", "thesis_orbit", ("telemetry.latency_s=0.5",)),
    Row("kestrel_2005", "kestrel_2005"),
    Row("kestrel_2005_map", "kestrel_2005_map", render=True),  # registration to the map: rendered frames
    Row("hilly_map", "hilly_map", render=True),  # registration on relief (orthophoto + DEM): rendered frames
)

METHODS: tuple[Method, ...] = (
    Method("thesis"),  # the thesis pipeline: true_average, everything else as the scenario says
    Method("wind_estimate", ("localization.wind=estimate",)),
    # the wind estimate with samples kept uniformly in orbit angle (not in time: the upwind side is slower)
    Method("wind_angle", ("localization.wind=estimate", "localization.orbit_weighting=angle")),
    Method("terrain", ("localization.ground=terrain",)),
    Method("latency_comp", ("telemetry.compensate_latency=true",)),
    Method("triangulation", (), "triangulation", ("triangulation",), stationary_only=True),
    # the rays with the wind estimate's crab correction (the crab angle is what triangulation cannot average)
    Method("triangulation_wind", ("localization.wind=estimate",), "triangulation", ("triangulation",), stationary_only=True),
    # the crab angle fitted by the triangulation itself (heading error = harmonics of the course)
    Method("triangulation_heading", (), "tri_heading", ("tri_heading=triangulation {heading_harmonics: 1}",), stationary_only=True),
    Method("bias_ls", ("mission.orbit_pattern=cw_then_ccw",), "bias_ls", ("bias_ls",), stationary_only=True),
    # bias_ls with the crab (w / Va) among its unknowns and the pixel sigma from its residuals
    Method(
        "bias_ls_crab",
        ("mission.orbit_pattern=cw_then_ccw",),
        "bias_ls_crab",
        ("bias_ls_crab=bias_ls {crab: true, adapt_sigma: true}",),
        stationary_only=True,
    ),
    Method("cv_kalman", (), "cv_kalman", ("cv_kalman",)),
    Method("imm", (), "imm", ("imm",)),
    # the target's registered fixes (frames registered to the operator's map), information-weighted
    Method("map_registration", (), "map_registration", ("map_registration",), stationary_only=True, registration_only=True),
    # every observation with the registered pose instead of the telemetry's (true_average reported)
    Method("registered_pose", ("localization.registered_pose=true",), registration_only=True),
    # ... and the line of sight from it met with the operator's elevation model (relief: hilly_map)
    Method("registered_pose_terrain", ("localization.registered_pose=true", "localization.ground=terrain"), registration_only=True),
    # ... and only the frames with a registered pose (localization.registration.unregistered: drop)
    Method(
        "registered_pose_terrain_drop",
        ("localization.registered_pose=true", "localization.ground=terrain", "localization.registration.unregistered=drop"),
        registration_only=True,
    ),
)
ALL = "all"


def schema_has(key: str) -> bool:
    """Is the dotted key a field path of the scenario schema (``estimators`` counts as a leaf)?"""
    from pydantic import BaseModel

    from sim.config.scenario import Scenario

    model = Scenario
    for part in key.split("."):
        f = model.model_fields.get(part)
        if f is None:
            return False
        ann = f.annotation
        model = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
        if model is None:
            return part == key.split(".")[-1]
    return True


def _estimator_entry(spec: str) -> tuple[str, str]:
    """(kind, YAML flow entry) of a Method.estimators item: "kind" or "name=kind {params}"."""
    name, eq, rest = spec.partition("=")
    if not eq:
        return spec, f"{{name: {spec}, kind: {spec}}}"
    kind, _, params = rest.strip().partition(" ")
    return kind, f"{{name: {name}, kind: {kind}" + (f", params: {params.strip()}}}" if params.strip() else "}")


def _entry_name(spec: str) -> str:
    """The estimator name of a Method.estimators item ("kind" or "name=kind {params}")."""
    return spec.partition("=")[0].strip()


# method estimators whose scenario entry (same name), when the row's scenario has one, is flown as the
# scenario sets it: the map registration's settings belong to its scene (hilly_map's median gate)
_SCENARIO_OWN = ("map_registration",)


def _estimators_override(kinds: tuple[str, ...], centre_entry: dict | None = None, doc: dict | None = None) -> tuple[str, ...]:
    """``estimators=[...]``: true_average, the method's extra estimators and, when the row's scenario
    flies its orbit on another estimator (``centre_entry``, its scenario entry), that one too, so the
    orbit keeps following it. A method estimator of the same name as that entry is the scenario's
    own, tuned entry (moving_target's cv_kalman, moving_target_fast's imm), not a default one; so is
    one named in ``_SCENARIO_OWN`` that the scenario ``doc`` lists."""
    if not kinds:
        return ()
    centre = None if centre_entry is None else centre_entry["name"]
    own = json.dumps(centre_entry) if centre_entry is not None else None  # JSON is YAML flow
    listed = {e.get("name"): e for e in (doc or {}).get("estimators") or () if isinstance(e, dict) and e.get("name") in _SCENARIO_OWN}

    def entry(k: str) -> str:
        name = _entry_name(k)
        if name == centre:
            return own
        if name in listed and k == name and listed[name].get("params"):
            return json.dumps(listed[name])
        return _estimator_entry(k)[1]

    items = ["{name: true_average, kind: true_average}"] + [entry(k) for k in kinds]
    if centre is not None and centre not in {_entry_name(k) for k in kinds}:
        items.append(own)
    return ("estimators=[" + ", ".join(items) + "]",)


def _centre_entry(doc: dict | None) -> dict | None:
    """The scenario's entry of its orbit-centre estimator when that is not true_average, else None."""
    if doc is None:
        return None
    name = (doc.get("mission") or {}).get("center_estimator")
    if name in (None, "true_average"):
        return None
    return next((e for e in doc.get("estimators") or () if e.get("name") == name), None)


@dataclass(frozen=True)
class Cell:
    row: str
    method: str
    estimator: str
    overrides: tuple[str, ...]
    available: bool
    note: str = ""
    errors_m: tuple = field(default_factory=tuple)
    failed: int = 0
    seeds: tuple = field(default_factory=tuple)  # the seed of each errors_m entry (same order)

    @property
    def median_m(self) -> float:
        return float(np.median(self.errors_m)) if self.errors_m else math.nan

    @property
    def p95_m(self) -> float:
        return float(np.percentile(self.errors_m, 95)) if self.errors_m else math.nan

    @property
    def mean_m(self) -> float:
        return float(np.mean(self.errors_m)) if self.errors_m else math.nan

    def interval_m(self, statistic: str = "median") -> tuple[float, float]:
        """The 95 % bootstrap interval of the cell's median (or ``"mean"``) over its seeds, m."""
        return bootstrap_interval(self.errors_m, statistic)

    def text(self) -> str:
        if not self.available:
            return NA
        if not self.errors_m:
            return "no result" + (f" ({self.failed} failed)" if self.failed else "")
        lo, hi = self.interval_m()
        ci = f" [{lo:.2f}, {hi:.2f}]" if math.isfinite(lo) else ""
        return f"{self.median_m:.2f}{ci} / {self.p95_m:.2f}"


def paired_p_value(a: Cell, b: Cell) -> float:
    """The two-sided Wilcoxon signed-rank p-value of cell ``a`` against cell ``b`` on the seeds both
    have (the same flights' seeds: a paired test); NaN for fewer than 5 common seeds or no differences."""
    ea, eb = dict(zip(a.seeds, a.errors_m)), dict(zip(b.seeds, b.errors_m))
    common = sorted(set(ea) & set(eb))
    d = np.array([ea[s] - eb[s] for s in common], float)
    if len(common) < 5 or not np.any(d != 0):
        return math.nan
    from scipy.stats import wilcoxon

    return float(wilcoxon(d).pvalue)


def _method_available(m: Method) -> str | None:
    missing = [o.partition("=")[0] for o in m.overrides if not schema_has(o.partition("=")[0])]
    if missing:
        return f"key(s) not in the scenario schema yet: {', '.join(missing)}"
    from localization.estimators.base import builtin_kinds

    unknown = [k for k in (_estimator_entry(e)[0] for e in m.estimators) if k not in builtin_kinds()]
    return f"estimator kind(s) not built in: {', '.join(unknown)}" if unknown else None


def plan_cells(rows=ROWS, methods=METHODS, *, include_all: bool = True, fixed: tuple[str, ...] = ()) -> list:
    """Every (row, method) cell with its overrides and availability (nothing flown)."""
    from sim.experiments.sweep import scenario_document, scenario_from_document

    cells = []
    for row in rows:
        try:
            doc, source = scenario_document(row.scenario)
        except FileNotFoundError:
            doc, source = None, None
        cols = list(methods)
        if include_all:
            avail = [
                m
                for m in methods
                if _method_available(m) is None and not (row.moving and m.stationary_only) and not (m.registration_only and not row.render)
            ]
            kinds = tuple(dict.fromkeys(k for m in avail for k in m.estimators))
            ov = tuple(dict.fromkeys(o for m in avail for o in m.overrides))
            names = {_entry_name(k) for k in kinds}
            est = row.all_estimator if row.all_estimator in names else "true_average"  # fall back to the thesis's
            cols.append(Method(ALL, ov, est, kinds))
            fallback = (
                ""
                if est == row.all_estimator
                else (f"reports true_average: the row's estimator {row.all_estimator} is not among the chosen methods")
            )
        for m in cols:
            ov = fixed + row.overrides + m.overrides + _estimators_override(m.estimators, _centre_entry(doc), doc)
            if doc is None:
                cells.append(Cell(row.name, m.name, m.estimator, ov, False, f"scenario {row.scenario!r} not found"))
                continue
            why = _method_available(m) if m.name != ALL else None
            if why is None and row.moving and m.stationary_only:
                why = "its estimator assumes a stationary target"
            if why is None and m.registration_only and not row.render:
                why = "it needs frames registered to a map (a rendered row with localization.registration)"
            if why is None:
                try:
                    scenario_from_document(doc, ov, str(source))
                except UavlocInputError as exc:
                    why = f"does not validate: {str(exc).splitlines()[0]}"
            note = why or (fallback if m.name == ALL else "")
            cells.append(Cell(row.name, m.name, m.estimator, ov, why is None, note))
    return cells


FLIGHT_FAILED = "the flight failed"  # a cell run's failure that is its result (the flight left its envelope)


def _cell_job(doc: dict, overrides: tuple, seed: int, estimator: str, render: bool = False) -> float | None:
    from sim.experiments.sweep import SweepPoint, row_failed, run_point, run_status

    row = run_point(doc, SweepPoint(0, overrides + (f"seed={seed}",), (), seed), render)
    if row_failed(row):
        raise RuntimeError(row["termination"])
    if run_status(row["termination"]) == "flight_failed":  # its figures are no result: a failed run of the cell
        raise RuntimeError(f"{FLIGHT_FAILED}: {row['termination']}")
    return row.get(f"{estimator}_final_error_m")


def _group_job(
    doc: dict, overrides: tuple, seed: int, estimators: tuple[str, ...], separate: tuple[tuple, ...], render: bool = False
) -> list:
    """One flight for several cells that fly alike (see :func:`flight_groups`): the final error of each
    cell's ``estimators[i]``. If that flight fails for a reason other than its envelope (an estimator
    raised, say), each cell is flown on its own with its own overrides ``separate[i]``, so that one
    cell's failure is not the others'. Per cell: a float, None, or the exception of its run. ``render``:
    the rendered camera (the row's :attr:`Row.render`)."""
    from sim.experiments.sweep import SweepPoint, row_failed, run_point, run_status

    if len(estimators) > 1:
        row = run_point(doc, SweepPoint(0, overrides + (f"seed={seed}",), (), seed), render)
        if run_status(row.get("termination")) == "flight_failed":  # the same flight for every cell: failed for each
            return [RuntimeError(f"{FLIGHT_FAILED}: {row['termination']}") for _ in estimators]
        if not row_failed(row):
            return [row.get(f"{e}_final_error_m") for e in estimators]
    out = []
    for ov, e in zip(separate, estimators):
        try:
            out.append(_cell_job(doc, ov, seed, e, render))
        except Exception as exc:  # noqa: BLE001 (reported per cell, as map_unordered does per task)
            out.append(exc)
    return out


_EST = "estimators="


def flight_groups(cells: list, docs: dict[str, dict]) -> list[tuple[tuple, list[int]]]:
    """Cells that fly the same flight, grouped: ``[(overrides of the shared flight, [cell index, ...])]``.

    Estimators only ride along (the orbit centre follows the scenario's ``mission.center_estimator``,
    which every cell of a row keeps): two cells whose overrides differ only in their ``estimators``
    list fly the same aircraft, see the same frames and give every estimator the same observations,
    so one flight with the union of their lists gives each cell's estimator the same final error,
    bit for bit, as its own flight (tests/test_compare_resume.py checks it). Entries are compared as
    validated (name, kind, params); two cells that give one name different entries stay apart."""
    from sim.experiments.sweep import scenario_from_document

    groups: list[tuple[tuple, dict[str, dict], list[int]]] = []
    for ci, c in enumerate(cells):
        if not c.available:
            continue
        base = tuple(o for o in c.overrides if not o.startswith(_EST))
        scn = scenario_from_document(docs[c.row], c.overrides)
        entries = {e.name: e.model_dump(mode="json") for e in scn.estimators}
        for key, union, members in groups:
            if key == (c.row, base) and all(union.get(n, v) == v for n, v in entries.items()):
                union.update(entries)
                members.append(ci)
                break
        else:
            groups.append(((c.row, base), dict(entries), [ci]))
    out = []
    for (_, base), union, members in groups:
        if len(members) == 1:
            out.append((cells[members[0]].overrides, members))
        else:  # JSON is YAML flow: the override reads back as the same entries
            out.append((base + (_EST + json.dumps(list(union.values())),), members))
    return out


def run_comparison(
    *,
    seeds: int = 20,
    workers: int = 1,
    duration_s: float | None = None,
    rows=None,
    methods=None,
    include_all: bool = True,
    on_run: Callable[[], None] | None = None,
    on_plan: Callable[[int], None] | None = None,
    on_result: Callable[[Cell, int, object], None] | None = None,
    done: dict | None = None,
    seed_start: int = 0,
) -> list:
    """Fly every available cell for ``seeds`` seeds; the cells with their final errors.

    Cells that differ only in the estimators riding along share one flight per seed
    (:func:`flight_groups`). ``on_plan(n)`` gets the number of cell runs, ``on_run()`` is called as
    each cell run's result arrives, and ``on_result(cell, seed, result)`` with it (``result``: the
    final error in m, None, or the exception), so a caller can keep what was flown if the comparison
    is stopped. ``done`` maps :func:`run_key` of runs already flown (an earlier, stopped comparison)
    to their result (final error in m, or None for a failed run): those are taken, not flown again."""
    rows = select(None, ROWS, "rows") if rows is None else rows  # the default table (no opt-in rows or methods)
    methods = select(None, METHODS, "methods") if methods is None else methods
    from sim.experiments.sweep import (
        check_seed_count,
        map_unordered,
        run_overrides,
        scenario_document,
    )

    check_seed_count(seeds)
    fixed = run_overrides((), duration_s)
    cells = plan_cells(rows, methods, include_all=include_all, fixed=fixed)
    docs = {r.name: scenario_document(r.scenario)[0] for r in rows if any(c.row == r.name and c.available for c in cells)}
    done = done or {}
    errs: dict[int, list] = {i: [] for i in range(len(cells))}
    seeds_of: dict[int, list] = {i: [] for i in range(len(cells))}
    failed: dict[int, int] = {i: 0 for i in range(len(cells))}
    for ci, c in enumerate(cells):
        for s in range(seed_start, seed_start + seeds) if c.available else ():
            key = run_key(c, s)
            if key not in done:
                continue
            if done[key] is None:
                failed[ci] += 1
            else:
                errs[ci].append(float(done[key]))
                seeds_of[ci].append(s)
    rendered = frozenset(r.name for r in rows if r.render)
    jobs, owner = _flights(cells, docs, range(seed_start, seed_start + seeds), done, rendered)
    if on_plan is not None:
        on_plan(sum(len(o) for o in owner))
    for j, res in map_unordered(_group_job, jobs, workers=workers):
        seed = jobs[j][2]
        results = [res] * len(owner[j]) if isinstance(res, BaseException) else res
        for ci, r in zip(owner[j], results):
            if on_result is not None:
                on_result(cells[ci], seed, r)
            if isinstance(r, BaseException) or r is None:
                failed[ci] += 1
            else:
                errs[ci].append(float(r))
                seeds_of[ci].append(seed)
            if on_run is not None:
                on_run()
    out = []
    for i, c in enumerate(cells):  # each cell's errors in seed order
        order = sorted(range(len(errs[i])), key=lambda k: seeds_of[i][k])
        out.append(
            Cell(
                c.row,
                c.method,
                c.estimator,
                c.overrides,
                c.available,
                c.note,
                tuple(errs[i][k] for k in order),
                failed[i],
                tuple(seeds_of[i][k] for k in order),
            )
        )
    return out


def _flights(
    cells: list, docs: dict[str, dict], seed_range: range, done, rendered: frozenset = frozenset()
) -> tuple[list[tuple], list[list[int]]]:
    """(the flights still to fly, the cells each one serves): the runs of :func:`flight_groups` not in
    ``done``, seed by seed (the progress bar's estimate holds from the first seed on), and within a seed
    the longest flights first (the batch fits of bias_ls cost about a flight each), so that the workers
    do not end on long ones one by one. ``rendered``: the rows flown with the rendered camera (their
    jobs carry ``render=True`` as a sixth element)."""
    jobs, owner = [], []
    for overrides, members in flight_groups(cells, docs):
        for s in seed_range:
            todo = [ci for ci in members if run_key(cells[ci], s) not in done]
            if not todo:
                continue
            flight = overrides if len(todo) == len(members) or len(todo) > 1 else cells[todo[0]].overrides
            ests, ovs = tuple(cells[ci].estimator for ci in todo), tuple(cells[ci].overrides for ci in todo)
            job = (docs[cells[todo[0]].row], flight, s, ests, ovs)
            jobs.append(job + (True,) if cells[todo[0]].row in rendered else job)
            owner.append(todo)
    order = sorted(range(len(jobs)), key=lambda j: (jobs[j][2], -_cost(cells, owner[j], jobs[j][1])))
    return [jobs[j] for j in order], [owner[j] for j in order]


def _cost(cells: list, members: list[int], overrides: tuple) -> float:
    """A rough cost of one flight, in flights: 1, plus 1.5 for each bias_ls estimator it carries."""
    n = sum(o.count('"kind": "bias_ls"') + o.count("kind: bias_ls") for o in overrides)
    return 1.0 + 1.5 * n


def run_key(cell: Cell, seed: int) -> tuple[str, str, str, int, str]:
    """What identifies one run of a comparison (runs.csv's row, method, estimator, seed, overrides)."""
    return (cell.row, cell.method, cell.estimator, int(seed), " ".join(cell.overrides))


def _thesis_of(cells: list) -> dict[str, Cell]:
    """row -> its ``thesis`` cell (the baseline each method is tested against), where flown."""
    return {c.row: c for c in cells if c.method == "thesis" and c.available and c.errors_m}


def seed_range_text(cells: list) -> str:
    """The seeds the cells were flown on, e.g. ``seeds 100000-100019`` (``seeds 0-19``)."""
    seeds = sorted({s for c in cells for s in c.seeds})
    if not seeds:
        return "no seeds"
    if seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"seeds {seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else f"seed {seeds[0]}"
    return "seeds " + ",".join(map(str, seeds))


def cells_frame(cells: list):
    """The cells as a pandas DataFrame (one row per cell): median, mean, their 95 % bootstrap intervals,
    p95, and the paired Wilcoxon p-value against the row's thesis cell on the same seeds (a column only
    when some row has a thesis cell: a comparison without the ``thesis`` method has no baseline)."""
    import pandas as pd  # here: the CLI lists ROWS / METHODS in its help without importing pandas

    base = _thesis_of(cells)
    rows = []
    for c in cells:
        mlo, mhi = c.interval_m("median")
        alo, ahi = c.interval_m("mean")
        b = base.get(c.row)
        p = paired_p_value(c, b) if b is not None and c.method != "thesis" and c.errors_m else math.nan
        rows.append(
            {
                "row": c.row,
                "method": c.method,
                "estimator": c.estimator,
                "available": c.available,
                "runs": len(c.errors_m),
                "failed": c.failed,
                "median_final_error_m": c.median_m,
                "median_ci95_low_m": mlo,
                "median_ci95_high_m": mhi,
                "mean_final_error_m": c.mean_m,
                "mean_ci95_low_m": alo,
                "mean_ci95_high_m": ahi,
                "p95_final_error_m": c.p95_m,
                "wilcoxon_p_vs_thesis": p,
                "seeds": seed_range_text([c]) if c.seeds else "",
                "cell": c.text(),
                "note": c.note,
                "overrides": " ".join(c.overrides),
            }
        )
    frame = pd.DataFrame(rows)
    return frame if base else frame.drop(columns=["wilcoxon_p_vs_thesis"], errors="ignore")


def _camera_text(row_names: list) -> str:
    """How the rows saw: "analytic camera", or which rows were rendered (:attr:`Row.render`)."""
    rendered = [r.name for r in ROWS if r.render and r.name in row_names]
    if not rendered:
        return "analytic camera"
    if len(rendered) == len(row_names):
        return "rendered camera"
    return f"analytic camera; rendered: {', '.join(rendered)}"


def markdown(cells: list, seeds: int, duration_s: float | None) -> str:
    rows = list(dict.fromkeys(c.row for c in cells))
    cols = list(dict.fromkeys(c.method for c in cells))
    by = {(c.row, c.method): c for c in cells}
    base = _thesis_of(cells)
    head = ["scenario"] + [f"{m} ({e})" for m, e in column_estimators(cells).items()]
    lines = [
        f"Final horizontal error, median [95 % bootstrap interval] / 95th percentile over {seeds} seed(s) "
        f"({seed_range_text(cells)}), m"
        + (f", {duration_s:g} s runs" if duration_s else "")
        + f" ({_camera_text(rows)})."
        + (
            " * : differs from the row's thesis cell on the same seeds (paired Wilcoxon signed-rank, p < 0.05)."
            if base
            else " No thesis column (the thesis method was not flown), so no cell is tested against it."
        ),
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in rows:
        cells_r = []
        for m in cols:
            c = by.get((r, m))
            if c is None:
                cells_r.append("")
                continue
            t = c.text()
            b = base.get(r)
            if b is not None and m != "thesis" and c.errors_m and paired_p_value(c, b) < 0.05:
                t += " *"
            if m == ALL and c.available:
                t += f" ({c.estimator})"
            cells_r.append(t)
        lines.append("| " + " | ".join([r] + cells_r) + " |")
    return "\n".join(lines) + "\n"


def column_estimators(cells: list) -> dict[str, str]:
    """method -> the estimator its column reports (``row's estimator`` for ``all``), in column order."""
    cols = list(dict.fromkeys(c.method for c in cells))
    return {m: "row's estimator" if m == ALL else next(c.estimator for c in cells if c.method == m) for m in cols}


def write_outputs(cells: list, out_dir: Path, seeds: int, duration_s: float | None) -> tuple[Path, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv, md = out_dir / "comparison.csv", out_dir / "comparison.md"
    from sim.harness.resume import atomic_write, write_text

    frame = cells_frame(cells)
    atomic_write(csv, lambda tmp: frame.to_csv(tmp, index=False))
    write_text(md, markdown(cells, seeds, duration_s))
    return csv, md


def select(names: list[str] | None, table: tuple, what: str) -> tuple:
    """The entries of ``table`` named in ``names`` (when None: all but the opt-in ones, see ``opt_in``);
    UavlocInputError for unknown names."""
    if not names:
        return tuple(t for t in table if not t.opt_in)
    known = {t.name: t for t in table}
    bad = [n for n in names if n not in known]
    if bad:
        raise UavlocInputError(f"--{what} {', '.join(bad)}: unknown; choose from {', '.join(known)}")
    return tuple(known[n] for n in names)


# --- the manifest: what a comparison folder was started with ----------------------------------

MANIFEST = "comparison.json"
MANIFEST_FORMAT = 1
# the settings that define a comparison's runs, with the option that sets each (``--resume`` compares them)
OPTIONS = {
    "rows": "--rows",
    "methods": "--methods",
    "seeds": "--seeds",
    "duration_s": "--duration",
    "include_all": "--no-all",
    "seed_start": "--eval",
}
# Seeds: a method or parameter chosen by looking at results is chosen on the tuning seeds (0-99, the
# default range); figures are reported on the evaluation seeds (--eval), which no tuning looks at.
TUNING_SEEDS = range(0, 100)
EVAL_SEED_START = 100_000
EVAL_SEEDS = range(EVAL_SEED_START, EVAL_SEED_START + 1000)
_COMPARED = (*OPTIONS, "render", "scenarios", "scenes", "version")


def _versions() -> dict:
    return versions(MANIFEST_FORMAT)


def manifest(rows, methods, *, seeds: int, duration_s: float | None, include_all: bool, seed_start: int = 0) -> dict:
    """The manifest of a comparison (``comparison.json``): the settings that define its runs (row and
    method names, seed count, duration, the all column, the camera: always analytic), the scenario
    document each row flies (the merged file and ``base:`` chain, ``None`` if the file does not exist;
    its path is recorded, not compared) and the versions. Plain JSON types (as read back)."""
    from sim.experiments.sweep import scenario_document

    from sim.experiments.sweep import scenario_from_document

    scenarios: dict = {}
    scene_files: set = set()
    for r in rows:
        if r.scenario not in scenarios:
            try:
                doc, source = scenario_document(r.scenario)
                scenarios[r.scenario] = {"source": str(source), "document": doc}
                scene_files.add(scenario_from_document(doc, (), str(source)).scene.file)
            except FileNotFoundError:
                scenarios[r.scenario] = None
    man = {
        "version": _versions(),
        "rows": [r.name for r in rows],
        "methods": [m.name for m in methods],
        "seeds": int(seeds),
        "duration_s": None if duration_s is None else float(duration_s),
        "include_all": bool(include_all),
        "seed_start": int(seed_start),
        "render": False,
        "scenarios": scenarios,
        "scenes": scene_hashes(scene_files),
    }
    return json.loads(manifest_text(man, MANIFEST))


# The comparison folder (sim.harness.resume): comparison.json, runs.jsonl (one line per cell run, keyed
# by run_key) and the outputs written from them.
SPEC = Resumable(
    kind="comparison",
    command="compare",
    manifest=MANIFEST,
    compared=_COMPARED,
    set_by=OPTIONS,
    own_files=("comparison.csv", "comparison.md", "runs.csv"),
    older=("comparison.csv", "comparison.md", "runs.csv"),  # without comparison.json: an older uavloc's
    opaque=("scenarios", "scenes", "version"),
    defaults={"seed_start": 0},  # manifests written before --eval flew the tuning seeds
    compared_as={"scenarios": lambda v: {n: (e or {}).get("document") for n, e in (v or {}).items()}},  # not their paths
)


def read_manifest(out_dir: Path) -> dict | None:
    """The ``comparison.json`` of ``out_dir``, or None when it has none (a folder of an older uavloc)."""
    from sim.harness.resume import read_manifest as read

    man = read(out_dir, SPEC)
    if man is not None and any(k not in man for k in OPTIONS if k != "seed_start"):
        raise UavlocInputError(
            f"{Path(out_dir) / MANIFEST}: unreadable comparison manifest (not a comparison manifest); give another --out, "
            "or --force to start a comparison there afresh"
        )
    return man


def setting_text(key: str, value) -> str:
    """A manifest setting as the command line gives it (``duration_s`` None: the scenario's)."""
    if key in ("rows", "methods"):
        return ",".join(value)
    if key == "duration_s":
        return "the scenario's" if value is None else f"{value:g} s"
    if key == "include_all":
        return "all column included" if value else "all column left out"
    if key == "seed_start":
        return "the evaluation seeds" if value else "the tuning seeds"
    return str(value)


def settings_args(man: dict) -> str:
    """The options that make ``man``'s comparison: ``--rows a --methods b,c --seeds 1 --duration 20``."""
    parts = [f"--rows {','.join(man['rows'])}", f"--methods {','.join(man['methods'])}", f"--seeds {man['seeds']}"]
    if man["duration_s"] is not None:
        parts.append(f"--duration {man['duration_s']:g}")
    if not man["include_all"]:
        parts.append("--no-all")
    if man.get("seed_start"):
        parts.append("--eval")
    return " ".join(parts)


def manifest_differences(old: dict, new: dict) -> tuple[list[str], list[str]]:
    """(the options, the other things — scenario documents, versions, camera — in which ``new`` differs
    from ``old``), each as ``what: old -> new``."""
    options, other = [], []
    for k in _COMPARED:
        a, b = old.get(k), new.get(k)
        if k == "seed_start":  # manifests written before --eval flew the tuning seeds
            a, b = a or 0, b or 0
        if a == b:
            continue
        if k in OPTIONS:
            options.append(f"{OPTIONS[k]}: {setting_text(k, a)} -> {setting_text(k, b)}")
        elif k == "scenarios":
            for name in dict.fromkeys([*(a or {}), *(b or {})]):
                sa, sb = (a or {}).get(name), (b or {}).get(name)
                da, db = (sa or {}).get("document"), (sb or {}).get("document")
                if name in (a or {}) and name in (b or {}) and da != db:
                    where = (sb or sa or {}).get("source", name)
                    other.append(
                        f"scenario {name}: "
                        + (
                            "its file is gone"
                            if sb is None
                            else "appeared since"
                            if sa is None
                            else f"{where} changed since the comparison started"
                        )
                    )
        elif k == "scenes":
            if a is None:  # a manifest written before scene files were hashed
                continue
            changed = [n for n in dict.fromkeys([*(a or {}), *(b or {})]) if (a or {}).get(n) != (b or {}).get(n)]
            other += [f"scene {n}: the scene file (or its heightmap) changed since the comparison started" for n in changed]
        elif k == "version":
            va, vb = (a or {}).get("uavloc"), (b or {}).get("uavloc")
            other.append(f"uavloc {va} -> {vb}" if va != vb else f"manifest format {a} -> {b}")
        else:
            other.append(f"{k}: {a} -> {b}")
    return options, other


def plan_keys(rows, methods, *, seeds: int, duration_s: float | None, include_all: bool, seed_start: int = 0) -> list[tuple]:
    """The :func:`run_key` of every run a comparison flies, in the order an uninterrupted in-process
    comparison flies them (runs.csv's order; nothing flown)."""
    from sim.experiments.sweep import run_overrides, scenario_document

    cells = plan_cells(rows, methods, include_all=include_all, fixed=run_overrides((), duration_s))
    docs = {r.name: scenario_document(r.scenario)[0] for r in rows if any(c.row == r.name and c.available for c in cells)}
    jobs, owner = _flights(cells, docs, range(seed_start, seed_start + seeds), {})
    return [run_key(cells[ci], job[2]) for job, members in zip(jobs, owner) for ci in members]


# --- the run log's rows and runs.csv -----------------------------------------------------------------

RUNS_COLUMNS = ["row", "method", "estimator", "seed", "final_error_m", "failure", "overrides"]


def failure_is_result(failure: str) -> bool:
    """A cell run's ``failure`` that is its result, not a run to fly again: no estimate, or a flight that
    left its envelope (the same again on every rerun); a run that raised is flown again on a rerun."""
    return failure in ("", "no estimate") or failure.startswith(f"RuntimeError: {FLIGHT_FAILED}")


def log_row(result) -> tuple[dict, bool]:
    """(the run log's row of one cell run's ``result`` (final error m, None, or the exception), ok)."""
    bad = isinstance(result, BaseException) or result is None
    failure = (f"{type(result).__name__}: {result}" if isinstance(result, BaseException) else "no estimate") if bad else ""
    return {"final_error_m": None if bad else float(result), "failure": failure}, failure_is_result(failure)


def write_runs_csv(path: Path, rows: dict, order: list) -> None:
    """runs.csv (one line per cell run, :data:`RUNS_COLUMNS`) from the run log's ``rows`` (run key ->
    row), in ``order`` (:func:`plan_keys`), atomically."""
    import csv

    from sim.harness.resume import atomic_write

    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(RUNS_COLUMNS)
            planned = set(order)
            for key in [k for k in order if k in rows] + [k for k in rows if k not in planned]:
                r, fe = rows[key], rows[key]["final_error_m"]
                row, method, estimator, seed, overrides = key
                w.writerow([row, method, estimator, seed, "" if fe is None else repr(float(fe)), r["failure"], overrides])

    atomic_write(Path(path), write)
