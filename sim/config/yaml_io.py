"""Reading YAML configuration (scenarios, scenes): mappings, deep merges and typo hints.

One implementation for every schema-validated file, so that both report
problems the same way: the file, the dotted key path, and the closest valid key.

The YAML dialect is strict and YAML-1.2-like (:class:`StrictLoader`):

- a key given twice in one mapping is an error naming the file, the key and
  both lines (PyYAML silently keeps the last one); ``<<:`` merge keys may still
  be overridden;
- only ``true``/``false`` (any case) are booleans. YAML 1.1's ``yes``, ``no``,
  ``on``, ``off``, ``y``, ``n`` stay strings: pydantic still reads them as
  booleans where the schema wants a boolean, and a string key keeps them as
  text (``direction: no`` is not silently ``False``);
- integers are decimal (``017`` is 17, not octal 15), or ``0x``/``0o``/``0b``
  prefixed; no base-60 numbers (``1:30`` stays the string "1:30", not 90) and
  no ``_`` separators (``1_000`` is a string);
- floats follow YAML 1.2: ``1e3`` is the float 1000.0 (PyYAML: the string
  "1e3"); ``.inf``, ``-.inf``, ``.nan`` are floats (the schema rejects them by
  name, see :func:`reject_non_finite`);
- no implicit timestamps (``2024-01-01`` stays a string).

An empty or comment-only file is an error, not "all defaults"; a file that is
not UTF-8 text (or contains NUL bytes) is an error naming the file and the byte.
"""

from __future__ import annotations

import copy
import difflib
import math
import re
import typing
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel

from sim.config.errors import UavlocInputError

# --- the strict loader -------------------------------------------------------------------

_BOOL = "tag:yaml.org,2002:bool"
_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"
_DROPPED = {_BOOL, _INT, _FLOAT, "tag:yaml.org,2002:timestamp", "tag:yaml.org,2002:value"}

_BOOL_RE = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
_INT_RE = re.compile(r"^(?:[-+]?[0-9]+|0x[0-9a-fA-F]+|0o[0-7]+|0b[01]+)$")
_FLOAT_RE = re.compile(
    r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
    r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
)


class StrictLoader(yaml.SafeLoader):
    """SafeLoader with duplicate-key errors and YAML 1.2 core scalars (see the module docstring)."""


StrictLoader.yaml_implicit_resolvers = {
    ch: [(tag, rx) for tag, rx in lst if tag not in _DROPPED] for ch, lst in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
StrictLoader.add_implicit_resolver(_BOOL, _BOOL_RE, list("tTfF"))
StrictLoader.add_implicit_resolver(_INT, _INT_RE, list("-+0123456789"))
StrictLoader.add_implicit_resolver(_FLOAT, _FLOAT_RE, list("-+0123456789."))


def _construct_bool(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> bool:
    return loader.construct_scalar(node).lower() == "true"


def _construct_int(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> int:
    text = loader.construct_scalar(node)
    sign = -1 if text.startswith("-") else 1
    text = text.lstrip("+-")
    for prefix, base in (("0x", 16), ("0o", 8), ("0b", 2)):
        if text.startswith(prefix):
            return sign * int(text[2:], base)
    return sign * int(text, 10)


def _construct_float(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> float:
    text = loader.construct_scalar(node).lower()
    if text.endswith(".inf"):
        return -math.inf if text.startswith("-") else math.inf
    if text == ".nan":
        return math.nan
    return float(text)


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue
        key = loader.construct_object(key_node, deep=True)
        try:
            first = seen.get(key)
        except TypeError:  # unhashable key: the base constructor reports it with its mark
            continue
        line = key_node.start_mark.line + 1
        if first is not None:
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"duplicate key {key!r} (first given on line {first}, again on line {line}); "
                "a key may appear once per mapping: delete one of them",
                key_node.start_mark,
            )
        seen[key] = line
    loader.flatten_mapping(node)
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


def _construct_yaml_map(loader: yaml.SafeLoader, node: yaml.MappingNode):
    data: dict = {}
    yield data
    data.update(_construct_mapping(loader, node))


StrictLoader.add_constructor(_BOOL, _construct_bool)
StrictLoader.add_constructor(_INT, _construct_int)
StrictLoader.add_constructor(_FLOAT, _construct_float)
StrictLoader.add_constructor("tag:yaml.org,2002:map", _construct_yaml_map)


def _describe(exc: yaml.YAMLError) -> str:
    """'line L, column C: problem (context ...)' for a PyYAML error, without PyYAML's '<unicode string>'."""
    if isinstance(exc, yaml.MarkedYAMLError):
        parts = []
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        if exc.context:
            ctx_mark = exc.context_mark
            ctx_at = f" (line {ctx_mark.line + 1})" if ctx_mark is not None and ctx_mark is not mark else ""
            parts.append(f"{exc.context}{ctx_at}")
        if exc.problem:
            parts.append(exc.problem)
        return where + ", ".join(parts)
    return str(exc)


def loads_strict(text: str) -> Any:
    """Parse one YAML document with :class:`StrictLoader` (raises yaml.YAMLError)."""
    return yaml.load(text, Loader=StrictLoader)  # noqa: S506 (StrictLoader is a SafeLoader)


def read_yaml_text(path: Path) -> str:
    """The file's text; UavlocInputError naming the file if it is binary or not UTF-8."""
    try:
        raw = Path(path).read_bytes()
    except IsADirectoryError:
        raise UavlocInputError(f"{path}: is a directory, not a YAML file") from None
    nul = raw.find(b"\x00")
    if nul >= 0:
        raise UavlocInputError(f"{path}: not a text file (NUL byte at offset {nul}); give a YAML file") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise UavlocInputError(
            f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}, line {line}); save the file as UTF-8"
        ) from None


def read_yaml_mapping(path: Path, what: str = "the top level must be a mapping of keys") -> dict:
    """The YAML file at ``path`` as a dict; UavlocInputError (naming the file) if it is not valid
    strict YAML, empty or comment-only, or not a mapping."""
    text = read_yaml_text(path)
    try:
        data = loads_strict(text)
    except yaml.YAMLError as exc:
        raise UavlocInputError(f"{path}: not valid YAML: {_describe(exc)}") from None
    except RecursionError:
        raise UavlocInputError(f"{path}: YAML nested too deeply") from None
    if data is None:
        raise UavlocInputError(
            f"{path}: the file is empty (only whitespace or comments): {what}, e.g. 'base: thesis_orbit' to start from a shipped scenario"
        )
    if not isinstance(data, dict):
        raise UavlocInputError(f"{path}: {what}, got {type(data).__name__}")
    return data


def parse_yaml_value(text: str, what: str) -> Any:
    """One command-line value (``--set key=VALUE``, ``--grid key=V1,V2``) parsed as strict YAML.

    ``what`` names the option in the error, e.g. ``"--set 'wind.steady.speed_mps=['"``. Empty text
    is the empty string (as before); broken YAML raises UavlocInputError naming the option and
    suggesting quotes.
    """
    if not text.strip():
        return ""
    try:
        return loads_strict(text)
    except yaml.YAMLError as exc:
        raise UavlocInputError(
            f"{what}: the value {text!r} is not valid YAML ({_describe(exc)}); quote it for a string, e.g. key='\"text\"'"
        ) from None
    except RecursionError:
        raise UavlocInputError(f"{what}: the value is nested too deeply") from None


def reject_non_finite(value: Any, what: str = "value") -> Any:
    """``value`` unchanged unless it is a NaN or infinite float (also inside lists/tuples):
    then ValueError saying so by name ("is NaN", "is infinite"), never "too large".

    For pydantic as a ``mode="before"`` validator (the ValueError becomes the key's message), or
    anywhere a number from the user is checked by hand; see docs/reliability.md.
    """
    if isinstance(value, float) and not math.isfinite(value):
        kind = "NaN" if math.isnan(value) else "infinite"
        raise ValueError(f"{what} is {kind} ({value!r}); give a finite number")
    if isinstance(value, (list, tuple)):
        for v in value:
            reject_non_finite(v, what)
    return value


def deep_merge(base: dict, over: dict) -> dict:
    """A new dict: ``over`` merged into ``base``, nested mappings merged key by key (inputs untouched)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def keys_at(root: type[BaseModel], loc: tuple) -> list[str]:
    """Field names of the model holding the key at ``loc`` under ``root`` (list indices and Optional unwrapped)."""
    model: Any = root
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(part) if hasattr(model, "model_fields") else None
        if field is None:
            return []
        ann = field.annotation
        for arg in (ann, *typing.get_args(ann)):
            if isinstance(arg, type) and issubclass(arg, BaseModel):
                model = arg
                break
        else:
            return []
    return list(getattr(model, "model_fields", {}))


def closest_key(root: type[BaseModel], loc: tuple) -> tuple[str | None, list[str]]:
    """(the valid key closest to the unknown key at ``loc`` or None, all valid keys at that level)."""
    keys = keys_at(root, loc)
    close = difflib.get_close_matches(str(loc[-1]), keys, n=1)
    return (close[0] if close else None), keys
