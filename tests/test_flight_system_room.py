"""The flight system apart from the harness (#20): the ground station decides from frames, telemetry
and what the operator knows; only the harness's scoring sees the truth."""

from __future__ import annotations

import io
import tokenize
from pathlib import Path

import numpy as np
import pytest

from sim.config.errors import UavlocInputError
from sim.config.scenario import load_scenario
from sim.loop import simulate
from sim.output.run_folder import samples_frame
from sim.world import build, build_scene
from station_inputs import station_inputs

ROOT = Path(__file__).resolve().parents[1]


def _code_names(path: Path) -> set[str]:
    """Every identifier and non-docstring string of a module (comments and docstrings left out)."""
    out, prev = set(), tokenize.INDENT
    for tok in tokenize.generate_tokens(io.StringIO(path.read_text()).readline):
        if tok.type == tokenize.NAME:
            out.add(tok.string)
        elif tok.type == tokenize.STRING and prev not in (tokenize.INDENT, tokenize.NEWLINE, tokenize.DEDENT):
            out.add(tok.string)
        if tok.type not in (tokenize.NL, tokenize.COMMENT):
            prev = tok.type
    return out


@pytest.mark.parametrize("path", sorted((ROOT / "sim" / "ground").glob("*.py")), ids=lambda p: p.name)
def test_the_ground_package_names_neither_the_scenario_nor_the_truth_in_code(path):
    bad = {n for n in _code_names(path) if "truth" in n.lower() or "scenario" in n.lower() or n == "scn"}
    assert not bad, f"{path.name}: {sorted(bad)}"


def test_the_code_reader_does_see_a_name_in_code():
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as fh:
        fh.write('"""truth in a docstring"""\n# truth in a comment\nx = truth_ned_m\n')
    names = _code_names(Path(fh.name))
    assert "truth_ned_m" in names and not any("docstring" in n for n in names)


def _frames(overrides: list[str], n: int = 150) -> list:
    """(t, frame, telemetry) of a real flight: what the station received, frame by frame."""
    return station_inputs(["duration_s=35", *overrides], n)


def _decisions(overrides: list[str], frames: list) -> list:
    c = build(load_scenario("thesis_orbit", ["duration_s=35", *overrides]), render=False)
    try:
        out = []
        for t, frame, tel in frames:
            r = c.station.process(t, frame, tel)
            est = {k: None if v is None else tuple(v) for k, v in r.estimates.items()}
            geo = None if r.geo is None else tuple(r.geo.target_ned_m[0])
            out.append((r.detected, r.used, r.crosswind_rejected, r.gimbal_settling, geo, est, tuple(c.mission.orbit_center_ne_m)))
        return out
    finally:
        c.close()


def test_the_station_decides_the_same_whatever_the_true_target():
    """The same frames and telemetry, the same operator guess: moving the true cloth 40 m changes nothing
    the station decides (only the truth the harness scores against)."""
    guess = "operator.target_guess_ne_m=[10.0, 5.0]"
    zero = "mission.orbit.initial_guess_error_m=[0, 0]"
    frames = _frames([guess, zero])
    here = _decisions([guess, zero], frames)
    moved = _decisions([guess, zero, "scene.target.north_m=40.0", "scene.target.east_m=-30.0"], frames)
    assert sum(d[0] for d in here) > 50  # the flight did see the cloth
    assert here == moved


def test_the_operator_guess_as_a_position_flies_as_the_old_offset():
    """``operator.target_guess_ne_m`` = truth + ``initial_guess_error_m``: the same flight, sample for sample."""
    base = load_scenario("thesis_orbit", ["duration_s=20"])
    truth = np.asarray(build_scene(base).target.center_ned_m, float)
    err = base.mission.orbit.initial_guess_error_m
    assert any(err)  # thesis_orbit starts off the truth
    guess = (truth[:2] + np.asarray(err)).tolist()
    as_position = load_scenario(
        "thesis_orbit", ["duration_s=20", "mission.orbit.initial_guess_error_m=[0, 0]", f"operator.target_guess_ne_m={guess}"]
    )
    a, b = samples_frame(simulate(build(base, render=False))), samples_frame(simulate(build(as_position, render=False)))
    assert len(a) > 20
    np.testing.assert_array_equal(a.to_numpy(float), b.to_numpy(float))


def test_a_guess_given_twice_is_an_input_error():
    with pytest.raises(UavlocInputError, match="operator.target_guess_ne_m"):
        load_scenario("thesis_orbit", ["operator.target_guess_ne_m=[1, 2]"])  # thesis_orbit has an offset too


def test_scoring_is_where_the_errors_come_from():
    """The samples' errors are the harness's: |estimate - truth| of the scoring's truth."""
    c = build(load_scenario("thesis_orbit", ["duration_s=20"]), render=False)
    df = samples_frame(simulate(c))
    truth = c.scoring.truth_at(10.0)
    np.testing.assert_allclose(df["err_m"], np.hypot(df.est_north_m - truth[0], df.est_east_m - truth[1]), rtol=0, atol=1e-9)
