"""Rerun recording: write a short synthetic run, read it back, verify it with the rerun CLI."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from localization.geometry import (
    CameraIntrinsics,
    R_body_from_vehicle,
    R_cam_from_ned,
    look_at_gimbal,
    project,
)
from sim import cli
from sim.cli import view as cli_view
from sim.output.recording import Recorder, read_recording, read_series

RERUN = Path(sys.executable).parent / "rerun"
N_TICKS = 40
DT_S = 0.2
FILTERS = ("true_average", "moving_average", "rls", "kalman")
TARGET_NED = np.array([30.0, -20.0, 0.0])
INTR = CameraIntrinsics()


def _fake_run(path: Path, *, image_every_n: int = 3, jpeg_quality: int | None = 80, seed: int = 0, batch_rows: int = 500) -> dict:
    """Log a fake run and return what was logged, counted independently of the recorder."""
    rng = np.random.default_rng(seed)
    logged = {
        "frames": 0,
        "detections": 0,
        "images": 0,
        "raw": 0,
        "filters": {f: 0 for f in FILTERS},
        "errors": {f: [] for f in ("raw",) + FILTERS},
        "orbits": 0,
        "events": 0,
        "t": [],
    }
    last_orbit = None
    with Recorder(
        path, image_every_n=image_every_n, jpeg_quality=jpeg_quality, recording_id="test", path_dt_s=0.5, batch_rows=batch_rows
    ) as rec:
        rec.log_static_scene(TARGET_NED, TARGET_NED + np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]))
        rec.log_event(0.0, "SEARCH")
        logged["events"] += 1
        images_passed = 0
        for k in range(N_TICKS):
            t = k * DT_S
            logged["t"].append(t)
            a = 0.26 * t
            pos = np.array([50.0 * np.cos(a), 50.0 * np.sin(a), -60.0])
            att = np.array([0.35, 0.05, a + np.pi / 2])
            R_nb = R_body_from_vehicle(*att)[0].T
            rec.log_uav(t, pos, R_nb, 13.0 + 0.1 * k, 60.0 - 0.01 * k, (2.0, -1.0, 0.0))
            gim = np.array([1.4, 0.6])
            rec.log_gimbal(t, gim, gim + 0.01)
            if k % 2 == 0:  # camera at half the tick rate
                img = rng.integers(0, 256, (INTR.height_px, INTR.width_px, 3), dtype=np.uint8) if k % 4 == 0 else None
                stored = img is None  # frames without an image always log their detection
                if img is not None:
                    if images_passed % image_every_n == 0:
                        logged["images"] += 1
                        stored = True
                    images_passed += 1
                logged["detections"] += stored
                det = None if k % 6 == 0 else (320.0 + k, 240.0 - k)
                R_nc = R_cam_from_ned(att, gim)[0].T
                rec.log_camera(t, pos, R_nc, INTR, img, det)
                logged["frames"] += 1
            if k >= 5:
                raw = TARGET_NED + np.append(rng.normal(0, 5, 2), 0.0)
                rec_filters = {f: (raw[:2] if (f != "moving_average" or k >= 10) else None) for f in FILTERS}
                errors = {"raw": float(np.hypot(*(raw - TARGET_NED)[:2]))}
                for f in FILTERS:
                    errors[f] = np.nan if rec_filters[f] is None else 0.1 * k + FILTERS.index(f)
                rec.log_estimates(t, raw, 75.0 + k, rec_filters, errors)
                logged["raw"] += 1
                for f in FILTERS:
                    logged["filters"][f] += rec_filters[f] is not None
                for name, e in errors.items():
                    if np.isfinite(e):
                        logged["errors"][name].append((t, e))
            center = (0.0, 0.0) if k < 20 else (3.0, -2.0) if k < 30 else (4.0, -2.5)
            rec.log_orbit(t, center, 50.0, 60.0)
            if center != last_orbit:
                logged["orbits"] += 1
                last_orbit = center
            if k in (10, 30):
                rec.log_event(t, "ORBIT" if k == 10 else "RECENTER", level="WARN" if k == 30 else "INFO")
                logged["events"] += 1
    return logged


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "recording.rrd"
    return path, _fake_run(path)


def test_entities_and_row_counts_match_what_was_logged(recording):
    path, L = recording
    got = read_recording(path, static=False, by_archetype=True)
    n = N_TICKS
    n_segments = sum(1 for _ in range(0, n, 3)) - 1  # one segment per 0.5 s at 0.2 s ticks: ticks 0, 3, 6, ...
    expected = {
        "world/uav:Points3D": n,
        "world/uav/body:Transform3D": n,
        "world/uav/path:LineStrips3D": n_segments,
        "world/uav/camera:Transform3D": L["frames"],
        "world/uav/camera:EncodedImage": L["images"],
        "world/uav/camera/detection:Points2D": L["detections"],
        "world/raw/used:Points3D": L["raw"],
        "world/orbit:LineStrips3D": L["orbits"],
        "world/orbit/ground:LineStrips3D": L["orbits"],
        "events:TextLog": L["events"],
        "plots/airspeed_mps:Scalars": n,
        "plots/altitude_m:Scalars": n,
        "plots/lambda_m:Scalars": L["raw"],
    }
    for axis in ("north", "east", "down"):
        expected[f"plots/wind/{axis}:Scalars"] = n
    for s in ("az_cmd_deg", "az_deg", "el_cmd_deg", "el_deg"):
        expected[f"plots/gimbal/{s}:Scalars"] = n
    for f in FILTERS:
        expected[f"world/localization/estimators/{f}:Points3D"] = L["filters"][f]
    for name, rows in L["errors"].items():
        expected[f"plots/error_m/{name}:Scalars"] = len(rows)
    assert got == expected
    assert L["images"] == 4 and L["orbits"] == 3 and L["filters"]["moving_average"] < L["filters"]["kalman"]

    static = read_recording(path, static=True, by_archetype=True)
    for key in (
        "world:ViewCoordinates",
        "world/localization/truth:Points3D",
        "world/target/cloth:Mesh3D",
        "world/terrain:Mesh3D",
        "world/uav/camera:Pinhole",
    ):
        assert static[key] == 1
    # The entity list, plain entity paths.
    entities = set(read_recording(path))
    required = {"world/uav", "world/uav/camera", "world/localization/truth", "world/raw/used", "world/orbit", "events"}
    required |= {f"world/localization/estimators/{f}" for f in FILTERS}
    assert required <= entities


def test_time_series_values_round_trip(recording):
    path, L = recording
    for name in ("raw", "kalman", "moving_average"):
        df = read_series(path, f"plots/error_m/{name}")
        t, e = np.array(L["errors"][name]).T
        np.testing.assert_allclose(df["t_s"].to_numpy(), t, atol=1e-9)
        np.testing.assert_allclose(df["value"].to_numpy(), e)
    df = read_series(path, "plots/gimbal/el_deg")
    np.testing.assert_allclose(df["value"].to_numpy(), np.degrees(0.61))
    np.testing.assert_allclose(df["t_s"].to_numpy(), L["t"], atol=1e-9)


def test_batching_changes_chunks_not_content(recording, tmp_path):
    path, _ = recording
    small = tmp_path / "small_batches.rrd"
    _fake_run(small, batch_rows=7)  # 40 ticks: several partial batches per entity
    assert read_recording(small, by_archetype=True) == read_recording(path, by_archetype=True)
    for entity in ("plots/error_m/kalman", "plots/airspeed_mps"):
        a, b = read_series(small, entity), read_series(path, entity)
        np.testing.assert_array_equal(a.to_numpy(), b.to_numpy())


def test_rerun_rrd_verify_passes(recording):
    path, _ = recording
    proc = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_file_has_a_default_blueprint(recording):
    path, _ = recording
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) == 1


def _column(path: Path, entity: str, column: str, static: bool) -> list:
    rows = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity and chunk.is_static == static:
            batch = chunk.to_record_batch()
            if column in batch.schema.names:
                rows += batch.column(column).to_pylist()
    return rows


def test_logged_pinhole_projects_the_target_where_the_thesis_model_does(tmp_path):
    """Transform3D + Pinhole (RDF) as stored must reproduce geometry.project (thesis eq. 3.1)."""
    path = tmp_path / "cam.rrd"
    pos = np.array([10.0, -40.0, -60.0])
    att = np.array([0.3, 0.08, 0.9])
    target = np.array([35.0, -18.0, 0.0])
    gim = look_at_gimbal(target, pos, att)[0] + [0.25, -0.2]  # target off-centre on both axes, in the image
    with Recorder(path) as rec:
        rec.log_camera(0.0, pos, R_cam_from_ned(att, gim)[0].T, INTR, None, None)
    # Mat3x3 is stored column-major (rerun's Mat3x3 datatype).
    R = np.array(_column(path, "/world/uav/camera", "Transform3D:mat3x3", False)[0][0]).reshape(3, 3).T
    t = np.array(_column(path, "/world/uav/camera", "Transform3D:translation", False)[0][0])
    K = np.array(_column(path, "/world/uav/camera", "Pinhole:image_from_camera", True)[0][0]).reshape(3, 3).T
    xyz = _column(path, "/world/uav/camera", "Pinhole:camera_xyz", True)[0][0]
    assert list(xyz) == list(rr.ViewCoordinates.RDF.as_arrow_array().to_pylist()[0])
    p_cam = R.T @ (target - t)  # world -> camera (RDF)
    uvw = K @ p_cam
    expected = project(target, pos, att, gim, INTR)
    assert expected.in_image[0]
    assert np.all(np.abs(expected.pixel_xy[0] - [INTR.ox_px, INTR.oy_px]) > 30.0)  # catches axis swaps and flips
    np.testing.assert_allclose(uvw[:2] / uvw[2], expected.pixel_xy[0], atol=1e-9)
    np.testing.assert_allclose(t, pos)


@pytest.mark.parametrize("jpeg_quality", [None, 90])
def test_images_round_trip_in_rgb_order(tmp_path, jpeg_quality):
    path = tmp_path / "img.rrd"
    img = np.zeros((48, 64, 3), np.uint8)
    img[:, :20] = (220, 30, 20)  # red
    img[:, 20:40] = (20, 200, 40)  # green
    img[:, 40:] = (30, 40, 210)  # blue
    with Recorder(path, jpeg_quality=jpeg_quality) as rec:
        rec.log_camera(0.0, np.zeros(3), np.eye(3), (50, 50, 32, 24, 64, 48), img, None)
    if jpeg_quality is None:
        counts = read_recording(path, by_archetype=True)
        assert counts["world/uav/camera:Image"] == 1 and "world/uav/camera:EncodedImage" not in counts
        buf = np.array(_column(path, "/world/uav/camera", "Image:buffer", False)[0][0], np.uint8)
        np.testing.assert_array_equal(buf.reshape(img.shape), img)
    else:
        blob = np.array(_column(path, "/world/uav/camera", "EncodedImage:blob", False)[0][0], np.uint8)
        decoded = cv2.cvtColor(cv2.imdecode(blob, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        assert np.abs(decoded.astype(int) - img).mean() < 4.0


def test_recorder_uses_its_own_stream_and_refuses_logging_after_close(tmp_path):
    before = rr.get_global_data_recording()
    rec = Recorder(tmp_path / "x.rrd")
    assert rr.get_global_data_recording() is before
    rec.log_event(0.0, "hello")
    rec.close()
    rec.close()  # idempotent
    assert rec.closed
    with pytest.raises(RuntimeError, match="closed"):
        rec.log_event(1.0, "late")
    assert read_recording(tmp_path / "x.rrd") == {"events": 1, "world": 1, "world/uav/body": 1}


def test_same_inputs_give_identical_recordings(tmp_path):
    a, b, c = tmp_path / "a.rrd", tmp_path / "b.rrd", tmp_path / "c.rrd"
    _fake_run(a, seed=1)
    _fake_run(b, seed=1)
    _fake_run(c, seed=2)
    same = subprocess.run([str(RERUN), "rrd", "compare", str(a), str(b)], capture_output=True, timeout=120)
    diff = subprocess.run([str(RERUN), "rrd", "compare", str(a), str(c)], capture_output=True, timeout=120)
    assert same.returncode == 0, same.stderr
    assert diff.returncode != 0


def test_bad_arguments_raise(tmp_path):
    with pytest.raises(ValueError, match="image_every_n"):
        Recorder(tmp_path / "a.rrd", image_every_n=0)
    with pytest.raises(ValueError, match="jpeg_quality"):
        Recorder(tmp_path / "b.rrd", jpeg_quality=0)
    with Recorder(tmp_path / "c.rrd") as rec:
        with pytest.raises(ValueError, match="uint8"):
            rec.log_camera(0.0, np.zeros(3), np.eye(3), INTR, np.zeros((4, 4, 3), np.float32), None)
    with pytest.raises(FileNotFoundError):
        read_recording(tmp_path / "missing.rrd")


# ---------------------------------------------------------------------- uavloc view


def test_view_missing_path_exits_2(tmp_path, capsys):
    missing = tmp_path / "nope"
    assert cli.main(["view", str(missing)]) == 2
    assert "nope" in capsys.readouterr().err


def test_view_directory_without_recording_exits_2(tmp_path, capsys):
    assert cli.main(["view", str(tmp_path)]) == 2
    assert "recording.rrd" in capsys.readouterr().err


def test_view_dry_run_prints_the_viewer_command(recording, capsys):
    path, _ = recording
    assert cli.main(["view", "--dry-run", str(path.parent)]) == 0
    out = capsys.readouterr().out.strip()
    assert out == f"{RERUN} {path}"


def test_view_spawns_rerun_on_the_file(recording):
    path, _ = recording
    calls = []
    rc = cli_view.run(argparse.Namespace(path=str(path), dry_run=False), spawn=lambda cmd: calls.append(cmd) or 0)
    assert rc == 0
    assert calls == [[str(RERUN), str(path)]]
    assert RERUN.is_file()


# ---------------------------------------------------------------------- scene, map, ellipses, rejected samples

HOME = (40.2466, -111.6480, 1387.0)


def _scene_run(path: Path) -> dict:
    """A short run with the flat_field scene's meshes, a home, covariances and rejected samples."""
    from sim.scene import load_scene

    scene = load_scene("flat_field")
    truth = np.asarray(scene.target.center_ned_m, float)
    objects = scene.object_meshes()
    L = {"used": 0, "rejected": 0, "ellipses": 0, "uav": 0, "objects": [m.name for m in objects]}
    with Recorder(path, recording_id="scene", home_lat_lon_alt=HOME) as rec:
        rec.log_static_scene(
            truth,
            scene.target.corners_ned_m,
            terrain_mesh=scene.terrain_mesh(with_skirt=False),
            object_meshes=objects,
            target_mesh=scene.target_mesh(),
        )
        rec.log_orbit(0.0, truth[:2], 50.0, 60.0)
        for k in range(20):
            t = 0.2 * k
            a = 0.26 * t
            pos = truth + np.array([50 * np.cos(a), 50 * np.sin(a), -60.0])
            rec.log_uav(t, pos, np.eye(3), 13.0, 60.0, (0.0, 0.0, 0.0))
            L["uav"] += 1
            used = k % 4 != 0
            cov = {"kalman": np.diag([4.0, 1.0]), "rls": None, "bias_ls": np.diag([9.0, 4.0, 1.0])}
            est = {"kalman": truth[:2] + 0.5, "rls": truth[:2], "bias_ls": truth + 0.2}
            rec.log_estimates(t, truth + np.array([3.0, -2.0, 0.0]), 80.0, est, {"raw": 3.6}, used=used, covariances=cov)
            L["used" if used else "rejected"] += 1
            L["ellipses"] += 1
            # no image (--no-render): pose, pinhole and detection are still logged
            rec.log_camera(t, pos, np.eye(3), INTR, None, (320.0, 240.0) if k % 2 else None)
    return L


def test_scene_meshes_map_ellipses_and_rejected_samples(tmp_path):
    path = tmp_path / "scene.rrd"
    L = _scene_run(path)
    static = read_recording(path, static=True, by_archetype=True)
    assert static["world/terrain:Mesh3D"] == 1
    assert static["world/target/cloth:Mesh3D"] == 1
    for name in L["objects"]:
        assert static[f"world/scene/{name}:Mesh3D"] == 1
    assert any(n.startswith("tree") for n in L["objects"]) and any(n.startswith("building") for n in L["objects"])
    assert static["map/localization/truth:GeoPoints"] == 1
    timed = read_recording(path, static=False, by_archetype=True)
    assert timed["world/raw/used:Points3D"] == L["used"]
    assert timed["world/raw/rejected:Points3D"] == L["rejected"] > 0
    assert timed["world/localization/estimators/kalman/ellipse95:LineStrips3D"] == L["ellipses"]
    assert timed["world/localization/estimators/bias_ls/ellipse95:LineStrips3D"] == L["ellipses"]
    assert "world/localization/estimators/rls/ellipse95:LineStrips3D" not in timed
    assert timed["map/uav:GeoPoints"] == L["uav"]
    assert 0 < timed["map/uav/track:GeoPoints"] < L["uav"]
    assert timed["map/localization/estimators/kalman:GeoPoints"] == L["used"] + L["rejected"]
    assert timed["map/raw:GeoPoints"] == L["used"]
    assert timed["world/uav/camera:Transform3D"] == L["uav"]  # the frustum moves without images
    assert timed["world/uav/camera/detection:Points2D"] == L["uav"]
    assert static["world/uav/camera:Pinhole"] == 1
    # terrain vertex colours round-trip; labels are hover-only
    colors = _column(path, "/world/terrain", "Mesh3D:vertex_colors", static=True)
    assert colors and len(colors[0]) > 1000
    show = _column(path, "/world/localization/estimators/kalman", "Points3D:show_labels", static=True)
    assert show == [[False]] or show == [False]
    proc = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_map_points_are_at_the_geodetic_position(tmp_path):
    import pymap3d

    path = tmp_path / "geo.rrd"
    with Recorder(path, recording_id="geo", home_lat_lon_alt=HOME) as rec:
        rec.log_static_scene(np.array([300.0, -400.0, 0.0]))
    ll = _column(path, "/map/localization/truth", "GeoPoints:positions", static=True)
    lat, lon, _ = pymap3d.ned2geodetic(300.0, -400.0, 0.0, *HOME)
    np.testing.assert_allclose(np.asarray(ll[0]).reshape(-1), [lat, lon], atol=1e-8)


def test_no_home_no_map(recording):
    path, _ = recording
    assert not any(e.startswith("map") for e in read_recording(path))


def test_ellipse_is_the_95_percent_contour():
    from sim.output.recording import CHI2_2DOF_95, ellipse_points

    P = np.array([[9.0, 2.0], [2.0, 4.0]])
    ring = ellipse_points((10.0, -5.0), P)
    d = ring - [10.0, -5.0]
    np.testing.assert_allclose(np.einsum("ni,ij,nj->n", d, np.linalg.inv(P), d), CHI2_2DOF_95, rtol=1e-9)
    assert ellipse_points((0, 0), np.array([[1.0, 0], [0, -5.0]])) is None
    assert ellipse_points((0, 0), np.full((2, 2), np.nan)) is None
    np.testing.assert_allclose(ellipse_points((0, 0), np.diag([4.0, 1.0, 99.0])), ellipse_points((0, 0), np.diag([4.0, 1.0])))


def test_default_blueprint_frames_the_orbit():
    from sim.output.recording import default_blueprint, orbit_eye

    eye, look = orbit_eye((100.0, 50.0), 50.0, 60.0)
    assert np.hypot(*(look[:2] - [100.0, 50.0])) < 1e-9 and -60.0 < look[2] < 0.0
    dist = np.linalg.norm(eye - look)
    assert 2.0 * 50 < dist < 4.0 * 50 and eye[2] < look[2]  # above, a couple of orbit diameters away
    default_blueprint(120.0, (100.0, 50.0), 50.0, 60.0, map_view=True)  # builds


def test_ellipses_and_map_points_computed_when_sent_are_the_per_row_ones():
    """The recorder draws the 95 % rings (ellipse_rings) and the map points (lat_lons) of a batch at
    once when it is sent: the same as ellipse_points / lat_lon row by row; and it keeps exactly the
    covariances that are finite and positive semi-definite (_drawable, against numpy's eigenvalues)."""
    from sim.output.recording import _drawable, _GeoFrame, ellipse_points, ellipse_rings

    rng = np.random.default_rng(5)
    A = rng.normal(size=(300, 2, 2)) * rng.uniform(0.01, 30.0, (300, 1, 1))
    covs = A @ np.transpose(A, (0, 2, 1))
    covs[::7, 1, 1] = covs[::7, 0, 0] * 0.0  # some singular ones
    covs[::7, 0, 1] = covs[::7, 1, 0] = 0.0
    centres = rng.normal(0.0, 50.0, (300, 2))
    rings = ellipse_rings(centres, covs)
    for c, P, ring in zip(centres, covs, rings):
        np.testing.assert_allclose(ring, ellipse_points(c, P), rtol=0, atol=1e-9)
    odd = [np.diag([4.0, -1.0]), np.array([[1.0, np.nan], [np.nan, 1.0]]), np.diag([9.0, 4.0, 1.0]), np.eye(3)[:2], np.diag([1.0, -1e-12])]
    for P in [*covs[:20], *odd]:
        Q = np.asarray(P, float)
        ok = Q.shape[0] >= 2 and Q.shape[0] == Q.shape[1] and np.all(np.isfinite(Q[:2, :2]))
        w = np.linalg.eigvalsh(0.5 * (Q[:2, :2] + Q[:2, :2].T)) if ok else None
        drawable = ok and w[0] >= -1e-9 * max(1.0, abs(w[1]))  # numpy's eigenvalues: the independent check
        assert (_drawable(P) is not None) == drawable, P
    geo = _GeoFrame(40.2338, -111.6585, 1387.0)
    pts = rng.normal(0.0, 500.0, (50, 2))
    np.testing.assert_allclose(geo.lat_lons(pts), np.array([geo.lat_lon(p) for p in pts]), rtol=0, atol=1e-12)
