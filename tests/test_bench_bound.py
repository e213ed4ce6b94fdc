"""The premise of ``make bench``'s bound for the rendered-outside figure (benchmarks/bench_goals.py,
``_FreeRecorder``): with it the renderer draws exactly the frames whole that a real recording makes
it draw, and the run gives the same samples as an unrecorded one. A bound whose recorder drew fewer
(or more) whole frames than the real one would bound something else."""

from __future__ import annotations

import pytest

from benchmarks.bench_goals import _FreeRecorder
from sim.config.scenario import load_scenario
from sim.loop import simulate
from sim.output.recording import Recorder
from sim.sensors.camera import CameraRenderer
from sim.world import build

pytestmark = pytest.mark.render


def _fly(scn, recorder, monkeypatch) -> tuple[list[bool], list[dict]]:
    """(each submitted frame's ``whole``, the samples) of ``scn`` flown rendered with ``recorder``."""
    real, wholes = CameraRenderer.submit, []

    def spy(self, pos_ned_m, att_rad, gimbal_rad, whole=True):
        wholes.append(bool(whole))
        return real(self, pos_ned_m, att_rad, gimbal_rad, whole=whole)

    monkeypatch.setattr(CameraRenderer, "submit", spy)
    res = simulate(build(scn, render=True, recorder=recorder))
    monkeypatch.undo()
    return wholes, res.samples


def test_the_free_recorder_has_the_real_recordings_frames_drawn_whole_and_changes_no_sample(tmp_path, monkeypatch):
    scn = load_scenario("thesis_orbit", ["duration_s=12"])
    n = scn.logging.image_every_n
    rec = Recorder(tmp_path / "r.rrd", image_every_n=n, jpeg_quality=scn.logging.jpeg_quality)
    real_wholes, real_samples = _fly(scn, rec, monkeypatch)
    rec.close()
    free_wholes, free_samples = _fly(scn, _FreeRecorder(n), monkeypatch)
    bare_wholes, bare_samples = _fly(scn, None, monkeypatch)

    assert len(real_wholes) == 60  # 12 s at 5 Hz
    assert free_wholes == real_wholes
    assert sum(real_wholes) == len(real_wholes) // n  # every n-th frame is stored, so drawn whole
    assert not any(bare_wholes)  # unrecorded: every frame partial
    assert free_samples == real_samples == bare_samples
