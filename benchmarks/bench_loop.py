"""Closed loop: real-time factor of thesis_orbit, rendered and --no-render, with a per-stage breakdown."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

DURATION_S = 60.0


def _one(render: bool, record: bool) -> tuple[float, float, dict]:
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario
    from sim.output.recording import Recorder

    scn = load_scenario("thesis_orbit", [f"duration_s={DURATION_S}"])
    with tempfile.TemporaryDirectory() as d:
        rec = Recorder(Path(d) / "r.rrd", image_every_n=scn.logging.image_every_n) if record else None
        t0 = time.perf_counter()
        res = run_scenario(scn, render=render, recorder=rec)
        if rec is not None:
            rec.close()
        wall = time.perf_counter() - t0
    return res.sim_time_s, wall, res.stage_s


def run() -> list[tuple[str, float, str]]:
    rows = []
    for render, record, label in ((False, False, "no-render"), (True, True, "rendered + recording")):
        sim_s, wall, stages = _one(render, record)
        rows.append((f"{label}: real-time factor", sim_s / wall, "sim s / wall s"))
        frames = sim_s * 5.0
        for stage, secs in sorted(stages.items()):
            rows.append((f"{label}: {stage}", 1e3 * secs / sim_s, "ms wall per sim s"))
        other = wall - sum(stages.values())
        rows.append((f"{label}: other (start-up, mission, python)", 1e3 * other / sim_s, "ms wall per sim s"))
        if render:
            rows.append((f"{label}: render per frame", 1e3 * stages.get("render", 0.0) / frames, "ms / frame"))
            rows.append((f"{label}: detection per frame", 1e3 * stages.get("detection", 0.0) / frames, "ms / frame"))
    return rows
