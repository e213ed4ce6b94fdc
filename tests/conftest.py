"""Shared fixtures and markers.

Markers: ``render`` (needs the EGL offscreen renderer; skipped, with the Debian
packages to install, when Mesa's EGL is missing) and ``slow`` (long runs: the
default ``make test`` leaves them out, ``make test-slow`` runs them).
Fixtures: ``home`` (the flight-test home), ``make_fdm`` (a JSBSim Zagi factory),
``run`` (fly a shipped scenario with overrides, analytic camera by default), ``user_plugin`` (install a
plug-in module from its source, outside the repository, as PYTHONPATH=elsewhere would).
"""

from __future__ import annotations

import ctypes.util
import functools
import glob

import pytest

RENDER_MODULES = {"test_camera.py", "test_camera_snapshot.py"}
RENDER_FIXTURES = {"ideal_rendered_run"}


@functools.lru_cache(maxsize=1)
def egl_missing() -> str | None:
    """Why the EGL renderer cannot start here, or None if it can."""
    if ctypes.util.find_library("EGL") is None:
        return "libEGL not found"
    if not glob.glob("/usr/lib/*/dri/swrast_dri.so") and not glob.glob("/usr/lib/*/dri/*_dri.so"):
        return "Mesa's DRI software rasteriser not found"
    return None


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in RENDER_MODULES or RENDER_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.render)
    why = egl_missing()
    if why is None:
        return
    skip = pytest.mark.skip(
        reason=f"EGL offscreen rendering unavailable ({why}): apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgl1"
    )
    for item in items:
        if "render" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def home():
    """(lat_deg, lon_deg, alt_m) of the flight tests: BYU's field at sea-level height."""
    from sim.vehicle.flight import HOME

    return HOME


@pytest.fixture
def make_fdm(home):
    """``make_fdm(**kw)``: a ZagiFDM at ``home`` (60 m, 13 m/s by default), closed after the test."""
    from sim.vehicle.fdm import ZagiFDM

    made = []

    def make(**kw):
        kw.setdefault("altitude_m", 60.0)
        fdm = ZagiFDM(*home, **kw)
        made.append(fdm)
        return fdm

    yield make
    for fdm in made:
        close = getattr(fdm, "close", None)
        if close is not None:
            close()


@pytest.fixture
def run():
    """``run(name, *overrides, render=False)``: fly a scenario closed loop; returns (RunResult, metrics)."""
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario
    from sim.output.run_folder import compute_metrics

    def fly(name: str, *overrides: str, render: bool = False):
        res = run_scenario(load_scenario(name, list(overrides)), render=render)
        return res, compute_metrics(res)

    return fly


@pytest.fixture
def imported_by_short_run():
    """``imported_by_short_run(render, prefixes) -> (frames, detections, sorted top-level modules among
    prefixes)`` that a fresh interpreter imported for a 1.2 s thesis_orbit run."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]

    def probe(render: bool, prefixes: tuple[str, ...]):
        code = (
            "import sys\nfrom sim.config.scenario import load_scenario\nfrom sim.loop import run_scenario\n"
            f"res = run_scenario(load_scenario('thesis_orbit', ['duration_s=1.2']), render={render})\n"
            f"mods = sorted({{m.split('.')[0] for m in sys.modules}} & set({prefixes!r}))\n"
            "print(res.frames, res.detections, ','.join(mods))"
        )
        out = subprocess.run(
            [sys.executable, "-c", code],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=300,
            env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
        )
        assert out.returncode == 0, out.stderr
        frames, detections, mods = (out.stdout.strip().splitlines()[-1].split(" ") + [""])[:3]
        return int(frames), int(detections), [m for m in mods.split(",") if m]

    return probe


@pytest.fixture
def user_plugin(tmp_path_factory, monkeypatch):
    """``install(module, source) -> Path``: write ``source`` (dedented) as ``module.py`` in a fresh folder
    outside the repository and put that folder first on sys.path for this test; the file's path."""
    import textwrap

    def install(module: str, source: str):
        folder = tmp_path_factory.mktemp("user")
        path = folder / f"{module}.py"
        path.write_text(textwrap.dedent(source))
        monkeypatch.syspath_prepend(str(folder))
        return path

    return install
