"""Reliability, round 3 (issue #23): each case fails on the code before its fix."""

from __future__ import annotations

import pandas as pd
import pytest

from sim.cli import main
from sim.config.errors import UavlocInputError


def _short_run(out, *sets: str, duration_s: str = "5", flags: tuple[str, ...] = ()) -> int:
    """``uavloc run thesis_orbit --no-render --duration S --out OUT [flags]`` with each of ``sets`` as a --set;
    its exit code."""
    sets_args = [a for s in sets for a in ("--set", s)]
    return main(["run", "thesis_orbit", "--no-render", "--duration", duration_s, "--out", str(out), *flags, *sets_args])


@pytest.mark.parametrize("name", ["true", "est", "true_uav", "true_now"])
def test_an_estimator_name_that_would_overwrite_samples_columns_is_refused(tmp_path, capsys, name):
    out = tmp_path / "x"
    code = _short_run(out, f"estimators=[{{name: '{name}', kind: true_average}}]", f"mission.center_estimator='{name}'")
    assert code == 2 and not out.exists()
    err = capsys.readouterr().err
    assert "estimators[0].name" in err and f"{name}_" in err and "choose another name" in err


def test_every_samples_csv_header_is_unique_for_any_accepted_name():
    from sim.harness.sample import EXTRA_COLUMNS, SAMPLE_COLUMNS, columns, estimator_name_problem

    for name in ["true_average", "kalman", "wind", "orbit", "true_uav_x", "est_x", "pixel", "gimbal"]:
        if estimator_name_problem(name) is None:
            cols = columns([name]) + list(EXTRA_COLUMNS)
            assert len(cols) == len(set(cols)), name
    assert len(SAMPLE_COLUMNS) == len(set(SAMPLE_COLUMNS))


def test_a_swept_key_ending_in_error_m_is_a_key_not_a_figure(tmp_path):
    out = tmp_path / "s"
    assert (
        main(
            [
                "sweep",
                "thesis_orbit",
                "--grid",
                "envelope.orbit_radius_error_m=20,30",
                "--seeds",
                "1",
                "--duration",
                "5",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    summary = pd.read_csv(out / "summary.csv")
    assert sorted(summary["envelope.orbit_radius_error_m"]) == [20, 30]


def test_a_sweep_checks_every_points_scene_before_its_first_run(tmp_path, monkeypatch):
    from sim.experiments import sweep

    flown = []
    monkeypatch.setattr(sweep, "run_point", lambda *a, **k: flown.append(a) or {})
    with pytest.raises(UavlocInputError, match=r"scene\.target\.motion: the target leaves the scene"):
        sweep.run_sweep(
            "thesis_orbit",
            [("scene.target.motion.speed_mps", ["0.5", "5"])],
            [0],
            tmp_path / "s",
            fixed=("scene.target.motion.kind=constant_velocity", "duration_s=200"),
        )
    assert not flown and not (tmp_path / "s").exists()


PLUGINS = '''
import math
import numpy as np


class Exits:
    def __init__(self, after_s=5.0):
        self.after_s = after_s

    def reset(self):
        pass

    def update(self, obs):
        if obs.t_s > self.after_s:
            raise SystemExit(0)

    def estimate(self, t_s):
        return None


class Diverges:
    """The last used raw estimate until after_s, NaN from then on."""

    def __init__(self, after_s=10.0):
        self.after_s, self.last = after_s, None

    def reset(self):
        self.last = None

    def update(self, obs):
        if obs.ground_ned_m is not None:
            self.last = np.asarray(obs.ground_ned_m, float)[:2]

    def estimate(self, t_s):
        if self.last is None:
            return None
        return np.array([math.nan, math.nan]) if t_s > self.after_s else self.last
'''


def _plugin_run(tmp_path, user_plugin, kind: str) -> tuple[int, object]:
    import json

    user_plugin("bad_plugins", PLUGINS)
    out = tmp_path / "run"
    code = _short_run(
        out,
        f"estimators=[{{name: true_average, kind: true_average}}, {{name: p, kind: 'bad_plugins:{kind}'}}]",
        duration_s="20",
        flags=("--quiet", "--no-plots", "--no-recording"),
    )
    m = out / "metrics.json"
    return code, (json.loads(m.read_text()) if m.exists() else None), out


def test_a_plugin_calling_sys_exit_fails_the_run_instead_of_ending_it_as_a_success(tmp_path, user_plugin, capsys):
    code, metrics, out = _plugin_run(tmp_path, user_plugin, "Exits")
    assert code == 1  # was 0, with no metrics.json
    assert "called sys.exit(0)" in capsys.readouterr().err
    assert (out / "error.log").is_file() and metrics is not None and metrics["termination"].startswith("error")


def test_a_plugin_whose_final_estimate_is_nan_has_no_final_error(tmp_path, user_plugin):
    code, metrics, _ = _plugin_run(tmp_path, user_plugin, "Diverges")
    assert code == 0
    p = metrics["estimators"]["p"]
    assert p["final_error_m"] is None and p["no_final_estimate"] is True  # it kept its last finite error before
    assert metrics["estimators"]["true_average"]["final_error_m"] is not None
    assert "no_final_estimate" not in metrics["estimators"]["true_average"]


# a flight that cannot hold its orbit: |radius error| above 0.01 m for 1 s after the settle time
NOT_HELD = ("envelope.orbit_radius_error_m=0.01", "envelope.orbit_error_s=1", "mission.orbit.settle_s=2")


def test_experiments_leave_failed_flights_out_count_them_and_say_so():
    from sim.experiments.budget import markdown, run_budget
    from sim.experiments.consistency_study import nees_study
    from sim.experiments.plan import check_plan

    st = nees_study("thesis_orbit", seeds=1, overrides=NOT_HELD, duration_s=20)
    assert len(st.failed) == 1 and "orbit_not_held" in st.failed[0][1]  # no verdict from it

    b = run_budget("thesis_orbit", seeds=1, duration_s=20, sources=["attitude"], fixed=NOT_HELD)
    assert all(r["n"] == 0 for r in b.rows if r.get("in_scenario", True))
    assert "left the envelope and are left out" in markdown(b, "t")

    with pytest.raises(RuntimeError, match=r"0 grid points produced a result \(1 runs failed\)"):  # no rho from it
        check_plan("thesis_orbit", radii_m=(50.0,), altitudes_m=(60.0,), seeds=1, overrides=NOT_HELD, duration_s=20)


def test_a_comparison_counts_a_failed_flight_as_a_failed_run():
    from sim.experiments import compare as C

    cells = C.run_comparison(
        seeds=1,
        duration_s=20,
        rows=C.select(["thesis_orbit"], C.ROWS, "row"),
        methods=C.select(["thesis", "cv_kalman"], C.METHODS, "method"),
        include_all=False,
    )
    # the same, failing: the envelope overrides go in through a row of their own
    row = C.Row("held_badly", "thesis_orbit", NOT_HELD)
    bad = C.run_comparison(
        seeds=1, duration_s=20, rows=(row,), methods=C.select(["thesis", "cv_kalman"], C.METHODS, "method"), include_all=False
    )
    assert all(c.errors_m for c in cells) and all(not c.errors_m and c.failed == 1 for c in bad)


def _snapshot(d):
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(d.iterdir())}


COMMANDS = {
    "run": ["run", "thesis_orbit", "--no-render", "--duration", "5", "--no-recording", "--no-plots", "--quiet"],
    "sweep": ["sweep", "thesis_orbit", "--grid", "wind.steady.speed_mps=0,2", "--seeds", "1", "--duration", "5", "--quiet"],
    "study": ["study", "--seeds", "2", "--duration", "5", "--json"],
    "compare": ["compare", "--rows", "thesis_orbit", "--methods", "thesis", "--seeds", "1", "--duration", "5", "--no-all"],
}


@pytest.fixture(scope="module")
def command_folders(tmp_path_factory):
    """One folder of each command's outputs, and one of a user's own files."""
    root = tmp_path_factory.mktemp("folders")
    out = {}
    for kind, args in COMMANDS.items():  # each command's own outputs, made by the command
        d = root / kind
        assert main([*args, "--out", str(d)]) == 0, kind
        out[kind] = d
    user = root / "user"
    user.mkdir()
    (user / "results.csv").write_text("my,own\n1,2\n")
    (user / "notes.txt").write_text("mine\n")
    out["files"] = user
    return out


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_no_command_changes_a_folder_it_did_not_write(command, command_folders, capsys):
    for kind, d in command_folders.items():
        if kind == command:
            continue
        before = _snapshot(d)
        for extra in ([], ["--force"] if command in ("run", "compare") else []):
            code = main([*COMMANDS[command], "--out", str(d), *extra])
            assert code == 2, (command, kind, extra)
            assert _snapshot(d) == before, (command, kind, extra)  # not a byte, not a time stamp
        err = capsys.readouterr().err
        assert "writes only into an empty folder or its own" in err


def test_run_force_never_deletes_the_scenario_it_flies(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    scn = d / "scenario.yaml"
    scn.write_text("base: thesis_orbit\nname: mine\n")
    assert main(["run", str(scn), "--no-render", "--duration", "5", "--out", str(d), "--force", "--quiet"]) == 2
    assert scn.read_text() == "base: thesis_orbit\nname: mine\n"


def test_sweep_and_compare_outputs_follow_the_umask(command_folders):
    import os
    import stat

    mask = os.umask(0)
    os.umask(mask)
    want = 0o666 & ~mask
    for kind, names in (("sweep", ("results.csv", "summary.csv", "sweep.json")), ("compare", ("comparison.json",))):
        for n in names:
            assert stat.S_IMODE((command_folders[kind] / n).stat().st_mode) == want, (kind, n)  # was 0o600


def test_a_sweep_of_too_many_runs_and_a_hanging_random_walk_are_refused_at_once(tmp_path, capsys):
    values = ",".join(str(k) for k in range(450))
    code = main(
        [
            "sweep",
            "thesis_orbit",
            "--grid",
            f"wind.steady.speed_mps={values}",
            "--grid",
            f"camera.pixel_noise_px={values}",
            "--seeds",
            "1",
            "--out",
            str(tmp_path / "s"),
        ]
    )
    assert code == 2 and "202,500 runs" in capsys.readouterr().err
    code = _short_run(tmp_path / "r", "scene.target.motion={kind: random_walk, speed_mps: 1, step_s: 1.0e-7}")
    assert code == 2 and "step_s" in capsys.readouterr().err  # refused at validation (it hung: ~1e9 steps)


COV_PLUGIN = '''
import numpy as np


class BadCov:
    """The true average with a covariance that is no covariance (``how``: singular, negative, shape)."""

    def __init__(self, how="singular"):
        self.how, self.pts = how, []

    def reset(self):
        self.pts = []

    def update(self, obs):
        if obs.ground_ned_m is not None and obs.used:
            self.pts.append(np.asarray(obs.ground_ned_m, float)[:2])

    def estimate(self, t_s):
        return np.mean(self.pts, axis=0) if self.pts else None

    def covariance(self, t_s):
        if not self.pts:
            return None
        return {"singular": np.zeros((2, 2)), "negative": -np.eye(2), "shape": np.eye(4)}[self.how]
'''


@pytest.mark.parametrize("how", ["singular", "negative", "shape"])
def test_nees_leaves_a_covariance_that_is_none_out_and_says_why(user_plugin, how):
    from sim.experiments.consistency_study import nees_study

    user_plugin("badcov", COV_PLUGIN)
    st = nees_study(
        "thesis_orbit",
        seeds=2,
        duration_s=20,
        overrides=(f"estimators=[{{name: true_average, kind: true_average}}, {{name: b, kind: 'badcov:BadCov', params: {{how: {how}}}}}]",),
    )
    row = next(r for r in st.rows if r.estimator == "b")
    assert row.verdict == "n/a" and len(row.invalid) == 2  # no verdict (it crashed, or judged a negative one)
    assert {"singular": "positive definite", "negative": "positive definite", "shape": "shape"}[how] in row.invalid[0][1]


@pytest.mark.parametrize(
    "source, what",
    [
        ("def broken(:\n", "SyntaxError"),
        ("raise RuntimeError('config missing')\n", "RuntimeError: config missing"),
        ("class Est:\n    def __init__(self):\n        raise KeyError('no table')\n", "its constructor raised"),
    ],
)
def test_a_plugin_that_fails_to_import_or_build_is_an_input_error_naming_its_file(tmp_path, user_plugin, capsys, source, what):
    user_plugin("badmod", source)
    out = tmp_path / "r"
    code = _short_run(out, "estimators=[{name: true_average, kind: true_average}, {name: b, kind: 'badmod:Est'}]")
    assert code == 2 and not out.exists()  # was an internal error (exit 1)
    err = capsys.readouterr().err
    assert what in err and "badmod.py" in err


@pytest.mark.parametrize("text", ['{"scenario": "thesis_orbit", "seed": 1, "fra', "[1, 2]", ""])
def test_report_on_a_half_written_or_foreign_metrics_json_is_an_input_error(command_folders, tmp_path, capsys, text):
    import shutil

    d = tmp_path / "run"
    shutil.copytree(command_folders["run"], d)
    (d / "metrics.json").write_text(text)
    assert main(["report", str(d)]) == 2  # was an internal error
    err = capsys.readouterr().err
    assert "metrics.json" in err and "fly the run again" in err


def test_a_study_with_no_usable_run_keeps_its_runs_and_says_so(tmp_path, capsys):
    scn = tmp_path / "held_badly.yaml"
    scn.write_text(
        "base: thesis_orbit\nname: held_badly\nenvelope: {orbit_radius_error_m: 0.01, orbit_error_s: 1}\nmission: {orbit: {settle_s: 2}}\n"
    )
    out = tmp_path / "study"
    assert (
        main(["study", "--scenario", str(scn), "--seeds", "2", "--duration", "20", "--out", str(out), "--json"]) == 1
    )  # was an internal error, and the flown runs were lost
    assert "no run produced a used sample" in capsys.readouterr().err
    runs = pd.read_csv(out / "runs.csv")
    assert len(runs) == 4 and runs["termination"].astype(str).str.startswith("orbit_not_held").all()


def test_a_sweep_whose_every_flight_failed_exits_1(tmp_path, capsys):
    code = main(
        [
            "sweep",
            "thesis_orbit",
            "--grid",
            "wind.steady.speed_mps=0,2",
            "--seeds",
            "1",
            "--duration",
            "20",
            "--set",
            NOT_HELD[0],
            "--set",
            NOT_HELD[1],
            "--set",
            NOT_HELD[2],
            "--out",
            str(tmp_path / "s"),
            "--quiet",
        ]
    )
    assert code == 1 and "no run of the sweep gave a result" in capsys.readouterr().err  # it exited 0
    assert (tmp_path / "s" / "results.csv").is_file()  # and kept them


def test_seeds_true_and_a_motion_without_a_kind_are_refused(tmp_path, capsys):
    f = tmp_path / "s.yaml"
    f.write_text("scenario: thesis_orbit\nseeds: true\ngrid:\n  wind.steady.speed_mps: [0, 2]\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2  # was 1 seed
    assert "not a yes/no" in capsys.readouterr().err
    with pytest.raises(UavlocInputError, match="give the motion's kind"):
        from sim.config.scenario import load_scenario

        load_scenario("thesis_orbit", ["scene.target.motion={speed_mps: 3, heading_deg: 90}"])  # was stationary


@pytest.mark.parametrize("pitch", ["90", "nan", "-80"])
def test_plan_refuses_a_pitch_no_orbit_has(pitch, capsys):
    assert main(["plan", "thesis_orbit", "--pitch-deg", pitch]) == 2  # 90 recommended an orbit, nan crashed
    assert "--pitch-deg" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["run", "sweep", "study", "compare", "budget", "report", "snapshot", "figures"])
def test_an_empty_out_is_refused(command, capsys):
    args = {
        "run": ["run", "thesis_orbit"],
        "sweep": ["sweep", "thesis_orbit"],
        "study": ["study"],
        "compare": ["compare"],
        "budget": ["budget", "thesis_orbit"],
        "report": ["report", "."],
        "snapshot": ["snapshot", "flat_field"],
        "figures": ["figures"],
    }[command]
    assert main([*args, "--out", ""]) == 2  # "" was the working folder
    assert "empty path" in capsys.readouterr().err


SHAPE_PLUGIN = """
import math
import numpy as np


class Odd:
    def __init__(self, what="shape"):
        self.what, self.n = what, 0

    def reset(self):
        pass

    def update(self, obs):
        self.n += 1

    def estimate(self, t_s):
        if self.n < 5:
            return None
        return np.zeros(5) if self.what == "shape" else np.array([math.nan, 1.0])
"""


@pytest.mark.parametrize(
    "what, centre, says",
    [
        ("shape", False, "returned shape (5,)"),
        ("nan", True, "orbit centre's estimator 'p' returned a non-finite estimate"),
    ],
)
def test_a_wrong_estimate_is_reported_naming_its_estimator(tmp_path, user_plugin, capsys, what, centre, says):
    user_plugin("odd_plugins", SHAPE_PLUGIN)
    sets = [
        "--set",
        f"estimators=[{{name: true_average, kind: true_average}}, {{name: p, kind: 'odd_plugins:Odd', params: {{what: {what}}}}}]",
    ]
    if centre:
        sets += ["--set", "mission.center_estimator=p"]
    out = tmp_path / "r"
    code = main(["run", "thesis_orbit", "--no-render", "--duration", "20", "--out", str(out), "--no-recording", "--no-plots", *sets])
    assert code == 1 and says in capsys.readouterr().err  # a numpy message / "Orbit center_ne_m must be finite", exit 2
    assert (out / "error.log").is_file()
