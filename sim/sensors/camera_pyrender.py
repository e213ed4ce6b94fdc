"""The pyrender path of :class:`sim.sensors.camera.CameraRenderer` (imported only when used).

``shading="lit"``, ``fast_framebuffer=False`` and ``engine="pyrender"`` draw through pyrender 0.1.45:
importing it (trimesh, scipy.spatial, networkx, pyglet) costs about 1 s of CPU, which the
default flat engine in :mod:`sim.sensors.camera` avoids. The flat engine reproduces
this module's ``shading="flat"`` + ``fast_framebuffer=True`` images bit for bit
(``tests/test_camera_engine.py``).
"""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402 (after PYOPENGL_PLATFORM is chosen: OpenGL reads it on import)
import pyrender  # noqa: E402 (after PYOPENGL_PLATFORM is chosen: OpenGL reads it on import)
from OpenGL import GL  # noqa: E402 (after PYOPENGL_PLATFORM is chosen: OpenGL reads it on import)

from sim.scene import MeshData, Scene  # noqa: E402 (after PYOPENGL_PLATFORM is chosen: OpenGL reads it on import)
from sim.sensors import camera as _camera  # noqa: E402 (after PYOPENGL_PLATFORM is chosen: OpenGL reads it on import)
from sim.sensors.camera import _linear_depth, _merge_face_coloured  # noqa: E402 (after PYOPENGL_PLATFORM is chosen: OpenGL reads it on import)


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
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT24, self.viewport_width, self.viewport_height)
            self._main_fb = GL.glGenFramebuffers(1)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
            GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, self._main_cb)
            GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, self._main_db)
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
            cam = scene.main_camera_node.camera
            depth = _linear_depth(
                np.frombuffer(buf, dtype=np.float32).reshape(h, w)[::-1], cam.znear, cam.zfar, isinstance(cam, pyrender.OrthographicCamera)
            )
        return color, depth


class _Offscreen(pyrender.OffscreenRenderer):
    """OffscreenRenderer with the :class:`_FastRenderer` (``fast``) and a delete that is safe
    with several renderers alive: pyrender's EGL platform calls ``eglTerminate`` on the
    display all contexts share, which kills every other renderer (of either engine: the count is
    :data:`sim.sensors.camera.EGL_LIVE`); here only the last one does."""

    def __init__(self, width: int, height: int, fast: bool = True):
        self._fast = fast
        super().__init__(width, height)

    def _create(self):
        super()._create()
        if self._fast:
            # pyrender's Renderer holds no GL objects until it first draws: swap it.
            self._renderer = _FastRenderer(self.viewport_width, self.viewport_height)
        _camera.EGL_LIVE[0] += 1

    def delete(self):
        if self._platform is None:
            return
        plat = self._platform
        if _camera.EGL_LIVE[0] > 1 and hasattr(plat, "_egl_context"):
            from OpenGL.EGL import eglDestroyContext

            def _destroy_only():
                if plat._egl_context is not None:
                    eglDestroyContext(plat._egl_display, plat._egl_context)
                    plat._egl_context = None

            plat.delete_context = _destroy_only
        try:
            super().delete()
        finally:
            _camera.EGL_LIVE[0] -= 1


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
            source=m.texture_rgb,
            source_channels="RGB",
            sampler=pyrender.Sampler(magFilter=GL.GL_LINEAR, minFilter=GL.GL_LINEAR_MIPMAP_LINEAR),
        )
        material_kw["baseColorTexture"] = tex
    material = pyrender.MetallicRoughnessMaterial(**material_kw)
    col4 = None
    if colors is not None:
        col4 = np.concatenate([colors, np.ones((colors.shape[0], 1), np.float32)], 1).astype(np.float32)
    return pyrender.Primitive(
        positions=pos.astype(np.float32),
        indices=faces.astype(np.uint32),
        normals=normals,
        color_0=col4,
        texcoord_0=m.uv,
        material=material,
    )


class _InsertionOrderedSet(dict):
    """The set operations pyrender's Scene uses on its mesh nodes, iterating in insertion order.

    pyrender draws opaque meshes farthest node first and keeps the nodes in a ``set``, whose
    order (by object address) breaks ties: the terrain, the objects and the cloth all sit at
    the origin, and where two surfaces meet at exactly the same depth (an object's edge on the
    ground) the first one drawn wins. Insertion order makes that deterministic and is the
    order :class:`sim.sensors.camera._FlatGL` draws in."""

    def add(self, node) -> None:
        self[node] = None

    def remove(self, node) -> None:
        del self[node]


def build_pyrender_scene(scene: Scene, lit: bool = False) -> pyrender.Scene:
    """A pyrender.Scene (NED world) holding the terrain, the target and the objects."""
    sky = list(scene.config.sky_rgb) + [1.0]
    ps = pyrender.Scene(bg_color=sky, ambient_light=[0.35, 0.35, 0.35])
    ps._mesh_nodes = _InsertionOrderedSet()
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


class PyrenderEngine:
    """The drawing engine of a :class:`sim.sensors.camera.CameraRenderer` through pyrender."""

    def __init__(self, scene: Scene, intrinsics, *, shading: str, fast_framebuffer: bool, znear_m: float, zfar_m: float):
        k = intrinsics
        self._flags = pyrender.RenderFlags.FLAT if shading == "flat" else pyrender.RenderFlags.NONE
        self._fast = fast_framebuffer
        self._lit = shading == "lit"
        self._ps = build_pyrender_scene(scene, lit=self._lit)
        self._target_mesh = scene.target_mesh()  # the cloth as uploaded (set_target_vertices)
        self._cam = pyrender.IntrinsicsCamera(fx=k.fx_px, fy=k.fy_px, cx=k.ox_px + 0.5, cy=k.oy_px + 0.5, znear=znear_m, zfar=zfar_m)
        self._cam_node = self._ps.add(self._cam, pose=np.eye(4), name="camera")
        self._size = (k.width_px, k.height_px)
        self._r = _Offscreen(k.width_px, k.height_px, fast=fast_framebuffer)

    def set_target_pose(self, pose: np.ndarray) -> None:
        node = next(n for n in self._ps.mesh_nodes if n.name == "target")
        self._ps.set_pose(node, pose)

    def set_target_vertices(self, positions_ned_m: np.ndarray) -> None:
        """The cloth's vertex positions (V, 3) float32 (a re-draped moving cloth): its node replaced when
        they change (pyrender uploads a primitive once), the nodes after it re-added behind it so that
        the insertion order, which breaks draw-order ties, stays terrain, cloth, objects."""
        pos = np.ascontiguousarray(positions_ned_m, np.float32)
        if np.array_equal(pos, self._target_mesh.positions_ned_m):
            return
        import dataclasses

        self._target_mesh = m = dataclasses.replace(self._target_mesh, positions_ned_m=pos.copy())
        nodes = list(self._ps.mesh_nodes)
        i = next(k for k, n in enumerate(nodes) if n.name == "target")
        pose = nodes[i].matrix
        after = [(n, n.matrix) for n in nodes[i + 1 :]]
        for n in nodes[i:]:
            self._ps.remove_node(n)
        self._ps.add(pyrender.Mesh([_primitive(m, self._lit)]), name="target", pose=pose)
        for n, mat in after:
            self._ps.add_node(n)
            self._ps.set_pose(n, mat)

    def draw(self, pose: np.ndarray, depth: bool, ortho=None, size=None):
        """(colour (H, W, 3) uint8, depth or None) from camera pose (4, 4); ``ortho``:
        (xmag, ymag, znear, zfar) for an orthographic view of ``size`` (w, h) px."""
        node = None
        if ortho is not None:
            xmag, ymag, zn, zf = ortho
            node = self._ps.add(pyrender.OrthographicCamera(xmag=xmag, ymag=ymag, znear=zn, zfar=zf), pose=np.eye(4), name="top_view")
        try:
            return self._draw(pose, depth, node, size)
        finally:
            if node is not None:
                self._ps.remove_node(node)

    def _draw(self, pose, depth, camera_node, size):
        node = camera_node or self._cam_node
        self._ps.main_camera_node = node
        self._ps.set_pose(node, pose)
        w, h = size or self._size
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

    def close(self) -> None:
        self._r.delete()
