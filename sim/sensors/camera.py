"""The gimbal camera: pyrender offscreen rendering of a :class:`sim.scene.Scene`.

Geometry comes only from :mod:`localization.geometry`: the intrinsics are a
``CameraIntrinsics``, the pose is ``R_cam_from_ned`` and ``camera_center_ned``
(UAV pose, body -> gimbal -> camera, mount offsets), converted to pyrender's
camera axes in one place, :func:`pyrender_camera_pose`. The world is drawn in
NED coordinates directly (OpenGL does not care about the world's axes as long
as the camera pose is a proper rotation).

Pixel convention: like OpenCV, integer pixel coordinates are pixel CENTRES
(pixel (0, 0) is the centre of the top-left pixel), so the centroid of a mask's
pixel indices is directly comparable with ``geometry.project``. OpenGL's window
coordinates put pixel centres at half integers, hence ``cx = Ox + 0.5``,
``cy = Oy + 0.5`` for pyrender's ``IntrinsicsCamera`` (whose ``cy`` counts
from the top row of the returned image, so no flip of ``Oy`` is needed).

Speed on Mesa's llvmpipe (CPU): unlit ``RenderFlags.FLAT`` shading with the
sun baked into vertex colours by the scene, and :class:`_FastRenderer`, a small
adapter that replaces pyrender's hard-wired 4x multisampled framebuffer with a
single-sample one and reads depth back only when asked for.

One renderer per process: pyrender meshes are bound to the GL context that
first drew them, so a second renderer needs its own :class:`CameraRenderer`
(which builds its own meshes) and the first should be closed first.
"""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from dataclasses import dataclass  # noqa: E402
from typing import Literal, Optional  # noqa: E402

import numpy as np  # noqa: E402
import pyrender  # noqa: E402
from OpenGL import GL  # noqa: E402

from localization.geometry import (  # noqa: E402
    ZERO_MOUNT,
    CameraIntrinsics,
    MountGeometry,
    R_cam_from_ned,
    camera_center_ned,
)
from sim.scene import MeshData, Scene  # noqa: E402

# Thesis camera axes (x_c up in the image, y_c right, z_c optical axis) to
# OpenGL camera axes (x right, y up, looking along -z).
R_GL_FROM_CAM = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def pyrender_camera_pose(pos_ned_m, att_rad, gimbal_rad, mount: MountGeometry = ZERO_MOUNT) -> np.ndarray:
    """(4, 4) pyrender camera-to-world pose in NED for one UAV pose and gimbal angle.

    ``R_cam_from_ned`` maps NED vectors to thesis camera axes; ``R_GL_FROM_CAM``
    takes those to OpenGL camera axes (x_gl = y_c, y_gl = x_c, z_gl = -z_c,
    a proper rotation, det +1). The pose's rotation columns are the GL axes in
    NED, i.e. ``(R_GL_FROM_CAM @ R_cam_from_ned).T``; its translation is the
    camera centre from ``camera_center_ned`` (with the mount lever arms).
    """
    R_ci = R_cam_from_ned(att_rad, gimbal_rad)[0]
    pose = np.eye(4)
    pose[:3, :3] = (R_GL_FROM_CAM @ R_ci).T
    pose[:3, 3] = camera_center_ned(pos_ned_m, att_rad, gimbal_rad, mount)[0]
    return pose


@dataclass(frozen=True)
class ImageEffects:
    """Optional sensor effects, all off by default; applied gain -> blur -> noise."""

    gain: float = 1.0
    blur_sigma_px: float = 0.0
    noise_sigma: float = 0.0  # additive Gaussian, 0-255 scale
    seed: int = 0

    @property
    def active(self) -> bool:
        return self.gain != 1.0 or self.blur_sigma_px > 0 or self.noise_sigma > 0


class _FastRenderer(pyrender.Renderer):
    """pyrender.Renderer with a single-sample framebuffer and optional depth read-back.

    pyrender 0.1.45 always renders into a 4x multisampled framebuffer, blits it
    to a plain one and reads back both colour and depth (about half the frame
    time on llvmpipe). Here the multisample framebuffer *is* the plain one
    (``_main_fb_ms = _main_fb``, so pyrender's forward pass draws straight into
    it) and ``_read_main_framebuffer`` reads colour, plus depth only when
    ``read_depth`` is set. Only the three framebuffer methods are overridden.
    """

    read_depth = False
    read_color = True

    def _configure_main_framebuffer(self):
        if self._main_fb is not None and (self.viewport_width, self.viewport_height) != self._main_fb_dims:
            self._delete_main_framebuffer()
        if self._main_fb is None:
            self._main_cb, self._main_db = GL.glGenRenderbuffers(2)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._main_cb)
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_RGBA8, self.viewport_width, self.viewport_height)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._main_db)
            GL.glRenderbufferStorage(
                GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT24, self.viewport_width, self.viewport_height
            )
            self._main_fb = GL.glGenFramebuffers(1)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
            GL.glFramebufferRenderbuffer(
                GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, self._main_cb
            )
            GL.glFramebufferRenderbuffer(
                GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, self._main_db
            )
            self._main_fb_ms = self._main_fb
            self._main_cb_ms, self._main_db_ms = self._main_cb, self._main_db
            self._main_fb_dims = (self.viewport_width, self.viewport_height)

    def _delete_main_framebuffer(self):
        if self._main_fb is not None:
            GL.glDeleteFramebuffers(1, [self._main_fb])
        if self._main_cb is not None:
            GL.glDeleteRenderbuffers(2, [self._main_cb, self._main_db])
        self._main_fb = self._main_cb = self._main_db = None
        self._main_fb_ms = self._main_cb_ms = self._main_db_ms = None
        self._main_fb_dims = (None, None)

    def _read_main_framebuffer(self, scene, flags):
        w, h = self._main_fb_dims
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        color = depth = None
        if self.read_color:
            buf = GL.glReadPixels(0, 0, w, h, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
            color = np.frombuffer(buf, dtype=np.uint8).reshape(h, w, 3)[::-1].copy()
        if self.read_depth:
            buf = GL.glReadPixels(0, 0, w, h, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT)
            depth = _linear_depth(np.frombuffer(buf, dtype=np.float32).reshape(h, w)[::-1],
                                  scene.main_camera_node.camera)
        return color, depth


def _linear_depth(z_window: np.ndarray, camera) -> np.ndarray:
    """Window depth (0..1) -> distance along the viewing axis, m; inf where nothing was drawn."""
    n, f = camera.znear, camera.zfar
    z = z_window.astype(np.float64)
    out = np.full(z.shape, np.inf)
    hit = z < 1.0
    ndc = 2.0 * z[hit] - 1.0
    if isinstance(camera, pyrender.OrthographicCamera):
        out[hit] = 0.5 * (ndc * (f - n) + (f + n))
    elif f is None:
        out[hit] = 2.0 * n / (1.0 - ndc)
    else:
        out[hit] = 2.0 * n * f / (f + n - ndc * (f - n))
    return out


class _Offscreen(pyrender.OffscreenRenderer):
    """OffscreenRenderer with the :class:`_FastRenderer` (``fast``) and a delete that is safe
    with several renderers alive: pyrender's EGL platform calls ``eglTerminate`` on the
    display all contexts share, which kills every other renderer; here only the last one does."""

    _live = 0

    def __init__(self, width: int, height: int, fast: bool = True):
        self._fast = fast
        super().__init__(width, height)

    def _create(self):
        super()._create()
        if self._fast:
            # pyrender's Renderer holds no GL objects until it first draws: swap it.
            self._renderer = _FastRenderer(self.viewport_width, self.viewport_height)
        _Offscreen._live += 1

    def delete(self):
        if self._platform is None:
            return
        plat = self._platform
        if _Offscreen._live > 1 and hasattr(plat, "_egl_context"):
            from OpenGL.EGL import eglDestroyContext

            def _destroy_only():
                if plat._egl_context is not None:
                    eglDestroyContext(plat._egl_display, plat._egl_context)
                    plat._egl_context = None

            plat.delete_context = _destroy_only
        try:
            super().delete()
        finally:
            _Offscreen._live -= 1


def _primitive(m: MeshData, lit: bool) -> pyrender.Primitive:
    pos, faces = m.positions_ned_m, m.faces
    colors = m.vertex_rgb
    if m.face_rgb is not None:  # unshared vertices: expand face colours to corners
        pos = pos[faces.ravel()].reshape(-1, 3)
        colors = np.repeat(m.face_rgb, 3, axis=0)
        faces = np.arange(pos.shape[0], dtype=np.uint32).reshape(-1, 3)
    normals = None
    if lit:
        p0, p1, p2 = (pos[faces[:, k]].astype(np.float64) for k in range(3))
        fn = np.cross(p1 - p0, p2 - p0)
        vn = np.zeros(pos.shape)
        for k in range(3):
            np.add.at(vn, faces[:, k], fn)
        normals = (vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)).astype(np.float32)
    material_kw = dict(baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0, roughnessFactor=1.0)
    if m.texture_rgb is not None:
        tex = pyrender.Texture(
            source=m.texture_rgb, source_channels="RGB",
            sampler=pyrender.Sampler(magFilter=GL.GL_LINEAR, minFilter=GL.GL_LINEAR_MIPMAP_LINEAR),
        )
        material_kw["baseColorTexture"] = tex
    material = pyrender.MetallicRoughnessMaterial(**material_kw)
    col4 = None
    if colors is not None:
        col4 = np.concatenate([colors, np.ones((colors.shape[0], 1), np.float32)], 1).astype(np.float32)
    return pyrender.Primitive(
        positions=pos.astype(np.float32), indices=faces.astype(np.uint32), normals=normals,
        color_0=col4, texcoord_0=m.uv, material=material,
    )


def _merge_face_coloured(name: str, meshes: list[MeshData]) -> MeshData:
    """Untextured meshes -> one mesh with unshared vertices and per-face colours."""
    pos, rgb = [], []
    for m in meshes:
        pos.append(m.positions_ned_m[m.faces.ravel()])
        rgb.append(m.face_rgb if m.face_rgb is not None else m.vertex_rgb[m.faces].mean(axis=1))
    p = np.concatenate(pos).astype(np.float32)
    return MeshData(name, p, np.arange(len(p), dtype=np.uint32).reshape(-1, 3),
                    face_rgb=np.concatenate(rgb).astype(np.float32))


def build_pyrender_scene(scene: Scene, lit: bool = False) -> pyrender.Scene:
    """A pyrender.Scene (NED world) holding the terrain, the target and the objects."""
    sky = list(scene.config.sky_rgb) + [1.0]
    ps = pyrender.Scene(bg_color=sky, ambient_light=[0.35, 0.35, 0.35])
    meshes = [scene.terrain_mesh(), scene.target_mesh()]
    objects = scene.object_meshes()
    if objects:
        # One draw call for all objects: pyrender costs ~0.15 ms of Python per mesh node.
        meshes.append(_merge_face_coloured("objects", objects))
    for m in meshes:
        ps.add(pyrender.Mesh([_primitive(m, lit)]), name=m.name)
    if lit:
        sun = scene.sun_ned
        z = -sun  # DirectionalLight shines along its -z axis: towards -sun
        x = np.cross([0.0, 0.0, 1.0], z)
        x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0, 0])
        pose = np.eye(4)
        pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        ps.add(pyrender.DirectionalLight(color=np.ones(3), intensity=3.0), pose=pose)
    return ps


class CameraRenderer:
    """The gimbal camera over a scene, rendering (H, W, 3) uint8 RGB images.

    ``shading``: ``"flat"`` (default, unlit, sun baked in by the scene) or
    ``"lit"`` (pyrender's default lit shading plus a sun light; for comparison).
    ``fast_framebuffer``: the single-sample, colour-only adapter (default) or
    pyrender's own 4x multisampled path. Use as a context manager or call
    :meth:`close`.
    """

    def __init__(
        self,
        scene: Scene,
        intrinsics: CameraIntrinsics = CameraIntrinsics(),
        mount: MountGeometry = ZERO_MOUNT,
        *,
        effects: ImageEffects = ImageEffects(),
        shading: Literal["flat", "lit"] = "flat",
        fast_framebuffer: bool = True,
        znear_m: float = 0.5,
        zfar_m: float = 8000.0,
    ):
        self.scene = scene
        self.intrinsics = intrinsics
        self.mount = mount
        self.effects = effects
        self._rng = np.random.default_rng(effects.seed)
        k = intrinsics
        self._flags = pyrender.RenderFlags.FLAT if shading == "flat" else pyrender.RenderFlags.NONE
        self._fast = fast_framebuffer
        self._ps = build_pyrender_scene(scene, lit=(shading == "lit"))
        self._cam = pyrender.IntrinsicsCamera(
            fx=k.fx_px, fy=k.fy_px, cx=k.ox_px + 0.5, cy=k.oy_px + 0.5, znear=znear_m, zfar=zfar_m
        )
        self._cam_node = self._ps.add(self._cam, pose=np.eye(4), name="camera")
        self._r = _Offscreen(k.width_px, k.height_px, fast=fast_framebuffer)
        self._closed = False
        self.target_offset_ned_m: Optional[np.ndarray] = None  # the cloth's translation (moving targets)

    def set_target_offset(self, offset_ned_m) -> None:
        """Move the cloth's mesh rigidly by ``offset_ned_m`` (3,) m from where the scene draped it
        (None: back there). A moving target on a slope is translated, not re-draped."""
        node = next(n for n in self._ps.mesh_nodes if n.name == "target")
        pose = np.eye(4)
        if offset_ned_m is not None:
            pose[:3, 3] = np.asarray(offset_ned_m, float)
        self._ps.set_pose(node, pose)
        self.target_offset_ned_m = None if offset_ned_m is None else pose[:3, 3].copy()

    # -- rendering --
    def _draw(self, pose: np.ndarray, depth: bool, camera_node=None, size=None):
        if self._closed:
            raise RuntimeError("CameraRenderer is closed")
        node = camera_node or self._cam_node
        self._ps.main_camera_node = node
        self._ps.set_pose(node, pose)
        w, h = size or (self.intrinsics.width_px, self.intrinsics.height_px)
        self._r.viewport_width, self._r.viewport_height = w, h
        if self._fast:
            self._r._renderer.read_depth = depth
            color, d = self._r.render(self._ps, flags=self._flags)
        else:
            color, d = self._r.render(self._ps, flags=self._flags)
            d = np.where(d > 0, d, np.inf).astype(np.float64) if depth else None
            color = np.ascontiguousarray(color)
        self._ps.main_camera_node = self._cam_node
        return color, d

    def render(self, pos_ned_m, att_rad, gimbal_rad) -> np.ndarray:
        """(H, W, 3) uint8 RGB view for a UAV position (3,) m NED, attitude (3,) rad
        (roll, pitch, yaw) and ACTUAL gimbal angles (2,) rad (az, el)."""
        color, _ = self._draw(pyrender_camera_pose(pos_ned_m, att_rad, gimbal_rad, self.mount), depth=False)
        return self._apply_effects(color)

    def render_depth(self, pos_ned_m, att_rad, gimbal_rad) -> tuple[np.ndarray, np.ndarray]:
        """(rgb (H, W, 3) uint8, depth (H, W) float64): depth is the camera-frame z_c
        (metres along the optical axis; the thesis's lambda), inf where the sky shows."""
        color, d = self._draw(pyrender_camera_pose(pos_ned_m, att_rad, gimbal_rad, self.mount), depth=True)
        return self._apply_effects(color), d

    def render_top_view(
        self, size_px: int = 800, extent_m: Optional[float] = None, center_ne_m: Optional[tuple[float, float]] = None
    ) -> tuple[np.ndarray, tuple[float, float, float]]:
        """Orthographic map view from above, north up, east right.

        Returns (rgb (size_px, size_px, 3) uint8, (north_center_m, east_center_m,
        metres_per_pixel)); pixel (col, row) is at north = n_c - (row - (size-1)/2) * mpp,
        east = e_c + (col - (size-1)/2) * mpp.
        """
        T = self.scene.terrain
        b = T.bounds_ne_m
        if extent_m is None:
            extent_m = max(b[1] - b[0], b[3] - b[2])
        if center_ne_m is None:
            center_ne_m = (0.5 * (b[0] + b[1]), 0.5 * (b[2] + b[3]))
        top_alt = float(T.heights_m.max()) + 200.0
        cam = pyrender.OrthographicCamera(xmag=extent_m / 2, ymag=extent_m / 2, znear=1.0, zfar=top_alt + 500.0)
        node = self._ps.add(cam, pose=np.eye(4), name="top_view")
        pose = np.eye(4)
        # GL camera axes in NED: x = east, y = north, z = up (looking down).
        pose[:3, :3] = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        pose[:3, 3] = [center_ne_m[0], center_ne_m[1], -top_alt]
        try:
            color, _ = self._draw(pose, depth=False, camera_node=node, size=(size_px, size_px))
        finally:
            self._ps.remove_node(node)
        return color, (float(center_ne_m[0]), float(center_ne_m[1]), extent_m / size_px)

    def set_effects(self, effects: ImageEffects) -> None:
        """Replace the image effects; the noise generator restarts from ``effects.seed``."""
        self.effects = effects
        self._rng = np.random.default_rng(effects.seed)

    def _apply_effects(self, img: np.ndarray) -> np.ndarray:
        e = self.effects
        if not e.active:
            return img
        out = img.astype(np.float32)
        if e.gain != 1.0:
            out *= e.gain
        if e.blur_sigma_px > 0:
            import cv2

            out = cv2.GaussianBlur(out, (0, 0), e.blur_sigma_px)
        if e.noise_sigma > 0:
            out += self._rng.normal(0.0, e.noise_sigma, out.shape).astype(np.float32)
        return np.clip(out + 0.5, 0, 255).astype(np.uint8)

    # -- lifetime --
    def close(self) -> None:
        if not self._closed:
            self._r.delete()
            self._closed = True

    def __enter__(self) -> "CameraRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
