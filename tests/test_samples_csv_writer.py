"""samples.csv without pandas: byte for byte pandas' to_csv(float_format="%.6f"); metrics as before."""

import math

import pytest

from sim.config.scenario import load_scenario
from sim.loop import run_scenario
from sim.output.run_folder import samples_frame, write_samples_csv

pytest.importorskip("pandas")


@pytest.mark.parametrize(
    "name,overrides",
    [
        ("thesis_orbit", ["seed=1", "duration_s=20"]),
        ("thesis_orbit", ["seed=2", "duration_s=20", "localization.wind=estimate"]),
        ("hilly", ["seed=1", "duration_s=15", "localization.ground=terrain"]),
        ("thesis_orbit", ["seed=1", "duration_s=0.5"]),  # no samples: the header only
    ],
)
def test_csv_writer_matches_pandas(tmp_path, name, overrides):
    res = run_scenario(load_scenario(name, overrides), render=False)
    samples_frame(res).to_csv(tmp_path / "pandas.csv", index=False, float_format="%.6f")
    write_samples_csv(res, tmp_path / "csv.csv")
    assert (tmp_path / "csv.csv").read_bytes() == (tmp_path / "pandas.csv").read_bytes()


def test_csv_writer_dtypes_like_pandas(tmp_path):
    class R:  # a result with awkward columns: missing ints and bools, None, strings, NaN
        estimator_names = []
        samples = [
            {"t_s": 1, "used": True, "ray_status": 0, "x": None, "s": "a,b"},
            {"t_s": 2.5, "used": math.nan, "ray_status": None, "x": math.nan, "s": "c"},
        ]

    import sim.harness.sample as S

    cols = S.SAMPLE_COLUMNS
    R.samples = [{c: r.get(c, 0.25) for c in cols} | r for r in R.samples]
    samples_frame(R).to_csv(tmp_path / "pandas.csv", index=False, float_format="%.6f")
    write_samples_csv(R, tmp_path / "csv.csv")
    assert (tmp_path / "csv.csv").read_text() == (tmp_path / "pandas.csv").read_text()


def test_the_metrics_median_is_numpys():
    import numpy as np

    from sim.output.run_folder import _median

    rng = np.random.default_rng(3)
    for n in range(1, 60):
        x = rng.normal(size=n) * rng.uniform(0.1, 100.0)
        assert _median(x) == np.median(x)  # to the bit: the same middle values, the same mean
