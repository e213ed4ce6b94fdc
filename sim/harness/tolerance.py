"""The results-tolerance rule: how far a change made for speed or structure may move a run.

For a given seed, version and machine a run is deterministic. A change that is not meant to
change results may move them by at most:

- per-run metrics (every ``final_error_m``, ``rms_error_m``, the raw statistics, the orbit radius
  error, and the 50 Hz orbit-radius trace): :data:`METRIC_TOL_M` (1e-6 m);
- every samples.csv value: :data:`SAMPLE_TOL` (1e-5 in its own unit);
- discrete outcomes not at all: used / rejected flags, ray status, the termination, counts,
  detections, fault counts, event times and texts.

:func:`run_record` turns a :class:`sim.loop.RunResult` into a JSON-able record at full precision;
:func:`compare_records` compares two records under the rule and reports the largest difference it
saw, per kind, with where it was. Timing figures (wall time, real-time factor, stage times) are not
results and are left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

METRIC_TOL_M = 1e-6
SAMPLE_TOL = 1e-5

# metrics.json keys that are measurements of the machine, not results
TIMING_KEYS = frozenset({"wall_time_s", "real_time_factor", "stage_wall_s"})
# the same inside a metrics.json section: (section, key)
NESTED_TIMING_KEYS = frozenset({("registration", "wall_s")})  # the registrations' wall time


def run_record(res) -> dict:
    """Full-precision record of a run: metrics (timing left out), samples rows, the orbit-radius
    trace, events, termination and counts. Floats stay floats (JSON keeps 17 digits)."""
    from sim.output.run_folder import compute_metrics

    metrics = {k: v for k, v in compute_metrics(res).items() if k not in TIMING_KEYS}
    for section, key in NESTED_TIMING_KEYS:
        if isinstance(metrics.get(section), dict) and key in metrics[section]:
            metrics[section] = {k: v for k, v in metrics[section].items() if k != key}
    return {
        "metrics": metrics,
        "samples": [dict(row) for row in res.samples],
        "orbit_radius_errors_m": [float(x) for x in res.orbit_radius_errors_m],
        "events": [[float(t), str(text)] for t, text in res.events],
        "termination": res.termination,
        "frames": int(res.frames),
        "detections": int(res.detections),
        "sim_time_s": float(res.sim_time_s),
    }


@dataclass
class Largest:
    """The largest difference seen of one kind, and where."""

    diff: float = 0.0
    where: str = ""

    def see(self, diff: float, where: str) -> None:
        if diff > self.diff:
            self.diff, self.where = diff, where

    def __str__(self) -> str:
        return f"{self.diff:.3g}" + (f" ({self.where})" if self.where else "")


@dataclass
class Comparison:
    """Outcome of :func:`compare_records`: ``problems`` (empty when within the rule) and the largest
    differences of metrics, samples and the orbit-radius trace."""

    problems: list[str] = field(default_factory=list)
    metric: Largest = field(default_factory=Largest)
    sample: Largest = field(default_factory=Largest)
    trace: Largest = field(default_factory=Largest)

    @property
    def ok(self) -> bool:
        return not self.problems

    def summary(self) -> str:
        return f"largest differences: metrics {self.metric}, samples {self.sample}, radius trace {self.trace}"


def _is_float(x) -> bool:
    return isinstance(x, float) and not isinstance(x, bool)


def _number_diff(a, b) -> float | None:
    """|a - b| of two numbers (NaN equals NaN: 0), inf when one is NaN; None if either is no float."""
    if not (_is_float(a) or _is_float(b)) or isinstance(a, (bool, str)) or isinstance(b, (bool, str)):
        return None
    if a is None or b is None:
        return None
    a, b = float(a), float(b)
    if math.isnan(a) or math.isnan(b):
        return 0.0 if math.isnan(a) and math.isnan(b) else math.inf
    if a == b:  # equal infinities too
        return 0.0
    return abs(a - b)


def _compare_value(want, got, tol: float, where: str, largest: Largest, problems: list[str]) -> None:
    if isinstance(want, dict) and isinstance(got, dict):
        if set(want) != set(got):
            problems.append(f"{where}: keys differ: {sorted(set(want) ^ set(got))}")
        for k in want:
            if k in got:
                _compare_value(want[k], got[k], tol, f"{where}.{k}" if where else str(k), largest, problems)
        return
    if isinstance(want, (list, tuple)) and isinstance(got, (list, tuple)):
        if len(want) != len(got):
            problems.append(f"{where}: {len(want)} items -> {len(got)}")
            return
        for i, (a, b) in enumerate(zip(want, got)):
            _compare_value(a, b, tol, f"{where}[{i}]", largest, problems)
        return
    d = _number_diff(want, got)
    if d is None:  # discrete: identical, or a problem
        if want != got:
            problems.append(f"{where}: {want!r} -> {got!r}")
        return
    largest.see(d, where)
    if d > tol:
        problems.append(f"{where}: {want!r} -> {got!r} (differs by {d:.3g}, tolerance {tol:g})")


def compare_records(
    want: dict, got: dict, *, metric_tol: float = METRIC_TOL_M, sample_tol: float = SAMPLE_TOL, max_problems: int = 20
) -> Comparison:
    """Compare two :func:`run_record` records under the tolerance rule."""
    c = Comparison()
    problems: list[str] = []
    for key in ("termination", "frames", "detections", "sim_time_s"):
        if want.get(key) != got.get(key):
            problems.append(f"{key}: {want.get(key)!r} -> {got.get(key)!r}")
    if want.get("events") != got.get("events"):
        w, g = want.get("events") or [], got.get("events") or []
        first = next((i for i, (a, b) in enumerate(zip(w, g)) if a != b), min(len(w), len(g)))
        problems.append(f"events differ from #{first}: {w[first : first + 1]} -> {g[first : first + 1]} ({len(w)} -> {len(g)} events)")
    _compare_value(want.get("metrics", {}), got.get("metrics", {}), metric_tol, "metrics", c.metric, problems)
    _compare_value(
        want.get("orbit_radius_errors_m", []), got.get("orbit_radius_errors_m", []), metric_tol, "orbit_radius_errors_m", c.trace, problems
    )
    ws, gs = want.get("samples", []), got.get("samples", [])
    if len(ws) != len(gs):
        problems.append(f"samples: {len(ws)} rows -> {len(gs)}")
    for i, (a, b) in enumerate(zip(ws, gs)):
        t = a.get("t_s", i)
        for k in a:
            if k not in b:
                problems.append(f"samples row {i}: column {k!r} gone")
                continue
            _compare_value(a[k], b[k], sample_tol, f"samples t={t} {k}", c.sample, problems)
    c.problems = problems[:max_problems] + ([f"... {len(problems) - max_problems} more"] if len(problems) > max_problems else [])
    return c


def compare_csv_text(
    want_rows: list[dict[str, str]], got_rows: list[dict[str, str]], *, tol: float = SAMPLE_TOL, max_problems: int = 20
) -> Comparison:
    """Compare samples.csv files read as text (``csv.DictReader`` rows): numbers within ``tol`` (so a
    last printed decimal that rounds the other way passes), every other cell identical. Columns of
    ``got`` that ``want`` lacks (added since) are ignored."""
    c = Comparison()
    problems: list[str] = []
    if len(want_rows) != len(got_rows):
        problems.append(f"{len(want_rows)} rows -> {len(got_rows)}")
    missing = sorted(set(want_rows[0]) - set(got_rows[0])) if want_rows and got_rows else []
    if missing:
        problems.append(f"columns gone: {missing}")
    for i, (a, b) in enumerate(zip(want_rows, got_rows)):
        for k, va in a.items():
            if k not in b:
                continue
            vb = b[k]
            if va == vb:
                continue
            try:
                fa, fb = float(va), float(vb)
            except ValueError:
                problems.append(f"row {i} ({a.get('t_s', '?')} s) {k}: {va!r} -> {vb!r}")
                continue
            d = _number_diff(fa, fb)
            c.sample.see(d, f"row {i} {k}")
            if d > tol:
                problems.append(f"row {i} ({a.get('t_s', '?')} s) {k}: {va} -> {vb} (differs by {d:.3g})")
    c.problems = problems[:max_problems] + ([f"... {len(problems) - max_problems} more"] if len(problems) > max_problems else [])
    return c
