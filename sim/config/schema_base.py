"""The one base of every schema model, and the one formatter of pydantic errors.

Scenario and scene files both report problems the same way: the file, the
dotted key path, what is wrong, and the closest valid key for a typo.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, ValidationError

from sim.config.errors import KeyedProblems
from sim.config.yaml_io import closest_key


class Strict(BaseModel):
    """Frozen, unknown keys are errors, and so are NaN and infinite numbers (reported by name)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def format_validation(source: str, exc: ValidationError, root: type[BaseModel], what: str = "the scenario") -> str:
    """One line per problem: ``key 'a.b.c': message (got value)``, with a typo hint for unknown keys."""
    lines: list[str] = []
    for err in exc.errors():
        keyed = (err.get("ctx") or {}).get("error")
        if isinstance(keyed, KeyedProblems):
            for loc, msg in keyed.problems:
                lines.append(f"  - key '{'.'.join(str(p) for p in (*err['loc'], *loc)) or '(top level)'}': {msg}")
            continue
        where = ".".join(str(p) for p in err["loc"]) or "(top level)"
        if err["type"] == "extra_forbidden":
            close, valid = closest_key(root, tuple(err["loc"]))
            hint = f"did you mean '{close}'?" if close else f"valid keys here: {', '.join(valid)}"
            lines.append(f"  - key '{where}': unknown key; {hint}")
        else:
            got = err.get("input")
            got_s = "" if isinstance(got, (dict, list)) else f" (got {got!r})"
            msg = err["msg"].removeprefix("Value error, ")
            if err["type"] == "finite_number" and isinstance(got, float):
                msg = f"is {'NaN' if got != got else 'infinite'}; give a finite number"
            lines.append(f"  - key '{where}': {msg}{got_s}")
    return "\n".join([f"{source}: {len(lines)} problem{'' if len(lines) == 1 else 's'} in {what}:"] + lines)


def key_row(key: str, field, value, type_name: str | None = None) -> str:
    """One row of a key reference table (docs/scenarios.md, docs/scenes.md): ``| `key` | type | `default` |
    limits | meaning |`` of a pydantic ``field`` whose default (as its parent holds it) is ``value``;
    ``type_name``: the type as shown, else the annotation's own text."""
    from typing import Literal, get_args, get_origin

    from pydantic import BaseModel

    ann = field.annotation
    tname = type_name if type_name is not None else str(ann).replace("typing.", "").replace("<class '", "").replace("'>", "")
    if get_origin(ann) is Literal:
        tname = " / ".join(map(str, get_args(ann)))
    tname = tname.replace("|", "or")
    default = value if value is not None else "null"
    if isinstance(default, BaseModel):
        default = default.model_dump(mode="json")
    elif isinstance(default, list) and default and isinstance(default[0], BaseModel):
        default = [d.model_dump(mode="json") for d in default]
    limits = " ".join(f"{k} {getattr(m, k)}" for m in field.metadata for k in ("gt", "ge", "lt", "le") if getattr(m, k, None) is not None)
    return f"| `{key}` | {tname} | `{default}` | {limits} | {field.description or ''} |"
