"""The library face (`import uavloc`, docs/python_api.md): the same run folder as `uavloc run`,
nothing written without a folder, nothing printed, input errors before any file, sweeps as tables."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd
import pytest

import uavloc
from sim.cli import main

REPO = Path(__file__).resolve().parents[1]


def _tree(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")} if folder.exists() else set()


def _repo_outputs() -> dict[str, set[str]]:
    """What a stray write would change in the checkout: its top level, runs/ and sweeps/."""
    return {"top": {p.name for p in REPO.iterdir()}, "runs": _tree(REPO / "runs"), "sweeps": _tree(REPO / "sweeps")}


def test_the_package_face():
    assert set(uavloc.__all__) >= {"load_scenario", "run", "sweep", "Run", "UavlocInputError", "__version__"}
    assert re.fullmatch(r"\d+\.\d+\.\d+.*|unknown", uavloc.__version__)
    for name in ("load_scenario", "run", "sweep"):
        assert getattr(uavloc, name).__doc__


def test_run_writes_the_folder_uavloc_run_writes(tmp_path):
    lib, cli = tmp_path / "lib", tmp_path / "cli"
    r = uavloc.run(uavloc.load_scenario("thesis_orbit"), seed=7, duration_s=90, render=False, out=lib)
    assert main(["run", "thesis_orbit", "--seed", "7", "--duration", "90", "--no-render", "--quiet", "--out", str(cli)]) == 0
    assert r.status == "done" and r.ok and r.out == lib
    assert (lib / "samples.csv").read_bytes() == (cli / "samples.csv").read_bytes()
    assert (lib / "scenario.yaml").read_text() == (cli / "scenario.yaml").read_text()
    assert sorted(p.name for p in lib.iterdir()) == sorted(p.name for p in cli.iterdir())
    assert set(r.files) == {p.name for p in lib.iterdir()} >= {"metrics.json", "recording.rrd", "estimates.png"}
    m_lib, m_cli = (json.loads((d / "metrics.json").read_text()) for d in (lib, cli))
    assert r.metrics == m_lib
    for m in (m_lib, m_cli):  # wall-clock figures differ from run to run
        for k in ("wall_time_s", "real_time_factor", "stage_wall_s"):
            m.pop(k)
    assert m_lib == m_cli
    pd.testing.assert_frame_equal(r.samples, pd.read_csv(lib / "samples.csv"), check_dtype=False, atol=1e-6)


def test_without_a_folder_nothing_is_written(tmp_path, monkeypatch):
    before = _repo_outputs()
    monkeypatch.chdir(tmp_path)
    r = uavloc.run("thesis_orbit", seed=3, duration_s=10, render=False)
    assert r.out is None and r.files == () and r.status == "done"
    assert r.metrics["seed"] == 3 and r.metrics["sim_time_s"] == pytest.approx(10, abs=0.02)
    assert len(r.samples) == r.metrics["detections"] > 0
    table = uavloc.sweep({"scenario": "thesis_orbit", "grid": {"camera.pixel_noise_px": [0, 2]}, "seeds": 1, "duration_s": 5})
    assert len(table) == 2
    assert list(tmp_path.iterdir()) == []
    assert _repo_outputs() == before


def test_the_docs_walk_through_runs(tmp_path, monkeypatch):
    text = (REPO / "docs" / "python_api.md").read_text()
    code = "\n".join(re.findall(r"```python\n(.*?)```", text, flags=re.S))
    assert "DURATION_S = 120" in code and "uavloc.sweep(" in code and "pd.DataFrame" in code
    code = code.replace("DURATION_S = 120", "DURATION_S = 20")  # the same calls, shorter flights
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(code, "docs/python_api.md", "exec"), ns)
    assert list(ns["table"].index) == [0, 1, 2, 3, 4] and "kalman_final_m" in ns["table"]
    assert [r.status for r in ns["runs"]] == ["done"] * 5
    assert ns["run"].out == Path("runs/thesis_orbit-seed0") and "metrics.json" in ns["run"].files
    assert len(ns["results"]) == 6 and sorted(set(ns["results"]["wind.steady.speed_mps"])) == [0.0, 2.24, 5.0]


def test_the_library_never_prints(tmp_path, capfd):
    scn = uavloc.load_scenario("thesis_orbit", ["wind.steady.speed_mps=3"])
    uavloc.run(scn, seed=1, duration_s=10, render=False)
    uavloc.run(scn, seed=1, duration_s=10, render=False, out=tmp_path / "run")
    uavloc.sweep(
        {"scenario": "thesis_orbit", "grid": {"camera.pixel_noise_px": [0, 2]}, "seeds": 1, "duration_s": 3}, out=tmp_path / "sweep"
    )
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_input_errors_raise_before_any_file(tmp_path):
    out = tmp_path / "run"
    scn = uavloc.load_scenario("thesis_orbit")
    with pytest.raises(uavloc.UavlocInputError, match="seed must be"):
        uavloc.run(scn, seed=-1, out=out)
    with pytest.raises(uavloc.UavlocInputError, match="duration_s must be"):
        uavloc.run(scn, duration_s=0, out=out)
    with pytest.raises(uavloc.UavlocInputError, match="wind.steady.sped_mps"):
        uavloc.load_scenario("thesis_orbit", {"wind.steady.sped_mps": 4})
    with pytest.raises(uavloc.UavlocInputError, match="initial.north_m"):  # the start is off the scene
        uavloc.run(uavloc.load_scenario(scn, {"initial.north_m": 1e5}), render=False, out=out)
    with pytest.raises(FileNotFoundError):
        uavloc.run("no_such_scenario", out=out)
    assert not out.exists() and list(tmp_path.iterdir()) == []
    # an occupied folder is refused, naming the override, and left as it was
    uavloc.run(scn, duration_s=2, render=False, out=out, recording=False, plots=False)
    held = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(uavloc.UavlocInputError, match=r"holds another run's files.*force=True"):
        uavloc.run(scn, duration_s=3, render=False, out=out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == held
    r = uavloc.run(scn, duration_s=3, render=False, out=out, force=True, recording=False, plots=False)
    assert r.metrics["sim_time_s"] == pytest.approx(3, abs=0.02)


def test_a_run_that_fails_part_way_is_an_outcome_with_error_log(tmp_path, user_plugin):
    from plugin_sources import CRASHY

    user_plugin("crash_api", CRASHY.format(crash='raise RuntimeError("plug-in bug")'))
    scn = uavloc.load_scenario(
        "thesis_orbit", {"estimators": [{"name": "true_average", "kind": "true_average"}, {"name": "crashy", "kind": "crash_api:Crashy"}]}
    )
    r = uavloc.run(scn, duration_s=10, render=False, out=tmp_path / "out", plots=False)
    assert r.status == "failed" and not r.ok and isinstance(r.error, RuntimeError)
    assert "plug-in bug" in (tmp_path / "out" / "error.log").read_text() and r.error_log.endswith("error.log")
    assert r.metrics["termination"].startswith("error: RuntimeError") and "metrics.json" in r.files
    mem = uavloc.run(scn, duration_s=10, render=False)  # without a folder: the same outcome, nothing written
    assert mem.status == "failed" and isinstance(mem.error, RuntimeError) and mem.metrics is not None


def test_ctrl_c_keeps_the_partial_folder_and_stops_the_caller(tmp_path):
    def stop(t, total):
        if t >= 3:
            raise KeyboardInterrupt

    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt) as exc:
        uavloc.run("thesis_orbit", duration_s=60, render=False, out=out, progress=stop)
    assert exc.value.uavloc_result.sim_time_s == pytest.approx(3, abs=0.05)
    m = json.loads((out / "metrics.json").read_text())
    assert m["termination"] == "interrupted: SIGINT" and (out / "samples.csv").exists()


def test_sweep_of_a_tiny_grid_returns_its_rows(tmp_path):
    spec = {"scenario": "thesis_orbit", "grid": {"wind.steady.speed_mps": [0, 4]}, "seeds": [5], "duration_s": 5}
    table = uavloc.sweep(spec)
    assert isinstance(table, pd.DataFrame) and len(table) == 2
    assert list(table["wind.steady.speed_mps"]) == [0, 4] and list(table["seed"]) == [5, 5]
    assert list(table["index"]) == [0, 1] and not table["termination"].str.startswith("error").any()
    assert "kalman_final_error_m" in table
    # a sweep file into a folder: what `uavloc sweep FILE --out DIR` writes, and the same rows
    f = tmp_path / "tiny.yaml"
    f.write_text("scenario: thesis_orbit\ngrid: {wind.steady.speed_mps: [0, 4]}\nseeds: [5]\nduration_s: 5\n")
    written = uavloc.sweep(f, out=tmp_path / "sweep")
    assert {"sweep.json", "runs.jsonl", "results.csv", "summary.csv"} <= {p.name for p in (tmp_path / "sweep").iterdir()}
    cols = ["index", "seed", "wind.steady.speed_mps", "detections", "raw_rms_error_m", "kalman_final_error_m"]
    pd.testing.assert_frame_equal(written[cols], table[cols], check_dtype=False)
    with pytest.raises(uavloc.UavlocInputError, match="no such sweep file"):
        uavloc.sweep("no_such_sweep")
    with pytest.raises(uavloc.UavlocInputError, match="not a sweep file"):
        uavloc.sweep("thesis_orbit")
    with pytest.raises(uavloc.UavlocInputError, match="<sweep mapping>"):
        uavloc.sweep({"scenario": "thesis_orbit", "gird": {"seed": [1]}})
