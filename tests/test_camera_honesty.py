"""The analytic camera's detect / no-detect decision against the rendered camera + detector, on the
same poses (sim/experiments/camera_honesty.py; the full measurement is in docs/reliability.md).

The probe is the camera a --no-render run flies (sim.world.analytic_camera_of); each disagreeing
frame is put down to a cause, checked here on poses built to show each one. The standing check
(slow) flies every shipped scenario rendered on two seeds; the table in the docs is of other seeds
(77, 78), which no test here uses."""

from types import SimpleNamespace

import numpy as np
import pytest

from localization.detection import DetectorConfig
from localization.geometry import CameraIntrinsics, MountGeometry, look_at_gimbal, project
from sim.experiments.camera_honesty import disagreement_cause, main, measure, shipped_scenarios
from sim.scene import load_scene
from sim.scene.raycast import raycaster_for
from sim.sensors.analytic_camera import AnalyticCamera

PLAIN = {"terrain": {"texture": {"kind": "plain", "shading": False}}, "scatter": [], "landscape": None}
INTR = CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0)


@pytest.mark.render
def test_analytic_and_rendered_decisions_agree_on_the_same_frames(capsys):
    m = measure("hilly", seed=1, duration_s=12.0)
    assert m["frames"] == 60 and m["termination"] == "duration"
    assert m["both"] > 40  # the cloth is seen, not an empty agreement
    assert m["agreement"] >= 0.98, m
    assert sum(m["causes"].values()) == m["frames"] - m["agree"]  # every disagreeing frame has its cause
    assert main(["--scenarios", "ideal", "--duration", "4"]) == 0
    out = capsys.readouterr().out
    assert "total: 20/20 frames agree" in out and "| ideal | 1 | 20 | 100.0 % |" in out


@pytest.mark.render
def test_the_probe_follows_a_moving_target():
    """moving_target walks the cloth 2 m/s north: a probe left on the start position would lose it
    within seconds (issue #25: 43-45 % agreement); the run's own camera follows it."""
    m = measure("moving_target", seed=3, duration_s=20.0)
    assert m["frames"] == 100 and m["both"] > 80, m
    assert m["agreement"] >= 0.98, m


def test_the_probe_is_the_no_render_runs_camera():
    """analytic_camera_of is what build(render=False) flies: the same decisions and pixels, frame by frame."""
    from sim.config.scenario import load_scenario
    from sim.world import N_STREAMS, analytic_camera_of, build

    scn = load_scenario("moving_target_fast", ["duration_s=20", "seed=5"])
    c = build(scn, render=False)
    rng = np.random.default_rng(np.random.SeedSequence(scn.seed).spawn(N_STREAMS)[1])
    probe = analytic_camera_of(scn, c.scene, rng, motion=c.target_motion)
    assert probe.motion is c.camera.motion is not None
    seen = 0
    for t in np.arange(0.0, 200.0, 7.0):
        where = c.target_motion.position_ned_m(t)
        state = SimpleNamespace(pos_ned_m=where + np.array([-30.0, 20.0, -60.0]), euler_rad=np.radians([8.0, 2.0, 100.0]))
        gim = look_at_gimbal(where + np.array([1.0, -1.0, 0.0]), state.pos_ned_m, state.euler_rad, c.camera.mount)[0]
        a, b = c.camera.capture(t, state, gim), probe.capture(t, state, gim)
        assert (a.pixel_xy is None) == (b.pixel_xy is None)
        if a.pixel_xy is not None:
            np.testing.assert_array_equal(a.pixel_xy, b.pixel_xy)
            seen += 1
    assert seen > 20
    c.close()


@pytest.mark.render
def test_the_analytic_outline_covers_the_pixels_the_renderer_covers():
    """pixel_centre_mask of the projected corners is the rendered cloth's red pixels (flat ground: the
    draped cloth is the plane quad), on thin grazing views too, where cv2.fillPoly's is a pixel wider."""
    import cv2

    from localization.detection import red_mask
    from sim.sensors.analytic_camera import pixel_centre_mask
    from sim.sensors.camera import CameraRenderer

    scene = load_scene("flat_field", {**PLAIN, "objects": []})
    zoom = CameraIntrinsics(640, 480, 1500.0, 1500.0, 320.0, 240.0)
    rng = np.random.default_rng(4)
    differ, total, wider = 0, 0, 0
    with CameraRenderer(scene, zoom) as r:
        for k in range(12):
            el = np.radians(rng.uniform(6.0, 70.0))
            az = rng.uniform(0, 2 * np.pi)
            rho = rng.uniform(60.0, 140.0)
            state, gim = _pose(scene, [-rho * np.cos(el) * np.cos(az), -rho * np.cos(el) * np.sin(az), -rho * np.sin(el)])
            gim = gim + rng.normal(0, 0.01, 2)
            img = r.render(state.pos_ned_m, state.euler_rad, gim)
            red = red_mask(img, DetectorConfig()) > 0
            px = project(scene.target.corners_ned_m, state.pos_ned_m, state.euler_rad, gim, zoom).pixel_xy
            mine = pixel_centre_mask(px, (zoom.height_px, zoom.width_px)) > 0
            filled = np.zeros(mine.shape, np.uint8)
            cv2.fillPoly(filled, [np.round(px * 16).astype(np.int32)], 255, lineType=cv2.LINE_8, shift=4)
            assert red.sum() > 50
            differ, total, wider = differ + int((red != mine).sum()), total + int(red.sum()), wider + int(((filled > 0) & ~red).sum())
    assert differ <= 0.002 * total  # float32 vertices: a pixel centre on an edge may go either way
    assert wider > 0.04 * total  # the former rasterisation: a rim more (8 % here)


def _camera(scene, intr=INTR):
    t = scene.target
    return AnalyticCamera(
        t.center_ned_m, max(t.size_m), intr, MountGeometry(), 0.0, np.random.default_rng(0),
        corners_ned_m=t.corners_ned_m, detector_config=DetectorConfig(), raycaster=raycaster_for(scene),
    )  # one keyword line for the camera's options # fmt: skip


def _pose(scene, offset_ned_m):
    where = scene.target.center_ned_m
    state = SimpleNamespace(pos_ned_m=where + np.asarray(offset_ned_m, float), euler_rad=np.radians([3.0, 1.0, 40.0]))
    return state, look_at_gimbal(where, state.pos_ned_m, state.euler_rad)[0]


def _red_cloth_image(scene, state, gim, intr=INTR):
    """A black image with the cloth's projected outline filled pure red."""
    import cv2

    px = project(scene.target.corners_ned_m, state.pos_ned_m, state.euler_rad, gim, intr).pixel_xy
    img = np.zeros((intr.height_px, intr.width_px, 3), np.uint8)
    cv2.fillPoly(img, [np.round(px * 16).astype(np.int32)], (255, 0, 0), shift=4)
    return img


def test_disagreeing_frames_are_put_down_to_their_cause():
    cfg = DetectorConfig()
    scene = load_scene("flat_field", {**PLAIN, "objects": []})
    cam = _camera(scene)
    state, gim = _pose(scene, [-30.0, 20.0, -60.0])
    red = _red_cloth_image(scene, state, gim)
    assert disagreement_cause(cam, state, gim, red, cfg) == "other"  # clear, big, visible, red
    assert disagreement_cause(cam, state, gim, np.zeros_like(red), cfg) == "shading"  # dark: not red enough
    dull = red.copy()
    dull[red[..., 0] > 0] = (120, 40, 40)  # shaded red: under the detector's value / saturation limits
    assert disagreement_cause(cam, state, gim, dull, cfg) == "shading"
    # the principal point in the image corner: the cloth, seen on the optical axis, on the border
    edge = CameraIntrinsics(640, 480, 500.0, 500.0, 2.0, 240.0)
    assert disagreement_cause(_camera(scene, edge), state, gim, red, cfg) == "border"
    # 1.4 km away a 2 m cloth covers under 2 x min_area_px pixels (500 px focal: 0.35 px a metre)
    far, gim_far = _pose(scene, [-1000.0, 700.0, -800.0])
    px_m = INTR.fx_px / np.linalg.norm([1000.0, 700.0, 800.0])
    assert (2.0 * px_m) ** 2 < 2 * cfg.min_area_px
    assert disagreement_cause(cam, far, gim_far, red, cfg) == "min_area"
    # seen at 11.5 deg elevation the 2 m square cloth is 5 times longer than high (the detector's limit: 4)
    zoom = CameraIntrinsics(640, 480, 2000.0, 2000.0, 320.0, 240.0)
    low, gim_low = _pose(scene, [-100.0, 0.0, -20.4])
    assert disagreement_cause(_camera(scene, zoom), low, gim_low, _red_cloth_image(scene, low, gim_low, zoom), cfg) == "shape"
    # a building between the camera and the cloth hides it
    tgt = scene.target.center_ned_m
    walled = load_scene(
        "flat_field",
        {**PLAIN, "objects": [{"kind": "building", "north_m": tgt[0] - 15.0, "east_m": tgt[1] + 10.0, "size_m": [6.0, 6.0, 40.0]}]},
    )
    assert disagreement_cause(_camera(walled), state, gim, red, cfg) == "occluded"


@pytest.mark.slow
@pytest.mark.render
@pytest.mark.parametrize("scenario", shipped_scenarios())
def test_every_shipped_scenario_agrees_on_98_percent_of_frames(scenario):
    """The standing check (issue #25): every scenarios/*.yaml, rendered for 60 s on two seeds; a
    scenario added later is in the list by itself."""
    for seed in (1, 2):
        m = measure(scenario, seed=seed, duration_s=60.0)
        assert m["frames"] >= 290 and m["termination"] == "duration", m
        assert m["agreement"] >= 0.98, m


def test_the_row_run_fill_is_the_even_odd_fill():
    """pixel_centre_mask's fast path (_runs_mask: at most two crossings a row, floats) gives the general
    even-odd fill's pixels on convex quads of every size and tilt; outlines that a row crosses more
    often (non-convex) take the general fill."""
    import sim.sensors.analytic_camera as A

    def general(poly, shape):  # the even-odd fill alone: the fast path switched off
        orig, A._runs_mask = A._runs_mask, lambda *a: None
        try:
            return A.pixel_centre_mask(poly, shape)
        finally:
            A._runs_mask = orig

    rng = np.random.default_rng(4)
    quad = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    for _ in range(400):
        c, half, th = rng.uniform(4, 40, 2), rng.uniform(0.3, 18, 2), rng.uniform(0, np.pi)
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        poly = c + (quad * half) @ R.T * (1 + 0.3 * rng.uniform(-1, 1, (4, 1)))
        shape = (int(c[1] + 22), int(c[0] + 22))
        assert A._runs_mask(poly, *shape) is not None
        np.testing.assert_array_equal(A.pixel_centre_mask(poly, shape), general(poly, shape))
    for _ in range(300):  # vertices on pixel centres and horizontal edges (rows begin and end on them)
        poly = np.round(rng.uniform(2, 30, (4, 2)))
        poly[1, 1] = poly[0, 1]
        shape = (34, 34)
        if A._runs_mask(poly, *shape) is not None:
            np.testing.assert_array_equal(A.pixel_centre_mask(poly, shape), general(poly, shape))
    wide = np.array([[0.5, 0.2], [5000.3, 0.6], [5000.1, 1.4], [0.2, 1.1]])  # a row's run longer than _FF
    np.testing.assert_array_equal(A.pixel_centre_mask(wide, (3, 5002)), general(wide, (3, 5002)))
    assert A.pixel_centre_mask(wide, (3, 5002))[1].sum() == 255 * 5000
    u = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 14.0], [14.0, 14.0], [14.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]]) + 1.3
    assert A._runs_mask(u, 24, 24) is None  # a U: four crossings on its arms' rows
    np.testing.assert_array_equal(A.pixel_centre_mask(u, (24, 24)), general(u, (24, 24)))
    assert general(u, (24, 24))[6, 11] == 0 and general(u, (24, 24))[6, 4] == 255  # the notch, an arm
