"""Reliability of inputs, run folders and sweep statistics (docs/reliability.md)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sim.cli import main
from sim.config import limits as L
from sim.config.errors import UavlocInputError
from sim.config.scenario import AircraftSpec, InitialSpec, MissionSpec, load_scenario

REPO = Path(__file__).resolve().parents[1]
RERUN = Path(sys.executable).parent / "rerun"
RUN = ["run", "thesis_orbit", "--no-render", "--quiet", "--no-plots"]


# --- 1. validation before anything is written -----------------------------------------------------


def test_schema_limits_are_the_runtime_limits():
    f = AircraftSpec.model_fields["fdm_rate_hz"].metadata
    assert {getattr(m, "ge", None) for m in f} >= {L.FDM_RATE_HZ_MIN} and {getattr(m, "le", None) for m in f} >= {L.FDM_RATE_HZ_MAX}
    for spec in (InitialSpec, MissionSpec):
        m = spec.model_fields["airspeed_mps"].metadata
        assert L.TRIM_AIRSPEED_MPS_MIN in [getattr(x, "ge", None) for x in m]
        assert L.TRIM_AIRSPEED_MPS_MAX in [getattr(x, "le", None) for x in m]
    src = (REPO / "sim" / "vehicle" / "fdm.py").read_text()
    assert "8.0 <= airspeed_mps <= 30.0" not in src and "L.TRIM_AIRSPEED_MPS_MIN" in src
    # the edges the schema accepts are accepted by the runtime (JSBSim trims there)
    for v in (L.TRIM_AIRSPEED_MPS_MIN, L.TRIM_AIRSPEED_MPS_MAX):
        load_scenario("thesis_orbit", [f"initial.airspeed_mps={v}"])
    with pytest.raises(UavlocInputError, match="initial.airspeed_mps"):
        load_scenario("thesis_orbit", [f"initial.airspeed_mps={L.TRIM_AIRSPEED_MPS_MAX + 0.5}"])
    with pytest.raises(UavlocInputError, match="whole number of Hz"):
        load_scenario("thesis_orbit", ["aircraft.fdm_rate_hz=100.5"])


def test_an_orbit_tighter_than_the_bank_limit_is_refused_and_one_above_it_is_held(tmp_path):
    import math

    from sim.vehicle.autopilot import AutopilotGains

    assert math.radians(L.ROLL_LIMIT_DEG) == AutopilotGains().roll_limit_rad  # the schema uses the autopilot's limit
    r_min = 13.0**2 / (9.80665 * math.tan(math.radians(40.0)))  # Vg^2 / (g tan phi_max): 20.5 m
    assert L.min_orbit_radius_m(13.0) == pytest.approx(r_min, rel=1e-12)
    assert L.min_orbit_radius_m(13.0, 2.24) == pytest.approx((13.0 + 2.24) ** 2 / 9.80665 / math.tan(math.radians(40)))
    with pytest.raises(
        UavlocInputError,
        match=r"key 'mission\.orbit\.radius_m': 8 m is tighter than the autopilot "
        r"can fly at mission\.airspeed_mps 13 m/s: 20\.5 m in still air.*"
        r"use at least 21 m",
    ):
        load_scenario("thesis_orbit", ["mission.orbit.radius_m=8"])
    load_scenario("thesis_orbit", ["mission.orbit.radius_m=21"])
    with pytest.raises(UavlocInputError, match="mission.orbit.radius_m"):  # a faster airspeed needs a wider orbit
        load_scenario("thesis_orbit", ["mission.orbit.radius_m=25", "mission.airspeed_mps=15"])
    # the bound is the aircraft's: in still air a radius a quarter above it is held (8 m used to fly ~26 m
    # and end "duration", not failed)
    out = tmp_path / "r26"
    assert (
        main(
            [
                "run",
                "ideal",
                "--set",
                "mission.orbit.radius_m=26",
                "--no-render",
                "--duration",
                "60",
                "--quiet",
                "--no-plots",
                "--no-recording",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert json.loads((out / "metrics.json").read_text())["orbit"]["radius_rms_error_m"] < 0.5


def test_rates_are_checked_by_the_schema_with_a_divisor_hint():
    with pytest.raises(
        UavlocInputError,
        match=r"camera.rate_hz \(3.0 Hz\) must divide aircraft.fdm_rate_hz "
        r"\(100.0 Hz\); choose e.g. 2 Hz or 4 Hz",
    ):
        load_scenario("thesis_orbit", ["camera.rate_hz=3"])
    load_scenario("thesis_orbit", ["camera.rate_hz=4", "telemetry.rate_hz=20"])


def test_moving_average_window_orbit_or_whole_number():
    est = "estimators=[{name: m, kind: moving_average, params: {window: %s}}]"
    for ok in ("orbit", "1", "25"):
        load_scenario("thesis_orbit", [est % ok, "mission.center_estimator=m"])
    for bad in ("0", "-3", "2.5", "true", "weekly"):
        with pytest.raises(UavlocInputError, match="params.window': window must be a whole number of samples >= 1 or 'orbit'"):
            load_scenario("thesis_orbit", [est % bad, "mission.center_estimator=m"])


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "heightmap .* not found"),
        (np.zeros(5), "must be a 2-D array at least 2 x 2, got shape \\(5,\\)"),
        (np.array([[0.0, 1.0], [np.nan, 2.0]]), "holds 1 NaN height\\(s\\), the first at row 1, column 0"),
    ],
)
def test_bad_heightmap_is_exit_2_before_the_run_folder(tmp_path, content, message, capsys):
    if content is not None:
        np.save(tmp_path / "h.npy", content)
    (tmp_path / "s.yaml").write_text("terrain: {kind: heightmap, file: h.npy, size_m: [200, 200]}\n")
    (tmp_path / "scn.yaml").write_text("base: thesis_orbit\nscene: {file: s.yaml}\n")  # relative to the scenario
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "scn.yaml"), "--no-render", "--quiet", "--duration", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "s.yaml" in err and "terrain.file" in err
    import re

    assert re.search(message, err), err
    assert not out.exists()


# --- 3. paths ------------------------------------------------------------------------------------


def test_scene_file_relative_to_the_scenario_and_its_own_target(tmp_path, monkeypatch):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "field.yaml").write_text("target: {north_m: 12.0, east_m: -7.0, size_m: [3.0, 2.0]}\n")
    (tmp_path / "scn.yaml").write_text("scene: {file: sub/field.yaml}\n")
    monkeypatch.chdir("/")  # not found from the cwd: only relative to the scenario file
    scn = load_scenario(tmp_path / "scn.yaml")
    from sim.world import build_scene, target_size_of

    assert Path(scn.scene.file) == (tmp_path / "sub" / "field.yaml").resolve()
    scene = build_scene(scn)
    assert scene.target.center_ned_m[:2].tolist() == [12.0, -7.0]  # the scene file's target, not (0, 0)
    assert scene.target.size_m == (3.0, 2.0) and target_size_of(scn, scene) == 3.0
    # a scenario that gives the target still moves it (the shipped scenarios do)
    scn2 = load_scenario(tmp_path / "scn.yaml", ["scene.target.north_m=80"])
    assert build_scene(scn2).target.center_ned_m[:2].tolist() == [80.0, -7.0]


@pytest.mark.parametrize("name", ["../../etc/passwd", "/abs/olute", "a/b\\c", "..", "x" * 300, "   "])
def test_scenario_name_is_sanitised_for_the_default_out_dir(name):
    from sim.cli.run import default_out_dir

    out = default_out_dir(name)
    assert out.parent == Path("runs") and ".." not in out.name and "/" not in out.name and "\\" not in out.name
    assert len(out.name) <= 64 + 20


# --- 4. run folders ------------------------------------------------------------------------------


def test_refuse_a_folder_with_another_run_unless_force(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(RUN + ["--duration", "2", "--out", str(out)]) == 0
    first = json.loads((out / "metrics.json").read_text())
    (out / "notes.txt").write_text("mine")
    assert main(RUN + ["--duration", "3", "--out", str(out)]) == 2
    assert "holds another run's files" in capsys.readouterr().err
    assert json.loads((out / "metrics.json").read_text()) == first  # untouched
    assert main(RUN + ["--duration", "3", "--out", str(out), "--force"]) == 0
    assert json.loads((out / "metrics.json").read_text())["sim_time_s"] == pytest.approx(3.0, abs=0.02)
    assert (out / "notes.txt").read_text() == "mine"  # --force deletes run files only


def test_a_crashing_plugin_estimator_names_its_line_and_leaves_a_traceback(tmp_path, user_plugin, capsys):
    from plugin_sources import CRASH_LINE, CRASHY

    plugin = user_plugin("crash_est", CRASHY.format(crash='return 1 <= "one"  # a plug-in bug on the third frame'))
    scn = tmp_path / "mine.yaml"
    scn.write_text(
        "base: thesis_orbit\nname: mine\nestimators:\n  - {name: true_average, kind: true_average}\n"
        "  - {name: crashy, kind: 'crash_est:Crashy'}\n"
    )
    out = tmp_path / "out"
    rc = main(["run", str(scn), "--no-render", "--quiet", "--no-plots", "--duration", "5", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert "TypeError" in err and f"{plugin}:{CRASH_LINE} in update" in err, err
    log = (out / "error.log").read_text()
    assert "Traceback (most recent call last)" in log and 'return 1 <= "one"' in log
    assert f"traceback in {out / 'error.log'}" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["termination"].startswith("error: TypeError") and m["camera"] == "analytic"
    # the folder now holds a run's files: a new run there needs --force, which also clears error.log
    assert main(["run", str(scn), "--no-render", "--quiet", "--no-plots", "--duration", "5", "--out", str(out)]) == 2
    assert "error.log" in capsys.readouterr().err


def test_sample_stream_equals_the_final_file(tmp_path):
    from sim.loop import run_scenario
    from sim.output.run_folder import SampleStream, write_outputs

    scn = load_scenario("search_and_orbit", ["duration_s=60", "seed=1"])
    stream = SampleStream(tmp_path / "stream.csv", [e.name for e in scn.estimators], every_s=0.0)
    res = run_scenario(scn, render=False, on_sample=stream)
    stream.close()
    write_outputs(res, tmp_path)
    streamed = pd.read_csv(tmp_path / "stream.csv")
    final = pd.read_csv(tmp_path / "samples.csv")
    assert len(final) > 10 and list(streamed.columns) == list(final.columns)
    pd.testing.assert_frame_equal(streamed, final, check_dtype=False, atol=1e-6)


def _start(out: Path) -> subprocess.Popen:
    code = "import sys; from sim.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen(
        [sys.executable, "-c", code, *RUN, "--duration", "600", "--out", str(out)],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # as from a terminal: SIGINT not inherited as ignored (Python then raises on it)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _wait_rows(out: Path, proc, rows: int = 20, timeout_s: float = 120) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        f = out / "samples.csv"
        if f.exists() and f.read_text().count("\n") > rows:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    pytest.fail("no rows streamed")


def test_sigkill_leaves_streamed_samples_and_no_metrics(tmp_path):
    out = tmp_path / "killed"
    proc = _start(out)
    try:
        _wait_rows(out, proc)
    finally:
        proc.kill()
        proc.communicate()
    df = pd.read_csv(out / "samples.csv")
    assert len(df) > 20 and df["t_s"].is_monotonic_increasing
    assert not (out / "metrics.json").exists()  # recognisably incomplete
    assert (out / "scenario.yaml").exists()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_sigterm_is_handled_like_ctrl_c(tmp_path, sig):
    out = tmp_path / "termed"
    proc = _start(out)
    try:
        _wait_rows(out, proc)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["termination"] == f"interrupted: {sig.name}" and m["sim_time_s"] > 1
    said = [ln for ln in err.splitlines() if "interrupted" in ln]
    assert len(said) == 1 and "partial outputs in" in said[0], err  # one message, naming the folder
    assert len(pd.read_csv(out / "samples.csv")) > 20
    v = subprocess.run([str(RERUN), "rrd", "verify", str(out / "recording.rrd")], capture_output=True, text=True, timeout=120)
    assert v.returncode == 0, v.stderr


# --- 5. failed flights in sweeps and studies -------------------------------------------------------


def test_sweep_counts_failed_flights_and_leaves_them_out(tmp_path, capsys):
    out = tmp_path / "sw"
    rc = main(
        [
            "sweep",
            "thesis_orbit",
            "--grid",
            "envelope.min_height_above_terrain_m=2,100",
            "--seeds",
            "2",
            "--duration",
            "3",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    assert "failed flights (left the envelope) left out of the summary: 2" in " ".join(capsys.readouterr().out.split())
    res = pd.read_csv(out / "results.csv")
    bad = res[res["envelope.min_height_above_terrain_m"] == 100]
    assert bad["termination"].str.startswith("ground_contact").all() and bad["flight_failed"].all()
    s = pd.read_csv(out / "summary.csv").set_index("envelope.min_height_above_terrain_m")
    assert s.loc[2, "runs"] == 2 and s.loc[2, "flight_failed_excluded"] == 0
    assert s.loc[100, "runs"] == 0 and s.loc[100, "flight_failed_excluded"] == 2
    assert np.isnan(s.loc[100, "raw_p95_error_m"])

    from sim.experiments.sweep import summarise

    both = summarise(res, ["envelope.min_height_above_terrain_m"], include_flight_failed=True).set_index(
        "envelope.min_height_above_terrain_m"
    )
    assert both.loc[100, "runs"] == 2


def test_study_leaves_failed_flights_out_and_says_so():
    from sim.config.scenario import load_scenario as ls
    from sim.experiments.study import _summarise, study_payload

    base = ls("thesis_orbit")

    def run(seed, reject, ff, err):
        m = {
            "termination": "ground_contact: x" if ff else "duration",
            "flight_failed": ff,
            "raw": {},
            "estimators": {e.name: {"final_error_m": err} for e in base.estimators},
        }
        return {
            "seed": seed,
            "reject": reject,
            "metrics": m,
            "err_m": np.array([err]),
            "geometry": np.array([[0.0, 60.0, 20.0, 0.0]]),
            "failed": False,
            "flight_failed": ff,
        }

    out = [run(0, None, False, 1.0), run(0, 30.0, False, 1.0), run(1, None, True, 500.0), run(1, 30.0, False, 3.0)]
    res = _summarise(base, out, [], 2, 30.0, 2000, False)
    assert res.flight_failed == 1 and len(res.runs) == 4
    assert res.filters["kalman"]["without"][0] == 1.0  # the 500 m crash is not in the mean
    assert study_payload(res)["runs_flight_failed_excluded"] == 1
    assert [r["flight_failed"] for r in res.runs].count(True) == 1


def test_the_view_hint_is_a_command_that_works_here(monkeypatch, tmp_path):
    import shutil

    from sim.cli.common import uavloc_command as _uavloc_command

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(shutil, "which", lambda name: None)  # no activated virtual environment
    monkeypatch.setattr(sys, "argv", [".venv/bin/uavloc", "run"])
    assert _uavloc_command() == os.path.join(".venv", "bin", "uavloc")
    monkeypatch.setattr(sys, "argv", [str(tmp_path / "v" / "bin" / "uavloc"), "run"])
    assert _uavloc_command() == os.path.join("v", "bin", "uavloc")
    monkeypatch.setattr(shutil, "which", lambda name: "/usr/local/bin/uavloc")
    assert _uavloc_command() == "uavloc"


def test_scenario_yaml_says_how_to_fly_the_run_again_and_does(tmp_path):
    first, again = tmp_path / "first", tmp_path / "again"
    opts = ["--no-render", "--duration", "20", "--quiet", "--no-plots", "--no-recording"]
    assert main(["run", "thesis_orbit", "--seed", "3", *opts, "--out", str(first)]) == 0
    head = (first / "scenario.yaml").read_text().splitlines()[0]
    assert head.startswith("# ") and "`uavloc run scenario.yaml --no-render` flies it again" in head
    assert json.loads((first / "metrics.json").read_text())["camera"] == "analytic"
    assert main(["run", str(first / "scenario.yaml"), *opts, "--out", str(again)]) == 0  # the seed is in the file
    assert (first / "samples.csv").read_bytes() == (again / "samples.csv").read_bytes()
