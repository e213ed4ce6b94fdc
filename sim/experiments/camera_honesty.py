"""How honest is the analytic camera? Frame-by-frame agreement of its detect / no-detect decision
with the rendered camera + detector, on the SAME poses.

A rendered run is flown closed loop; its camera is wrapped so that every capture also asks an
:class:`~sim.sensors.analytic_camera.AnalyticCamera` built exactly as :func:`sim.world.build` builds
it (target, size, corners, detector limits, scene ray casts) about the frame's true state and actual
gimbal angles. The rendered decision is the scenario's :class:`~sim.ground.detector.ColourDetector`
(colour, morphology, area, border rejection) on the whole rendered image.

    PYTHONPATH=. .venv/bin/python -m sim.experiments.camera_honesty --duration 60 --seeds 1 2

prints a table per scenario and the total, and ``--json FILE`` writes the counts.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np


class _Probe:
    """A camera that captures with the rendered one and records both decisions per frame."""

    def __init__(self, rendered, analytic, detector):
        self.rendered, self.analytic, self.detector = rendered, analytic, detector
        self.rows: list[tuple[float, bool, bool]] = []  # (t_s, rendered detected, analytic detected)

    def capture(self, t_s, state, gimbal_actual_rad):
        frame = self.rendered.capture(t_s, state, gimbal_actual_rad)
        seen_r = self.detector.detect(frame) is not None
        seen_a = self.analytic.capture(t_s, state, np.array(gimbal_actual_rad, float)).pixel_xy is not None
        self.rows.append((float(t_s), seen_r, seen_a))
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
    """Fly ``scenario`` rendered for ``duration_s`` with ``seed``; the per-frame decision counts."""
    from sim.config.scenario import load_scenario
    from sim.ground.detector import ColourDetector
    from sim.loop import simulate
    from sim.scene.raycast import SceneRaycaster
    from sim.sensors.analytic_camera import AnalyticCamera
    from sim.world import build, detector_config_of, intrinsics_of, mount_of, target_size_of

    scn = load_scenario(scenario, [f"seed={seed}", f"duration_s={duration_s}"])
    c = build(scn, render=True)
    scene = c.scene
    analytic = AnalyticCamera(
        np.asarray(scene.target.center_ned_m, float),
        target_size_of(scn, scene),
        intrinsics_of(scn),
        mount_of(scn),
        0.0,
        np.random.default_rng(0),
        corners_ned_m=scene.target.corners_ned_m,
        detector_config=detector_config_of(scn).detection,
        raycaster=SceneRaycaster(scene),
    )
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
        "termination": res.termination,
        "disagree_t_s": [round(x[0], 2) for x in probe.rows if x[1] != x[2]][:50],
    }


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
            print(
                f"{m['scenario']:>18} seed {seed}: {m['agree']}/{m['frames']} frames agree "
                f"({100 * m['agreement']:.1f} %); both {m['both']}, neither {m['neither']}, rendered only "
                f"{m['rendered_only']}, analytic only {m['analytic_only']}; {m['termination']}",
                flush=True,
            )
    n, k = sum(m["frames"] for m in rows), sum(m["agree"] for m in rows)
    print(f"total: {k}/{n} frames agree ({100 * k / max(n, 1):.2f} %)")
    if a.json is not None:
        a.json.write_text(json.dumps({"runs": rows, "frames": n, "agree": k, "agreement": k / max(n, 1)}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
