"""Resuming after the scene file (or its heightmap) changed is refused, not mixed in (#23): every
resumable folder's manifest holds a fingerprint of each scene its runs fly."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from sim.config.errors import UavlocInputError
from sim.config.paths import SCENARIO_DIR, SCENE_DIR
from sim.harness.resume import scene_hashes
from sim.scene.scene import scene_fingerprint


def _own_scene(tmp_path: Path, name: str = "ridge_png") -> tuple[Path, Path]:
    """A copy of a shipped heightmap scene and a scenario flying it, both in ``tmp_path``."""
    scene = tmp_path / "my_scene.yaml"
    shutil.copy(SCENE_DIR / f"{name}.yaml", scene)
    (tmp_path / "data").mkdir()
    for f in (SCENE_DIR / "data").iterdir():
        shutil.copy(f, tmp_path / "data" / f.name)
    scn = tmp_path / "my_scenario.yaml"
    scn.write_text(
        f"base: {SCENARIO_DIR / 'thesis_orbit.yaml'}\nscene: {{file: {scene.name}}}\ninitial: {{north_m: -100.0, east_m: 0.0}}\n"
    )
    return scene, scn


def test_the_fingerprint_follows_the_scene_file_and_its_heightmap(tmp_path):
    scene, _ = _own_scene(tmp_path)
    a = scene_fingerprint(scene)
    assert a == scene_fingerprint(scene)  # the same bytes, the same print
    scene.write_text(scene.read_text() + "\n# a comment is a change of the file\n")
    b = scene_fingerprint(scene)
    assert b != a
    png = next((tmp_path / "data").glob("*.png"))
    png.write_bytes(png.read_bytes()[:-1] + bytes([png.read_bytes()[-1] ^ 1]))
    assert scene_fingerprint(scene) != b  # the heightmap's bytes count too
    assert set(scene_hashes(["flat_field", "flat_field", "hilly"])) == {"flat_field", "hilly"}


def test_a_sweep_resumed_after_its_scene_changed_is_refused(tmp_path):
    from sim.experiments.sweep import run_sweep

    scene, scn = _own_scene(tmp_path)
    out = tmp_path / "sw"
    args = (str(scn), [("wind.steady.speed_mps", ["0", "2"])], [1], out)
    run_sweep(*args, fixed=("duration_s=4",))
    man = json.loads((out / "sweep.json").read_text())
    assert list(man["scenes"].values()) == [scene_fingerprint(scene)]
    run_sweep(*args, fixed=("duration_s=4",))  # unchanged: resumes (nothing to fly)
    scene.write_text(scene.read_text().replace("description:", "description: changed,"))
    with pytest.raises(UavlocInputError, match="scene"):
        run_sweep(*args, fixed=("duration_s=4",))


def test_a_folder_written_before_scenes_were_hashed_still_resumes(tmp_path):
    from sim.experiments.sweep import run_sweep

    out = tmp_path / "sw"
    args = ("thesis_orbit", [("wind.steady.speed_mps", ["0"])], [1], out)
    run_sweep(*args, fixed=("duration_s=4",))
    path = out / "sweep.json"
    man = json.loads(path.read_text())
    del man["scenes"]
    path.write_text(json.dumps(man, indent=2, sort_keys=True) + "\n")
    run_sweep(*args, fixed=("duration_s=4",))  # no refusal


def test_a_budget_resumed_after_its_scene_changed_is_refused(tmp_path):
    from sim.experiments.budget import run_budget

    scene, scn = _own_scene(tmp_path)
    out = tmp_path / "b"
    kw = dict(seeds=1, duration_s=4.0, sources=["gps"], out_dir=out)
    run_budget(str(scn), **kw)
    scene.write_text(scene.read_text().replace("description:", "description: changed,"))
    with pytest.raises(UavlocInputError, match="scene"):
        run_budget(str(scn), **kw)
