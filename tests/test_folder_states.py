"""A property test over folder states (#23): whatever a folder holds (nothing, a user's files, each
command's outputs, a half-written one of them, mixtures), no command that takes ``--out`` changes a
file it did not write, with or without ``--force``; it refuses (exit 2) or does its work (exit 0)."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402 (after the importorskip)
from hypothesis import strategies as st  # noqa: E402 (after the importorskip)

from sim.cli import main  # noqa: E402 (after the importorskip)

TINY = ["--duration", "5"]
COMMANDS = {
    "run": ["run", "thesis_orbit", "--no-render", *TINY, "--no-recording", "--no-plots", "--quiet"],
    "sweep": ["sweep", "thesis_orbit", "--grid", "wind.steady.speed_mps=0,2", "--seeds", "1", *TINY, "--quiet"],
    "study": ["study", "--seeds", "2", *TINY, "--json"],
    "compare": ["compare", "--rows", "thesis_orbit", "--methods", "thesis", "--seeds", "1", *TINY, "--no-all"],
    "budget": ["budget", "thesis_orbit", "--seeds", "1", *TINY, "--sources", "gps"],
}
USER_FILES = {  # a user's own files, some named as a command's outputs are
    "notes.txt": "mine\n",
    "results.csv": "my,own\n1,2\n",
    "runs.csv": "trial,value\nmine,1\n",
    "scenario.yaml": "name: my_own_notes\n",
}


@pytest.fixture(scope="module")
def templates(tmp_path_factory):
    """One folder of each command's own outputs, made by the command."""
    root = tmp_path_factory.mktemp("templates")
    out = {}
    for kind, args in COMMANDS.items():
        d = root / kind
        assert main([*args, "--out", str(d)]) == 0, kind
        out[kind] = d
    return out


# the names of the files each command writes (a user's file of such a name in its folder stands for its own)
OUTPUT_NAMES = {
    "run": {"scenario.yaml", "metrics.json", "samples.csv", "recording.rrd", "estimates.png", "convergence.png", "error.log"},
    "sweep": {"sweep.json", "runs.jsonl", "results.csv", "results.parquet", "summary.csv", "intervals.csv", "errors.png"},
    "study": {"study_manifest.json", "runs.jsonl", "runs.csv", "study.json"},
    "compare": {"comparison.json", "runs.jsonl", "runs.csv", "comparison.csv", "comparison.md"},
    "budget": {"budget_manifest.json", "runs.jsonl", "runs.csv", "budget.csv", "budget.md", "budget.png"},
}
PARTS = [*COMMANDS, *(f"half:{k}" for k in COMMANDS), *(f"user:{n}" for n in USER_FILES)]


def _make(d: Path, parts: list[str], templates: dict) -> None:
    d.mkdir()
    for part in parts:
        kind, _, what = part.partition(":")
        if kind == "user":
            (d / what).write_text(USER_FILES[what])
            continue
        src = templates[what if kind == "half" else kind]
        files = sorted(p for p in src.iterdir() if p.is_file())
        for p in files:
            shutil.copy2(p, d / p.name)
        if kind == "half":  # stopped while writing: its newest file cut in the middle
            newest = max(files, key=lambda p: (p.stat().st_mtime_ns, p.name))
            data = (d / newest.name).read_bytes()
            (d / newest.name).write_bytes(data[: len(data) // 2])


def _snapshot(d: Path) -> dict:
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(d.iterdir()) if p.is_file()}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    command=st.sampled_from(sorted(COMMANDS)),
    parts=st.lists(st.sampled_from(PARTS), max_size=3, unique=True),
    force=st.booleans(),
)
def test_no_command_changes_what_it_did_not_write(templates, command, parts, force, capsys):
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp) / "out"
        _make(d, parts, templates)
        before = _snapshot(d)
        code = main([*COMMANDS[command], "--out", str(d), *(["--force"] if force else [])])
        capsys.readouterr()
        assert code in (0, 2), (command, parts, force, code)  # done, or refused: never an internal error
        after = _snapshot(d)
        # What the command did not write never changes: a file of a name the command does not write, and any
        # file at all unless the folder held this command's outputs (whole or half-written) to go on with.
        mine = [p for p in parts if p in (command, f"half:{command}")]
        for name, was in before.items():
            if not mine or name not in OUTPUT_NAMES[command]:
                assert after.get(name) == was, (command, parts, force, name)  # not a byte, not a time stamp
        if not mine and parts:
            assert code == 2, (command, parts, force)  # only another's or a user's files: refused
