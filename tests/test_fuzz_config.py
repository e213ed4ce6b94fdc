"""Fuzz the scenario loader and the --set parser: bad input gives UavlocInputError (or FileNotFoundError), never
another exception, never a hang."""

import string

import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from sim.config.errors import UavlocInputError
from sim.config.scenario import apply_override, load_scenario
from sim.config.yaml_io import parse_yaml_value

FUZZ = settings(max_examples=200, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture])
KEYS = ["seed", "duration_s", "name", "wind", "steady", "speed_mps", "from_deg", "mission", "orbit", "radius_m",
        "camera", "fx_px", "telemetry", "heading_source", "gps", "rate_hz", "filters", "enabled", "scene", "file",
        "target", "gusts", "start_s", "aircraft", "fdm_rate_hz", "bogus", "base"]
scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
    st.text(string.printable, max_size=12), st.sampled_from(["yes", "no", "1:30", "017", "1e3", ".nan", "cw", "true"]),
)
documents = st.recursive(scalars, lambda kids: st.one_of(st.lists(kids, max_size=4),
                                                          st.dictionaries(st.sampled_from(KEYS), kids, max_size=5)),
                         max_leaves=25)
OK = (UavlocInputError, FileNotFoundError)


def _load(path):
    try:
        load_scenario(path)
    except OK:
        pass


@FUZZ
@given(doc=st.dictionaries(st.sampled_from(KEYS), documents, max_size=6))
def test_generated_mappings(tmp_path_factory, doc):
    doc.pop("base", None) if not isinstance(doc.get("base"), str) else None  # see the xfail test below
    f = tmp_path_factory.mktemp("fz") / "s.yaml"
    f.write_text(yaml.safe_dump(doc))
    _load(f)


@FUZZ
@given(text=st.text(string.printable + "\u00e9\u2603", max_size=200))
@example(text="a: 1\na: 2\n")
@example(text="{[")
@example(text="- 1\n- 2\n")
@example(text="&a [*a]")
def test_generated_text(tmp_path_factory, text):
    f = tmp_path_factory.mktemp("fz") / "t.yaml"
    f.write_text(text)
    _load(f)


@FUZZ
@given(raw=st.binary(max_size=200))
def test_generated_bytes(tmp_path_factory, raw):
    f = tmp_path_factory.mktemp("fz") / "b.yaml"
    f.write_bytes(raw)
    _load(f)


@FUZZ
@given(value=st.text(string.printable, max_size=40))
@example(value="[")
@example(value="{a: 1, a: 2}")
def test_parse_yaml_value(value):
    try:
        parse_yaml_value(value, "--set k")
    except UavlocInputError as exc:
        assert "--set k" in str(exc)


@FUZZ
@given(key=st.text(string.ascii_lowercase + "._", max_size=20), value=st.text(string.printable, max_size=30))
@example(key="wind.steady.speed_mps", value="[")
def test_apply_override_then_validate(key, value):
    try:
        load_scenario("thesis_orbit", [f"{key}={value}"])
    except OK:
        pass
    except yaml.YAMLError:  # the known gap below: only for values the strict parser reports by option
        with pytest.raises(UavlocInputError, match="--set"):
            parse_yaml_value(value, f"--set {key}={value}")


@pytest.mark.xfail(strict=True, raises=yaml.YAMLError,
                   reason="scenario.apply_override parses with yaml.safe_load; it must call parse_yaml_value")
def test_broken_set_value_is_an_input_error_KNOWN_GAP():
    apply_override({}, "wind.steady.speed_mps=[")


@pytest.mark.xfail(strict=True, raises=TypeError, reason="scenario.load_raw passes a non-text 'base' to Path()")
def test_non_text_base_is_an_input_error_KNOWN_GAP(tmp_path):
    f = tmp_path / "b.yaml"
    f.write_text("base: 5\n")
    with pytest.raises(UavlocInputError):
        load_scenario(f)
