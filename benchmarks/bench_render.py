"""Camera rendering cost: ms per frame on the flat and hilly scenes, 640 x 480 and 320 x 240.

Variants (all pyrender 0.1.45 on Mesa llvmpipe through EGL):
- ``lit+msaa``: pyrender's default lit shading (a sun DirectionalLight) and its
  built-in 4x multisampled framebuffer with colour and depth read-back;
- ``flat+msaa``: ``RenderFlags.FLAT`` (sun baked into vertex colours), same framebuffer;
- ``flat+adapter``: FLAT with sim.sensors.camera's single-sample, colour-only adapter (the default);
- ``flat+adapter+depth``: the same with depth read-back (``render_depth``).

Frames fly along the thesis orbit (60 m altitude, 50 m radius, gimbal on the
target), so every frame has a new pose. The first frame (uploads, shader
compilation) is reported separately. Per-frame figures are medians.
"""

from __future__ import annotations

import time

import numpy as np

from localization.geometry import CameraIntrinsics, look_at_gimbal

VARIANTS = {
    "lit+msaa": dict(shading="lit", fast_framebuffer=False, depth=False),
    "flat+msaa": dict(shading="flat", fast_framebuffer=False, depth=False),
    "flat+adapter": dict(shading="flat", fast_framebuffer=True, depth=False),
    "flat+adapter+depth": dict(shading="flat", fast_framebuffer=True, depth=True),
}
SIZES = {"640x480": CameraIntrinsics(), "320x240": CameraIntrinsics(320, 240, 250.0, 250.0, 160.0, 120.0)}


def _orbit_poses(scene, n: int):
    tgt = scene.target.center_ned_m
    out = []
    for k in range(n):
        a = 2 * np.pi * k / 97.0
        pos = np.array([tgt[0] - 50 * np.cos(a), tgt[1] - 50 * np.sin(a), -60.0])
        att = np.array([np.radians(20.0), np.radians(2.0), a - np.pi / 2])
        out.append((pos, att, look_at_gimbal(tgt, pos, att)[0]))
    return out


def _time_variant(scene, k: CameraIntrinsics, shading: str, fast_framebuffer: bool, depth: bool, frames: int):
    from sim.sensors.camera import CameraRenderer

    poses = _orbit_poses(scene, frames + 3)
    with CameraRenderer(scene, k, shading=shading, fast_framebuffer=fast_framebuffer) as cam:
        draw = cam.render_depth if depth else cam.render
        t0 = time.perf_counter()
        draw(*poses[0])
        first = time.perf_counter() - t0
        for p in poses[1:3]:
            draw(*p)
        per_frame = []
        for p in poses[3:]:
            t0 = time.perf_counter()
            draw(*p)
            per_frame.append(time.perf_counter() - t0)
    # Median: other processes share the 2 cores; spikes are theirs, not the renderer's.
    return first, float(np.median(per_frame))


def run() -> list[tuple[str, float, str]]:
    from sim.scene import load_scene

    rows: list[tuple[str, float, str]] = []
    for name in ("flat_field", "hilly"):
        t0 = time.perf_counter()
        scene = load_scene(name)
        meshes = [scene.terrain_mesh(), scene.target_mesh(), *scene.object_meshes()]
        rows.append((f"{name}: load + build meshes", (time.perf_counter() - t0) * 1e3, "ms"))
        n_tri = sum(len(m.faces) for m in meshes)
        rows.append((f"{name}: triangles", float(n_tri), "count"))
        for size, k in SIZES.items():
            for var, kw in VARIANTS.items():
                frames = 12 if "msaa" in var else 40
                first, per = _time_variant(scene, k, frames=frames, **kw)
                rows.append((f"{name} {size} {var}", per * 1e3, "ms/frame (median)"))
                if size == "640x480" and var == "flat+adapter":
                    rows.append((f"{name} {size} {var}: first frame", first * 1e3, "ms"))
    return rows
