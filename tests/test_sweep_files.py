"""Sweep files (docs/sweeps.md): schema, shipped files, typed values, random sampling, one end-to-end run."""

import json

import numpy as np
import pandas as pd
import pytest

import sim.experiments.sweep as sweep_mod
from sim.cli import main as cli_main
from sim.config.errors import UavlocInputError
from sim.config.paths import SCENARIO_DIR
from sim.config.scenario import apply_override
from sim.experiments.sweep_spec import (
    RandomSpec,
    draw_samples,
    load_sweep_spec,
    looks_like_sweep_file,
    override_text,
    prepare_sweep,
)

SHIPPED = sorted((SCENARIO_DIR / "sweeps").glob("*.yaml"))


def _write(tmp_path, text, name="sw.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture
def no_runs(monkeypatch):
    monkeypatch.setattr(sweep_mod, "run_point", lambda *a: pytest.fail("a run started"))


def test_shipped_sweep_files_validate(no_runs):
    names = {p.name for p in SHIPPED}
    assert {"wind_attitude.yaml", "orbit_geometry.yaml", "monte_carlo_table_4_1.yaml"} <= names
    for p in SHIPPED:
        assert p.read_text().startswith("#"), f"{p.name}: needs a comment header saying what it shows"
        assert looks_like_sweep_file(p)
        prep = prepare_sweep(p)  # every point's scenario is built
        assert prep.n_runs > 0 and prep.keys
    wa = prepare_sweep(SCENARIO_DIR / "sweeps" / "wind_attitude.yaml")
    assert wa.grid == [("wind.steady.speed_mps", ["0", "2.24", "5"]), ("telemetry.attitude.static_deg.noise_sigma", ["0", "1.5", "3"])]
    assert wa.seeds == [0, 1, 2, 3, 4] and wa.n_runs == 45 and not wa.render
    mc = prepare_sweep(SCENARIO_DIR / "sweeps" / "monte_carlo_table_4_1.yaml")
    assert mc.spec.random.method == "lhs" and len(mc.samples) == mc.spec.random.samples


def test_a_scenario_file_is_not_a_sweep_file(tmp_path):
    assert not looks_like_sweep_file(SCENARIO_DIR / "thesis_orbit.yaml")
    assert not looks_like_sweep_file(tmp_path / "missing.yaml")
    assert looks_like_sweep_file(_write(tmp_path, "scenario: ideal\ngird: {seed: [1]}\n"))


@pytest.mark.parametrize(
    "value",
    [
        0,
        2.24,
        -1.5e-7,
        1e300,
        True,
        False,
        None,
        "cw",
        "yes",
        "no",
        "on",
        "1e3",
        "",
        "a: b",
        [12.0, -8.0],
        {"type": "milspec", "severity": "light"},
        [{"name": "ta", "kind": "true_average"}, {"name": "k", "kind": "kalman", "params": {"q": 0.5}}],
    ],
)
def test_typed_values_survive_the_override_text(value):
    assert apply_override({}, f"a.b={override_text(value)}") == {"a": {"b": value}}


def test_typed_grid_values_become_validated_points(tmp_path, no_runs):
    p = _write(
        tmp_path,
        """
scenario: ideal
grid:
  estimators:
    - [{name: ta, kind: true_average}]
    - [{name: ta, kind: true_average}, {name: kf, kind: kalman}]
  telemetry.compensate_latency: [true, false]
set: {mission.center_estimator: ta}
seeds: 2
""",
    )
    prep = prepare_sweep(p)
    assert prep.n_runs == 2 * 2 * 2 and prep.fixed == ("mission.center_estimator=ta",)
    pts = sweep_mod.sweep_points(prep.grid, prep.seeds, prep.fixed)
    scn = sweep_mod.scenario_from_document(sweep_mod.scenario_document(prep.scenario_path)[0], pts[-1].overrides)
    assert [e.name for e in scn.estimators] == ["ta", "kf"] and scn.telemetry.compensate_latency is False
    assert scn.seed == 1


@pytest.mark.parametrize(
    "text, match",
    [
        ("scenario: ideal\ngird: {wind.steady.speed_mps: [1]}\n", r"key 'gird': unknown key; did you mean 'grid'"),
        ("scenario: ideal\nseeds: 2\n", r"needs 'grid:'.*or 'random:'"),
        ("scenario: ideal\ngrid: {wind.steady.speed_mps: 3}\n", r"key 'grid.wind.steady.speed_mps'"),
        ("scenario: ideal\ngrid: {wind.steady.speed_mps: []}\n", r"list of values is empty"),
        ("scenario: ideal\ngrid: {wind.steady.speed_mps: [1, 1.0]}\n", r"listed twice"),
        ("scenario: ideal\ngrid: {wind.steady.speed_mps: [1]}\nseeds: 0\n", r"key 'seeds'"),
        ("scenario: ideal\ngrid: {wind.steady.speed_mps: [1]}\nseeds: [1, 1]\n", r"listed twice"),
        ("scenario: ideal\ngrid: {wind.steady.speed_mps: [1]}\nrender: maybe\n", r"key 'render'"),
        ("scenario: ideal\ngrid: {wind.steady.speed_mps: [1]}\nset: {wind.steady.speed_mps: 2}\n", r"both grid and set"),
        ("scenario: ideal\ngrid: {seed: [1, 2]}\n", r"'seed' is set per run from 'seeds:'"),
        (
            "scenario: ideal\ngrid: {wind.steady.speed_mps: [0, 99]}\n",
            r"(?s)key 'grid.wind.steady.speed_mps' value 2 \(99\).*key 'wind.steady.speed_mps'.*less than or equal to 30",
        ),
        ("scenario: ideal\ngrid: {wind.steady.sped: [1]}\n", r"(?s)grid.wind.steady.sped.*did you mean 'speed_mps'"),
        ("scenario: nowhere\ngrid: {wind.steady.speed_mps: [1]}\n", r"key 'scenario'.*not found"),
        ("scenario: ideal\nrandom: {samples: 3, keys: {wind.steady.speed_mps: {uniform: [2, 1]}}}\n", r"lo < hi"),
        ("scenario: ideal\nrandom: {samples: 3, keys: {wind.steady.speed_mps: {normal: [2, 1], uniform: [0, 1]}}}\n", r"exactly one"),
        (
            "scenario: ideal\nrandom: {samples: 3, method: sobol, keys: {wind.steady.speed_mps: {uniform: [0, 1]}}}\n",
            r"key 'random.method'",
        ),
        (
            "scenario: ideal\nrandom: {samples: 8, keys: {wind.steady.speed_mps: {uniform: [-5, 1]}}}\n",
            r"(?s)key 'random' sample \d+ .*greater than or equal to 0",
        ),
        (
            (
                "scenario: ideal\ngrid: {wind.steady.speed_mps: [1]}\nrandom: {samples: 2, keys: "
                "{wind.steady.speed_mps: {uniform: [0, 1]}}}\n"
            ),
            r"both grid and random.keys",
        ),
    ],
)
def test_bad_sweep_files_fail_before_any_run(tmp_path, no_runs, text, match):
    p = _write(tmp_path, text)
    with pytest.raises(UavlocInputError, match=match) as e:
        prepare_sweep(p)
    assert str(p) in str(e.value)
    assert cli_main(["sweep", str(p), "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()


def test_scenario_path_is_relative_to_the_sweep_file(tmp_path, monkeypatch, no_runs):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "mine.yaml").write_text("base: ideal\nname: mine\n")
    p = _write(tmp_path / "sub", "scenario: mine.yaml\ngrid: {wind.steady.speed_mps: [1]}\n")
    monkeypatch.chdir("/")
    assert prepare_sweep(p).scenario_path == (tmp_path / "sub" / "mine.yaml").resolve()
    assert load_sweep_spec(p).seed_list() == [0, 1, 2, 3, 4]


def _strata(spec: RandomSpec, drawn: dict) -> dict:
    n = spec.samples
    return {k: np.floor(spec.keys[k].cdf(v) * n).astype(int) for k, v in drawn.items()}


def test_lhs_hits_every_stratum_once_and_is_reproducible():
    spec = RandomSpec.model_validate(
        {
            "samples": 25,
            "method": "lhs",
            "seed": 7,
            "keys": {"a": {"uniform": [0.5, 3.0]}, "b": {"normal": [2.0, 0.4]}, "c": {"uniform": [-1, 1]}},
        }
    )
    drawn = draw_samples(spec)
    for k, s in _strata(spec, drawn).items():
        assert sorted(s) == list(range(25)), k  # each of the N strata exactly once per key
    again = draw_samples(spec)
    assert all(np.array_equal(drawn[k], again[k]) for k in drawn)
    other = draw_samples(spec.model_copy(update={"seed": 8}))
    assert not np.array_equal(drawn["a"], other["a"])
    lo, hi = spec.keys["a"].uniform
    assert ((drawn["a"] >= lo) & (drawn["a"] < hi)).all()
    uni = draw_samples(spec.model_copy(update={"method": "uniform"}))
    assert any(sorted(s) != list(range(25)) for s in _strata(spec, uni).values())  # plain MC: not stratified


def test_random_points_carry_their_values_as_columns(tmp_path, monkeypatch):
    p = _write(
        tmp_path,
        """
scenario: ideal
seeds: 1
random: {samples: 3, seed: 1, keys: {wind.steady.speed_mps: {uniform: [0, 4]}}}
grid: {telemetry.latency_s: [0, 0.1]}
""",
    )
    monkeypatch.setattr(
        sweep_mod, "run_point", lambda d, pt, r: {**sweep_mod._base_row(pt), "termination": "duration", "raw_median_error_m": 1.0}
    )
    from sim.experiments.sweep_spec import run_sweep_file

    df = run_sweep_file(p, tmp_path / "out")
    assert len(df) == 6 and {"telemetry.latency_s", "wind.steady.speed_mps"} <= set(df.columns)
    expected = draw_samples(load_sweep_spec(p).random)["wind.steady.speed_mps"]
    np.testing.assert_allclose(df["wind.steady.speed_mps"].to_numpy()[:3], expected)
    man = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert len(man["samples"]) == 3 and man["sweep_file"] == str(p.resolve())


def test_tiny_sweep_file_end_to_end_and_resume(tmp_path, capsys):
    p = _write(
        tmp_path,
        """
# two points, one seed, 10 s
scenario: thesis_orbit
grid:
  wind.steady.speed_mps: [0, 3]
seeds: [2]
duration_s: 60
""",
    )
    out = tmp_path / "out"
    assert cli_main(["sweep", str(p), "--duration", "10", "--out", str(out)]) == 0
    assert "2 runs" in capsys.readouterr().out
    df = pd.read_csv(out / "results.csv")
    assert list(df["wind.steady.speed_mps"]) == [0.0, 3.0] and list(df["seed"]) == [2, 2]
    assert df["raw_median_error_m"].notna().all() and not df["termination"].str.startswith("error").any()
    man = json.loads((out / "sweep.json").read_text())
    assert man["duration_s"] == 10.0 and man["sweep_file"] == str(p.resolve())
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    assert cli_main(["sweep", str(p), "--duration", "10", "--out", str(out), "--quiet"]) == 0  # resume: nothing to do
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before
    assert cli_main(["sweep", str(p), "--out", str(out), "--quiet"]) == 2  # duration 60: a different sweep
    assert cli_main(["sweep", str(p), "--grid", "telemetry.latency_s=0,1", "--out", str(tmp_path / "x")]) == 2


def test_seed_start_shifts_a_sweep_files_seed_count(tmp_path):
    """`--seed-start` without `--seeds` flies the file's N seeds from START (it used to fly 0..N-1 silently);
    a file that lists its seeds is refused with `--seed-start` alone (which list would it shift?)."""
    p = _write(tmp_path, "scenario: thesis_orbit\ngrid:\n  wind.steady.speed_mps: [0]\nseeds: 2\nduration_s: 5\n")
    out = tmp_path / "out"
    assert cli_main(["sweep", str(p), "--seed-start", "100000", "--out", str(out), "--quiet"]) == 0
    assert list(pd.read_csv(out / "results.csv")["seed"]) == [100000, 100001]
    listed = _write(tmp_path, "scenario: thesis_orbit\ngrid:\n  wind.steady.speed_mps: [0]\nseeds: [3, 7]\n", "listed.yaml")
    assert cli_main(["sweep", str(listed), "--seed-start", "100000", "--out", str(tmp_path / "x"), "--quiet"]) == 2
