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
