"""The analytic camera's detect / no-detect decision against the rendered camera + detector, on the
same poses (sim/experiments/camera_honesty.py; the full measurement is in docs/reliability.md)."""

import pytest

from sim.experiments.camera_honesty import main, measure


@pytest.mark.render
def test_analytic_and_rendered_decisions_agree_on_the_same_frames(capsys):
    m = measure("hilly", seed=1, duration_s=12.0)
    assert m["frames"] == 60 and m["termination"] == "duration"
    assert m["both"] > 40  # the cloth is seen, not an empty agreement
    assert m["agreement"] >= 0.98, m
    assert main(["--scenarios", "ideal", "--duration", "4"]) == 0
    assert "total: 20/20 frames agree" in capsys.readouterr().out
