"""The figures tell the truth (issue #22, every figure right): numbers read back from the figures' own
data (matplotlib artists, the report's parsed HTML, the recording's entities and its stored blueprint)
against the run that made them. Per item of the issue:

1. the sweep report's title, keys and predictions; a prediction that fails says why;
2. a moving target's truth drawn as its track, in the plots, the report and the recording;
3. no two estimators share a colour; an estimator equal to another is drawn dashed and named;
4. hilly: the raw points at their geolocated down, the truth on the terrain, the terrain see-through,
   the orbit projected on the ground;
5. the viewer's layout: the truth and the estimates in their own entity, first, larger, above the raw
   cloud; plots up to the cursor, legends top right and tall enough; a moving target's flight framed;
6. (tests/test_cli_input_errors.py, test_reliability_round3.py: nothing written before an input error);
7. (tests/test_cli_polish.py, test_figures.py: generated files stay out of the source tree);
8. every command's default folder under runs/, reported; how to resume; compare without the thesis;
9. help text on every option, headers never broken mid-word, the README's test count, a run without
   detections says why it has no plots;

and beyond: the run report's viewer picture, the sweep report's heat maps with the seed spread, the
measured error beside the prediction, the failed runs with their reasons, an incomplete sweep said to
be so, and no report section silently empty."""

from __future__ import annotations

import re
from pathlib import Path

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
    now = _points3(tmp_path / "r.rrd", "world/localization/truth")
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


# --- the recording: hilly (item 4) and the default viewer layout (item 5) ---------------------------


def _column(path, entity: str, column: str, static: bool) -> list:
    from rerun.chunk import RrdReader

    rows = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/" + entity and chunk.is_static == static:
            b = chunk.to_record_batch()
            if column in b.schema.names:
                rows += b.column(column).to_pylist()
    return rows


def _strips(path, entity: str) -> list[np.ndarray]:
    """Every timed LineStrips3D of ``entity``, in logging order, as (N, 3) arrays."""
    return [np.asarray(s[0], float) for s in _column(path, entity, "LineStrips3D:strips", False) if s]


def _recorded(tmp_path_factory, name: str, overrides: list[str]):
    pytest.importorskip("rerun")
    from sim.output.recording import Recorder

    path = tmp_path_factory.mktemp(name) / "recording.rrd"
    scn = load_scenario(name.split("-")[0], overrides)
    rec = Recorder(path, home_lat_lon_alt=(scn.home.lat_deg, scn.home.lon_deg, scn.home.alt_m))
    res = run_scenario(scn, render=False, recorder=rec)
    rec.close()
    return path, res, samples_frame(res)


@pytest.fixture(scope="module", params=["flat", "terrain"])
def hilly(request, tmp_path_factory):
    return request.param, *_recorded(tmp_path_factory, f"hilly-{request.param}", ["duration_s=25", f"localization.ground={request.param}"])


@pytest.fixture(scope="module")
def moving_recorded(tmp_path_factory):
    return _recorded(tmp_path_factory, "moving_target", ["duration_s=60"])


def test_hilly_raw_points_are_drawn_where_the_geolocation_put_them(hilly):
    from localization.geometry import CameraIntrinsics, geolocate

    ground, path, res, d = hilly
    pts = {**_points3(path, "world/raw/used"), **_points3(path, "world/raw/rejected")}
    ok = d[d["ray_status"] == 0]
    assert len(pts) == len(ok) > 40
    if ground == "terrain":  # the ray's crossing of the station's map: samples.csv's est_down_m
        down = ok["est_down_m"].to_numpy()
    else:  # the thesis chain's own point (eq. 3.13), recomputed from the telemetry: on the flat datum
        c = res.scenario.camera
        g = geolocate(
            ok[["pixel_x", "pixel_y"]],
            np.c_[ok.north_m, ok.east_m, -ok.altitude_m],
            np.radians(ok[["roll_deg", "pitch_deg", "yaw_deg"]]),
            np.radians(ok[["gimbal_az_deg", "gimbal_el_deg"]]),
            CameraIntrinsics(width_px=c.width_px, height_px=c.height_px, fx_px=c.fx_px, fy_px=c.fy_px),
        )
        np.testing.assert_allclose(g.target_ned_m[:, :2], ok[["est_north_m", "est_east_m"]], atol=1e-3)
        down = g.target_ned_m[:, 2]
    drawn = np.array([pts[round(float(t), 6)] for t in ok["t_s"]])
    np.testing.assert_allclose(drawn, np.c_[ok.est_north_m, ok.est_east_m, down], atol=2e-3)
    if ground == "terrain":  # on the hill, about 24 m above the datum: not at down 0
        assert np.all(drawn[:, 2] < -10.0)


def test_hilly_truth_stands_on_the_terrain_and_the_terrain_lets_the_points_under_it_show(hilly):
    from sim.world import build_scene

    ground, path, res, d = hilly
    scene = build_scene(res.scenario)
    (truth,) = _column(path, "world/localization/truth", "Points3D:positions", static=True)
    truth = np.asarray(truth[0], float)
    np.testing.assert_allclose(truth, d[["true_north_m", "true_east_m", "true_down_m"]].iloc[0], atol=1e-4)
    ground_down = -float(scene.terrain.height_m(truth[0], truth[1]))
    assert ground_down < -20.0 and abs(truth[2] - ground_down) <= scene.target.config.lift_m + 1e-3
    # a terrain with relief is drawn see-through: the flat ground's points lie under the hill
    (albedo,) = _column(path, "world/terrain", "Mesh3D:albedo_factor", static=True)
    alpha = int(albedo[0]) & 0xFF  # rgba packed as 0xRRGGBBAA
    assert alpha < 200
    raw = np.array(list(_points3(path, "world/raw/used").values()))
    under = raw[:, 2] > -np.asarray(scene.terrain.height_m(raw[:, 0], raw[:, 1])) + 0.5
    assert under.mean() > 0.9 if ground == "flat" else under.mean() < 0.05


def test_the_orbit_is_drawn_at_altitude_and_projected_on_the_terrain(hilly):
    from sim.output.recording import ORBIT_GROUND_LIFT_M
    from sim.world import build_scene

    _, path, res, _ = hilly
    terrain = build_scene(res.scenario).terrain
    air, ground = _strips(path, "world/orbit"), _strips(path, "world/orbit/ground")
    assert len(air) == len(ground) >= 1
    alt = float(res.scenario.mission.altitude_m)
    for a, g in zip(air, ground):
        np.testing.assert_allclose(a[:, :2], g[:, :2])
        np.testing.assert_allclose(a[:, 2], -alt, atol=1e-4)
        np.testing.assert_allclose(g[:, 2], -terrain.height_m(g[:, 0], g[:, 1]) - ORBIT_GROUND_LIFT_M, atol=1e-3)
        assert np.ptp(g[:, 2]) > 5.0  # it follows the hills


def test_the_truth_and_the_estimates_are_their_own_entity_listed_first_larger_than_the_raw_cloud(hilly):
    from sim.output.recording import read_blueprint

    _, path, res, _ = hilly
    world = read_blueprint(path)["views"]["World (NED)"]
    assert world["query"][0] == "+ world/localization/**"
    radius = lambda e: float(_column(path, e, "Points3D:radii", static=True)[0][0])  # noqa: E731 (a local shorthand)
    raw = max(radius("world/raw/used"), radius("world/raw/rejected"))
    assert radius("world/localization/truth") >= 2 * raw
    for name in res.estimator_names:
        assert radius(f"world/localization/estimators/{name}") >= 2 * raw
    # the truth's pin stands above the whole raw cloud
    (pin,) = _column(path, "world/localization/truth/pin", "LineStrips3D:strips", static=True)
    top = min(p[2] for p in pin[0])
    raw_pts = np.array(list(_points3(path, "world/raw/used").values()))
    assert top < raw_pts[:, 2].min()
    # the estimates are drawn on the terrain under them, as the truth is
    from sim.world import build_scene

    terrain = build_scene(res.scenario).terrain
    for name in res.estimator_names:
        p = np.array(list(_points3(path, f"world/localization/estimators/{name}").values()))
        np.testing.assert_allclose(p[:, 2], -terrain.height_m(p[:, 0], p[:, 1]), atol=1e-3)


def test_the_plots_end_at_the_cursor_with_legends_clear_of_the_first_seconds(moving_recorded):
    from sim.output.figures import DEFAULT_SIZE
    from sim.output.recording import read_blueprint

    path, res, _ = moving_recorded
    bp = read_blueprint(path)
    plots = {n: v for n, v in bp["views"].items() if v["origin"].startswith("plots")}
    assert len(plots) == 6
    for name, v in plots.items():
        # visible: from the start up to the time cursor, never the empty time after it
        assert v["time_ranges"] == [{"timeline": "sim_time", "range": {"start": None, "end": 0}}], name
        assert v["legend_corner"] == 2, name  # Corner2D.RightTop: the first seconds (left) stay clear
    assert bp["time_panel_state"] == 2  # PanelState.Collapsed: the views get the height
    # the error plot is tall enough for its legend (raw + every estimator) at the screenshot's size
    column = next(c for c in bp["containers"].values() if c.get("rows") and len(c["rows"]) == 3)
    share = column["rows"][1] / sum(column["rows"])
    view_px = share * (DEFAULT_SIZE[1] - 36 - 30)  # the top bar and the collapsed time panel
    legend_px = 21 * (1 + len(res.estimator_names)) + 16
    assert view_px - 28 >= legend_px  # its title bar, then the plot


def _ndc(eye, look, p, fov_y_deg: float = 55.0) -> np.ndarray:
    """(x, y) of the NED point ``p`` in normalised view coordinates (-1..1 at the edges of rerun's default
    55 deg vertical field) of an eye at ``eye`` looking at ``look`` with up = -down."""
    f = (look - eye) / np.linalg.norm(look - eye)
    r = np.cross(f, [0.0, 0.0, -1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.asarray(p, float) - eye
    return np.array([d @ r, d @ u]) / (d @ f) / np.tan(np.radians(fov_y_deg / 2))


def test_a_moving_targets_view_frames_the_flight_with_the_aircraft_off_the_top_edge(moving_recorded):
    from sim.output.recording import read_blueprint

    path, _, d = moving_recorded
    w = read_blueprint(path)["views"]["World (NED)"]
    eye, look = w["eye_position"], w["look_target"]
    uav = np.c_[d.true_uav_north_m, d.true_uav_east_m, -d.true_altitude_m]
    ys = np.array([_ndc(eye, look, p)[1] for p in uav])
    assert ys[-1] < 0.45 and ys.max() < 0.55  # the old framing (the target's start +- 60 m) had it at 0.62
    track = np.c_[d.true_north_m, d.true_east_m, d.true_down_m]
    assert all(np.all(np.abs(_ndc(eye, look, p)) < 0.9) for p in track[:: max(1, len(track) // 20)])


# --- one place for outputs (item 8) -----------------------------------------------------------------

DEFAULT_COMMANDS = {  # each command, tiny, without --out
    "run": ["run", "thesis_orbit", "--no-render", "--duration", "4", "--no-recording", "--quiet"],
    "sweep": ["sweep", "thesis_orbit", "--grid", "wind.steady.speed_mps=0,3", "--seeds", "1", "--duration", "4", "--quiet"],
    "study": ["study", "--seeds", "2", "--duration", "5", "--json"],
    "compare": ["compare", "--rows", "thesis_orbit", "--methods", "thesis", "--seeds", "1", "--duration", "5", "--no-all"],
    "budget": ["budget", "thesis_orbit", "--seeds", "1", "--duration", "4", "--sources", "latency"],
}


@pytest.fixture(scope="module")
def default_folders(tmp_path_factory):
    """Every command flown without --out from an empty working folder: where each wrote."""
    import os

    from sim.cli import main

    cwd = tmp_path_factory.mktemp("cwd")
    old = os.getcwd()
    os.chdir(cwd)
    try:
        made = {}
        for command, args in DEFAULT_COMMANDS.items():
            before = set((cwd / "runs").iterdir()) if (cwd / "runs").is_dir() else set()
            assert main(args) == 0, command
            (new,) = set((cwd / "runs").iterdir()) - before
            made[command] = new
        assert sorted(p.name for p in cwd.iterdir()) == ["runs"]  # nothing anywhere else
        return made
    finally:
        os.chdir(old)


def test_every_command_writes_under_runs_in_one_scheme_and_report_takes_each(default_folders, capsys):
    from sim.cli import main
    from sim.output.report import folder_kind

    for command, folder in default_folders.items():
        name = "thesis_orbit" if command != "compare" else "thesis_orbit"
        assert re.fullmatch(rf"{command}-{name}-\d{{8}}-\d{{6}}", folder.name), folder.name
        assert folder.parent.name == "runs"
        assert folder_kind(folder) == command
        assert main(["report", str(folder), "--no-screenshot", "--quiet"]) == 0
        assert (folder / "report.html").is_file()


def test_a_stopped_command_says_how_to_resume_it_and_resume_needs_out(tmp_path, monkeypatch, capsys):
    import os

    import sim.experiments.sweep as W
    from sim.cli import main

    monkeypatch.chdir(tmp_path)

    def stop(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(W, "run_point", stop)
    assert main(DEFAULT_COMMANDS["sweep"]) == 130
    err = capsys.readouterr().err
    (folder,) = os.listdir("runs")
    assert f"interrupted; to resume it, rerun the same uavloc sweep command with --out {Path('runs') / folder}" in err
    assert main([*DEFAULT_COMMANDS["sweep"], "--resume"]) == 2
    assert "--resume needs --out" in capsys.readouterr().err


def test_compare_without_the_thesis_method_shows_no_thesis_baseline(tmp_path, monkeypatch, capsys):
    import pandas as pd

    from sim.cli import main

    base = ["compare", "--rows", "thesis_orbit", "--seeds", "2", "--duration", "5", "--no-all"]
    monkeypatch.setenv("COLUMNS", "30")  # too narrow for the headers' words: lettered, with a legend
    assert main([*base, "--methods", "wind_estimate", "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "headers: A: wind_estimate (true_average)" in " ".join(out.split())
    csv = pd.read_csv(tmp_path / "a" / "comparison.csv")
    assert not any("thesis" in c for c in csv.columns)
    md = (tmp_path / "a" / "comparison.md").read_text()
    assert "thesis cell" not in md and "No thesis column" in md
    assert main([*base, "--methods", "thesis,wind_estimate", "--out", str(tmp_path / "b")]) == 0
    assert "wilcoxon_p_vs_thesis" in pd.read_csv(tmp_path / "b" / "comparison.csv").columns


# --- polish (item 9) --------------------------------------------------------------------------------


def _actions(parser, prefix=("uavloc",)):
    import argparse

    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                yield from _actions(sub, (*prefix, name))
        else:
            yield " ".join(prefix), a


def test_every_option_of_every_subcommand_has_help_text():
    import argparse

    from sim.cli import build_parser

    seen = set()
    missing = []
    for where, a in _actions(build_parser()):
        seen.add(where)
        if a.help == argparse.SUPPRESS or not (a.help or "").strip():
            missing.append(f"{where} {'/'.join(a.option_strings) or a.dest}")
    assert not missing, missing
    assert len(seen) >= 14  # uavloc and every subcommand were walked


def _rich(renderable, width: int) -> str:
    from rich.console import Console

    con = Console(width=width, record=True, file=__import__("io").StringIO())
    con.print(renderable)
    return con.export_text()


def _header_words_whole(table, text: str) -> bool:
    """Every word of every header of ``table`` appears whole in ``text`` (or the header was abbreviated
    and the legend line spells it out)."""
    legend = "\n".join(line for line in text.splitlines() if line.startswith("headers: ") or not line.startswith(("┃", "│", "┏", "┡", "└")))
    head = "\n".join(line for line in text.splitlines() if line.startswith("┃"))
    cells = [re.split(r"\s*┃\s*", line.strip("┃ ")) for line in head.splitlines()]
    words_shown = {w for row in cells for c in row for w in c.split()}
    for col in table.columns:
        words = str(col.header).split()
        if all(w in words_shown for w in words):
            continue
        if " ".join(words) not in " ".join(legend.split()):
            return False
    return True


@pytest.mark.parametrize("width", [40, 60, 80, 120])
def test_wide_tables_never_break_a_header_mid_word(width):
    from rich.table import Table

    from sim.cli.common import FittedTable, markdown_tables, run_summary_table

    metrics = {
        "scenario": "thesis_orbit",
        "seed": 1,
        "raw": {"rms_error_m": 10.2, "median_error_m": 9.2, "p95_error_m": 15.9},
        "estimators": {n: {"final_error_m": 4.25, "error_m_after": {"10": 4.9, "50": 3.5}} for n in ("true_average", "kalman")},
    }
    compare = Table(title="final error")
    compare.add_column("scenario")
    for m, e in (("wind_estimate", "true_average"), ("triangulation_wind", "triangulation"), ("all", "row's estimator")):
        compare.add_column(f"{m}\n({e})", justify="right")
    compare.add_row("thesis_orbit", "1.23 / 2.34", "0.98 / 1.50", "0.50 / 0.90 (bias_ls_crab)")
    md = (
        "### budget\n\n| source | only this source on (m) | all but this source (m) | all on minus all-but (m) |\n"
        "|---|---|---|---|\n| gps | 1.00 ± 0.20 | 2.00 ± 0.30 | +0.50 |\n"
    )
    (budget,) = [t for t in markdown_tables(md) if isinstance(t, FittedTable)]
    for t in (FittedTable(run_summary_table(metrics, "runs/x")), FittedTable(compare), budget):
        text = _rich(t, width)
        assert _header_words_whole(t.table, text), text
    # too narrow for the whole words: letters, and the legend says what each stands for
    text = _rich(FittedTable(compare), 40)
    assert "headers: A: " in text and "triangulation_wind (triangulation)" in " ".join(text.split())


def test_the_readme_states_the_test_count_and_time():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    m = re.search(r"`make test` runs (\d[\d,]*) tests in (?:about )?(\d+) min", readme)
    assert m, "the README says how many tests `make test` runs and how long it takes"


# --- the reports: the sweep's, the run's viewer picture, no section silently empty -------------------


def _sections(html_text: str) -> dict[str, str]:
    return dict(re.findall(r'<section id="([^"]+)">(.*?)</section>', html_text, re.S))


def _filled(body: str) -> bool:
    """A section body shows something: a figure, a table, or a paragraph saying what (or why not)."""
    text = re.sub(r"<h2>.*?</h2>", "", body, flags=re.S)
    return "<img" in text or "<table" in text or "<pre>" in text or bool(re.search(r"<p[^>]*>\s*\S", text))


@pytest.fixture(scope="module")
def sweep2(tmp_path_factory):
    """A two-key sweep, two seeds per point."""
    from sim.cli import main

    out = tmp_path_factory.mktemp("sweep2") / "s"
    args = ["sweep", "thesis_orbit", "--grid", "wind.steady.speed_mps=0,4", "--grid", "mission.orbit.radius_m=40,60"]
    assert main([*args, "--seeds", "2", "--set", "duration_s=8", "--out", str(out), "--quiet"]) == 0
    return out


def test_the_sweep_report_has_one_heat_map_per_figure_with_the_seed_spread_in_each_cell(sweep2, monkeypatch):
    import pandas as pd

    from sim.output import report

    made = []
    real = report.heat_figure

    def keep(*a, **k):
        fig = real(*a, **k)
        made.append((a, fig))
        return fig

    monkeypatch.setattr(report, "heat_figure", keep)
    html_text = report.write_report(sweep2).read_text()
    df = pd.read_csv(sweep2 / "results.csv")
    figures = [c for c in df.columns if c.endswith("_final_error_m")] + ["raw_p95_error_m", "raw_median_error_m"]
    metrics = [a[3] for a, _ in made]
    assert sorted(m for m in metrics if m != "measured_over_predicted") == sorted(figures)  # one map per figure
    kx, ky = "wind.steady.speed_mps", "mission.orbit.radius_m"
    for (_, _, _, metric), fig in [(a, f) for a, f in made if a[3] != "measured_over_predicted"]:
        ax = fig.axes[0]
        assert ax.get_xlabel() == kx and ax.get_ylabel() == ky
        xs = [float(t.get_text()) for t in ax.get_xticklabels()]
        ys = [float(t.get_text()) for t in ax.get_yticklabels()]
        texts = {(round(t.get_position()[0]), round(t.get_position()[1])): t.get_text() for t in ax.texts}
        for (i, y), (j, x) in [((i, y), (j, x)) for i, y in enumerate(ys) for j, x in enumerate(xs)]:
            cell = df[(df[kx] == x) & (df[ky] == y)][metric]
            m = re.fullmatch(r"([\d.]+)\n± ([\d.]+) \((\d+)\)", texts[(j, i)])
            assert m, texts[(j, i)]
            assert float(m.group(1)) == pytest.approx(cell.mean(), abs=0.006)
            assert float(m.group(2)) == pytest.approx(cell.std(ddof=1), abs=0.006)
            assert int(m.group(3)) == len(cell) == 2
    # the measured error beside the prediction: the table's ratio is measured / predicted
    pred = re.sub(r"<[^>]+>", " ", _sections(html_text)["prediction"])
    rows = re.findall(r"(\d\.00)\s+(\d+\.00)\s+([\d.]+)\s+([\d.]+|-)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)", pred)
    assert len(rows) == 4
    for *_, measured, _sd, predicted, ratio, _g1, _g2 in rows:
        assert float(ratio) == pytest.approx(float(measured) / float(predicted), abs=0.006)
    assert "measured_over_predicted" in metrics


def test_the_sweep_report_lists_failed_runs_and_failed_flights_with_their_reasons(sweep2, tmp_path):
    import shutil

    import pandas as pd

    from sim.output import report

    d = tmp_path / "s"
    shutil.copytree(sweep2, d)
    df = pd.read_csv(d / "results.csv")
    df.loc[1, "termination"] = "ground_contact: altitude 0.2 m"
    df.loc[5, "termination"] = "error: ValueError: the gimbal jammed"
    for c in [c for c in df.columns if c.endswith("_error_m")]:
        df.loc[5, c] = float("nan")
    df.to_csv(d / "results.csv", index=False)
    (d / "results.parquet").unlink()
    html_text = report.write_report(d).read_text()
    failed = re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", _sections(html_text)["failed"]))
    assert "1 run(s) raised and 1 flight(s) left the envelope, of 8" in failed
    assert "ground_contact: altitude 0.2 m" in failed and "error: ValueError: the gimbal jammed" in failed
    head = re.sub(r"<[^>]+>", " ", _sections(html_text)["results"])
    assert "failed runs: 1, flights that left the envelope: 1" in head


def test_an_interrupted_sweeps_report_says_it_is_incomplete(sweep2, tmp_path):
    import json
    import shutil

    import pandas as pd

    from sim.output import report

    d = tmp_path / "s"
    shutil.copytree(sweep2, d)
    lines = (d / "runs.jsonl").read_text().splitlines()
    (d / "runs.jsonl").write_text("\n".join(lines[:3]) + "\n" + lines[3][:40])  # 3 runs and a torn line
    kept = [json.loads(x)["index"] for x in lines[:3]]
    df = pd.read_csv(d / "results.csv")
    df[df["index"].isin(kept)].to_csv(d / "results.csv", index=False)
    (d / "results.parquet").unlink()
    text = re.sub(r"\s+", " ", report.write_report(d).read_text())
    assert "Incomplete: 3 of the 8 runs this sweep plans" in text and f"--out {d}" in text
    full = re.sub(r"\s+", " ", report.write_report(sweep2).read_text())
    assert "Incomplete" not in full and "8 runs of 8" in full


def test_the_run_report_embeds_the_viewer_picture_or_says_why_not(tmp_path, monkeypatch):
    import base64
    import html
    import io

    from PIL import Image

    from sim.cli import main
    from sim.output import figures, report

    out = tmp_path / "r"
    assert main(["run", "thesis_orbit", "--no-render", "--duration", "8", "--out", str(out), "--quiet"]) == 0
    try:
        figures.check_headless_viewer()
        available = True
    except figures.FiguresUnavailable:
        available = False
    if available:
        viewer = _sections(report.write_report(out).read_text())["viewer"]
        (b64,) = re.findall(r'src="data:image/png;base64,([^"]+)"', viewer)
        assert Image.open(io.BytesIO(base64.b64decode(b64))).size == figures.DEFAULT_SIZE
    monkeypatch.setattr(
        figures, "check_headless_viewer", lambda: (_ for _ in ()).throw(figures.FiguresUnavailable("no Vulkan driver found"))
    )
    viewer = html.unescape(_sections(report.write_report(out).read_text())["viewer"])
    assert "<img" not in viewer and "the viewer's headless renderer is not available here (no Vulkan driver found)" in viewer


@pytest.fixture(scope="module")
def every_report(default_folders, sweep2, tmp_path_factory):
    from sim.cli import main
    from sim.output import report

    snap = tmp_path_factory.mktemp("snap") / "s"
    pytest.importorskip("pyrender")
    assert main(["snapshot", "flat_field", "--out", str(snap), "--width", "160", "--height", "120", "--top-size", "200"]) == 0
    folders = {**default_folders, "sweep2": sweep2, "snapshot": snap}
    return {k: report.write_report(f, out=f / "r.html", screenshot=False).read_text() for k, f in folders.items()}


def test_no_report_section_is_silently_empty(every_report):
    for kind, html_text in every_report.items():
        sections = _sections(html_text)
        assert sections, kind
        for sid, body in sections.items():
            assert _filled(body), f"{kind}: section {sid!r} is empty"


def test_the_report_knows_how_often_a_running_sweep_rewrites_its_results():
    from sim.experiments import sweep
    from sim.output import report

    assert report.RESULTS_EVERY_S == sweep.RESULTS_EVERY_S
