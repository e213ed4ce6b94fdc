"""A full disk is a clear error, exit 1, and whatever could be written is kept (#23); a second SIGTERM
still ends the process. ``UAVLOC_DISK_FREE_BYTES`` stands for the free space (sim.output.outdir.disk_full);
the real thing, a 600 kB tmpfs filled up, runs where the tests may mount one (root)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from sim.config.scenario import load_scenario
from sim.harness.run_folder import fly_to_folder
from sim.output.outdir import DiskFullError, disk_full

ROOT = Path(__file__).resolve().parents[1]


def test_disk_full_reads_the_free_space(tmp_path, monkeypatch):
    assert not disk_full(tmp_path)  # the test machine's disk has room
    assert not disk_full(tmp_path / "not" / "made" / "yet")  # its nearest existing parent's disk
    monkeypatch.setenv("UAVLOC_DISK_FREE_BYTES", "1000")
    assert disk_full(tmp_path)


@pytest.mark.parametrize("render", [False, True], ids=["no-render (output worker)", "rendered (in-process recorder)"])
def test_a_full_disk_fails_the_run_clearly_and_keeps_what_was_written(tmp_path, monkeypatch, render):
    monkeypatch.setenv("UAVLOC_DISK_FREE_BYTES", "0")  # the recording cannot be opened
    out = tmp_path / "run"
    res = fly_to_folder(load_scenario("thesis_orbit", ["duration_s=4"]), out, render=render, plots=False)
    assert res.status == "failed" and res.exit_code == 1
    assert isinstance(res.error, DiskFullError) and "is full" in str(res.error) and "free some space" in str(res.error)
    assert (out / "scenario.yaml").is_file()  # written before: kept
    assert not list(out.glob("*.tmp"))  # no half-written temporary left behind


def _tmpfs(path: Path, size: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True).returncode == 0


@pytest.mark.parametrize("fill_kb", [300, 560], ids=["fills while recording", "fills while writing samples"])
def test_a_really_full_disk_ends_the_command_with_exit_1_not_a_hang(tmp_path, fill_kb):
    disk = tmp_path / "disk"
    if not _tmpfs(disk, "600k"):
        pytest.skip("needs root to mount a small tmpfs")
    try:
        (disk / "pad").write_bytes(b"\0" * (fill_kb * 1024))
        out = disk / "run"
        cmd = [sys.executable, "-c", "from sim.cli import main; raise SystemExit(main())", "run", "thesis_orbit",
               "--no-render", "--duration", "60", "--quiet", "--out", str(out)]  # the command as typed # fmt: skip
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)  # a hang fails here
        assert p.returncode == 1, p.stderr
        assert "is full" in p.stderr and "internal error" not in p.stderr
        assert (out / "scenario.yaml").is_file() and (out / "samples.csv").is_file()
        assert not list(out.glob("*.tmp"))
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


def test_after_the_first_sigterm_a_second_one_ends_the_process(tmp_path, monkeypatch):
    """The first SIGTERM stops the flight and writes the outputs; a second must not be ignored (a writing
    that hangs could otherwise never be stopped): the handler hands SIGTERM back to the default."""
    from sim.output import run_folder

    seen = []
    real_close = run_folder.SampleStream.close

    def close(self):
        seen.append(signal.getsignal(signal.SIGTERM))
        return real_close(self)

    monkeypatch.setattr(run_folder.SampleStream, "close", close)
    before = signal.getsignal(signal.SIGTERM)

    def progress(t, total):
        if t >= 2.0:
            os.kill(os.getpid(), signal.SIGTERM)

    res = fly_to_folder(load_scenario("thesis_orbit", ["duration_s=20"]), tmp_path / "r", render=False, recording=False,
                        plots=False, progress=progress, sigterm=True)  # aligned by hand # fmt: skip
    assert res.status == "interrupted"
    assert seen and seen[0] == signal.SIG_DFL  # while the outputs were written: a second SIGTERM ends it
    assert signal.getsignal(signal.SIGTERM) == before  # restored after the run


@pytest.mark.parametrize("kind", ["dangling", "loop"])
@pytest.mark.parametrize(
    "command",
    [
        ["run", "thesis_orbit", "--no-render", "--duration", "3", "--quiet"],
        ["sweep", "thesis_orbit", "--grid", "wind.steady.speed_mps=0", "--seeds", "1", "--duration", "3", "--quiet"],
        ["budget", "thesis_orbit", "--seeds", "1", "--duration", "3", "--sources", "gps"],
    ],
    ids=["run", "sweep", "budget"],
)
def test_an_out_that_is_a_dangling_or_looping_symlink_is_an_input_error(tmp_path, kind, command, capsys):
    """(#23) it was an internal error (FileExistsError) after the scenario had been read."""
    from sim.cli import main

    link = tmp_path / kind
    link.symlink_to(tmp_path / "nowhere" if kind == "dangling" else link)
    assert main([*command, "--out", str(link)]) == 2
    err = capsys.readouterr().err
    assert "is a symbolic link that" in err and ("loops" if kind == "loop" else "does not exist") in err
    assert link.is_symlink() and not link.exists()  # left as it was
