"""Camera rendering cost: ms per frame on the flat, hilly and farmland scenes, 640 x 480 and 320 x 240;
and, with ``python -m benchmarks.bench_render --threads``, rendered runs per minute against
Mesa's ``LP_NUM_THREADS`` and the number of processes (``threads()``).
``python -m benchmarks.bench_render --scenes farmland,hilly --variants "gl|gl, partial" --sizes 640x480``
measures a part of the table (scene names comma-separated, variants ``|``-separated).

Variants (Mesa llvmpipe through EGL):
- ``lit+msaa``: pyrender 0.1.45's default lit shading (a sun DirectionalLight) and its
  built-in 4x multisampled framebuffer with colour and depth read-back;
- ``flat+msaa``: ``RenderFlags.FLAT`` (sun baked into vertex colours), same framebuffer;
- ``flat+adapter``: FLAT through pyrender with sim.sensors.camera_pyrender's single-sample,
  colour-only adapter (``engine="pyrender"``; the default before the flat GL engine);
- ``gl``: the default, sim.sensors.camera's flat GL engine (the same pixels as ``flat+adapter``,
  no pyrender, terrain chunks outside the view skipped);
- ``gl, no culling``: the same drawing every terrain face;
- ``gl+depth``: the default with depth read-back (``render_depth``);
- ``gl, partial``: a frame the recording does not store (``camera.partial_frames``): only the
  projected boxes of the meshes that can show the detector's colours are drawn.

Per frame: wall (median), CPU of the whole process (all of llvmpipe's threads) and of the
calling thread alone (means). Frames fly along the thesis orbit (60 m altitude, 50 m radius,
gimbal on the target), so every frame has a new pose. The first frame (uploads, shader
compilation) is reported separately.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from localization.geometry import CameraIntrinsics, look_at_gimbal

VARIANTS = {
    "lit+msaa": dict(shading="lit", fast_framebuffer=False, depth=False),
    "flat+msaa": dict(shading="flat", fast_framebuffer=False, depth=False),
    "flat+adapter": dict(shading="flat", fast_framebuffer=True, depth=False, engine="pyrender"),
    "gl": dict(shading="flat", fast_framebuffer=True, depth=False),
    "gl, no culling": dict(shading="flat", fast_framebuffer=True, depth=False, cull=False),
    "gl+depth": dict(shading="flat", fast_framebuffer=True, depth=True),
    "gl, partial": dict(shading="flat", fast_framebuffer=True, depth=False, partial=True),
}
SIZES = {"640x480": CameraIntrinsics(), "320x240": CameraIntrinsics(320, 240, 250.0, 250.0, 160.0, 120.0)}
ROOT = Path(__file__).resolve().parents[1]


def _orbit_poses(scene, n: int):
    tgt = scene.target.center_ned_m
    out = []
    for k in range(n):
        a = 2 * np.pi * k / 97.0
        pos = np.array([tgt[0] - 50 * np.cos(a), tgt[1] - 50 * np.sin(a), -60.0])
        att = np.array([np.radians(20.0), np.radians(2.0), a - np.pi / 2])
        out.append((pos, att, look_at_gimbal(tgt, pos, att)[0]))
    return out


def _time_variant(
    scene,
    k: CameraIntrinsics,
    shading: str,
    fast_framebuffer: bool,
    depth: bool,
    frames: int,
    engine: str = "auto",
    cull: bool = True,
    partial: bool = False,
):
    from localization.detection import DetectorConfig, colours_can_pass
    from sim.sensors.camera import CameraRenderer

    poses = _orbit_poses(scene, frames + 3)
    with CameraRenderer(scene, k, shading=shading, fast_framebuffer=fast_framebuffer, engine=engine) as cam:
        if not cull:
            for d in cam._engine._draws:
                d.chunk_boxes = None
        draw = cam.render_depth if depth else cam.render
        if partial:
            cfg = DetectorConfig()
            assert cam.enable_partial(lambda lo, hi, q: colours_can_pass(lo, hi, cfg, q), cfg.kernel_px)

            def draw(*pose):
                return cam.result(cam.submit(*pose, whole=False))

        t0 = time.perf_counter()
        draw(*poses[0])
        first = time.perf_counter() - t0
        for p in poses[1:3]:
            draw(*p)
        per_frame = []
        c0, th0 = time.process_time(), time.thread_time()
        for p in poses[3:]:
            t0 = time.perf_counter()
            draw(*p)
            per_frame.append(time.perf_counter() - t0)
        cpu = (time.process_time() - c0) / frames
        cpu_main = (time.thread_time() - th0) / frames
    # Median: other processes share the 2 cores; spikes are theirs, not the renderer's.
    return first, float(np.median(per_frame)), cpu, cpu_main


SCENES = ("flat_field", "hilly", "farmland")


def run(scenes=SCENES, variants=tuple(VARIANTS), sizes=tuple(SIZES)) -> list[tuple[str, float, str]]:
    from sim.scene import load_scene
    from sim.sensors.camera import CameraRenderer

    rows: list[tuple[str, float, str]] = []
    for name in scenes:
        t0 = time.perf_counter()
        scene = load_scene(name)
        meshes = [scene.terrain_mesh(), scene.target_mesh(), *scene.object_meshes()]
        rows.append((f"{name}: load + build meshes", (time.perf_counter() - t0) * 1e3, "ms"))
        n_tri = sum(len(m.faces) for m in meshes)
        rows.append((f"{name}: triangles", float(n_tri), "count"))
        t0 = time.perf_counter()
        CameraRenderer(scene).close()
        rows.append((f"{name}: renderer start (context, uploads)", (time.perf_counter() - t0) * 1e3, "ms"))
        for size in sizes:
            k = SIZES[size]
            for var in variants:
                kw = VARIANTS[var]
                frames = 12 if "msaa" in var else 40
                first, per, cpu, cpu_main = _time_variant(scene, k, frames=frames, **kw)
                rows.append((f"{name} {size} {var}", per * 1e3, "ms/frame wall (median)"))
                rows.append((f"{name} {size} {var}: CPU", cpu * 1e3, "ms/frame, all threads"))
                rows.append((f"{name} {size} {var}: CPU, calling thread", cpu_main * 1e3, "ms/frame"))
                if size == "640x480" and var in ("flat+adapter", "gl"):
                    rows.append((f"{name} {size} {var}: first frame", first * 1e3, "ms"))
    return rows


# -- rendered runs per minute: LP_NUM_THREADS x processes --
RUN = "import sys; from sim.cli import main; sys.argv[0] = 'uavloc'; sys.exit(main())"
THREAD_CASES = (  # (label, LP_NUM_THREADS or None for Mesa's default, processes at once)
    ("1 process, default threads", None, 1),
    ("1 process, LP_NUM_THREADS=0", "0", 1),
    ("1 process, LP_NUM_THREADS=1", "1", 1),
    ("1 process, LP_NUM_THREADS=2", "2", 1),
    ("2 processes, LP_NUM_THREADS=0", "0", 2),
    ("2 processes, LP_NUM_THREADS=1", "1", 2),
    ("2 processes, default threads", None, 2),
)


def _runs_per_minute(lp: str | None, procs: int, duration_s: float, out: Path, tag: str) -> float:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("LP_NUM_THREADS", None)
    if lp is not None:
        env["LP_NUM_THREADS"] = lp
    cmd = [sys.executable, "-c", RUN, "run", "thesis_orbit", "--duration", str(duration_s), "--no-plots", "--quiet"]
    t0 = time.perf_counter()
    ps = [
        subprocess.Popen(cmd + ["--out", str(out / f"{tag}-{i}")], cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for i in range(procs)
    ]
    if any(p.wait() != 0 for p in ps):
        raise RuntimeError(f"a rendered run failed ({tag})")
    return 60.0 * procs / (time.perf_counter() - t0)


def threads(duration_s: float = 40.0, repeat: int = 2) -> list[tuple[str, float, str]]:
    """Whole ``uavloc run thesis_orbit`` commands (rendered, recording, no plots) per minute of wall
    time, each case ``repeat`` times, interleaved; medians."""
    import tempfile

    got: dict[str, list[float]] = {c[0]: [] for c in THREAD_CASES}
    with tempfile.TemporaryDirectory() as d:
        for r in range(repeat):
            for i, (label, lp, procs) in enumerate(THREAD_CASES):
                got[label].append(_runs_per_minute(lp, procs, duration_s, Path(d), f"r{r}c{i}"))
    return [(label, statistics.median(v), f"rendered {duration_s:.0f} s runs per minute") for label, v in got.items()]


def _option(name: str, default):
    if name in sys.argv:
        return sys.argv[sys.argv.index(name) + 1]
    return default


if __name__ == "__main__":
    if "--threads" in sys.argv:
        rows = threads()
    else:
        rows = run(
            tuple(_option("--scenes", ",".join(SCENES)).split(",")),
            tuple(_option("--variants", "|".join(VARIANTS)).split("|")),
            tuple(_option("--sizes", ",".join(SIZES)).split(",")),
        )
    w = max(len(r[0]) for r in rows)
    for fig, val, unit in rows:
        print(f"{fig:<{w}}  {val:>10.4g}  {unit}")
