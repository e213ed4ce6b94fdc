"""Where the repository's data folders are: the project runs from its checkout."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
SCENARIO_DIR = REPO_ROOT / "scenarios"
SCENE_DIR = REPO_ROOT / "scenes"
AIRCRAFT_DIR = REPO_ROOT / "aircraft"
