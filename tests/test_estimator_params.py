"""Bad estimator parameters are input errors at scenario load (exit 2, nothing written), each named
``estimators.N.params.KEY``, all of them at once; booleans and whole numbers are checked for type."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from localization.estimators.base import make_estimator, param_bool, param_int, param_number
from sim.cli import main as cli_main
from sim.config.errors import UavlocInputError
from sim.config.scenario import SCENARIO_DIR, load_scenario

ROOT = Path(__file__).resolve().parents[1]

# (kind, key, bad value) reported by the new-user trial as failing only at t = 0 (or flying)
BAD = [
    ("triangulation", "heading_harmonics", -1),
    ("triangulation", "heading_harmonics", 7),
    ("triangulation", "heading_harmonics", 1.5),
    ("triangulation", "heading_harmonics", "one"),
    ("triangulation", "heading_harmonics", None),
    ("triangulation", "heading_harmonics", True),
    ("triangulation", "min_rays", -5),
    ("imm", "r_m2", -4),
    ("imm", "sojourn_cv_s", 0),
    ("imm", "q_cv_mps2", -1),
    ("cv_kalman", "q_mps2", -1),
    ("bias_ls", "min_frames", 0),
    ("bias_ls", "crab", "no"),
    ("bias_ls", "estimate_down", 1),
    ("kalman", "q", -1),
    ("kalman", "r", 0),
    ("moving_average", "window", True),
]


def _scenario(tmp_path, entries: str, extra: str = "") -> Path:
    p = tmp_path / "bad.yaml"
    p.write_text("base: thesis_orbit\nmission: {center_estimator: none}\nestimators:\n" + textwrap.indent(entries, "  ") + extra)
    return p


def _entry(kind, key, value) -> str:
    v = (
        "null"
        if value is None
        else repr(value)
        if isinstance(value, str)
        else str(value).lower()
        if isinstance(value, bool)
        else str(value)
    )
    return f"- {{name: e, kind: {kind}, params: {{{key}: {v}}}}}\n"


@pytest.mark.parametrize("kind,key,value", BAD)
def test_each_bad_value_is_an_input_error_at_load_naming_the_key(tmp_path, kind, key, value):
    path = _scenario(tmp_path, _entry(kind, key, value))
    with pytest.raises(UavlocInputError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert str(path) in msg
    assert f"key 'estimators.0.params.{key}': {key} must be" in msg
    assert "1 problem in" in msg


@pytest.mark.parametrize("kind,key,value", [BAD[0], BAD[7], BAD[12], BAD[14]])
def test_cli_exits_2_before_writing_anything(tmp_path, capsys, kind, key, value):
    path = _scenario(tmp_path, _entry(kind, key, value))
    out = tmp_path / "run"
    assert cli_main(["run", str(path), "--no-render", "--quiet", "--out", str(out)]) == 2
    assert not out.exists()  # no partial folder to block a rerun
    assert f"estimators.0.params.{key}" in capsys.readouterr().err


def test_every_problem_is_reported_with_the_centre_and_weighting_checks(tmp_path):
    entries = (
        "- {name: tri, kind: triangulation, params: {heading_harmonics: one, min_rays: -5, irls_iters: 3}}\n"
        "- {name: imm, kind: imm, params: {r_m2: -4, sojourn_cv_s: 0, q_cv_mps2: -1}}\n"
        "- {name: bls, kind: bias_ls, params: {crab: 'no', min_frames: 0}}\n"
        "- {name: kalman, kind: kalman, params: {q: -1}}\n"
    )
    path = _scenario(tmp_path, entries, "localization: {orbit_weighting: angle}\n")
    text = path.read_text().replace("center_estimator: none", "center_estimator: kalmann")
    path.write_text(text)
    with pytest.raises(UavlocInputError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    keys = [
        "estimators.0.params.heading_harmonics",
        "estimators.0.params.min_rays",
        "estimators.1.params.r_m2",
        "estimators.1.params.sojourn_cv_s",
        "estimators.1.params.q_cv_mps2",
        "estimators.2.params.crab",
        "estimators.2.params.min_frames",
        "estimators.3.params.q",
        "mission.center_estimator",
        "localization.orbit_weighting",
    ]
    for k in keys:
        assert f"key '{k}'" in msg, k
    assert "irls_iters" not in msg  # a good value among bad ones is not reported
    assert f"{len(keys)} problems" in msg
    assert "did you mean 'kalman'?" in msg
    assert "(top level)" not in msg
    assert "localization.wind: estimate" in msg


def test_cross_parameter_constraint_is_judged_on_the_given_values(tmp_path):
    # q_cv_mps2 = 2 is fine when q_manoeuvre_mps2 = 5 is given; dropping a bad r_m2 must not blame it
    ok = "- {name: imm, kind: imm, params: {q_cv_mps2: 2.0, q_manoeuvre_mps2: 5.0}}\n"
    assert load_scenario(_scenario(tmp_path, ok)).estimators[0].params["q_cv_mps2"] == 2.0
    bad = "- {name: imm, kind: imm, params: {q_cv_mps2: 2.0, q_manoeuvre_mps2: 1.5}}\n"
    with pytest.raises(UavlocInputError, match=r"estimators\.0\.params\.q_cv_mps2': q_cv_mps2 must be >= 0 and below"):
        load_scenario(_scenario(tmp_path, bad))


def test_plugin_kind_gets_the_same_check(tmp_path, user_plugin):
    user_plugin(
        "my_est_params",
        """
        class Const:
            def __init__(self, gain=1.0, label="x"):
                if not gain > 0:
                    raise ValueError(f"gain must be positive, got {gain!r}")
            def update(self, obs): pass
            def estimate(self, t_s): return None
            def reset(self): pass
    """,
    )
    good = "- {name: mine, kind: 'my_est_params:Const', params: {gain: 2.0}}\n"
    assert load_scenario(_scenario(tmp_path, good)).estimators[0].kind == "my_est_params:Const"
    bad = "- {name: mine, kind: 'my_est_params:Const', params: {gain: -2.0, label: y}}\n"
    with pytest.raises(UavlocInputError, match=r"key 'estimators\.0\.params\.gain': gain must be positive"):
        load_scenario(_scenario(tmp_path, bad))


def test_empty_estimators_and_unknown_centre_are_clear(tmp_path):
    p = tmp_path / "empty.yaml"
    p.write_text("base: thesis_orbit\nestimators: []\n")
    with pytest.raises(UavlocInputError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert "key 'estimators': the list is empty" in msg
    assert "or []" not in msg and "one of []" not in msg
    assert "key 'mission.center_estimator'" in msg


def test_orbit_weighting_angle_needs_wind_estimate():
    with pytest.raises(UavlocInputError, match=r"key 'localization\.orbit_weighting'.*localization\.wind: estimate"):
        load_scenario("thesis_orbit", ["localization.orbit_weighting=angle"])
    s = load_scenario("thesis_orbit", ["localization.orbit_weighting=angle", "localization.wind=estimate"])
    assert s.localization.orbit_weighting == "angle"


def test_helpers_refuse_wrong_types():
    assert param_bool("crab", True) is True and param_bool("crab", False) is False
    for v in ("no", "false", 0, 1, None):
        with pytest.raises(ValueError, match="crab must be true or false"):
            param_bool("crab", v)
    assert param_int("n", 3, 1) == 3 and param_int("n", 4.0, 1) == 4 and param_int("n", None, 1, none_ok=True) is None
    for v in (True, False, 1.5, "2", None, 0, float("nan")):
        with pytest.raises(ValueError, match="n must be a whole number >= 1"):
            param_int("n", v, 1)
    assert param_number("x", 2, gt=0) == 2.0
    for v in (True, "1", 0, float("inf"), None):
        with pytest.raises(ValueError, match="x must be a finite number > 0"):
            param_number("x", v, gt=0)
    # a real bool is still accepted where a bool is meant, in the constructors themselves
    assert make_estimator("bias_ls", {"crab": True}).crab is True
    assert make_estimator("triangulation", {"heading_harmonics": 2}).heading_harmonics == 2


def test_shipped_scenarios_still_load():
    names = sorted(f.stem for f in SCENARIO_DIR.glob("*.yaml"))
    assert "thesis_orbit" in names
    for n in names:
        assert load_scenario(n).estimators


def test_no_render_run_imports_no_filterpy_or_scipy(imported_by_short_run):
    assert imported_by_short_run(False, ("filterpy", "scipy"))[2] == []


@pytest.mark.parametrize("key", ["yaw_from_bank", "arc_prediction"])
def test_heading_correction_options_need_wind_estimate(key):
    with pytest.raises(UavlocInputError, match=rf"key 'localization\.{key}'.*localization\.wind: estimate"):
        load_scenario("thesis_orbit", [f"localization.{key}=true"])
    load_scenario("thesis_orbit", [f"localization.{key}=true", "localization.wind=estimate"])  # fine with it


def test_a_bad_window_does_not_hide_the_next_entrys_problem(tmp_path):
    # the new-user trial: a moving_average window typo used to stop validation at that entry
    entries = "- {name: m, kind: moving_average, params: {window: orbitt}}\n- {name: k, kind: kalman, params: {q: abc}}\n"
    path = _scenario(tmp_path, entries)
    path.write_text(path.read_text().replace("center_estimator: none", "center_estimator: kalmann"))
    with pytest.raises(UavlocInputError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    for k in ("estimators.0.params.window", "estimators.1.params.q", "mission.center_estimator"):
        assert f"key '{k}'" in msg, k
    assert "3 problems" in msg
    assert "exactly one of window" not in msg  # the dropped window's default is not the user's problem


@pytest.mark.parametrize(
    "entry, key, hint",
    [
        (
            "{name: t, kind: triangulation, params: {heading_harmonic: 1}}",
            "estimators.0.params.heading_harmonic",
            "did you mean 'heading_harmonics'?",
        ),
        ("{name: m, kind: moving_average, params: {windw: orbit}}", "estimators.0.params.windw", "did you mean 'window'?"),
        ("{name: t, kind: triangulaton}", "estimators.0.kind", "did you mean 'triangulation'?"),
    ],
)
def test_unknown_param_or_kind_is_named_with_the_closest_and_the_centre_check_still_runs(tmp_path, entry, key, hint):
    path = _scenario(tmp_path, f"- {entry}\n")
    path.write_text(path.read_text().replace("center_estimator: none", "center_estimator: true_average"))
    with pytest.raises(UavlocInputError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert f"key '{key}'" in msg and hint in msg
    assert "key 'mission.center_estimator'" in msg
    assert "2 problems" in msg
