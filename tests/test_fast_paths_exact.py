"""The per-frame fast paths give the same doubles as the generic code they shortcut (bit for bit).

Each fast path (one pose built from floats, the near-box prefilter of the ray casts, ...) is
compared with a second, generic computation of the same quantity on many random inputs,
including zeros, signed zeros and NaN; equality is exact (``tobytes``), not approximate.
"""

import numpy as np
import pytest

import localization.geometry as g
from sim.scene import load_scene
from sim.scene.raycast import SceneRaycaster, _segments_hit_triangles


def _poses(n: int, seed: int = 5):
    rng = np.random.default_rng(seed)
    att, gim = rng.uniform(-4, 4, (n, 3)), rng.uniform(-4, 4, (n, 2))
    att[:5], gim[5:10] = 0.0, (0.0, -0.0)
    att[10, 1] = gim[11, 0] = np.nan
    return att, gim


def test_one_pose_rotations_equal_the_batched_ones():
    att, gim = _poses(2000)
    # the generic (N,) path, one call for all poses (not the one-pose branch)
    R_all = g.R_CAM_FROM_GIMBAL @ g.R_gimbal_from_body(gim[:, 0], gim[:, 1]) @ g.R_body_from_vehicle(att[:, 0], att[:, 1], att[:, 2])
    gb_all = g.R_gimbal_from_body(gim[:, 0], gim[:, 1])
    bv_all = g.R_body_from_vehicle(att[:, 0], att[:, 1], att[:, 2])
    for i in range(len(att)):
        assert g.R_cam_from_ned(att[i], gim[i]).tobytes() == R_all[i : i + 1].tobytes()
        assert g.R_gimbal_from_body(float(gim[i, 0]), gim[i, 1]).tobytes() == gb_all[i : i + 1].tobytes()
        e = att[i]  # the recording's R_ned_from_body: numpy scalars of a state's euler_rad
        assert g.R_body_from_vehicle(e[0], float(e[1]), e[2]).tobytes() == bv_all[i : i + 1].tobytes()


def test_mount_is_zero_as_numpy_any():
    for gb, cg in [
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        ((0.0, -0.0, 0.0), (0.0, 0.0, 0.0)),
        ((0.0, 0.0, 0.1), (0.0, 0.0, 0.0)),
        ((0.0, 0.0, 0.0), (np.nan, 0.0, 0.0)),
    ]:
        m = g.MountGeometry(gb, cg)
        assert m.is_zero == (not (np.any(gb) or np.any(cg)))


def _brute_visible(rc: SceneRaycaster, cam, pts) -> np.ndarray:
    """Terrain as the raycaster, objects by testing every triangle of every object (no boxes)."""
    cam, pts = np.asarray(cam, float), np.asarray(pts, float)
    length = np.linalg.norm(pts - cam, axis=1)
    t_end = np.clip(1.0 - rc.end_tolerance_m / np.maximum(length, 1e-12), 0.0, 1.0)
    vis = ~rc._terrain_blocks(cam, pts, t_end)
    for _, _, v0, e1, e2 in rc._objects:
        vis &= ~_segments_hit_triangles(cam, pts - cam, t_end, v0, e1, e2)
    return vis


@pytest.mark.parametrize("name", ["flat_field", "hilly"])
def test_near_box_prefilter_changes_no_visibility(name):
    rc = SceneRaycaster(load_scene(name))
    rng = np.random.default_rng(3)
    blocked = 0
    for i in range(120):
        if i % 2:  # camera and points close to one object
            m = rng.integers(len(rc._lo))
            c = 0.5 * (rc._lo[m] + rc._hi[m])
            cam = c + rng.normal(0, 15, 3)
            cam[2] = -rng.uniform(1, 60)
            pts = c + rng.normal(0, 6, (int(rng.integers(1, 8)), 3))
            pts[:, 2] = rng.uniform(-3, 0.5, len(pts))
        else:
            cam = np.array([*rng.uniform(-300, 300, 2), -rng.uniform(5, 120)])
            pts = np.column_stack([rng.uniform(-300, 300, (5, 2)), rng.uniform(-10, 0, 5)])
        got = rc.visible(cam, pts)
        assert got.tolist() == _brute_visible(rc, cam, pts).tolist()
        blocked += int((~got).sum())
    assert blocked > 10  # the cases do exercise occlusion


def _same_geo(a: g.Geolocation, b: g.Geolocation) -> bool:
    return all(
        np.asarray(getattr(a, f)).tobytes() == np.asarray(getattr(b, f)).tobytes()
        and np.asarray(getattr(a, f)).dtype == np.asarray(getattr(b, f)).dtype
        for f in ("target_ned_m", "lam_m", "camera_ned_m", "unscaled_ned_m", "status")
    )


def test_one_sample_geolocation_equals_the_batched_one():
    rng = np.random.default_rng(7)
    n = 3000
    pix = rng.uniform(-50, 700, (n, 2))
    pos = np.column_stack([rng.uniform(-200, 200, (n, 2)), rng.uniform(-150, 20, n)])  # some below ground
    att = np.column_stack([rng.normal(0, 0.4, n), rng.normal(0, 0.3, n), rng.uniform(-4, 4, n)])
    gim = np.column_stack([rng.uniform(-4, 4, n), rng.uniform(-0.5, 2.0, n)])  # some sky rays
    pix[0, 0] = pos[1, 2] = att[2, 1] = np.inf
    pix[3, 1] = np.nan
    intr = g.CameraIntrinsics(width_px=640, height_px=480, fx_px=480.0, fy_px=520.0, ox_px=321.5, oy_px=239.0)
    ground = rng.uniform(-5, 5, n)
    # the generic path for all samples at once (a per-sample ground array keeps it generic)
    with np.errstate(invalid="ignore"):  # the inf samples (NON_FINITE)
        batch = g.geolocate(pix, pos, att, gim, intr, ground_down_m=ground)
    statuses = set()
    for i in range(n):
        with np.errstate(invalid="ignore"):
            one = g.geolocate(pix[i], pos[i], att[i], gim[i], intr, ground_down_m=float(ground[i]))
        row = g.Geolocation(
            *(np.asarray(getattr(batch, f))[i : i + 1] for f in ("target_ned_m", "lam_m", "camera_ned_m", "unscaled_ned_m", "status"))
        )
        assert _same_geo(one, row), i
        statuses.add(int(one.status[0]))
    assert statuses == {0, 1, 2, 3}  # OK, non-finite, sky and below ground all exercised


def test_rasterised_mask_detection_equals_the_rgb_patch_detection():
    """raster_detectable fills the mask directly (pixel centres inside the outline, as the renderer
    covers pixels; the second implementation: cv2.pointPolygonTest at every centre); the detector on
    the pure-red RGB patch of that mask agrees."""
    import cv2

    from localization.detection import DetectorConfig, _threshold, detect_in_mask, detect_target
    from sim.sensors.analytic_camera import pixel_centre_mask, raster_detectable

    rng = np.random.default_rng(11)
    cfg = DetectorConfig(min_area_px=12, max_area_px=2000)
    outcomes = set()
    for _ in range(400):
        c = rng.uniform(20, 60, 2)
        half = rng.uniform(0.3, 30.0) * np.array([1.0, rng.uniform(0.05, 1.0)])
        a = rng.uniform(0, np.pi)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        poly = c + (np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half) @ R.T + rng.normal(0, 0.3 * half.min(), (4, 2))
        # the former way: an RGB patch with the red cloth, through the whole detector
        lo = np.floor(poly.min(axis=0)).astype(int) - 6
        size = np.ceil(poly.max(axis=0)).astype(int) + 6 - lo + 1
        h, w = int(size[1]), int(size[0])
        contour = (poly - lo).astype(np.float32).reshape(-1, 1, 2)
        centre_in = np.array([[cv2.pointPolygonTest(contour, (float(x), float(y)), False) > 0 for x in range(w)] for y in range(h)])
        mask = pixel_centre_mask(poly - lo, (h, w))
        assert np.array_equal(mask > 0, centre_in)
        patch = np.zeros((h, w, 3), np.uint8)
        patch[centre_in] = (255, 0, 0)
        hsv = cv2.cvtColor(patch, cv2.COLOR_RGB2HSV)
        assert np.array_equal(_threshold(hsv, cfg), mask)
        rgb = detect_target(patch, cfg)
        got = raster_detectable(poly, cfg)
        assert got == (rgb is not None)
        if rgb is not None:  # the same blob (confidence only ranks blobs: cv2.mean's purity is 1 to ~1e-16)
            m = detect_in_mask(mask, cfg)
            assert m.pixel_xy.tobytes() == rgb.pixel_xy.tobytes() and (m.area_px, m.bbox) == (rgb.area_px, rgb.bbox)
            assert m.confidence == pytest.approx(rgb.confidence, rel=1e-12)
        outcomes.add(got)
    assert outcomes == {True, False}


def test_lazy_fdm_state_equals_the_eager_build():
    """ZagiFDM.step's lazily filled state (position eagerly, north_east_m floats) is the eager build's."""
    from sim.vehicle.fdm import AircraftState, ControlInputs, ZagiFDM

    fdm = ZagiFDM(40.2338, -111.6585, 1387.0, fdm_rate_hz=100, heading_deg=30.0)
    for k in range(300):
        controls = ControlInputs(0.01 * np.sin(k / 40.0), 0.05 * np.cos(k / 25.0), 0.6)
        s = fdm.step(controls)
        ref = fdm._build_state_eager()
        for name in AircraftState.__dataclass_fields__:
            a, b = getattr(s, name), getattr(ref, name)
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes(), (k, name)
        assert s.north_east_m == (float(ref.pos_ned_m[0]), float(ref.pos_ned_m[1]))
        assert (s.roll_rad, s.pitch_rad, s.yaw_rad) == tuple(float(v) for v in ref.euler_rad)
        assert s.groundspeed_mps == ref.groundspeed_mps


def test_projection_of_one_pose_equals_the_broadcast_einsum():
    """_in_camera skips broadcast_to where shapes already agree; the cached C is .C's values."""
    rng = np.random.default_rng(9)
    intr = g.CameraIntrinsics(fx_px=510.0, fy_px=490.0, ox_px=300.5, oy_px=250.0)
    assert intr._C_ro.tobytes() == intr.C.tobytes() and not intr._C_ro.flags.writeable
    for _ in range(300):
        R = g.R_cam_from_ned(rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 2))
        p_cc = rng.normal(0, 50, (1, 3))
        for n in (1, 4):
            tgt = rng.normal(0, 80, (n, 3))
            ref = np.einsum("nij,nj->ni", np.broadcast_to(R, (n, 3, 3)), np.broadcast_to(tgt, (n, 3)) - np.broadcast_to(p_cc, (n, 3)))
            assert g._in_camera(tgt, R, p_cc, n).tobytes() == ref.tobytes()
            proj = g.project_pose(tgt, R, p_cc, intr)
            with np.errstate(divide="ignore", invalid="ignore"):
                pix = ref @ intr.C.T
                pix = pix[:, :2] / pix[:, 2:3]
            assert np.where(ref[:, 2:3] > 0, pix, np.nan).tobytes() == proj.pixel_xy.tobytes()


def test_in_image_of_a_few_points_equals_the_array_comparisons():
    rng = np.random.default_rng(4)
    intr = g.CameraIntrinsics(width_px=64, height_px=48)
    for n in (1, 4, 8, 9):
        for _ in range(200):
            p_c = rng.normal(0, 1, (n, 3)) * [30, 30, 1]
            p_c[rng.random(n) < 0.1] = np.nan
            p_c[rng.random(n) < 0.1, 0] = 0.0  # on a border row/column
            with np.errstate(invalid="ignore"):
                proj = g._projection(p_c, intr)
            x, y = proj.pixel_xy[:, 0], proj.pixel_xy[:, 1]
            with np.errstate(invalid="ignore"):
                ref = proj.in_front & (x >= 0) & (x < 64) & (y >= 0) & (y < 48)
            assert proj.in_image.dtype == bool and proj.in_image.tolist() == ref.tolist()


@pytest.mark.parametrize("kw", [dict(window=7), dict(window=300), dict(window_s=37.0)])
def test_moving_average_buffer_equals_a_deque_of_the_samples(kw):
    """MovingAverage keeps its window in one array (no deque -> array per covariance); its estimate and
    covariance equal, bit for bit, the running sum and np.cov of a deque of the same samples (through
    the buffer's compactions and growth, and the exact re-sum every 1024 updates)."""
    from collections import deque

    from localization.estimators.filters import MovingAverage

    rng = np.random.default_rng(3)
    ma = MovingAverage(**kw)
    ref, times, total, t = deque(), deque(), np.zeros(2), 0.0
    for k in range(3000):
        t += 0.2 + (rng.uniform(0, 20) if k % 50 == 0 else 0.0)  # gaps empty the time window now and then
        z = rng.normal(0, 8, 2) + (30.0, -20.0)
        ma.update(z, t)
        ref.append(z.copy())
        times.append(t)
        total += z
        if "window_s" in kw:
            while times[0] <= t - kw["window_s"]:
                total -= ref.popleft()
                times.popleft()
        elif len(ref) > kw["window"]:
            total -= ref.popleft()
        if (k + 1) % 1024 == 0:
            total = np.sum(ref, axis=0)
        assert ma.estimate.tobytes() == (total / len(ref)).tobytes()
        if len(ref) >= 2:
            assert ma.covariance.tobytes() == (np.cov(np.asarray(ref), rowvar=False) / len(ref)).tobytes()


def test_a_single_outer_contour_gives_the_moments_of_its_filled_contour():
    """detect_in_mask takes a lone outer contour's box of the mask as its component (no fill, no AND):
    the same detection, field for field, as when a second, rejected blob far away makes it fill and AND
    the contour. Blobs with holes and islands in the holes included (they count in both)."""
    import cv2

    from localization.detection import DetectorConfig, detect_in_mask

    cfg = DetectorConfig(min_area_px=20)
    rng = np.random.default_rng(13)
    found = 0
    for _ in range(300):
        mask = np.zeros((90, 120), np.uint8)
        c = rng.uniform(25, 45, 2)
        r = rng.uniform(6, 18)
        ang = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(3, 9))))
        poly = np.column_stack([c[0] + r * np.cos(ang), c[1] + r * np.sin(ang)]).round().astype(np.int32)
        cv2.fillPoly(mask, [poly], 255)
        if rng.random() < 0.5:  # a hole, and sometimes an island inside it
            cv2.circle(mask, tuple(int(v) for v in c), int(r / 2.5), 0, -1)
            if rng.random() < 0.5:
                cv2.circle(mask, tuple(int(v) for v in c), 1, 255, -1)
        lone = detect_in_mask(mask, cfg)
        two = mask.copy()
        two[80:84, 110:114] = 255  # 16 px < min_area_px: rejected, but a second outer contour
        ref = detect_in_mask(two, cfg)
        assert (lone is None) == (ref is None)
        if lone is not None:
            found += 1
            assert lone.pixel_xy.tobytes() == ref.pixel_xy.tobytes()
            assert (lone.area_px, lone.confidence, lone.bbox, lone.aspect_ratio, lone.fill_ratio) == (
                ref.area_px, ref.confidence, ref.bbox, ref.aspect_ratio, ref.fill_ratio)  # one tuple each side # fmt: skip
    assert found > 100
