"""Results do not change: runs of the shipped scenarios match samples.csv files saved before the
components-by-role refactor (``tests/data/golden/make_golden.py`` made them), value for value.

Columns added since are ignored; every saved column must be present and equal to the printed
precision (the files hold 6 decimals, so equality of the printed text is the test).
"""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

from sim.loop import run_scenario
from sim.output.run_folder import samples_frame
from sim.config.scenario import load_scenario

GOLDEN = Path(__file__).parent / "data" / "golden"
CASES = sorted(GOLDEN.glob("*.csv"))
NAME = re.compile(r"(?P<scn>[a-z_]+)-seed(?P<seed>\d+)-(?P<dur>\d+)s-(?P<cam>rendered|analytic)\.csv")


def _params(path: Path):
    m = NAME.fullmatch(path.name)
    assert m, path.name
    return m["scn"], int(m["seed"]), int(m["dur"]), m["cam"] == "rendered"


@pytest.mark.parametrize(
    "path",
    [pytest.param(p, marks=[pytest.mark.render] if _params(p)[3] else [], id=p.stem) for p in CASES],
)
def test_samples_equal_the_saved_run(path, tmp_path):
    scn_name, seed, dur, render = _params(path)
    scn = load_scenario(scn_name, [f"seed={seed}", f"duration_s={dur}"])
    now = tmp_path / "now.csv"
    samples_frame(run_scenario(scn, render=render)).to_csv(now, index=False, float_format="%.6f")
    want = pd.read_csv(path, dtype=str, keep_default_na=False)
    got = pd.read_csv(now, dtype=str, keep_default_na=False)
    missing = set(want.columns) - set(got.columns)
    assert not missing, f"columns gone: {sorted(missing)}"
    assert len(got) == len(want)
    pd.testing.assert_frame_equal(got[list(want.columns)], want)


def test_there_are_golden_runs_of_both_cameras():
    kinds = {_params(p)[3] for p in CASES}
    assert kinds == {True, False} and len(CASES) >= 6
