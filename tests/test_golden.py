"""Results do not change beyond the tolerance rule (:mod:`sim.harness.tolerance`): runs of the
shipped scenarios match

- samples.csv files saved before the components-by-role refactor (``tests/data/golden/make_golden.py``
  made them, 6 decimals): every saved column present, numbers within 1e-5, every other cell
  (flags, ray status) identical; columns added since are ignored;
- the full-precision records of ``benchmarks/golden_records.json.gz`` (analytic cases): metrics and
  the orbit-radius trace within 1e-6 m, samples within 1e-5, events, termination and counts identical.

A failure names the largest difference and where it was.
"""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import pytest

from benchmarks import exact
from sim.harness.tolerance import compare_csv_text, compare_records, run_record
from sim.output.run_folder import samples_frame

GOLDEN = Path(__file__).parent / "data" / "golden"
CASES = sorted(GOLDEN.glob("*.csv"))
NAME = re.compile(r"(?P<scn>[a-z_]+)-seed(?P<seed>\d+)-(?P<dur>\d+)s-(?P<cam>rendered|analytic)\.csv")


def _rendered(path: Path) -> bool:
    m = NAME.fullmatch(path.name)
    assert m, path.name
    return m["cam"] == "rendered"


def _rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


@pytest.fixture(scope="module")
def saved_records():
    return exact.load(exact.RECORDS)["records"]


@pytest.mark.parametrize("path", [pytest.param(p, marks=[pytest.mark.render] if _rendered(p) else [], id=p.stem) for p in CASES])
def test_runs_match_the_golden_files_within_the_tolerance_rule(path, saved_records):
    res = exact.fly_case(path.stem)
    buf = io.StringIO()
    samples_frame(res).to_csv(buf, index=False, float_format="%.6f")
    c = compare_csv_text(_rows(path.read_text()), _rows(buf.getvalue()))
    assert c.ok, f"{path.name}: {c.summary()}\n" + "\n".join(c.problems)
    if not _rendered(path):
        r = compare_records(saved_records[path.stem], run_record(res))
        assert r.ok, f"{path.stem} against golden_records.json.gz: {r.summary()}\n" + "\n".join(r.problems)


def test_there_are_golden_runs_of_both_cameras(saved_records):
    kinds = {_rendered(p) for p in CASES}
    assert kinds == {True, False} and len(CASES) >= 6
    assert set(saved_records) == set(exact.cases())


def test_the_csv_check_passes_a_rounding_flip_and_fails_a_real_change():
    want = _rows("t_s,x,used\n0.5,1.000000,True\n")
    assert compare_csv_text(want, _rows("t_s,x,used\n0.5,1.000001,True\n")).ok  # last decimal rounded the other way
    assert not compare_csv_text(want, _rows("t_s,x,used\n0.5,1.000020,True\n")).ok
    assert not compare_csv_text(want, _rows("t_s,x,used\n0.5,1.000000,False\n")).ok  # a flag is discrete
    assert not compare_csv_text(want, _rows("t_s,used\n0.5,True\n")).ok  # a column gone


def test_the_record_check_holds_each_kind_to_its_tolerance(saved_records):
    import copy

    base = saved_records["thesis_orbit-seed2-30s-analytic"]
    same = copy.deepcopy(base)
    m = same["metrics"]["estimators"]["true_average"]
    m["final_error_m"] += 5e-7  # inside 1e-6 m
    same["samples"][3]["err_m"] += 5e-6  # inside 1e-5
    c = compare_records(base, same)
    assert c.ok and c.metric.diff == pytest.approx(5e-7, rel=1e-3) and c.sample.diff == pytest.approx(5e-6, rel=1e-3)
    worse = copy.deepcopy(same)
    worse["metrics"]["estimators"]["true_average"]["final_error_m"] += 1e-6
    assert not compare_records(base, worse).ok
    flag = copy.deepcopy(base)
    flag["samples"][3]["used"] = not flag["samples"][3]["used"]
    assert not compare_records(base, flag).ok
    term = copy.deepcopy(base)
    term["detections"] += 1
    assert not compare_records(base, term).ok


def test_a_records_timings_are_left_out_nested_ones_too(monkeypatch):
    """The registrations' wall time (metrics.json ``registration.wall_s``) is a timing like the run's: two
    runs that differ only there keep the rule (it failed a map-registration run's check by 0.19 s)."""
    import sim.output.run_folder as rf
    from sim.loop import RunResult

    def metrics(wall_s):
        return {"wall_time_s": wall_s, "final_error_m": 1.5, "registration": {"registered": 12, "wall_s": wall_s}}

    records = []
    for wall_s in (1.777, 1.587):
        monkeypatch.setattr(rf, "compute_metrics", lambda res, w=wall_s: metrics(w))
        records.append(run_record(RunResult(scenario="s", estimator_names=[], camera="analytic")))
    assert records[0]["metrics"] == {"final_error_m": 1.5, "registration": {"registered": 12}}
    assert compare_records(*records).ok
    records[1]["metrics"]["registration"]["registered"] = 11  # a result there still counts
    assert not compare_records(*records).ok
