"""The comparison flies cells that differ only in their riding-along estimators once per seed
(sim/experiments/compare.py:flight_groups); each estimator's final error must equal, bit for bit,
the one its own cell's flight gives."""

from __future__ import annotations

import pytest

from sim.experiments import compare as C
from sim.experiments.sweep import scenario_document

DURATION = ("duration_s=20",)


def _cells(rows, methods):
    rows = C.select(rows, C.ROWS, "row")
    methods = C.select(methods, C.METHODS, "method")
    cells = C.plan_cells(rows, methods, include_all=False, fixed=DURATION)
    return cells, {r.name: scenario_document(r.scenario)[0] for r in rows}


def test_cells_that_differ_only_in_their_estimators_share_a_flight():
    cells, docs = _cells(["thesis_orbit"], ["thesis", "wind_estimate", "triangulation", "triangulation_wind", "cv_kalman", "bias_ls"])
    groups = {tuple(cells[i].method for i in members) for _, members in C.flight_groups(cells, docs)}
    assert groups == {("thesis", "triangulation", "cv_kalman"), ("wind_estimate", "triangulation_wind"), ("bias_ls",)}


@pytest.mark.parametrize("row", ["thesis_orbit", "moving_target"])
def test_a_shared_flight_gives_each_cell_its_own_flights_final_error(row):
    methods = ["thesis", "triangulation", "cv_kalman", "imm"]
    cells, docs = _cells([row], methods)
    cells = [c for c in cells if c.available]
    ((overrides, members),) = [g for g in C.flight_groups(cells, docs) if len(g[1]) > 1]
    assert len(members) == len(cells) >= 3
    shared = C._group_job(docs[row], overrides, 3, tuple(cells[i].estimator for i in members), tuple(cells[i].overrides for i in members))
    alone = [C._cell_job(docs[row], cells[i].overrides, 3, cells[i].estimator) for i in members]
    assert all(isinstance(v, float) for v in alone)
    assert shared == alone  # bit for bit


def test_a_failing_shared_flight_is_flown_cell_by_cell(monkeypatch):
    from sim.experiments import sweep

    real = sweep.run_point
    calls = []

    def run_point(doc, point, render):
        calls.append(point.overrides)
        if len(calls) == 1:  # the shared flight: an estimator raised, say
            return {"termination": "error: ValueError: boom"}
        return real(doc, point, render)

    monkeypatch.setattr(sweep, "run_point", run_point)
    cells, docs = _cells(["thesis_orbit"], ["thesis", "triangulation"])
    ((overrides, members),) = C.flight_groups(cells, docs)
    got = C._group_job(
        docs["thesis_orbit"], overrides, 1, tuple(cells[i].estimator for i in members), tuple(cells[i].overrides for i in members)
    )
    assert len(calls) == 3 and all(isinstance(v, float) for v in got)
