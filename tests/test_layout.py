"""Project layout rules: the folders by role, and which role may import which.

The import rules are read from the source (every ``import``/``from`` statement,
also those inside functions), so a lazy import cannot hide a wrong direction.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# package -> packages it must never import (directly or lazily)
FORBIDDEN = {
    "localization": ("sim",),
    "sim.config": ("sim.vehicle", "sim.sensors", "sim.scene", "sim.ground", "sim.output", "sim.experiments", "sim.cli",
                   "sim.loop", "sim.world"),
    "sim.vehicle": ("sim.sensors", "sim.ground", "sim.output", "sim.experiments", "sim.cli", "sim.loop", "sim.world"),
    "sim.scene": ("sim.vehicle", "sim.sensors", "sim.ground", "sim.output", "sim.experiments", "sim.cli", "sim.loop",
                  "sim.world"),
    "sim.sensors": ("sim.ground", "sim.output", "sim.experiments", "sim.cli", "sim.loop", "sim.world"),
    # the ground station is configured by frozen configs (sim/ground/config.py) made in sim.world: no schema
    "sim.ground": ("sim.experiments", "sim.cli", "sim.world", "sim.sensors.camera", "sim.sensors.rendered_camera",
                   "sim.config", "sim.output"),
    "sim.output": ("sim.cli",),
    "sim.experiments": ("sim.cli",),
    "sim.harness": ("sim.cli",),
    "uavloc": ("sim.cli",),  # the public package is a library face: it never prints or exits
}
# the flight system never imports the harness (truth, scoring, tolerance rules)
for _pkg in ("sim.config", "sim.vehicle", "sim.scene", "sim.sensors", "sim.ground"):
    FORBIDDEN[_pkg] += ("sim.harness",)
ROLE_PACKAGES = ("cli", "config", "vehicle", "sensors", "scene", "ground", "output", "experiments", "harness")


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return out


def _sources():
    return sorted(p for d in ("sim", "localization", "uavloc") for p in (ROOT / d).rglob("*.py"))


def test_role_packages_and_at_most_four_modules_directly_in_sim():
    for d in ROLE_PACKAGES:
        assert (ROOT / "sim" / d / "__init__.py").is_file(), d
    top = sorted(p.name for p in (ROOT / "sim").glob("*.py"))
    assert set(top) <= {"__init__.py", "loop.py", "world.py", "roles.py"}, top
    assert (ROOT / "localization" / "estimators" / "template.py").is_file()


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_import_directions(path):
    mod = _module_name(path)
    rules = [bad for pkg, bad in FORBIDDEN.items() if mod == pkg or mod.startswith(pkg + ".")]
    for lineno, name in _imports(path):
        for bad in (b for r in rules for b in r):
            assert not (name == bad or name.startswith(bad + ".")), f"{path.name}:{lineno}: {mod} imports {name}"
    if not mod.startswith("sim.cli"):
        assert not any(n == "sim.cli" or n.startswith("sim.cli.") for _, n in _imports(path)), mod


def test_localization_never_imports_sim_or_a_renderer():
    code = (
        "import sys, pkgutil, importlib, localization, localization.estimators\n"
        "for pkg in (localization, localization.estimators):\n"
        "    for m in pkgutil.iter_modules(pkg.__path__): importlib.import_module(pkg.__name__ + '.' + m.name)\n"
        "bad = sorted(k for k in sys.modules if k == 'sim' or k.startswith(('sim.', 'pyrender', 'OpenGL', 'jsbsim')))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_fixed_top_level_layout():
    for d in ("sim", "aircraft", "scenes", "localization", "scenarios", "tests"):
        assert (ROOT / d).is_dir(), d
    assert (ROOT / "pyproject.toml").is_file()


def test_the_public_package_is_thin_and_packaged():
    """``uavloc/`` (``import uavloc``) is the library face: packaged, one thin module over ``sim``."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+

    assert sorted(p.name for p in (ROOT / "uavloc").iterdir() if p.suffix == ".py") == ["__init__.py"]
    with open(ROOT / "pyproject.toml", "rb") as fh:
        include = tomllib.load(fh)["tool"]["setuptools"]["packages"]["find"]["include"]
    assert {"sim*", "localization*", "uavloc*"} <= set(include), include


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "make test" in readme and "make test" in ci


def test_the_rule_checker_catches_a_wrong_direction(tmp_path):
    bad = tmp_path / "x.py"
    bad.write_text("def f():\n    from sim.ground.station import GroundStation\n")
    assert (2, "sim.ground.station") in _imports(bad)
