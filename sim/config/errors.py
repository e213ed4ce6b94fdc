"""Errors the CLI turns into exit code 2 (bad input). Library code raises them."""

from __future__ import annotations


class UavlocInputError(ValueError):
    """Bad user input: names the file, the key and the fix in its message."""


class KeyedProblems(ValueError):
    """Several problems a model validator found at once, each at its own key path.

    ``problems``: (key path tuple relative to the validated model, message). Raised inside a pydantic
    validator it arrives in the ValidationError's ``ctx``, and :func:`sim.config.schema_base.format_validation`
    reports one line per problem at its own key (not at the model's)."""

    def __init__(self, problems: list[tuple[tuple, str]]):
        self.problems = list(problems)
        super().__init__("; ".join(f"{'.'.join(map(str, loc))}: {msg}" for loc, msg in self.problems))
