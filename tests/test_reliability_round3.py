"""Reliability, round 3 (issue #23): each case fails on the code before its fix."""

from __future__ import annotations

import pandas as pd
import pytest

from sim.cli import main
from sim.config.errors import UavlocInputError


@pytest.mark.parametrize("name", ["true", "est", "true_uav", "true_now"])
def test_an_estimator_name_that_would_overwrite_samples_columns_is_refused(tmp_path, capsys, name):
    out = tmp_path / "x"
    code = main(["run", "thesis_orbit", "--no-render", "--duration", "5", "--out", str(out), "--set",
                 f"estimators=[{{name: '{name}', kind: true_average}}]", "--set", f"mission.center_estimator='{name}'"])
    assert code == 2 and not out.exists()
    err = capsys.readouterr().err
    assert "estimators[0].name" in err and f"{name}_" in err and "choose another name" in err


def test_every_samples_csv_header_is_unique_for_any_accepted_name():
    from sim.ground.sample import EXTRA_COLUMNS, SAMPLE_COLUMNS, columns, estimator_name_problem

    for name in ["true_average", "kalman", "wind", "orbit", "true_uav_x", "est_x", "pixel", "gimbal"]:
        if estimator_name_problem(name) is None:
            cols = columns([name]) + list(EXTRA_COLUMNS)
            assert len(cols) == len(set(cols)), name
    assert len(SAMPLE_COLUMNS) == len(set(SAMPLE_COLUMNS))


def test_a_swept_key_ending_in_error_m_is_a_key_not_a_figure(tmp_path):
    out = tmp_path / "s"
    assert main(["sweep", "thesis_orbit", "--grid", "envelope.orbit_radius_error_m=20,30", "--seeds", "1",
                 "--duration", "5", "--out", str(out), "--quiet"]) == 0
    summary = pd.read_csv(out / "summary.csv")
    assert sorted(summary["envelope.orbit_radius_error_m"]) == [20, 30]


def test_a_sweep_checks_every_points_scene_before_its_first_run(tmp_path, monkeypatch):
    from sim.experiments import sweep

    flown = []
    monkeypatch.setattr(sweep, "run_point", lambda *a, **k: flown.append(a) or {})
    with pytest.raises(UavlocInputError, match=r"scene\.target\.motion: the target leaves the scene"):
        sweep.run_sweep("thesis_orbit", [("scene.target.motion.speed_mps", ["0.5", "5"])], [0], tmp_path / "s",
                        fixed=("scene.target.motion.kind=constant_velocity", "duration_s=200"))
    assert not flown and not (tmp_path / "s").exists()
