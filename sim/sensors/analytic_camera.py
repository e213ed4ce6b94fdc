"""The analytic camera (``--no-render``): the target's projected centre plus pixel noise.

It sees what the thesis's chain predicts, through the same intrinsics and
mount as the rendered camera, and must not see what the rendered camera and
its detector cannot (issue: "the analytic camera is honest"):

- the whole cloth inside the image (the segmentation's border rejection);
- the cloth's projected outline passes the detector's limits
  (:func:`sim.scene.raycast.analytic_detectable`: area against ``min_area_px`` /
  ``max_area_px``, the morphological opening, shape limits);
- the cloth not hidden by terrain or scene objects (ray casts against the
  scene's meshes, :class:`sim.scene.raycast.SceneRaycaster`): at least 3 of its
  centre and 4 corners visible.

A moving target (``motion``, :class:`sim.scene.motion.TargetMotion`) is projected where it is
at the frame's capture time.

Pixel noise is this camera's error source. It is drawn, as before these
checks existed, for every frame with the cloth's centre wholly in the image,
so that a frame the new checks drop does not shift the noise of later frames.
"""

from __future__ import annotations

from typing import Optional

import math

import numpy as np

from localization.geometry import (
    CameraIntrinsics,
    MountGeometry,
    R_cam_from_ned,
    _cos_sin_1,
    camera_center_ned,
    project_pose,
)
from sim.sensors.base import Frame


class AnalyticCamera:
    """Frames carry ``pixel_xy`` (2,) px, or None when the cloth is not wholly in the image."""

    kind = "analytic"  # metrics.json "camera": how the run saw (``uavloc run --no-render``)

    def __init__(
        self,
        target_ned_m,
        target_size_m: float,
        intrinsics: CameraIntrinsics,
        mount: MountGeometry,
        pixel_noise_px: float,
        rng: np.random.Generator,
        *,
        corners_ned_m=None,
        detector_config=None,
        raycaster=None,
        misalignment_rad=None,
        distorter=None,
        motion=None,
    ):
        self.misalignment_rad = None if misalignment_rad is None else np.asarray(misalignment_rad, float)
        self.distorter = distorter  # sim.sensors.camera_errors.PixelDistorter (the lens), or None
        self.motion = motion  # sim.scene.motion.TargetMotion of a moving target: seen where it is at capture
        self.target_ned_m = np.asarray(target_ned_m, float)
        self.corners_ned_m = None if corners_ned_m is None else np.asarray(corners_ned_m, float).reshape(-1, 3)
        # localization.detection.DetectorConfig: the detector whose limits the projected cloth must pass
        self.detector_config = detector_config
        self.raycaster = raycaster
        self.dropped = {"detector_limits": 0, "occluded": 0}
        self._occluded = False
        self._ray_src = None  # (target_ned_m, corners_ned_m, their stacked points), see _ray_points
        self._events: list[tuple[float, str]] = []
        self.target_size_m = float(target_size_m)
        self.intrinsics = intrinsics
        self.mount = mount
        self.pixel_noise_px = float(pixel_noise_px)
        self.rng = rng

    def _att(self, state) -> np.ndarray:
        """The true camera's attitude: the body's, turned by the mount misalignment (if any)."""
        if self.misalignment_rad is None:
            return state.euler_rad
        from sim.sensors.camera_errors import misaligned_attitude

        return misaligned_attitude(state.euler_rad, self.misalignment_rad)

    def _pixel(self, R_ci, p_cc) -> Optional[np.ndarray]:
        intr = self.intrinsics
        proj = project_pose(self.target_ned_m, R_ci, p_cc, intr)
        if not proj.in_image[0]:
            return None
        px = proj.pixel_xy[0]
        if self.distorter is not None:
            px = self.distorter(px)[0]
        # Like the segmentation's border rejection: the whole cloth must be inside the image.
        half_px = intr.fx_px * self.target_size_m / (2.0 * max(float(proj.depth_m[0]), 1e-6)) + 1.0
        if not (half_px <= px[0] <= intr.width_px - 1 - half_px and half_px <= px[1] <= intr.height_px - 1 - half_px):
            return None
        return px + self.rng.normal(0.0, self.pixel_noise_px, 2)

    def _detectable(self, R_ci, p_cc, camera_ned_m, t_s: float = 0.0) -> bool:
        if self.corners_ned_m is not None and self.detector_config is not None:
            intr = self.intrinsics
            proj = project_pose(self.corners_ned_m, R_ci, p_cc, intr)
            corners_px = proj.pixel_xy if self.distorter is None else self.distorter(proj.pixel_xy)
            if not (proj.in_front.all() and raster_detectable(corners_px, self.detector_config)):
                self.dropped["detector_limits"] += 1
                return False
        return self._visible(camera_ned_m, t_s)

    def _visible(self, camera_ned_m, t_s: float) -> bool:
        """Not hidden by the scene (at least 3 of the centre and corners seen); logs occlusion changes."""
        if self.raycaster is not None:
            pts = self._ray_points()
            hidden = int(np.count_nonzero(self.raycaster.visible(camera_ned_m, pts))) < min(3, len(pts))
            if hidden != self._occluded:
                self._occluded = hidden
                self._events.append((t_s, "occlusion: the scene hides the target" if hidden else "occlusion: the target is visible again"))
            if hidden:
                self.dropped["occluded"] += 1
                return False
        return True

    def _ray_points(self) -> np.ndarray:
        """(K, 3) the points whose visibility is cast: the centre, then the corners (rebuilt only when
        ``target_ned_m`` or ``corners_ned_m`` is a new array, e.g. a moving target's)."""
        src = self._ray_src
        if src is None or src[0] is not self.target_ned_m or src[1] is not self.corners_ned_m:
            pts = self.target_ned_m[None] if self.corners_ned_m is None else np.vstack([self.target_ned_m, self.corners_ned_m])
            self._ray_src = src = (self.target_ned_m, self.corners_ned_m, pts)
        return src[2]

    defers_readback = False  # (no image to read back)

    def start_run(self, stores_image, frames_ahead) -> None:
        pass  # no image: nothing the recording's choices change

    @staticmethod
    def resolve(frame: Frame) -> Frame:
        return frame

    def drain_events(self) -> list[tuple[float, str]]:
        """Occlusion events since the last call, ``(t_s, text)``."""
        out, self._events = self._events, []
        return out

    def capture(self, t_s: float, state, gimbal_actual_rad) -> Frame:
        if self.motion is not None:  # a moving target: where it is at the capture time
            self.target_ned_m = self.motion.position_ned_m(t_s)
            if self.corners_ned_m is not None:
                self.corners_ned_m = self.motion.corners_ned_m(t_s)
        # the pose's rotation and camera centre, once (shared by both projections); the true camera's
        # attitude includes the mount misalignment
        att = self._att(state)
        if self.distorter is not None:  # the lens model works on arrays: the vectorised chain
            return self._capture_arrays(t_s, state, att, gimbal_actual_rad)
        pos = getattr(state, "pos_ned_floats", None)  # (an AircraftState's; any state with pos_ned_m works)
        if pos is None:
            pos = np.asarray(state.pos_ned_m, float).tolist()
        R, centre = _pose_1(np.asarray(att, float).tolist(), np.asarray(gimbal_actual_rad, float).tolist(), pos, self.mount)
        px = self._pixel_1(R, centre)
        if px is not None and not self._detectable_1(R, centre, t_s):
            px = None
        R_ned_from_cam = np.array(R).T
        return Frame(t_s, None, px, np.array(centre), R_ned_from_cam, np.array(state.pos_ned_m, float), np.array(state.euler_rad, float))

    def _pixel_1(self, R, centre) -> Optional[np.ndarray]:
        """:meth:`_pixel` of one pose in floats (:func:`_project_1`)."""
        intr = self.intrinsics
        (pt,) = _project_1((self.target_ned_m.tolist(),), R, centre, intr)
        x, y, z = pt
        if not (z > 0.0 and 0 <= x < intr.width_px and 0 <= y < intr.height_px):
            return None
        # Like the segmentation's border rejection: the whole cloth must be inside the image.
        half_px = intr.fx_px * self.target_size_m / (2.0 * max(z, 1e-6)) + 1.0
        if not (half_px <= x <= intr.width_px - 1 - half_px and half_px <= y <= intr.height_px - 1 - half_px):
            return None
        return np.array((x, y)) + self.rng.normal(0.0, self.pixel_noise_px, 2)

    def _detectable_1(self, R, centre, t_s: float) -> bool:
        """:meth:`_detectable` of one pose in floats."""
        if self.corners_ned_m is not None and self.detector_config is not None:
            pts = _project_1(self.corners_ned_m.tolist(), R, centre, self.intrinsics)
            if not (all(z > 0.0 for _, _, z in pts) and raster_detectable([(x, y) for x, y, _ in pts], self.detector_config)):
                self.dropped["detector_limits"] += 1
                return False
        return self._visible(centre, t_s)

    def _capture_arrays(self, t_s: float, state, att, gimbal_actual_rad) -> Frame:
        """The capture through the vectorised chain (:mod:`localization.geometry`): with a lens model."""
        p_cc = camera_center_ned(state.pos_ned_m, att, gimbal_actual_rad, self.mount)
        R_ci = R_cam_from_ned(att, gimbal_actual_rad)
        centre, R = p_cc[0], R_ci[0].T
        px = self._pixel(R_ci, p_cc)
        if px is not None and not self._detectable(R_ci, p_cc, centre, t_s):
            px = None
        return Frame(t_s, None, px, centre, R, np.array(state.pos_ned_m, float), np.array(state.euler_rad, float))

    def close(self) -> None:
        pass


def raster_detectable(corners_px, config, margin_px: int = 6) -> bool:
    """Would the detector with ``config`` (:class:`localization.detection.DetectorConfig`) accept the
    cloth whose outline projects to ``corners_px`` (M, 2)?

    The outline is rasterised as the renderer rasterises a triangle mesh, a pixel being in when its
    centre is (:func:`pixel_centre_mask`; pixel centres at integers), into a small pure-red patch, and
    the real detector (:func:`localization.detection.detect_target`: colour, morphology, area and
    shape limits) runs on it. The image border is judged by the caller.
    """
    from localization.detection import mask_accepted

    pts = np.asarray(corners_px, float).reshape(-1, 2).tolist()
    if not all(math.isfinite(v) for p in pts for v in p):
        return False
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    # (floor, ceil of finite floats: numpy's np.floor(...).astype(int), in Python ints)
    lo_x, lo_y = math.floor(min(xs)) - margin_px, math.floor(min(ys)) - margin_px
    w, h = math.ceil(max(xs)) + margin_px - lo_x + 1, math.ceil(max(ys)) + margin_px - lo_y + 1
    if w * h > 4 * config.max_area_px + 10_000:  # far larger than any accepted blob
        return False
    # The pure-red cloth on black: the detector's colour threshold of that RGB patch is exactly the
    # rasterised polygon (red (255, 0, 0) is HSV (0, 255, 255), inside the default red band; black is
    # rejected by value), so the mask is rasterised directly and the detector runs from its mask on.
    local = [(x - lo_x, y - lo_y) for x, y in pts]
    mask = _runs_mask_pts(local, h, w)
    if mask is None:
        mask = pixel_centre_mask(np.array(local), (h, w))
    return mask_accepted(mask, config)


def pixel_centre_mask(poly_px, shape_hw) -> np.ndarray:
    """(H, W) uint8 mask, 255 where the pixel's centre (x, y integers) is inside the simple polygon
    ``poly_px`` (M, 2) px (even-odd rule): the coverage OpenGL's rasteriser gives the mesh the polygon
    outlines (cv2.fillPoly also fills every pixel its edges touch, about half a pixel all round, which
    made thin, grazing cloths pass the detector's shape limits the rendered image fails)."""
    h, w = shape_hw
    poly = np.asarray(poly_px, float).reshape(-1, 2)
    fast = _runs_mask(poly, h, w)
    if fast is not None:
        return fast
    x1, y1 = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    y = np.arange(h, dtype=float)[:, None]
    cross = (y1 > y) != (y2 > y)  # (H, M): the edges crossing each row's centre line
    with np.errstate(divide="ignore", invalid="ignore"):  # horizontal edges cross no row
        x_at = np.where(cross, x1 + (y - y1) * (x2 - x1) / (y2 - y1), np.inf)
    # a centre x is inside when an odd number of crossings lie right of it (x < x_at): between the
    # sorted crossings 2j and 2j + 1, i.e. the integers ceil(c_2j) .. ceil(c_2j+1) - 1, filled as runs
    xs = np.sort(x_at, axis=1)
    starts, ends = xs[:, 0::2], xs[:, 1::2]
    n = min(starts.shape[1], ends.shape[1])
    starts, ends = starts[:, :n], ends[:, :n]
    ok = np.isfinite(ends)
    a = np.clip(np.ceil(starts[ok]), 0, w).astype(int)
    b = np.clip(np.ceil(ends[ok]), 0, w).astype(int)
    rows = np.nonzero(ok)[0]
    edge = np.zeros((h, w + 1), np.int32)
    np.add.at(edge, (rows, a), 1)
    np.add.at(edge, (rows, b), -1)
    return (np.cumsum(edge[:, :w], axis=1) > 0).astype(np.uint8) * 255


def _runs_mask(poly: np.ndarray, h: int, w: int) -> Optional[np.ndarray]:
    """:func:`pixel_centre_mask` of an outline that every row's centre line crosses at most twice (the
    cloth's convex quad), in floats: the same crossings ``x1 + (y - y1) * (x2 - x1) / (y2 - y1)`` and
    runs ``ceil(first) .. ceil(second) - 1`` as the even-odd fill, a row at a time over the rows the
    outline spans (about a third of its numpy time; asked once a frame). None when a row crosses more
    often (the general fill then)."""
    pts = poly.tolist()
    if not all(math.isfinite(v) for p in pts for v in p):
        return None
    return _runs_mask_pts(pts, h, w)


_FF = b"\xff" * 4096  # a row's run of 255s (longer ones are made)


def _runs_mask_pts(pts, h: int, w: int) -> Optional[np.ndarray]:
    """:func:`_runs_mask` of finite ``pts`` [(x, y), ...] px: each edge's crossings of the pixel-centre
    rows it spans (edge a -> b crosses row r when ya <= r < yb or yb <= r < ya, at x = xa + (r - ya)
    (xb - xa) / (yb - ya)), the runs between a row's two crossings filled; None when a row has more."""
    ceil = math.ceil
    ys = [p[1] for p in pts]
    r0, r1 = max(0, ceil(min(ys))), min(h, ceil(max(ys)))
    rows: list[list[float]] = [[] for _ in range(max(r1 - r0, 0))]
    for (xa, ya), (xb, yb) in zip(pts, pts[1:] + pts[:1]):
        if ya == yb:
            continue  # a horizontal edge crosses no row
        dx, dy = xb - xa, yb - ya
        lo, hi = (ya, yb) if ya < yb else (yb, ya)
        for r in range(max(r0, ceil(lo)), min(r1, ceil(hi))):  # the integers lo <= r < hi
            rows[r - r0].append(xa + (r - ya) * dx / dy)
    buf = bytearray(h * w)
    for i, xs in enumerate(rows):
        if len(xs) == 2:
            x0, x1 = xs
            a = min(max(ceil(min(x0, x1)), 0), w)
            b = min(max(ceil(max(x0, x1)), 0), w)
            if b > a:
                o = (r0 + i) * w
                buf[o + a : o + b] = _FF[: b - a] if b - a <= 4096 else b"\xff" * (b - a)
        elif len(xs) > 2:
            return None
    return np.frombuffer(buf, np.uint8).reshape(h, w)


def _pose_1(att: list, gim: list, pos: tuple, mount: MountGeometry) -> tuple[tuple, tuple]:
    """(R_cam_from_ned as 3 row tuples, camera centre (3,) NED m) of one pose in floats: the products
    of :func:`localization.geometry.R_cam_from_ned` and :func:`camera_center_ned` written out, from
    the same cos and sin (numpy's); the same values to rounding (the sums' order may differ)."""
    (cf, ct, cp, ca, ce), (sf, st, sp, sa, se) = _cos_sin_1(*att, *gim)
    B = (
        (ct * cp, ct * sp, -st),
        (sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct),
        (cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct),
    )  # R_v^b
    # R_g^c R_b^g: R_b^g = R_y(el) R_z(az) = ((ce ca, ce sa, se), (-sa, ca, 0), (-se ca, -se sa, ce)),
    # and R_g^c takes its rows (-third, second, first)
    G = ((se * ca, se * sa, -ce), (-sa, ca, 0.0), (ce * ca, ce * sa, se))
    R = tuple(tuple(g0 * B[0][j] + g1 * B[1][j] + g2 * B[2][j] for j in range(3)) for g0, g1, g2 in G)
    if mount.is_zero:
        return R, tuple(pos)
    # CG -> gimbal centre (body) -> camera centre (gimbal), both rotated back to NED
    Rgb = ((ce * ca, ce * sa, se), (-sa, ca, 0.0), (-se * ca, -se * sa, ce))
    go, co = [float(v) for v in mount.gimbal_offset_b_m], [float(v) for v in mount.camera_offset_g_m]
    lever = [go[i] + Rgb[0][i] * co[0] + Rgb[1][i] * co[1] + Rgb[2][i] * co[2] for i in range(3)]
    return R, tuple(pos[i] + B[0][i] * lever[0] + B[1][i] * lever[1] + B[2][i] * lever[2] for i in range(3))


def _project_1(points: list, R: tuple, centre: tuple, intr: CameraIntrinsics) -> list[tuple[float, float, float]]:
    """[(x px, y px, depth m), ...] of NED points [(n, e, d), ...] seen from one pose (:func:`_pose_1`):
    eq. 3.1 with C of eq. 3.7 ((0, fx, ox), (-fy, 0, oy), (0, 0, 1)); NaN pixels behind the camera."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    c0, c1, c2 = centre
    fx, fy, ox, oy = intr.fx_px, intr.fy_px, intr.ox_px, intr.oy_px
    out = []
    for n, e, d in points:
        dn, de, dd = n - c0, e - c1, d - c2
        x = r00 * dn + r01 * de + r02 * dd
        y = r10 * dn + r11 * de + r12 * dd
        z = r20 * dn + r21 * de + r22 * dd
        if z > 0.0:
            out.append(((fx * y + ox * z) / z, (-fy * x + oy * z) / z, z))
        else:
            out.append((math.nan, math.nan, z))
    return out
