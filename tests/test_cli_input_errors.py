"""Every user mistake in every subcommand exits 2 with one message naming the option or file, the key
and what is allowed (docs/reliability.md). Each case is driven through ``sim.cli.main``; none flies."""

from __future__ import annotations

import os
import time

import pytest

from sim.cli import main


@pytest.fixture()
def afile(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    return f


def _cases(tmp, afile):
    bad_scn = tmp / "bad.yaml"
    bad_scn.write_text("base: thesis_orbit\nscene: {file: nowhere.yaml}\n")
    run = ["run", "thesis_orbit", "--duration", "1", "--no-render", "--quiet"]
    sweep = ["sweep", "thesis_orbit", "--seeds", "1", "--duration", "1", "--quiet"]
    return [
        # (argv, text the message must hold)
        (run + ["--out", str(afile / "x")], "is a file, so no folder can be made under it"),
        (run + ["--out", str(afile)], "exists and is not a folder"),
        (run + ["--out", "/proc/uavloc-test-out"], "is not writable"),
        (run + ["--set", "wind.steady.speed_mps=[", "--out", str(tmp / "r")], "--set 'wind.steady.speed_mps=['"),
        (run + ["--set", "wind.steady.speed_mps=.nan", "--out", str(tmp / "r")], "wind.steady.speed_mps': is NaN"),
        (run + ["--set", "camera.rate_hz=3", "--out", str(tmp / "r")], "camera.rate_hz (3.0 Hz) must divide"),
        (run + ["--set", "telemetry.rate_hz=7", "--out", str(tmp / "r")], "telemetry.rate_hz (7.0 Hz) must divide"),
        (run + ["--set", "aircraft.fdm_rate_hz=2000", "--out", str(tmp / "r")], "aircraft.fdm_rate_hz"),
        (run + ["--set", "initial.airspeed_mps=35", "--out", str(tmp / "r")], "initial.airspeed_mps"),
        (run + ["--set", "mission.airspeed_mps=6", "--out", str(tmp / "r")], "mission.airspeed_mps"),
        (run + ["--set", "gimbal.az_limits_deg=[90,-90]", "--out", str(tmp / "r")], "gimbal.az_limits_deg: the low"),
        (
            run + ["--set", "detector.min_area_px=500", "--set", "detector.max_area_px=100", "--out", str(tmp / "r")],
            "detector.min_area_px (500) must not exceed max_area_px (100)",
        ),
        (
            run
            + [
                "--set",
                "estimators=[{name: m, kind: moving_average, params: {window: 0}}]",
                "--set",
                "mission.center_estimator=m",
                "--out",
                str(tmp / "r"),
            ],
            "params.window': window must be a whole number",
        ),
        (
            run
            + [
                "--set",
                "estimators=[{name: m, kind: moving_average, params: {window: 2.5}}]",
                "--set",
                "mission.center_estimator=m",
                "--out",
                str(tmp / "r"),
            ],
            "or 'orbit', got 2.5",
        ),
        ([*run[:1], str(bad_scn), *run[2:], "--out", str(tmp / "r")], "key 'scene.file': 'nowhere.yaml' not found"),
        (run + ["--seed", "-1", "--out", str(tmp / "r")], "--seed must be >= 0"),
        (
            run + ["--set", "mission.orbit.radius_m=8", "--out", str(tmp / "r")],
            "8 m is tighter than the autopilot can fly at mission.airspeed_mps 13 m/s",
        ),
        (["run", "thesis_orbt", *run[2:], "--out", str(tmp / "r")], "not found; did you mean 'thesis_orbit'?"),
        (["run", str(tmp), *run[2:], "--out", str(tmp / "r")], "is a folder, not a scenario file"),
        (sweep + ["--grid", "wind.steady.speed_mps=[1,2]", "--out", str(tmp / "s")], "without brackets"),
        (
            ["sweep", "scenarios/sweeps/nosuch.yaml", "--out", str(tmp / "s")],
            "no such sweep file or scenario (shipped sweep files, by name or as",
        ),
        (sweep + ["--grid", "wind.steady.speed_mps=1", "--out", str(afile / "s")], "is a file"),
        (
            sweep + ["--grid", "wind.steady.speed_mps=1", "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp / "s")],
            "no Dask scheduler answers at 127.0.0.1:1",
        ),
        (sweep + ["--grid", "wind.steady.speed_mps=1", "--scheduler", "http://x", "--out", str(tmp / "s")], "expected tcp://HOST:PORT"),
        (["study", "--seeds", "2", "--duration", "1", "--out", str(afile)], "exists and is not a folder"),
        (["study", "--seeds", "2", "--duration", "1", "--scheduler", "tcp://127.0.0.1:1"], "no Dask scheduler"),
        (["study", "--seeds", "2", "--workers", "0"], "--workers must be >= 1"),
        (["report", str(tmp), "--out", str(afile / "r.html")], "afile: exists and is not a folder"),
        (["figures", "--out", str(afile / "img")], "is a file"),
        (["compare", "--out", str(afile / "c")], "is a file"),
        (["sensitivity", "--samples", "1e9"], "--samples must be in 2..10000000"),
        (["sensitivity", "--samples", "1"], "--samples must be in 2.."),
        (["sensitivity", "--set", "roll=5"], "unknown name 'roll' (did you mean 'roll_deg'?)"),
        (["snapshot", "flat_field", "--out", str(tmp / "p"), "--width", "0"], "--width must be in 1..4096"),
        (["snapshot", "flat_field", "--out", str(tmp / "p"), "--height", "100000"], "--height must be in 1..4096"),
        (["snapshot", "flat_field", "--out", str(tmp / "p"), "--top-size", "0"], "--top-size must be in 16..4096"),
        (["snapshot", "flat_field", "--out", str(tmp / "p"), "--north", "nan"], "--north must be a finite number"),
        (["snapshot", "flat_field", "--out", str(tmp / "p"), "--yaw-deg", "inf"], "--yaw-deg must be a finite"),
        (["snapshot", "flat_field", "--out", str(tmp / "p"), "--top-extent", "0"], "--top-extent must be in"),
        (["snapshot", "flat_field", "--out", str(afile / "p")], "is a file"),
        (["snapshot", "flat_feild", "--out", str(tmp / "p")], "not found (did you mean 'flat_field'?)"),
        (["snapshot", "thesis_orbit", "--out", str(tmp / "p")], "'thesis_orbit' is a scenario; its scene is"),
    ]


def test_every_mistake_exits_2_with_a_message(tmp_path, afile, capsys):
    failures = []
    for argv, text in _cases(tmp_path, afile):
        t0 = time.monotonic()
        rc = main(argv)
        err = capsys.readouterr().err
        if rc != 2 or text not in err:
            failures.append(f"{argv}: rc {rc}, stderr {err.strip()[-300:]!r}, wanted {text!r}")
        elif time.monotonic() - t0 > 30:
            failures.append(f"{argv}: took {time.monotonic() - t0:.0f} s")
    assert not failures, "\n".join(failures)
    assert not (tmp_path / "r").exists() and not (tmp_path / "s").exists() and not (tmp_path / "p").exists()


def test_unroutable_scheduler_fails_fast(tmp_path):
    t0 = time.monotonic()
    rc = main(
        [
            "sweep",
            "thesis_orbit",
            "--grid",
            "wind.steady.speed_mps=1",
            "--seeds",
            "1",
            "--quiet",
            "--scheduler",
            "tcp://10.255.255.1:8786",
            "--out",
            str(tmp_path / "s"),
        ]
    )
    assert rc == 2 and time.monotonic() - t0 < 10


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_out_folder(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main(["run", "thesis_orbit", "--no-render", "--duration", "1", "--out", str(ro / "x")]) == 2
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize(
    "sets, key",
    [
        (["scene.target.motion.kind=constant_velocity", "scene.target.motion.speed_mps=5"], "scene.target.motion"),
        (["initial.north_m=5000"], "initial.north_m"),
        (["scene.target.north_m=900"], "scene.target"),
    ],
)
def test_a_path_or_position_off_the_scene_is_an_input_error_that_writes_nothing(tmp_path, capsys, sets, key):
    from sim.cli import main

    out = tmp_path / "x"
    args = ["run", "thesis_orbit", "--no-render", "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 2
    assert not out.exists()  # nothing written: the corrected run needs no --force
    err = capsys.readouterr().err
    assert "thesis_orbit.yaml" in err and f"{key}" in err
