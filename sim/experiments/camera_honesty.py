"""How honest is the analytic camera? Frame-by-frame agreement of its detect / no-detect decision
with the rendered camera + detector, on the SAME poses.

A rendered run is flown closed loop; its camera is wrapped so that every capture also asks the
:class:`~sim.sensors.analytic_camera.AnalyticCamera` that a ``--no-render`` run of the scenario flies,
built by the same function (:func:`sim.world.analytic_camera_of`: target and its motion, size and
corners, detector limits, scene ray casts, mount misalignment, lens), about the frame's true state and
actual gimbal angles. The rendered decision is the scenario's :class:`~sim.ground.detector.ColourDetector`
(colour, morphology, area, border rejection) on the whole rendered image. Both are the camera's
decisions before the ``faults`` wrappers, which act alike on either camera's detections (a gimbal
fault changes the pose, which both see). The probe needs no registration: a rendered-only scenario
(kestrel_2005_map) is flown as it is, its station registering the images, the probe beside it.

Each disagreeing frame is put down to a cause, the first that holds, judged on the frame's geometry:

- ``border``: the cloth's projected outline within ``BORDER_PX`` of the image edge (or behind the
  camera): the border rejection of either camera is decided on a pixel's width;
- ``shape``: its outline within ``SHAPE_MARGIN`` of the detector's aspect-ratio limit, or beyond
  it (a cloth seen at a grazing angle, e.g. on a slope facing away): the rendered cloth is a mesh
  draped on the terrain, the analytic one the polygon of its 4 corners, and a pixel row decides;
- ``min_area``: its projected area under ``AREA_FACTOR`` x the detector's ``min_area_px``, or its
  width under the morphology's kernel + 1 px: a few pixels' rasterisation decides;
- ``occluded``: some of its centre and corners hidden from the camera (the analytic camera needs 3
  of the 5 visible; the image shows what part is left);
- ``shading``: under ``COLOUR_FRACTION`` of the rendered pixels inside the outline pass the
  detector's colour threshold (the cloth's colour shifted by shading, blur or noise);
- ``other``: none of these.

    PYTHONPATH=. .venv/bin/python -m sim.experiments.camera_honesty --duration 60 --seeds 77 78

prints a line per run, the table by scenario (with the disagreements by cause) and the total;
``--json FILE`` writes the counts.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

CAUSES = ("border", "shape", "min_area", "occluded", "shading", "other")
BORDER_PX = 3.0  # outline this close to the edge: "border"
AREA_FACTOR = 2.0  # projected area under this times min_area_px: "min_area"
SHAPE_MARGIN = 0.15  # aspect ratio over (1 - this) times max_aspect_ratio: "shape"
COLOUR_FRACTION = 0.5  # under this share of the outline's pixels red enough: "shading"


def disagreement_cause(analytic, state, gimbal_actual_rad, image, detector_config) -> str:
    """Why the rendered and the analytic decision may differ on this frame (one of :data:`CAUSES`).

    ``analytic``: the probe after its capture of the frame (its cloth where it was then); ``image``:
    the rendered (H, W, 3) uint8 frame; ``detector_config``: the
    :class:`localization.detection.DetectorConfig` both decisions use."""
    import cv2

    from localization.detection import red_mask
    from localization.geometry import R_cam_from_ned, camera_center_ned, project_pose
    from sim.scene.raycast import _moments

    intr = analytic.intrinsics
    gim = np.asarray(gimbal_actual_rad, float)
    att = analytic._att(state)
    p_cc = camera_center_ned(state.pos_ned_m, att, gim, analytic.mount)
    R_ci = R_cam_from_ned(att, gim)
    corners = analytic.corners_ned_m
    proj = project_pose(corners, R_ci, p_cc, intr)
    px = proj.pixel_xy if analytic.distorter is None else analytic.distorter(proj.pixel_xy)
    W, H = intr.width_px, intr.height_px
    if not proj.in_front.all() or not np.isfinite(px).all():
        return "border"
    b = BORDER_PX
    if px[:, 0].min() <= b or px[:, 1].min() <= b or px[:, 0].max() >= W - 1 - b or px[:, 1].max() >= H - 1 - b:
        return "border"
    area, lmin, lmax, _ = _moments(px)
    c = detector_config
    if np.sqrt((lmax + 1.0 / 12.0) / (max(lmin, 0.0) + 1.0 / 12.0)) > (1.0 - SHAPE_MARGIN) * c.max_aspect_ratio:
        return "shape"
    if area < AREA_FACTOR * c.min_area_px or np.sqrt(12.0 * max(lmin, 0.0)) < c.kernel_px + 1:
        return "min_area"
    if analytic.raycaster is not None:
        pts = np.vstack([analytic.target_ned_m, corners])
        if not analytic.raycaster.visible(p_cc[0], pts).all():
            return "occluded"
    inside = np.zeros((H, W), np.uint8)
    cv2.fillPoly(inside, [np.round(px * 16).astype(np.int32)], 255, lineType=cv2.LINE_8, shift=4)
    n = int((inside > 0).sum())
    if n and float((red_mask(image, c)[inside > 0] > 0).mean()) < COLOUR_FRACTION:
        return "shading"
    return "other"


class _Probe:
    """A camera that captures with the rendered one and records both decisions per frame, and for a
    frame where they differ its :func:`disagreement_cause`."""

    def __init__(self, rendered, analytic, detector):
        self.rendered, self.analytic, self.detector = rendered, analytic, detector
        self.rows: list[tuple[float, bool, bool, str]] = []  # (t_s, rendered detected, analytic detected, cause or "")

    def capture(self, t_s, state, gimbal_actual_rad):
        frame = self.rendered.capture(t_s, state, gimbal_actual_rad)
        seen_r = self.detector.detect(frame) is not None
        seen_a = self.analytic.capture(t_s, state, np.array(gimbal_actual_rad, float)).pixel_xy is not None
        cause = ""
        if seen_r != seen_a:
            cause = disagreement_cause(self.analytic, state, gimbal_actual_rad, frame.image, self.detector.config)
        self.rows.append((float(t_s), seen_r, seen_a, cause))
        return frame

    defers_readback = False  # the detector looks at each image at capture

    def start_run(self, stores_image, frames_ahead) -> None:
        pass

    @staticmethod
    def resolve(frame):
        return frame

    def close(self):
        self.rendered.close()

    def __getattr__(self, name):  # anything else the loop asks of the camera
        return getattr(self.rendered, name)


def measure(scenario: str, seed: int, duration_s: float) -> dict:
    """Fly ``scenario`` rendered for ``duration_s`` with ``seed``; the per-frame decision counts, and the
    disagreeing frames by cause (``causes``: :data:`CAUSES` -> frames)."""
    from sim.config.scenario import load_scenario
    from sim.ground.detector import ColourDetector
    from sim.loop import simulate
    from sim.world import N_STREAMS, analytic_camera_of, build, detector_config_of

    scn = load_scenario(scenario, [f"seed={seed}", f"duration_s={duration_s}"])
    c = build(scn, render=True)
    # the pixel noise of a --no-render run (child 1 of the seed); it moves no decision
    rng_pix = np.random.default_rng(np.random.SeedSequence(scn.seed).spawn(N_STREAMS)[1])
    analytic = analytic_camera_of(scn, c.scene, rng_pix, motion=c.target_motion)
    probe = _Probe(c.camera, analytic, ColourDetector.from_config(detector_config_of(scn)))
    res = simulate(dataclasses.replace(c, camera=probe))
    r = np.array([x[1] for x in probe.rows], bool)
    a = np.array([x[2] for x in probe.rows], bool)
    n = len(r)
    return {
        "scenario": scn.name,
        "seed": seed,
        "duration_s": duration_s,
        "frames": n,
        "agree": int((r == a).sum()),
        "both": int((r & a).sum()),
        "neither": int((~r & ~a).sum()),
        "rendered_only": int((r & ~a).sum()),
        "analytic_only": int((~r & a).sum()),
        "agreement": float((r == a).mean()) if n else None,
        "causes": {k: sum(1 for x in probe.rows if x[3] == k) for k in CAUSES},
        "termination": res.termination,
        "disagree": [
            {"t_s": round(x[0], 2), "seen_by": "rendered" if x[1] else "analytic", "cause": x[3]} for x in probe.rows if x[1] != x[2]
        ][:50],
    }


def table(rows: list[dict]) -> str:
    """A Markdown table of :func:`measure` results, a row per scenario (its seeds summed)."""
    by: dict[str, list[dict]] = {}
    for m in rows:
        by.setdefault(m["scenario"], []).append(m)
    out = ["| scenario | seeds | frames | agreement | " + " | ".join(CAUSES) + " |", "|---" * (4 + len(CAUSES)) + "|"]
    for name, ms in by.items():
        n, k = sum(m["frames"] for m in ms), sum(m["agree"] for m in ms)
        causes = [sum(m["causes"][c] for m in ms) for c in CAUSES]
        seeds = " ".join(str(m["seed"]) for m in ms)
        out.append(f"| {name} | {seeds} | {n} | {100 * k / max(n, 1):.1f} % | " + " | ".join(map(str, causes)) + " |")
    return "\n".join(out)


def shipped_scenarios() -> list[str]:
    from sim.config.paths import SCENARIO_DIR

    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m sim.experiments.camera_honesty", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--scenarios", nargs="*", default=None, help="default: every scenarios/*.yaml")
    ap.add_argument("--seeds", nargs="*", type=int, default=[1])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    rows = []
    for name in a.scenarios or shipped_scenarios():
        for seed in a.seeds:
            m = measure(name, seed, a.duration)
            rows.append(m)
            causes = ", ".join(f"{c} {v}" for c, v in m["causes"].items() if v)
            print(
                f"{m['scenario']:>18} seed {seed}: {m['agree']}/{m['frames']} frames agree "
                f"({100 * m['agreement']:.1f} %); both {m['both']}, neither {m['neither']}, rendered only "
                f"{m['rendered_only']}, analytic only {m['analytic_only']}"
                f"{f' ({causes})' if causes else ''}; {m['termination']}",
                flush=True,
            )
    print(table(rows))
    n, k = sum(m["frames"] for m in rows), sum(m["agree"] for m in rows)
    print(f"total: {k}/{n} frames agree ({100 * k / max(n, 1):.2f} %)")
    if a.json is not None:
        a.json.write_text(json.dumps({"runs": rows, "frames": n, "agree": k, "agreement": k / max(n, 1)}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
