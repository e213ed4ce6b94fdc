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
KEYS = [
    "seed",
    "duration_s",
    "name",
    "wind",
    "steady",
    "speed_mps",
    "from_deg",
    "mission",
    "orbit",
    "radius_m",
    "camera",
    "fx_px",
    "telemetry",
    "heading_source",
    "gps",
    "rate_hz",
    "filters",
    "enabled",
    "scene",
    "file",
    "target",
    "gusts",
    "start_s",
    "aircraft",
    "fdm_rate_hz",
    "bogus",
    "base",
]
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(string.printable, max_size=12),
    st.sampled_from(["yes", "no", "1:30", "017", "1e3", ".nan", "cw", "true"]),
)
documents = st.recursive(
    scalars, lambda kids: st.one_of(st.lists(kids, max_size=4), st.dictionaries(st.sampled_from(KEYS), kids, max_size=5)), max_leaves=25
)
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


def test_broken_set_value_is_an_input_error():  # was a KNOWN_GAP (yaml.safe_load in apply_override)
    with pytest.raises(UavlocInputError, match=r"--set 'wind.steady.speed_mps=\['.*not valid YAML"):
        apply_override({}, "wind.steady.speed_mps=[")


@pytest.mark.parametrize("base", ["5", "[a.yaml, b.yaml]", "{x: 1}", "''", "true"])
def test_non_text_base_is_an_input_error(tmp_path, base):  # was a KNOWN_GAP (TypeError from Path)
    f = tmp_path / "b.yaml"
    f.write_text(f"base: {base}\nname: x\n")
    with pytest.raises(UavlocInputError, match=r"b.yaml: key 'base': must be one scenario file"):
        load_scenario(f)
