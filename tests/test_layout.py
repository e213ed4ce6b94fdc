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
    "sim.config": (
        "sim.vehicle",
        "sim.sensors",
        "sim.scene",
        "sim.ground",
        "sim.output",
        "sim.experiments",
        "sim.cli",
        "sim.loop",
        "sim.world",
    ),
    "sim.vehicle": ("sim.sensors", "sim.ground", "sim.output", "sim.experiments", "sim.cli", "sim.loop", "sim.world"),
    "sim.scene": ("sim.vehicle", "sim.sensors", "sim.ground", "sim.output", "sim.experiments", "sim.cli", "sim.loop", "sim.world"),
    "sim.sensors": ("sim.ground", "sim.output", "sim.experiments", "sim.cli", "sim.loop", "sim.world"),
    # the ground station is configured by frozen configs (sim/ground/config.py) made in sim.world: no schema
    "sim.ground": (
        "sim.experiments",
        "sim.cli",
        "sim.world",
        "sim.sensors.camera",
        "sim.sensors.rendered_camera",
        "sim.config",
        "sim.output",
    ),
    "sim.output": ("sim.cli",),
    "sim.experiments": ("sim.cli",),
    "sim.harness": ("sim.cli",),
    "uavloc": ("sim.cli",),  # the public package is a library face: it never prints or exits
}
# the flight system never imports the harness (truth, scoring, tolerance rules)
for _pkg in ("sim.config", "sim.vehicle", "sim.scene", "sim.sensors", "sim.ground"):
    FORBIDDEN[_pkg] += ("sim.harness",)
ROLE_PACKAGES = ("cli", "config", "vehicle", "sensors", "scene", "ground", "output", "experiments", "harness")

# One config boundary (#20): the scenario file's schema modules (pydantic) are read by sim/world.py,
# which makes each component's small frozen config; the components themselves never import them.
# (sim.config.errors, .paths, .limits and .gauss_markov hold no schema classes and stay allowed.)
SCHEMA_MODULES = (
    "sim.config.scenario",
    "sim.config.error_spec",
    "sim.config.faults_spec",
    "sim.config.motion_spec",
    "sim.config.camera_error_spec",
)
# packages/modules whose modules import none of SCHEMA_MODULES (directly or lazily): every runtime module
# but sim.world (the one config boundary) and the harness and tools around the loop
SCHEMA_FREE = ("sim.vehicle", "sim.sensors", "sim.scene", "sim.ground", "sim.loop", "sim.roles")
SCHEMA_FREE_EXCEPT = ("sim.scene.config", "sim.scene.scene")  # the scene FILE's own schema and its loader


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


def _schema_imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import of a schema module in ``path``; ``from sim.config import scenario``
    counts as ``sim.config.scenario``."""
    tree = ast.parse(path.read_text(), str(path))
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names += [(node.lineno, node.module)] + [(node.lineno, f"{node.module}.{a.name}") for a in node.names]
    return sorted({(n, s) for n, m in names for s in SCHEMA_MODULES if m == s or m.startswith(s + ".")})


def _schema_free(mod: str) -> bool:
    inside = any(mod == p or mod.startswith(p + ".") for p in SCHEMA_FREE)
    return inside and not any(mod == e or mod.startswith(e + ".") for e in SCHEMA_FREE_EXCEPT)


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


@pytest.mark.parametrize("path", [p for p in _sources() if _schema_free(_module_name(p))], ids=lambda p: str(p.relative_to(ROOT)))
def test_components_never_import_the_scenario_schema(path):
    bad = _schema_imports(path)
    assert not bad, (
        f"{path.relative_to(ROOT)} imports the scenario schema ({', '.join(f'line {n}: {m}' for n, m in bad)}); "
        "take a small frozen config that sim/world.py makes from the spec"
    )


def test_the_schema_checker_catches_a_schema_import(tmp_path):
    bad = tmp_path / "x.py"
    bad.write_text(
        "from sim.config import errors, limits\n"
        "def f():\n    from sim.config.scenario import GimbalSpec\n"
        "    from sim.config import faults_spec\n    import sim.config.motion_spec as m\n"
    )
    assert _schema_imports(bad) == [(3, "sim.config.scenario"), (4, "sim.config.faults_spec"), (5, "sim.config.motion_spec")]
    assert _schema_free("sim.sensors.gimbal") and _schema_free("sim.scene.motion") and _schema_free("sim.vehicle")
    assert not _schema_free("sim.scene.config") and not _schema_free("sim.scene.scene") and not _schema_free("sim.world")


def _markers_without_reason(text: str) -> list[int]:
    """Lines whose ``noqa`` or ``fmt: skip`` marker gives no reason (``# noqa: E501 (why)``, ``# why # fmt: skip``)."""
    import re

    bad = []
    for n, line in enumerate(text.splitlines(), 1):
        m = re.search(r"#\s*noqa(?::\s*[A-Z0-9, ]+)?(.*)$", line)
        if m and not m.group(1).strip():
            bad.append(n)
        if re.search(r"#\s*fmt:\s*skip\s*$", line) and not re.search(r"#[^#]*\w[^#]*#\s*fmt:\s*skip\s*$", line):
            bad.append(n)
    return bad


@pytest.mark.parametrize("path", [*_sources(), *sorted((ROOT / "tests").glob("*.py"))], ids=lambda p: str(p.relative_to(ROOT)))
def test_every_noqa_and_fmt_skip_says_why(path):
    assert _markers_without_reason(path.read_text()) == [], path.name


def test_the_marker_reader_finds_a_bare_marker():
    assert _markers_without_reason("x = 1  # noqa: E501\ny = 2  # fmt: skip\nz = 3  # noqa: E501 (a table)\n") == [1, 2]
