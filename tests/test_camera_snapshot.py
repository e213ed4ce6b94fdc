"""`uavloc snapshot`: PNGs of the camera view and the top view that a person can look at."""

from __future__ import annotations

import cv2
import numpy as np

from sim.cli import main


def test_snapshot_writes_camera_and_top_view(tmp_path, capsys):
    out = tmp_path / "snap"
    assert main(["snapshot", "flat_field", "--out", str(out), "--width", "320", "--height", "240"]) == 0
    cam = cv2.imread(str(out / "camera.png"))[..., ::-1]
    top = cv2.imread(str(out / "top.png"))[..., ::-1]
    assert cam.shape == (240, 320, 3)
    assert top.shape[0] >= 400 and top.shape[1] >= 400
    # Non-trivial: textured ground, not one flat colour, and mostly green.
    assert cam.std(axis=(0, 1)).min() > 4.0
    g = cam.astype(int)
    assert np.mean((g[..., 1] > g[..., 0]) & (g[..., 1] > g[..., 2])) > 0.6
    # The gimbal points at the cloth by default: red pixels around the image centre.
    red = (g[..., 0] > 150) & (g[..., 1] < 80) & (g[..., 2] < 80)
    ys, xs = np.nonzero(red)
    assert red.sum() >= 10
    assert abs(xs.mean() - 160) < 2 and abs(ys.mean() - 120) < 2
    assert top.std(axis=(0, 1)).min() > 10.0  # map, axes, annotations
    printed = capsys.readouterr().out
    assert "camera.png" in printed and "top.png" in printed


def test_snapshot_palette_files_are_small(tmp_path):
    out = tmp_path / "snap"
    assert main(["snapshot", "hilly", "--out", str(out), "--palette"]) == 0
    for name in ("camera.png", "top.png"):
        assert (out / name).stat().st_size < 300_000
    cam = cv2.imread(str(out / "camera.png"))[..., ::-1].astype(int)
    assert ((cam[..., 0] > 150) & (cam[..., 1] < 80)).sum() >= 20  # the palette kept the cloth red


def test_snapshot_rejects_uav_below_ground(tmp_path, capsys):
    assert main(["snapshot", "hilly", "--out", str(tmp_path), "--altitude", "1.0"]) == 2
    assert "below the ground" in capsys.readouterr().err


def test_snapshot_of_a_landscape_scene_with_its_map(tmp_path, monkeypatch, capsys):
    import yaml

    from sim.config.paths import SCENE_DIR

    doc = yaml.safe_load((SCENE_DIR / "farmland.yaml").read_text())
    doc["terrain"].update(size_m=[300.0, 300.0], grid_n=61)  # farmland, cut small (its map in a second)
    scene = tmp_path / "farm.yaml"
    scene.write_text(yaml.safe_dump(doc))
    monkeypatch.setenv("UAVLOC_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "snap"
    args = [
        "snapshot",
        str(scene),
        "--out",
        str(out),
        "--width",
        "320",
        "--height",
        "240",
        "--map",
        "--top-extent",
        "120",
        "--top-size",
        "300",
    ]
    assert main(args) == 0
    assert "map.png" in capsys.readouterr().out
    cam = cv2.imread(str(out / "camera.png"))[..., ::-1].astype(int)
    red = (cam[..., 0] > 150) & (cam[..., 1] < 80) & (cam[..., 2] < 80)
    ys, xs = np.nonzero(red)
    assert red.sum() >= 10 and abs(xs.mean() - 160) < 2 and abs(ys.mean() - 120) < 2  # the cloth, and nothing else red
    top = cv2.imread(str(out / "top.png")).astype(int)
    mp = cv2.imread(str(out / "map.png")).astype(int)
    assert mp.shape == top.shape and np.abs(mp - top).mean() > 3.0  # another day
    assert len(list((tmp_path / "cache" / "maps").glob("*.png"))) == 1
