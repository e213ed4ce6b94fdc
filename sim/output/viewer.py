"""Where the rerun viewer executable is (installed with rerun-sdk)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from sim.config.errors import UavlocInputError


def rerun_executable() -> Path:
    """The `rerun` viewer installed with rerun-sdk: next to this Python, else on PATH."""
    here = Path(sys.executable).parent
    for name in ("rerun", "rerun.exe"):
        if (here / name).is_file():
            return here / name
    found = shutil.which("rerun")
    if found:
        return Path(found)
    raise UavlocInputError(f"the rerun viewer was not found next to {sys.executable} nor on PATH; install rerun-sdk in this environment")
