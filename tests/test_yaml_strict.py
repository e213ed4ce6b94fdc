"""Strict YAML: duplicate keys, empty and binary files, YAML 1.1 quirks, --set values, NaN by name."""

import math

import pytest
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from sim.config.errors import UavlocInputError
from sim.config.scenario import load_scenario
from sim.config.yaml_io import loads_strict, parse_yaml_value, read_yaml_mapping, reject_non_finite
from sim.scene.scene import load_scene


def test_duplicate_key_names_file_key_and_both_lines(tmp_path):
    f = tmp_path / "dup.yaml"
    f.write_text("base: thesis_orbit\nmission:\n  orbit:\n    radius_m: 40\n    direction: cw\n    radius_m: 60\n")
    with pytest.raises(UavlocInputError) as e:
        load_scenario(f)
    msg = str(e.value)
    assert str(f) in msg and "'radius_m'" in msg and "line 4" in msg and "line 6" in msg


def test_duplicate_key_in_a_scene_file(tmp_path):
    f = tmp_path / "scene.yaml"
    f.write_text("name: s\nname: t\n")
    with pytest.raises(UavlocInputError, match=r"scene.yaml.*duplicate key 'name'.*line 1.*line 2"):
        load_scene(f)


def test_merge_keys_may_be_overridden():
    assert loads_strict("a: &x {p: 1, q: 2}\nb:\n  <<: *x\n  q: 3\n") == {"a": {"p": 1, "q": 2}, "b": {"p": 1, "q": 3}}


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n# and another\n", "---\n", "~\n"])
def test_empty_or_comment_only_file_is_an_error(tmp_path, text):
    f = tmp_path / "empty.yaml"
    f.write_text(text)
    with pytest.raises(UavlocInputError, match=r"empty\.yaml: the file is empty"):
        read_yaml_mapping(f)
    with pytest.raises(UavlocInputError, match="empty"):
        load_scenario(f)


def test_binary_and_non_utf8_files_are_named(tmp_path):
    b = tmp_path / "img.yaml"
    b.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")
    with pytest.raises(UavlocInputError, match=r"img\.yaml: not a text file \(NUL byte at offset 8\)"):
        load_scenario(b)
    latin = tmp_path / "latin1.yaml"
    latin.write_bytes("name: caf\u00e9\n".encode("latin-1"))
    with pytest.raises(UavlocInputError, match=r"latin1\.yaml: not UTF-8 text \(byte 0xe9 at offset 9, line 1\)"):
        load_scenario(latin)
    bom = tmp_path / "bom.yaml"
    bom.write_bytes("\ufeffbase: thesis_orbit\nseed: 4\n".encode("utf-8"))
    assert load_scenario(bom).seed == 4  # a UTF-8 byte-order mark is fine


def test_broken_yaml_names_file_and_line(tmp_path):
    f = tmp_path / "broken.yaml"
    f.write_text("base: thesis_orbit\nwind:\n  steady: {speed_mps: 3\n")
    with pytest.raises(UavlocInputError, match=r"broken\.yaml: not valid YAML: line \d+"):
        load_scenario(f)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("yes", "yes"),
        ("no", "no"),
        ("on", "on"),
        ("off", "off"),
        ("y", "y"),  # YAML 1.1 booleans stay text
        ("true", True),
        ("False", False),
        ("TRUE", True),
        ("017", 17),
        ("0o17", 15),
        ("0x1f", 31),
        ("-5", -5),  # decimal unless prefixed
        ("1:30", "1:30"),
        ("1_000", "1_000"),
        ("2024-01-01", "2024-01-01"),  # no base 60, no timestamps
        ("1e3", 1000.0),
        ("2.5", 2.5),
        (".5", 0.5),
        ("-1.5e-2", -0.015),
        ("~", None),
        ("null", None),
    ],
)
def test_scalar_dialect(text, expected):
    got = loads_strict(f"k: {text}")["k"]
    assert got == expected and type(got) is type(expected)


def test_yaml11_booleans_still_work_for_boolean_keys_and_stay_text_for_strings(tmp_path):
    f = tmp_path / "quirks.yaml"
    f.write_text("base: thesis_orbit\nname: no\ntelemetry: {gps: {predict: no}}\nlogging: {recording: off}\nduration_s: 1e2\n")
    s = load_scenario(f)
    assert s.telemetry.gps.predict is False and s.logging.recording is False and s.name == "no"
    assert s.duration_s == 100.0


def test_parse_yaml_value_names_the_option():
    assert parse_yaml_value("[1, 2]", "--set a=[1, 2]") == [1, 2]
    assert parse_yaml_value("  ", "--set a=") == ""
    with pytest.raises(UavlocInputError, match=r"--set 'wind.steady.speed_mps=\[': the value '\[' is not valid YAML"):
        parse_yaml_value("[", "--set 'wind.steady.speed_mps=['")
    with pytest.raises(UavlocInputError, match="duplicate key 'a'"):
        parse_yaml_value("{a: 1, a: 2}", "--grid x")


def test_nan_is_reported_as_nan_not_too_large():
    assert reject_non_finite(3.0, "x") == 3.0 and reject_non_finite([1.0, 2], "x") == [1.0, 2]
    with pytest.raises(ValueError, match=r"wind.steady.speed_mps is NaN \(nan\); give a finite number"):
        reject_non_finite(math.nan, "wind.steady.speed_mps")
    with pytest.raises(ValueError, match="is infinite"):
        reject_non_finite((0.0, -math.inf), "gust")

    class M(BaseModel):  # the way scenario.py is to use it (a before-validator on every field)
        model_config = ConfigDict(extra="forbid")
        speed_mps: float = Field(0.0, ge=0, le=30)

        @field_validator("*", mode="before")
        @classmethod
        def _finite(cls, v, info):
            return reject_non_finite(v, info.field_name)

    with pytest.raises(ValidationError) as e:
        M.model_validate(loads_strict("speed_mps: .nan"))
    assert "speed_mps is NaN" in str(e.value) and "less than" not in str(e.value)
    assert M.model_validate(loads_strict("speed_mps: 3")).speed_mps == 3.0
