"""`uavloc snapshot SCENE --out DIR`: the camera view and a top view of a scene, as PNGs.

The UAV pose defaults to the thesis geometry: 50 m south of the target at
60 m altitude, flying west in a 20 deg right bank (a clockwise orbit), with the
gimbal pointed at the target unless ``--az-deg/--el-deg`` are given.

``--map`` also writes ``map.png``: the same area on the scene's georeferenced map
(the orthophoto of another day, ``sim.scene.map``; made once per scene and cached,
which takes a few seconds the first time).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sim.cli.common import out_path
from typing import Optional

import numpy as np

from localization.geometry import CameraIntrinsics, geolocate, look_at_gimbal, project


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "snapshot",
        help="render the camera view and a top view of a scene to PNG files",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scene", help="scene YAML path or a name from scenes/ (e.g. flat_field, hilly)")
    p.add_argument(
        "--out", type=out_path, default=None, help="output folder (created; default: a new folder runs/snapshot-<scene>-<date>-<time>)"
    )
    p.add_argument("--north", type=float, default=None, help="UAV north, m (default: target - 50)")
    p.add_argument("--east", type=float, default=None, help="UAV east, m (default: target's)")
    p.add_argument("--altitude", type=float, default=60.0, help="UAV altitude above the NED origin, m")
    p.add_argument("--roll-deg", type=float, default=20.0, help="UAV roll, deg (default 20)")
    p.add_argument("--pitch-deg", type=float, default=0.0, help="UAV pitch, deg (default 0)")
    p.add_argument("--yaw-deg", type=float, default=270.0, help="UAV yaw (heading), deg (default 270)")
    p.add_argument("--az-deg", type=float, default=None, help="gimbal azimuth (default: look at the target)")
    p.add_argument("--el-deg", type=float, default=None, help="gimbal elevation (default: look at the target)")
    p.add_argument("--width", type=int, default=640, help="image width, px (default 640)")
    p.add_argument("--height", type=int, default=480, help="image height, px (default 480)")
    p.add_argument("--fx", type=float, default=None, help="focal length, px (default 500 * width / 640)")
    p.add_argument("--top-extent", type=float, default=300.0, help="side of the top view, m")
    p.add_argument("--top-size", type=int, default=700, help="side of the top view's map, px")
    p.add_argument("--shading", choices=("flat", "lit"), default="flat", help="flat: the scene's colours as they are; lit: with a sun")
    p.add_argument("--palette", action="store_true", help="write 256-colour PNGs (small files, e.g. for docs)")
    p.add_argument("--map", action="store_true", help="also write map.png: the same area on the scene's map (sim.scene.map)")
    p.set_defaults(func=_main)


def snapshot(
    scene,
    pos_ned_m,
    att_rad,
    gimbal_rad,
    out_dir: Path,
    intrinsics: CameraIntrinsics = CameraIntrinsics(),
    top_extent_m: float = 300.0,
    top_size_px: int = 700,
    shading: str = "flat",
    palette: bool = False,
    with_map: bool = False,
) -> dict:
    """Render and write ``camera.png`` and ``top.png`` (and with ``with_map`` ``map.png``) into out_dir;
    returns paths and facts."""
    import cv2

    from sim.sensors.camera import CameraRenderer

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    pos = np.asarray(pos_ned_m, float)
    att = np.asarray(att_rad, float)
    gim = np.asarray(gimbal_rad, float)
    tgt = scene.target.center_ned_m
    with CameraRenderer(scene, intrinsics, shading=shading) as cam:
        img = cam.render(pos, att, gim)
        center = 0.5 * (pos[:2] + tgt[:2])
        top, (nc, ec, mpp) = cam.render_top_view(top_size_px, top_extent_m, (float(center[0]), float(center[1])))
    cam_path = out_dir / "camera.png"
    cv2.imwrite(str(cam_path), np.ascontiguousarray(img[..., ::-1]))
    if palette:
        _to_palette(cam_path)
    proj = project(tgt, pos, att, gim, intrinsics)
    top_path = out_dir / "top.png"
    _write_top_view(top_path, scene, top, nc, ec, mpp, pos, att, gim, intrinsics)
    if palette:
        _to_palette(top_path)
    out = {
        "camera_png": cam_path,
        "top_png": top_path,
        "target_pixel_xy": proj.pixel_xy[0],
        "target_in_image": bool(proj.in_image[0]),
    }
    if with_map:
        map_path = out_dir / "map.png"
        _write_map_view(map_path, scene, scene.map(), nc, ec, 0.5 * top.shape[0] * mpp, top_size_px)
        if palette:
            _to_palette(map_path)
        out["map_png"] = map_path
    return out


def _write_map_view(path, scene, geomap, nc: float, ec: float, half: float, size_px: int) -> None:
    """The square ``2 half`` m around (nc, ec) on ``geomap`` (its true georeference), as a figure like top.png."""
    import cv2

    # map pixel centres of the window's edges, and an affine resampling of the window onto size_px
    x0, y0 = geomap.ne_to_pixel(nc + half, ec - half, true=True)
    x1, y1 = geomap.ne_to_pixel(nc - half, ec + half, true=True)
    s = (x1 - x0) / size_px
    M = np.array([[s, 0.0, x0 - 0.5 + 0.5 * s], [0.0, (y1 - y0) / size_px, y0 - 0.5 + 0.5 * (y1 - y0) / size_px]])
    win = cv2.warpAffine(
        np.asarray(geomap.image_rgb), M, (size_px, size_px), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=(255, 255, 255)
    )
    fig, ax = _square_axes(win, nc, ec, half, scene.target.center_ned_m, "target (not on the map)")
    _save_square(fig, ax, nc, ec, half, f"{scene.name}: the map ({geomap.gsd_m:g} m/px, another day)", path)


def _square_axes(image, nc: float, ec: float, half: float, target_ned_m, target_label: str):
    """(figure, axes) of ``image`` over the square ``2 half`` m around (nc, ec) (east across, north up),
    the target marked: the frame top.png and map.png share."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 6.0), dpi=100)
    ax.imshow(image, extent=(ec - half, ec + half, nc - half, nc + half), origin="upper", interpolation="bilinear")
    ax.plot(target_ned_m[1], target_ned_m[0], "o", mfc="none", mec="red", ms=12, mew=1.5, label=target_label, zorder=3)  # over contours
    return fig, ax


def _save_square(fig, ax, nc: float, ec: float, half: float, title: str, path) -> None:
    """Limits, labels, title and legend of a :func:`_square_axes` figure, written to ``path`` and closed."""
    import matplotlib.pyplot as plt

    ax.set_xlim(ec - half, ec + half)
    ax.set_ylim(nc - half, nc + half)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _to_palette(path: Path) -> None:
    """Rewrite a PNG with a 256-colour octree palette (keeps rare colours such as the cloth's)."""
    from PIL import Image

    im = Image.open(path).convert("RGB")
    im.quantize(colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE).save(path, optimize=True)


def _write_top_view(path, scene, top, nc, ec, mpp, pos, att, gim, k: CameraIntrinsics) -> None:
    size = top.shape[0]
    half = 0.5 * size * mpp
    fig, ax = _square_axes(top, nc, ec, half, scene.target.center_ned_m, "target")
    T = scene.terrain
    if not T.is_flat:
        ee, nn = np.meshgrid(T.east_m, T.north_m)
        cs = ax.contour(ee, nn, T.heights_m, levels=10, colors="white", linewidths=0.6, alpha=0.7)
        ax.clabel(cs, fontsize=6, fmt="%.0f m")
    # Camera footprint on the target's ground plane (sky rays dropped).
    w, h = k.width_px - 1, k.height_px - 1
    s = np.linspace(0, 1, 25)
    border = np.concatenate(
        [
            np.column_stack([s * w, 0 * s]),
            np.column_stack([w + 0 * s, s * h]),
            np.column_stack([(1 - s) * w, h + 0 * s]),
            np.column_stack([0 * s, (1 - s) * h]),
        ]
    )
    g = geolocate(border, pos, att, gim, k, ground_down_m=scene.target.ground_down_m)
    # Rays that miss the ground, or meet it far away, are cut at r_max horizontally.
    r_max = 2.0 * half
    ray = g.unscaled_ned_m - g.camera_ned_m
    ray_h = np.maximum(np.hypot(ray[:, 0], ray[:, 1]), 1e-9)
    cut = g.camera_ned_m[:, :2] + ray[:, :2] * (r_max / ray_h)[:, None]
    hit = g.target_ned_m[:, :2]
    far = ~g.valid | (np.hypot(hit[:, 0] - pos[0], hit[:, 1] - pos[1]) > r_max)
    pts = np.where(far[:, None], cut, hit)
    ax.fill(pts[:, 1], pts[:, 0], fc="yellow", ec="yellow", alpha=0.18, lw=1.0, label="camera footprint")
    ax.plot(pos[1], pos[0], "o", color="cyan", ms=7, label="UAV (arrow: heading)")
    hd = np.array([np.cos(att[2]), np.sin(att[2])]) * 0.1 * 2 * half
    ax.annotate("", xy=(pos[1] + hd[1], pos[0] + hd[0]), xytext=(pos[1], pos[0]), arrowprops=dict(arrowstyle="->", color="cyan", lw=1.5))
    _save_square(fig, ax, nc, ec, half, f"{scene.name}: top view, UAV at {-pos[2]:.0f} m altitude", path)


def _main(args) -> int:
    import math

    from sim.output.outdir import check_out_dir
    from sim.config.errors import UavlocInputError
    from sim.scene import load_scene

    for opt, v, lo, hi in (("--width", args.width, 1, 4096), ("--height", args.height, 1, 4096), ("--top-size", args.top_size, 16, 4096)):
        if not lo <= v <= hi:
            raise UavlocInputError(f"{opt} must be in {lo}..{hi} px, got {v}")
    for opt in ("north", "east", "altitude", "roll_deg", "pitch_deg", "yaw_deg", "az_deg", "el_deg", "fx", "top_extent"):
        v = getattr(args, opt)
        if v is not None and not math.isfinite(v):
            raise UavlocInputError(f"--{opt.replace('_', '-')} must be a finite number, got {v}")
    if not 0 < args.top_extent <= 100_000:
        raise UavlocInputError(f"--top-extent must be in (0, 100000] m, got {args.top_extent}")
    if args.fx is not None and not 0 < args.fx <= 100_000:
        raise UavlocInputError(f"--fx must be in (0, 100000] px, got {args.fx}")
    if not -90 <= args.pitch_deg <= 90:
        raise UavlocInputError(f"--pitch-deg must be in -90..90, got {args.pitch_deg}")
    if args.out is None:
        from sim.output.outdir import command_out_dir

        args.out = command_out_dir("snapshot", Path(args.scene).stem)
    check_out_dir(args.out)
    scene = load_scene(args.scene)
    tgt = scene.target.center_ned_m
    north = tgt[0] - 50.0 if args.north is None else args.north
    east = tgt[1] if args.east is None else args.east
    pos = np.array([north, east, -args.altitude])
    ground = float(scene.ground_down_m(north, east))
    if pos[2] >= ground:
        raise UavlocInputError(f"--altitude {args.altitude} m is at or below the ground ({-ground:.1f} m) there")
    att = np.radians([args.roll_deg, args.pitch_deg, args.yaw_deg])
    aim = look_at_gimbal(tgt, pos, att)[0]
    gim = np.array(
        [
            aim[0] if args.az_deg is None else np.radians(args.az_deg),
            aim[1] if args.el_deg is None else np.radians(args.el_deg),
        ]
    )
    fx = 500.0 * args.width / 640.0 if args.fx is None else args.fx
    k = CameraIntrinsics(args.width, args.height, fx, fx, args.width / 2.0, args.height / 2.0)
    res = snapshot(scene, pos, att, gim, args.out, k, args.top_extent, args.top_size, args.shading, args.palette, args.map)
    px = res["target_pixel_xy"]
    where = f"pixel ({px[0]:.1f}, {px[1]:.1f})" if res["target_in_image"] else "outside the image"
    print(f"camera view: {res['camera_png']}")
    print(f"top view:    {res['top_png']}")
    if "map_png" in res:
        print(f"map:         {res['map_png']}")
    print(f"gimbal az {np.degrees(gim[0]):.1f} deg, el {np.degrees(gim[1]):.1f} deg; target at {where}")
    return 0


def main(argv: Optional[list[str]] = None) -> int:  # pragma: no cover - convenience
    from sim.cli import main as cli_main

    return cli_main(["snapshot", *(argv or [])])
