"""`uavloc figures`: the README's viewer screenshot from the native rerun viewer, headless."""

import struct

import pytest

from sim.cli import main as cli_main
from sim.output import figures


def _unavailable() -> str | None:
    try:
        figures.check_headless_viewer()
    except figures.FiguresUnavailable as exc:
        return str(exc)
    return None


REASON = _unavailable()


def test_missing_vulkan_driver_names_the_debian_package(monkeypatch, capsys):
    monkeypatch.setattr(figures, "vulkan_icds", list)
    monkeypatch.setattr(figures, "_rerun_version", lambda exe: (0, 41, 0))
    if REASON and "Vulkan" not in REASON:
        pytest.skip(REASON)
    with pytest.raises(figures.FiguresUnavailable, match="apt-get install mesa-vulkan-drivers"):
        figures.check_headless_viewer()
    assert cli_main(["figures", "--check"]) == 1
    assert "mesa-vulkan-drivers" in capsys.readouterr().err


def test_an_old_rerun_names_the_version_needed(monkeypatch):
    monkeypatch.setattr(figures, "_rerun_version", lambda exe: (0, 22, 1))
    with pytest.raises(figures.FiguresUnavailable, match=r"rerun-sdk >= 0\.41"):
        figures.check_headless_viewer()


@pytest.mark.skipif(REASON is not None, reason=f"headless rerun viewer unavailable: {REASON}")
def test_figures_command_writes_a_png(tmp_path):
    out = tmp_path / "img"
    assert cli_main(["figures", "--out", str(out), "--run-dir", str(tmp_path / "run"), "--duration", "8", "--size", "800x450"]) == 0
    png = (out / "rerun_viewer.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    w, h = struct.unpack(">II", png[16:24])
    assert (w, h) in ((800, 450), (1600, 900))  # logical points, times the scale factor if any


def test_figures_write_next_to_the_run_or_the_recording_never_into_the_source_tree(tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(figures, "make_figures", lambda out, **kw: seen.append((out, kw)) or [])
    monkeypatch.chdir(tmp_path)  # as a user runs it from another folder
    assert cli_main(["figures", "--run-dir", "runs/demo"]) == 0
    rec = tmp_path / "elsewhere" / "recording.rrd"
    rec.parent.mkdir()
    rec.write_bytes(b"")
    assert cli_main(["figures", "--recording", str(rec)]) == 0
    assert [str(o) for o, _ in seen] == ["runs/demo", str(rec.parent)]
    assert not (tmp_path / "docs").exists()
