"""The thesis's localization geometry (Redding 2005, chapter 3), vectorised.

Frames (see docs/frames.md): world/inertial I is local NED (metres, z down,
altitude h = -z); vehicle v is NED translated to the CG; body b is x nose,
y right wing, z down; gimbal g coincides with body at az = el = 0 and its x
axis is the optical axis; camera c has x_c = -z_g, y_c = y_g, z_c = x_g
(optical axis); image pixels ip have x to the right and y down.

Every homogeneous transform has the thesis's form (eq. 3.3)
``T_i^j = [[R_i^j, -d_i^j], [0, 1]]``: rotate first, then subtract the
origin of frame j relative to frame i, resolved in frame j.

Two implementations live here on purpose: :func:`geolocate` (fast 3x3
rotations, the one the simulator uses) and :func:`geolocate_htm` (eqs. 3.9-3.14
literally, with 4x4 matrices and a 4x4 inverse). Tests hold them equal.

Shapes: N samples; angles in radians; ``pixel_xy`` (N, 2); ``pos_ned_m``
(N, 3); ``att_rad`` (N, 3) as roll, pitch, yaw; ``gimbal_rad`` (N, 2) as
azimuth, elevation. Scalars and single rows broadcast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


def wrap_pi(angle_rad):
    """Angle(s) wrapped to [-pi, pi) rad; a Python float stays a float, arrays stay arrays.

    The one wrap of the project: (a + pi) mod 2 pi - pi, with Python's (and numpy's)
    floored modulo, exact for every finite angle.
    """
    if isinstance(angle_rad, (float, int)):
        return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
    return (np.asarray(angle_rad, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


# R_g^c: X_c = -Z_g, Y_c = Y_g, Z_c = X_g (thesis 3.2.4).
R_CAM_FROM_GIMBAL = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


class NoGroundIntersection(ValueError):
    """A pixel ray that never meets the ground (sky ray, camera below ground, NaN)."""


class RayStatus(IntEnum):
    """Why a sample was (or was not) localised."""

    OK = 0
    NON_FINITE = 1  # an input was NaN or infinite
    SKY = 2  # the ray is at or above the horizon: it never meets the ground
    BELOW_GROUND = 3  # lambda <= 0: the camera is at or below the ground plane


_RAY_OK = np.int8(RayStatus.OK)  # (a numpy scalar: comparing an array with the IntEnum member converts it each time)


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of thesis eq. 3.7, in pixels.

    The project's defaults (640 x 480, fx = fy = 500, centre (320, 240)) are
    not in the thesis, which gives no focal length; they reproduce Table 4.3.
    """

    width_px: int = 640
    height_px: int = 480
    fx_px: float = 500.0
    fy_px: float = 500.0
    ox_px: float = 320.0
    oy_px: float = 240.0

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0:
            raise ValueError(f"image size must be positive, got {self.width_px} x {self.height_px}")
        if not (self.fx_px > 0 and self.fy_px > 0):
            raise ValueError(f"focal lengths must be positive pixels, got fx={self.fx_px}, fy={self.fy_px}")
        C = self.C
        C.flags.writeable = False
        object.__setattr__(self, "_C_ro", C)  # not a field: the per-frame projection reuses it

    @property
    def C(self) -> np.ndarray:
        """(3, 3) calibration matrix C of eq. 3.7: lambda [x y 1]_ip = C [x y z]_c."""
        return np.array([[0.0, self.fx_px, self.ox_px], [-self.fy_px, 0.0, self.oy_px], [0.0, 0.0, 1.0]])

    @property
    def C4(self) -> np.ndarray:
        """(4, 4) calibration matrix acting on homogeneous points (eq. 3.10, q = [x y 1 1])."""
        out = np.eye(4)
        out[:3, :3] = self.C
        return out

    @property
    def hfov_rad(self) -> float:
        return 2.0 * float(np.arctan(0.5 * self.width_px / self.fx_px))

    @property
    def vfov_rad(self) -> float:
        return 2.0 * float(np.arctan(0.5 * self.height_px / self.fy_px))


@dataclass(frozen=True)
class MountGeometry:
    """Lever arms of the gimbal and camera (default zero, as the thesis's analysis).

    ``gimbal_offset_b_m``: gimbal rotation centre relative to the CG, body frame.
    ``camera_offset_g_m``: camera centre relative to the gimbal centre, gimbal frame.
    They become the thesis's d_b^g = R_b^g offset_b and d_g^c = R_g^c offset_g.
    """

    gimbal_offset_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    camera_offset_g_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def is_zero(self) -> bool:
        # plain any(): the same truth as np.any on these few floats (NaN counts as non-zero), ~20x cheaper
        return not (any(self.gimbal_offset_b_m) or any(self.camera_offset_g_m))


ZERO_MOUNT = MountGeometry()


def _as_rows(a, width: int, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == width:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name} must have shape (N, {width}) or ({width},), got {np.shape(a)}")
    return arr


def _broadcast_rows(**arrays: np.ndarray) -> int:
    """Common N of (N, k) arrays, where N == 1 broadcasts; raise on mismatch."""
    ns = {k: v.shape[0] for k, v in arrays.items()}
    n = max(ns.values())
    bad = {k: m for k, m in ns.items() if m not in (1, n)}
    if bad:
        raise ValueError(f"sample counts disagree: {ns} (each must be {n} or 1)")
    return n


def rot_x(a) -> np.ndarray:
    """Passive rotation about x by angle a (rad): (N, 3, 3)."""
    a = np.atleast_1d(np.asarray(a, float))
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, s, z, -s, c], axis=-1).reshape(a.shape + (3, 3))


def rot_y_thesis(a) -> np.ndarray:
    """R_y as printed in thesis 3.2.3: [[c, 0, s], [0, 1, 0], [-s, 0, c]], (N, 3, 3).

    This is the passive rotation by -a, so a positive elevation tips the
    optical axis (x_g) towards +z_b: below the horizon.
    """
    a = np.atleast_1d(np.asarray(a, float))
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], axis=-1).reshape(a.shape + (3, 3))


def rot_z(a) -> np.ndarray:
    """Passive rotation about z by angle a (rad): [[c, s, 0], [-s, c, 0], [0, 0, 1]], (N, 3, 3)."""
    a = np.atleast_1d(np.asarray(a, float))
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, s, z, -s, c, z, z, z, o], axis=-1).reshape(a.shape + (3, 3))


def R_body_from_vehicle(roll, pitch, yaw) -> np.ndarray:
    """R_v^b of thesis 3.2.2 (3-2-1 Euler angles, rad): (N, 3, 3)."""
    if np.ndim(roll) == 0 and np.ndim(pitch) == 0 and np.ndim(yaw) == 0:  # one pose: same doubles, fewer arrays
        (cf, ct, cp), (sf, st, sp) = _cos_sin_1(roll, pitch, yaw)
        return _R_bv_1(cf, sf, ct, st, cp, sp)
    roll, pitch, yaw = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, float)) for v in (roll, pitch, yaw)))
    cf, sf = np.cos(roll), np.sin(roll)
    ct, st = np.cos(pitch), np.sin(pitch)
    cp, sp = np.cos(yaw), np.sin(yaw)
    rows = [
        ct * cp, ct * sp, -st,
        sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct,
        cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct,
    ]  # aligned by hand # fmt: skip
    return np.stack(rows, axis=-1).reshape(roll.shape + (3, 3))


def R_gimbal_from_body(az, el) -> np.ndarray:
    """R_b^g = R_y(el) R_z(az) of thesis 3.2.3 (rad): (N, 3, 3).

    az rotates about z_b (positive towards the right wing), then el about the
    new y axis (positive below the horizon); az = 90, el = 30 deg looks out
    the right wing, 30 deg down.
    """
    if np.ndim(az) == 0 and np.ndim(el) == 0:  # one pose (the tracker): same doubles, fewer arrays
        (ca, ce), (sa, se) = _cos_sin_1(az, el)
        return _R_gb_1(ca, sa, ce, se)
    return rot_y_thesis(el) @ rot_z(az)


# --- one pose, built from floats --------------------------------------------------------
# The per-frame callers (analytic camera, tracker) ask for ONE pose. These build the same
# (1, 3, 3) matrices as rot_y_thesis / rot_z / R_body_from_vehicle from the same cos/sin values
# (numpy's, of the same angles) with the same element products in the same order, and leave
# every matrix product to the same numpy matmul: the same doubles without ~30 small-array calls.


def _cos_sin_1(*angles) -> tuple[list[float], list[float]]:
    a = np.array(angles, float)
    return np.cos(a).tolist(), np.sin(a).tolist()


def _R_gb_1(ca: float, sa: float, ce: float, se: float) -> np.ndarray:
    R_y = np.array((ce, 0.0, se, 0.0, 1.0, 0.0, -se, 0.0, ce)).reshape(1, 3, 3)
    R_z = np.array((ca, sa, 0.0, -sa, ca, 0.0, 0.0, 0.0, 1.0)).reshape(1, 3, 3)
    return R_y @ R_z


def _R_bv_1(cf: float, sf: float, ct: float, st: float, cp: float, sp: float) -> np.ndarray:
    return np.array((
        ct * cp, ct * sp, -st,
        sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct,
        cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct,
    )).reshape(1, 3, 3)  # aligned by hand # fmt: skip


def R_cam_from_ned(att_rad, gimbal_rad) -> np.ndarray:
    """R_I^c = R_g^c R_b^g R_v^b: world NED vectors to camera axes, (N, 3, 3)."""
    att = _as_rows(att_rad, 3, "att_rad")
    gim = _as_rows(gimbal_rad, 2, "gimbal_rad")
    if att.shape[0] == 1 and gim.shape[0] == 1:  # one pose: same doubles, fewer arrays
        (cf, ct, cp, ca, ce), (sf, st, sp, sa, se) = _cos_sin_1(*att[0].tolist(), *gim[0].tolist())
        return R_CAM_FROM_GIMBAL @ _R_gb_1(ca, sa, ce, se) @ _R_bv_1(cf, sf, ct, st, cp, sp)
    R_bv = R_body_from_vehicle(att[:, 0], att[:, 1], att[:, 2])
    R_gb = R_gimbal_from_body(gim[:, 0], gim[:, 1])
    return R_CAM_FROM_GIMBAL @ R_gb @ R_bv


def camera_center_ned(pos_ned_m, att_rad, gimbal_rad, mount: MountGeometry = ZERO_MOUNT) -> np.ndarray:
    """p_cc^I of eq. 3.9 by rotations: (N, 3) camera centre in world NED (m)."""
    pos = _as_rows(pos_ned_m, 3, "pos_ned_m")
    if mount.is_zero:
        return pos.copy()
    att = _as_rows(att_rad, 3, "att_rad")
    gim = _as_rows(gimbal_rad, 2, "gimbal_rad")
    R_bv = R_body_from_vehicle(att[:, 0], att[:, 1], att[:, 2])
    R_gb = R_gimbal_from_body(gim[:, 0], gim[:, 1])
    # CG -> gimbal centre (body) -> camera centre (gimbal), both rotated back to NED.
    lever_b = np.asarray(mount.gimbal_offset_b_m, float) + np.einsum("nji,j->ni", R_gb, np.asarray(mount.camera_offset_g_m, float))
    return pos + np.einsum("nji,nj->ni", R_bv, lever_b)


@dataclass(frozen=True)
class Geolocation:
    """Per-sample result of eqs. 3.9-3.14. Invalid samples carry NaN and a status.

    Use ``target_ned_m[valid]``; ``status`` (N,) says why a sample failed.
    """

    target_ned_m: np.ndarray  # (N, 3) p_obj^I; NaN where not valid
    lam_m: np.ndarray  # (N,) image depth lambda (m); NaN where not valid
    camera_ned_m: np.ndarray  # (N, 3) p_cc^I
    unscaled_ned_m: np.ndarray  # (N, 3) pbar_obj^I (point at unit depth)
    status: np.ndarray = field(repr=False)  # (N,) RayStatus codes, int8

    @property
    def valid(self) -> np.ndarray:
        return self.status == _RAY_OK

    def __len__(self) -> int:
        return int(self.status.shape[0])


def _finish(p_cc: np.ndarray, p_bar: np.ndarray, ground_down_m, finite: np.ndarray) -> Geolocation:
    ground = np.broadcast_to(np.asarray(ground_down_m, float), (p_cc.shape[0],))
    dz = p_bar[:, 2] - p_cc[:, 2]  # ray's down component per unit depth
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (ground - p_cc[:, 2]) / dz  # eq. 3.14 with the ground at z = ground_down_m
    status = np.full(p_cc.shape[0], RayStatus.OK, dtype=np.int8)
    finite = finite & np.isfinite(ground)
    sky = finite & ~(dz > 0.0)
    below = finite & ~sky & ~(lam > 0.0)
    status[below] = RayStatus.BELOW_GROUND
    status[sky] = RayStatus.SKY
    status[~finite] = RayStatus.NON_FINITE
    ok = status == RayStatus.OK
    lam = np.where(ok, lam, np.nan)
    target = p_cc + lam[:, None] * (p_bar - p_cc)  # eq. 3.12
    return Geolocation(target, lam, p_cc, p_bar, status)


def geolocate(
    pixel_xy,
    pos_ned_m,
    att_rad,
    gimbal_rad,
    intrinsics: CameraIntrinsics = CameraIntrinsics(),
    mount: MountGeometry = ZERO_MOUNT,
    ground_down_m=0.0,
) -> Geolocation:
    """Pixel + telemetry -> world target under the flat-ground assumption (eqs. 3.9-3.14).

    ``ground_down_m`` is the ground plane's NED down coordinate (0: the
    altitude datum, as the thesis assumes; scalar or (N,)). Samples whose ray
    misses the ground are flagged in ``status``, never returned as points.
    """
    pix = _as_rows(pixel_xy, 2, "pixel_xy")
    pos = _as_rows(pos_ned_m, 3, "pos_ned_m")
    att = _as_rows(att_rad, 3, "att_rad")
    gim = _as_rows(gimbal_rad, 2, "gimbal_rad")
    if pix.shape[0] == pos.shape[0] == att.shape[0] == gim.shape[0] == 1 and mount.is_zero and np.ndim(ground_down_m) == 0:
        one = _geolocate_1(pix[0].tolist(), pos[0].tolist(), att[0].tolist(), gim[0].tolist(), intrinsics, float(ground_down_m))
        if one is not None:
            return one
    n = _broadcast_rows(pixel_xy=pix, pos_ned_m=pos, att_rad=att, gimbal_rad=gim)
    finite = np.isfinite(pix).all(1) & np.isfinite(pos).all(1) & np.isfinite(att).all(1) & np.isfinite(gim).all(1)
    finite = np.broadcast_to(finite, (n,))
    k = intrinsics
    # C^{-1} [x y 1] is the camera-frame point at unit depth, [-(y-Oy)/fy, (x-Ox)/fx, 1];
    # R_c^g = (R_g^c)^T turns it into (1, u, v) in gimbal axes.
    u = (pix[:, 0] - k.ox_px) / k.fx_px
    v = (pix[:, 1] - k.oy_px) / k.fy_px
    with np.errstate(invalid="ignore"):  # cos/sin of inf: those samples are flagged NON_FINITE
        ray_ned = _gimbal_ray_to_ned(u, v, att, gim)
    p_cc = np.broadcast_to(camera_center_ned(pos, att, gim, mount), (n, 3))
    return _finish(p_cc, p_cc + ray_ned, ground_down_m, finite)


def _geolocate_1(pix: list, pos: list, att: list, gim: list, k: CameraIntrinsics, ground: float) -> Geolocation | None:
    """:func:`geolocate` of ONE sample with a zero mount, in floats: the same element-wise
    operations in the same order as the (N,) code (cos/sin from numpy), so the same doubles.
    None (the caller takes the generic path) unless every input is finite and the ray points
    below the horizon (dz > 0): the other cases' NaN/inf/zero-division handling stays numpy's."""
    vals = (*pix, *pos, *att, *gim, ground)
    if not all(map(math.isfinite, vals)):
        return None
    u = (pix[0] - k.ox_px) / k.fx_px
    v = (pix[1] - k.oy_px) / k.fy_px
    (ce, ca, cf, ct, cp), (se, sa, sf, st, sp) = _cos_sin_1(gim[1], gim[0], att[0], att[1], att[2])
    x1, z1 = ce - se * v, se + ce * v  # _gimbal_ray_to_ned, term for term
    x2, y2 = ca * x1 - sa * u, sa * x1 + ca * u
    y3, z3 = cf * y2 - sf * z1, sf * y2 + cf * z1
    x4, z4 = ct * x2 + st * z3, ct * z3 - st * x2
    x5, y5 = cp * x4 - sp * y3, sp * x4 + cp * y3
    p0, p1, p2 = pos  # camera_center_ned with a zero mount: the position
    b0, b1, b2 = p0 + x5, p1 + y5, p2 + z4  # p_bar = p_cc + ray
    dz = b2 - p2  # _finish, term for term
    if not dz > 0.0:
        return None
    lam = (ground - p2) / dz
    if lam > 0.0:
        status = RayStatus.OK
        target = (p0 + lam * (b0 - p0), p1 + lam * (b1 - p1), p2 + lam * (b2 - p2))
    else:
        status, lam, target = RayStatus.BELOW_GROUND, math.nan, (math.nan, math.nan, math.nan)
    return Geolocation(
        np.array((target,)), np.array((lam,)), np.array(((p0, p1, p2),)), np.array(((b0, b1, b2),)), np.array((status,), np.int8)
    )


def _gimbal_ray_to_ned(u: np.ndarray, v: np.ndarray, att: np.ndarray, gim: np.ndarray) -> np.ndarray:
    """(R_v^b)^T (R_b^g)^T [1, u, v]: the gimbal-frame ray (1, u, v) in NED, (N, 3).

    Equal to R_cam_from_ned(att, gim).T @ ray_c, but applied as five planar
    rotations on (N,) arrays so that no (N, 3, 3) matrix is built (the
    geolocation rate is dominated by that otherwise).
    """
    ce, se = np.cos(gim[:, 1]), np.sin(gim[:, 1])
    ca, sa = np.cos(gim[:, 0]), np.sin(gim[:, 0])
    cf, sf = np.cos(att[:, 0]), np.sin(att[:, 0])
    ct, st = np.cos(att[:, 1]), np.sin(att[:, 1])
    cp, sp = np.cos(att[:, 2]), np.sin(att[:, 2])
    x1, z1 = ce - se * v, se + ce * v  # R_y(el)^T as printed in 3.2.3 (x = 1, y = u, z = v)
    x2, y2 = ca * x1 - sa * u, sa * x1 + ca * u  # R_z(az)^T
    y3, z3 = cf * y2 - sf * z1, sf * y2 + cf * z1  # R_x(roll)^T
    x4, z4 = ct * x2 + st * z3, ct * z3 - st * x2  # R_y(pitch)^T
    x5, y5 = cp * x4 - sp * y3, sp * x4 + cp * y3  # R_z(yaw)^T
    return np.stack(np.broadcast_arrays(x5, y5, z4), axis=-1)


# --- the literal thesis chain, with 4x4 homogeneous transforms ---------------------------


def htm(R: np.ndarray, d: np.ndarray) -> np.ndarray:
    """T = [[R, -d], [0, 1]] (eq. 3.3): (N, 4, 4) from R (N, 3, 3) and d (N, 3)."""
    R = np.asarray(R, float)
    d = np.asarray(d, float)
    n = max(R.shape[0] if R.ndim == 3 else 1, d.shape[0] if d.ndim == 2 else 1)
    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = -d
    T[:, 3, 3] = 1.0
    return T


def T_vehicle_from_inertial(north_m, east_m, altitude_m) -> np.ndarray:
    """T_I^v (3.2.1): translation by d_I^v = [x_uav, y_uav, -h_uav]."""
    north_m, east_m, altitude_m = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, float)) for v in (north_m, east_m, altitude_m)))
    d = np.stack([north_m, east_m, -altitude_m], axis=-1)
    return htm(np.broadcast_to(np.eye(3), (d.shape[0], 3, 3)), d)


def T_body_from_vehicle(roll, pitch, yaw) -> np.ndarray:
    """T_v^b (3.2.2): pure rotation R_v^b."""
    R = R_body_from_vehicle(roll, pitch, yaw)
    return htm(R, np.zeros((R.shape[0], 3)))


def T_gimbal_from_body(az, el, gimbal_offset_b_m=(0.0, 0.0, 0.0)) -> np.ndarray:
    """T_b^g (3.2.3) = [R_b^g, -d_b^g], d_b^g = R_b^g offset_b (resolved in gimbal)."""
    R = R_gimbal_from_body(az, el)
    d = R @ np.asarray(gimbal_offset_b_m, float)
    return htm(R, d)


def T_cam_from_gimbal(camera_offset_g_m=(0.0, 0.0, 0.0)) -> np.ndarray:
    """T_g^c (3.2.4) = [R_g^c, -d_g^c], d_g^c = R_g^c offset_g (resolved in camera)."""
    d = R_CAM_FROM_GIMBAL @ np.asarray(camera_offset_g_m, float)
    return htm(R_CAM_FROM_GIMBAL[None], d[None])


def T_cam_from_inertial(pos_ned_m, att_rad, gimbal_rad, mount: MountGeometry = ZERO_MOUNT) -> np.ndarray:
    """T_g^c T_b^g T_v^b T_I^v: (N, 4, 4)."""
    pos = _as_rows(pos_ned_m, 3, "pos_ned_m")
    att = _as_rows(att_rad, 3, "att_rad")
    gim = _as_rows(gimbal_rad, 2, "gimbal_rad")
    T_vI = T_vehicle_from_inertial(pos[:, 0], pos[:, 1], -pos[:, 2])
    T_bv = T_body_from_vehicle(att[:, 0], att[:, 1], att[:, 2])
    T_gb = T_gimbal_from_body(gim[:, 0], gim[:, 1], mount.gimbal_offset_b_m)
    T_cg = T_cam_from_gimbal(mount.camera_offset_g_m)
    return T_cg @ T_gb @ T_bv @ T_vI


def geolocate_htm(
    pixel_xy,
    pos_ned_m,
    att_rad,
    gimbal_rad,
    intrinsics: CameraIntrinsics = CameraIntrinsics(),
    mount: MountGeometry = ZERO_MOUNT,
    ground_down_m=0.0,
) -> Geolocation:
    """Eqs. 3.9-3.14 written literally with 4x4 matrix inverses (reference implementation)."""
    pix = _as_rows(pixel_xy, 2, "pixel_xy")
    with np.errstate(invalid="ignore"):  # cos/sin of inf: those samples are flagged NON_FINITE
        T = T_cam_from_inertial(pos_ned_m, att_rad, gimbal_rad, mount)
    n = _broadcast_rows(pixel_xy=pix, T=T[:, 0, :])
    finite = np.isfinite(pix).all(1) & np.isfinite(T.reshape(T.shape[0], -1)).all(1)
    finite = np.broadcast_to(finite, (n,))
    # Non-finite samples get an identity transform (zeroing entries would make T singular);
    # they are flagged NON_FINITE and never returned as points.
    T_ok = np.isfinite(T).all(axis=(1, 2))
    T = np.broadcast_to(np.where(T_ok[:, None, None], T, np.eye(4)), (n, 4, 4))
    p_cc = np.linalg.inv(T) @ np.array([0.0, 0.0, 0.0, 1.0])  # eq. 3.9
    q = np.concatenate([pix, np.ones((pix.shape[0], 2))], axis=1)  # eq. 3.11
    q = np.broadcast_to(np.where(np.isfinite(q), q, 0.0), (n, 4))
    p_bar = np.einsum("nij,nj->ni", np.linalg.inv(intrinsics.C4 @ T), q)  # eq. 3.10
    return _finish(p_cc[:, :3], p_bar[:, :3], ground_down_m, finite)


# --- forward model -------------------------------------------------------------------


@dataclass(frozen=True)
class Projection:
    """World point -> pixel (eq. 3.1). ``in_front`` false where z_c <= 0."""

    pixel_xy: np.ndarray  # (N, 2); NaN where not in front of the camera
    depth_m: np.ndarray  # (N,) lambda = z_c
    in_front: np.ndarray  # (N,) bool
    in_image: np.ndarray  # (N,) bool: in front and inside [0, W) x [0, H)


def point_in_camera(target_ned_m, pos_ned_m, att_rad, gimbal_rad, mount: MountGeometry = ZERO_MOUNT) -> np.ndarray:
    """World NED point(s) in camera axes (m): (N, 3)."""
    tgt = _as_rows(target_ned_m, 3, "target_ned_m")
    pos = _as_rows(pos_ned_m, 3, "pos_ned_m")
    att = _as_rows(att_rad, 3, "att_rad")
    gim = _as_rows(gimbal_rad, 2, "gimbal_rad")
    n = _broadcast_rows(target_ned_m=tgt, pos_ned_m=pos, att_rad=att, gimbal_rad=gim)
    return _in_camera(tgt, R_cam_from_ned(att, gim), camera_center_ned(pos, att, gim, mount), n)


def _in_camera(tgt: np.ndarray, R_ci: np.ndarray, p_cc: np.ndarray, n: int) -> np.ndarray:
    # broadcast_to only where a shape differs: a view of an array to its own shape has its strides, and
    # the subtraction broadcasts p_cc itself, so einsum sees the same operands (the same doubles)
    if R_ci.shape != (n, 3, 3):
        R_ci = np.broadcast_to(R_ci, (n, 3, 3))
    if tgt.shape != (n, 3):
        tgt = np.broadcast_to(tgt, (n, 3))
    if p_cc.shape != (n, 3) and p_cc.shape != (1, 3):
        p_cc = np.broadcast_to(p_cc, (n, 3))
    return np.einsum("nij,nj->ni", R_ci, tgt - p_cc)


def project(
    target_ned_m,
    pos_ned_m,
    att_rad,
    gimbal_rad,
    intrinsics: CameraIntrinsics = CameraIntrinsics(),
    mount: MountGeometry = ZERO_MOUNT,
) -> Projection:
    """The forward model q = C T_g^c T_b^g T_v^b T_I^v p_obj (eq. 3.1), the exact inverse of geolocate."""
    return _projection(point_in_camera(target_ned_m, pos_ned_m, att_rad, gimbal_rad, mount), intrinsics)


def project_pose(
    target_ned_m, R_cam_from_ned_1: np.ndarray, camera_ned_1: np.ndarray, intrinsics: CameraIntrinsics = CameraIntrinsics()
) -> Projection:
    """:func:`project` of points seen from ONE pose given as its ``R_cam_from_ned`` (1, 3, 3) and
    ``camera_center_ned`` (1, 3) results, computed once and shared by several projections of
    the same pose: the same operations as :func:`project`, so the same doubles."""
    tgt = _as_rows(target_ned_m, 3, "target_ned_m")
    return _projection(_in_camera(tgt, R_cam_from_ned_1, camera_ned_1, tgt.shape[0]), intrinsics)


def _projection(p_c: np.ndarray, intrinsics: CameraIntrinsics) -> Projection:
    z = p_c[:, 2]
    in_front = z > 0.0
    C = intrinsics.__dict__.get("_C_ro")  # CameraIntrinsics keeps a read-only C (same values as .C)
    with np.errstate(divide="ignore", invalid="ignore"):
        uvw = p_c @ (intrinsics.C if C is None else C).T
        pix = uvw[:, :2] / uvw[:, 2:3]
    pix = np.where(in_front[:, None], pix, np.nan)
    k = intrinsics
    if pix.shape[0] <= 8:  # a few points (one pose's centre or corners): the same comparisons on floats
        W, H = k.width_px, k.height_px
        in_image = np.array([f and 0 <= x < W and 0 <= y < H for f, (x, y) in zip(in_front.tolist(), pix.tolist())], bool)
    else:
        in_image = in_front & (pix[:, 0] >= 0) & (pix[:, 0] < k.width_px) & (pix[:, 1] >= 0) & (pix[:, 1] < k.height_px)
    return Projection(pix, z, in_front, in_image)


def look_at_gimbal(target_ned_m, pos_ned_m, att_rad, mount: MountGeometry = ZERO_MOUNT) -> np.ndarray:
    """Gimbal (az, el) in rad that put the target on the optical axis: (N, 2).

    Exact for a zero mount offset; with offsets it points from the gimbal centre.
    """
    tgt = _as_rows(target_ned_m, 3, "target_ned_m")
    pos = _as_rows(pos_ned_m, 3, "pos_ned_m")
    att = _as_rows(att_rad, 3, "att_rad")
    R_bv = R_body_from_vehicle(att[:, 0], att[:, 1], att[:, 2])
    gimbal_ned = pos + np.einsum("nji,j->ni", R_bv, np.asarray(mount.gimbal_offset_b_m, float))
    los_b = np.einsum("nij,nj->ni", R_bv, tgt - gimbal_ned)
    az = np.arctan2(los_b[:, 1], los_b[:, 0])
    el = np.arctan2(los_b[:, 2], np.hypot(los_b[:, 0], los_b[:, 1]))
    return np.stack([az, el], axis=-1)
