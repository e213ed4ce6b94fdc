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
sun baked into vertex colours by the scene, into a single-sample framebuffer
whose depth is read back only when asked for. The default engine, :class:`_FlatGL`,
draws that with PyOpenGL directly, reproducing pyrender's flat pipeline bit for bit
without importing pyrender (about 1 s of CPU); lit shading and pyrender's 4x
multisampled path go through pyrender (:mod:`sim.sensors.camera_pyrender`).

Each renderer has its own GL context and uploads its own meshes; several may be
alive at once (the EGL display is terminated only when the last one closes).
"""

from __future__ import annotations

import ctypes
import dataclasses
import importlib.util
import os
import re
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from dataclasses import dataclass  # noqa: E402 (after PYOPENGL_PLATFORM is chosen: OpenGL reads it on import)
from typing import Literal, Optional  # noqa: E402 (after PYOPENGL_PLATFORM is chosen: OpenGL reads it on import)

import numpy as np  # noqa: E402 (after PYOPENGL_PLATFORM is chosen: OpenGL reads it on import)
from OpenGL import GL  # noqa: E402 (after PYOPENGL_PLATFORM is chosen: OpenGL reads it on import)

from localization.geometry import (  # noqa: E402 (after PYOPENGL_PLATFORM is chosen: OpenGL reads it on import)
    ZERO_MOUNT,
    CameraIntrinsics,
    MountGeometry,
    R_cam_from_ned,
    camera_center_ned,
)
from sim.scene import MeshData, Scene  # noqa: E402 (after PYOPENGL_PLATFORM is chosen: OpenGL reads it on import)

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


def _linear_depth(z_window: np.ndarray, znear: float, zfar: Optional[float], ortho: bool) -> np.ndarray:
    """Window depth (0..1) -> distance along the viewing axis, m; inf where nothing was drawn."""
    n, f = znear, zfar
    z = z_window.astype(np.float64)
    out = np.full(z.shape, np.inf)
    hit = z < 1.0
    ndc = 2.0 * z[hit] - 1.0
    if ortho:
        out[hit] = 0.5 * (ndc * (f - n) + (f + n))
    elif f is None:
        out[hit] = 2.0 * n / (1.0 - ndc)
    else:
        out[hit] = 2.0 * n * f / (f + n - ndc * (f - n))
    return out


def _merge_face_coloured(name: str, meshes: list[MeshData]) -> MeshData:
    """Untextured meshes -> one mesh with unshared vertices and per-face colours."""
    pos, rgb = [], []
    for m in meshes:
        pos.append(m.positions_ned_m[m.faces.ravel()])
        rgb.append(m.face_rgb if m.face_rgb is not None else m.vertex_rgb[m.faces].mean(axis=1))
    p = np.concatenate(pos).astype(np.float32)
    return MeshData(name, p, np.arange(len(p), dtype=np.uint32).reshape(-1, 3), face_rgb=np.concatenate(rgb).astype(np.float32))


EGL_LIVE = [0]  # live EGL contexts of either engine: the last one to close may terminate the display


def _pyrender_shader_dir() -> Path:
    """pyrender's installed ``shaders/`` folder, found without importing pyrender."""
    spec = importlib.util.find_spec("pyrender")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("pyrender is not installed (its flat shaders are needed): pip install 'pyrender>=0.1.45,<0.2'")
    return Path(list(spec.submodule_search_locations)[0]) / "shaders"


def _shader_text(path: Path, defines: dict) -> str:
    """The shader source as pyrender 0.1.45's ``ShaderProgram._load`` makes it (same text, same program)."""
    text = path.read_text()
    ifdef = re.compile("#ifdef\\s+([a-zA-Z_][a-zA-Z_0-9]*)\\s*$", re.MULTILINE)
    ifndef = re.compile("#ifndef\\s+([a-zA-Z_][a-zA-Z_0-9]*)\\s*$", re.MULTILINE)
    text = re.sub(ifdef, lambda m: "#if 1" if m.group(1) in defines else "#if 0", text)
    text = re.sub(ifndef, lambda m: "#if 0" if m.group(1) in defines else "#if 1", text)
    for name, value in defines.items():
        text = text.replace(name, str(value))
    return text


class _EGLContext:
    """A surfaceless OpenGL 4.1 core context on the first EGL device, made as pyrender's EGL platform makes it."""

    def __init__(self):
        import ctypes

        from OpenGL import EGL, arrays
        from OpenGL._opaque import opaque_pointer_cls

        def egl_func(name, restype):
            address = EGL.eglGetProcAddress(name)
            if address is None:
                return None
            proto = ctypes.CFUNCTYPE(restype)
            return proto(address)

        query = egl_func("eglQueryDevicesEXT", EGL.EGLBoolean)
        platform_display = egl_func("eglGetPlatformDisplayEXT", EGL.EGLDisplay)
        saved_display = os.environ.pop("DISPLAY", None)
        try:
            device = None
            if query is not None:
                n = EGL.EGLint()
                if query(0, None, ctypes.pointer(n)) and n.value >= 1:
                    devices = (opaque_pointer_cls("EGLDeviceEXT") * n.value)()
                    if query(n.value, devices, ctypes.pointer(n)) and n.value >= 1:
                        device = devices[0]
            if device is None:
                self._display = EGL.eglGetDisplay(EGL.EGL_DEFAULT_DISPLAY)
            else:
                self._display = platform_display(0x313F, device, None)  # EGL_PLATFORM_DEVICE_EXT
        finally:
            if saved_display is not None:
                os.environ["DISPLAY"] = saved_display
        major, minor = ctypes.c_long(), ctypes.c_long()
        if not EGL.eglInitialize(self._display, major, minor):
            raise RuntimeError("eglInitialize failed")
        config_attributes = arrays.GLintArray.asArray([
            EGL.EGL_SURFACE_TYPE, EGL.EGL_PBUFFER_BIT, EGL.EGL_BLUE_SIZE, 8, EGL.EGL_RED_SIZE, 8,
            EGL.EGL_GREEN_SIZE, 8, EGL.EGL_DEPTH_SIZE, 24, EGL.EGL_COLOR_BUFFER_TYPE, EGL.EGL_RGB_BUFFER,
            EGL.EGL_RENDERABLE_TYPE, EGL.EGL_OPENGL_BIT, EGL.EGL_CONFORMANT, EGL.EGL_OPENGL_BIT, EGL.EGL_NONE,
        ])  # aligned by hand # fmt: skip
        context_attributes = arrays.GLintArray.asArray([
            EGL.EGL_CONTEXT_MAJOR_VERSION, 4, EGL.EGL_CONTEXT_MINOR_VERSION, 1,
            EGL.EGL_CONTEXT_OPENGL_PROFILE_MASK, EGL.EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT, EGL.EGL_NONE,
        ])  # aligned by hand # fmt: skip
        configs = (EGL.EGLConfig * 1)()
        n_configs = ctypes.c_long()
        if not EGL.eglChooseConfig(self._display, config_attributes, configs, 1, n_configs):
            raise RuntimeError("eglChooseConfig failed")
        if not EGL.eglBindAPI(EGL.EGL_OPENGL_API):
            raise RuntimeError("eglBindAPI(EGL_OPENGL_API) failed")
        self._context = EGL.eglCreateContext(self._display, configs[0], EGL.EGL_NO_CONTEXT, context_attributes)
        if not self._context:
            raise RuntimeError("eglCreateContext failed")
        self._egl = EGL
        EGL_LIVE[0] += 1
        self.make_current()

    def make_current(self) -> None:
        if not self._egl.eglMakeCurrent(self._display, self._egl.EGL_NO_SURFACE, self._egl.EGL_NO_SURFACE, self._context):
            raise RuntimeError("eglMakeCurrent failed")

    def delete(self) -> None:
        if self._context is None:
            return
        EGL = self._egl
        EGL.eglDestroyContext(self._display, self._context)
        self._context = None
        EGL_LIVE[0] -= 1
        if EGL_LIVE[0] == 0:  # eglTerminate ends every context on the display: only the last one
            EGL.eglTerminate(self._display)


class _Draw:
    """One mesh on the GPU: its VAO, index count, program and uniform locations, texture."""

    __slots__ = ("name", "vao", "buffers", "n_indices", "program", "loc", "texture", "matrix", "chunk_boxes")

    def __init__(self, name, vao, buffers, n_indices, program, loc, texture, chunk_boxes=None):
        self.name, self.vao, self.buffers, self.n_indices = name, vao, buffers, n_indices
        self.program, self.loc, self.texture = program, loc, texture
        self.matrix = np.eye(4)  # the node's pose (pyrender's Node.matrix)
        self.chunk_boxes = chunk_boxes  # (centre, half extent) (C, 3) of the boxes of CULL_CHUNK faces, or None


CULL_CHUNK = 32  # faces per culling box (in the mesh's own face order)
CULL_MIN_FACES = 4096  # meshes with fewer faces are drawn whole


def _chunk_boxes(pos: np.ndarray, faces: np.ndarray, chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """(centre (C, 3), half extent (C, 3)) of the bounding box of each run of ``chunk`` faces, in face order."""
    n = faces.shape[0]
    pad = (-n) % chunk
    tri = pos[faces].astype(np.float64)  # (F, 3, 3): the float32 vertices, exactly
    if pad:
        tri = np.concatenate([tri, np.repeat(tri[-1:], pad, axis=0)])
    tri = tri.reshape(-1, chunk * 3, 3)
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


def _visible_runs(boxes: tuple[np.ndarray, np.ndarray], clip_from_model: np.ndarray, chunk: int, n_faces: int, ndc_rect=None):
    """(first faces (R,), face counts (R,)) of the runs, in face order, of chunks whose box may reach the view.

    A chunk is dropped only when its whole box lies outside one plane of a view volume widened
    to |x|, |y|, |z| <= 1.01 w + 1 in clip coordinates (far more than the float32 rounding of the
    GPU's transform; the widened volume holds the true one, where w >= 0): none of its
    triangles can then cover a pixel, so drawing the others, in their order, gives the same
    image and depth as drawing all of them. The box's largest value of a plane's linear
    function is n . centre + |n| . half, attained at one of its corners.

    ``ndc_rect`` (x0, x1, y0, y1) in normalised device coordinates: only that part of the view
    is drawn (a scissored frame, :meth:`_FlatGL.submit`); its sides replace the x and y planes,
    widened by the same 1 in clip coordinates (the caller widens the rectangle by pixels)."""
    centre, half = boxes
    C = clip_from_model
    planes = np.concatenate([1.01 * C[3] - C[:3], 1.01 * C[3] + C[:3]])  # (6, 4): inside where >= 0
    if ndc_rect is not None:
        x0, x1, y0, y1 = ndc_rect
        planes[0], planes[3] = x1 * C[3] - C[0], C[0] - x0 * C[3]
        planes[1], planes[4] = y1 * C[3] - C[1], C[1] - y0 * C[3]
    planes[:, 3] += 1.0
    top = centre @ planes[:, :3].T + half @ np.abs(planes[:, :3]).T + planes[:, 3]  # (C, 6)
    keep = np.flatnonzero((top >= 0.0).all(axis=1))
    if keep.size == 0:
        return keep, keep
    breaks = np.flatnonzero(np.diff(keep) > 1)
    starts = np.concatenate([keep[:1], keep[breaks + 1]])
    ends = np.concatenate([keep[breaks], keep[-1:]]) + 1
    first = starts * chunk
    return first, np.minimum(ends * chunk, n_faces) - first


def _colour_range(m: MeshData, texels: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray, float]:
    """(lo, hi, g_over_r): (3,) 8-bit bounds of every pixel colour a mesh can give through the flat
    shader, and a lower bound of G / R of those colours before rounding. pyrender's flat.frag writes
    texel x vertex colour; each is interpolated within its own range (trilinear filtering blends
    texels of two mipmap levels, barycentric weights are convex), so every channel lies between the
    products of the ranges' ends (widened by 1 for the float32 colours and the 8-bit rounding), and
    G >= a R holds for the interpolated texels (and vertex colours) when it holds for each, so the
    product has G / R >= the product of the two ratios' minima (0 when some colour has G = 0).
    ``texels`` (K, 3) uint8: every texel the GPU samples, all mipmap levels as it built them (their
    rounding can move a ratio); default: the mesh's texture."""
    col = m.face_rgb if m.face_rgb is not None else m.vertex_rgb
    if col is None:
        vlo = vhi = np.ones(3)
        v_ratio = 1.0
    else:
        c = np.asarray(col, np.float32).astype(np.float64).reshape(-1, 3)
        vlo, vhi = c.min(axis=0), c.max(axis=0)
        v_ratio = _min_ratio(c[:, 1], c[:, 0])
    tlo = thi = np.ones(3)
    t_ratio = 1.0
    if m.texture_rgb is not None:
        if texels is None:
            t = np.asarray(m.texture_rgb)
            texels = np.array(t * 255.0, dtype=np.uint8) if np.issubdtype(t.dtype, np.floating) else t.astype(np.uint8)
        tlo, thi, t_ratio = _texel_range(np.asarray(texels)[..., :3].reshape(-1, 3))
    lo = np.floor(255.0 * np.clip(tlo * vlo, 0.0, 1.0)) - 1.0
    hi = np.ceil(255.0 * np.clip(thi * vhi, 0.0, 1.0)) + 1.0
    ratio = v_ratio * t_ratio
    ratio = 0.0 if np.isnan(ratio) else (1.0 - 1e-6) * ratio  # nan: inf x 0 (some colours without red)
    return np.clip(lo, 0.0, 255.0), np.clip(hi, 0.0, 255.0), ratio


def _texel_range(u8: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(lo, hi, min G / R) of 8-bit texels (K, 3) as floats 0..1 (each as ``texel / 255.0``): the values
    the whole array divided by 255 would give, from the histograms of its (R, G) pairs and of B (a
    landscape image has tens of millions of texels, which as floats would take gigabytes)."""
    u8 = np.asarray(u8)
    if u8.dtype != np.uint8:
        t = u8 / 255.0
        return t.min(axis=0), t.max(axis=0), _min_ratio(t[:, 1], t[:, 0])
    import cv2

    img = np.ascontiguousarray(u8.reshape(-1, 1, 3))
    rg = cv2.calcHist([img], [0, 1], None, [256, 256], [0, 256, 0, 256]) > 0  # (R, G) pairs present
    b = np.flatnonzero(cv2.calcHist([img], [2], None, [256], [0, 256]).reshape(-1) > 0)
    r_seen, g_seen = np.flatnonzero(rg.any(axis=1)), np.flatnonzero(rg.any(axis=0))
    lo = np.array([r_seen[0], g_seen[0], b[0]], float) / 255.0
    hi = np.array([r_seen[-1], g_seen[-1], b[-1]], float) / 255.0
    r, g = np.nonzero(rg)
    return lo, hi, _min_ratio(g / 255.0, r / 255.0)


def _min_ratio(num: np.ndarray, den: np.ndarray) -> float:
    """min num / den over the entries with den > 0 (inf for none); 0 when some num is 0 there."""
    ok = den > 0.0
    return float(np.min(num[ok] / den[ok])) if ok.any() else np.inf


def _box_corners(m: MeshData) -> np.ndarray:
    """(8, 4) homogeneous corners of the bounding box of a mesh's vertices (model coordinates)."""
    return _box_corners_of(m.positions_ned_m)


def _box_corners_of(positions_ned_m) -> np.ndarray:
    p = np.asarray(positions_ned_m, np.float32).astype(np.float64).reshape(-1, 3)
    lo, hi = p.min(axis=0), p.max(axis=0)
    return np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


@dataclass(frozen=True)
class _Part:
    """A piece of the scene for the partial frames: its colour range and box; ``draw``: the mesh whose
    pose moves it (the cloth), None for a part that stays where the scene put it."""

    name: str
    rgb_lo: np.ndarray
    rgb_hi: np.ndarray
    g_over_r: float  # G / R of its colours is at least this (before 8-bit rounding)
    corners: np.ndarray
    draw: Optional[object] = None


def projection_matrix(k: CameraIntrinsics, znear_m: float, zfar_m: float, w: int, h: int, ortho=None) -> np.ndarray:
    """(4, 4) OpenGL projection of pyrender's ``IntrinsicsCamera`` (cx = Ox + 0.5, cy = Oy + 0.5) for a
    (w, h) px viewport, or of its ``OrthographicCamera`` for ``ortho`` = (xmag, ymag, znear, zfar)."""
    P = np.zeros((4, 4))
    if ortho is not None:  # pyrender.OrthographicCamera.get_projection_matrix(w, h)
        xmag, ymag, n, f = ortho
        xmag = w / h * ymag
        P[0][0] = 1.0 / xmag
        P[1][1] = 1.0 / ymag
        P[2][2] = 2.0 / (n - f)
        P[2][3] = (f + n) / (n - f)
        P[3][3] = 1.0
        return P
    n, f = znear_m, zfar_m  # pyrender.IntrinsicsCamera.get_projection_matrix(w, h)
    width, height = float(w), float(h)
    cx, cy = k.ox_px + 0.5, k.oy_px + 0.5
    P[0][0] = 2.0 * k.fx_px / width
    P[1][1] = 2.0 * k.fy_px / height
    P[0][2] = 1.0 - 2.0 * cx / width
    P[1][2] = 2.0 * cy / height - 1.0
    P[3][2] = -1.0
    P[2][2] = (f + n) / (n - f)
    P[2][3] = (2 * f * n) / (n - f)
    return P


class _FlatGL:
    """pyrender 0.1.45's ``RenderFlags.FLAT`` forward pass through :class:`_FastRenderer`'s single-sample,
    colour-only framebuffer, drawn with PyOpenGL directly.

    The same shaders (pyrender's ``flat.vert`` / ``flat.frag`` with the defines pyrender gives them),
    the same vertex, index and texture data (float32 positions, texture coordinates and RGBA colours;
    RGB uint8 texture flipped, mipmapped, trilinear, repeating), the same uniforms (``M``, ``V``, ``P``
    as float32 of the float64 matrices pyrender computes) and GL state, and the same draw order
    (opaque meshes farthest pose first, ties in insertion order): the same pixels, bit for bit
    (``tests/test_camera_engine.py``). Without pyrender's per-frame scene bookkeeping, and without
    importing pyrender (trimesh, scipy.spatial, networkx, pyglet: about 1 s of CPU).
    """

    def __init__(self, scene: Scene, intrinsics: CameraIntrinsics, *, znear_m: float, zfar_m: float, cull: bool = True):
        self.cull = cull  # skip runs of CULL_CHUNK faces wholly outside the view volume (same pixels)
        self._ctx = _EGLContext()
        try:
            self._setup(scene, intrinsics, znear_m, zfar_m)
        except BaseException:
            self._ctx.delete()
            raise

    def _setup(self, scene, k, znear_m, zfar_m):
        self._bg = [float(c) for c in scene.config.sky_rgb] + [1.0]
        self._k, self._znear, self._zfar = k, float(znear_m), float(zfar_m)
        self._fbs: dict = {}
        self._programs: dict = {}
        meshes = [scene.terrain_mesh(), scene.target_mesh()]
        objects = scene.object_meshes()
        if objects:
            meshes.append(_merge_face_coloured("objects", objects))
        self._draws = [self._upload(m) for m in meshes]
        self._target = next(d for d in self._draws if d.name == "target")
        # the cloth's vertex data as uploaded (set_target_vertices): its positions, the columns after them
        tm = meshes[1]
        self._target_pos = np.ascontiguousarray(tm.positions_ned_m, np.float32).copy()
        rest = [np.asarray(tm.uv, np.float32)[:, :2]] if tm.uv is not None else []
        if tm.vertex_rgb is not None:
            rest.append(np.concatenate([tm.vertex_rgb, np.ones((tm.vertex_rgb.shape[0], 1), np.float32)], 1).astype(np.float32))
        self._target_rest = np.hstack(rest) if rest else None
        # what the partial frames need (CameraRenderer.enable_partial): each part's colour range and box,
        # every object on its own (they are drawn merged)
        self.sky_rgb_range = (
            np.clip(np.floor(255.0 * np.array(self._bg[:3])) - 1.0, 0.0, 255.0),
            np.clip(np.ceil(255.0 * np.array(self._bg[:3])) + 1.0, 0.0, 255.0),
        )
        self._part_meshes = meshes[:2] + list(objects)
        self._parts: Optional[list[_Part]] = None

    @property
    def parts(self) -> list[_Part]:
        """The scene's pieces with their colour ranges (read from the GPU's mipmaps) and boxes: computed
        when first asked (enable_partial), as a landscape texture takes a second to read back and scan."""
        if self._parts is None:
            self._ctx.make_current()
            texels = {d.name: self._texture_levels(d.texture) for d in self._draws if d.texture is not None}
            self._parts = [
                _Part(m.name, *_colour_range(m, texels.get(m.name)), _box_corners(m), self._target if m.name == "target" else None)
                for m in self._part_meshes
                if len(m.positions_ned_m)
            ]
            self._part_meshes = []
        return self._parts

    # -- uploads (once) --
    def _program(self, textured: bool):
        if textured not in self._programs:
            from OpenGL.GL import shaders

            defines = {"TEXCOORD_0_LOC": 1, "COLOR_0_LOC": 2, "INST_M_LOC": 3} if textured else {"COLOR_0_LOC": 1, "INST_M_LOC": 2}
            defines.update(MAX_DIRECTIONAL_LIGHTS=4, MAX_SPOT_LIGHTS=4, MAX_POINT_LIGHTS=4)
            if textured:
                defines["HAS_BASE_COLOR_TEX"] = 1
            defines["USE_METALLIC_MATERIAL"] = 1
            d = _pyrender_shader_dir()
            vs = shaders.compileShader(_shader_text(d / "flat.vert", defines), GL.GL_VERTEX_SHADER)
            fs = shaders.compileShader(_shader_text(d / "flat.frag", defines), GL.GL_FRAGMENT_SHADER)
            vao = GL.glGenVertexArrays(1)  # pyrender binds an empty VAO while linking (validation)
            GL.glBindVertexArray(vao)
            prog = shaders.compileProgram(vs, fs)
            GL.glBindVertexArray(0)
            names = (
                "M",
                "V",
                "P",
                "cam_pos",
                "material.emissive_factor",
                "material.base_color_factor",
                "material.metallic_factor",
                "material.roughness_factor",
                "material.base_color_texture",
            )
            loc = {n: GL.glGetUniformLocation(prog, n) for n in names}
            self._programs[textured] = (prog, {n: v for n, v in loc.items() if v != -1}, vao)
        return self._programs[textured]

    def _upload(self, m: MeshData) -> _Draw:
        pos, faces, colors = m.positions_ned_m, m.faces, m.vertex_rgb
        if m.face_rgb is not None:  # unshared vertices: expand face colours to corners (as _primitive)
            pos = pos[faces.ravel()].reshape(-1, 3)
            colors = np.repeat(m.face_rgb, 3, axis=0)
            faces = np.arange(pos.shape[0], dtype=np.uint32).reshape(-1, 3)
        pos = np.ascontiguousarray(np.asanyarray(pos.astype(np.float32), dtype=np.float32))
        cols = [pos]
        textured = m.texture_rgb is not None
        if m.uv is not None:
            cols.append(np.ascontiguousarray(np.asanyarray(m.uv, dtype=np.float32))[:, :2])
        if colors is not None:
            col4 = np.concatenate([colors, np.ones((colors.shape[0], 1), np.float32)], 1).astype(np.float32)
            cols.append(col4.astype(np.float32))
        vertex_data = np.ascontiguousarray(np.hstack(cols).flatten().astype(np.float32))
        sizes = [c.shape[1] for c in cols]
        # pyrender keeps indices as float32 and uploads them as uint32
        indices = np.ascontiguousarray(np.asanyarray(faces.astype(np.uint32), dtype=np.float32))
        prog, loc, _ = self._program(textured)
        vao = GL.glGenVertexArrays(1)
        GL.glBindVertexArray(vao)
        vbo, mbo, ebo = (int(b) for b in GL.glGenBuffers(3))
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, vbo)
        GL.glBufferData(GL.GL_ARRAY_BUFFER, 4 * len(vertex_data), vertex_data, GL.GL_STATIC_DRAW)
        stride, offset = 4 * sum(sizes), 0
        for i, sz in enumerate(sizes):
            GL.glVertexAttribPointer(i, sz, GL.GL_FLOAT, GL.GL_FALSE, stride, ctypes.c_void_p(4 * offset))
            GL.glEnableVertexAttribArray(i)
            offset += sz
        pose_data = np.ascontiguousarray(np.eye(4).flatten().astype(np.float32))  # the instance matrix
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, mbo)
        GL.glBufferData(GL.GL_ARRAY_BUFFER, 4 * len(pose_data), pose_data, GL.GL_STATIC_DRAW)
        for i in range(4):
            idx = i + len(sizes)
            GL.glEnableVertexAttribArray(idx)
            GL.glVertexAttribPointer(idx, 4, GL.GL_FLOAT, GL.GL_FALSE, 64, ctypes.c_void_p(16 * i))
            GL.glVertexAttribDivisor(idx, 1)
        GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, ebo)
        GL.glBufferData(GL.GL_ELEMENT_ARRAY_BUFFER, 4 * indices.size, indices.flatten().astype(np.uint32), GL.GL_STATIC_DRAW)
        GL.glBindVertexArray(0)
        tex = self._texture(m.texture_rgb) if textured else None
        boxes = None
        if self.cull and faces.shape[0] >= CULL_MIN_FACES:
            boxes = _chunk_boxes(pos, np.asarray(faces, np.int64), CULL_CHUNK)
        return _Draw(m.name, vao, (vbo, mbo, ebo), int(indices.size), prog, loc, tex, boxes)

    @staticmethod
    def _texture(rgb: np.ndarray) -> int:
        src = np.asarray(rgb)
        if np.issubdtype(src.dtype, np.floating):  # pyrender's format_texture_source
            src = np.array(src * 255.0, dtype=np.uint8)
        else:
            src = src.astype(np.uint8)
        src = src[:, :, (0, 1, 2)]
        tex = GL.glGenTextures(1)
        GL.glBindTexture(GL.GL_TEXTURE_2D, tex)
        data = np.ascontiguousarray(np.flip(src, axis=0).flatten())
        GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_RGB, src.shape[1], src.shape[0], 0, GL.GL_RGB, GL.GL_UNSIGNED_BYTE, data)
        GL.glGenerateMipmap(GL.GL_TEXTURE_2D)
        GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAG_FILTER, GL.GL_LINEAR)
        GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER, GL.GL_LINEAR_MIPMAP_LINEAR)
        GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_S, GL.GL_REPEAT)
        GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_T, GL.GL_REPEAT)
        GL.glTexParameterfv(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_BORDER_COLOR, 255 * np.ones(4).astype(np.uint8))
        GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
        return int(tex)

    @staticmethod
    def _texture_levels(tex: int) -> np.ndarray:
        """(K, 3) uint8: the texels of every mipmap level of texture ``tex``, read back as the GPU built them."""
        GL.glBindTexture(GL.GL_TEXTURE_2D, tex)
        out, level = [], 0
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        while True:
            w = int(GL.glGetTexLevelParameteriv(GL.GL_TEXTURE_2D, level, GL.GL_TEXTURE_WIDTH))
            h = int(GL.glGetTexLevelParameteriv(GL.GL_TEXTURE_2D, level, GL.GL_TEXTURE_HEIGHT))
            if w == 0 or h == 0:
                break
            buf = GL.glGetTexImage(GL.GL_TEXTURE_2D, level, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
            out.append(np.frombuffer(buf, np.uint8).reshape(-1, 3))
            if w == 1 and h == 1:
                break
            level += 1
        GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
        return np.concatenate(out)

    def _framebuffer(self, w: int, h: int) -> int:
        fb = self._fbs.get((w, h))
        if fb is None:
            cb, db = GL.glGenRenderbuffers(2)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, cb)
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_RGBA8, w, h)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, db)
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT24, w, h)
            fb = int(GL.glGenFramebuffers(1))
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fb)
            GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, cb)
            GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, db)
            self._fbs[(w, h)] = fb
        return fb

    # -- per frame --
    def set_target_pose(self, pose: np.ndarray) -> None:
        self._target.matrix = np.asanyarray(pose)

    def set_target_vertices(self, positions_ned_m: np.ndarray) -> None:
        """The cloth's vertex positions (V, 3) float32, model coordinates (a re-draped moving cloth):
        uploaded when they change, with its box for the partial frames."""
        pos = np.ascontiguousarray(positions_ned_m, np.float32)
        if np.array_equal(pos, self._target_pos):
            return
        d = self._target
        self._ctx.make_current()
        cols = [pos] + ([self._target_rest] if self._target_rest is not None else [])
        data = np.ascontiguousarray(np.hstack(cols).flatten().astype(np.float32))
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, d.buffers[0])
        GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, 4 * len(data), data)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
        self._target_pos = pos.copy()
        box = _box_corners_of(pos)
        if self._parts is not None:
            self._parts = [dataclasses.replace(p, corners=box) if p.name == "target" else p for p in self._parts]
        else:
            self._part_meshes = [dataclasses.replace(m, positions_ned_m=pos) if m.name == "target" else m for m in self._part_meshes]

    def draw(self, pose: np.ndarray, depth: bool, ortho=None, size=None):
        """(colour (H, W, 3) uint8, depth (H, W) float64 or None) for camera pose (4, 4) (GL axes in NED);
        ``ortho``: (xmag, ymag, znear, zfar) of an orthographic view of ``size`` (w, h) px."""
        self.submit(pose, ortho, size)
        return self.read(depth)

    def submit(self, pose: np.ndarray, ortho=None, size=None, rect=None) -> None:
        """Issue the draw calls and flush: llvmpipe's threads rasterise while the caller goes on.
        The frame stays in the framebuffer until :meth:`read` (the next submit overwrites it).

        ``rect`` (x, y, w, h) window pixels (GL's, from the bottom-left): draw only those pixels
        (a scissor; every pixel inside it is the whole frame's, bit for bit: the viewport, the
        matrices and the triangles that reach it are the same) and read back only them; an empty
        rectangle draws nothing."""
        w, h = size or (self._k.width_px, self._k.height_px)
        if rect is not None and (rect[2] <= 0 or rect[3] <= 0):
            self._submitted = (None, w, h, ortho, rect)
            return
        self._ctx.make_current()
        fb = self._framebuffer(w, h)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fb)
        GL.glViewport(0, 0, w, h)
        ndc_rect = None
        if rect is not None:
            GL.glEnable(GL.GL_SCISSOR_TEST)
            GL.glScissor(*rect)
            rx, ry, rw, rh = rect  # the culling rectangle: the scissor widened by 2 px
            ndc_rect = (2.0 * (rx - 2) / w - 1.0, 2.0 * (rx + rw + 2) / w - 1.0, 2.0 * (ry - 2) / h - 1.0, 2.0 * (ry + rh + 2) / h - 1.0)
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glDepthMask(GL.GL_TRUE)
        GL.glDepthFunc(GL.GL_LESS)
        GL.glDepthRange(0.0, 1.0)
        GL.glClearColor(*self._bg)
        GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)
        GL.glEnable(GL.GL_MULTISAMPLE)
        cam_pose = np.dot(np.asanyarray(pose), np.eye(4))  # pyrender's Scene.get_pose of a root node
        V = np.linalg.inv(cam_pose)
        P = projection_matrix(self._k, self._znear, self._zfar, w, h, ortho)
        cam_loc = cam_pose[:3, 3]
        # pyrender's draw order: opaque meshes, farthest node position first (stable sort)
        order = sorted(self._draws, key=lambda d: -np.linalg.norm(np.dot(d.matrix, np.eye(4))[:3, 3] - cam_loc))
        for d in order:
            loc = d.loc
            GL.glUseProgram(d.program)
            GL.glUniformMatrix4fv(loc["V"], 1, GL.GL_TRUE, V.astype(np.float32))
            GL.glUniformMatrix4fv(loc["P"], 1, GL.GL_TRUE, P.astype(np.float32))
            if "cam_pos" in loc:
                GL.glUniform3fv(loc["cam_pos"], 1, cam_loc.astype(np.float32))
            M = np.dot(d.matrix, np.eye(4))
            GL.glUniformMatrix4fv(loc["M"], 1, GL.GL_TRUE, M.astype(np.float32))
            GL.glBindVertexArray(d.vao)
            if d.texture is not None:
                GL.glActiveTexture(GL.GL_TEXTURE0)
                GL.glBindTexture(GL.GL_TEXTURE_2D, d.texture)
                if "material.base_color_texture" in loc:
                    GL.glUniform1i(loc["material.base_color_texture"], 0)
            self._material_uniforms(loc)
            GL.glEnable(GL.GL_BLEND)
            GL.glBlendFunc(GL.GL_ONE, GL.GL_ZERO)
            GL.glPolygonMode(GL.GL_FRONT_AND_BACK, GL.GL_FILL)
            GL.glEnable(GL.GL_CULL_FACE)
            GL.glCullFace(GL.GL_BACK)
            GL.glDisable(GL.GL_PROGRAM_POINT_SIZE)
            if d.chunk_boxes is None:
                GL.glDrawElementsInstanced(GL.GL_TRIANGLES, d.n_indices, GL.GL_UNSIGNED_INT, ctypes.c_void_p(0), 1)
            else:
                self._draw_runs(*_visible_runs(d.chunk_boxes, P @ V @ M, CULL_CHUNK, d.n_indices // 3, ndc_rect))
            GL.glBindVertexArray(0)
        GL.glUseProgram(0)
        if rect is not None:
            GL.glDisable(GL.GL_SCISSOR_TEST)
        GL.glFlush()
        self._submitted = (fb, w, h, ortho, rect)

    def read(self, depth: bool = False):
        """(colour, depth or None) of the last submitted frame (waits for the rasteriser). A frame
        submitted with a ``rect`` is black outside it (and has no depth)."""
        fb, w, h, ortho, rect = self._submitted
        if rect is not None:
            if depth:
                raise ValueError("a frame drawn in a rectangle has no depth read-back")
            color = np.zeros((h, w, 3), np.uint8)
            rx, ry, rw, rh = rect
            if rw > 0 and rh > 0:
                self._ctx.make_current()
                GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, fb)
                GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
                buf = GL.glReadPixels(rx, ry, rw, rh, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
                color[h - ry - rh : h - ry, rx : rx + rw] = np.frombuffer(buf, dtype=np.uint8).reshape(rh, rw, 3)[::-1]
            return color, None
        self._ctx.make_current()
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, fb)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        buf = GL.glReadPixels(0, 0, w, h, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
        color = np.frombuffer(buf, dtype=np.uint8).reshape(h, w, 3)[::-1].copy()
        d = None
        if depth:
            buf = GL.glReadPixels(0, 0, w, h, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT)
            zn, zf = (ortho[2], ortho[3]) if ortho is not None else (self._znear, self._zfar)
            d = _linear_depth(np.frombuffer(buf, dtype=np.float32).reshape(h, w)[::-1], zn, zf, ortho is not None)
        return color, d

    @staticmethod
    def _draw_runs(first: np.ndarray, count: np.ndarray) -> None:
        """Draw runs (first face, face count) of the bound VAO's triangles, in order: one glMultiDrawElements,
        specified as the same sequence of glDrawElements calls."""
        if first.size == 0:
            return
        counts = np.ascontiguousarray(3 * count, dtype=np.int32)
        offsets = np.ascontiguousarray(12 * first, dtype=np.uintp)  # bytes into the index buffer: 3 uint32 per face
        GL.glMultiDrawElements(
            GL.GL_TRIANGLES, counts, GL.GL_UNSIGNED_INT, (ctypes.c_void_p * offsets.size).from_buffer(offsets), int(offsets.size)
        )

    @staticmethod
    def _material_uniforms(loc) -> None:
        # pyrender's MetallicRoughnessMaterial(baseColorFactor=1, metallicFactor=0, roughnessFactor=1)
        if "material.emissive_factor" in loc:
            GL.glUniform3fv(loc["material.emissive_factor"], 1, np.zeros(3, np.float32))
        if "material.base_color_factor" in loc:
            GL.glUniform4fv(loc["material.base_color_factor"], 1, np.ones(4, np.float32))
        if "material.metallic_factor" in loc:
            GL.glUniform1f(loc["material.metallic_factor"], 0.0)
        if "material.roughness_factor" in loc:
            GL.glUniform1f(loc["material.roughness_factor"], 1.0)

    def close(self) -> None:
        self._ctx.delete()


class CameraRenderer:
    """The gimbal camera over a scene, rendering (H, W, 3) uint8 RGB images.

    ``shading``: ``"flat"`` (default, unlit, sun baked in by the scene) or
    ``"lit"`` (pyrender's default lit shading plus a sun light; for comparison).
    ``fast_framebuffer``: the single-sample, colour-only framebuffer (default) or
    pyrender's own 4x multisampled path. ``engine``: ``"auto"`` draws flat, single-sample
    frames with :class:`_FlatGL` (no pyrender import, the same pixels) and everything else
    with pyrender (:mod:`sim.sensors.camera_pyrender`); ``"pyrender"`` forces pyrender.
    Use as a context manager or call :meth:`close`.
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
        engine: Literal["auto", "gl", "pyrender"] = "auto",
    ):
        if engine not in ("auto", "gl", "pyrender"):
            raise ValueError(f"engine must be 'auto', 'gl' or 'pyrender', got {engine!r}")
        flat_fast = shading == "flat" and fast_framebuffer
        if engine == "gl" and not flat_fast:
            raise ValueError("engine='gl' draws flat shading into the single-sample framebuffer only")
        self.scene = scene
        self.intrinsics = intrinsics
        self.mount = mount
        self.effects = effects
        self._rng = np.random.default_rng(effects.seed)
        self._closed = True
        if engine == "pyrender" or not flat_fast:
            from sim.sensors.camera_pyrender import PyrenderEngine

            self._engine = PyrenderEngine(
                scene, intrinsics, shading=shading, fast_framebuffer=fast_framebuffer, znear_m=znear_m, zfar_m=zfar_m
            )
        else:
            self._engine = _FlatGL(scene, intrinsics, znear_m=znear_m, zfar_m=zfar_m)
        self.engine = "pyrender" if engine == "pyrender" or not flat_fast else "gl"
        self._tickets = 0  # submit(): the last ticket issued, the one still in the framebuffer, finished images
        self._pending: Optional[int] = None
        self._done: dict[int, np.ndarray] = {}
        self._closed = False
        self.target_offset_ned_m: Optional[np.ndarray] = None  # the cloth's translation (moving targets)
        self._red_parts: Optional[list] = None  # enable_partial(): the parts that can show the detector's colours
        self._regions: dict[int, tuple[int, int, int, int]] = {}  # partial tickets: their drawn rectangle
        self._within: dict[int, tuple[int, int, int, int]] = {}  # whole tickets: the rectangle a partial one would draw

    # -- partial frames: only the pixels the detector can use --
    def enable_partial(self, can_pass, margin_px: int = 2) -> bool:
        """Let :meth:`submit` (``whole=False``) draw only where the scene can show a colour the
        detector's threshold accepts. ``can_pass(lo, hi)``: can a colour of that 8-bit RGB box pass
        (:func:`localization.detection.colours_can_pass`); ``margin_px``: how far beyond the pixels
        of such colours the detector's result can depend on the image (its morphology's reach).

        Only the projected bounding boxes of the meshes whose colour range (:func:`_colour_range`)
        can pass are drawn (the cloth, red distractors), widened by ``margin_px`` + 2; the rest of
        the frame is black. Inside, every pixel is the whole frame's; outside, no pixel of the
        whole frame is in the detector's mask, nor is black; so the mask, and the detection, are
        the whole frame's. Returns False (whole frames only) for pyrender's engine, or when the sky,
        the terrain or black itself could pass."""
        eng = self._engine
        self._red_parts = None
        if not isinstance(eng, _FlatGL):
            return False
        if can_pass(np.zeros(3), np.zeros(3), 0.0) or can_pass(*eng.sky_rgb_range, 0.0):
            return False
        red = [p for p in eng.parts if can_pass(p.rgb_lo, p.rgb_hi, p.g_over_r)]
        if any(p.name == "terrain" for p in red):
            return False
        self._red_parts = red
        self._partial_margin_px = int(margin_px) + 2
        return True

    @property
    def partial_enabled(self) -> bool:
        return self._red_parts is not None

    def partial_rect(self, pose: np.ndarray) -> Optional[tuple[int, int, int, int]]:
        """(x, y, w, h) GL window pixels (from the bottom-left) holding the projection of every part
        that can show the detector's colours, widened by the margin (the detector's reach plus 2 px: the
        float32 transform and pixel-centre coverage are far inside that); (0, 0, 0, 0) when none is in
        view; None (the whole frame) when
        a part's box reaches behind the camera or the rectangle is the whole frame."""
        eng = self._engine
        W, H = eng._k.width_px, eng._k.height_px
        PV = projection_matrix(eng._k, eng._znear, eng._zfar, W, H) @ np.linalg.inv(pose)
        xs, ys = [], []
        for part in self._red_parts:
            C = PV if part.draw is None else PV @ part.draw.matrix
            clip = part.corners @ C.T
            w = clip[:, 3]
            if not (np.all(w > 1e-6) and np.all(np.isfinite(clip))):
                return None
            xs.append(clip[:, 0] / w)
            ys.append(clip[:, 1] / w)
        if not xs:
            return 0, 0, 0, 0
        x, y = (np.concatenate(xs) + 1.0) * (0.5 * W), (np.concatenate(ys) + 1.0) * (0.5 * H)
        m = self._partial_margin_px
        x0, x1 = max(int(np.floor(x.min())) - m, 0), min(int(np.ceil(x.max())) + m, W)
        y0, y1 = max(int(np.floor(y.min())) - m, 0), min(int(np.ceil(y.max())) + m, H)
        if x1 <= x0 or y1 <= y0:
            return 0, 0, 0, 0
        if (x0, y0, x1, y1) == (0, 0, W, H):
            return None
        return x0, y0, x1 - x0, y1 - y0

    def set_target_offset(self, offset_ned_m) -> None:
        """Move the cloth by ``offset_ned_m`` (3,) m from where the scene draped it (None: back there):
        its mesh node posed at the offset, its vertices draped again on the terrain at the new north/east
        (:meth:`sim.scene.scene.Scene.target_mesh`), so on a slope the moving cloth lies on the ground as
        the static one does. On flat ground the vertices stay the static ones (nothing is uploaded)."""
        pose = np.eye(4)
        if offset_ned_m is not None:
            pose[:3, 3] = np.asarray(offset_ned_m, float)
        self._engine.set_target_pose(pose)
        self._engine.set_target_vertices(self.scene.target_mesh(None if offset_ned_m is None else pose[:3, 3]).positions_ned_m)
        self.target_offset_ned_m = None if offset_ned_m is None else pose[:3, 3].copy()

    # -- rendering --
    def _draw(self, pose: np.ndarray, depth: bool, ortho=None, size=None):
        if self._closed:
            raise RuntimeError("CameraRenderer is closed")
        self._finish_pending()  # a submitted frame is read back (in order) before the framebuffer is reused
        return self._engine.draw(pose, depth, ortho, size)

    def render(self, pos_ned_m, att_rad, gimbal_rad) -> np.ndarray:
        """(H, W, 3) uint8 RGB view for a UAV position (3,) m NED, attitude (3,) rad
        (roll, pitch, yaw) and ACTUAL gimbal angles (2,) rad (az, el)."""
        color, _ = self._draw(pyrender_camera_pose(pos_ned_m, att_rad, gimbal_rad, self.mount), depth=False)
        return self._apply_effects(color)

    def submit(self, pos_ned_m, att_rad, gimbal_rad, whole: bool = True) -> int:
        """Start rendering the view :meth:`render` would return; a ticket for :meth:`result`.

        With the flat GL engine the draw calls are issued and the rasteriser's threads work
        while the caller goes on; :meth:`result` waits for them and reads the image back. Frames
        are finished in submission order (a new submit first reads back any unread frame, so the
        image effects' noise stream is drawn frame by frame exactly as with :meth:`render`).
        ``whole=False`` (after :meth:`enable_partial`, without image effects): only the part of the
        frame where the detector can find its colours is drawn, the rest is black."""
        if self._closed:
            raise RuntimeError("CameraRenderer is closed")
        self._finish_pending()
        self._tickets += 1
        pose = pyrender_camera_pose(pos_ned_m, att_rad, gimbal_rad, self.mount)
        if isinstance(self._engine, _FlatGL):
            rect = None
            if self._red_parts is not None and not self.effects.active:
                rect = self.partial_rect(pose)
            self._engine.submit(pose, rect=None if whole else rect)
            if rect is not None:  # in image pixels (rows from the top), for black_outside() and mask_within()
                x, y, w, h = rect
                H = self._engine._k.height_px
                (self._within if whole else self._regions)[self._tickets] = (x, H - y - h, x + w, H - y)
            self._pending = self._tickets
        else:
            self._done[self._tickets] = self._apply_effects(self._engine.draw(pose, False)[0])
        return self._tickets

    def result(self, ticket: int) -> np.ndarray:
        """The (H, W, 3) uint8 image of a :meth:`submit` ticket (each ticket once; taking one forgets
        the images of older tickets never taken, e.g. of frames the video link dropped)."""
        if ticket == self._pending:
            self._finish_pending()
        try:
            img = self._done.pop(ticket)
        except KeyError:
            raise KeyError(f"no image for render ticket {ticket} (already taken, or never submitted)") from None
        for old in [k for k in self._done if k < ticket]:  # frames taken in order: older ones were dropped
            del self._done[old]
        for old in [k for k in self._regions if k < ticket]:
            del self._regions[old]
        for old in [k for k in self._within if k < ticket]:
            del self._within[old]
        return img

    def black_outside(self, ticket: int) -> Optional[tuple[int, int, int, int]]:
        """(x0, y0, x1, y1) image pixels outside which the image of a partial ``ticket`` is black (drawn
        only there; (0, 0, 0, 0): nothing drawn), None for a whole frame. Ask before :meth:`result`."""
        return self._regions.pop(ticket, None)

    def mask_within(self, ticket: int) -> Optional[tuple[int, int, int, int]]:
        """(x0, y0, x1, y1) image pixels outside which no pixel of a whole ``ticket`` (submitted with
        partial frames enabled, without image effects) passes the detector's colour threshold: the
        rectangle its partial frame would have been drawn in (:meth:`enable_partial`'s bound); None
        otherwise. Ask before :meth:`result`."""
        return self._within.pop(ticket, None)

    def _finish_pending(self) -> None:
        if self._pending is not None:
            ticket, self._pending = self._pending, None
            self._done[ticket] = self._apply_effects(self._engine.read(False)[0])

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
        pose = np.eye(4)
        # GL camera axes in NED: x = east, y = north, z = up (looking down).
        pose[:3, :3] = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        pose[:3, 3] = [center_ne_m[0], center_ne_m[1], -top_alt]
        ortho = (extent_m / 2, extent_m / 2, 1.0, top_alt + 500.0)
        color, _ = self._draw(pose, depth=False, ortho=ortho, size=(size_px, size_px))
        return color, (float(center_ne_m[0]), float(center_ne_m[1]), extent_m / size_px)

    def set_effects(self, effects: ImageEffects) -> None:
        """Replace the image effects; the noise generator restarts from ``effects.seed``."""
        self._finish_pending()  # a submitted frame keeps the effects it was submitted with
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
            self._closed = True
            self._engine.close()

    def __enter__(self) -> "CameraRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
