"""Errors the CLI turns into exit code 2 (bad input). Library code raises them."""

from __future__ import annotations


class UavlocInputError(ValueError):
    """Bad user input: names the file, the key and the fix in its message."""
