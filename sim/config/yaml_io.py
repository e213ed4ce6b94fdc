"""Reading YAML configuration (scenarios, scenes): mappings, deep merges and typo hints.

One implementation for every schema-validated file, so that both report
problems the same way: the file, the dotted key path, and the closest valid key.
"""

from __future__ import annotations

import copy
import difflib
import typing
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel

from sim.config.errors import UavlocInputError


def read_yaml_mapping(path: Path, what: str = "the top level must be a mapping of keys") -> dict:
    """The YAML file at ``path`` as a dict ({} for an empty file); UavlocInputError if it is not a mapping."""
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise UavlocInputError(f"{path}: not valid YAML: {exc}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UavlocInputError(f"{path}: {what}, got {type(data).__name__}")
    return data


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
