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
    R_all = g.R_CAM_FROM_GIMBAL @ g.R_gimbal_from_body(gim[:, 0], gim[:, 1]) @ g.R_body_from_vehicle(
        att[:, 0], att[:, 1], att[:, 2])
    gb_all = g.R_gimbal_from_body(gim[:, 0], gim[:, 1])
    for i in range(len(att)):
        assert g.R_cam_from_ned(att[i], gim[i]).tobytes() == R_all[i : i + 1].tobytes()
        assert g.R_gimbal_from_body(float(gim[i, 0]), gim[i, 1]).tobytes() == gb_all[i : i + 1].tobytes()


def test_mount_is_zero_as_numpy_any():
    for gb, cg in [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((0.0, -0.0, 0.0), (0.0, 0.0, 0.0)),
                   ((0.0, 0.0, 0.1), (0.0, 0.0, 0.0)), ((0.0, 0.0, 0.0), (np.nan, 0.0, 0.0))]:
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
