"""Project layout rules that the code must keep."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_localization_never_imports_sim_or_a_renderer():
    code = (
        "import sys, pkgutil, importlib, localization\n"
        "for m in pkgutil.iter_modules(localization.__path__): importlib.import_module('localization.' + m.name)\n"
        "bad = sorted(k for k in sys.modules if k == 'sim' or k.startswith(('sim.', 'pyrender', 'OpenGL', 'jsbsim')))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_fixed_top_level_layout():
    for d in ("sim", "aircraft", "scenes", "localization", "scenarios", "tests"):
        assert (ROOT / d).is_dir(), d
    assert (ROOT / "pyproject.toml").is_file()


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "make test" in readme and "make test" in ci
