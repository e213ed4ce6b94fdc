"""Rough edges of the command line a new user met: the sweep summary table, `uavloc budget`'s progress
and one-seed table, `uavloc view` without a display, `uavloc --version`, unknown flags on a subcommand,
and the generated `runs/` folder in .gitignore. Each test checks what the user reads."""

from __future__ import annotations

import io
import math
import shutil
import subprocess
import tomllib
from importlib.metadata import version as dist_version
from pathlib import Path

import pandas as pd
import pytest
from rich.console import Console

from sim import cli
from sim.cli import sweep as cli_sweep
from sim.cli import view as cli_view
from sim.experiments.sweep import summarise

REPO = Path(__file__).resolve().parents[1]
FIGS = ["raw_median_error_m", "true_average_final_error_m"]
K1, K2 = "wind.steady.speed_mps", "telemetry.gps.horizontal_m.noise_sigma"


# ---------------------------------------------------------------------- helpers


def _render(renderable, width: int) -> str:
    buf = io.StringIO()
    Console(file=buf, width=width, color_system=None).print(renderable)
    return buf.getvalue()


def _tables(text: str) -> list[tuple[list[str], list[list[str]]]]:
    """Each rendered rich table in ``text`` as (headers, rows): a header wrapped onto several lines is
    joined back together, so a header cut short (or missing) shows."""
    out, lines = [], text.splitlines()
    i = 0
    while i < len(lines):
        if not lines[i].startswith("┃"):
            i += 1
            continue
        block = []
        while i < len(lines) and lines[i].startswith("┃"):
            block.append([c.strip() for c in lines[i].strip("┃").split("┃")])
            i += 1
        headers = ["".join(parts) for parts in zip(*block)]
        rows = []
        while i < len(lines) and not lines[i].startswith("└"):
            if lines[i].startswith("│"):
                rows.append([c.strip() for c in lines[i].strip("│").split("│")])
            i += 1
        out.append((headers, rows))
    return out


def _results(points: list[dict], seeds: int = 2) -> pd.DataFrame:
    """A results.csv-like frame: one row per (point, seed), figures offset by the seed."""
    rows = []
    for k, p in enumerate(points):
        for s in range(seeds):
            rows.append(
                {
                    "index": k * seeds + s,
                    "seed": s,
                    **p,
                    "termination": "duration",
                    "raw_median_error_m": 6.5 + k + s,
                    "true_average_final_error_m": 3.25 + k + 0.5 * s,
                    "orbit_radius_rms_error_m": math.nan,
                }
            )
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------- 1. uavloc sweep summary table


def test_grid_table_shows_whole_key_headers_int_counts_and_values_as_given():
    df = _results([{K1: 0.0, K2: 1.0}, {K1: 2.24, K2: 1.0}, {K1: 1e-5, K2: 2.0}])
    summary = summarise(df, [K1, K2])
    text = _render(cli_sweep.summary_table(summary, [K1, K2], "sweep of x: 6 runs", n_seeds=2), 200)
    assert "…" not in text and "sweep of x: 6 runs, mean over 2 seeds" in text
    [(headers, rows)] = _tables(text)
    assert headers == [
        K1,
        K2,
        "raw_median_error_m",
        "true_average_final_error_m",
        "orbit_radius_rms_error_m",
        "runs",
        "flight_failed_excluded",
    ]
    assert rows == [
        ["0", "1", "7.00", "3.50", "-", "2", "0"],  # grid points in order, values not rounded
        ["1e-05", "2", "9.00", "5.50", "-", "2", "0"],
        ["2.24", "1", "8.00", "4.50", "-", "2", "0"],
    ]


@pytest.mark.parametrize("width", [120, 80, 60])
def test_a_narrow_table_wraps_or_splits_headers_but_never_cuts_them_or_the_numbers(width):
    figs = [
        "raw_rms_error_m",
        "raw_median_error_m",
        "raw_p95_error_m",
        "true_average_final_error_m",
        "moving_average_final_error_m",
        "rls_final_error_m",
        "kalman_final_error_m",
    ]
    df = _results([{K1: 0.0, K2: 1.0}, {K1: 5.0, K2: 2.0}])
    for f in figs:
        df[f] = 12.345 + df["seed"]
    summary = summarise(df, [K1, K2])
    text = _render(cli_sweep.summary_table(summary, [K1, K2], "sweep", n_seeds=2), width)
    assert "…" not in text and max(len(line) for line in text.splitlines()) <= width
    tables = _tables(text)
    shown = [h for headers, _ in tables for h in headers]
    assert all(headers[:2] == [K1, K2] for headers, _ in tables)  # every table names the swept keys
    assert set(shown) == set(summary.columns) and len(shown) == len(summary.columns) + 2 * (len(tables) - 1)
    for headers, rows in tables:
        assert [r[:2] for r in rows] == [["0", "1"], ["5", "2"]]
        for h, cells in zip(headers, zip(*rows)):
            if h in figs:
                assert cells == ("12.85", "12.85")  # whole, never folded onto two lines
            elif h == "runs":
                assert cells == ("2", "2")
    if width == 120:
        text_lines = text.splitlines()
        assert any(line.startswith("┃") and "wind.steady." in line for line in text_lines)  # broken after '.'


def test_no_grid_one_run_is_one_row_without_index_or_std():
    summary = summarise(_results([{}], seeds=1), [])
    text = _render(cli_sweep.summary_table(summary, [], "sweep of x: 1 run", n_seeds=1), 200)
    [(headers, rows)] = _tables(text)
    assert headers == ["raw_median_error_m", "true_average_final_error_m", "orbit_radius_rms_error_m", "runs", "flight_failed_excluded"]
    assert rows == [["6.50", "3.25", "-", "1", "0"]]
    assert "index" not in text and "nan" not in text and "±" not in text and "std" in text  # "so no std"


def test_no_grid_several_runs_shows_mean_and_std_in_one_row():
    summary = summarise(_results([{}], seeds=3), [])
    text = _render(cli_sweep.summary_table(summary, [], "sweep of x: 3 runs", n_seeds=3), 200)
    assert "sweep of x: 3 runs, mean ± std over all runs" in text
    [(headers, rows)] = _tables(text)
    assert rows == [["7.50 ± 1.00", "3.75 ± 0.50", "-", "3", "0"]]


def test_sweep_command_prints_the_polished_tables(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("COLUMNS", raising=False)
    assert cli.main(["sweep", "thesis_orbit", "--seeds", "1", "--duration", "5", "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "sweep of thesis_orbit: 1 run (one run summarised, so no std)" in out
    [(headers, rows)] = _tables(out)
    assert "index" not in headers and "std" not in headers and headers[-2:] == ["runs", "flight_failed_excluded"]
    assert rows[0][-2:] == ["1", "0"] and "nan" not in out and "±" not in out
    assert (
        cli.main(
            [
                "sweep",
                "thesis_orbit",
                "--grid",
                f"{K1}=0,2.24",
                "--grid",
                f"{K2}=1",
                "--seeds",
                "1",
                "--duration",
                "5",
                "--out",
                str(tmp_path / "b"),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "2 runs, mean over 1 seed" in out and "…" not in out
    [(headers, rows)] = _tables(out)
    assert headers[:2] == [K1, K2] and headers[-2:] == ["runs", "flight_failed_excluded"]
    assert [r[:2] + r[-2:] for r in rows] == [["0", "1", "1", "0"], ["2.24", "1", "1", "0"]]
    csv = pd.read_csv(tmp_path / "b" / "summary.csv")  # the numbers themselves are unchanged
    assert list(csv["runs"]) == [1, 1]


# ---------------------------------------------------------------------- 2. uavloc budget


def _fake_budget(n_seeds: int):
    from sim.experiments import budget as B

    def run_budget(scenario, *, seeds, progress=None, **kw):
        for done in (1, 2, 3):
            progress(done, 3)
        sd = 0.0 if n_seeds == 1 else 0.25
        rows = [
            {"source": "(all)", "only_mean_m": 5.0, "only_sd_m": sd, "all_but_mean_m": 5.0, "all_but_sd_m": sd, "n": n_seeds},
            {"source": "(none)", "only_mean_m": 1.0, "only_sd_m": sd, "all_but_mean_m": 1.0, "all_but_sd_m": sd, "n": n_seeds},
            {
                "source": "latency",
                "only_mean_m": 2.0,
                "only_sd_m": sd,
                "all_but_mean_m": 4.0,
                "all_but_sd_m": math.nan if n_seeds == 1 else sd,
                "n": n_seeds,
            },
        ]
        runs = [{"case": "all", "seed": s, B.FIGURE: 5.0, "raw_median_error_m": 6.0, "termination": "duration"} for s in range(n_seeds)]
        return B.BudgetResult(rows, runs, list(range(n_seeds)))

    return run_budget


@pytest.mark.parametrize("n_seeds", [1, 2])
def test_budget_progress_is_whole_lines_in_a_log_and_one_seed_has_no_spread(tmp_path, capsys, monkeypatch, n_seeds):
    from sim.experiments import budget as B

    monkeypatch.setattr(B, "run_budget", _fake_budget(n_seeds))
    out_dir = tmp_path / "b"
    assert cli.main(["budget", "thesis_orbit", "--seeds", str(n_seeds), "--out", str(out_dir)]) == 0
    cap = capsys.readouterr()
    assert "\r" not in cap.err
    assert [line.split(",")[0] for line in cap.err.splitlines()] == ["budget: 3/3 runs"]  # the closing line
    md = (out_dir / "budget.md").read_text()
    # the terminal shows budget.md's table as a rich table, row for row, cell for cell
    md_rows = [
        [c.strip() for c in line.strip("|").split("|")] for line in md.splitlines() if line.startswith("| (") or line.startswith("| l")
    ]
    shown = [[c.strip() for c in line.strip("│").split("│")] for line in cap.out.splitlines() if line.startswith("│")]
    assert md_rows and shown == md_rows
    assert "┏" in cap.out and "| latency" not in cap.out
    if n_seeds == 1:
        assert "error budget (1 seed, analytic)" in md and "1 seeds" not in md and "±" not in md.split("\n", 3)[3]
        assert "| (all) | 5.00 | | |" in md and "| latency | 2.00 | 4.00 | +1.00 |" in md
        assert "from 1 seed (no spread" in md
    else:
        assert "error budget (2 seeds, analytic)" in md and "mean ± sd [95 % bootstrap interval of the mean] over 2 seeds" in md
        assert "| latency | 2.00 ± 0.25 | 4.00 ± 0.25 | +1.00 |" in md


def test_budget_command_one_seed_end_to_end(tmp_path, capsys):
    assert (
        cli.main(
            ["budget", "thesis_orbit", "--seeds", "1", "--duration", "5", "--sources", "latency,pixel_noise", "--out", str(tmp_path / "b")]
        )
        == 0
    )
    cap = capsys.readouterr()
    assert "\r" not in cap.err and cap.err.startswith("budget: 4/4 runs")
    assert "(1 seed, 5 s, analytic)" in cap.out
    rows = [line for line in cap.out.splitlines() if line.startswith("│ latency")]
    assert all(" ± " not in line for line in cap.out.splitlines() if line.startswith("│"))
    assert len(rows) == 1 and len(rows[0].split("│")) == 6  # a rich table, as every other command prints


# ---------------------------------------------------------------------- 3. uavloc view without a display


@pytest.fixture()
def rrd(tmp_path, monkeypatch):
    run = tmp_path / "run"
    run.mkdir()
    (run / "recording.rrd").write_bytes(b"")
    monkeypatch.setattr(cli_view, "rerun_executable", lambda: Path("/opt/rerun/bin/rerun"))
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    if cli_view.has_display({}):
        pytest.skip("a desktop platform (macOS, Windows) always has a display")
    return run / "recording.rrd"


def test_view_without_a_display_says_how_to_view_the_recording_elsewhere(rrd, capsys, monkeypatch):
    monkeypatch.setattr(subprocess, "call", lambda cmd: pytest.fail(f"viewer started: {cmd}"))
    assert cli.main(["view", str(rrd.parent)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"uavloc view: error: {rrd}: no display")
    assert "run `rerun recording.rrd` there" in err and f"uavloc view --dry-run {rrd}" in err
    assert "WAYLAND_SOCKET" not in err


def test_view_dry_run_needs_no_display(rrd, capsys):
    assert cli.main(["view", "--dry-run", str(rrd.parent)]) == 0
    assert capsys.readouterr().out == f"/opt/rerun/bin/rerun {rrd}\n"


def test_view_with_a_display_starts_the_viewer(rrd, monkeypatch):
    calls = []
    monkeypatch.setattr(subprocess, "call", lambda cmd: calls.append(cmd) or 0)
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert cli.main(["view", str(rrd)]) == 0
    assert calls == [["/opt/rerun/bin/rerun", str(rrd)]]


def test_a_desktop_platform_has_a_display_without_the_variables():
    assert cli_view.has_display({}, "darwin") and cli_view.has_display({}, "win32")
    assert not cli_view.has_display({}, "linux") and cli_view.has_display({"DISPLAY": ":0"}, "linux")


# ---------------------------------------------------------------------- 4. uavloc --version


def test_version_prints_the_package_version(capsys):
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out == f"uavloc {dist_version('uavloc')}\n"


def test_version_falls_back_to_pyproject(monkeypatch):
    import importlib.metadata as md

    def missing(name):
        raise md.PackageNotFoundError(name)

    monkeypatch.setattr(md, "version", missing)
    with open(REPO / "pyproject.toml", "rb") as fh:
        assert cli.version() == tomllib.load(fh)["project"]["version"]


def test_a_named_command_imports_only_its_own_module_and_the_full_parser_serves_the_rest():
    import sys

    code = (
        "import sys; from sim.cli import main; rc = main(['flight-check', '--help']); "
        "from sim.cli import COMMAND_MODULES; print(rc, sorted(m for m in COMMAND_MODULES if 'sim.cli.' + m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True).stdout
    assert out.splitlines()[-1] == "0 ['flight_check']"  # no other command's module (their imports: ~0.1 s)
    full = subprocess.run([sys.executable, "-c", "from sim.cli import main; main(['--help'])"], cwd=REPO, capture_output=True, text=True)
    for name in cli.COMMAND_MODULES:
        assert name.replace("_", "-") in full.stdout
    typo = subprocess.run([sys.executable, "-c", "from sim.cli import main; main(['rn'])"], cwd=REPO, capture_output=True, text=True)
    assert "invalid choice: 'rn'" in typo.stderr and "'compare'" in typo.stderr  # the full list of commands


# ---------------------------------------------------------------------- 5. unknown flags on a subcommand


def test_unknown_flag_gets_the_subcommands_usage_and_a_suggestion(capsys):
    assert cli.main(["run", "thesis_orbit", "--no-rendr"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: uavloc run ") and "usage: uavloc [-h]" not in err
    assert err.splitlines()[-1] == "uavloc run: error: unrecognized arguments: --no-rendr (did you mean --no-render?)"


def test_unknown_flags_without_a_close_match_and_several_at_once(capsys):
    assert cli.main(["sweep", "thesis_orbit", "--zzz"]) == 2
    assert capsys.readouterr().err.splitlines()[-1] == "uavloc sweep: error: unrecognized arguments: --zzz"
    assert cli.main(["sweep", "thesis_orbit", "--grdi", "a=1", "--quite"]) == 2
    assert capsys.readouterr().err.splitlines()[-1] == (
        "uavloc sweep: error: unrecognized arguments: --grdi a=1 --quite (did you mean --grid for --grdi, --quiet for --quite?)"
    )


def test_bad_values_and_top_level_flags_keep_their_usage(capsys):
    assert cli.main(["run", "thesis_orbit", "--duration", "abc"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: uavloc run ") and "invalid float value: 'abc'" in err
    assert cli.main(["--bogus", "run", "thesis_orbit"]) == 2
    assert capsys.readouterr().err.splitlines()[-1] == "uavloc: error: unrecognized arguments: --bogus"


# ---------------------------------------------------------------------- 6. .gitignore


@pytest.mark.skipif(shutil.which("git") is None or not (REPO / ".git").exists(), reason="not a git checkout")
def test_the_output_folder_is_ignored():
    for path in ("runs/compare-20260101-000000/comparison.csv", "runs/x/metrics.json", "runs/sweep-x-20260101-000000/a.csv"):
        assert subprocess.run(["git", "check-ignore", "-q", path], cwd=REPO).returncode == 0, path
    assert subprocess.run(["git", "check-ignore", "-q", "sim/cli/compare.py"], cwd=REPO).returncode == 1


def test_render_and_no_render_are_both_accepted_where_the_docs_name_them(tmp_path, monkeypatch):
    from sim.experiments import sweep_spec

    parser = cli.build_parser()
    for cmd in (["sweep", "thesis_orbit"], ["study"], ["nees", "thesis_orbit"]):
        assert parser.parse_args(cmd + ["--render"]).render is True
        assert parser.parse_args(cmd + ["--no-render"]).render is False
    assert parser.parse_args(["sweep", "thesis_orbit"]).render is None  # a sweep file's render: decides
    assert parser.parse_args(["study"]).render is False
    # --no-render overrides a sweep file's render: true (it used to be refused as an unknown flag)
    f = tmp_path / "s.yaml"
    f.write_text("scenario: thesis_orbit\nrender: true\nduration_s: 1\nseeds: [0]\ngrid:\n  wind.steady.speed_mps: [0]\n")
    seen = {}
    real = sweep_spec.prepare_sweep

    def spy(path, **kw):
        seen["render"] = kw["render"]
        return real(path, **kw)

    monkeypatch.setattr(sweep_spec, "prepare_sweep", spy)
    assert cli.main(["sweep", str(f), "--no-render", "--quiet", "--out", str(tmp_path / "o")]) == 0
    assert seen["render"] is False
    runs = pd.read_csv(tmp_path / "o" / "results.csv")
    assert len(runs) == 1 and runs["termination"].iloc[0] == "duration"


def test_a_shipped_sweep_file_is_found_by_its_name(tmp_path, monkeypatch):
    from sim.config.paths import SCENARIO_DIR

    monkeypatch.chdir(tmp_path)  # from anywhere, like a scenario name
    assert cli_sweep._shipped_sweep("wind_attitude") == str(SCENARIO_DIR / "sweeps" / "wind_attitude.yaml")
    assert cli_sweep._shipped_sweep("thesis_orbit") == "thesis_orbit"  # a scenario name stays a scenario
    assert cli_sweep._shipped_sweep("nosuch") == "nosuch"
    (tmp_path / "wind_attitude").write_text("x")  # a file here wins
    assert cli_sweep._shipped_sweep("wind_attitude") == "wind_attitude"
