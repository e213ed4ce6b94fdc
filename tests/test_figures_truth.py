"""The figures tell the truth: numbers read back from the figures' own data (matplotlib artists, the
report's HTML, the recorder's colours) against the run that made them (issue: every figure right)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from sim.config.scenario import load_scenario
from sim.loop import run_scenario
from sim.output.run_folder import samples_frame


@pytest.fixture(scope="module")
def moving():
    res = run_scenario(load_scenario("moving_target", ["duration_s=40"]), render=False)
    return res, samples_frame(res)


def _lines(fig):
    return {ln.get_label(): ln for ln in fig.axes[0].get_lines()}


def test_a_moving_targets_truth_is_drawn_as_its_track_ending_at_the_final_truth(moving):
    from sim.output.plots import estimates_figure

    res, d = moving
    fig = estimates_figure(d, res.estimator_names)
    lines = _lines(fig)
    track = lines["target track (truth)"]
    end = np.array([d["true_east_m"].iloc[-1], d["true_north_m"].iloc[-1]])
    np.testing.assert_allclose(np.c_[track.get_xdata(), track.get_ydata()][-1], end)
    star = lines["target at the end (truth)"]
    np.testing.assert_allclose([star.get_xdata()[0], star.get_ydata()[0]], end)
    assert np.hypot(*(np.c_[track.get_xdata(), track.get_ydata()][0] - end)) > 20.0  # it did move
    # the axes frame every estimator's track and the whole truth track
    (x0, x1), (y0, y1) = fig.axes[0].get_xlim(), fig.axes[0].get_ylim()
    for name in res.estimator_names:
        e, n = d[f"{name}_east_m"].dropna(), d[f"{name}_north_m"].dropna()
        assert x0 <= e.min() and e.max() <= x1 and y0 <= n.min() and n.max() <= y1, name
    assert x0 <= track.get_xdata().min() and track.get_xdata().max() <= x1
    # the accuracy circle is about the final truth, where the final errors are measured
    circle = next(ln for lab, ln in lines.items() if "thesis ch. 4" in lab)
    r = np.hypot(circle.get_xdata() - end[0], circle.get_ydata() - end[1])
    np.testing.assert_allclose(r, 15.5)


def test_the_reports_flight_path_shows_the_moving_truth(moving):
    from sim.output.report import _flight_figure

    res, d = moving
    fig, _ = _flight_figure(d, res.scenario)
    lines = _lines(fig)
    track = lines["target track (truth)"]
    end = np.array([d["true_east_m"].iloc[-1], d["true_north_m"].iloc[-1]])
    np.testing.assert_allclose(np.c_[track.get_xdata(), track.get_ydata()][-1], end)
    (x0, x1), (y0, y1) = fig.axes[0].get_xlim(), fig.axes[0].get_ylim()
    assert x0 <= d["east_m"].min() and d["east_m"].max() <= x1 and y0 <= d["north_m"].min() and d["north_m"].max() <= y1


def test_no_two_estimators_share_a_colour_and_the_recording_agrees():
    from sim.output.colors import estimator_colors
    from sim.output.plots import _colors

    names = [
        "true_average",
        "moving_average",
        "rls",
        "kalman",
        "cv_kalman",
        "imm",
        "triangulation",
        "tri_heading",
        "bias_ls",
        "bias_ls_crab",
        *(f"plugin{i}" for i in range(12)),
    ]
    rgb = estimator_colors(names)
    assert len(set(rgb.values())) == len(names)
    assert all(c not in {(255, 0, 0), (127, 127, 127)} for c in rgb.values())  # the truth's red, the raw grey
    assert estimator_colors(["cv_kalman", "true_average"])["true_average"] == rgb["true_average"]
    pytest.importorskip("rerun")
    from sim.output.recording import Recorder

    rec = Recorder.__new__(Recorder)  # only its colour bookkeeping
    rec._filter_colors = {}
    for n in names:
        assert rec._filter_color(n) == rgb[n]
    assert {n: tuple(round(v * 255) for v in c) for n, c in _colors(names).items()} == rgb


def test_an_estimator_equal_to_another_is_drawn_dashed_and_named(moving):
    from sim.output.plots import convergence_figure, estimates_figure

    res = run_scenario(load_scenario("thesis_orbit", ["duration_s=30"]), render=False)
    d = samples_frame(res)
    for make in (estimates_figure, convergence_figure):
        lines = _lines(make(d, res.estimator_names))
        rls = next(ln for lab, ln in lines.items() if lab.startswith("rls"))
        assert "= true_average" in rls.get_label() and rls.get_linestyle() == "--"
        assert lines["true_average"].get_linestyle() == "-"
        assert len(
            {
                tuple(ln.get_color()) if not isinstance(ln.get_color(), str) else ln.get_color()
                for lab, ln in lines.items()
                if lab.split(" ")[0] in res.estimator_names
            }
        ) == len(res.estimator_names)


@pytest.fixture(scope="module")
def sweep_folder(tmp_path_factory):
    from sim.cli import main

    out = tmp_path_factory.mktemp("sweep") / "s"
    assert (
        main(
            [
                "sweep",
                "thesis_orbit",
                "--grid",
                "wind.steady.speed_mps=0,3",
                "--seeds",
                "1",
                "--set",
                "duration_s=8",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    return out


def test_the_sweep_report_names_its_scenario_keys_and_predictions(sweep_folder):
    from sim.output.report import write_report

    html = write_report(sweep_folder).read_text()
    assert re.search(r"<title>uavloc sweep report: thesis_orbit</title>", html)
    assert "{'" not in html.split("<body>")[0]  # no Python repr of the document in the head
    by_key = html.split('id="by-key"')[1].split('id="heatmaps"')[0]
    assert "flight_failed" not in by_key and by_key.count("<img") == 1  # one swept key, one figure
    pred = re.sub(r"<[^>]+>", " ", html.split('id="prediction"')[1])
    rows = re.findall(r"\s(0\.00|3\.00)\s+([\d.]+)\s+\S+\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)", pred)
    assert len(rows) == 2  # both grid points have a Monte Carlo r95 and Gammas


def test_a_prediction_that_fails_says_why(sweep_folder, monkeypatch, tmp_path):
    from sim.output import report

    monkeypatch.setattr(report, "predict", lambda scn, nominal=None: {"error": "the gimbal never sees the target"})
    html = report.write_report(sweep_folder, out=tmp_path / "r.html").read_text()
    pred = html.split('id="prediction"')[1]
    assert "2 of 2 grid points have no prediction" in pred and "the gimbal never sees the target" in pred


def _points3(path, entity: str) -> dict[float, np.ndarray]:
    """t_s -> (3,) of a timed Points3D entity of a recording."""
    from rerun.chunk import RrdReader

    from sim.output.recording import TIMELINE

    out = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != "/" + entity or chunk.is_static:
            continue
        b = chunk.to_record_batch()
        col = next((n for n in b.schema.names if n.endswith("Points3D:positions")), None)
        if col is None:
            continue
        ts = b.column(TIMELINE).cast("int64").to_numpy(zero_copy_only=False) * 1e-9
        for t, v in zip(ts, b.column(col).to_pylist()):
            if v:
                out[round(float(t), 6)] = np.array(v[0], float)
    return out


def test_the_recording_follows_a_moving_targets_truth(tmp_path):
    pytest.importorskip("rerun")
    from sim.output.recording import Recorder

    rec = Recorder(tmp_path / "r.rrd")
    res = run_scenario(load_scenario("moving_target", ["duration_s=20"]), render=False, recorder=rec)
    rec.close()
    d = samples_frame(res)
    now = _points3(tmp_path / "r.rrd", "world/target/now")
    assert len(now) >= 95  # every frame (5 Hz for 20 s)
    checked = 0
    for _, row in d.iterrows():  # the truth at each detection's capture time, as the samples have it
        p = now.get(round(float(row["capture_t_s"]), 6))
        if p is not None:
            np.testing.assert_allclose(p, [row["true_north_m"], row["true_east_m"], row["true_down_m"]], atol=1e-4)
            checked += 1
    assert checked > 50
    first, last = now[min(now)], now[max(now)]
    assert np.hypot(*(last - first)[:2]) > 20.0  # it is drawn where it went, not where it started


def test_a_run_without_detections_says_why_it_has_no_plots(tmp_path, capsys):
    from sim.cli import main

    out = tmp_path / "r"
    # a blob must cover most of the image: no frame can show the 2 m cloth that large
    code = main(
        [
            "run",
            "thesis_orbit",
            "--no-render",
            "--duration",
            "6",
            "--out",
            str(out),
            "--no-recording",
            "--set",
            "detector.min_area_px=200000",
            "--set",
            "detector.max_area_px=300000",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert not (out / "estimates.png").exists()
    assert "no plots: no frame had the target detected" in text
