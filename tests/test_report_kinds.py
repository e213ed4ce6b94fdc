"""`uavloc report` tells each folder kind by the files that define it; the sweep's errors.png keeps its labels inside.

The folders are made by the commands themselves, with tiny settings (one or two seeds, seconds-long flights,
analytic camera): every kind is reported from the outputs its command wrote.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest

from sim import cli
from sim.config.errors import UavlocInputError
from sim.output import report

DURATION = "5"
LONG_KEY = "telemetry.attitude.static_deg.noise_sigma"  # the README sweep's second key, which clipped


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("kinds")
    d = {k: root / k for k in ("run", "sweep", "study", "compare", "budget")}
    assert cli.main(["run", "ideal", "--no-render", "--duration", DURATION, "--no-plots", "--out", str(d["run"]), "--quiet"]) == 0
    assert (
        cli.main(
            [
                "sweep",
                "thesis_orbit",
                "--grid",
                "wind.steady.speed_mps=0,3",
                "--grid",
                f"{LONG_KEY}=0,3",
                "--seeds",
                "1",
                "--duration",
                DURATION,
                "--out",
                str(d["sweep"]),
                "--quiet",
            ]
        )
        == 0
    )
    assert cli.main(["study", "--seeds", "2", "--duration", DURATION, "--json", "--out", str(d["study"])]) == 0
    assert (
        cli.main(
            [
                "compare",
                "--seeds",
                "1",
                "--duration",
                DURATION,
                "--rows",
                "thesis_orbit",
                "--methods",
                "thesis",
                "--no-all",
                "--out",
                str(d["compare"]),
            ]
        )
        == 0
    )
    assert cli.main(["budget", "thesis_orbit", "--seeds", "1", "--duration", DURATION, "--sources", "gps", "--out", str(d["budget"])]) == 0
    return d


def test_the_commands_write_the_defining_files(folders):
    """What folder_kind keys on is what the commands write (a change there must show up here)."""
    has = lambda k, names: {n for n in names if (folders[k] / n).is_file()}  # noqa: E731 (a local shorthand)
    assert has("run", report.RUN_FILES) == set(report.RUN_FILES)
    assert has("sweep", (*report.SWEEP_RESULTS, *report.SWEEP_MARKERS)) == {*report.SWEEP_RESULTS, *report.SWEEP_MARKERS}
    assert (folders["study"] / report.STUDY_FILE).is_file()
    assert has("compare", report.COMPARE_FILES) == set(report.COMPARE_FILES)
    assert has("budget", report.BUDGET_FILES) == set(report.BUDGET_FILES)
    # runs.csv is shared by three commands: it cannot tell a kind on its own
    assert all((folders[k] / "runs.csv").is_file() for k in ("study", "compare", "budget"))


@pytest.mark.parametrize("kind", ["run", "sweep", "study"])
def test_supported_kinds_are_reported_as_themselves(folders, kind, tmp_path, capsys):
    assert report.folder_kind(folders[kind]) == kind
    out = tmp_path / "r.html"
    assert cli.main(["report", str(folders[kind]), "--out", str(out), "--no-screenshot"]) == 0
    assert f"{kind} report: {out}" in capsys.readouterr().out
    assert f"<h1>uavloc {kind} report: " in out.read_text()


@pytest.mark.parametrize(
    "kind, sections",
    [("compare", ["table", "figure", "cells", "runs"]), ("budget", ["table", "figure", "runs"])],
)
def test_compare_and_budget_folders_are_reported_from_their_own_outputs(folders, kind, sections, tmp_path, capsys):
    before = sorted(p.name for p in folders[kind].iterdir())
    assert report.folder_kind(folders[kind]) == kind
    out = tmp_path / "r.html"
    assert cli.main(["report", str(folders[kind]), "--out", str(out)]) == 0
    assert f"{kind} report: {out}" in capsys.readouterr().out
    text = out.read_text()
    assert f"<h1>uavloc {kind} report: " in text
    for sid in sections:
        assert f'<section id="{sid}">' in text, sid
    runs = pd.read_csv(folders[kind] / "runs.csv")
    assert f"{len(runs)} runs (runs.csv)" in text
    assert sorted(p.name for p in folders[kind].iterdir()) == before  # --out elsewhere: the folder unchanged


def test_a_stopped_comparison_is_told_by_its_runs_csv(folders, tmp_path):
    d = tmp_path / "stopped"
    shutil.copytree(folders["compare"], d)
    for n in report.COMPARE_FILES:
        (d / n).unlink()
    with pytest.raises(UavlocInputError, match=r"stopped `uavloc compare` folder .* --resume --out"):
        report.folder_kind(d)


@pytest.mark.parametrize(
    "kind, keep, expect",
    [
        ("study", ["runs.csv"], r"`uavloc study` folder without its study\.json"),
        ("budget", ["runs.csv"], r"`uavloc budget` folder without its budget\.csv"),
        ("sweep", ["sweep.json", "runs.jsonl"], r"`uavloc sweep` folder with no results yet"),
    ],
)
def test_partial_folders_are_named_not_misreported(folders, tmp_path, kind, keep, expect):
    d = tmp_path / kind
    d.mkdir()
    for n in keep:
        shutil.copy(folders[kind] / n, d / n)
    with pytest.raises(UavlocInputError, match=expect):
        report.folder_kind(d)


def test_a_foreign_runs_csv_is_no_study(tmp_path):
    pd.DataFrame({"a": [1], "b": [2]}).to_csv(tmp_path / "runs.csv", index=False)
    with pytest.raises(UavlocInputError, match="none of the files that define a folder kind"):
        report.folder_kind(tmp_path)


# ---------------------------------------------------------------------- errors.png


def _inside(fig, artist) -> bool:
    r = fig.canvas.get_renderer()
    fb = fig.bbox
    bb = artist.get_window_extent(renderer=r)
    return bb.x0 >= fb.x0 - 0.5 and bb.y0 >= fb.y0 - 0.5 and bb.x1 <= fb.x1 + 0.5 and bb.y1 <= fb.y1 + 0.5


def _frame(keys: list[str]) -> pd.DataFrame:
    rows = []
    for i in range(8):
        row = {
            "index": i,
            "seed": i % 2,
            "raw_p95_error_m": 10.0 + i,
            "raw_median_error_m": 5.0 + i,
            "kalman_final_error_m": 1.0 + 0.1 * i,
            "termination": "duration",
        }
        for k, key in enumerate(keys):
            row[key] = float((i >> k) & 1)
        rows.append(row)
    return pd.DataFrame(rows)


@pytest.mark.parametrize(
    "keys",
    [
        ["wind.steady.speed_mps"],
        ["wind.steady.speed_mps", LONG_KEY],
        [LONG_KEY, "wind.steady.speed_mps", "telemetry.process.attitude.static.heading_error_deg"],
        ["x" * 200, "y" * 150],  # keys without a space to break at
        ["wind.steady.speed_mps"] + [f"telemetry.sensors.sensors.gyro.error_dps.{k}_very_long_name" for k in "abc"],
    ],
    ids=["one-key", "readme-sweep", "three-keys", "no-spaces", "four-keys"],
)
def test_errors_png_labels_fit_the_figure(keys):
    import matplotlib.pyplot as plt

    from sim.experiments.sweep import errors_figure

    fig = errors_figure(_frame(keys), keys)
    try:
        fig.canvas.draw()
        ax = fig.axes[0]
        for artist in (ax.yaxis.label, ax.xaxis.label, ax.title):
            assert artist.get_text()
            assert _inside(fig, artist), f"{artist.get_text()!r} leaves the figure"
        assert ax.get_ylabel() == "horizontal error (m)"
        title = ax.get_title().replace("\n", "")
        for k in keys[1:]:  # what the mean is over is still said, in the title
            assert k in title
    finally:
        plt.close(fig)


def test_the_sweep_command_writes_errors_png_with_the_long_key(folders):
    from PIL import Image

    im = Image.open(folders["sweep"] / "errors.png")
    im.load()
    assert im.format == "PNG" and im.size[0] == 770 and im.size[1] >= 495  # 7 x 4.5 in at 110 dpi, or taller
