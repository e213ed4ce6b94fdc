"""metrics.json's samples_not_used: the reasons recounted from samples.csv with the csv module."""

import csv
from collections import Counter

import pytest

from sim.output.run_folder import write_outputs


@pytest.mark.parametrize(
    "name, overrides",
    [
        ("thesis_orbit", ("wind.steady.speed_mps=10", "duration_s=20")),  # the tracker keeps losing the cloth
        ("thesis_orbit", ("duration_s=40",)),
        ("crosswind", ("duration_s=90", "localization.wind=estimate", "localization.orbit_weighting=angle")),
    ],
)
def test_reasons_match_the_samples_file(run, tmp_path, name, overrides):
    res, m = run(name, *overrides)
    write_outputs(res, tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "samples.csv")))
    want = Counter()
    for r in rows:
        if r["used"] == "True":
            continue
        want["ray_missed"] += r["ray_status"] != "0"
        want["crosswind_rejected"] += r["crosswind_rejected"] == "True"
        want["gimbal_settling"] += r["gimbal_settling"] == "True"
        want["orbit_thinned"] += r.get("orbit_thinned") == "True"
    assert m["samples_not_used"] == {k: v for k, v in want.items() if v}
    unused = sum(r["used"] != "True" for r in rows)
    assert m["samples_used"] + unused == len(rows) == m["detections"]
    # every detection not used has at least one reason
    assert sum(m["samples_not_used"].values()) >= unused
