"""The flat GL engine against pyrender: the same pixels and depths, bit for bit.

``CameraRenderer`` draws flat, single-sample frames with its own PyOpenGL engine
(``sim.sensors.camera._FlatGL``) instead of pyrender; that engine claims to
reproduce pyrender's flat pipeline exactly, so that results do not change. The
second implementation here is pyrender itself (``engine="pyrender"``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from localization.geometry import CameraIntrinsics, look_at_gimbal
from sim.scene import load_scene
from sim.sensors.camera import CameraRenderer

pytestmark = pytest.mark.render

ROOT = Path(__file__).resolve().parents[1]


def _views(scene, rng, n: int, aim_sigma_m: float = 10.0, gimbal_sigma_rad: float = 0.2):
    """UAV poses around and above the cloth, gimbal roughly on it (some far off, some looking at the
    horizon): aimed at the cloth + N(0, aim_sigma_m), then off by N(0, gimbal_sigma_rad)."""
    tgt = scene.target.center_ned_m
    out = []
    for _ in range(n):
        a = rng.uniform(0, 2 * np.pi)
        r = rng.uniform(20, 150)
        pos = np.array([tgt[0] - r * np.cos(a), tgt[1] - r * np.sin(a), tgt[2] - rng.uniform(30, 120)])
        att = np.array([rng.normal(0, 0.3), rng.normal(0, 0.1), rng.uniform(-np.pi, np.pi)])
        gim = look_at_gimbal(tgt + rng.normal(0, aim_sigma_m, 3), pos, att)[0] + rng.normal(0, gimbal_sigma_rad, 2)
        out.append((pos, att, gim))
    return out


@pytest.mark.parametrize("scene_name", ["flat_field", "hilly"])
def test_gl_engine_reproduces_pyrender(scene_name):
    scene = load_scene(scene_name)
    k = CameraIntrinsics(320, 240, 250.0, 250.0, 160.0, 120.0)  # small: the test compares many views
    rng = np.random.default_rng(7)
    with CameraRenderer(scene, k, engine="pyrender") as ref, CameraRenderer(scene, k) as gl:
        assert (ref.engine, gl.engine) == ("pyrender", "gl")
        n_target_px = 0
        views = _views(scene, rng, 16)
        tgt = scene.target.center_ned_m
        for alt_m, el in ((3.0, -0.05), (15.0, -0.3), (400.0, -1.5)):  # near the ground, the horizon; high
            pos = np.array([tgt[0] - 60.0, tgt[1], tgt[2] - alt_m])
            views.append((pos, np.zeros(3), np.array([0.0, el])))
        for i, view in enumerate(views):
            if i % 5 == 4:  # a moving cloth: the node pose changes the draw order and the vertices
                off = rng.normal(0, 4, 3)
                ref.set_target_offset(off)
                gl.set_target_offset(off)
            img_r, depth_r = ref.render_depth(*view)
            img_g, depth_g = gl.render_depth(*view)
            assert img_g.dtype == np.uint8 and img_g.shape == (240, 320, 3) and img_g.flags.c_contiguous
            np.testing.assert_array_equal(img_g, img_r)
            np.testing.assert_array_equal(depth_g, depth_r)
            assert np.array_equal(gl.render(*view), img_r)  # colour only: the same frame
            n_target_px += int(((img_r[..., 0] > 150) & (img_r[..., 1] < 60)).sum())
        assert n_target_px > 100  # the views do show the cloth
        top_r, geo_r = ref.render_top_view(200)
        top_g, geo_g = gl.render_top_view(200)
        np.testing.assert_array_equal(top_g, top_r)
        assert geo_g == geo_r
        view = _views(scene, rng, 1)[0]  # back to the perspective framebuffer after the top view
        np.testing.assert_array_equal(gl.render(*view), ref.render(*view))


@pytest.mark.parametrize("scene_name", ["flat_field", "hilly"])
def test_culling_keeps_every_triangle_that_can_reach_the_view(scene_name):
    """Against a per-triangle test: a triangle may be dropped only if its three vertices lie outside
    one plane of the (unwidened) view volume; and most of the terrain is dropped on the thesis orbit."""
    from sim.sensors.camera import CULL_CHUNK, _chunk_boxes, _visible_runs, projection_matrix, pyrender_camera_pose

    scene = load_scene(scene_name)
    mesh = scene.terrain_mesh()
    pos, faces = mesh.positions_ned_m, mesh.faces.astype(np.int64)
    boxes = _chunk_boxes(pos, faces, CULL_CHUNK)
    k = CameraIntrinsics()
    P = projection_matrix(k, 0.5, 8000.0, 640, 480)
    rng = np.random.default_rng(3)
    hom = np.concatenate([pos.astype(np.float64), np.ones((len(pos), 1))], 1)
    kept_share = []
    for view in _views(scene, rng, 12):
        C = P @ np.linalg.inv(pyrender_camera_pose(*view))
        first, count = _visible_runs(boxes, C, CULL_CHUNK, len(faces))
        kept = np.zeros(len(faces), bool)
        for f, n in zip(first, count):
            kept[f : f + n] = True
        clip = hom @ C.T
        v = clip[faces]  # (F, 3, 4)
        w = v[..., 3]
        outside = np.zeros(len(faces), bool)
        for axis in range(3):
            outside |= np.all(v[..., axis] > w, axis=1) | np.all(v[..., axis] < -w, axis=1)
        assert not np.any(~outside & ~kept)  # nothing that may be seen is dropped
        kept_share.append(kept.mean())
    assert np.median(kept_share) < 0.5  # and it does drop something


def test_engine_choice_and_errors():
    scene = load_scene("flat_field")
    with pytest.raises(ValueError, match="engine"):
        CameraRenderer(scene, engine="vulkan")
    with pytest.raises(ValueError, match="flat shading"):
        CameraRenderer(scene, shading="lit", engine="gl")


def test_rendered_run_does_not_import_pyrender(imported_by_short_run):
    """The default engine renders without pyrender (and so without trimesh / scipy)."""
    frames, detections, mods = imported_by_short_run(True, ("pyrender", "trimesh", "scipy"))
    assert frames == 6 and detections >= 1
    assert mods == []


def test_submit_then_result_gives_the_render_images_in_order():
    """Deferred read-back: the same images as render(), with image noise drawn frame by frame in
    submission order, whichever order the results are taken in; untaken older frames are forgotten."""
    from sim.sensors.camera import ImageEffects

    scene = load_scene("flat_field")
    k = CameraIntrinsics(160, 120, 125.0, 125.0, 80.0, 60.0)
    fx = ImageEffects(noise_sigma=6.0, gain=1.2, seed=11)
    views = _views(scene, np.random.default_rng(5), 6)
    with CameraRenderer(scene, k, effects=fx) as ref:
        expected = [ref.render(*v) for v in views]
    with CameraRenderer(scene, k, effects=fx) as cam:
        t0 = cam.submit(*views[0])
        np.testing.assert_array_equal(cam.result(t0), expected[0])
        t1, t2 = cam.submit(*views[1]), cam.submit(*views[2])  # the second submit finishes the first
        np.testing.assert_array_equal(cam.result(t2), expected[2])
        with pytest.raises(KeyError, match="ticket"):
            cam.result(t1)  # taking t2 forgot t1 (a frame the link dropped)
        t3 = cam.submit(*views[3])
        np.testing.assert_array_equal(cam.render(*views[4]), expected[4])  # render() finishes t3 first
        np.testing.assert_array_equal(cam.result(t3), expected[3])
        with pytest.raises(KeyError):
            cam.result(t3)


def test_deferred_capture_resolves_to_the_immediate_frame():
    from localization.geometry import MountGeometry
    from sim.sensors.rendered_camera import RenderedCamera, _PendingImage

    class State:
        def __init__(self, pos, att):
            self.pos_ned_m, self.euler_rad = pos, att

    scene = load_scene("flat_field")
    k = CameraIntrinsics(160, 120, 125.0, 125.0, 80.0, 60.0)
    views = _views(scene, np.random.default_rng(9), 3)
    with CameraRenderer(scene, k) as r:
        cam = RenderedCamera(r, MountGeometry(), owns_renderer=False)
        now = [cam.capture(0.2 * i, State(p, a), g) for i, (p, a, g) in enumerate(views)]
        cam.deferred_readback = True
        later = [cam.capture(0.2 * i, State(p, a), g) for i, (p, a, g) in enumerate(views)]
        assert all(isinstance(f.image, _PendingImage) for f in later)
        for a, b in zip(now, later):
            b = cam.resolve(b)
            np.testing.assert_array_equal(b.image, a.image)
            assert b.capture_t_s == a.capture_t_s and np.array_equal(b.camera_ned_m, a.camera_ned_m)
        assert cam.resolve(now[0]) is now[0]  # a frame with its image passes unchanged


@pytest.mark.slow  # two rendered flights, one through pyrender (the pixel identity itself is tested above)
def test_closed_loop_with_camera_engine_pyrender_equals_the_default_engine():
    """`camera.engine: pyrender` flies the same run, sample for sample, as the default flat GL engine
    (the loop closes through the images, so any pixel difference would show)."""
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario

    runs = {}
    for engine in ("auto", "pyrender"):
        scn = load_scenario("thesis_orbit", ["duration_s=12", "seed=3", f"camera.engine={engine}"])
        runs[engine] = [repr(sorted(row.items())) for row in run_scenario(scn, render=True).samples]  # NaN-safe
    assert len(runs["auto"]) > 20
    assert runs["auto"] == runs["pyrender"]


def test_camera_engine_typo_is_an_input_error_naming_the_key():
    from sim.config.errors import UavlocInputError
    from sim.config.scenario import load_scenario

    with pytest.raises(UavlocInputError, match=r"camera\.engine"):
        load_scenario("thesis_orbit", ["camera.engine=opengl"])
