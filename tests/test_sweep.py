"""Sweeps: grid parsing, in-process and Dask execution give the same rows, outputs written."""

import pandas as pd
import pytest

from sim.cli import main as cli_main
from sim.config.errors import UavlocInputError
from sim.experiments.sweep import parse_grid, run_sweep, sweep_points


def test_grid_parsing_and_points():
    grid = parse_grid(["wind.steady.speed_mps=0,2.24,5", "telemetry.latency_s=0,0.2"])
    assert grid == [("wind.steady.speed_mps", ["0", "2.24", "5"]), ("telemetry.latency_s", ["0", "0.2"])]
    pts = sweep_points(grid, seeds=[0, 1])
    assert len(pts) == 3 * 2 * 2 and len({p.overrides for p in pts}) == 12
    with pytest.raises(UavlocInputError, match="key.path=v1,v2"):
        parse_grid(["wind.steady.speed_mps"])


def test_sweep_in_process_and_on_dask_agree(tmp_path):
    grid = parse_grid(["wind.steady.speed_mps=0,4"])
    kw = dict(fixed=("duration_s=20",))
    local = run_sweep("thesis_orbit", grid, [3], tmp_path / "local", **kw)
    dask = run_sweep("thesis_orbit", grid, [3], tmp_path / "dask", workers=2, **kw)
    cols = ["wind.steady.speed_mps", "seed", "raw_median_error_m", "true_average_final_error_m"]
    pd.testing.assert_frame_equal(local[cols], dask[cols])
    assert local["raw_median_error_m"].notna().all()
    for f in ("results.csv", "results.parquet", "summary.csv", "errors.png"):
        assert (tmp_path / "local" / f).stat().st_size > 0


def test_bad_grid_key_fails_before_running(tmp_path):
    with pytest.raises(UavlocInputError, match="wind.steady.sped"):
        run_sweep("thesis_orbit", parse_grid(["wind.steady.sped=1,2"]), [0], tmp_path)
    assert cli_main(["sweep", "thesis_orbit", "--grid", "wind.steady.sped=1,2", "--out", str(tmp_path)]) == 2


def test_study_and_sweep_commands_end_to_end(tmp_path, capsys):
    import json

    assert cli_main(["study", "--seeds", "2", "--duration", "20", "--json", "--out", str(tmp_path / "st")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["estimators"]) == {"true_average", "moving_average", "rls", "kalman"}
    assert out["mc_r95_m"] > 0 and out["raw_p95_m"]["without"] > 0
    assert (tmp_path / "st" / "runs.csv").read_text().count("\n") == 1 + 2 * 2
    assert cli_main(["sweep", "ideal", "--grid", "wind.steady.speed_mps=0,3", "--seeds", "1", "--duration", "15",
                     "--out", str(tmp_path / "sw")]) == 0
    table = capsys.readouterr().out
    assert "2 runs" in table and "failed runs: 0" in table
    assert cli_main(["study", "--seeds", "1"]) == 2
