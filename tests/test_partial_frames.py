"""Partial frames: a rendered frame the recording does not store is drawn only where the detector
can find its colours, and the detector must find exactly what it finds in the whole frame.

The claims, each against an independent expectation:

1. ``colours_can_pass`` against the detector's threshold applied to all 2^24 colours at once: it is
   never False for a box holding a colour the threshold accepts, and (for boxes it tries colour by
   colour) never True for one that holds none.
2. A partial frame is the whole frame, pixel for pixel, inside its rectangle and black outside, and
   ``detect_target`` gives the same detection on both; on the flat field, on the hilly scene, with a
   bright red distractor that must be drawn too, and with a moving cloth.
3. The closed loop with partial frames gives the samples of the loop with whole frames, and the
   recording stores the same (whole) images, also when the recorder's prediction is wrong.
4. Where the bound does not hold (black, the sky or the terrain could pass), every frame is whole.
"""

from __future__ import annotations

import numpy as np
import pytest

from localization.detection import DetectorConfig, colours_can_pass, detect_target, red_mask
from localization.geometry import CameraIntrinsics
from sim.scene import load_scene
from sim.sensors.camera import CameraRenderer, pyrender_camera_pose
from test_camera_engine import _views

pytestmark = pytest.mark.render

BRIGHT_RED_BOX = {"kind": "box", "north_m": 14.0, "east_m": -9.0, "size_m": [2.0, 1.5, 1.0], "color_rgb": [0.9, 0.04, 0.04]}


@pytest.fixture(scope="module")
def cube_mask() -> np.ndarray:
    """(256, 256, 256) bool: the threshold of every RGB colour (index [r, g, b]), default config."""
    v = np.arange(1 << 24, dtype=np.uint32)
    rgb = np.stack([(v >> 16) & 255, (v >> 8) & 255, v & 255], axis=-1).astype(np.uint8).reshape(4096, 4096, 3)
    return (red_mask(rgb, DetectorConfig()) > 0).reshape(256, 256, 256)


def test_colour_boxes_are_judged_like_the_threshold_of_every_colour(cube_mask):
    """The box alone (no channel correlation); the G / R bound is checked on rendered frames below."""
    rng = np.random.default_rng(5)
    boxes = [
        ((215, 14, 11), (218, 17, 14)),
        ((197, 90, 44), (200, 93, 47)),
        ((14, 28, 7), (123, 141, 70)),
        ((0, 0, 0), (0, 0, 0)),
        ((0, 0, 0), (255, 255, 255)),
        ((136, 0, 0), (136, 0, 0)),
    ]
    for _ in range(300):
        lo = rng.integers(0, 256, 3)
        hi = np.minimum(lo + rng.integers(0, rng.choice([4, 40, 256]), 3), 255)
        boxes.append((tuple(lo), tuple(hi)))
    exact_false = 0
    for lo, hi in boxes:
        truth = bool(cube_mask[lo[0] : hi[0] + 1, lo[1] : hi[1] + 1, lo[2] : hi[2] + 1].any())
        got = colours_can_pass(lo, hi)
        assert got or not truth, (lo, hi)  # never rules out a box with a passing colour
        if np.prod(np.subtract(hi, lo) + 1) <= 1 << 21:
            assert got == truth, (lo, hi)  # tried colour by colour: exact
            exact_false += not got
    assert exact_false > 100  # most boxes hold no passing colour: the test can tell


def _same_detection(a, b) -> None:
    assert (a is None) == (b is None)
    if a is not None:
        np.testing.assert_array_equal(a.pixel_xy, b.pixel_xy)
        assert (a.area_px, a.confidence, a.bbox, a.touches_border) == (b.area_px, b.confidence, b.bbox, b.touches_border)


@pytest.mark.parametrize(
    "scene_name, overrides",
    [
        ("flat_field", None),
        ("hilly", None),
        (
            "flat_field",
            {
                "objects": [
                    BRIGHT_RED_BOX,
                    {"kind": "tarp", "north_m": -8.0, "east_m": 6.0, "size_m": [3.0, 2.0, 0.1], "color_rgb": [0.78, 0.36, 0.18]},
                ]
            },
        ),
    ],
)
def test_a_partial_frame_is_the_whole_frame_where_the_detector_can_look(scene_name, overrides):
    scene = load_scene(scene_name, overrides)
    k = CameraIntrinsics(320, 240, 250.0, 250.0, 160.0, 120.0)
    cfg = DetectorConfig()
    rng = np.random.default_rng(11)
    with CameraRenderer(scene, k) as whole, CameraRenderer(scene, k) as part:
        assert part.enable_partial(lambda lo, hi, q: colours_can_pass(lo, hi, cfg, q), cfg.kernel_px)
        red = sorted(p.name for p in part._red_parts)
        assert red == (["box0", "target"] if overrides else ["target"])  # the tarp's colours cannot pass
        kinds = {"rect": 0, "empty": 0, "whole": 0}
        detected = 0
        # aimed loosely: some views have the cloth out of the frame or cut by its edge
        for i, view in enumerate(_views(scene, rng, 40, aim_sigma_m=12.0, gimbal_sigma_rad=0.25)):
            if i % 7 == 6:  # a moving cloth: its mesh pose moves the rectangle
                off = rng.normal(0, 3, 3) * (1, 1, 0)
                whole.set_target_offset(off)
                part.set_target_offset(off)
            img_w = whole.render(*view)
            rect = part.partial_rect(pyrender_camera_pose(*view, part.mount))
            ticket = part.submit(*view, whole=False)
            region = part.black_outside(ticket)
            img_p = part.result(ticket)
            det_w, det_p = detect_target(img_w, cfg), detect_target(img_p, cfg)
            _same_detection(det_w, det_p)
            _same_detection(det_w, detect_target(img_p, cfg, black_outside=region))  # searching only there
            # the same view drawn whole (as for the recording) carries the same rectangle as a bound of
            # its red: searching only there in the WHOLE image finds the same
            ticket_w = part.submit(*view)
            within = part.mask_within(ticket_w)
            np.testing.assert_array_equal(part.result(ticket_w), img_w)
            assert within == region
            _same_detection(det_w, detect_target(img_w, cfg, within=within))
            detected += det_w is not None
            if rect is None:
                assert region is None
                kinds["whole"] += 1
                np.testing.assert_array_equal(img_p, img_w)
                continue
            kinds["empty" if rect[2] == 0 else "rect"] += 1
            x, y, w, h = rect
            assert region == (x, k.height_px - y - h, x + w, k.height_px - y)
            inside = np.zeros(img_w.shape[:2], bool)
            inside[k.height_px - y - h : k.height_px - y, x : x + w] = True
            np.testing.assert_array_equal(img_p[inside], img_w[inside])
            assert not img_p[~inside].any()  # black outside
            assert not red_mask(img_w, cfg)[~inside].any()  # where the whole frame has no red either
        assert kinds["rect"] >= 20 and kinds["empty"] >= 1 and detected >= 5, (kinds, detected)


def test_partial_frames_are_refused_where_the_bound_does_not_hold():
    k = CameraIntrinsics(160, 120, 125.0, 125.0, 80.0, 60.0)
    scene = load_scene("flat_field")
    with CameraRenderer(scene, k) as r:
        loose = DetectorConfig(sat_min=0, val_min=0)  # black passes the threshold
        assert not r.enable_partial(lambda lo, hi, q: colours_can_pass(lo, hi, loose, q), 3)
        assert not r.enable_partial(lambda lo, hi, q: True, 3)
        assert r.enable_partial(lambda lo, hi, q: colours_can_pass(lo, hi, g_over_r_min=q), 3)
        view = (np.array([-60.0, 0.0, -60.0]), np.zeros(3), np.array([0.0, 0.8]))  # the cloth in view
        ticket = r.submit(*view, whole=False)
        assert r.black_outside(ticket) is not None
        r.result(ticket)
        r.set_effects(r.effects.__class__(gain=1.2))  # image effects: the whole frame again
        ticket = r.submit(*view, whole=False)
        assert r.black_outside(ticket) is None  # so RenderedCamera never redraws it (a redraw draws noise)
        np.testing.assert_array_equal(r.result(ticket), r.render(*view))
    red_ground = load_scene("flat_field", {"terrain": {"texture": {"kind": "plain", "color_rgb": [0.9, 0.05, 0.05]}}})
    with CameraRenderer(red_ground, k) as r:
        assert not r.enable_partial(lambda lo, hi, q: colours_can_pass(lo, hi, g_over_r_min=q), 3)


class _SpyRecorder:
    """A NullRecorder that stores every ``every``-th image in memory, like Recorder counts them;
    ``lie``: its prediction for frames still to come is wrong (the camera must fall back)."""

    active = False

    def __init__(self, every: int, lie: bool = False):
        self.every, self.lie, self.seen, self.stored = every, lie, 0, []
        self.black = 0  # images passed that are mostly black: partial frames

    def stores_image(self, ahead: int = 0) -> bool:
        truth = (self.seen + ahead) % self.every == 0
        return (not truth) if self.lie and ahead > 0 else truth

    def log_camera(self, t_s, pos, R, intr, image_rgb=None, detection_xy=None):
        if image_rgb is not None:
            self.black += bool((image_rgb.max(axis=2) == 0).mean() > 0.5)
            if self.seen % self.every == 0:
                self.stored.append(np.array(image_rgb))
            self.seen += 1

    def __getattr__(self, name):  # every other log call: nothing
        if name.startswith("log_") or name in ("close", "flush"):
            return lambda *a, **k: None
        raise AttributeError(name)


@pytest.mark.parametrize(
    "scenario, lie, effects",
    [
        ("thesis_orbit", False, False),
        ("thesis_orbit", True, False),
        ("thesis_orbit", True, True),
        ("moving_target_fast", True, False),  # a redraw must put the cloth where it was at capture
    ],
)
def test_the_loop_with_partial_frames_gives_the_whole_frames_results(scenario, lie, effects):
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario

    sets = [
        f"duration_s={30 if scenario.startswith('moving') else 14}",
        "camera.width_px=320",
        "camera.height_px=240",
        "camera.fx_px=250",
        "camera.fy_px=250",
        "telemetry.latency_s=0.5",
    ]  # several frames in flight: the prediction looks ahead
    if effects:  # image noise: every frame whole, and no redraw may draw the noise twice
        sets.append("camera.effects.noise_sigma=4")
    out = {}
    for partial in (False, True):
        rec = _SpyRecorder(every=3, lie=lie)
        res = run_scenario(load_scenario(scenario, sets + [f"camera.partial_frames={str(partial).lower()}"]), render=True, recorder=rec)
        out[partial] = (res, rec)
    (whole, rec_w), (part, rec_p) = out[False], out[True]
    assert whole.detections >= (5 if scenario.startswith("moving") else 20) and part.detections == whole.detections
    assert part.samples == whole.samples  # every value, bit for bit
    assert rec_w.black == 0
    if effects:
        assert rec_p.black == 0
    elif not lie:
        assert rec_p.black >= 0.6 * rec_p.seen  # the frames not stored were partial
    # lie: every stored frame was predicted unstored (drawn partial) and is whole all the same (redrawn)
    assert len(rec_p.stored) == len(rec_w.stored) > 5
    for a, b in zip(rec_p.stored, rec_w.stored):
        np.testing.assert_array_equal(a, b)  # the recording's images are whole frames
